"""The compiled flight path flies the Python path's flight, bit for bit.

``uav_mj/fastpath/`` runs the control callback as machine code. Every component (faults,
environment, sensors, reference, allocator, recorder, divergence checks, controller and
observer laws) is one numba function both callbacks call; what differs is the orchestration:
when each runs, the pre-drawn noise tables, the chunked stepping, the state kept between calls.
Flown both ways, every trace array must be *identical*, for every scenario feature.
"""

from __future__ import annotations

import math
from pathlib import Path

import mujoco
import numpy as np
import pytest

from tests.conftest import make_scenario
from uav_mj.errors import ConfigError
from uav_mj.sensors import PIXHAWK_MOCAP_NOISE
from uav_mj.simulation import Simulation


def _fly_both(airframe: str = "pixhawk_quad", **tables):
    sim_t = tables.pop("sim", {})
    runs = []
    for backend in ("python", "compiled"):
        sim = Simulation(make_scenario(airframe, sim={**sim_t, "backend": backend}, **tables))
        assert sim.backend == backend
        runs.append(sim.run())
    return runs


def _assert_identical(a, b):
    assert a.physics_steps == b.physics_steps
    assert a.diverged == b.diverged
    assert set(a.trace) == set(b.trace)
    for k, x in a.trace.items():
        y = b.trace[k]
        assert x.shape == y.shape, k
        if x.dtype.kind in "fiu":
            assert np.array_equal(x, y, equal_nan=True), (
                f"{k}: max |Δ| = {np.nanmax(np.abs(x.astype(float) - y.astype(float))):.3g}"
            )
        else:
            assert (x == y).all(), k


TEMPLATE = {"name": "template"}


@pytest.mark.parametrize(
    "airframe, extra",
    [
        # noise with 100 Hz motion capture (sample and hold), faults of every kind and profile
        (
            "pixhawk_quad",
            {
                "reference": {"kind": "step", "pos_w": [0.5, -0.3, 1.2], "yaw": 0.4, "t0": 0.2},
                "sensors": PIXHAWK_MOCAP_NOISE,
                "faults": [
                    {"actuator": "rotor3", "type": "loss",
                     "profile": {"kind": "step", "t0": 0.4, "value": 0.3}},
                    {"actuator": "rotor1", "type": "loss",
                     "profile": {"kind": "ramp", "t0": 0.6, "duration": 0.5, "value": 0.2}},
                    {"actuator": "rotor2", "type": "bias",
                     "profile": {"kind": "sine", "t0": 0.3, "amplitude": 0.2,
                                 "frequency_hz": 2.0, "phase_rad": 0.1, "offset": 0.05}},
                    {"actuator": "rotor1", "type": "loss",
                     "profile": {"kind": "constant", "value": 0.05, "t0": 0.1, "t1": 1.3}},
                ],
            },
        ),
        # mean wind + Gauss–Markov gusts (vertical too) through drag, sensor biases
        (
            "pixhawk_quad",
            {
                "wind": {"mean_w": [1.5, -0.5, 0.0], "gust_std": 0.4, "gust_tau_s": 0.3,
                         "vertical_gusts": True},
                "sensors": {"gyro": {"noise_std": 0.003, "bias": [0.01, -0.02, 0.0]},
                            "attitude": {"noise_std": 0.0, "bias": [0.01, 0.0, -0.01]},
                            "position": {"noise_std": 0.002, "rate_hz": 50.0}},
                "reference": {"kind": "helix", "center_w": [0.0, 0.0, 1.0], "radius": 0.3,
                              "omega": 1.5, "climb_rate": 0.1},
            },
        ),
        # seed 000's disturbance kinds on the wrench benchmark; waypoints with yaw
        (
            "wrench_quad",
            {
                "disturbances": [
                    {"kind": "accel", "axis": "z",
                     "profile": {"kind": "sine", "t0": 0.2, "amplitude": 0.5,
                                 "frequency_hz": 1.0}},
                    {"kind": "ang_accel", "axis": "x",
                     "profile": {"kind": "step", "t0": 0.5, "value": 0.3}},
                    {"kind": "torque", "axis": "y",
                     "profile": {"kind": "ramp", "t0": 0.3, "duration": 0.4, "value": 0.01}},
                    {"kind": "force", "axis": "x",
                     "profile": {"kind": "step", "t0": 0.8, "t1": 1.2, "value": 0.4}},
                ],
                "reference": {"kind": "waypoints", "start_w": [0.0, 0.0, 1.0],
                              "points": [[0.3, 0.2, 1.2, 0.3], [0.0, 0.4, 1.0, -0.2]],
                              "segment_s": 0.7},
                "sensors": PIXHAWK_MOCAP_NOISE,
            },
        ),
        # the hex: six rotors, a failure from 0.5 s, a 500 Hz controller
        (
            "tilted_hex",
            {
                "faults": [{"actuator": "rotor5", "type": "failure", "t0": 0.5}],
                "controller": {"name": "template", "rate_hz": 500.0},
                "sensors": PIXHAWK_MOCAP_NOISE,
            },
        ),
    ],
    ids=["quad-faults-noise", "quad-wind-helix", "wrench-disturbances-waypoints", "hex-failure"],
)
def test_compiled_flight_equals_the_python_flight_bit_for_bit(airframe, extra):
    tables = {"controller": TEMPLATE, **extra, "sim": {"duration_s": 1.5, "seed": 3}}
    a, b = _fly_both(airframe, **tables)
    assert not a.diverged
    _assert_identical(a, b)


