"""Unit tests of seed 001's reconfiguring allocation and backstepping SMC (no MuJoCo).

The analytic plant, airframes and sensor noise are those of ``test_observer_unit.py`` (gyro
σ = 0.005 rad/s, accelerometer σ = 0.05 m/s², 2 kHz rigid-body integration, 500 Hz control).
The allocation is the backstepping law's own (``controllers/reconfig_law.py``, written once as
``@njit`` functions that ``controllers/backstepping.py`` calls); ``ReconfigAllocator`` calls
those functions on a state of its own, and the closed-loop tests fly the law through
``BacksteppingSMC.compute``.
"""

from __future__ import annotations

import ast
import math
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from test_observer_unit import AnalyticPlant, hex_params, quad_params

from controllers.backstepping import BacksteppingSMC, BacksteppingSMCGains
from controllers.observers.ekf_bank import EKFBank, EKFBankGains
from controllers.reconfig import ReconfigAllocator, stability_criterion
from controllers.reconfig_law import P_ALLOC_N, S_ALLOC_N
from uav_mj.control.controller import Controller, ControllerContext
from uav_mj.control.observer import ObserverBank
from uav_mj.control.registry import controller_class, observer_class
from uav_mj.rotations import rpy_to_quat
from uav_mj.types import Diagnosis, ReferenceSample

pytestmark = pytest.mark.unit

DT = 0.002


def _wrenches(params, rng, n=20):
    """Feasible-looking wrenches around hover: thrust ±20 %, torques ±10 % of the arm torque."""
    mg = params.mass * params.gravity
    tau = 0.1 * mg * np.abs(params.rotor_pos_b[:, 0]).max() / params.nu
    for _ in range(n):
        yield np.array([mg * (1 + 0.2 * rng.uniform(-1, 1)),
                        *(tau * rng.uniform(-1, 1, 3))])


# ----------------------------------------------------------------------------------------------
# Allocation
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("make", [hex_params, quad_params])
@pytest.mark.parametrize("weighting", ["scaled", "paper"])
def test_healthy_allocation_reproduces_the_wrench(make, weighting):
    P = make()
    al = ReconfigAllocator(P, weighting=weighting)
    assert al.mode == "nominal"
    for w in _wrenches(P, np.random.default_rng(0)):
        u = al.allocate(w)
        assert al.xi_hat == 0.0  # nothing saturated
        np.testing.assert_allclose(P.B4 @ u, w, rtol=0, atol=1e-9 * w[0])


@pytest.mark.parametrize("weighting", ["scaled", "paper"])
@pytest.mark.parametrize("i", range(6))
def test_gain_fault_allocation_achieves_the_command_with_true_gains(weighting, i):
    """Eq. 22: with rotor i at 0.7 (estimated exactly), B4 diag(g) u equals the demand."""
    P = hex_params()
    g = np.ones(6)
    g[i] = 0.7
    al = ReconfigAllocator(P, weighting=weighting)
    al.set_gains(g)
    assert al.mode == "gain_fault"
    for w in _wrenches(P, np.random.default_rng(i)):
        u = al.allocate(w)
        np.testing.assert_allclose(P.B4 @ (g * u), w, rtol=0, atol=1e-9 * w[0])
        # the nominal-gain allocation would miss it
        assert np.linalg.norm(P.B4 @ (g * (np.linalg.pinv(P.B4) @ w)) - w) > 0.1
    # the two weightings differ in how they load the weak rotor
    u_scaled = ReconfigAllocator(P, "scaled")
    u_scaled.set_gains(g)
    u_paper = ReconfigAllocator(P, "paper")
    u_paper.set_gains(g)
    w = np.array([P.mass * P.gravity, 0, 0, 0])
    assert u_scaled.allocate(w)[i] < u_paper.allocate(w)[i]


