"""The compiled kernels of the PID baseline and the backstepping SMC equal the Python controllers.

``controllers/compiled/pid.py`` and ``controllers/compiled/backstepping.py`` re-write
``CascadedPID.compute`` and ``BacksteppingSMC.compute`` (with its ``ReconfigAllocator``) as numba
kernels over the flat arrays of ``uav_mj/control/layout.py``. Here both run side by side on
the same long input sequences (open loop: the measurements do not depend on the commands, so the
comparison is step by step on identical inputs):

* a moving reference (circle, climbing and sinking, yaw ramp across ±π), measurements around it
  with smooth errors, noise and bursts large enough to saturate the tilt, rate and integrator
  limits and the rotor commands;
* for the backstepping SMC a diagnosis stream: none at first (no bank step yet), healthy with
  estimate noise (some moves exceed the allocation's refresh tolerance), a gain fault on one
  rotor, then its failure — or a gain fault too severe for eq. 24 (the rotor is switched off).

Every output element (commands, ``desired_rpy``, telemetry) is compared at every step, to 1e-12
of max(1, |value|). Observed: the PID kernel equals bit for bit (its module docstring says why it
can); the backstepping kernel differs by round-off where numpy hands products and
pseudo-inverses to BLAS/LAPACK, ≤ 3e-14 of max(1, |value|) (the largest absolute difference,
1.1e-12, on an eq. 24 margin telemetry of −1580), and the discrete state (events, removed
rotors, yaw drop, mode, gains in use) is identical.

Controllers are built as ``uav_mj.simulation.Simulation`` builds them (the scenario's
``[controller]`` table, ``NominalParams.from_model`` of the built scene, ``ControllerContext``).
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("numba")

sys.path.insert(0, str(Path(__file__).parent))
from conftest import make_scenario

from controllers.compiled import backstepping as kb
from controllers.compiled import pid as kp
from uav_mj.control.layout import (
    A_CLASS,
    A_DIAG,
    A_EST_GAIN,
    A_ISOLATED,
    A_T,
    AUX_N,
    M_ACC,
    M_EULER,
    M_OMEGA,
    M_POS,
    M_QUAT,
    M_VEL,
    MEAS_N,
    NU_MAX,
    O_CMD,
    O_RPY,
    O_TEL,
    OUT_N,
    R_ACC,
    R_POS,
    R_VEL,
    R_YAW,
    R_YAW_ACC,
    R_YAW_RATE,
    REF_N,
    TEL_MAX,
)
from uav_mj.rotations import rpy_to_quat
from uav_mj.simulation import Simulation
from uav_mj.types import Diagnosis, Measurement, ReferenceSample

TOL = 1e-12
N_STEPS = 2000
RATE_HZ = 500.0
DT = 1.0 / RATE_HZ

_PARAMS: dict[str, object] = {}


def _controller(airframe: str, name: str, gains: dict):
    """The controller the simulation would fly for ``[controller] name, gains`` (500 Hz)."""
    sc = make_scenario(airframe, controller={"name": name, "rate_hz": RATE_HZ, "gains": gains})
    return Simulation(sc).controller


# ----------------------------------------------------------------------------------------------
# Input streams
# ----------------------------------------------------------------------------------------------


def _wrap(a):
    return np.arctan2(np.sin(a), np.cos(a))


def _streams(n: int, seed: int, *, bursts: bool = True):
    """(meas (n, MEAS_N), ref (n, REF_N)): a moving reference and measurements around it."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * DT
    ref = np.zeros((n, REF_N))
    w = 2 * math.pi / 5.0  # circle of 1 m in 5 s
    ref[:, R_POS] = np.cos(w * t)
    ref[:, R_POS + 1] = np.sin(w * t)
    ref[:, R_POS + 2] = 1.0 + 0.3 * np.sin(0.9 * t)
    ref[:, R_VEL] = -w * np.sin(w * t)
    ref[:, R_VEL + 1] = w * np.cos(w * t)
    ref[:, R_VEL + 2] = 0.27 * np.cos(0.9 * t)
    ref[:, R_ACC] = -w * w * np.cos(w * t)
    ref[:, R_ACC + 1] = -w * w * np.sin(w * t)
    ref[:, R_ACC + 2] = -0.243 * np.sin(0.9 * t)
    # yaw ramps through ±π (the wrapped errors) with a wobble
    ref[:, R_YAW] = _wrap(2.5 + 0.6 * t + 0.2 * np.sin(2 * t))
    ref[:, R_YAW_RATE] = 0.6 + 0.4 * np.cos(2 * t)
    ref[:, R_YAW_ACC] = -0.8 * np.sin(2 * t)

    meas = np.zeros((n, MEAS_N))
    err = np.stack([0.15 * np.sin(1.3 * t + k) for k in range(3)], axis=1)
    verr = np.stack([0.2 * np.cos(1.7 * t + k) for k in range(3)], axis=1)
    att = np.stack([0.02 * np.sin(2.1 * t), 0.02 * np.cos(1.9 * t), 0.03 * np.sin(0.7 * t)],
                   axis=1)
    rate = np.stack([0.05 * np.cos(2.3 * t + k) for k in range(3)], axis=1)
    rate[:, 2] += ref[:, R_YAW_RATE]
    if bursts:
        # large position errors (integrator clamps, tilt limit), far below / above the
        # reference (thrust ceiling, 0.2 g floor), attitude and rate bursts (rate limits, rotor
        # saturation) in every phase of the diagnosis stream
        for a, b, amp in ((300, 420, (2.5, -1.5, 1.2)), (1400, 1480, (-1.0, 2.0, -3.0))):
            err[a:b] += amp
        err[450:480, 2] += 12.0
        err[500:530, 2] -= 30.0
        for a, b, amp in ((540, 580, (0.6, -0.5, 1.0)), (800, 840, (0.3, -0.3, 0.3)),
                          (1300, 1350, (-0.4, 0.3, -2.0)), (1700, 1720, (0.3, 0.5, 0.5))):
            att[a:b] += amp
        for a, b, amp in ((590, 620, (4.0, -3.0, 6.0)), (1800, 1830, (-5.0, 5.0, -8.0))):
            rate[a:b] += amp
    meas[:, M_POS : M_POS + 3] = (ref[:, R_POS : R_POS + 3] + err
                                  + 0.003 * rng.standard_normal((n, 3)))
    meas[:, M_VEL : M_VEL + 3] = (ref[:, R_VEL : R_VEL + 3] + verr
                                  + 0.01 * rng.standard_normal((n, 3)))
    # the attitude flies the reference's acceleration (seed 002 eq. 28), errors on top
    acc = ref[:, R_ACC : R_ACC + 3]
    cy, sy = np.cos(ref[:, R_YAW]), np.sin(ref[:, R_YAW])
    gz = acc[:, 2] + 9.81
    eul = att + 0.002 * rng.standard_normal((n, 3))
    eul[:, 0] += np.arcsin((acc[:, 0] * sy - acc[:, 1] * cy) / np.linalg.norm(
        np.stack([acc[:, 0], acc[:, 1], gz], axis=1), axis=1))
    eul[:, 1] += np.arctan2(acc[:, 0] * cy + acc[:, 1] * sy, gz)
    eul[:, 2] = _wrap(ref[:, R_YAW] + eul[:, 2])
    meas[:, M_EULER : M_EULER + 3] = eul
    meas[:, M_OMEGA : M_OMEGA + 3] = rate + 0.005 * rng.standard_normal((n, 3))
    meas[:, M_ACC : M_ACC + 3] = [0.0, 0.0, 9.81]
    meas[:, M_ACC : M_ACC + 3] += 0.05 * rng.standard_normal((n, 3))
    for k in range(n):
        meas[k, M_QUAT : M_QUAT + 4] = rpy_to_quat(*eul[k])
    return meas, ref


