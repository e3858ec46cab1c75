"""Closed-loop flights in MuJoCo with the cascaded PID, determinism, divergence handling."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from tests.conftest import make_scenario
from uav_mj.errors import DivergenceError
from uav_mj.sensors import PIXHAWK_MOCAP_NOISE
from uav_mj.simulation import Simulation

pytestmark = pytest.mark.integration

#: Pixhawk-class IMU and motion-capture noise (README "Scenario format")
NOISE = PIXHAWK_MOCAP_NOISE
AIRFRAMES = ("pixhawk_quad", "tilted_hex", "wrench_quad")


def _err(tr):
    return np.linalg.norm(tr["pos_w"] - tr["ref_pos_w"], axis=1)


@pytest.mark.parametrize("airframe", AIRFRAMES)
def test_pid_hovers_within_5_cm_with_sensor_noise(airframe):
    sc = make_scenario(
        airframe,
        sim={"duration_s": 5.0},
        initial={"pos_w": [0.0, 0.0, 1.0]},
        reference={"kind": "hover", "pos_w": [0.0, 0.0, 1.0]},
        sensors=NOISE,
    )
    res = Simulation(sc).run()
    assert not res.diverged
    e = _err(res.trace)
    assert e.max() < 0.05, f"{airframe}: hover error {e.max():.3f} m"
    assert len(res.trace["t"]) == 5001 and res.trace["t"][-1] == pytest.approx(5.0)


@pytest.mark.parametrize("airframe", AIRFRAMES)
def test_pid_tracks_the_seed002_step_and_the_seed000_helix(airframe):
    step = make_scenario(
        airframe,
        sim={"duration_s": 6.0},
        reference={"kind": "step", "pos_w": [1.0, 1.0, 1.0], "yaw": 0.3},
        sensors=NOISE,
    )
    tr = Simulation(step).run().trace
    e = _err(tr)
    late = tr["t"] >= 5.0
    # settles: within 5 cm of the 1.73 m step after 5 s, yaw within 0.02 rad of 0.3 rad
    assert e[late].max() < 0.05, f"{airframe}: step error {e[late].max():.3f} m after 5 s"
    assert abs(tr["euler_rpy"][-1, 2] - 0.3) < 0.02
    helix = make_scenario(
        airframe,
        sim={"duration_s": 8.0},
        reference={"kind": "helix", "yaw": np.pi / 3},
        sensors=NOISE,
    )
    tr = Simulation(helix).run().trace
    e = _err(tr)
    # after the 4 s transient from the origin to the helix start (1, 2, 5), the lag stays < 10 cm
    assert e[tr["t"] >= 4.0].max() < 0.10, f"{airframe}: helix error {e[tr['t'] >= 4].max():.3f}"


def test_same_seed_identical_trace_different_seed_different_noise():
    sc = make_scenario(
        "pixhawk_quad",
        sim={"duration_s": 1.0, "seed": 3},
        reference={"kind": "step", "pos_w": [0.5, 0.0, 0.5]},
        sensors=NOISE,
        wind={"mean_w": [2.0, 0.0, 0.0], "gust_std": 0.5},
        faults=[
            {
                "actuator": "rotor2",
                "type": "loss",
                "profile": {"kind": "step", "t0": 0.5, "value": 0.2},
            }
        ],
    )
    a = Simulation(sc).run().trace
    b = Simulation(sc).run().trace
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    c = Simulation(sc.replace(sim=sc.sim.__class__(**{**sc.sim.__dict__, "seed": 4}))).run().trace
    assert not np.array_equal(a["meas_omega_b"], c["meas_omega_b"])
    assert not np.array_equal(a["wind_w"], c["wind_w"])


def test_reset_and_rerun_on_the_same_simulation_is_identical():
    sc = make_scenario("tilted_hex", sim={"duration_s": 0.5}, sensors=NOISE)
    sim = Simulation(sc)
    a = sim.run().trace
    b = sim.run().trace
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


def test_logged_arrays_do_not_share_memory_with_mjdata():
    sim = Simulation(make_scenario("pixhawk_quad", sim={"duration_s": 0.2}))
    res = sim.run()
    d = sim.data
    for name, arr in res.trace.items():
        for buf in (d.qpos, d.qvel, d.ctrl, d.actuator_force, d.sensordata, d.act):
            assert not np.shares_memory(arr, buf), name
    # and the measurement the controller saw is a copy, not the sensor buffer
    assert not np.shares_memory(sim.sensors.meas.omega_b, d.sensordata)


def test_fault_truth_is_logged_and_applied_force_follows_it():
    sc = make_scenario(
        "pixhawk_quad",
        sim={"duration_s": 1.0},
        faults=[
            {
                "actuator": "rotor3",
                "type": "loss",
                "profile": {"kind": "step", "t0": 0.5, "value": 0.3},
            }
        ],
    )
    tr = Simulation(sc).run().trace
    t = tr["t"]
    assert (tr["fault_gain"][t < 0.5, 2] == 1.0).all()
    assert tr["fault_gain"][t >= 0.5, 2] == pytest.approx(0.7)
    assert (tr["fault_gain"][:, [0, 1, 3]] == 1.0).all()


def test_divergence_stops_the_flight_with_a_message_and_keeps_the_log():
    # a 1e6 N·m torque kick at t = 0.3 s spins the 2.3e-3 kg·m² quad beyond any physical rate
    sc = make_scenario(
        "pixhawk_quad",
        sim={"duration_s": 5.0},
        disturbances=[
            {"kind": "torque", "axis": "x", "profile": {"kind": "step", "t0": 0.3, "value": 1e6}}
        ],
        sensors=NOISE,
    )
    sim = Simulation(sc)
    res = sim.run()
    assert res.diverged, "expected a blow-up"
    assert "t = 0.3" in res.divergence
    n = len(res.trace["t"])
    # everything up to the blow-up is kept, and nothing after it (checked at every tick)
    assert 300 <= n <= 302
    assert np.isfinite(res.trace["pos_w"]).all()
    assert np.all(np.diff(res.trace["t"]) > 0)
    assert mujoco.get_mjcb_control() is None


def test_callback_is_removed_when_the_controller_raises():
    # the Python callback: a monkeypatched compute is what it calls
    sim = Simulation(make_scenario("pixhawk_quad", sim={"duration_s": 0.5, "backend": "python"}))

    def boom(*_a, **_k):
        raise ZeroDivisionError("controller bug")

    sim.controller.compute = boom
    with pytest.raises(ZeroDivisionError):
        sim.run()
    assert mujoco.get_mjcb_control() is None


def test_nan_command_is_a_divergence():
    sim = Simulation(make_scenario("pixhawk_quad", sim={"duration_s": 0.5, "backend": "python"}))
    sim.controller.compute = lambda *a: np.full(4, np.nan)
    res = sim.run()
    assert res.diverged and "non-finite command" in res.divergence
    assert mujoco.get_mjcb_control() is None
    assert issubclass(DivergenceError, RuntimeError)


def test_a_vehicle_that_falls_to_the_floor_is_crashed_and_a_hover_is_not():
    from uav_mj.metrics import compute_metrics

    fail = [
        {"actuator": a, "type": "failure", "t0": 0.2} for a in ("rotor1", "rotor2", "rotor3")
    ]
    res = Simulation(make_scenario("tilted_hex", sim={"duration_s": 2.5}, faults=fail)).run()
    m = compute_metrics(res)
    # three of six rotors dead: the hex drops onto its skids (CoM 0.32 m above them)
    assert m["crashed"] and not m["diverged"]
    ok = compute_metrics(Simulation(make_scenario("tilted_hex", sim={"duration_s": 1.0})).run())
    assert not ok["crashed"]


def test_trace_file_round_trips_and_compresses_only_what_compresses(tmp_path):
    from uav_mj.trace import load_trace, save_trace

    rng = np.random.default_rng(0)
    arrays = {
        "noisy": rng.standard_normal((20000, 3)),
        "constant": np.ones((20000, 6)),
        "classes": np.zeros((20000, 6), dtype=np.int8),
        "names": np.array(["rotor1", "rotor2"], dtype=str),
    }
    p = tmp_path / "trace.npz"
    save_trace(p, arrays)
    back = load_trace(p)
    assert set(back) == set(arrays)
    for k, v in arrays.items():
        assert back[k].dtype == v.dtype and np.array_equal(back[k], v), k
    import zipfile

    with zipfile.ZipFile(p) as zf:
        info = {i.filename: i for i in zf.infolist()}
    assert info["noisy.npy"].compress_type == zipfile.ZIP_STORED
    assert info["constant.npy"].compress_type == zipfile.ZIP_DEFLATED
    assert info["constant.npy"].compress_size < 0.01 * info["constant.npy"].file_size


def test_cached_scenes_are_independent_copies():
    # the scene cache must never let one flight's fault layer leak into the next flight
    sc = make_scenario("pixhawk_quad", sim={"duration_s": 0.3},
                       faults=[{"actuator": "rotor1", "type": "failure", "t0": 0.0}])
    faulty = Simulation(sc)
    faulty.run()
    assert faulty.model.actuator_gainprm[0, 0] == 0.0
    fresh = Simulation(make_scenario("pixhawk_quad", sim={"duration_s": 0.3}))
    assert fresh.model.actuator_gainprm[0, 0] == faulty.faults.nominal_gainprm[0, 0] != 0.0
    assert fresh.model_xml == faulty.model_xml


def test_state_check_findings_in_order_and_their_wording():
    from uav_mj.divergence import (
        BAD_WARNING_IDS,
        BAD_WARNINGS,
        BEYOND_LIMIT,
        NAN_VEL,
        OK,
        VEL_LIMIT,
        check_state,
        describe,
    )

    warn = np.zeros(2 * 8, dtype=np.int32)  # (lastinfo, number) pairs, as mjData.warning
    q = np.zeros(6)
    assert check_state(warn, 2, BAD_WARNING_IDS, q, VEL_LIMIT) == OK
    q[4] = 1.01 * VEL_LIMIT
    assert check_state(warn, 2, BAD_WARNING_IDS, q, VEL_LIMIT) == BEYOND_LIMIT
    assert describe(BEYOND_LIMIT) == "velocity beyond 10000 (numerical blow-up)"
    q[1] = np.nan
    assert check_state(warn, 2, BAD_WARNING_IDS, q, VEL_LIMIT) == NAN_VEL
    warn[2 * int(BAD_WARNINGS[2])] = 1  # a warning comes first
    code = check_state(warn, 2, BAD_WARNING_IDS, q, VEL_LIMIT)
    assert describe(code) == f"MuJoCo warning {BAD_WARNINGS[2].name} (instability)"
    warn[2 * int(BAD_WARNINGS[2]) + 1] = 5  # the other int of the pair is not a count
    warn[2 * int(BAD_WARNINGS[2])] = 0
    assert check_state(warn, 2, BAD_WARNING_IDS, q, VEL_LIMIT) == NAN_VEL


def test_wrench_of_an_actuator_controller_is_b_times_the_commands():
    # the hex's backstepping SMC commands the rotors itself: the trace logs B u (nominal)
    sc = make_scenario("tilted_hex", sim={"duration_s": 0.2},
                       controller={"name": "backstepping_smc"})
    sim = Simulation(sc)
    tr = sim.run().trace
    assert sim.controller.output == "actuators"
    np.testing.assert_allclose(tr["wrench_cmd"], tr["thrust_cmd"] @ sim.params.B4.T,
                               rtol=0, atol=1e-12)
