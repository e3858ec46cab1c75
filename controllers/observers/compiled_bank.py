"""One whole :meth:`EKFBank.step <controllers.observers.ekf_bank.EKFBank.step>` as a numba function.

The compiled flight path (``uav_mj/control/layout.py``) runs the control callback as a
numba ``cfunc``, so the observer bank must step without any Python. :func:`step` does one
complete ``EKFBank.step(t, meas, thrust_cmd)`` with the semantics of the bank's ``"numba"``
backend, allocation-free, on two flat float64 arrays built by :func:`pack`:

``P`` (parameters, constant for the flight) and ``S`` (every mutable quantity, plus scratch).

What is mirrored, in the Python bank's order (so that results are bit for bit equal):

1. ``MotorLag.advance6``: the lag state starts at the first command; period-mean and end thrust.
2. ``t < t_start − 1e-9``: nothing else (nominal diagnosis); the first step at or after
   ``t_start`` only initialises the filters from the measurement (``EKFBank.start``).
3. The drag specific force (``_kernel.drag_specific_force_into``) when the bank models drag.
4. ``_kernel.filter_step_into`` (the code of the bank's own numba backend, with its work
   matrices in ``S``'s scratch region), with the every-8th-step divergence guards.
5. The observability gate (``_kernel.observable_into``) when ``min_excitation > 0``.
6. ``FaultDecision._update_kernel``: ``_kernel.decision_accumulate`` (mirrored on the ``S``
   layout, whose flags are floats; its exact once-per-window re-sum is
   ``_kernel.pairwise_sum_into`` with the stacks in ``S``), then the rare
   ``_transitions`` (classification with hysteresis, isolation gate, confirmation time,
   sequential acceptance, bands, ``base``, ``isolated``), which stay in Python in the bank.
7. ``EKFBank._apply_changes``: each class change is recorded as an event and, for a rotor newly
   declared faulty, the other filters are re-based.
8. The outputs: ``Diagnosis`` into ``diag_out``, ``EKFBank.telemetry`` into ``tel_out``.

Not mirrored (never read by a step): the bank's Φ̄ buffer (written by the kernel, read by nobody),
``FaultDecision.prob`` (only ``probabilities()`` writes it).

Events. ``EKFBank.events`` holds strings; here each class change is a record of ``EV_REC``
floats (t, rotor index, old class, new class, β̂ as reported) in a ring of ``event_capacity``
records. Once it is full further changes are counted (``S[S_EV_LOST]``), not stored.
:func:`events_from_state` formats the records into the bank's exact strings.

Layout (all offsets are indices into the float64 arrays; integers and flags are stored as
floats; per-rotor regions are ``NU_MAX`` long, of which the first ``nu`` are used; matrices are
row-major, ``x`` as (nu, 7), the covariances as (nu, 7, 7), ``Cbase`` as (6, nu))

P (``P_N`` floats)
    ====================  ======  ============================================================
    P_NU                  1       number of rotors nu (≤ NU_MAX)
    P_DT                  1       bank period, s
    P_T_START             1       ``gains.t_start``
    P_USE_DRAG            1       1: the bank adds the drag specific force (``bank._use_drag``)
    P_MASS                1       ``model.mass``
    P_DRAG_LIN/QUAD       3 + 3   ``model.drag_lin``, ``model.drag_quad``
    P_USE_GATE            1       1: observability gate on (``min_excitation > 0``)
    P_WINDOW              1       ``gains.window``, s
    P_G0                  1       ``gains.g0``
    P_SQS                 1       √S
    P_Q2                  1       ``q_thrust_rel²``
    P_GAIN_LO/HI          1 + 1   ``gains.gain_bounds``
    P_PGAIN_MAX           1       ``gains.p_gain_max``
    P_N_WINDOW            1       window length N in samples (``decision.n_window``)
    P_N_DELTA2            1       N δ²
    P_LAM                 1       log-likelihood forgetting factor λ
    P_DEV_CAP             1       cap of νᵀS⁻¹ν + ln|S| (the log-likelihood floor)
    P_G_ALL_HEALTHY       1       1 − (β_gain + h): above it nothing can change while healthy
    P_BETA_GAIN/FAIL      1 + 1   class thresholds
    P_HYST                1       hysteresis
    P_CONFIRM             1       ``confirm_time``
    P_P0_GAIN             1       ``p0_gain`` (re-basing)
    P_EV_CAP              1       event capacity (records)
    P_S_BUF               1       offset of the window buffer in S (after the events)
    P_S_LEN               1       len(S)
    P_P0                  7       diagonal of the initial covariance
    P_DECAY, P_MEANF      NU_MAX  motor-lag factors (``MotorLag.decay``, ``mean_factor``)
    P_THRUST_MIN          NU_MAX  gate thresholds, N (``min_excitation`` × hover thrust)
    P_CBASE               6·NU_MAX  ``bank._Cbase`` (6, nu)
    P_GSTACK              81      ``bank._Gstack`` (3, 27)
    P_A0, P_A0S           9 + 9   ``bank._A0``, ``bank._A0S`` (3, 3)
    P_QMAT, P_RMAT        49 + 36 ``bank._Qmat`` (7, 7), ``bank._Rmat`` (6, 6)
    ====================  ======  ============================================================

S (``int(P[P_S_LEN])`` floats)
    ====================  ======  ============================================================
    S_STARTED             1       ``bank._started``
    S_LAG_INIT            1       ``lag.initialised``
    S_N_STEPS             1       ``bank._n_steps`` (filter steps, for the every-8th guards)
    S_K                   1       ``decision._k`` (samples written into the window)
    S_WSUM                1       ``decision._wsum``
    S_ISOLATED            1       ``decision.isolated``
    S_N_PENDING           1       ``decision._n_pending``
    S_N_FAULTY            1       ``decision._n_faulty``
    S_EV_N                1       events stored
    S_EV_LOST             1       events not stored (buffer full)
    S_LAG_T               NU_MAX  ``lag.T``
    S_X                   7·NU_MAX   ``bank.x`` (nu, 7)
    S_COV                 49·NU_MAX  ``bank.P`` (nu, 7, 7)
    S_NIS, S_NIS_LOGDET   NU_MAX  ``bank.nis``, ``bank._nis_logdet``
    S_EXCITED             NU_MAX  ``bank._excited_since`` (±inf allowed)
    S_TRUSTED             NU_MAX  ``decision.trusted``
    S_CLASS               NU_MAX  ``decision.fault_class``
    S_CONSISTENT          NU_MAX  ``decision.consistent`` (0/1)
    S_DEV                 NU_MAX  ``decision._dev``
    S_BASE                NU_MAX  ``decision.base``
    S_SUM                 NU_MAX  ``decision._sum``
    S_PENDING             NU_MAX  ``decision._pending``
    S_SINCE               NU_MAX  ``decision._since``
    S_FAULTY              NU_MAX  ``decision._faulty`` (0/1)
    S_LO, S_HI            NU_MAX  ``decision._lo``, ``decision._hi``
    S_SCRATCH … S_SCRATCH_END     work arrays, overwritten by every step (not state)
    S_EV                  EV_REC·cap  event records [t, rotor, old, new, β̂]
    P[P_S_BUF]            nu·N    ``decision._buf`` (nu, N)
    ====================  ======  ============================================================

:func:`state_of` writes a Python bank's current state in this layout (the tests compare it
with ``S`` after every step); :func:`unpack` is its inverse, writing ``S`` back into the Python
bank after a compiled flight (``uav_mj/fastpath.py``, ``CompiledFlight.sync``).

numba caching: ``cache=True`` does not notice edits to the kernels called from here
(``_kernel._pairwise_block``, ``drag_specific_force_into``, ``observable_into``); after editing
those, delete this package's ``__pycache__/*.nbi, *.nbc``.
"""

