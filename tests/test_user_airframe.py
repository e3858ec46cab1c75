"""A user's MJCF multirotor as the airframe (README "Airframes"): ``sim.airframe`` = a path.

The model is ``tests/models/x_quad.xml``, written in MuJoCo Menagerie's drone style (plain
``<motor>`` actuators on four thrust sites, ``gear="0 0 1 0 0 ±c"``). The expected values are
its design numbers (the file's header), not values read back from the implementation.
"""

from __future__ import annotations

import copy
import re
import shutil
from pathlib import Path

import mujoco
import numpy as np
import pytest

from tests.conftest import make_scenario
from uav_mj.errors import ConfigError
from uav_mj.faults import FaultLayer, FaultSpec, failure
from uav_mj.params import NominalParams
from uav_mj.profiles import Step
from uav_mj.scenario import load_scenario
from uav_mj.scene import ArenaSpec, build_scene
from uav_mj.sensors import PIXHAWK_MOCAP_NOISE, SENSOR_NAMES
from uav_mj.simulation import Simulation

MODEL = Path(__file__).resolve().parent / "models" / "x_quad.xml"

# design numbers of tests/models/x_quad.xml
MASS = 1.1
INERTIA = (0.011, 0.011, 0.020)
HUB = 0.18 * np.cos(np.radians(45.0))  # 0.1273 m in the file
ARM_XY = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]]) * HUB  # 1 front-left, then anticlockwise
HUB_Z = 0.03
C = np.array([1.0, -1.0, 1.0, -1.0]) * 0.0135  # + clockwise (reaction along +z)
THRUST_MAX = 7.0
G = 9.81


@pytest.fixture(scope="module")
def scene() -> tuple[mujoco.MjModel, NominalParams]:
    model, _ = build_scene(str(MODEL), ArenaSpec())
    return model, NominalParams.from_model(model)


def test_derived_params_match_the_model(scene: tuple[mujoco.MjModel, NominalParams]) -> None:
    model, p = scene
    assert p.kind == "rotor"
    assert p.actuator_names == ("thrust1", "thrust2", "thrust3", "thrust4")
    assert p.mass == pytest.approx(MASS, abs=1e-12)
    np.testing.assert_allclose(p.inertia, np.diag(INERTIA), atol=1e-12)
    for i in range(4):
        r = np.array([*ARM_XY[i], HUB_Z])
        axis = np.array([0.0, 0.0, 1.0])
        # the B column of a rotor: unit force along its axis, torque r × axis + c axis
        np.testing.assert_allclose(p.B6[:3, i], axis, atol=1e-15)
        np.testing.assert_allclose(p.B6[3:, i], np.cross(r, axis) + C[i] * axis, atol=1e-4)
        np.testing.assert_allclose(p.rotor_pos_b[i], r, atol=1e-4)  # the file rounds to 0.1 mm
    np.testing.assert_allclose(p.torque_ratio, C, rtol=1e-12)
    # no hover keyframe in the file: the derived hover carries the weight, weight/4 per rotor
    np.testing.assert_allclose(p.hover_ctrl, MASS * G / 4, rtol=1e-12)
    np.testing.assert_allclose(p.B6 @ p.hover_ctrl, [0, 0, MASS * G, 0, 0, 0], atol=1e-12)
    np.testing.assert_array_equal(p.ctrl_min, 0.0)
    np.testing.assert_array_equal(p.ctrl_max, THRUST_MAX)
    np.testing.assert_array_equal(p.motor_tau, 0.0)  # a user model keeps its (absent) lag
    # the conversion: bias made affine (zero), the testbed's sensors and the arena added
    np.testing.assert_array_equal(model.actuator_biastype, mujoco.mjtBias.mjBIAS_AFFINE)
    np.testing.assert_array_equal(model.actuator_biasprm, 0.0)
    for name in SENSOR_NAMES.values():
        assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, name) >= 0, name
    assert model.geom("arena/floor").type == mujoco.mjtGeom.mjGEOM_PLANE
    assert model.camera("arena/overview") is not None and model.camera("track") is not None