def _diag_stream(n: int, nu: int, seed: int, *, rotor: int, g_fault: float, nan: bool = False):
    """aux (n, AUX_N): no diagnosis, healthy, gain fault on ``rotor``, failure of ``rotor``."""
    rng = np.random.default_rng(seed)
    aux = np.zeros((n, AUX_N))
    aux[:, A_T] = np.arange(n) * DT
    k0, k1, k2 = 100, 600, 1200
    est = np.ones((n, nu)) + 2e-3 * rng.standard_normal((n, nu))
    cls = np.zeros((n, nu))
    for k in range(k0 + 50, k1, 150):  # estimate moves beyond the refresh tolerance
        est[k:, k % nu] += 0.01
    ramp = np.clip((np.arange(n) - k1) / 100.0, 0.0, 1.0)
    est[:, rotor] += (g_fault - 1.0) * ramp
    cls[(np.arange(n) >= k1) & (1.0 - est[:, rotor] >= 0.15), rotor] = 1
    est[k2:, rotor] = 0.02 + 3e-3 * rng.standard_normal(n - k2)
    cls[k2:, rotor] = 2
    if nan:
        # a NaN estimate on a healthy rotor (numpy-semantics path: allocation kept), then on
        # the removed rotor while another estimate moves (rebuild through that path)
        other = (rotor + 2) % nu
        est[1500:1510, other] = np.nan
        est[1600:1605, rotor] = np.nan
        est[1600:, (rotor + 1) % nu] -= 0.05
    aux[:, A_EST_GAIN : A_EST_GAIN + nu] = est
    aux[:, A_CLASS : A_CLASS + nu] = cls
    aux[:, A_ISOLATED] = np.where(cls.max(axis=1) > 0, rotor, -1)
    aux[:k0, A_DIAG] = 0.0
    aux[k0:, A_DIAG] = 1.0
    aux[:k0, A_EST_GAIN : A_CLASS + nu] = 0.0
    return aux