from __future__ import annotations

import re
import warnings
from typing import TYPE_CHECKING

import numpy as np
from numba import njit

from controllers.observers import _kernel
from controllers.observers._kernel import (
    NO_CHANGE,
    TRANSITIONS,
    drag_specific_force_into,
    filter_step_into,
    filter_work_size,
    observable_into,
    pairwise_sum_into,
)
from controllers.observers.decision import FAILURE, GAIN_FAULT, HEALTHY
from uav_mj.control.layout import NU_MAX
from uav_mj.types import CLASS_NAMES, Diagnosis

#: The class whose law this kernel is; the compiled path refuses to fly it for any other
#: class (uav_mj.control.kernel.kernel_module), e.g. a copy of that class's file.
MIRRORS = "controllers.observers.ekf_bank:EKFBank"

if TYPE_CHECKING:
    from controllers.observers.ekf_bank import EKFBank

__all__ = [
    "EVENT_CAPACITY",
    "diagnosis",
    "events_from_state",
    "pack",
    "reset_state",
    "state_of",
    "step",
    "unpack",
]

# --- P: parameters ------------------------------------------------------------------------------
P_NU = 0
P_DT = 1
P_T_START = 2
P_USE_DRAG = 3
P_MASS = 4
P_DRAG_LIN = 5
P_DRAG_QUAD = P_DRAG_LIN + 3
P_USE_GATE = P_DRAG_QUAD + 3
P_WINDOW = P_USE_GATE + 1
P_G0 = P_WINDOW + 1
P_SQS = P_G0 + 1
P_Q2 = P_SQS + 1
P_GAIN_LO = P_Q2 + 1
P_GAIN_HI = P_GAIN_LO + 1
P_PGAIN_MAX = P_GAIN_HI + 1
P_N_WINDOW = P_PGAIN_MAX + 1
P_N_DELTA2 = P_N_WINDOW + 1
P_LAM = P_N_DELTA2 + 1
P_DEV_CAP = P_LAM + 1
P_G_ALL_HEALTHY = P_DEV_CAP + 1
P_BETA_GAIN = P_G_ALL_HEALTHY + 1
P_BETA_FAIL = P_BETA_GAIN + 1
P_HYST = P_BETA_FAIL + 1
P_CONFIRM = P_HYST + 1
P_P0_GAIN = P_CONFIRM + 1
P_EV_CAP = P_P0_GAIN + 1
P_S_BUF = P_EV_CAP + 1
P_S_LEN = P_S_BUF + 1
P_P0 = P_S_LEN + 1
P_DECAY = P_P0 + 7
P_MEANF = P_DECAY + NU_MAX
P_THRUST_MIN = P_MEANF + NU_MAX
P_CBASE = P_THRUST_MIN + NU_MAX
P_GSTACK = P_CBASE + 6 * NU_MAX
P_A0 = P_GSTACK + 81
P_A0S = P_A0 + 9
P_QMAT = P_A0S + 9
P_RMAT = P_QMAT + 49
P_N = P_RMAT + 36

