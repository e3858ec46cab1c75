"""The generic allocator: exact when feasible, yaw first to go on saturation."""

from __future__ import annotations

import mujoco
import numpy as np

from uav_mj.allocation import PseudoInverseAllocator
from uav_mj.params import NominalParams
from uav_mj.paths import airframe_xml


def _params(name):
    return NominalParams.from_model(mujoco.MjModel.from_xml_path(str(airframe_xml(name))))


def test_feasible_wrench_is_reproduced_exactly_on_quad_and_hex():
    for name in ("pixhawk_quad", "tilted_hex"):
        p = _params(name)
        a = PseudoInverseAllocator(p.B4, p.ctrl_min, p.ctrl_max)
        w = np.array([p.weight * 1.1, 0.02, -0.03, 0.01])
        u = a.allocate(w)
        np.testing.assert_allclose(p.B4 @ u, w, atol=1e-12)


def test_saturation_gives_up_yaw_before_roll_pitch_and_thrust():
    p = _params("pixhawk_quad")
    a = PseudoInverseAllocator(p.B4, p.ctrl_min, p.ctrl_max)
    w = np.array([p.weight, 0.05, 0.0, 0.2])  # 0.2 N·m of yaw is far beyond what 5 N rotors give
    u = a.allocate(w)
    achieved = p.B4 @ u
    assert (u >= p.ctrl_min - 1e-12).all() and (u <= p.ctrl_max + 1e-12).all()
    np.testing.assert_allclose(achieved[:3], w[:3], atol=1e-12)
    assert 0 < achieved[3] < w[3]


def test_fault_aware_allocation_compensates_a_known_loss_and_bias():
    p = _params("tilted_hex")
    a = PseudoInverseAllocator(p.B4, p.ctrl_min, p.ctrl_max)
    g = np.array([1.0, 1.0, 0.7, 1.0, 1.0, 1.0])
    b = np.array([0.0, 0.5, 0.0, 0.0, 0.0, 0.0])
    a.set_effectiveness(g, b)
    w = np.array([p.weight, 0.3, -0.2, 0.1])
    u = a.allocate(w)
    np.testing.assert_allclose(p.B4 @ (g * u + b), w, atol=1e-10)


def test_removed_rotor_gets_zero_and_the_rest_still_allocate():
    p = _params("tilted_hex")
    a = PseudoInverseAllocator(p.B4, p.ctrl_min, p.ctrl_max)
    a.remove(0)
    a.drop_axis("yaw")
    w = np.array([p.weight, 0.2, 0.1, 0.0])
    u = a.allocate(w)
    assert u[0] == 0.0
    np.testing.assert_allclose((p.B4 @ u)[:3], w[:3], atol=1e-10)


def test_wrench_benchmark_allocation_is_the_identity():
    p = _params("wrench_quad")
    a = PseudoInverseAllocator(p.B4, p.ctrl_min, p.ctrl_max)
    w = np.array([19.62, 0.5, -0.4, 0.3])
    np.testing.assert_allclose(a.allocate(w), w, atol=1e-12)


def test_random_wrenches_stay_within_limits_and_are_exact_where_no_limit_binds():
    # the allocation law on its own terms: B (g ∘ u) + B b = w whenever no command is at a
    # limit (a yaw scaled back leaves the saturating actuator on its limit), and every command
    # within [u_min, u_max] always
    rng = np.random.default_rng(1)
    for name in ("pixhawk_quad", "tilted_hex"):
        p = _params(name)
        a = PseudoInverseAllocator(p.B4, p.ctrl_min, p.ctrl_max)
        g, b = rng.uniform(0.5, 1.0, p.nu), rng.uniform(-0.2, 0.2, p.nu)
        a.set_effectiveness(g, b)
        scale = np.array([p.weight, 0.3, 0.3, 0.2]) * (1 if name == "pixhawk_quad" else 20)
        inside = 0
        for _ in range(500):
            w = rng.uniform(-1, 1, 4) * scale + np.array([p.weight, 0, 0, 0])
            u = a.allocate(w)
            assert (u >= p.ctrl_min).all() and (u <= p.ctrl_max).all()
            if ((u > p.ctrl_min + 1e-9) & (u < p.ctrl_max - 1e-9)).all():
                inside += 1
                np.testing.assert_allclose(p.B4 @ (g * u + b), w, atol=1e-9)
        assert 5 <= inside <= 495  # both regimes were exercised


def test_the_rebuilt_inverse_is_a_right_inverse_of_the_believed_effectiveness():
    # after a gain change the pseudo-inverse is rebuilt in flight: (B diag g) P = I (full rank)
    p = _params("tilted_hex")
    a = PseudoInverseAllocator(p.B4, p.ctrl_min, p.ctrl_max)
    g = np.array([1.0, 0.6, 1.0, 1.0, 0.3, 1.0])
    a.set_effectiveness(g)
    np.testing.assert_allclose((p.B4 * g) @ a.P, np.eye(4), atol=1e-12)
    a.reset()
    np.testing.assert_array_equal(a.P, np.linalg.pinv(p.B4))  # nominal again
    assert (a.gain == 1.0).all()


def test_a_changing_bias_is_compensated_every_step():
    p = _params("pixhawk_quad")
    a = PseudoInverseAllocator(p.B4, p.ctrl_min, p.ctrl_max)
    w = np.array([p.weight, 0.01, 0.0, 0.0])
    for b in (0.1, -0.2, 0.3):
        bias = np.array([b, 0.0, 0.0, 0.0])
        a.set_effectiveness(np.ones(4), bias)
        np.testing.assert_allclose(p.B4 @ (a.allocate(w) + bias), w, atol=1e-12)