def test_fault_layer_acts_inside_the_physics_of_motor_actuators(
    scene: tuple[mujoco.MjModel, NominalParams],
) -> None:
    model = copy.copy(scene[0])  # the fault layer writes it: not the module's fixture
    data = mujoco.MjData(model)
    data.ctrl[:] = [2.0, 2.5, 3.0, 3.5]
    mujoco.mj_forward(model, data)
    nominal = data.actuator_force.copy()
    np.testing.assert_array_equal(nominal, data.ctrl)  # <motor>: force = 1 · ctrl
    rho, f = 0.3, 0.25
    layer = FaultLayer(model, [FaultSpec("thrust2", "loss", Step(t0=1.0, value=rho)),
                               FaultSpec("thrust3", "bias", Step(t0=1.0, value=f)),
                               failure("thrust4", 1.0)])
    layer.apply(1.0)
    mujoco.mj_forward(model, data)
    got = data.actuator_force
    assert got[0] == nominal[0]
    assert got[1] == nominal[1] * (1.0 - rho)  # exact: one multiplication
    assert got[2] == nominal[2] + f  # acts only because the scene made the bias affine
    assert got[3] == 0.0
    layer.reset()
    mujoco.mj_forward(model, data)
    np.testing.assert_array_equal(data.actuator_force, nominal)


def test_raw_motor_ignores_a_bias_which_is_why_the_scene_converts_it() -> None:
    raw = mujoco.MjModel.from_xml_path(str(MODEL))
    data = mujoco.MjData(raw)
    data.ctrl[:] = 2.0
    raw.actuator_biasprm[2, 0] = 0.25  # what the fault layer writes for a bias fault
    mujoco.mj_forward(raw, data)
    assert data.actuator_force[2] == 2.0  # biastype "none": the bias has no effect


def test_pid_hovers_the_user_airframe_on_both_callbacks() -> None:
    traces = {}
    for backend in ("python", "compiled"):
        sc = make_scenario(
            str(MODEL),
            sim={"backend": backend, "duration_s": 3.0},
            initial={"pos_w": [0.2, -0.1, -0.1], "rpy": [0.1, 0.0, 0.2]},
            reference={"kind": "hover", "pos_w": [0.0, 0.0, 0.0]},
        )
        res = Simulation(sc).run()
        assert res.backend == backend
        tr = traces[backend] = res.trace
        err = np.linalg.norm(tr["pos_w"] - tr["ref_pos_w"], axis=1)
        # it starts 0.24 m off; the PID's position integrator leaves a slow ≈ 2 cm tail, as on
        # the built-in Pixhawk quad from the same start (0.026 m at 3 s)
        assert err[0] > 0.2
        assert err[tr["t"] >= 2.0].max() < 0.03
    # the compiled callback flies the user's model as the Python one does, bit for bit
    np.testing.assert_array_equal(traces["compiled"]["pos_w"], traces["python"]["pos_w"])
    np.testing.assert_array_equal(traces["compiled"]["thrust_cmd"], traces["python"]["thrust_cmd"])


def test_rotor_loss_scales_actuator_force_in_flight() -> None:
    rho = 0.3
    sc = make_scenario(
        str(MODEL),
        sim={"backend": "python", "duration_s": 1.0},
        faults=[{"actuator": "thrust2", "type": "loss",
                 "profile": {"kind": "step", "t0": 0.5, "value": rho}}],
    )
    tr = Simulation(sc).run().trace
    after = tr["t"] >= 0.5 + 0.002
    force, cmd = tr["actuator_force"], tr["thrust_cmd"]
    assert np.all(force[after, 1] == cmd[after, 1] * (1.0 - rho))
    np.testing.assert_array_equal(force[after][:, [0, 2, 3]], cmd[after][:, [0, 2, 3]])
    np.testing.assert_array_equal(force[~after & (tr["t"] < 0.5), 1],
                                  cmd[~after & (tr["t"] < 0.5), 1])