# --- S: state -----------------------------------------------------------------------------------
S_STARTED = 0
S_LAG_INIT = 1
S_N_STEPS = 2
S_K = 3
S_WSUM = 4
S_ISOLATED = 5
S_N_PENDING = 6
S_N_FAULTY = 7
S_EV_N = 8
S_EV_LOST = 9
S_LAG_T = 10
S_X = S_LAG_T + NU_MAX
S_COV = S_X + 7 * NU_MAX
S_NIS = S_COV + 49 * NU_MAX
S_NIS_LOGDET = S_NIS + NU_MAX
S_EXCITED = S_NIS_LOGDET + NU_MAX
S_TRUSTED = S_EXCITED + NU_MAX
S_CLASS = S_TRUSTED + NU_MAX
S_CONSISTENT = S_CLASS + NU_MAX
S_DEV = S_CONSISTENT + NU_MAX
S_BASE = S_DEV + NU_MAX
S_SUM = S_BASE + NU_MAX
S_PENDING = S_SUM + NU_MAX
S_SINCE = S_PENDING + NU_MAX
S_FAULTY = S_SINCE + NU_MAX
S_LO = S_FAULTY + NU_MAX
S_HI = S_LO + NU_MAX
S_SCRATCH = S_HI + NU_MAX
# scratch (W_*): the work arrays of one step
W_TM = S_SCRATCH  # period-mean lagged thrust (nu)
W_TN = W_TM + NU_MAX  # lagged thrust at the sample (nu)
W_OBS = W_TN + NU_MAX  # observable flags (nu)
W_ADRAG = W_OBS + NU_MAX  # drag specific force (3)
#: the filter step's work space (_kernel.filter_step_into): 12·NU_MAX + 400 floats
W_FILTER = W_ADRAG + 3
W_BETA = W_FILTER + 12 * NU_MAX + 400  # β̂ = 1 − trusted (nu)
W_TGT = W_BETA + NU_MAX  # target classes (nu)
W_CHG = W_TGT + NU_MAX  # class changes of one step, (rotor, old, new) × nu
#: entries of each of the four stacks of the exact window re-sum: numpy's pairwise recursion
#: needs 1 + 2·depth ≤ 93 for any window below 2⁵³ samples
PW_CAP = 128
W_PW = W_CHG + 3 * NU_MAX  # (4, PW_CAP): lo, n, combine flag, partial sums
S_SCRATCH_END = W_PW + 4 * PW_CAP
S_EV = S_SCRATCH_END
#: floats per event record: t, rotor index, old class, new class, β̂ as reported
EV_REC = 5
#: default event capacity (records); class changes are rare (confirm time, hysteresis)
EVENT_CAPACITY = 256

_jit = njit(cache=True, error_model="numpy", nogil=True)


# ------------------------------------------------------------------------------------------------
# Python side: packing, state snapshots, events
# ------------------------------------------------------------------------------------------------