def test_rotor1_failure_leaves_rotor4_at_zero_and_drops_yaw():
    P = hex_params()
    mg = P.mass * P.gravity
    # eq. 25: the 4×5 solution at hover gives rotor 4 (opposite rotor 1) zero thrust
    act = [1, 2, 3, 4, 5]
    u45 = np.linalg.pinv(P.B4[:, act]) @ np.array([mg, 0, 0, 0])
    assert abs(u45[2]) < 1e-9 * mg
    np.testing.assert_allclose(np.delete(u45, 2), mg / (4 * math.cos(math.radians(10))),
                               rtol=1e-9)
    # ... and rotor 4's thrust is linear in the yaw demand: one sign of yaw makes it negative
    pinv45 = np.linalg.pinv(P.B4[:, act])
    u4_plus = (pinv45 @ np.array([mg, 0, 0, 0.3]))[2]
    u4_minus = (pinv45 @ np.array([mg, 0, 0, -0.3]))[2]
    assert min(u4_plus, u4_minus) < -0.1 and math.isclose(u4_plus, -u4_minus)

    al = ReconfigAllocator(P)
    dropped = al.fail(0)
    assert dropped and al.mode == "yaw_dropped" and al.failed == [0]
    assert math.isclose(al.frame_angle, math.radians(-30.0))
    rng = np.random.default_rng(5)
    for w in _wrenches(P, rng):
        u = al.allocate(w)
        assert u[0] == 0.0
        ach = P.B4 @ u
        np.testing.assert_allclose(ach[:3], w[:3], rtol=0, atol=1e-9 * mg)  # Fz, τx, τy exact
    # eq. 27: in the failed-arm frame the roll/pitch rows have the paper's B̄₃ₓ₅ pattern
    l_cg = 0.45 * math.cos(math.radians(10))
    rows = (al.rotation() @ P.B4[1:3])[:, act] / l_cg
    s3 = math.sqrt(3) / 2
    np.testing.assert_allclose(rows[0], [-s3, -s3, 0, s3, s3], atol=0.01)
    np.testing.assert_allclose(rows[1], [-0.5, 0.5, 1.0, 0.5, -0.5], atol=0.01)
    # the frame rotation is orthogonal: same minimum-norm solution as the unrotated rows
    w = next(_wrenches(P, rng))
    u_unrot = np.linalg.pinv(P.B4[:3, act]) @ w[:3]
    np.testing.assert_allclose(al.allocate(w)[act], u_unrot, atol=1e-9 * mg)


def test_quad_failure_drops_yaw():
    P = quad_params()
    al = ReconfigAllocator(P)
    assert al.fail(2)  # three rotors cannot hold four rows
    assert al.mode == "yaw_dropped" and math.isclose(abs(al.frame_angle), math.pi)


def test_saturation_equivalent_gain_eq23():
    P = hex_params()
    al = ReconfigAllocator(P, weighting="paper")
    g = np.ones(6)
    g[0] = 0.4
    al.set_gains(g)
    u = al.allocate(np.array([P.mass * P.gravity, 0, 0, 0]))
    # eq. 22 as printed asks rotor 1 for 12.45/0.4 = 31 N > 25 N: it saturates
    assert u[0] == P.ctrl_max[0] and al.u_cmd[0] > P.ctrl_max[0]
    assert math.isclose(al.equiv_gain[0], 0.4 * P.ctrl_max[0] / al.u_cmd[0])
    assert math.isclose(al.xi_hat, 1 - P.ctrl_max[0] / al.u_cmd[0])
    np.testing.assert_allclose(al.equiv_gain[1:], 1.0)


def test_eq24_criterion_function():
    B = np.diag([2.0, 2.0, 0.5])
    assert stability_criterion(B, 0.0, 0.1, 100.0)[0]  # no mismatch: always satisfied
    ok, lhs, rhs = stability_criterion(B, 0.5, 1.0, 1.0)
    assert not ok and math.isclose(rhs, 4.0 * 0.5 * 1.0) and lhs == 1.0