@pytest.mark.parametrize(("rotor", "kind"), [(1, "loss"), (2, "loss"), (3, "loss"),
                                           (4, "loss"), (3, "failure")])
def test_ekf_bank_diagnoses_a_fault_of_each_rotor_of_the_user_quad(rotor: int, kind: str) -> None:
    """The bank was written for seed 001's hex; on the quad it runs unchanged (README)."""
    rho, t0 = (0.4, 2.0) if kind == "loss" else (1.0, 2.0)
    sc = make_scenario(
        str(MODEL),
        sim={"backend": "python", "duration_s": 3.0, "seed": 3},
        observer={"enabled": True, "name": "ekf_bank", "rate_hz": 500.0},
        sensors=PIXHAWK_MOCAP_NOISE,
        faults=[{"actuator": f"thrust{rotor}", "type": kind,
                 "profile": {"kind": "step", "t0": t0, "value": rho}}],
    )
    res = Simulation(sc).run()
    tr = res.trace
    t, cls = tr["t"], tr["fault_class"]
    assert np.all(cls[t < t0] == 0)  # no false alarm before the fault
    assert len(res.events) == 1 and t0 < res.events[0][0] < t0 + 0.3, res.events
    want = np.zeros(4, dtype=int)
    want[rotor - 1] = 1 if kind == "loss" else 2  # gain fault / failure on that rotor only
    np.testing.assert_array_equal(cls[-1], want)
    assert tr["est_gain"][-1, rotor - 1] == pytest.approx(1.0 - rho, abs=0.01)


@pytest.mark.parametrize(("rotors", "rho"), [((2,), 0.35), ((1, 3), 0.25)])
def test_joint_diagnoser_isolates_losses_on_the_user_quad(
    rotors: tuple[int, ...], rho: float
) -> None:
    """The joint diagnoser (docs/diagnosis.md) on the user's model: one loss, and two losses
    50 ms apart, each isolated on its own rotor with β̂ = ρ, the others left healthy."""
    t0 = 1.5
    sc = make_scenario(
        str(MODEL),
        sim={"backend": "compiled", "duration_s": 2.5, "seed": 5},
        observer={"enabled": True, "name": "joint_ekf", "rate_hz": 500.0},
        sensors=PIXHAWK_MOCAP_NOISE,
        faults=[{"actuator": f"thrust{r}", "type": "loss",
                 "profile": {"kind": "step", "t0": t0 + 0.05 * k, "value": rho}}
                for k, r in enumerate(rotors)],
    )
    tr = Simulation(sc).run().trace
    t, cls, g = tr["t"], tr["fault_class"], tr["est_gain"]
    assert np.all(cls[t < t0] == 0)  # no false alarm before the first fault
    want = np.zeros(4, dtype=int)
    for r in rotors:
        want[r - 1] = 1  # gain fault
        flagged = t[cls[:, r - 1] == 1]
        assert flagged.size and flagged[0] < t0 + 0.05 * (len(rotors) - 1) + 0.3
        assert g[-1, r - 1] == pytest.approx(1.0 - rho, abs=0.05)
    np.testing.assert_array_equal(cls[-1], want)


def test_a_relative_path_is_resolved_against_the_scenario_file(tmp_path: Path) -> None:
    (tmp_path / "models").mkdir()
    shutil.copy(MODEL, tmp_path / "models" / "mine.xml")
    (tmp_path / "s.toml").write_text('[sim]\nairframe = "models/mine.xml"\n')
    sc = load_scenario(tmp_path / "s.toml")
    assert sc.sim.airframe == str((tmp_path / "models" / "mine.xml").resolve())
    with pytest.raises(ConfigError, match=r"s\.toml: \[sim\.airframe\] airframe file .* does "
                       "not exist"):
        load_scenario(tmp_path / "s.toml", ["sim.airframe=models/other.xml"])
    with pytest.raises(ConfigError, match=r"unknown airframe 'hexa'; expected one of "):
        load_scenario(tmp_path / "s.toml", ["sim.airframe=hexa"])