def pack(bank: EKFBank, event_capacity: int = EVENT_CAPACITY) -> tuple[np.ndarray, np.ndarray]:
    """``(P, S0)`` for an :class:`~controllers.observers.ekf_bank.EKFBank`.

    ``P`` holds the bank's constants exactly as the bank computed them (no re-derivation, so
    round-off is the bank's own); ``S0`` is the state right after ``bank.reset()``, whatever
    state ``bank`` is in now (:func:`state_of` snapshots the current one).
    """
    nu = int(bank.nu)
    if not 1 <= nu <= NU_MAX:
        raise ValueError(f"compiled bank supports 1..{NU_MAX} rotors, got {nu}")
    if event_capacity < 0:
        raise ValueError(f"event_capacity must be ≥ 0, got {event_capacity}")
    g = bank.gains
    dec = bank.decision
    m = bank.model
    (Cbase, Gstack, A0, A0S, sqS, Qmat, Rmat, q2, lo, hi, pmax) = _kernel.bank_constants(bank)
    P = np.zeros(P_N)
    P[P_NU] = nu
    P[P_DT] = bank.dt
    P[P_T_START] = g.t_start
    P[P_USE_DRAG] = 1.0 if bank._use_drag else 0.0
    P[P_MASS] = m.mass
    P[P_DRAG_LIN:P_DRAG_LIN + 3] = m.drag_lin
    P[P_DRAG_QUAD:P_DRAG_QUAD + 3] = m.drag_quad
    P[P_USE_GATE] = 0.0 if bank._thrust_min is None else 1.0
    P[P_WINDOW] = g.window
    P[P_G0] = g.g0
    P[P_SQS] = sqS
    P[P_Q2] = q2
    P[P_GAIN_LO] = lo
    P[P_GAIN_HI] = hi
    P[P_PGAIN_MAX] = pmax
    P[P_N_WINDOW] = dec.n_window
    P[P_N_DELTA2] = dec._n_delta2
    P[P_LAM] = dec._lam
    P[P_DEV_CAP] = dec._dev_cap
    P[P_G_ALL_HEALTHY] = dec._g_all_healthy
    P[P_BETA_GAIN] = g.beta_gain
    P[P_BETA_FAIL] = g.beta_fail
    P[P_HYST] = g.hysteresis
    P[P_CONFIRM] = g.confirm_time
    P[P_P0_GAIN] = g.p0_gain
    P[P_EV_CAP] = event_capacity
    P[P_S_BUF] = S_EV + EV_REC * event_capacity
    P[P_S_LEN] = P[P_S_BUF] + nu * dec.n_window
    P[P_P0:P_P0 + 7] = np.diag(bank._P0)
    P[P_DECAY:P_DECAY + nu] = bank.lag.decay
    P[P_MEANF:P_MEANF + nu] = bank.lag.mean_factor
    if bank._thrust_min is not None:
        P[P_THRUST_MIN:P_THRUST_MIN + nu] = bank._thrust_min
    P[P_CBASE:P_CBASE + 6 * nu] = np.ascontiguousarray(Cbase).ravel()
    P[P_GSTACK:P_GSTACK + 81] = np.ascontiguousarray(Gstack).ravel()
    P[P_A0:P_A0 + 9] = np.ascontiguousarray(A0).ravel()
    P[P_A0S:P_A0S + 9] = np.ascontiguousarray(A0S).ravel()
    P[P_QMAT:P_QMAT + 49] = np.ascontiguousarray(Qmat).ravel()
    P[P_RMAT:P_RMAT + 36] = np.ascontiguousarray(Rmat).ravel()
    return P, reset_state(P)


def reset_state(P: np.ndarray) -> np.ndarray:
    """The state ``S`` of a freshly reset bank (``EKFBank.reset`` and ``FaultDecision.reset``)."""
    nu = int(P[P_NU])
    S = np.zeros(int(P[P_S_LEN]))
    g0 = float(P[P_G0])
    S[S_ISOLATED] = -1.0
    _view(S, S_X, nu * 7).reshape(nu, 7)[:, 6] = g0
    cov = _view(S, S_COV, nu * 49).reshape(nu, 7, 7)
    cov[:] = np.diag(P[P_P0:P_P0 + 7])
    # −inf: the lag state starts at the first command, in steady state (EKFBank.reset)
    S[S_EXCITED:S_EXCITED + nu] = -np.inf
    S[S_TRUSTED:S_TRUSTED + nu] = g0 if g0 > 0 else 1.0
    S[S_BASE:S_BASE + nu] = 1.0
    S[S_LO:S_LO + nu] = -np.inf
    S[S_HI:S_HI + nu] = P[P_BETA_GAIN] + P[P_HYST]
    return S


def _view(S: np.ndarray, off: int, n: int) -> np.ndarray:
    return S[off:off + n]


_EVENT_RE = re.compile(r"rotor(\d+): (.+), β̂=(\S+)$")


def state_of(bank: EKFBank, P: np.ndarray) -> np.ndarray:
    """The current state of a Python ``EKFBank`` in the ``S`` layout (scratch zeroed).

    Events are parsed back from the bank's strings (old class from the sequence, β̂ to the
    two decimals printed), so ``events_from_state`` of the result gives ``bank.events`` again
    while the capacity suffices.
    """
    nu = int(P[P_NU])
    dec = bank.decision
    S = np.zeros(int(P[P_S_LEN]))
    S[S_STARTED] = float(bank._started)
    S[S_LAG_INIT] = float(bank.lag.initialised)
    S[S_N_STEPS] = bank._n_steps
    S[S_K] = dec._k
    S[S_WSUM] = dec._wsum
    S[S_ISOLATED] = dec.isolated
    S[S_N_PENDING] = dec._n_pending
    S[S_N_FAULTY] = dec._n_faulty
    S[S_LAG_T:S_LAG_T + nu] = bank.lag.T
    S[S_X:S_X + 7 * nu] = bank.x.ravel()
    S[S_COV:S_COV + 49 * nu] = bank.P.ravel()
    S[S_NIS:S_NIS + nu] = bank.nis
    S[S_NIS_LOGDET:S_NIS_LOGDET + nu] = bank._nis_logdet
    S[S_EXCITED:S_EXCITED + nu] = bank._excited_since
    for off, arr in ((S_TRUSTED, dec.trusted), (S_CLASS, dec.fault_class),
                     (S_CONSISTENT, dec.consistent), (S_DEV, dec._dev), (S_BASE, dec.base),
                     (S_SUM, dec._sum), (S_PENDING, dec._pending), (S_SINCE, dec._since),
                     (S_FAULTY, dec._faulty), (S_LO, dec._lo), (S_HI, dec._hi)):
        S[off:off + nu] = arr
    ob = int(P[P_S_BUF])
    S[ob:ob + nu * dec.n_window] = dec._buf.ravel()
    cap = int(P[P_EV_CAP])
    cls = [HEALTHY] * nu
    for n, (t, text) in enumerate(bank.events):
        mt = _EVENT_RE.match(text)
        if mt is None:
            raise ValueError(f"unexpected event string {text!r}")
        i, new, beta = int(mt[1]) - 1, CLASS_NAMES.index(mt[2]), float(mt[3])
        if n < cap:
            S[S_EV + EV_REC * n:S_EV + EV_REC * (n + 1)] = (t, i, cls[i], new, beta)
        cls[i] = new
    S[S_EV_N] = min(len(bank.events), cap)
    S[S_EV_LOST] = max(len(bank.events) - cap, 0)
    return S


