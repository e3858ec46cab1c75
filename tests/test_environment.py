"""Disturbances, wind and drag: the applied external wrench equals the documented model."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from tests.conftest import make_scenario
from uav_mj.simulation import Simulation


def _sim(**tables):
    sim = Simulation(make_scenario("tilted_hex", **tables))
    sim.reset()
    return sim


def test_seed000_accel_disturbance_enters_as_mass_times_d():
    sim = _sim(
        disturbances=[
            {"kind": "accel", "axis": "z", "profile": {"kind": "step", "t0": 1.0, "value": 5.0}}
        ]
    )
    sim.env.apply(0.5)
    assert sim.data.xfrc_applied[sim.body, 2] == pytest.approx(0.0, abs=1e-12)
    sim.env.apply(1.0)
    assert sim.data.xfrc_applied[sim.body, 2] == pytest.approx(sim.params.mass * 5.0, rel=1e-14)
    np.testing.assert_allclose(sim.env.disturbance(1.0), [5.0, 0, 0, 0])


def test_body_torque_disturbance_is_rotated_to_world():
    sim = _sim(
        initial={"rpy": [0.0, 0.0, np.pi / 2]},
        disturbances=[{"kind": "ang_accel", "axis": "x", "profile": 2.0}],
    )
    sim.env.apply(0.0)
    # body x points along world y at yaw 90°
    tw = sim.data.xfrc_applied[sim.body, 3:]
    np.testing.assert_allclose(tw, [0.0, sim.params.inertia[0, 0] * 2.0, 0.0], atol=1e-12)


def test_quadratic_drag_against_air_relative_velocity():
    sim = _sim(wind={"mean_w": [3.0, 0.0, 0.0]})
    sim.data.qvel[:] = 0.0
    mujoco.mj_forward(sim.model, sim.data)
    sim.env.apply(0.0)
    # hovering level in 3 m/s wind: air moves at +3 m/s past the body → force along +x
    dq = sim.params.drag_quadratic[0]
    assert dq > 0
    np.testing.assert_allclose(sim.data.xfrc_applied[sim.body, :3], [dq * 9.0, 0, 0], atol=1e-12)


def test_gusts_have_the_stated_std_and_are_seeded():
    sc = make_scenario(
        "tilted_hex", sim={"duration_s": 20.0}, wind={"gust_std": 0.4, "gust_tau_s": 0.5}
    )
    sim = Simulation(sc)
    sim.reset()
    w = []
    for k in range(20000):
        sim.env.apply(k * 1e-3)
        w.append(sim.env.wind_w[:2].copy())
    w = np.array(w)
    # 20 s of a 0.5 s-correlated process: ~40 independent samples per axis, pooled over x and y
    assert 0.25 < w.std() < 0.55
    assert np.all(w[:, :] != 0.0)


def test_wind_pushes_the_hex_downwind_and_pid_recovers():
    sc = make_scenario(
        "tilted_hex",
        sim={"duration_s": 8.0},
        initial={"pos_w": [0.0, 0.0, 1.0]},
        reference={"kind": "hover", "pos_w": [0.0, 0.0, 1.0]},
        wind={"mean_w": [4.0, 0.0, 0.0]},
    )
    tr = Simulation(sc).run().trace
    # it leans into the wind: drag along +x is countered by tilting the thrust towards −x, which
    # is a negative pitch (x thrust component cφ sθ cψ, seed 002 eq. 4)
    assert tr["euler_rpy"][-1, 1] < -0.005
    assert np.linalg.norm(tr["pos_w"][-1] - [0, 0, 1]) < 0.05


def test_drag_of_a_tilted_body_in_wind_is_the_documented_law():
    # F_w = R F_b, F_b = −(D_lin ∘ v_r + D_quad ∘ |v_r| ∘ v_r), v_r = Rᵀ (v − w);
    # τ_w = R (−D_ang ∘ ω_b): at a non-trivial attitude, velocity, wind and body rate
    from uav_mj.rotations import rpy_to_quat

    sim = _sim(wind={"mean_w": [2.0, -1.0, 0.5]})
    d = sim.data
    d.qpos[3:7] = rpy_to_quat(0.3, -0.2, 1.1)
    d.qvel[:] = [1.0, 0.5, -0.3, 0.4, -0.7, 0.2]
    mujoco.mj_forward(sim.model, d)
    sim.env.apply(0.0)
    R = d.xmat[sim.body].reshape(3, 3)
    vr = R.T @ (d.qvel[:3] - [2.0, -1.0, 0.5])
    Dl, Dq, Da = sim.params.drag_linear, sim.params.drag_quadratic, sim.params.drag_angular
    assert np.any(Dq > 0) and np.any(Da > 0)
    f = R @ -(Dl * vr + Dq * np.abs(vr) * vr)
    tau = R @ -(Da * d.qvel[3:6])
    np.testing.assert_allclose(d.xfrc_applied[sim.body, :3], f, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(d.xfrc_applied[sim.body, 3:], tau, rtol=1e-12, atol=1e-14)
    np.testing.assert_array_equal(sim.env.wind_w, [2.0, -1.0, 0.5])


def test_gust_process_has_the_stated_std_and_correlation_time():
    # g_k+1 = a g_k + b n_k, a = exp(−dt/τ), b = σ √(1 − a²): stationary std σ and lag-one
    # autocorrelation a, checked on 400 000 steps of the function both callbacks run
    from uav_mj.environment import E_A, E_B, E_VERT, ENVP_N, gust_step

    sigma, tau, dt = 0.4, 0.05, 1e-3
    P = np.zeros(ENVP_N)
    P[E_A] = np.exp(-dt / tau)
    P[E_B] = sigma * np.sqrt(1 - P[E_A] ** 2)
    P[E_VERT] = 1.0
    noise = np.random.default_rng(4).standard_normal(3 * 400_000)
    g = np.random.default_rng(5).standard_normal(3) * sigma
    out = np.empty((400_000, 3))
    for k in range(400_000):
        gust_step(P, g, noise, k)
        out[k] = g
    # 400 s of a 0.05 s-correlated process: ~4000 independent samples per axis
    np.testing.assert_allclose(out.std(axis=0), sigma, rtol=0.05)
    lag1 = [np.corrcoef(out[:-1, i], out[1:, i])[0, 1] for i in range(3)]
    np.testing.assert_allclose(lag1, P[E_A], atol=2e-3)