# ----------------------------------------------------------------------------------------------
# Closed loop on the analytic plant
# ----------------------------------------------------------------------------------------------


def _fly(P, T, gain_fn=None, diag_fn=None, bank=None, quat0=None, gains=None, ref=None, seed=0):
    plant = AnalyticPlant(P, dt_ctrl=DT, gain_fn=gain_fn, seed=seed, quat0=quat0)
    ctrl = BacksteppingSMC(ControllerContext(params=P, dt=DT), gains or BacksteppingSMCGains())
    ref = ref or ReferenceSample()
    u = np.array(P.hover_ctrl)
    meas = plant.meas
    rows = []
    for k in range(round(T / DT)):
        t = k * DT
        diag = bank.step(t, meas, u) if bank is not None else (diag_fn(t) if diag_fn else None)
        u = ctrl.compute(t, meas, ref, diag)
        rows.append((t, *meas.euler_rpy, *meas.pos_w))
        meas = plant.step(u)
    return np.array(rows), ctrl


@pytest.mark.parametrize("make", [hex_params, quad_params])
def test_backstepping_smc_stabilises_hover(make):
    P = make()
    L, ctrl = _fly(P, 3.0, quat0=rpy_to_quat(0.1, -0.1, 0.5))
    last = L[L[:, 0] > 2.5]
    assert np.abs(last[:, 4:7]).max() < 0.05, "hover within 5 cm"
    assert np.degrees(np.abs(last[:, 1:3])).max() < 1.0
    assert np.degrees(np.abs(last[:, 3])).max() < 2.0
    assert ctrl.alloc.mode == "nominal" and ctrl.events == []
    assert ctrl.telemetry.shape == (len(ctrl.telemetry_names),)


def _failure_at(rotor, t0, nu=6):
    def gains(t):
        g = np.ones(nu)
        if t >= t0:
            g[rotor] = 0.0
        return g

    return gains


def test_one_rotor_failed_roll_pitch_bounded_with_yaw_dropped():
    """Rotor 1 fails at 1.0 s, reported failed 50 ms later: |φ|, |θ| < 8°, position < 0.3 m."""
    P = hex_params()

    def diag(t):
        g, c = np.ones(6), np.zeros(6, dtype=int)
        if t >= 1.05:
            g[0], c[0] = 0.0, 2
        return Diagnosis(g, c, 0 if t >= 1.05 else -1)

    L, ctrl = _fly(P, 4.0, gain_fn=_failure_at(0, 1.0), diag_fn=diag)
    after = L[L[:, 0] >= 1.0]
    assert ctrl.alloc.mode == "yaw_dropped"
    assert np.degrees(np.abs(after[:, 1:3])).max() < 8.0  # 3.4° measured
    assert np.abs(after[:, 4:7]).max() < 0.3
    # yaw is free: the craft spins up (no yaw torque balance without rotor 4 at zero)
    assert abs(np.unwrap(after[:, 3])[-1] - after[0, 3]) > 1.0
    assert ctrl.events[0][1] == "rotor1 removed (failure); yaw dropped"


def test_eq24_switches_a_too_severe_gain_fault_off():
    """ĝ1 = 0.2 (gain-fault class): the allocation saturates, eq. 24 fails → rotor 1 off."""
    P = hex_params()
    g1 = 0.2

    def gains(t):
        g = np.ones(6)
        g[0] = g1
        return g

    def diag(t):
        g, c = np.ones(6), np.zeros(6, dtype=int)
        g[0], c[0] = g1, 1
        return Diagnosis(g, c, 0)

    L, ctrl = _fly(P, 1.5, gain_fn=gains, diag_fn=diag, quat0=rpy_to_quat(0.05, 0.0, 0.0))
    texts = [e[1] for e in ctrl.events]
    assert any(t.startswith("rotor1 switched off (eq. 24 failed") for t in texts)
    assert ctrl.alloc.failed == [0] and ctrl.alloc.mode == "yaw_dropped"
    assert np.degrees(np.abs(L[L[:, 0] > 1.0, 1:3])).max() < 10.0

    # a mild gain fault (ĝ1 = 0.7) is accommodated by re-allocation, never switched off
    g1 = 0.7
    L, ctrl = _fly(P, 3.0, gain_fn=gains, diag_fn=diag, quat0=rpy_to_quat(0.05, 0.0, 0.0))
    assert ctrl.events == [] and ctrl.alloc.mode == "gain_fault"
    # the uneven thrusts leave a lateral tilt force that the position integral removes slowly
    assert np.abs(L[L[:, 0] > 2.5, 4:7]).max() < 0.05