def unpack(bank: EKFBank, P: np.ndarray, S: np.ndarray) -> None:
    """Write the kernel state ``S`` into the Python ``bank`` (the inverse of :func:`state_of`).

    ``P`` must be ``pack(bank)``'s (same bank configuration). Afterwards ``bank`` and its
    ``FaultDecision`` read as if the Python bank had made the kernel's steps: filter states and
    covariances, innovation statistics, motor lag, observability timers, window buffer, classes,
    pending classes and their timers, bands, ``base``, ``isolated`` and ``events`` (rebuilt with
    :func:`events_from_state`, which warns about records lost to a full buffer: those cannot be
    restored). ``bank.step`` then continues exactly as the kernel would (bit for bit with the
    numba backend). What ``state_of`` does not read is not state and is left alone: the Φ̄
    buffer and the other per-step work arrays, ``decision.prob``.

    Arrays are overwritten in place: their dtypes (int classes, bool flags) and identities are
    kept, which the numba backend's in-place kernels and any reader holding them rely on.
    """
    nu = int(P[P_NU])
    dec = bank.decision
    if int(bank.nu) != nu:
        raise ValueError(f"P is for {nu} rotors, the bank has {bank.nu}")
    if int(dec.n_window) != int(P[P_N_WINDOW]):
        raise ValueError(f"P has a {int(P[P_N_WINDOW])}-sample window, the bank "
                         f"{dec.n_window}: not this bank's pack()")
    if len(S) != int(P[P_S_LEN]):
        raise ValueError(f"S has {len(S)} entries, P's layout {int(P[P_S_LEN])}")
    # the events first: events_from_state may warn or raise, and the bank is then untouched
    events = events_from_state(P, S, bank)
    bank._started = bool(S[S_STARTED] != 0.0)
    bank.lag.initialised = bool(S[S_LAG_INIT] != 0.0)
    bank._n_steps = int(S[S_N_STEPS])
    dec._k = int(S[S_K])
    dec._wsum = float(S[S_WSUM])
    dec.isolated = int(S[S_ISOLATED])
    dec._n_pending = int(S[S_N_PENDING])
    dec._n_faulty = int(S[S_N_FAULTY])
    _into(bank.lag.T, S[S_LAG_T:S_LAG_T + nu])
    _into(bank.x, S[S_X:S_X + 7 * nu])
    _into(bank.P, S[S_COV:S_COV + 49 * nu])
    _into(bank.nis, S[S_NIS:S_NIS + nu])
    _into(bank._nis_logdet, S[S_NIS_LOGDET:S_NIS_LOGDET + nu])
    _into(bank._excited_since, S[S_EXCITED:S_EXCITED + nu])
    for off, arr in ((S_TRUSTED, dec.trusted), (S_CLASS, dec.fault_class),
                     (S_CONSISTENT, dec.consistent), (S_DEV, dec._dev), (S_BASE, dec.base),
                     (S_SUM, dec._sum), (S_PENDING, dec._pending), (S_SINCE, dec._since),
                     (S_FAULTY, dec._faulty), (S_LO, dec._lo), (S_HI, dec._hi)):
        _into(arr, S[off:off + nu])
    ob = int(P[P_S_BUF])
    _into(dec._buf, S[ob:ob + nu * dec.n_window])
    # in place: a flown bank's list is the one its reset() made
    bank.events[:] = events


def _into(dst: np.ndarray, src: np.ndarray) -> None:
    """Copy the flat ``src`` into ``dst`` in place, converted to ``dst``'s dtype."""
    if dst.size != src.size:
        raise ValueError(f"size mismatch: {dst.shape} in the bank, {src.size} in S")
    np.copyto(dst, src.reshape(dst.shape), casting="unsafe")


def events_from_state(P: np.ndarray, S: np.ndarray,
                      bank_or_params: object | None = None) -> list[tuple[float, str]]:
    """``EKFBank.events`` from the records in ``S``: the same (t, string) pairs.

    ``bank_or_params``, when given (an ``EKFBank`` or anything with ``nu``), is only checked
    against ``P``'s rotor count. Lost records (full buffer) are reported with a warning.
    """
    nu = int(P[P_NU])
    other = getattr(bank_or_params, "nu", None)
    if other is not None and int(other) != nu:
        raise ValueError(f"P is for {nu} rotors, the bank has {other}")
    out = []
    for n in range(int(S[S_EV_N])):
        o = S_EV + EV_REC * n
        t, i, new, beta = float(S[o]), int(S[o + 1]), int(S[o + 3]), float(S[o + 4])
        out.append((t, f"rotor{i + 1}: {CLASS_NAMES[new]}, β̂={beta:.2f}"))
    lost = int(S[S_EV_LOST])
    if lost:
        warnings.warn(f"compiled bank: {lost} class change(s) after the first "
                      f"{int(P[P_EV_CAP])} were not recorded (event buffer full)", stacklevel=2)
    return out


