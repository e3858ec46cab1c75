"""The PID baseline and the backstepping SMC, each one law (``controllers/pid.py``,
``controllers/backstepping.py``), on long open-loop input sequences (the measurements do not
depend on the commands):

* a moving reference (circle, climbing and sinking, yaw ramp across ±π), measurements around it
  with smooth errors, noise and bursts large enough to saturate the tilt, rate and integrator
  limits and the rotor commands;
* for the backstepping SMC a diagnosis stream: none at first (no bank step yet), healthy with
  estimate noise (some moves exceed the allocation's refresh tolerance), a gain fault on one
  rotor, then its failure — or a gain fault too severe for eq. 24 (the rotor is switched off).

What is checked: the sequences reach the limits and the reconfiguration steps they are meant to
(modes, removal, yaw drop, eq. 24 switch-off, events), ``reset()`` restores the packed state and
repeats a flight bit for bit, and a kernel state flown elsewhere (the compiled callback's) is
taken over by ``unpack`` so that ``compute`` continues that flight bit for bit.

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

from controllers import backstepping as kb
from controllers import pid as kp
from controllers import reconfig_law as kl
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

N_STEPS = 2000
RATE_HZ = 500.0
DT = 1.0 / RATE_HZ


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




def _fly(ctrl, meas, ref, aux, n_cmd: int) -> np.ndarray:
    """``compute`` over the stream; rows [cmd, desired_rpy, telemetry] per step."""
    n_tel = len(ctrl.telemetry_names)
    m, r = Measurement(), ReferenceSample()
    rows = np.empty((len(meas), n_cmd + 3 + n_tel))
    for k in range(len(meas)):
        diag = _py_objects(meas[k], ref[k], aux[k], n_cmd, m, r)
        u = ctrl.compute(float(aux[k, A_T]), m, r, diag)
        rows[k, :n_cmd] = u
        rows[k, n_cmd : n_cmd + 3] = ctrl.desired_rpy
        rows[k, n_cmd + 3 :] = ctrl.telemetry
    return rows


def _kernel_fly(kernel, P, S, meas, ref, aux, n_cmd: int,
                n_tel: int) -> tuple[np.ndarray, np.ndarray]:
    """The module's ``step`` over the stream on arrays of our own (as the compiled callback
    holds them); returns (rows as :func:`_fly`'s, the last ``out``)."""
    out = np.zeros(OUT_N)
    rows = np.empty((len(meas), n_cmd + 3 + n_tel))
    for k in range(len(meas)):
        kernel.step(P, S, meas[k], ref[k], aux[k], out)
        rows[k, :n_cmd] = out[O_CMD : O_CMD + n_cmd]
        rows[k, n_cmd : n_cmd + 3] = out[O_RPY : O_RPY + 3]
        rows[k, n_cmd + 3 :] = out[O_TEL : O_TEL + n_tel]
    return rows, out


def test_layout_sizes():
    # the position DOB's state (3) and parameters (2) come after the original blocks
    assert kp.P_N > 0 and kp.S_DOB == 6 and kp.S_N == kp.S_DOB + 3
    assert TEL_MAX >= 10 and OUT_N == O_TEL + TEL_MAX
    assert kb.S_N > kb.S_EV and kb.P_DOB == kb.P_BLAT + 2 * NU_MAX
    assert kb.P_N == kb.P_DOB + 2
    # the backstepping law's vectors start with the allocation's blocks (controllers/reconfig_law)
    assert kb.P_DT == kl.P_ALLOC_N == kl.P_RJB + 2 * NU_MAX * NU_MAX
    assert kb.S_INTEG == kl.S_ALLOC_N == kl.S_COND + 1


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
def test_pid_reaches_its_limits_and_respects_them(airframe, gains):
    ctrl = _controller(airframe, "pid", PID_GAINS[gains])
    assert ctrl.output == "wrench"
    g = ctrl.g
    meas, ref = _streams(N_STEPS, seed=len(airframe))
    aux = np.zeros((N_STEPS, AUX_N))
    aux[:, A_T] = np.arange(N_STEPS) * DT
    rows = _fly(ctrl, meas, ref, aux, 4)
    assert np.isfinite(rows).all()
    # the stream reaches the limits it is meant to
    assert (rows[:, 0] == ctrl.f_max).any()  # thrust ceiling
    assert (rows[:, 9] + ctrl.grav < 0.2 * ctrl.grav).any()  # the 0.2 g floor
    rates = rows[:, 10:13]
    assert (np.abs(rates) >= g.max_rate - 1e-12).any()
    # ... and stays within them: thrust, body-rate demands (pitch, yaw: roll adds the yaw
    # coupling −sin θ ψ̇_r after its limit), the integrators' clamps
    assert (rows[:, 0] >= 0.0).all() and (rows[:, 0] <= ctrl.f_max).all()
    assert (np.abs(rates[:, 1:]) <= g.max_rate).all()
    assert max(map(abs, ctrl.i_pos)) <= g.i_pos_limit
    assert max(map(abs, ctrl.i_rate)) <= g.i_rate_limit
    # the tilt limit: the horizontal demand within tan(max_tilt) of the vertical one
    tilt = np.degrees(np.arctan2(np.hypot(rows[:, 7], rows[:, 8]),
                                 np.maximum(rows[:, 9] + ctrl.grav, 0.2 * ctrl.grav)))
    assert tilt.max() <= g.max_tilt_deg + 1e-9 and tilt.max() > g.max_tilt_deg - 1e-6
    if gains == "no_integral":
        assert ctrl.i_pos == [0.0, 0.0, 0.0] and ctrl.i_rate == [0.0, 0.0, 0.0]


def test_pid_reset_and_unpack():
    ctrl = _controller("tilted_hex", "pid", {})
    P0, S0 = kp.pack(ctrl)
    np.testing.assert_array_equal(ctrl._S, S0)
    meas, ref = _streams(300, seed=3)
    aux = np.zeros((300, AUX_N))
    aux[:, A_T] = np.arange(300) * DT
    rows1 = _fly(ctrl, meas, ref, aux, 4)
    assert np.any(ctrl._S != S0) and ctrl.i_pos != [0.0, 0.0, 0.0]
    ctrl.reset()
    P1, S1 = kp.pack(ctrl)
    np.testing.assert_array_equal(P1, P0)
    np.testing.assert_array_equal(S1, S0)
    np.testing.assert_array_equal(ctrl._S, S0)
    np.testing.assert_array_equal(_fly(ctrl, meas, ref, aux, 4), rows1)
    # unpack: a kernel flight on arrays of its own (the compiled callback's) taken over by the
    # controller, which then continues it
    ctrl.reset()
    P, S = kp.pack(ctrl)
    kn, out = _kernel_fly(kp, P, S, meas[:200], ref[:200], aux[:200], 4, 6)
    np.testing.assert_array_equal(kn, rows1[:200])
    kp.unpack(ctrl, S, out)
    assert ctrl.i_pos == S[kp.S_I_POS : kp.S_I_POS + 3].tolist()
    assert ctrl.i_rate == S[kp.S_I_RATE : kp.S_I_RATE + 3].tolist()
    np.testing.assert_array_equal(ctrl.telemetry, out[O_TEL : O_TEL + 6])
    np.testing.assert_array_equal(ctrl.desired_rpy, out[O_RPY : O_RPY + 3])
    np.testing.assert_array_equal(_fly(ctrl, meas[200:], ref[200:], aux[200:], 4), rows1[200:])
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


def _bsmc_streams(case: str, ctrl):
    _, _, (rotor, g_fault, nan), _ = BSMC_CASES[case]
    meas, ref = _streams(N_STEPS, seed=7)
    aux = _diag_stream(N_STEPS, ctrl.p.nu, seed=11, rotor=rotor, g_fault=g_fault, nan=nan)
    return meas, ref, aux


@pytest.mark.parametrize("case", list(BSMC_CASES))
def test_backstepping_sequence_reconfigures_as_meant(case):
    airframe, gains, (rotor, _, _), first_event = BSMC_CASES[case]
    ctrl = _controller(airframe, "backstepping_smc", gains)
    nu = ctrl.p.nu
    meas, ref, aux = _bsmc_streams(case, ctrl)
    rows = _fly(ctrl, meas, ref, aux, nu)
    al = ctrl.alloc
    S = ctrl._S
    # the handle and the events read the law's state
    assert ctrl.events == kb.events(S)
    assert al.failed == S[kl.S_FAILED : kl.S_FAILED + int(S[kl.S_NFAILED])].tolist()
    assert al.mode_index == rows[-1, nu + 3 + 9] and al.xi_hat == S[kl.S_XI]
    # commands within the limits; removed rotors at ctrl_min
    lo, hi = al.ctrl_min, al.ctrl_max
    assert ((rows[:, :nu] >= lo) & (rows[:, :nu] <= hi)).all()
    for i in al.failed:
        assert rows[-1, i] == lo[i]
    # the sequence did what it is meant to exercise
    modes = rows[:, nu + 3 + 9]
    xi = rows[:, nu + 3 + 7]
    assert (xi > 0).any() and (xi == 0).any()  # saturated and unsaturated steps
    if ctrl.gains.reconfigure:
        assert {0, 1, 3} <= set(modes.tolist()), set(modes.tolist())
        assert al.yaw_dropped and al.failed == [rotor] and al.mode == "yaw_dropped"
        assert not al.active[rotor] and al.active.sum() == nu - 1
        assert ctrl.events[0][1].startswith(f"rotor{rotor + 1} {first_event}")
        assert ctrl.events[0][1].endswith("; yaw dropped") and len(ctrl.events) == 1
        # the frame of eq. 27 lies on the removed rotor's arm
        pos = ctrl.p.rotor_pos_b[rotor]
        assert al.frame_angle == pytest.approx(math.atan2(pos[1], pos[0]), abs=1e-12)
    else:
        assert set(modes.tolist()) == {0.0} and not ctrl.events and al.mode == "nominal"


def test_backstepping_reset_repeats_the_flight():
    """reset() restores the packed state of a fresh controller; the flight then repeats."""
    case = "hex_failure_damped"
    airframe, gains, _, _ = BSMC_CASES[case]
    fresh = _controller(airframe, "backstepping_smc", gains)
    P0, S0 = kb.pack(fresh)
    np.testing.assert_array_equal(fresh._S, S0)
    ctrl = _controller(airframe, "backstepping_smc", gains)
    nu = ctrl.p.nu
    meas, ref, aux = _bsmc_streams(case, ctrl)
    kmid = 1500
    rows = _fly(ctrl, meas[:kmid], ref[:kmid], aux[:kmid], nu)
    assert ctrl.alloc.yaw_dropped and ctrl.events
    ctrl.reset()
    P1, S1 = kb.pack(ctrl)
    np.testing.assert_array_equal(P1, P0)
    np.testing.assert_array_equal(S1, S0)
    np.testing.assert_array_equal(ctrl._S, S0)
    assert ctrl.events == [] and ctrl.alloc.mode == "nominal" and ctrl.alloc.failed == []
    np.testing.assert_array_equal(_fly(ctrl, meas[:kmid], ref[:kmid], aux[:kmid], nu), rows)
    np.testing.assert_array_equal(_fly(fresh, meas[:kmid], ref[:kmid], aux[:kmid], nu), rows)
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
    rows = _fly(ctrl, meas, ref, aux, 6)
    assert len(ctrl.events) == 6 and {e[0] for e in ctrl.events} == {5 * DT}
    assert ctrl.events[0][1] == "rotor1 removed (failure); yaw dropped"
    assert all(e[1].endswith("(failure)") for e in ctrl.events[1:])
    assert math.isinf(ctrl.alloc.cond_att) and (rows[5:, :6] == 0.0).all()
    assert (rows[:5, :6] > 0.0).all()
    # nothing left to saturate: ξ̂ = 0, eq. 24 holds with its margin ‖Hα‖ (two channels)
    assert (rows[5:, 6 + 3 + 7] == 0.0).all()
    assert (rows[5:, 6 + 3 + 8] == kb.pack(ctrl)[0][kb.P_HA2]).all()


def test_backstepping_unpack_after_a_kernel_flight():
    """The kernel flies into yaw-dropped mode on arrays of its own (as the compiled callback
    does); unpack() makes the controller read it (events, mode, state) and continue it."""
    case = "hex_failure_damped"
    airframe, gains, (rotor, _, _), _ = BSMC_CASES[case]
    ref_ctrl = _controller(airframe, "backstepping_smc", gains)
    nu = ref_ctrl.p.nu
    meas, ref, aux = _bsmc_streams(case, ref_ctrl)
    rows = _fly(ref_ctrl, meas, ref, aux, nu)  # the uninterrupted flight
    ctrl = _controller(airframe, "backstepping_smc", gains)
    P, S = kb.pack(ctrl)
    kmid = 1500
    n_tel = len(ctrl.telemetry_names)
    kn, out = _kernel_fly(kb, P, S, meas[:kmid], ref[:kmid], aux[:kmid], nu, n_tel)
    np.testing.assert_array_equal(kn, rows[:kmid])
    assert ctrl.events == [] and ctrl.alloc.mode == "nominal"  # not yet taken over
    kb.unpack(ctrl, S, out)
    text = f"rotor{rotor + 1} removed (failure); yaw dropped"
    assert ctrl.events == kb.events(S) == [(1200 * DT, text)]
    assert ctrl.alloc.mode == "yaw_dropped" and ctrl.alloc.failed == [rotor]
    np.testing.assert_array_equal(ctrl.telemetry, out[O_TEL : O_TEL + n_tel])
    np.testing.assert_array_equal(_fly(ctrl, meas[kmid:], ref[kmid:], aux[kmid:], nu),
                                  rows[kmid:])