def test_closed_loop_with_bank_rotor5_failure():
    """Bank in the loop (seed 001 Fig. 10 analogue): rotor 5 fails at 1 s."""
    P = hex_params()
    bank = EKFBank(P, EKFBankGains(), DT)
    L, ctrl = _fly(P, 3.0, gain_fn=_failure_at(4, 1.0), bank=bank)
    assert [e[1].split(",")[0] for e in bank.events] == ["rotor5: failure"]
    assert bank.events[0][0] - 1.0 < 0.3
    assert ctrl.alloc.mode == "yaw_dropped" and ctrl.alloc.failed == [4]
    after = L[L[:, 0] >= 1.0]
    assert np.degrees(np.abs(after[:, 1:3])).max() < 20.0  # 10.5° measured (paper: 12°)
    assert np.degrees(np.abs(L[L[:, 0] > 2.5, 1:3])).max() < 5.0
    assert np.abs(after[:, 6]).max() < 0.5


def test_reconfigure_false_ignores_the_diagnosis():
    P = hex_params()
    ctrl = BacksteppingSMC(ControllerContext(params=P, dt=DT),
                           BacksteppingSMCGains(reconfigure=False))
    plant = AnalyticPlant(P, noise=False)
    g, c = np.ones(6), np.zeros(6, dtype=int)
    g[2], c[2] = 0.5, 1
    u = ctrl.compute(0.0, plant.meas, ReferenceSample(), Diagnosis(g, c, 2))
    assert ctrl.alloc.mode == "nominal"
    u0 = BacksteppingSMC(ControllerContext(params=P, dt=DT)).compute(
        0.0, plant.meas, ReferenceSample(), None)
    np.testing.assert_allclose(u, u0)


def test_registry_protocols_and_errors():
    assert controller_class("backstepping_smc") is BacksteppingSMC
    assert observer_class("ekf_bank") is EKFBank
    P = hex_params()
    assert isinstance(EKFBank(P, EKFBankGains(), DT), ObserverBank)
    assert isinstance(BacksteppingSMC(ControllerContext(params=P, dt=DT)), Controller)
    assert BacksteppingSMC.output == "actuators" and EKFBank.name == "ekf_bank"
    with pytest.raises(ValueError, match="weighting must be"):
        ReconfigAllocator(hex_params(), weighting="ls")
    with pytest.raises(ValueError, match="unknown key"):
        BacksteppingSMCGains.from_dict({"kp": 1})
    with pytest.raises(ValueError, match="max_tilt"):
        BacksteppingSMCGains(max_tilt=2.0)
    al = ReconfigAllocator(hex_params())
    with pytest.raises(ValueError, match="rotor index"):
        al.fail(6)
    with pytest.raises(ValueError, match="shape"):
        al.set_gains(np.ones(4))


# ----------------------------------------------------------------------------------------------
# Additions (seed 001 issue 5): yaw as a secondary objective once dropped, trim allocation
# ----------------------------------------------------------------------------------------------