def diagnosis(P: np.ndarray, diag_out: np.ndarray) -> Diagnosis:
    """``diag_out`` of :func:`step` as the bank's :class:`~uav_mj.types.Diagnosis`."""
    nu = int(P[P_NU])
    return Diagnosis(est_gain=diag_out[:nu].copy(),
                     fault_class=diag_out[nu:2 * nu].astype(int),
                     isolated=int(diag_out[2 * nu]))


# ------------------------------------------------------------------------------------------------
# Compiled side
# ------------------------------------------------------------------------------------------------


@_jit
def step(P, S, t, meas, u, diag_out, tel_out):
    """One ``EKFBank.step(t, meas, u)`` in place on ``S`` (numba backend semantics).

    ``meas`` float64[19] (uav_mj/control/layout.py M_*), ``u`` float64[≥ nu] the commands
    applied since the last call; writes ``diag_out[:2 nu + 1]`` [est_gain (nu), fault_class
    (nu), isolated (−1: none)] and ``tel_out[:3 nu]`` (``telemetry_names`` order). Longer
    buffers (NU_MAX-sized) are fine: only the first entries are used. No allocation.
    """
    nu = int(P[P_NU])
    # --- MotorLag.advance6 ----------------------------------------------------------------------
    T = S[S_LAG_T:S_LAG_T + nu]
    Tm = S[W_TM:W_TM + nu]
    Tn = S[W_TN:W_TN + nu]
    if S[S_LAG_INIT] == 0.0:
        for j in range(nu):
            T[j] = u[j]
        S[S_LAG_INIT] = 1.0
    for j in range(nu):
        d = T[j] - u[j]
        Tm[j] = d * P[P_MEANF + j] + u[j]
        tn = d * P[P_DECAY + j] + u[j]
        Tn[j] = tn
        T[j] = tn
    if t < P[P_T_START] - 1e-9:
        _outputs(P, S, nu, diag_out, tel_out)
        return
    if S[S_STARTED] == 0.0:
        _start(P, S, nu, meas)
        _outputs(P, S, nu, diag_out, tel_out)
        return
    use_drag = P[P_USE_DRAG] != 0.0
    a_drag = S[W_ADRAG:W_ADRAG + 3]
    if use_drag:
        drag_specific_force_into(a_drag, P[P_DRAG_LIN:P_DRAG_LIN + 3],
                                 P[P_DRAG_QUAD:P_DRAG_QUAD + 3], P[P_MASS], meas[9:12],
                                 meas[12:16])
    n_steps = S[S_N_STEPS] + 1.0
    S[S_N_STEPS] = n_steps
    # the measurement layout puts the gyro and the accelerometer side by side: z = meas[0:6]
    _filter_step(P, S, nu, meas[0:6], use_drag, (int(n_steps) & 7) == 0)
    use_gate = P[P_USE_GATE] != 0.0
    if use_gate:
        observable_into(t, Tn, P[P_THRUST_MIN:P_THRUST_MIN + nu], S[S_EXCITED:S_EXCITED + nu],
                        P[P_WINDOW], S[W_OBS:W_OBS + nu])
    code = _decision_accumulate(P, S, nu, use_gate)
    S[S_K] += 1.0
    S[S_WSUM] = S[S_WSUM] * P[P_LAM] + 1.0
    if code == TRANSITIONS:
        n_changes = _transitions(P, S, nu, t)
        if n_changes > 0:
            _apply_changes(P, S, nu, t, n_changes)
    elif code >= 0:
        S[S_ISOLATED] = code
    _outputs(P, S, nu, diag_out, tel_out)


@_jit
def _start(P, S, nu, meas):
    """``EKFBank.start``: every filter from the measurement, initial covariance."""
    x = S[S_X:S_X + 7 * nu].reshape((nu, 7))
    cov = S[S_COV:S_COV + 49 * nu].reshape((nu, 7, 7))
    g0 = P[P_G0]
    for f in range(nu):
        for r in range(6):
            x[f, r] = meas[r]
        x[f, 6] = g0
        for r in range(7):
            for c in range(7):
                cov[f, r, c] = P[P_P0 + r] if r == c else 0.0
    S[S_STARTED] = 1.0


@_jit
def _outputs(P, S, nu, diag_out, tel_out):
    """``EKFBank._diagnosis`` and ``EKFBank.telemetry``."""
    for i in range(nu):
        tr = S[S_TRUSTED + i]
        # np.maximum(trusted, 0): a NaN stays NaN
        diag_out[i] = 0.0 if tr < 0.0 else tr
        diag_out[nu + i] = S[S_CLASS + i]
    diag_out[2 * nu] = S[S_ISOLATED]
    started = S[S_STARTED] != 0.0
    N = int(P[P_N_WINDOW])
    k = int(S[S_K])
    n = min(max(k, 1), N)
    inv = 1.0 / n
    for i in range(nu):
        tel_out[i] = S[S_X + 7 * i + 6]
        if started:
            tel_out[nu + i] = S[S_SUM + i] * inv
            tel_out[2 * nu + i] = -0.5 * S[S_DEV + i]
        else:
            tel_out[nu + i] = 0.0
            tel_out[2 * nu + i] = 0.0