def test_fault_aware_allocation_is_the_same_on_both_backends():
    # knowledge = "oracle": the allocator rebuilds its pseudo-inverse on every fault change,
    # with the same function on both callbacks
    faults = [
        {"actuator": "rotor3", "type": "loss",
         "profile": {"kind": "ramp", "t0": 0.3, "duration": 0.5, "value": 0.4}},
        {"actuator": "rotor2", "type": "bias",
         "profile": {"kind": "sine", "t0": 0.2, "amplitude": 0.3, "frequency_hz": 1.0}},
    ]
    a, b = _fly_both("pixhawk_quad", controller={**TEMPLATE, "knowledge": "oracle"},
                     faults=faults, sim={"duration_s": 1.5})
    _assert_identical(a, b)
    # the oracle allocation really differs from the nominal one (the test can fail)
    c = Simulation(make_scenario("pixhawk_quad", controller=TEMPLATE, faults=faults,
                                 sim={"duration_s": 1.5})).run()
    assert np.abs(c.trace["thrust_cmd"] - a.trace["thrust_cmd"]).max() > 1e-3


def test_compiled_flight_is_deterministic_and_rerunnable():
    sc = make_scenario(
        "pixhawk_quad", controller=TEMPLATE, sensors=PIXHAWK_MOCAP_NOISE,
        wind={"mean_w": [1.0, 0.0, 0.0], "gust_std": 0.3}, sim={"duration_s": 1.0, "seed": 7},
    )
    sim = Simulation(sc)
    assert sim.backend == "compiled"
    r1, r2 = sim.run(), sim.run()
    r3 = Simulation(sc).run()
    _assert_identical(r1, r2)
    _assert_identical(r1, r3)
    # and another seed gives other noise
    other = Simulation(
        make_scenario("pixhawk_quad", controller=TEMPLATE, sensors=PIXHAWK_MOCAP_NOISE,
                      wind={"mean_w": [1.0, 0.0, 0.0], "gust_std": 0.3},
                      sim={"duration_s": 1.0, "seed": 8})
    ).run()
    assert not np.array_equal(r1.trace["meas_pos_w"], other.trace["meas_pos_w"])


def test_a_flight_longer_than_the_noise_tables_stays_identical():
    # 12 s at 1 kHz: several refills of the 2048-row sensor and 4096-row gust tables
    tables = {"controller": TEMPLATE, "sensors": PIXHAWK_MOCAP_NOISE,
              "wind": {"gust_std": 0.2}, "sim": {"duration_s": 12.0}}
    a, b = _fly_both("pixhawk_quad", **tables)
    _assert_identical(a, b)


def test_the_compiled_time_stamps_are_mujocos_time():
    sim = Simulation(make_scenario("pixhawk_quad", controller={**TEMPLATE, "rate_hz": 500.0},
                                   sim={"duration_s": 0.5, "dt_physics": 0.002}))
    res = sim.run()
    assert sim.backend == "compiled"
    assert res.trace["t"][-1] == sim.data.time
    assert len(res.trace["t"]) == 251