def test_motor_lag_from_the_model_numeric(tmp_path: Path) -> None:
    tau = 0.02
    text = MODEL.read_text().replace(
        "<worldbody>", f'<custom><numeric name="motor_tau" data="{tau}"/></custom>\n<worldbody>')
    path = tmp_path / "lagged.xml"
    path.write_text(text)
    model, _ = build_scene(str(path), ArenaSpec(), timestep=0.001)
    p = NominalParams.from_model(model)
    np.testing.assert_array_equal(p.motor_tau, tau)
    assert model.na == 4
    data = mujoco.MjData(model)
    data.ctrl[:] = 5.0
    mujoco.mj_step(model, data, round(tau / 0.001))
    mujoco.mj_forward(model, data)  # the force of the activation reached, not the last step's
    # first-order response to a step after one time constant: 1 − e⁻¹ of the step (filterexact
    # integrates the lag exactly)
    np.testing.assert_allclose(data.actuator_force, 5.0 * (1 - np.exp(-1)), rtol=1e-9)


def test_a_model_with_mesh_assets_gives_a_scene_that_compiles_anywhere(tmp_path: Path) -> None:
    """The scene XML (run folder model.xml, Rerun geometry) is compiled again from a string."""
    (tmp_path / "assets").mkdir()
    (tmp_path / "assets" / "hull.obj").write_text(
        "v 0 0 0\nv 0.1 0 0\nv 0 0.1 0\nv 0 0 0.1\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n")
    text = MODEL.read_text().replace('<compiler autolimits="true"/>',
                                     '<compiler autolimits="true" assetdir="assets"/>')
    text = text.replace("<worldbody>", '<asset><mesh file="hull.obj"/></asset><worldbody>', 1)
    text = text.replace('<site name="imu"/>',
                        '<site name="imu"/><geom class="visual" mesh="hull"/>')
    (tmp_path / "mine.xml").write_text(text)
    model, xml = build_scene(str(tmp_path / "mine.xml"), ArenaSpec())
    again = mujoco.MjModel.from_xml_string(xml)  # not from the model's folder
    assert again.nmesh == model.nmesh == 1
    np.testing.assert_array_equal(again.mesh_vert, model.mesh_vert)


# --- refusals: one line each, naming the file and what was expected -------------------------

_ROTORS = "\n".join(
    f'<site name="s{i}" pos="{x} {y} 0"/>' for i, (x, y) in
    enumerate([(0.2, 0.2), (-0.2, 0.2), (-0.2, -0.2), (0.2, -0.2)], 1))


def _motors(cs: tuple[float, ...] = (0.01, -0.01, 0.01, -0.01),
            limits: str = 'ctrlrange="0 5"') -> str:
    return "\n".join(f'<motor name="m{i}" site="s{i}" {limits} gear="0 0 1 0 0 {c}"/>'
                     for i, c in enumerate(cs, 1))


_MOTORS = _motors()


def _mjcf(body: str = "<freejoint/>", inertial: str = 'mass="1" diaginertia="0.01 0.01 0.02"',
          sites: str = _ROTORS, actuators: str = _MOTORS, world: str = "") -> str:
    return (f'<mujoco><compiler autolimits="true"/><worldbody>{world}<body name="v">{body}'
            f'<inertial pos="0 0 0" {inertial}/><geom type="box" size="0.05 0.05 0.02" mass="0"/>'
            f'{sites}</body></worldbody><actuator>{actuators}</actuator></mujoco>')


_LUMPED = ('<motor name="body_thrust" site="s1" ctrlrange="0 20" gear="0 0 1 0 0 0"/>'
           '<motor name="x_moment" site="s1" ctrlrange="-1 1" gear="0 0 0 -0.001 0 0"/>')