@_jit
def _filter_step(P, S, nu, z, use_drag, clamp):
    """``_kernel.filter_step_into`` on the ``S`` layout: the Python bank's numba kernel itself,
    with its work arrays in ``S``'s scratch and no Φ̄ buffer."""
    x = S[S_X:S_X + 7 * nu].reshape((nu, 7))
    filter_step_into(
        x, S[S_COV:S_COV + 49 * nu].reshape((nu, 7, 7)), S[0:1].reshape((1, 1, 1)), False,
        S[S_NIS:S_NIS + nu], S[S_NIS_LOGDET:S_NIS_LOGDET + nu], S[W_TM:W_TM + nu],
        S[W_TN:W_TN + nu], S[S_BASE:S_BASE + nu], z, S[W_ADRAG:W_ADRAG + 3], use_drag, clamp,
        P[P_CBASE:P_CBASE + 6 * nu].reshape((6, nu)), P[P_GSTACK:P_GSTACK + 81].reshape((3, 27)),
        P[P_A0:P_A0 + 9].reshape((3, 3)), P[P_A0S:P_A0S + 9].reshape((3, 3)), P[P_SQS],
        P[P_QMAT:P_QMAT + 49].reshape((7, 7)), P[P_RMAT:P_RMAT + 36].reshape((6, 6)), P[P_Q2],
        P[P_GAIN_LO], P[P_GAIN_HI], P[P_PGAIN_MAX], S[W_FILTER:W_FILTER + filter_work_size(nu)],
    )


@_jit
def _decision_accumulate(P, S, nu, use_observable):
    """``_kernel.decision_accumulate`` on the ``S`` layout; returns its code."""
    N = int(P[P_N_WINDOW])
    ob = int(P[P_S_BUF])
    buf = S[ob:ob + nu * N]
    k = int(S[S_K])
    j = k % N
    win_sum = S[S_SUM:S_SUM + nu]
    nis = S[S_NIS:S_NIS + nu]
    nis_logdet = S[S_NIS_LOGDET:S_NIS_LOGDET + nu]
    trusted = S[S_TRUSTED:S_TRUSTED + nu]
    for i in range(nu):
        s = win_sum[i] + nis[i]
        s -= buf[i * N + j]
        win_sum[i] = s
        buf[i * N + j] = nis[i]
    if k + 1 >= N:
        if j == N - 1:  # exact re-sum once per window, numpy's summation order
            st = S[W_PW:W_PW + 4 * PW_CAP]
            for i in range(nu):
                win_sum[i] = pairwise_sum_into(buf, i * N, N, st)
        n_delta2 = P[P_N_DELTA2]
        for i in range(nu):
            c = win_sum[i] < n_delta2
            if use_observable:
                c = c and S[W_OBS + i] != 0.0
            S[S_CONSISTENT + i] = 1.0 if c else 0.0
            if c:
                trusted[i] = S[S_X + 7 * i + 6]
    lam = P[P_LAM]
    dev_cap = P[P_DEV_CAP]
    for i in range(nu):
        m = nis_logdet[i]
        if m > dev_cap:  # np.minimum: a NaN stays NaN
            m = dev_cap
        S[S_DEV + i] = S[S_DEV + i] * lam + m

    n_faulty = S[S_N_FAULTY]
    n_pending = S[S_N_PENDING]
    if n_faulty == 0.0 and n_pending == 0.0:
        g_all_healthy = P[P_G_ALL_HEALTHY]
        for i in range(nu):
            if not trusted[i] > g_all_healthy:  # np.min(...) > g, NaN included
                return TRANSITIONS
        return NO_CHANGE
    if n_faulty != 0.0:
        for i in range(nu):
            if S[S_FAULTY + i] != 0.0:
                S[S_BASE + i] = trusted[i]
    for i in range(nu):
        beta = 1.0 - trusted[i]
        if not (beta >= S[S_LO + i] and beta < S[S_HI + i]):
            return TRANSITIONS
    if n_pending != 0.0:
        return TRANSITIONS
    if n_faulty > 1.0:  # np.argmax(np.where(faulty, beta, -inf)): first maximum, NaN wins
        best = 0
        bmax = -np.inf
        for i in range(nu):
            b = 1.0 - trusted[i] if S[S_FAULTY + i] != 0.0 else -np.inf
            if b != b:
                return i
            if b > bmax or i == 0:
                bmax = b
                best = i
        return best
    return NO_CHANGE