def test_blow_up_stops_the_compiled_flight_and_keeps_the_log():
    # the same 1e6 N·m kick as test_flight's Python-path test
    sc = make_scenario(
        "pixhawk_quad",
        controller=TEMPLATE,
        sim={"duration_s": 5.0},
        disturbances=[
            {"kind": "torque", "axis": "x", "profile": {"kind": "step", "t0": 0.3, "value": 1e6}}
        ],
    )
    sim = Simulation(sc)
    assert sim.backend == "compiled"
    res = sim.run()
    assert res.diverged and "t = 0.30" in res.divergence
    # checked at every control tick here: the log ends at the blow-up
    assert 300 <= len(res.trace["t"]) <= 302
    assert np.isfinite(res.trace["pos_w"]).all()
    assert mujoco.get_mjcb_control() is None


def test_non_finite_command_is_a_divergence_on_the_compiled_path(monkeypatch):
    import controllers.template as kernel

    real_pack = kernel.pack

    def nan_pack(ctrl):
        P, S = real_pack(ctrl)
        P[4] = math.nan  # the mass: Fz becomes NaN
        return P, S

    monkeypatch.setattr(kernel, "pack", nan_pack)
    sim = Simulation(make_scenario("pixhawk_quad", controller=TEMPLATE,
                                   sim={"duration_s": 0.5}))
    res = sim.run()
    assert sim.backend == "compiled"
    assert res.diverged and "non-finite command" in res.divergence
    assert "t = 0.000" in res.divergence
    assert len(res.trace["t"]) == 1  # the first sample, the initial state, is always kept
    assert mujoco.get_mjcb_control() is None