BAD = {
    "no free joint": (_mjcf(body=""), r"exactly one free joint .* expected one free-flying"),
    "no actuators": (_mjcf(actuators=""), r"no actuators: expected one <motor> per rotor"),
    "lumped wrench": (_mjcf(sites='<site name="s1"/>', actuators=_LUMPED),
                      r"'x_moment' applies a body moment .* lumped thrust/moment .* a fault of "
                      "one rotor cannot be expressed"),
    "joint actuator": (_mjcf(body='<freejoint/><body><joint name="j"/><geom size="0.01" '
                                  'mass="0.1"/></body>',
                             actuators=_MOTORS + '<motor name="gimbal" joint="j"/>'),
                       r"'gimbal' drives a joint, not a site"),
    "side force": (_mjcf(actuators=_MOTORS.replace('gear="0 0 1 0 0 0.01"/>',
                                                   'gear="1 0 0 0 0 0.01"/>', 1)),
                   r"'m1' \(gear 1 0 0 0 0 0.01\) is not a thrust along its site's z axis"),
    "no thrust range": (_mjcf(actuators=_motors(limits="")),
                        r"'m1' needs a thrust range in N: expected ctrlrange"),
    "zero mass": (_mjcf(inertial='mass="0" diaginertia="0 0 0"'), r"MuJoCo cannot compile it"),
    "milligram mass": (_mjcf(inertial='mass="1e-5" diaginertia="1e-9 1e-9 1e-9"'),
                       r"total mass 1e-05 kg: expected 0\.001–1000 kg .* SI units"),
    "mass in grams": (_mjcf(inertial='mass="1100" diaginertia="10 10 20"'),
                      r"total mass 1100 kg: expected 0\.001–1000 kg"),
    "too weak to hover": (_mjcf(inertial='mass="2.5" diaginertia="0.01 0.01 0.02"'),
                          r"lift at most 20 N, not the weight 24\.525 N"),
    "arm in millimetres": (_mjcf(sites=_ROTORS.replace("0.2", "200")),
                           r"'m1' is 282\.843 m from the centre of mass: expected ≤ 10 m"),
    "one spin direction": (_mjcf(actuators=_motors((0.01,) * 4)),
                           r"span only 3 of the 4 channels"),
    # rotors 1 front-left, 2 rear-left, 3 rear-right, 4 front-right: c ∝ y makes yaw a multiple
    # of roll (Menagerie's X2 had this until its issue #219 was fixed)
    "yaw gears follow roll": (_mjcf(actuators=_motors((0.01, 0.01, -0.01, -0.01))),
                              r"span only 3 of the 4 channels"),
    "a scene with a floor": (_mjcf(world='<geom type="plane" size="1 1 0.1"/>'),
                             r"has a floor plane: expected the vehicle alone"),
}


def test_a_forcerange_alone_gives_the_thrust_limits(tmp_path: Path) -> None:
    path = tmp_path / "forcerange.xml"
    path.write_text(_mjcf(actuators=_motors(limits='forcerange="0 4.5"')))
    p = NominalParams.from_model(build_scene(str(path), ArenaSpec())[0])
    np.testing.assert_array_equal(p.ctrl_min, 0.0)
    np.testing.assert_array_equal(p.ctrl_max, 4.5)  # <motor>: force = ctrl, so ctrl ≤ 4.5 N


@pytest.mark.parametrize("case", BAD)
def test_refusals_name_the_file_and_the_expectation(case: str, tmp_path: Path) -> None:
    text, pattern = BAD[case]
    path = tmp_path / "bad.xml"
    path.write_text(text)
    sc = make_scenario(str(path))
    with pytest.raises(ConfigError) as exc:
        Simulation(sc)
    msg = str(exc.value)
    assert "\n" not in msg
    assert msg.startswith(f"{path}: [sim.airframe] "), msg
    assert re.search(pattern, msg), msg
