"""MuJoCo's rigid-body physics against the equations of SPEC §1, integrated independently."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from uav_mj.params import NominalParams
from uav_mj.paths import airframe_xml
from uav_mj.rotations import quat_to_rpy


def _newton_euler(t, x, m, g, I, U):
    """SPEC §1: translational eq. 4, rotational eq. 7, ZYX kinematics η̇ = T(η) ω."""
    _, _, _, vx, vy, vz, phi, th, psi, p, q, r = x
    UF, tx, ty, tz = U
    cf, sf, ct, st, cp, sp = (
        math.cos(phi),
        math.sin(phi),
        math.cos(th),
        math.sin(th),
        math.cos(psi),
        math.sin(psi),
    )
    ax = (cf * st * cp + sf * sp) * UF / m
    ay = (cf * st * sp - sf * cp) * UF / m
    az = -g + cf * ct * UF / m
    Ixx, Iyy, Izz = I
    pd = q * r * (Iyy - Izz) / Ixx + tx / Ixx
    qd = p * r * (Izz - Ixx) / Iyy + ty / Iyy
    rd = p * q * (Ixx - Iyy) / Izz + tz / Izz
    phid = p + (q * sf + r * cf) * math.tan(th)
    thd = q * cf - r * sf
    psid = (q * sf + r * cf) / ct
    return [vx, vy, vz, ax, ay, az, phid, thd, psid, pd, qd, rd]


@pytest.mark.parametrize("integrator", ["implicitfast", "RK4"])
def test_quad_matches_newton_euler_with_constant_thrusts(integrator):
    model = mujoco.MjModel.from_xml_path(str(airframe_xml("pixhawk_quad")))
    model.opt.integrator = getattr(mujoco.mjtIntegrator, f"mjINT_{integrator.upper()}")
    p = NominalParams.from_model(model)
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("hover").id)
    # constant, unequal thrusts: climb plus a slow roll/pitch/yaw drift
    u = p.hover_ctrl * 1.05 + np.array([0.004, 0.010, -0.002, -0.006])
    data.ctrl[:] = u
    data.act[:] = u  # motor filter at steady state: the applied thrust is constant from t = 0
    U = p.B4 @ u
    T = 1.0
    n = round(T / model.opt.timestep)
    traj = []
    for _ in range(n):
        mujoco.mj_step(model, data)
        traj.append((data.time, data.qpos[:3].copy(), quat_to_rpy(data.qpos[3:7])))
    x0 = [0, 0, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0]
    sol = solve_ivp(
        _newton_euler,
        (0, T),
        x0,
        args=(p.mass, p.gravity, np.diag(p.inertia), U),
        rtol=1e-11,
        atol=1e-12,
        dense_output=True,
    )
    t_end, pos, rpy = traj[-1]
    ref = sol.sol(t_end)
    # the motion is macroscopic (tens of cm, tens of degrees), so this is not a trivial match
    assert abs(ref[2] - 1.0) > 0.1 and np.degrees(np.abs(ref[6:9])).max() > 5
    # implicitfast is first order: O(dt) global error (measured 7.5e-4 m, 4.5e-4 rad) on these
    # ~0.4 m, ~26° excursions; RK4 matches to ~1e-12
    tol_pos, tol_ang = (2e-3, 2e-3) if integrator == "implicitfast" else (1e-9, 1e-9)
    np.testing.assert_allclose(pos, ref[0:3], atol=tol_pos)
    np.testing.assert_allclose(rpy, ref[6:9], atol=tol_ang)


def test_free_fall_follows_half_g_t_squared():
    model = mujoco.MjModel.from_xml_path(str(airframe_xml("tilted_hex")))
    model.opt.integrator = mujoco.mjtIntegrator.mjINT_RK4
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("hover").id)
    data.ctrl[:] = 0.0
    data.act[:] = 0.0
    z0 = data.qpos[2]
    for _ in range(500):
        mujoco.mj_step(model, data)
    t = data.time
    assert abs((z0 - data.qpos[2]) - 0.5 * 9.81 * t * t) < 1e-9


def test_vectorised_euler_equals_the_scalar_conversion():
    from uav_mj.rotations import quat_to_rpy, quat_to_rpy_array, rpy_to_quat

    rng = np.random.default_rng(0)
    angles = rng.uniform([-3, -1.5, -3], [3, 1.5, 3], size=(200, 3))
    q = np.array([rpy_to_quat(*a) for a in angles])
    np.testing.assert_allclose(quat_to_rpy_array(q), angles, atol=1e-12)
    # numpy and math round differently in the last bit
    np.testing.assert_allclose(quat_to_rpy_array(q), [quat_to_rpy(x) for x in q], atol=1e-15)