# ----------------------------------------------------------------------------------------------
# Side-by-side runner
# ----------------------------------------------------------------------------------------------


def _py_objects(meas_row, ref_row, aux_row, nu, m: Measurement, r: ReferenceSample):
    m.t = float(aux_row[A_T])
    m.pos_w[:] = meas_row[M_POS : M_POS + 3]
    m.vel_w[:] = meas_row[M_VEL : M_VEL + 3]
    m.quat_wxyz[:] = meas_row[M_QUAT : M_QUAT + 4]
    m.euler_rpy[:] = meas_row[M_EULER : M_EULER + 3]
    m.omega_b[:] = meas_row[M_OMEGA : M_OMEGA + 3]
    m.acc_b[:] = meas_row[M_ACC : M_ACC + 3]
    r.pos_w[:] = ref_row[R_POS : R_POS + 3]
    r.vel_w[:] = ref_row[R_VEL : R_VEL + 3]
    r.acc_w[:] = ref_row[R_ACC : R_ACC + 3]
    r.yaw = float(ref_row[R_YAW])
    r.yaw_rate = float(ref_row[R_YAW_RATE])
    r.yaw_acc = float(ref_row[R_YAW_ACC])
    if aux_row[A_DIAG] == 0.0:
        return None
    return Diagnosis(aux_row[A_EST_GAIN : A_EST_GAIN + nu].copy(),
                     aux_row[A_CLASS : A_CLASS + nu].astype(int), int(aux_row[A_ISOLATED]))


def _run(ctrl, kernel, meas, ref, aux, n_cmd: int, P=None, S=None):
    """Fly both over the stream; returns (python rows, kernel rows, P, S), rows
    [cmd, desired_rpy, telemetry] per step."""
    if P is None:
        P, S = kernel.pack(ctrl)
    n_tel = len(ctrl.telemetry_names)
    m, r = Measurement(), ReferenceSample()
    out = np.zeros(OUT_N)
    py = np.empty((len(meas), n_cmd + 3 + n_tel))
    kn = np.empty_like(py)
    for k in range(len(meas)):
        diag = _py_objects(meas[k], ref[k], aux[k], n_cmd, m, r)
        u = ctrl.compute(float(aux[k, A_T]), m, r, diag)
        py[k, :n_cmd] = u
        py[k, n_cmd : n_cmd + 3] = ctrl.desired_rpy
        py[k, n_cmd + 3 :] = ctrl.telemetry
        kernel.step(P, S, meas[k], ref[k], aux[k], out)
        kn[k, :n_cmd] = out[O_CMD : O_CMD + n_cmd]
        kn[k, n_cmd : n_cmd + 3] = out[O_RPY : O_RPY + 3]
        kn[k, n_cmd + 3 :] = out[O_TEL : O_TEL + n_tel]
    return py, kn, P, S


def _assert_equal(py, kn, label=""):
    both_nan = np.isnan(py) & np.isnan(kn)
    bad = ~both_nan & ~(np.abs(kn - py) <= TOL * np.maximum(1.0, np.abs(py)))
    if bad.any():
        k, j = np.argwhere(bad)[0]
        raise AssertionError(f"{label}: first mismatch at step {k}, column {j}: "
                             f"python {py[k, j]!r}, kernel {kn[k, j]!r} "
                             f"({int(bad.sum())} elements differ)")


