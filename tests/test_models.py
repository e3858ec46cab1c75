"""The three airframe models (models/*/): compile, hover, free fall, random controls, allocation.

Expected values come from the papers (SPEC §2), not from the models: seed 002 eq. 8 for the
Pixhawk quad's mixer, seed 001's B matrix (and its eq. 25 pseudo-inverse) for the tilted hex,
seed 000 Table 1 for the wrench benchmark.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest

from uav_mj.params import NominalParams

MODELS_DIR = Path(__file__).resolve().parents[1] / "models"
AIRFRAMES = ("pixhawk_quad", "tilted_hex", "wrench_quad")
G = 9.81

# SPEC §2: mass (kg), diagonal inertia (kg m^2), actuator names in order.
PAPER = {
    "pixhawk_quad": (0.625, (2.3e-3, 2.4e-3, 2.6e-3), tuple(f"rotor{i}" for i in range(1, 5))),
    "tilted_hex": (7.5, (0.363, 0.363, 0.651), tuple(f"rotor{i}" for i in range(1, 7))),
    "wrench_quad": (2.0, (1.25, 1.25, 2.5), ("thrust", "torque_x", "torque_y", "torque_z")),
}
SENSORS = ("body_gyro", "body_linacc", "body_quat", "mocap_pos", "mocap_vel")

# seed 002 (SPEC §2.1)
QUAD_L = 0.1275
QUAD_C = 2.091e-8 / 2.103e-6  # kM / kF, m
# seed 001 Table 1 (SPEC §2.2)
HEX_L = 0.45
HEX_C = 4.21e-5 / 1.91e-3  # anti-torque factor / lift factor, m
HEX_GAMMA = np.radians(10.0)
HEX_ROLL = np.array([-0.5, -1.0, -0.5, 0.5, 1.0, 0.5])
HEX_PITCH = np.array([-1.0, 0.0, 1.0, 1.0, 0.0, -1.0]) * np.sqrt(3) / 2


def _model(name: str, scene: bool = False) -> mujoco.MjModel:
    path = MODELS_DIR / name / ("scene.xml" if scene else f"{name}.xml")
    return mujoco.MjModel.from_xml_path(str(path))


@pytest.fixture(scope="module", params=AIRFRAMES)
def airframe(request) -> str:
    return request.param


@pytest.fixture(scope="module")
def params() -> dict[str, NominalParams]:
    return {name: NominalParams.from_model(_model(name)) for name in AIRFRAMES}


def _hover(model: mujoco.MjModel) -> mujoco.MjData:
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("hover").id)
    mujoco.mj_forward(model, data)
    return data


@pytest.mark.parametrize("scene", [False, True], ids=["vehicle", "scene"])
def test_compiles_with_one_free_body(airframe: str, scene: bool) -> None:
    model = _model(airframe, scene)
    assert model.nbody == 2  # world + the vehicle: one rigid body
    assert model.body(1).name == airframe
    assert model.njnt == 1 and model.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE
    assert model.joint(0).name == "root"
    assert model.nu == model.na  # one filter state per actuator (the fault layer relies on it)
    # every geom is massless: the explicit <inertial> is the paper's value
    assert model.body_mass[1] == PAPER[airframe][0]
    assert model.camera("track").mode == mujoco.mjtCamLight.mjCAMLIGHT_TRACKCOM


def test_names(airframe: str) -> None:
    model = _model(airframe)
    names = tuple(model.actuator(i).name for i in range(model.nu))
    assert names == PAPER[airframe][2]
    assert tuple(model.sensor(i).name for i in range(model.nsensor)) == SENSORS
    imu = model.site("imu").id
    assert np.array_equal(model.site_pos[imu], np.zeros(3))
    assert np.array_equal(model.site_quat[imu], [1.0, 0.0, 0.0, 0.0])
    for i in range(model.nu):  # actuators act on the site named after them (wrench: one site)
        site = model.site(int(model.actuator_trnid[i, 0])).name
        assert site == (names[i] if names[i].startswith("rotor") else "thrust")


@pytest.mark.parametrize("scene", [False, True], ids=["vehicle", "scene"])
def test_hover_keyframe_balances_weight(airframe: str, scene: bool) -> None:
    model = _model(airframe, scene)
    data = _hover(model)
    assert np.array_equal(data.act, data.ctrl)  # filter state already at the commanded thrust
    assert np.max(np.abs(data.qacc)) < 1e-6
    np.testing.assert_allclose(data.sensor("body_linacc").data, [0.0, 0.0, G], atol=1e-6)
    np.testing.assert_allclose(data.sensor("body_gyro").data, 0.0, atol=1e-12)
    np.testing.assert_allclose(data.sensor("mocap_pos").data, [0.0, 0.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(data.sensor("body_quat").data, [1.0, 0.0, 0.0, 0.0], atol=1e-12)


def test_free_fall(airframe: str) -> None:
    model = _model(airframe)  # vehicle file alone: no floor; MuJoCo applies no drag
    data = mujoco.MjData(model)
    data.qpos[2] = 10.0
    data.ctrl[:] = 0.0
    data.act[:] = 0.0
    h = model.opt.timestep
    n = round(0.5 / h)
    for _ in range(n):
        mujoco.mj_step(model, data)
    t = n * h
    drop = 10.0 - data.qpos[2]
    # Semi-implicit Euler (v first, then x with the new v) drops g h^2 n (n+1) / 2 exactly ...
    assert drop == pytest.approx(G * h**2 * n * (n + 1) / 2, abs=1e-9)
    # ... which is 1/2 g t^2 plus the integrator's first-order bias 1/2 g h t = 2.45 mm at
    # h = 1 ms, t = 0.5 s. A 1e-3 m tolerance on 1/2 g t^2 is not reachable at this step.
    assert abs(drop - 0.5 * G * t**2) <= 0.5 * G * h * t + 1e-9
    np.testing.assert_allclose(data.qpos[:2], 0.0, atol=1e-12)
    np.testing.assert_allclose(data.qvel[3:], 0.0, atol=1e-12)
    np.testing.assert_allclose(data.qpos[3:], [1.0, 0.0, 0.0, 0.0], atol=1e-12)


def test_random_controls_no_warnings(airframe: str) -> None:
    """Menagerie-style: 2 s under seeded random controls in ctrlrange, no warning, no NaN."""
    model = _model(airframe, scene=True)
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("hover").id)
    rng = np.random.default_rng(0)
    lo, hi = model.actuator_ctrlrange.T
    for k in range(round(2.0 / model.opt.timestep)):
        if k % 10 == 0:  # hold each draw 10 ms so the motor filters actually move
            data.ctrl[:] = rng.uniform(lo, hi)
        mujoco.mj_step(model, data)
    assert all(data.warning[i].number == 0 for i in range(len(data.warning)))
    assert np.all(np.isfinite(data.qpos)) and np.all(np.isfinite(data.qvel))
    assert np.all(np.isfinite(data.act)) and np.all(np.isfinite(data.sensordata))


def test_mass_inertia_and_hover_ctrl(airframe: str, params: dict[str, NominalParams]) -> None:
    p = params[airframe]
    mass, inertia, names = PAPER[airframe]
    assert p.airframe == airframe
    assert p.actuator_names == names
    assert p.mass == pytest.approx(mass, rel=1e-12)
    np.testing.assert_allclose(p.inertia, np.diag(inertia), rtol=1e-12, atol=1e-15)
    assert p.gravity == G
    assert p.dt_physics == 0.001
    assert p.B4[0] @ p.hover_ctrl == pytest.approx(mass * G, rel=1e-12)
    np.testing.assert_allclose(p.B6 @ p.hover_ctrl, [0, 0, mass * G, 0, 0, 0], atol=1e-12)
    assert np.all(p.ctrl_min <= p.hover_ctrl) and np.all(p.hover_ctrl <= p.ctrl_max)
    assert np.linalg.matrix_rank(p.B4) == 4
    assert np.all(p.motor_tau > 0)
    assert p.kind == ("wrench" if airframe == "wrench_quad" else "rotor")


def test_pixhawk_quad_allocation(params: dict[str, NominalParams]) -> None:
    p = params["pixhawk_quad"]
    L, c = QUAD_L, QUAD_C
    eq8 = np.array([[1, 1, 1, 1], [0, L, 0, -L], [-L, 0, L, 0], [c, -c, c, -c]])  # / kF
    np.testing.assert_allclose(p.B4, eq8, rtol=0, atol=1e-9)
    np.testing.assert_allclose(p.B6[:2], 0.0, atol=1e-12)  # untilted: no horizontal force
    # SPEC §2.1: τx = (F2 − F4)L, τy = (F3 − F1)L, τz = M1 − M2 + M3 − M4
    signs = np.array([[1, 1, 1, 1], [0, 1, 0, -1], [-1, 0, 1, 0], [1, -1, 1, -1]])
    assert np.array_equal(np.sign(np.round(p.B4, 12)), signs)
    np.testing.assert_allclose(p.torque_ratio, [c, -c, c, -c], rtol=1e-15)
    assert np.all(p.ctrl_max == 5.0) and np.all(p.ctrl_min == 0.0)  # seed 002: 5 N per motor
    assert p.hover_ctrl == pytest.approx(np.full(4, 1.5328125), rel=1e-15)  # SPEC: 1.533 N


def test_tilted_hex_allocation(params: dict[str, NominalParams]) -> None:
    p = params["tilted_hex"]
    l, c, gam = HEX_L, HEX_C, HEX_GAMMA
    spin = np.sign(p.torque_ratio)
    assert np.array_equal(spin, [1, -1, 1, -1, 1, -1])  # rotor 1 clockwise, alternating
    assert np.all(spin != np.roll(spin, 1))  # adjacent rotors spin opposite ways
    np.testing.assert_allclose(np.abs(p.torque_ratio), c, rtol=1e-15)

    # rotor i at azimuth -30, -90, ..., 30 deg, l from the CoM, in the CoM plane
    az = np.radians([-30.0, -90.0, -150.0, 150.0, 90.0, 30.0])
    np.testing.assert_allclose(
        p.rotor_pos_b, l * np.stack([np.cos(az), np.sin(az), 0 * az], 1), atol=1e-12
    )
    # each axis tilted gamma about its own arm, alternately: tangential component ±sin(gamma)
    radial = np.stack([np.cos(az), np.sin(az), 0 * az], 1)
    tangent = np.stack([-np.sin(az), np.cos(az), 0 * az], 1)
    np.testing.assert_allclose(np.sum(p.rotor_axis_b * radial, 1), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.sum(p.rotor_axis_b * tangent, 1), spin * np.sin(gam), atol=1e-12)

    np.testing.assert_allclose(p.B4[0], np.cos(gam), atol=1e-12)  # Fz per newton
    # yaw: the tangential thrust's moment adds to the reaction torque (SPEC §2.2)
    yaw = spin * (l * np.sin(gam) + c * np.cos(gam))
    np.testing.assert_allclose(p.B4[3], yaw, atol=1e-12)
    assert np.all(np.abs(p.B4[3]) / c > 3)  # 4.5x the untilted |c| (l sinγ / c = 3.5)
    # roll, pitch: seed 001's B is l cosγ × pattern; the reaction torque along the tilted axis
    # adds |c| sinγ along -t_i (seed 001 neglects it, its §2.1), 0.9 % of l cosγ
    arm = l * np.cos(gam) - c * np.sin(gam)
    np.testing.assert_allclose(p.B4[1], arm * HEX_ROLL, atol=1e-12)
    np.testing.assert_allclose(p.B4[2], arm * HEX_PITCH, atol=1e-12)
    np.testing.assert_allclose(p.B4[1], l * np.cos(gam) * HEX_ROLL, rtol=1e-2)
    np.testing.assert_allclose(p.B4[2], l * np.cos(gam) * HEX_PITCH, rtol=1e-2, atol=1e-12)
    # the horizontal thrust components cancel in hover (equal thrusts)
    np.testing.assert_allclose(p.B6[:2].sum(1), 0.0, atol=1e-12)
    assert 1.9 < p.ctrl_max.sum() * np.cos(gam) / p.weight < 2.1  # thrust-to-weight ≈ 2


def test_tilted_hex_matches_paper_eq25(params: dict[str, NominalParams]) -> None:
    """Seed 001 eq. 25: K̂⁻¹ (B_4×5)⁺ after rotor 1 fails, ×10³ (rows: rotors 2-6).

    Its M_x, M_y, M_z columns (B with the 1/I factors) pin down the yaw row: signs and
    magnitude l sinγ + c cosγ. The F_z column uses a scaling the paper does not state: skipped.
    """
    p = params["tilted_hex"]
    eq25 = np.array(
        [
            [-0.179, -0.0619, -0.285],
            [-0.107, 0.0619, 0.853],
            [0.143, 0.248, -1.138],
            [0.107, -0.0619, 0.853],
            [0.0357, -0.1857, -0.285],
        ]
    )
    B = np.vstack([p.B4[1:] / p.inertia_diag[:, None], p.B4[:1]])[:, 1:]
    ours = np.linalg.pinv(B)[:, :3] / 1.91e-3 / 1e3
    # yaw column: equal to the 3-4 printed digits (signs and l sinγ + c cosγ)
    np.testing.assert_allclose(ours[:, 2], eq25[:, 2], rtol=3e-3)
    # roll, pitch columns: our arm is 0.9 % shorter than the paper's l cosγ (see the hex README)
    np.testing.assert_allclose(ours[:, :2], eq25[:, :2], rtol=1.5e-2, atol=5e-4)


def test_wrench_quad_allocation(params: dict[str, NominalParams]) -> None:
    p = params["wrench_quad"]
    np.testing.assert_array_equal(p.B4, np.eye(4))
    np.testing.assert_array_equal(p.B6[:2], 0.0)
    np.testing.assert_array_equal(p.hover_ctrl, [2.0 * G, 0.0, 0.0, 0.0])
    # seed 000 eq. 2 / Table 1: K1,2,3 = 0.010; K4 l, K5 l, K6 with l = 0.2, K4,5,6 = 0.012
    np.testing.assert_allclose(p.drag_linear, [0.010, 0.010, 0.010], rtol=1e-15)
    np.testing.assert_allclose(p.drag_angular, [0.012 * 0.2, 0.012 * 0.2, 0.012], rtol=1e-12)
    np.testing.assert_array_equal(p.drag_quadratic, 0.0)


def test_drag_numerics_present(airframe: str) -> None:
    model = _model(airframe)
    for name in ("drag_linear", "drag_quadratic", "drag_angular"):
        vals = model.numeric(name).data
        assert vals.shape == (3,) and np.all(vals >= 0)