def test_backend_choice_and_its_errors(monkeypatch, tmp_path):
    import sys

    # every shipped controller has a kernel: a researcher's plain Python law has none
    (tmp_path / "my_nokernel.py").write_text(
        "from controllers.template import TemplateGains\n"
        "import numpy as np\n"
        "class Plain:\n"
        "    name = 'nokernel'\n"
        "    output = 'wrench'\n"
        "    Gains = TemplateGains\n"
        "    telemetry_names = ()\n"
        "    def __init__(self, ctx, gains):\n"
        "        self.m, self.g = ctx.params.mass, ctx.params.gravity\n"
        "        self.telemetry, self.desired_rpy = np.zeros(0), np.zeros(3)\n"
        "    def reset(self):\n"
        "        pass\n"
        "    def compute(self, t, meas, ref, diag):\n"
        "        return np.array([self.m * self.g, 0.0, 0.0, 0.0])\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    plain = {"name": "my_nokernel:Plain"}
    try:
        # a controller without a kernel flies the Python path under "auto" ...
        sim = Simulation(make_scenario("pixhawk_quad", controller=plain))
        assert sim.backend == "python"
        # ... and is a clear error when the scenario insists on the compiled path
        with pytest.raises(ConfigError) as err:
            Simulation(make_scenario("pixhawk_quad", controller=plain,
                                     sim={"backend": "compiled"}))
    finally:
        sys.modules.pop("my_nokernel", None)
    msg = str(err.value)
    assert "sim.backend" in msg and "nokernel" in msg and "kernel" in msg
    with pytest.raises(ConfigError) as err:
        make_scenario("pixhawk_quad", sim={"backend": "numba"})
    assert "sim.backend" in str(err.value)
    assert Simulation(make_scenario("pixhawk_quad", controller=TEMPLATE,
                                    sim={"backend": "python"})).backend == "python"


def test_video_sampling_sees_the_compiled_state():
    # the renderer's hook reads trace.n, the fault truth and data while the flight runs
    sc = make_scenario("pixhawk_quad", controller=TEMPLATE, sim={"duration_s": 1.0},
                       faults=[{"actuator": "rotor2", "type": "failure", "t0": 0.5}])
    seen = []

    def hook(sim, step):
        seen.append((step, sim.trace.n, bool(sim.faults.failed[1]), sim.data.time))

    sim = Simulation(sc)
    sim.run(on_sample=hook, sample_every=100)
    assert sim.backend == "compiled"
    assert [s[0] for s in seen] == list(range(0, 1001, 100))
    for step, n, failed, t in seen[1:]:
        assert n == step  # one sample per control step so far
        assert failed == (t > 0.5 + 1e-9)


def _scenario_both(path: str, *overrides: str):
    from uav_mj.scenario import load_scenario

    out = []
    for backend in ("python", "compiled"):
        sim = Simulation(load_scenario(path, [*overrides, f'sim.backend="{backend}"']))
        assert sim.backend == backend
        out.append(sim.run())
    return out


def test_seed002_ftsmc_flight_is_the_same_on_both_backends(repo):
    a, b = _scenario_both(str(repo / "scenarios/s002_step.toml"), "sim.duration_s=2.0")
    _assert_identical(a, b)


def test_seed000_rgftsmc_oracle_flight_is_the_same_on_both_backends(repo):
    # oracle knowledge re-allocates in flight: the same pseudo-inverse function on both
    a, b = _scenario_both(str(repo / "scenarios/s000_quad.toml"), "sim.duration_s=13.0")
    assert not a.diverged and not b.diverged
    _assert_identical(a, b)
    # the faults of S000 begin at 12 s, so the oracle path is exercised
    assert (a.trace["fault_gain"] < 1.0).any()


def test_observer_bank_flies_compiled_with_the_same_diagnosis_and_events(repo):
    # seed 001's flight with the template controller: a rotor-6 gain fault at 2 s
    a, b = _scenario_both(
        str(repo / "scenarios/s001_flight.toml"), 'controller.name="template"',
        "controller.gains={}", "sim.duration_s=2.6",
    )
    _assert_identical(a, b)
    assert a.events and a.events == b.events
    assert (a.trace["fault_class"][-1] > 0).any()


def test_a_kernel_that_does_not_import_is_reported(monkeypatch, tmp_path):
    import sys

    # a plain Python law whose class names a kernel module that does not exist
    (tmp_path / "my_plain.py").write_text(
        "from controllers.template import TemplateController, TemplateGains\n"
        "import numpy as np\n"
        "class Plain:\n"
        "    name = 'plain'\n"
        "    output = 'wrench'\n"
        "    kernel = 'controllers.no_such_kernel'\n"
        "    Gains = TemplateGains\n"
        "    telemetry_names = ()\n"
        "    def __init__(self, ctx, gains):\n"
        "        self.m, self.g = ctx.params.mass, ctx.params.gravity\n"
        "        self.telemetry, self.desired_rpy = np.zeros(0), np.zeros(3)\n"
        "    def reset(self):\n"
        "        pass\n"
        "    def compute(self, t, meas, ref, diag):\n"
        "        return np.array([self.m * self.g, 0.0, 0.0, 0.0])\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    plain = {"name": "my_plain:Plain"}
    try:
        with pytest.warns(RuntimeWarning, match="no_such_kernel.*cannot be imported"):
            sim = Simulation(make_scenario("pixhawk_quad", controller=plain))
        assert sim.backend == "python"
        with pytest.raises(ConfigError, match=r"sim\.backend.*no_such_kernel"):
            Simulation(make_scenario("pixhawk_quad", controller=plain,
                                     sim={"backend": "compiled"}))
    finally:
        sys.modules.pop("my_plain", None)


def test_chunks_always_land_on_the_hook_interval():
    from uav_mj.fastpath.flight import _chunk

    for every, limit in ((33, 2000), (2500, 2000), (7919, 2000), (1, 5), (4096, 4094)):
        c = _chunk(every, limit)
        assert 1 <= c <= max(limit, 1) and every % c == 0
    assert _chunk(33, 2000) == 33 and _chunk(2500, 2000) == 1250


def test_an_observer_faster_than_the_controller_gives_the_same_flight(repo):
    # bank at 1 kHz, controller at 500 Hz: observer-only ticks between control ticks
    a, b = _scenario_both(
        str(repo / "scenarios/s001_flight.toml"), 'controller.name="template"',
        "controller.gains={}", "controller.rate_hz=500.0", "sim.duration_s=2.4",
    )
    _assert_identical(a, b)


def test_the_callback_module_is_generated_cached_and_replaced_when_sources_change(
    monkeypatch, tmp_path
):
    import controllers.template as kernel
    from uav_mj import fastpath

    monkeypatch.setenv("UAV_MJ_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(fastpath.flight, "_CALLBACKS", {})
    prefix = "cb_controllers_template__none_"
    # this process may hold the module from the default cache folder already: import afresh
    import sys

    monkeypatch.delitem(sys.modules, prefix + fastpath.codegen._sources_digest([kernel, None]),
                        raising=False)
    stale = tmp_path / f"{prefix}0000000000000000.py"
    stale.write_text("raise RuntimeError('a stale callback module must never be imported')\n")
    sim = Simulation(make_scenario("pixhawk_quad", controller=TEMPLATE, sim={"duration_s": 0.3}))
    res = sim.run()
    assert sim.backend == "compiled" and not res.diverged
    files = sorted(tmp_path.glob(f"{prefix}*.py"))
    assert len(files) == 1 and files[0] != stale  # the stale version is gone
    assert files[0].stem.endswith(fastpath.codegen._sources_digest([kernel, None]))
    # numba cached the callback, in the project's cache folder (uav_mj/_cache.py)
    import numba

    assert list(Path(numba.config.CACHE_DIR).rglob(f"{files[0].stem}*.nbi"))
    # the digest covers a kernel's own source file, wherever it lives: edit it, and the
    # callback is rebuilt under a new name
    import types

    user_kernel = types.ModuleType("my_kernel")
    user_kernel.__file__ = str(tmp_path / "my_kernel.py")
    (tmp_path / "my_kernel.py").write_text("x = 1\n")
    before = fastpath.codegen._sources_digest([user_kernel, None])
    (tmp_path / "my_kernel.py").write_text("x = 2\n")
    assert fastpath.codegen._sources_digest([user_kernel, None]) != before


def test_a_prime_number_of_steps_still_flies_in_long_chunks():
    # 5.003 s = 5003 physics steps, a prime beyond one chunk: without a hook no divisor is
    # needed, so MuJoCo steps in chunks of the noise-table limit, not one step at a time
    from uav_mj import fastpath

    calls = []
    real = fastpath.flight.mujoco.mj_step

    def counting(m, d, n=1):
        calls.append(n)
        return real(m, d, n)

    sim = Simulation(make_scenario("pixhawk_quad", controller=TEMPLATE,
                                   sim={"duration_s": 5.003}))
    fastpath.flight.mujoco.mj_step = counting
    try:
        res = sim.run()
    finally:
        fastpath.flight.mujoco.mj_step = real
    assert res.physics_steps == 5003 and len(calls) == -(-5003 // sim._fast.chunk_limit)


def test_the_installed_mujoco_has_a_checked_struct_layout():
    """CI's MuJoCo (locked and newest-in-range) must be a release line the table knows: else
    the compiled path, which every other test here exercises, would silently not be flown."""
    from uav_mj import _native

    d = Simulation(make_scenario("pixhawk_quad", sim={"backend": "python"})).data
    assert _native.layout_problem(d) is None
    major, minor, _ = _native.mujoco_release()
    assert _native.time_address(d) - int(d._address) == _native.KNOWN_LAYOUTS[(major, minor)]


@pytest.mark.parametrize("table", ["unknown release", "moved field"])
def test_an_unchecked_mujoco_layout_flies_python_and_says_so(monkeypatch, table):
    from uav_mj import _native

    major, minor, _ = _native.mujoco_release()
    known = {} if table == "unknown release" else {(major, minor): 8}
    monkeypatch.setattr(_native, "KNOWN_LAYOUTS", known)
    with pytest.warns(RuntimeWarning, match=r"MuJoCo \d+\.\d+\.\d+.*flying the Python callback"):
        sim = Simulation(make_scenario("pixhawk_quad"))
    assert sim.backend == "python"
    res = sim.run()
    assert res.trace["t"][-1] > 0.0 and np.all(np.isfinite(res.trace["pos_w"]))
    with pytest.raises(ConfigError, match=r"sim\.backend.*MuJoCo \d+\.\d+"):
        Simulation(make_scenario("pixhawk_quad", sim={"backend": "compiled"}))


def test_the_callback_digest_follows_what_a_kernel_imports(tmp_path, monkeypatch):
    """A researcher's kernel outside the package, calling a helper in a second file: editing
    the helper must rebuild the callback (numba's own cache sees only the kernel's file)."""
    import importlib
    import sys

    from uav_mj import fastpath

    (tmp_path / "my_helper_mod.py").write_text("from numba import njit\n@njit\ndef h(x):\n"
                                               "    return 2.0 * x\n")
    (tmp_path / "my_kernel_mod.py").write_text("from my_helper_mod import h\nK = 1\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    try:
        kernel = importlib.import_module("my_kernel_mod")
        files = fastpath.codegen._linked_files([kernel])
        assert tmp_path / "my_helper_mod.py" in files and tmp_path / "my_kernel_mod.py" in files
        assert not any("site-packages" in f.parts and "numba" in f.parts for f in files)
        before = fastpath.codegen._sources_digest([kernel])
        (tmp_path / "my_helper_mod.py").write_text("from numba import njit\n@njit\ndef h(x):\n"
                                                   "    return 3.0 * x\n")
        assert fastpath.codegen._sources_digest([kernel]) != before
    finally:
        sys.modules.pop("my_kernel_mod", None)
        sys.modules.pop("my_helper_mod", None)