def test_layout_sizes():
    assert kp.P_N > 0 and kp.S_N == 6
    assert TEL_MAX >= 10 and OUT_N == O_TEL + TEL_MAX
    assert kb.S_N > kb.S_EV and kb.P_N == kb.P_RJB + 2 * NU_MAX * NU_MAX


# ----------------------------------------------------------------------------------------------
# PID
# ----------------------------------------------------------------------------------------------

PID_GAINS = {
    "default": {},
    # everything limiting: tight tilt and rate limits, a wide integration zone and small clamps
    "tight": {"max_tilt_deg": 12.0, "max_rate": 1.0, "i_pos_zone": 5.0, "i_pos_limit": 0.3,
              "i_rate_limit": 0.5, "ki_rate": [80.0, 80.0, 40.0]},
    # no integral action (the gate and the clamp with zero gains), stiff attitude
    "no_integral": {"ki_pos": [0.0, 0.0, 0.0], "ki_rate": [0.0, 0.0, 0.0],
                    "kp_att": [20.0, 20.0, 10.0]},
}


@pytest.mark.parametrize("airframe", ["pixhawk_quad", "tilted_hex", "wrench_quad"])
@pytest.mark.parametrize("gains", list(PID_GAINS))
def test_pid_kernel_equals_python(airframe, gains):
    ctrl = _controller(airframe, "pid", PID_GAINS[gains])
    assert ctrl.output == "wrench"
    meas, ref = _streams(N_STEPS, seed=len(airframe))
    aux = np.zeros((N_STEPS, AUX_N))
    aux[:, A_T] = np.arange(N_STEPS) * DT
    py, kn, _, S = _run(ctrl, kp, meas, ref, aux, 4)
    _assert_equal(py, kn, f"pid {airframe} {gains}")
    np.testing.assert_array_equal(S[kp.S_I_POS : kp.S_I_POS + 3], ctrl.i_pos)
    np.testing.assert_array_equal(S[kp.S_I_RATE : kp.S_I_RATE + 3], ctrl.i_rate)
    # the stream reaches the limits it is meant to
    assert (py[:, 0] == ctrl.f_max).any()  # thrust ceiling
    assert (py[:, 9] + ctrl.grav < 0.2 * ctrl.grav).any()  # the 0.2 g floor
    rates = py[:, 10:13]
    assert (np.abs(rates) >= ctrl.g.max_rate - 1e-12).any()


def test_pid_reset_and_pack():
    ctrl = _controller("tilted_hex", "pid", {})
    P0, S0 = kp.pack(ctrl)
    meas, ref = _streams(300, seed=3)
    aux = np.zeros((300, AUX_N))
    aux[:, A_T] = np.arange(300) * DT
    py1, _, _, S = _run(ctrl, kp, meas, ref, aux, 4)
    assert np.any(S != S0)
    ctrl.reset()
    P1, S1 = kp.pack(ctrl)
    np.testing.assert_array_equal(P1, P0)
    np.testing.assert_array_equal(S1, S0)
    py2, kn2, _, _ = _run(ctrl, kp, meas, ref, aux, 4)
    np.testing.assert_array_equal(py2, py1)
    _assert_equal(py2, kn2, "pid after reset")
    # unpack: a kernel flight written back into the Python object, which then continues it
    ctrl.reset()
    P, S = kp.pack(ctrl)
    out = np.zeros(OUT_N)
    for k in range(200):
        kp.step(P, S, meas[k], ref[k], aux[k], out)
    kp.unpack(ctrl, S, out)
    np.testing.assert_array_equal(kp.pack(ctrl)[1], S)
    np.testing.assert_array_equal(ctrl.telemetry, out[O_TEL : O_TEL + 6])
    py3, kn3, _, _ = _run(ctrl, kp, meas[200:], ref[200:], aux[200:], 4, P, S)
    np.testing.assert_array_equal(py3, py1[200:])
    _assert_equal(py3, kn3, "pid after unpack")
    with pytest.raises(TypeError):
        kp.pack(_controller("tilted_hex", "backstepping_smc", {}))