def test_yaw_secondary_keeps_the_three_rows_and_respects_the_limits():
    """With yaw dropped, ``yaw_secondary`` adds yaw torque only in the null space of
    [Fz, τ_roll, τ_pitch], scaled back (λ ≤ 1) so that no command leaves its limits."""
    P = hex_params()
    mg = P.mass * P.gravity
    plain, sec = ReconfigAllocator(P), ReconfigAllocator(P, yaw_secondary=True)
    for al in (plain, sec):
        assert al.fail(4) and al.mode == "yaw_dropped"
    rng = np.random.default_rng(11)
    reached = 0
    for w in _wrenches(P, rng, n=40):
        w[3] = rng.uniform(-1.0, 1.0)  # N·m, a yaw-rate damping demand
        u0, u = plain.allocate(w), sec.allocate(w)
        assert u[4] == 0.0 and u0[4] == 0.0
        np.testing.assert_allclose(P.B4[:3] @ u, P.B4[:3] @ u0, atol=1e-9 * mg)
        assert (u >= P.ctrl_min - 1e-12).all() and (u <= P.ctrl_max + 1e-12).all()
        tz0, tz = P.B4[3] @ u0, P.B4[3] @ u
        # never further from the demand than without it; exactly on it when λ = 1
        assert abs(tz - w[3]) <= abs(tz0 - w[3]) + 1e-12
        if sec.yaw_fraction == 1.0:
            reached += 1
            assert tz == pytest.approx(w[3], abs=1e-9)
    assert 0 < reached < 40  # some demands are reachable, some only partly (rotor 2 near 0)
    # healthy or gain-fault modes are untouched by the option
    a, b = ReconfigAllocator(P), ReconfigAllocator(P, yaw_secondary=True)
    w = np.array([mg, 0.3, -0.2, 0.1])
    np.testing.assert_array_equal(a.allocate(w), b.allocate(w))


def test_trim_allocation_is_the_weight_only_command_and_stateless():
    P = hex_params()
    al = ReconfigAllocator(P)
    g = np.ones(6)
    g[5] = 0.6
    al.set_gains(g)
    mg = P.mass * P.gravity
    u_w = al.allocate(np.array([mg, 0.5, -0.3, 0.2]))
    u_t = al.trim_allocation(mg)
    np.testing.assert_allclose(P.B4 @ (g * u_t), [mg, 0, 0, 0], atol=1e-9 * mg)
    np.testing.assert_array_equal(al.u, u_w)  # state of the last allocation unchanged


def test_yaw_rate_damping_stops_the_spin_up_after_a_failure():
    """Rotor 1 fails at 1 s, reported 50 ms later (as in the yaw-dropped test above): with
    ``yaw_rate_damping`` the yaw rate stays small while roll and pitch are held as well."""
    P = hex_params()

    def diag(t):
        g, c = np.ones(6), np.zeros(6, dtype=int)
        if t >= 1.05:
            g[0], c[0] = 0.0, 2
        return Diagnosis(g, c, 0 if t >= 1.05 else -1)

    L0, _ = _fly(P, 4.0, gain_fn=_failure_at(0, 1.0), diag_fn=diag)
    L1, c1 = _fly(P, 4.0, gain_fn=_failure_at(0, 1.0), diag_fn=diag,
                  gains=BacksteppingSMCGains(yaw_rate_damping=3.0))
    assert c1.alloc.mode == "yaw_dropped" and c1.alloc.yaw_secondary
    drift0 = abs(np.unwrap(L0[:, 3])[-1] - L0[L0[:, 0] >= 1.0][0, 3])
    drift1 = abs(np.unwrap(L1[:, 3])[-1] - L1[L1[:, 0] >= 1.0][0, 3])
    assert drift1 < 0.5 * drift0, (drift0, drift1)
    after = L1[L1[:, 0] >= 1.0]
    assert np.degrees(np.abs(after[:, 1:3])).max() < 8.0
    # the slow spin no longer averages the tilted rotors' lateral force out: 0.36 m drift
    assert np.abs(after[:, 4:7]).max() < 0.5
    with pytest.raises(ValueError, match="yaw_rate_damping"):
        BacksteppingSMCGains(yaw_rate_damping=-1.0)