@_jit
def _transitions(P, S, nu, t):
    """``FaultDecision._transitions`` (with ``classify``); changes into W_CHG, returns count."""
    beta_gain = P[P_BETA_GAIN]
    beta_fail = P[P_BETA_FAIL]
    h = P[P_HYST]
    up_g = beta_gain + h
    dn_g = beta_gain - h
    up_f = beta_fail + h
    dn_f = beta_fail - h
    beta = S[W_BETA:W_BETA + nu]
    tgt = S[W_TGT:W_TGT + nu]
    cls = S[S_CLASS:S_CLASS + nu]
    pending = S[S_PENDING:S_PENDING + nu]
    since = S[S_SINCE:S_SINCE + nu]
    any_up = False
    for i in range(nu):
        b = 1.0 - S[S_TRUSTED + i]
        beta[i] = b
        cur = cls[i]
        if b >= up_f:
            tg = FAILURE
        elif b >= up_g:
            tg = GAIN_FAULT
        else:
            tg = HEALTHY
        if b >= dn_g and b < up_g and cur >= GAIN_FAULT:
            tg = max(tg, GAIN_FAULT)
        if b >= dn_f and b < up_f and cur == FAILURE:
            tg = FAILURE
        tgt[i] = tg
        if cur == HEALTHY and tg > HEALTHY:
            any_up = True
    if any_up:
        # isolation gate: np.argmin(np.where(healthy, dev, inf)), first minimum, NaN wins
        best = -1
        dmin = np.inf
        for i in range(nu):
            dv = S[S_DEV + i] if cls[i] == HEALTHY else np.inf
            if dv != dv:
                best = i
                break
            if best < 0 or dv < dmin:
                dmin = dv
                best = i
        gate_ok = S[S_CONSISTENT + best] != 0.0
        for i in range(nu):
            if cls[i] == HEALTHY and tgt[i] > HEALTHY and not (i == best and gate_ok):
                tgt[i] = HEALTHY

    confirm = P[P_CONFIRM] - 1e-9
    for i in range(nu):
        if tgt[i] != cls[i]:
            if tgt[i] != pending[i]:
                since[i] = t
            pending[i] = tgt[i]
        else:
            pending[i] = cls[i]
    n_changes = 0
    accepted_one = False
    for i in range(nu):
        if not (tgt[i] != cls[i] and t - since[i] >= confirm):
            continue
        new = tgt[i]
        if cls[i] == HEALTHY:  # one new faulty rotor per step (sequential acceptance)
            if accepted_one:
                continue
            accepted_one = True
        o = W_CHG + 3 * n_changes
        S[o] = i
        S[o + 1] = cls[i]
        S[o + 2] = new
        n_changes += 1
        cls[i] = new
        pending[i] = new
    n_pending = 0
    n_faulty = 0
    for i in range(nu):
        if pending[i] != cls[i]:
            n_pending += 1
        if n_changes > 0:  # _set_bands
            c = cls[i]
            if c == HEALTHY:
                S[S_LO + i] = -np.inf
                S[S_HI + i] = beta_gain + h
            elif c == GAIN_FAULT:
                S[S_LO + i] = beta_gain - h
                S[S_HI + i] = beta_fail + h
            else:
                S[S_LO + i] = beta_fail - h
                S[S_HI + i] = np.inf
        faulty = cls[i] > HEALTHY
        S[S_FAULTY + i] = 1.0 if faulty else 0.0
        if faulty:
            n_faulty += 1
            S[S_BASE + i] = S[S_TRUSTED + i]
        else:
            S[S_BASE + i] = 1.0
    S[S_N_PENDING] = n_pending
    S[S_N_FAULTY] = n_faulty
    if n_faulty:
        best = 0
        bmax = -np.inf
        for i in range(nu):
            b = beta[i] if S[S_FAULTY + i] != 0.0 else -np.inf
            if b != b:
                best = i
                break
            if b > bmax or i == 0:
                bmax = b
                best = i
        S[S_ISOLATED] = best
    else:
        S[S_ISOLATED] = -1.0
    return n_changes


@_jit
def _apply_changes(P, S, nu, t, n_changes):
    """``EKFBank._apply_changes``: record the events, re-base the others on a new fault."""
    cap = int(P[P_EV_CAP])
    p0_gain = P[P_P0_GAIN]
    for c in range(n_changes):
        o = W_CHG + 3 * c
        i = int(S[o])
        old = S[o + 1]
        new = S[o + 2]
        tr = S[S_TRUSTED + i]
        # builtin max(tr, 0.0): a NaN stays NaN
        beta = 1.0 - (0.0 if tr < 0.0 else tr)
        n_ev = int(S[S_EV_N])
        if n_ev < cap:
            e = S_EV + EV_REC * n_ev
            S[e] = t
            S[e + 1] = i
            S[e + 2] = old
            S[e + 3] = new
            S[e + 4] = beta
            S[S_EV_N] = n_ev + 1
        else:
            S[S_EV_LOST] += 1.0
        if old == HEALTHY and new != HEALTHY:
            for f in range(nu):
                if f == i:
                    continue
                S[S_X + 7 * f + 6] = S[S_TRUSTED + f]
                cov = S_COV + 49 * f
                for r in range(7):
                    S[cov + 7 * 6 + r] = 0.0
                    S[cov + 7 * r + 6] = 0.0
                S[cov + 48] = p0_gain