# ----------------------------------------------------------------------------------------------
# Backstepping SMC with reconfiguration
# ----------------------------------------------------------------------------------------------

#: airframe, gains, diagnosis (rotor, its estimated gain in the fault, NaN estimates), the first
#: event expected ("removed": at the reported failure; "switched off": by eq. 24 before it)
BSMC_CASES = {
    "hex_failure": ("tilted_hex", {}, (0, 0.6, False), "removed"),
    "hex_failure_damped": ("tilted_hex", {"yaw_rate_damping": 3.0}, (0, 0.6, False), "removed"),
    "hex_failure_nominal": ("tilted_hex", {"reconfigure": False}, (0, 0.6, False), None),
    "hex_failure_damped_nominal": ("tilted_hex", {"reconfigure": False, "yaw_rate_damping": 3.0},
                                   (0, 0.6, False), None),
    "hex_eq24": ("tilted_hex", {}, (3, 0.2, False), "switched off"),
    "hex_eq24_damped": ("tilted_hex", {"yaw_rate_damping": 3.0}, (3, 0.2, False),
                        "switched off"),
    "hex_eq24_paper": ("tilted_hex", {"weighting": "paper"}, (1, 0.2, False), "switched off"),
    "hex_paper_damped_nan": ("tilted_hex", {"weighting": "paper", "yaw_rate_damping": 2.0},
                             (4, 0.5, True), "switched off"),
    "hex_sgn_no_deriv": ("tilted_hex", {"boundary": 0.0, "deriv_tau": 0.0, "ki_pos": [0, 0, 0],
                                        "yaw_rate_damping": 1.0}, (2, 0.7, False), "removed"),
    "quad_failure_damped": ("pixhawk_quad", {"yaw_rate_damping": 3.0}, (1, 0.6, False),
                            "removed"),
}


def _bsmc_run(case: str):
    airframe, gains, (rotor, g_fault, nan), _ = BSMC_CASES[case]
    ctrl = _controller(airframe, "backstepping_smc", gains)
    nu = ctrl.p.nu
    meas, ref = _streams(N_STEPS, seed=7)
    aux = _diag_stream(N_STEPS, nu, seed=11, rotor=rotor, g_fault=g_fault, nan=nan)
    py, kn, P, S = _run(ctrl, kb, meas, ref, aux, nu)
    return ctrl, py, kn, P, S


@pytest.mark.parametrize("case", list(BSMC_CASES))
def test_backstepping_kernel_equals_python(case):
    ctrl, py, kn, _, S = _bsmc_run(case)
    _assert_equal(py, kn, case)
    al = ctrl.alloc
    nu = al.nu
    # the discrete state agrees exactly
    assert kb.events(S) == ctrl.events == kb.events(kb.pack(ctrl)[1])
    np.testing.assert_array_equal(S[kb.S_ACTIVE : kb.S_ACTIVE + nu], al.active)
    assert S[kb.S_FAILED : kb.S_FAILED + int(S[kb.S_NFAILED])].tolist() == al.failed
    assert bool(S[kb.S_YAWDROP]) == al.yaw_dropped and S[kb.S_MODE] == al.mode_index
    assert S[kb.S_FRAME_ANGLE] == al.frame_angle
    np.testing.assert_array_equal(S[kb.S_USED : kb.S_USED + nu], al._used_gain)
    _assert_equal(S[None, kb.S_EQUIV : kb.S_EQUIV + nu], al.equiv_gain[None], "equiv_gain")
    _assert_equal(S[None, [kb.S_XI, kb.S_YAWFRAC]], np.array([[al.xi_hat, al.yaw_fraction]]),
                  "xi, yaw_fraction")
    # the sequence did what it is meant to exercise
    _, _, (rotor, _, _), first_event = BSMC_CASES[case]
    modes = py[:, nu + 3 + 9]
    xi = py[:, nu + 3 + 7]
    assert (xi > 0).any() and (xi == 0).any()  # saturated and unsaturated steps
    if ctrl.gains.reconfigure:
        assert {0, 1, 3} <= set(modes.tolist()), set(modes.tolist())
        assert al.yaw_dropped and al.failed == [rotor]
        assert ctrl.events[0][1].startswith(f"rotor{rotor + 1} {first_event}")
    else:
        assert set(modes.tolist()) == {0.0} and not ctrl.events