def _imported_modules(path: Path) -> set[str]:
    """Every module a file imports, at the top or inside a function (a lazy import counts)."""
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
    return names


def test_the_allocation_does_not_import_the_controller():
    """Data flows one way: the allocation law (``reconfig_law``) and its handle (``reconfig``)
    import nothing of the backstepping controller, which imports them; the handle does not reach
    into the law's module through the controller either."""
    root = Path(__file__).resolve().parents[1] / "controllers"
    law = _imported_modules(root / "reconfig_law.py")
    handle = _imported_modules(root / "reconfig.py")
    assert not {m for m in law | handle if m.startswith("controllers.backstepping")}
    assert "controllers.reconfig" not in law
    assert "controllers.reconfig_law" in _imported_modules(root / "backstepping.py")


@pytest.mark.parametrize("make", [hex_params, quad_params])
def test_the_allocators_vectors_are_the_first_slots_of_the_controllers(make):
    """A stand-alone allocator packs only the allocation's slots, and the controller's vectors
    start with exactly those values: one layout, the controller's slots after it."""
    P = make()
    ctrl = BacksteppingSMC(ControllerContext(params=P, dt=DT))
    alone = ReconfigAllocator(P)
    assert alone._P.shape == (P_ALLOC_N,) and alone._S.shape == (S_ALLOC_N,)
    assert ctrl._P.size > P_ALLOC_N and ctrl._S.size > S_ALLOC_N
    assert ctrl._P[:P_ALLOC_N].tobytes() == alone._P.tobytes()
    assert ctrl._S0[:S_ALLOC_N].tobytes() == alone._S.tobytes()


def test_in_flight_pseudo_inverse_and_condition_number_match_the_svd():
    # the rebuild's closed forms (Cholesky of A Aᵀ, eigenvalues of B Bᵀ) against LAPACK's SVD
    # on degraded hex and quad allocation matrices, with rotors removed; and the SVD fallback
    # where A has lost rank
    from uav_mj.linalg import cond_wide, pinv_wide

    rng = np.random.default_rng(4)
    for p in (hex_params(), quad_params()):
        B4 = np.asarray(p.B4, dtype=float)
        JB = np.linalg.inv(np.asarray(p.inertia, dtype=float)) @ B4[1:]
        nu = B4.shape[1]
        for _ in range(20):
            g = rng.uniform(0.3, 1.0, nu)
            act = np.ones(nu, dtype=bool)
            if nu == 6 and rng.random() < 0.5:
                act[rng.integers(nu)] = False
            for rows in ((0, 1, 2, 3), (0, 1, 2)):
                A = B4[np.ix_(rows, act)] * g[act]
                M = pinv_wide(A, len(rows), int(act.sum()))
                ref = np.linalg.pinv(A)
                assert np.allclose(M, ref, rtol=1e-11, atol=1e-13 * np.abs(ref).max())
                # and it is an exact right inverse of a full-row-rank A
                assert np.allclose(A @ M, np.eye(len(rows)), atol=1e-12)
            for kk in (3, 2):
                Bt = JB[:kk][:, act] * g[act]
                sv = np.linalg.svd(Bt, compute_uv=False)
                assert cond_wide(Bt, kk, int(act.sum())) == pytest.approx(sv[0] / sv[-1],
                                                                           rel=1e-9)
    # rank 2 in 3 rows: the SVD's pseudo-inverse, and an infinite condition number
    A = np.array([[1.0, 1.0, 1.0, 1.0], [1.0, -1.0, 1.0, -1.0], [2.0, 0.0, 2.0, 0.0]])
    assert np.allclose(pinv_wide(A, 3, 4), np.linalg.pinv(A), atol=1e-14)
    assert cond_wide(A, 3, 4) > 1e12