def test_backstepping_reset_and_pack_mid_flight():
    """pack after reset() reproduces a fresh controller; pack mid-flight continues the flight."""
    airframe, gains, (rotor, g_fault, _), _ = BSMC_CASES["hex_failure_damped"]
    fresh = _controller(airframe, "backstepping_smc", gains)
    P0, S0 = kb.pack(fresh)
    ctrl = _controller(airframe, "backstepping_smc", gains)
    meas, ref = _streams(N_STEPS, seed=7)
    aux = _diag_stream(N_STEPS, ctrl.p.nu, seed=11, rotor=rotor, g_fault=g_fault)
    nu = ctrl.p.nu
    # fly the Python controller into yaw-dropped mode, pack it, continue both side by side
    kmid = 1500
    _run(ctrl, kb, meas[:kmid], ref[:kmid], aux[:kmid], nu)
    assert ctrl.alloc.yaw_dropped and ctrl.events
    P, S = kb.pack(ctrl)
    np.testing.assert_array_equal(P, P0)
    assert kb.events(S) == ctrl.events
    py, kn, _, _ = _run(ctrl, kb, meas[kmid:], ref[kmid:], aux[kmid:], nu, P, S)
    _assert_equal(py, kn, "continued after pack")
    # reset: the packed state is the fresh one, and the flight repeats
    ctrl.reset()
    P1, S1 = kb.pack(ctrl)
    np.testing.assert_array_equal(P1, P0)
    np.testing.assert_array_equal(S1, S0)
    assert kb.events(S1) == [] and S1[kb.S_MODE] == 0.0
    py1, kn1, _, _ = _run(ctrl, kb, meas[:600], ref[:600], aux[:600], nu)
    py2, _, _, _ = _run(fresh, kb, meas[:600], ref[:600], aux[:600], nu)
    np.testing.assert_array_equal(py1, py2)
    _assert_equal(py1, kn1, "after reset")
    with pytest.raises(TypeError):
        kb.pack(_controller("tilted_hex", "pid", {}))


def test_backstepping_all_rotors_failed():
    """Every rotor reported failed at once: six removals in one step, empty allocation."""
    ctrl = _controller("tilted_hex", "backstepping_smc", {"yaw_rate_damping": 1.0})
    meas, ref = _streams(20, seed=5, bursts=False)
    aux = np.zeros((20, AUX_N))
    aux[:, A_T] = np.arange(20) * DT
    aux[5:, A_DIAG] = 1.0
    aux[5:, A_CLASS : A_CLASS + 6] = 2
    py, kn, _, S = _run(ctrl, kb, meas, ref, aux, 6)
    _assert_equal(py, kn, "all failed")
    assert kb.events(S) == ctrl.events and len(ctrl.events) == 6
    assert math.isinf(S[kb.S_COND]) and (py[5:, :6] == 0.0).all()


def test_backstepping_unpack_after_a_kernel_flight():
    """The kernel flies into yaw-dropped mode; unpack() makes the Python controller read (events,
    mode, state) and continue as if it had flown."""
    airframe, gains, (rotor, g_fault, _), _ = BSMC_CASES["hex_failure_damped"]
    ctrl = _controller(airframe, "backstepping_smc", gains)
    nu = ctrl.p.nu
    meas, ref = _streams(N_STEPS, seed=7)
    aux = _diag_stream(N_STEPS, nu, seed=11, rotor=rotor, g_fault=g_fault)
    P, S = kb.pack(ctrl)
    out = np.zeros(OUT_N)
    kmid = 1500
    for k in range(kmid):
        kb.step(P, S, meas[k], ref[k], aux[k], out)
    kb.unpack(ctrl, S, out)
    text = f"rotor{rotor + 1} removed (failure); yaw dropped"
    assert ctrl.events == kb.events(S) == [(1200 * DT, text)]
    assert ctrl.alloc.mode == "yaw_dropped" and ctrl.alloc.failed == [rotor]
    np.testing.assert_array_equal(ctrl.telemetry, out[O_TEL : O_TEL + len(ctrl.telemetry)])
    _, S2 = kb.pack(ctrl)
    _assert_equal(S2[None], S[None], "pack(unpack(S))")
    py, kn, _, _ = _run(ctrl, kb, meas[kmid:], ref[kmid:], aux[kmid:], nu, P, S)
    _assert_equal(py, kn, "continued after unpack")
