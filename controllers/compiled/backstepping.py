"""Compiled kernel of :class:`controllers.backstepping.BacksteppingSMC` (seed 001 eq. 28) with its
reconfigurable allocation :class:`controllers.reconfig.ReconfigAllocator`.

What is mirrored, in the Python code's statement order:

* ``BacksteppingSMC.compute``: the position PID with its anti-windup (clamp, state kept
  consistent), the lateral feed-forward of the tilted rotors (``_f_lat_b``), thrust and tilt, the
  dirty derivative of φ_d, θ_d, the eq. 28 law per channel (sat or sgn), the failed-arm frame with
  yaw dropped, the yaw-rate damping demand, the telemetry (``tel[8]`` = −1e9 when not finite);
* ``_reconfigure`` (``max`` of the classes, removal of every class-2 rotor still active, the
  stored classes, ``set_gains``) and ``_check_eq24`` (ξ̂ ≤ 0 shortcut, eq. 24, the "no second
  rotor" and class guards, the trim-margin guard, the ``eq24_hold`` timer, switch-off of the
  faulty rotor with the smallest ĝ, ``np.argmin`` semantics with NaN);
* ``ReconfigAllocator``: ``set_gains`` (both its float path and its NaN path with numpy's
  semantics, ``min_gain`` clip, ``refresh_tol``), ``fail`` (removal, mode, automatic yaw drop),
  ``drop_yaw`` (frame on the failed arm), ``yaw_drop_needed`` (fewer than 4 rotors, the 4-row
  least-squares residual, the hover share against ``yaw_drop_fraction``, both weightings),
  ``_rebuild`` (pseudo-inverse of the weighted rows, ``_Mfull``, ``_ug``, the null-space yaw
  direction with its ``1e-9`` guard, B_att and its condition number), ``allocate`` (frame
  rotation, secondary yaw with its λ scaling, the clip, eq. 23 ξ̂ and k̃ with the ``1e-9`` guard
  and NaN rules), ``trim_allocation``, ``trim_margin``, ``_update_mode``.

Deliberate differences (round-off only; the tests bound them by 1e-12):

* products numpy hands to BLAS (``_Mfull @ w``, ``_Bz_full @ u0``, ``_B_lat @ (ĝ u_trim)``, and
  the small products inside ``_rebuild``) are summed here in index order; BLAS uses its own order
  and fused multiply-adds;
* the pseudo-inverses and singular values come from numba's LAPACK binding (SciPy's OpenBLAS),
  numpy's from its own: last-bit differences. ``pack`` copies the Python allocator's matrices,
  so a packed kernel starts from numpy's bits and only rebuilds after a change differ;
* ``x ** 2`` is evaluated as ``x * x`` (CPython calls libm ``pow``, off by one ulp in ≈ 0.1 %
  of cases). ``math.hypot`` is CPython 3.11's algorithm (:func:`py_hypot`), not libm's.
* ``float(x)``/``.tolist()`` conversions and input validation (shapes, ``ConfigError``) have no
  counterpart: ``aux`` holds the first ``nu`` values of each per-actuator field.

The events the Python side appends to ``ctrl.events`` are recorded in ``S`` (``S_EV``: time,
kind, rotor, ξ̂, yaw dropped) and :func:`events` (alias :func:`events_from_state`, the observer
kernels' signature) formats them into the same strings. ``ReconfigAllocator.failed``, ``u_cmd``,
``u``, ``equiv_gain``, ``yaw_fraction`` are kept in ``S`` as well (not outputs). :func:`pack`
reads the controller's *current* state (after ``reset()``: a fresh one); :func:`unpack` writes a
kernel state back into the Python controller (after a compiled flight, so that ``ctrl.events``,
``ctrl.alloc.mode`` etc. read as if it had flown).

Parameter vector ``P`` (float64, ``P_N``); per-actuator blocks have ``NU_MAX`` slots, matrix rows
are stored with stride ``NU_MAX``:

==============  ============  =========================================================
offset          size          content
==============  ============  =========================================================
P_NU            1             number of rotors nu
P_DT            1             control period, s
P_M, P_GRAV     1, 1          nominal mass (kg), gravity (m/s²)
P_J, P_JINV     9, 9          inertia J and J⁻¹, row-major
P_KP/KD/KI      3, 3, 3       position PID gains
P_ILIM          1             i_limit
P_MAXTILT       1             max_tilt, rad
P_C/A/H/ALPHA   3 each        eq. 28 gains per channel
P_BL            1             boundary (0: sgn)
P_DTAU          1             deriv_tau
P_HOLD          1             eq24_hold, s
P_TRIM_MARGIN   1             eq24_trim_margin
P_YAW_DAMP      1             yaw_rate_damping, 1/s
P_RECONF        1             reconfigure (1/0)
P_PAPER         1             weighting: 1 "paper", 0 "scaled"
P_YDF           1             allocator yaw_drop_fraction
P_GFB           1             allocator gain_fault_beta
P_MING          1             allocator min_gain
P_RTOL          1             allocator refresh_tol
P_YSEC          1             allocator yaw_secondary (1/0)
P_HA3, P_HA2    1, 1          ‖Hα‖ over 3 and over 2 channels (``_h_alpha3/2``)
P_SINMT         1             sin(max_tilt)
P_DA            1             dirty-derivative weight dt / (deriv_tau + dt), or 0
P_HASLAT        1             the airframe has in-plane rotor forces (1/0)
P_MG            1             mass · gravity (``yaw_drop_needed``'s hover thrust)
P_B4            4 × NU_MAX    B4 rows Fz, τx, τy, τz
P_BLAT          2 × NU_MAX    B6 rows Fx, Fy
P_CMIN, P_CMAX  NU_MAX each   command limits
P_AZ            NU_MAX        rotor azimuths atan2(y, x)
P_FC, P_FS      NU_MAX each   cos, sin of the azimuths (the failed-arm frame)
P_JB            3 × NU_MAX    J⁻¹ B4[1:] (B of eq. 21, numpy's product)
P_RB            NU_MAX × 2 ×  per axis rotor i: R_iᵀ B4[1:3] (numpy's product)
                NU_MAX
P_RJB           NU_MAX × 2 ×  per axis rotor i: R_iᵀ (J⁻¹ B4[1:])[:2] (numpy's product)
                NU_MAX
==============  ============  =========================================================

State vector ``S`` (float64, ``S_N``):

==============  ============  =========================================================
offset          size          content
==============  ============  =========================================================
S_INTEG         3             position integrator ``_integ``
S_PREV_OK       1             1 once ``_prev_tilt`` is set (None before)
S_PREV          2             ``_prev_tilt`` (φ_d, θ_d)
S_TRATE         2             ``_tilt_rate``
S_FAIL_OK       1             1 while ``_eq24_fail_since`` is set (None otherwise)
S_FAIL_SINCE    1             ``_eq24_fail_since``, s
S_CLASSES       NU_MAX        ``_classes`` (last diagnosis' classes)
S_MAXCLASS      1             ``_max_class``
S_FLAT          2             ``_f_lat_b``
S_ACTIVE        NU_MAX        allocator ``active`` (1/0)
S_NFAILED       1             len(``failed``)
S_FAILED        NU_MAX        ``failed`` in removal order
S_YAWDROP       1             ``yaw_dropped`` (1/0)
S_FRAME_IDX     1             rotor whose arm is the frame's x axis (−1: angle 0)
S_FRAME_ANGLE   1             ``frame_angle``
S_FC, S_FS      1, 1          ``frame_cos_sin``
S_EST           NU_MAX        ``est_gain``
S_UCMD, S_U     NU_MAX each   ``u_cmd``, ``u`` of the last allocation
S_EQUIV         NU_MAX        ``equiv_gain``
S_XI            1             ``xi_hat``
S_USED          NU_MAX        ``_used_gain``
S_YAWFRAC       1             ``yaw_fraction``
S_MODE          1             ``mode_index``
S_K             1             rows of the allocation (4, or 3 with yaw dropped)
S_MFULL         NU_MAX × 4    ``_Mfull`` (row i: rotor i; column 0 is ``_trim_col``)
S_UG            NU_MAX        ``_ug``
S_HAS_NZ        1             ``_nz`` is set (1/0)
S_NZ, S_BZ      NU_MAX each   ``_nz``, ``_Bz_full``
S_COND          1             ``cond_att``
S_NEV           1             number of recorded events
S_EV            NU_MAX × 5    events: t, kind (0 removed, 1 switched off), rotor, ξ̂, yaw dropped
==============  ============  =========================================================

At most one event per rotor can occur (each removes an active rotor), so ``NU_MAX`` slots hold
all of them.
"""

from __future__ import annotations

import math
import re

import numpy as np
from numba import njit

from controllers.backstepping import BacksteppingSMC
from controllers.compiled._pymath import pmax, pmin, py_hypot
from controllers.reconfig import ReconfigAllocator
from uav_mj.control.layout import (
    A_CLASS,
    A_DIAG,
    A_EST_GAIN,
    A_T,
    M_EULER,
    M_OMEGA,
    M_POS,
    M_VEL,
    NU_MAX,
    O_CMD,
    O_RPY,
    O_TEL,
    R_ACC,
    R_POS,
    R_VEL,
    R_YAW,
    R_YAW_ACC,
    R_YAW_RATE,
)

#: The class whose law this kernel is; the compiled path refuses to fly it for any other
#: class (uav_mj.control.kernel.kernel_module), e.g. a copy of that class's file.
MIRRORS = "controllers.backstepping:BacksteppingSMC"

__all__ = ["P_N", "S_N", "events", "events_from_state", "pack", "step", "unpack"]

# --- P --------------------------------------------------------------------------------------
P_NU = 0
P_DT = 1
P_M = 2
P_GRAV = 3
P_J = 4
P_JINV = 13
P_KP = 22
P_KD = 25
P_KI = 28
P_ILIM = 31
P_MAXTILT = 32
P_C = 33
P_A = 36
P_H = 39
P_ALPHA = 42
P_BL = 45
P_DTAU = 46
P_HOLD = 47
P_TRIM_MARGIN = 48
P_YAW_DAMP = 49
P_RECONF = 50
P_PAPER = 51
P_YDF = 52
P_GFB = 53
P_MING = 54
P_RTOL = 55
P_YSEC = 56
P_HA3 = 57
P_HA2 = 58
P_SINMT = 59
P_DA = 60
P_HASLAT = 61
P_MG = 62
P_B4 = 63
P_BLAT = P_B4 + 4 * NU_MAX
P_CMIN = P_BLAT + 2 * NU_MAX
P_CMAX = P_CMIN + NU_MAX
P_AZ = P_CMAX + NU_MAX
P_FC = P_AZ + NU_MAX
P_FS = P_FC + NU_MAX
P_JB = P_FS + NU_MAX
P_RB = P_JB + 3 * NU_MAX
P_RJB = P_RB + NU_MAX * 2 * NU_MAX
P_N = P_RJB + NU_MAX * 2 * NU_MAX

# --- S --------------------------------------------------------------------------------------
S_INTEG = 0
S_PREV_OK = 3
S_PREV = 4
S_TRATE = 6
S_FAIL_OK = 8
S_FAIL_SINCE = 9
S_CLASSES = 10
S_MAXCLASS = S_CLASSES + NU_MAX
S_FLAT = S_MAXCLASS + 1
S_ACTIVE = S_FLAT + 2
S_NFAILED = S_ACTIVE + NU_MAX
S_FAILED = S_NFAILED + 1
S_YAWDROP = S_FAILED + NU_MAX
S_FRAME_IDX = S_YAWDROP + 1
S_FRAME_ANGLE = S_FRAME_IDX + 1
S_FC = S_FRAME_ANGLE + 1
S_FS = S_FC + 1
S_EST = S_FS + 1
S_UCMD = S_EST + NU_MAX
S_U = S_UCMD + NU_MAX
S_EQUIV = S_U + NU_MAX
S_XI = S_EQUIV + NU_MAX
S_USED = S_XI + 1
S_YAWFRAC = S_USED + NU_MAX
S_MODE = S_YAWFRAC + 1
S_K = S_MODE + 1
S_MFULL = S_K + 1
S_UG = S_MFULL + 4 * NU_MAX
S_HAS_NZ = S_UG + NU_MAX
S_NZ = S_HAS_NZ + 1
S_BZ = S_NZ + NU_MAX
S_COND = S_BZ + NU_MAX
S_NEV = S_COND + 1
S_EV = S_NEV + 1
EV_W = 5
S_N = S_EV + NU_MAX * EV_W

EV_REMOVED = 0
EV_SWITCHED_OFF = 1

_EPS = float(np.finfo(float).eps)


# --- Python-semantics scalar helpers ---------------------------------------------------------


@njit(cache=True)
def _npmax(a, b):
    # np.maximum: a NaN in either argument propagates
    if a != a:
        return a
    if b != b:
        return b
    return a if a >= b else b


@njit(cache=True)
def _npmin(a, b):
    if a != a:
        return a
    if b != b:
        return b
    return a if a <= b else b


@njit(cache=True)
def _sign(x):
    # np.sign: NaN stays NaN, ±0 gives 0
    if x > 0.0:
        return 1.0
    if x < 0.0:
        return -1.0
    if x == 0.0:
        return 0.0
    return x


# --- allocator (ReconfigAllocator) -----------------------------------------------------------


@njit(cache=True)
def _active_index(P, S):
    nu = int(P[P_NU])
    na = 0
    for j in range(nu):
        if S[S_ACTIVE + j] != 0.0:
            na += 1
    idx = np.empty(na, np.int64)
    jj = 0
    for j in range(nu):
        if S[S_ACTIVE + j] != 0.0:
            idx[jj] = j
            jj += 1
    return idx


@njit(cache=True)
def _rebuild(P, S):
    """``ReconfigAllocator._rebuild``: the only place that allocates (rare)."""
    nu = int(P[P_NU])
    yd = S[S_YAWDROP] != 0.0
    k = 3 if yd else 4
    fi = int(S[S_FRAME_IDX])
    idx = _active_index(P, S)
    na = idx.size
    Ba = np.empty((k, na))
    A = np.empty((k, na))  # achieved rows per unit command, Ba diag(g)
    for jj in range(na):
        j = idx[jj]
        Ba[0, jj] = P[P_B4 + j]
        if yd:
            if fi >= 0:
                Ba[1, jj] = P[P_RB + fi * 2 * NU_MAX + j]
                Ba[2, jj] = P[P_RB + fi * 2 * NU_MAX + NU_MAX + j]
            else:  # frame angle 0: R = I, numpy's R @ B4[1:3] is B4[1:3] exactly
                Ba[1, jj] = P[P_B4 + NU_MAX + j]
                Ba[2, jj] = P[P_B4 + 2 * NU_MAX + j]
        else:
            for r in range(1, 4):
                Ba[r, jj] = P[P_B4 + r * NU_MAX + j]
        gj = S[S_USED + j]
        for r in range(k):
            A[r, jj] = Ba[r, jj] * gj
    for i in range(4 * NU_MAX):
        S[S_MFULL + i] = 0.0
    if na > 0:
        if P[P_PAPER] != 0.0:
            M = np.linalg.pinv(Ba)
            for ii in range(na):
                gi = S[S_USED + idx[ii]]
                for r in range(k):
                    S[S_MFULL + 4 * idx[ii] + r] = M[ii, r] / gi
        else:
            M = np.linalg.pinv(A)
            for ii in range(na):
                for r in range(k):
                    S[S_MFULL + 4 * idx[ii] + r] = M[ii, r]
    S[S_K] = k
    for j in range(NU_MAX):
        S[S_UG + j] = S[S_USED + j] if (j < nu and S[S_ACTIVE + j] != 0.0) else 0.0
    # yaw as a secondary objective: minimum-norm n with rows·n = 0, yaw·n = 1
    S[S_HAS_NZ] = 0.0
    if yd and P[P_YSEC] != 0.0 and na > 0:
        Bz = np.empty(na)
        for jj in range(na):
            Bz[jj] = P[P_B4 + 3 * NU_MAX + idx[jj]] * S[S_USED + idx[jj]]
        ABz = np.zeros(k)
        for r in range(k):
            acc = 0.0
            for jj in range(na):
                acc += A[r, jj] * Bz[jj]
            ABz[r] = acc
        Ap = np.linalg.pinv(A)
        v = np.empty(na)
        for jj in range(na):
            acc = 0.0
            for r in range(k):
                acc += Ap[jj, r] * ABz[r]
            v[jj] = Bz[jj] - acc
        den = 0.0
        bb = 0.0
        for jj in range(na):
            den += Bz[jj] * v[jj]
            bb += Bz[jj] * Bz[jj]
        if den > 1e-9 * bb:
            for j in range(NU_MAX):
                S[S_NZ + j] = 0.0
                S[S_BZ + j] = 0.0
            for jj in range(na):
                j = idx[jj]
                S[S_NZ + j] = v[jj] / den
                S[S_BZ + j] = P[P_B4 + 3 * NU_MAX + j] * S[S_USED + j]
            S[S_HAS_NZ] = 1.0
    # B of eq. 21 for the active rotors and its condition number (eq. 24)
    if na == 0:
        S[S_COND] = math.inf
    else:
        kk = 2 if yd else 3
        Bat = np.empty((kk, na))
        for jj in range(na):
            j = idx[jj]
            gj = S[S_USED + j]
            for r in range(kk):
                if yd:
                    if fi >= 0:
                        v_ = P[P_RJB + fi * 2 * NU_MAX + r * NU_MAX + j]
                    else:
                        v_ = P[P_JB + r * NU_MAX + j]
                else:
                    v_ = P[P_JB + r * NU_MAX + j]
                Bat[r, jj] = v_ * gj
        sv = np.linalg.svd(Bat, full_matrices=False)[1]
        S[S_COND] = sv[0] / sv[-1] if sv[-1] > 0 else math.inf


@njit(cache=True)
def _mode_without_est(P, S):
    """``_update_mode()`` (numpy path: a NaN among the active ĝ gives 'nominal')."""
    if S[S_NFAILED] > 0:
        S[S_MODE] = 3.0 if S[S_YAWDROP] != 0.0 else 2.0
        return
    nu = int(P[P_NU])
    have = False
    bmax = 0.0
    for j in range(nu):
        if S[S_ACTIVE + j] != 0.0:
            b = 1.0 - S[S_EST + j]
            if not have:
                bmax = b
                have = True
            elif b != b or bmax != bmax:
                bmax = math.nan
            elif b > bmax:
                bmax = b
    S[S_MODE] = 1.0 if (have and bmax >= P[P_GFB]) else 0.0


@njit(cache=True)
def _yaw_drop_needed(P, S):
    idx = _active_index(P, S)
    n = idx.size
    if n < 4:
        return True
    w0 = P[P_MG]
    B = np.empty((4, n))
    for jj in range(n):
        j = idx[jj]
        for r in range(4):
            B[r, jj] = P[P_B4 + r * NU_MAX + j] * S[S_USED + j]
    w = np.zeros(4)
    w[0] = w0
    # numpy's rcond=None is eps · max(M, N)
    u = np.linalg.lstsq(B, w, _EPS * max(4, n))[0]
    ss = 0.0
    for r in range(4):
        acc = 0.0
        for jj in range(n):
            acc += B[r, jj] * u[jj]
        d = acc - w[r]
        ss += d * d
    if math.sqrt(ss) > 1e-6 * w0:
        return True
    if P[P_PAPER] != 0.0:
        B0 = np.empty((4, n))
        for jj in range(n):
            for r in range(4):
                B0[r, jj] = P[P_B4 + r * NU_MAX + idx[jj]]
        Mp = np.linalg.pinv(B0)
        for jj in range(n):
            # pinv @ [w0, 0, 0, 0]: the zero entries add exact zeros
            u[jj] = Mp[jj, 0] * w0 / S[S_USED + idx[jj]]
    umin = u[0]
    for jj in range(1, n):
        umin = _npmin(umin, u[jj])
    return umin < P[P_YDF] * w0 / n


@njit(cache=True)
def _drop_yaw(P, S, i):
    S[S_FRAME_IDX] = i
    S[S_FRAME_ANGLE] = P[P_AZ + i]
    S[S_FC] = P[P_FC + i]
    S[S_FS] = P[P_FS + i]
    S[S_YAWDROP] = 1.0
    _rebuild(P, S)
    _mode_without_est(P, S)


@njit(cache=True)
def _fail(P, S, i):
    """``ReconfigAllocator.fail(i)``; True if yaw had to be dropped."""
    if S[S_ACTIVE + i] == 0.0:
        return False
    S[S_ACTIVE + i] = 0.0
    nf = int(S[S_NFAILED])
    S[S_FAILED + nf] = i
    S[S_NFAILED] = nf + 1
    _rebuild(P, S)
    _mode_without_est(P, S)
    if S[S_YAWDROP] == 0.0 and _yaw_drop_needed(P, S):
        _drop_yaw(P, S, i)
        return True
    return False


@njit(cache=True)
def _set_gains(P, S, aux):
    nu = int(P[P_NU])
    mg = P[P_MING]
    tol = P[P_RTOL]
    tot = 0.0
    for j in range(nu):
        v = aux[A_EST_GAIN + j]
        S[S_EST + j] = v
        tot += v
    if not math.isnan(tot):
        for j in range(nu):
            v = aux[A_EST_GAIN + j]
            if S[S_ACTIVE + j] != 0.0 and abs((v if v >= mg else mg) - S[S_USED + j]) > tol:
                for jj in range(nu):
                    S[S_USED + jj] = _npmax(aux[A_EST_GAIN + jj], mg)
                _rebuild(P, S)
                break
        if S[S_NFAILED] > 0:
            S[S_MODE] = 3.0 if S[S_YAWDROP] != 0.0 else 2.0
            return
        thr = P[P_GFB]
        mode = 0.0
        for j in range(nu):
            if S[S_ACTIVE + j] != 0.0 and 1.0 - aux[A_EST_GAIN + j] >= thr:
                mode = 1.0
                break
        S[S_MODE] = mode
        return
    # a NaN (or inf − inf) among the estimates: numpy's semantics
    dmax = 0.0
    for j in range(nu):
        gu = _npmax(aux[A_EST_GAIN + j], mg)
        d = abs(gu - S[S_USED + j]) if S[S_ACTIVE + j] != 0.0 else 0.0
        if j == 0:
            dmax = d
        elif d != d or dmax != dmax:
            dmax = math.nan
        elif d > dmax:
            dmax = d
    if dmax > tol:
        for j in range(nu):
            S[S_USED + j] = _npmax(aux[A_EST_GAIN + j], mg)
        _rebuild(P, S)
    _mode_without_est(P, S)


@njit(cache=True)
def _allocate(P, S, Fz, tx, ty, tz, out):
    """``ReconfigAllocator.allocate((Fz, tx, ty, tz))``; commands into ``out[O_CMD:]``."""
    nu = int(P[P_NU])
    if S[S_YAWDROP] != 0.0:
        c, s = S[S_FC], S[S_FS]
        w0, w1, w2, w3 = Fz, c * tx + s * ty, -s * tx + c * ty, 0.0
        four = False
    else:
        w0, w1, w2, w3 = Fz, tx, ty, tz
        four = True
    for i in range(nu):
        b = S_MFULL + 4 * i
        acc = S[b] * w0 + S[b + 1] * w1 + S[b + 2] * w2
        if four:
            acc = acc + S[b + 3] * w3
        S[S_UCMD + i] = acc
    if S[S_HAS_NZ] != 0.0 and tz != 0.0:
        # _add_secondary_yaw: u0 + λ n (τz − τz(u0)), λ ≤ 1 keeping every command in its limits
        bz = 0.0
        for i in range(nu):
            bz += S[S_BZ + i] * S[S_UCMD + i]
        d = tz - bz
        lam = 1.0
        for i in range(nu):
            y = S[S_NZ + i] * d
            if y != 0.0:
                u0 = S[S_UCMD + i]
                room = P[P_CMAX + i] - u0 if y > 0 else P[P_CMIN + i] - u0
                lam = pmin(lam, pmax(0.0, room / y))
        S[S_YAWFRAC] = lam
        for i in range(nu):
            S[S_UCMD + i] = S[S_UCMD + i] + lam * (S[S_NZ + i] * d)
    same = True
    for i in range(nu):
        u = _npmin(_npmax(S[S_UCMD + i], P[P_CMIN + i]), P[P_CMAX + i])
        S[S_U + i] = u
        out[O_CMD + i] = u
        if u != S[S_UCMD + i]:  # list == of the Python side: NaN never equal
            same = False
    if same:  # nothing saturated: k̃ = ĝ, ξ̂ = 0
        for i in range(nu):
            S[S_EQUIV + i] = S[S_UG + i]
        S[S_XI] = 0.0
        return
    # eq. 23
    xi = 0.0
    have = False
    tot = 0.0
    for i in range(nu):
        if S[S_ACTIVE + i] != 0.0:
            c = S[S_UCMD + i]
            r = S[S_U + i] / c if abs(c) > 1e-9 else 1.0
            dev = abs(1.0 - r)
            if not have:
                xi = dev
                have = True
            elif dev > xi:
                xi = dev
            tot += dev
        else:
            r = 0.0
        S[S_EQUIV + i] = S[S_USED + i] * r
    S[S_XI] = math.nan if math.isnan(tot) else pmax(xi, 0.0)


@njit(cache=True)
def _trim_margin(P, S, Fz):
    nu = int(P[P_NU])
    na = 0
    for j in range(nu):
        if S[S_ACTIVE + j] != 0.0:
            na += 1
    mean = Fz / max(na, 1)
    if mean <= 0:
        return 0.0
    lo_min = 0.0
    hi_min = 0.0
    first = True
    for j in range(nu):
        if S[S_ACTIVE + j] != 0.0:
            u = S[S_MFULL + 4 * j] * Fz  # _M @ [Fz, 0, 0(, 0)]: the zeros add exact zeros
            lo = (u - P[P_CMIN + j]) / mean
            hi = (P[P_CMAX + j] - u) / mean
            if first:
                lo_min, hi_min, first = lo, hi, False
            else:
                lo_min = _npmin(lo_min, lo)
                hi_min = _npmin(hi_min, hi)
    return pmin(lo_min, hi_min)


@njit(cache=True)
def _record(S, t, kind, i, xi, dropped):
    n = int(S[S_NEV])
    if n < NU_MAX:
        b = S_EV + EV_W * n
        S[b] = t
        S[b + 1] = kind
        S[b + 2] = i
        S[b + 3] = xi
        S[b + 4] = 1.0 if dropped else 0.0
        S[S_NEV] = n + 1


# --- controller (BacksteppingSMC) ------------------------------------------------------------


@njit(cache=True)
def _reconfigure(P, S, t, aux):
    nu = int(P[P_NU])
    mx = aux[A_CLASS]
    for j in range(1, nu):
        mx = pmax(mx, aux[A_CLASS + j])
    S[S_MAXCLASS] = float(int(mx))
    if int(mx) >= 2:
        for j in range(nu):
            # one rotor's removal never deactivates another: the live flag is the snapshot's
            if aux[A_CLASS + j] == 2 and S[S_ACTIVE + j] != 0.0:
                dropped = _fail(P, S, j)
                _record(S, t, EV_REMOVED, j, 0.0, dropped)
    for j in range(nu):
        S[S_CLASSES + j] = aux[A_CLASS + j]
    _set_gains(P, S, aux)


@njit(cache=True)
def _check_eq24(P, S, t, h_alpha, demand, Fz):
    xi = S[S_XI]
    if xi <= 0:
        S[S_FAIL_OK] = 0.0
        return h_alpha - 0.0
    rhs = S[S_COND] * xi * demand
    ok = h_alpha >= rhs
    if ok or S[S_MAXCLASS] < 1 or S[S_NFAILED] > 0:
        S[S_FAIL_OK] = 0.0
        return h_alpha - rhs
    nu = int(P[P_NU])
    i_min = -1
    gmin = 0.0
    for j in range(nu):
        if S[S_CLASSES + j] == 1 and S[S_ACTIVE + j] != 0.0:
            # np.argmin: the first minimum, or the first NaN
            g = S[S_EST + j]
            if i_min < 0 or (gmin == gmin and (g != g or g < gmin)):
                i_min, gmin = j, g
    if i_min < 0 or _trim_margin(P, S, Fz) >= P[P_TRIM_MARGIN]:
        S[S_FAIL_OK] = 0.0
        return h_alpha - rhs
    if S[S_FAIL_OK] == 0.0:
        S[S_FAIL_OK] = 1.0
        S[S_FAIL_SINCE] = t
    elif t - S[S_FAIL_SINCE] >= P[P_HOLD] - 1e-9:
        dropped = _fail(P, S, i_min)
        _record(S, t, EV_SWITCHED_OFF, i_min, S[S_XI], dropped)
        S[S_FAIL_OK] = 0.0
    return h_alpha - rhs


@njit(cache=True)
def _wrap(a):
    return math.atan2(math.sin(a), math.cos(a))


@njit(cache=True)
def step(P, S, meas, ref, aux, out) -> None:
    """One ``BacksteppingSMC.compute``; ``S`` updated in place, results in ``out``."""
    t = aux[A_T]
    reconf = P[P_RECONF] != 0.0
    if reconf and aux[A_DIAG] != 0.0:
        _reconfigure(P, S, t, aux)
    yaw_free = S[S_YAWDROP] != 0.0
    roll, pitch, yaw = meas[M_EULER], meas[M_EULER + 1], meas[M_EULER + 2]
    wx, wy, wz = meas[M_OMEGA], meas[M_OMEGA + 1], meas[M_OMEGA + 2]
    px, py, pz = meas[M_POS], meas[M_POS + 1], meas[M_POS + 2]
    vx, vy, vz = meas[M_VEL], meas[M_VEL + 1], meas[M_VEL + 2]
    rpx, rpy, rpz = ref[R_POS], ref[R_POS + 1], ref[R_POS + 2]
    rvx, rvy, rvz = ref[R_VEL], ref[R_VEL + 1], ref[R_VEL + 2]
    rax, ray, raz = ref[R_ACC], ref[R_ACC + 1], ref[R_ACC + 2]
    dt = P[P_DT]
    m = P[P_M]
    grav = P[P_GRAV]

    # --- outer position loop -----------------------------------------------------------------
    kp0, kp1, kp2 = P[P_KP], P[P_KP + 1], P[P_KP + 2]
    kd0, kd1, kd2 = P[P_KD], P[P_KD + 1], P[P_KD + 2]
    ki0, ki1, ki2 = P[P_KI], P[P_KI + 1], P[P_KI + 2]
    lim = P[P_ILIM]
    e0, e1, e2 = rpx - px, rpy - py, rpz - pz
    i0 = S[S_INTEG] + e0 * dt
    i1 = S[S_INTEG + 1] + e1 * dt
    i2 = S[S_INTEG + 2] + e2 * dt
    it0, it1, it2 = ki0 * i0, ki1 * i1, ki2 * i2
    if it0 > lim or it0 < -lim:
        it0 = lim if it0 > 0 else -lim
        i0 = it0 / ki0
    if it1 > lim or it1 < -lim:
        it1 = lim if it1 > 0 else -lim
        i1 = it1 / ki1
    if it2 > lim or it2 < -lim:
        it2 = lim if it2 > 0 else -lim
        i2 = it2 / ki2
    S[S_INTEG], S[S_INTEG + 1], S[S_INTEG + 2] = i0, i1, i2
    U0 = rax + kp0 * e0 + kd0 * (rvx - vx) + it0
    U1 = ray + kp1 * e1 + kd1 * (rvy - vy) + it1
    U2 = raz + kp2 * e2 + kd2 * (rvz - vz) + it2
    cy, sy = math.cos(yaw), math.sin(yaw)
    if not yaw_free:
        fx, fy = S[S_FLAT], S[S_FLAT + 1]
        U0 -= (cy * fx - sy * fy) / m
        U1 -= (sy * fx + cy * fy) / m
    psi_d = yaw if yaw_free else ref[R_YAW]
    gz = pmax(U2 + grav, 0.2 * grav)
    UF = m * math.sqrt(U0 * U0 + U1 * U1 + gz * gz)
    cp, sp = math.cos(psi_d), math.sin(psi_d)
    st = P[P_SINMT]
    mt = P[P_MAXTILT]
    phi_d = math.asin(pmin(pmax(m * (U0 * sp - U1 * cp) / UF, -st), st))
    theta_d = pmin(pmax(math.atan((U0 * cp + U1 * sp) / gz), -mt), mt)
    if P[P_DTAU] > 0 and S[S_PREV_OK] != 0.0:
        a = P[P_DA]
        r0, r1 = S[S_TRATE], S[S_TRATE + 1]
        r0 += a * ((phi_d - S[S_PREV]) / dt - r0)
        r1 += a * ((theta_d - S[S_PREV + 1]) / dt - r1)
        S[S_TRATE], S[S_TRATE + 1] = r0, r1
    S[S_PREV], S[S_PREV + 1] = phi_d, theta_d
    S[S_PREV_OK] = 1.0
    out[O_RPY], out[O_RPY + 1], out[O_RPY + 2] = phi_d, theta_d, psi_d

    # --- attitude backstepping SMC (eq. 28) -------------------------------------------------
    z10, z11, z12 = roll - phi_d, pitch - theta_d, _wrap(yaw - psi_d)
    ed0, ed1 = S[S_TRATE], S[S_TRATE + 1]
    if yaw_free:
        ed2 = 0.0
        edd0 = edd1 = edd2 = 0.0
    else:
        ed2 = ref[R_YAW_RATE]
        edd0 = edd1 = 0.0
        edd2 = ref[R_YAW_ACC]
    J00, J01, J02 = P[P_J], P[P_J + 1], P[P_J + 2]
    J10, J11, J12 = P[P_J + 3], P[P_J + 4], P[P_J + 5]
    J20, J21, J22 = P[P_J + 6], P[P_J + 7], P[P_J + 8]
    hx = J00 * wx + J01 * wy + J02 * wz
    hy = J10 * wx + J11 * wy + J12 * wz
    hz = J20 * wx + J21 * wy + J22 * wz
    cx, cyy, cz = wy * hz - wz * hy, wz * hx - wx * hz, wx * hy - wy * hx
    I00, I01, I02 = P[P_JINV], P[P_JINV + 1], P[P_JINV + 2]
    I10, I11, I12 = P[P_JINV + 3], P[P_JINV + 4], P[P_JINV + 5]
    I20, I21, I22 = P[P_JINV + 6], P[P_JINV + 7], P[P_JINV + 8]
    F0 = -(I00 * cx + I01 * cyy + I02 * cz)
    F1 = -(I10 * cx + I11 * cyy + I12 * cz)
    F2 = -(I20 * cx + I21 * cyy + I22 * cz)
    zd0, zd1, zd2 = wx - ed0, wy - ed1, wz - ed2
    if yaw_free:
        c, s_ = S[S_FC], S[S_FS]
        z10, z11 = c * z10 + s_ * z11, -s_ * z10 + c * z11
        zd0, zd1 = c * zd0 + s_ * zd1, -s_ * zd0 + c * zd1
        F0, F1 = c * F0 + s_ * F1, -s_ * F0 + c * F1
        edd0, edd1 = c * edd0 + s_ * edd1, -s_ * edd0 + c * edd1
    C0, C1, C2 = P[P_C], P[P_C + 1], P[P_C + 2]
    A0, A1, A2 = P[P_A], P[P_A + 1], P[P_A + 2]
    bl = P[P_BL]
    z2 = zd0 + C0 * z10
    s0 = A0 * z10 + z2
    dm0 = A0 * (z2 - C0 * z10) + F0 - edd0 + C0 * zd0
    z2 = zd1 + C1 * z11
    s1 = A1 * z11 + z2
    dm1 = A1 * (z2 - C1 * z11) + F1 - edd1 + C1 * zd1
    z2 = zd2 + C2 * z12
    s2 = A2 * z12 + z2
    dm2 = A2 * (z2 - C2 * z12) + F2 - edd2 + C2 * zd2
    if bl > 0:
        sw0 = pmin(pmax(s0 / bl, -1.0), 1.0)
        sw1 = pmin(pmax(s1 / bl, -1.0), 1.0)
        sw2 = pmin(pmax(s2 / bl, -1.0), 1.0)
    else:
        sw0, sw1, sw2 = _sign(s0), _sign(s1), _sign(s2)
    a0 = -dm0 - P[P_H] * (s0 + P[P_ALPHA] * sw0)
    a1 = -dm1 - P[P_H + 1] * (s1 + P[P_ALPHA + 1] * sw1)
    a2 = -dm2 - P[P_H + 2] * (s2 + P[P_ALPHA + 2] * sw2)
    if yaw_free:
        c, s_ = S[S_FC], S[S_FS]
        a0, a1, a2 = c * a0 - s_ * a1, s_ * a0 + c * a1, 0.0
        h_alpha = P[P_HA2]
        demand_norm = py_hypot(dm0, dm1)
    else:
        h_alpha = P[P_HA3]
        demand_norm = math.sqrt(dm0 * dm0 + dm1 * dm1 + dm2 * dm2)
    tx = J00 * a0 + J01 * a1 + J02 * a2
    ty = J10 * a0 + J11 * a1 + J12 * a2
    # yaw free: given up; optionally its rate damped in the allocator's null space
    tz = -J22 * P[P_YAW_DAMP] * wz if yaw_free else J20 * a0 + J21 * a1 + J22 * a2

    _allocate(P, S, UF, tx, ty, tz, out)
    if P[P_HASLAT] != 0.0:
        # B_lat @ (ĝ · trim_allocation(UF))
        nu = int(P[P_NU])
        f0 = 0.0
        f1 = 0.0
        for j in range(nu):
            ut = _npmin(_npmax(S[S_MFULL + 4 * j] * UF, P[P_CMIN + j]), P[P_CMAX + j])
            x = S[S_UG + j] * ut
            f0 += P[P_BLAT + j] * x
            f1 += P[P_BLAT + NU_MAX + j] * x
        S[S_FLAT], S[S_FLAT + 1] = f0, f1
    margin = _check_eq24(P, S, t, h_alpha, demand_norm, UF) if reconf else 0.0
    out[O_TEL], out[O_TEL + 1], out[O_TEL + 2] = s0, s1, s2
    out[O_TEL + 3], out[O_TEL + 4], out[O_TEL + 5] = z10, z11, z12
    out[O_TEL + 6], out[O_TEL + 7] = UF, S[S_XI]
    out[O_TEL + 8] = margin if math.isfinite(margin) else -1e9
    out[O_TEL + 9] = S[S_MODE]


# --- Python side -----------------------------------------------------------------------------

_RE_REMOVED = re.compile(r"rotor(\d+) removed \(failure\)(; yaw dropped)?")
_RE_OFF = re.compile(r"rotor(\d+) switched off \(eq\. 24 failed, ξ̂=(.*)\)(; yaw dropped)?")


def _rotation_products(al: ReconfigAllocator, c: float, s: float) -> tuple[np.ndarray, np.ndarray]:
    # the same numpy expressions as ReconfigAllocator._rows / _rebuild (same bits)
    R = np.array([[c, s], [-s, c]])
    return R @ al.B4[1:3], R @ (al.Jinv @ al.B4[1:])[:2]


def pack(ctrl: BacksteppingSMC) -> tuple[np.ndarray, np.ndarray]:
    """``(P, S)`` of a :class:`~controllers.backstepping.BacksteppingSMC` in its current state
    (after ``reset()``: the state a fresh controller starts from). The allocator's matrices are
    copied, not recomputed, so the kernel starts from numpy's bits."""
    if not isinstance(ctrl, BacksteppingSMC):
        raise TypeError(f"pack needs a BacksteppingSMC, got {type(ctrl).__name__}")
    g, p, al = ctrl.gains, ctrl.p, ctrl.alloc
    nu = al.nu
    if nu > NU_MAX:
        raise ValueError(f"{nu} actuators, the compiled path handles at most {NU_MAX}")
    P = np.zeros(P_N)
    P[P_NU] = nu
    P[P_DT] = ctrl.dt
    P[P_M] = p.mass
    P[P_GRAV] = p.gravity
    P[P_J : P_J + 9] = np.asarray(ctrl._Jl, dtype=float).ravel()
    P[P_JINV : P_JINV + 9] = np.asarray(ctrl._Jinvl, dtype=float).ravel()
    P[P_KP : P_KP + 3] = g.kp_pos
    P[P_KD : P_KD + 3] = g.kd_pos
    P[P_KI : P_KI + 3] = g.ki_pos
    P[P_ILIM] = g.i_limit
    P[P_MAXTILT] = g.max_tilt
    P[P_C : P_C + 3] = g.C
    P[P_A : P_A + 3] = g.A
    P[P_H : P_H + 3] = g.H
    P[P_ALPHA : P_ALPHA + 3] = g.alpha
    P[P_BL] = g.boundary
    P[P_DTAU] = g.deriv_tau
    P[P_HOLD] = g.eq24_hold
    P[P_TRIM_MARGIN] = g.eq24_trim_margin
    P[P_YAW_DAMP] = g.yaw_rate_damping
    P[P_RECONF] = 1.0 if g.reconfigure else 0.0
    P[P_PAPER] = 1.0 if al.weighting == "paper" else 0.0
    P[P_YDF] = al.yaw_drop_fraction
    P[P_GFB] = al.gain_fault_beta
    P[P_MING] = al.min_gain
    P[P_RTOL] = al.refresh_tol
    P[P_YSEC] = 1.0 if al.yaw_secondary else 0.0
    P[P_HA3] = ctrl._h_alpha3
    P[P_HA2] = ctrl._h_alpha2
    P[P_SINMT] = ctrl._sin_max_tilt
    P[P_DA] = ctrl._deriv_a
    P[P_HASLAT] = 1.0 if ctrl._has_lateral else 0.0
    P[P_MG] = p.mass * p.gravity
    for r in range(4):
        P[P_B4 + r * NU_MAX : P_B4 + r * NU_MAX + nu] = al.B4[r]
    for r in range(2):
        P[P_BLAT + r * NU_MAX : P_BLAT + r * NU_MAX + nu] = ctrl._B_lat[r]
    P[P_CMIN : P_CMIN + nu] = al.ctrl_min
    P[P_CMAX : P_CMAX + nu] = al.ctrl_max
    P[P_AZ : P_AZ + nu] = al.azimuth
    JB = al.Jinv @ al.B4[1:]
    for r in range(3):
        P[P_JB + r * NU_MAX : P_JB + r * NU_MAX + nu] = JB[r]
    for i in range(nu):
        angle = float(al.azimuth[i])
        c, s = math.cos(angle), math.sin(angle)
        P[P_FC + i], P[P_FS + i] = c, s
        RB, RJB = _rotation_products(al, c, s)
        for r in range(2):
            b = i * 2 * NU_MAX + r * NU_MAX
            P[P_RB + b : P_RB + b + nu] = RB[r]
            P[P_RJB + b : P_RJB + b + nu] = RJB[r]

    S = np.zeros(S_N)
    S[S_INTEG : S_INTEG + 3] = ctrl._integ
    if ctrl._prev_tilt is not None:
        S[S_PREV_OK] = 1.0
        S[S_PREV : S_PREV + 2] = ctrl._prev_tilt
    S[S_TRATE : S_TRATE + 2] = ctrl._tilt_rate
    if ctrl._eq24_fail_since is not None:
        S[S_FAIL_OK] = 1.0
        S[S_FAIL_SINCE] = ctrl._eq24_fail_since
    S[S_CLASSES : S_CLASSES + nu] = np.asarray(ctrl._classes, dtype=float)
    S[S_MAXCLASS] = ctrl._max_class
    S[S_FLAT : S_FLAT + 2] = ctrl._f_lat_b
    S[S_ACTIVE : S_ACTIVE + nu] = al.active
    S[S_NFAILED] = len(al.failed)
    S[S_FAILED : S_FAILED + len(al.failed)] = al.failed
    S[S_YAWDROP] = 1.0 if al.yaw_dropped else 0.0
    S[S_FRAME_IDX] = -1.0
    if al.yaw_dropped:
        hits = [i for i in range(nu) if float(al.azimuth[i]) == al.frame_angle]
        if hits:
            S[S_FRAME_IDX] = hits[0]
        elif al.frame_angle != 0.0:
            raise ValueError(f"frame angle {al.frame_angle!r} is no rotor's azimuth")
    S[S_FRAME_ANGLE] = al.frame_angle
    S[S_FC], S[S_FS] = al.frame_cos_sin
    S[S_EST : S_EST + nu] = al.est_gain
    S[S_UCMD : S_UCMD + nu] = al.u_cmd
    S[S_U : S_U + nu] = al.u
    S[S_EQUIV : S_EQUIV + nu] = al.equiv_gain
    S[S_XI] = al.xi_hat
    S[S_USED : S_USED + nu] = al._used_gain
    S[S_YAWFRAC] = al.yaw_fraction
    S[S_MODE] = al.mode_index
    k = al._Mfull.shape[1]
    S[S_K] = k
    for i in range(nu):
        S[S_MFULL + 4 * i : S_MFULL + 4 * i + k] = al._Mfull[i]
    S[S_UG : S_UG + nu] = al._ug
    if al._nz is not None:
        S[S_HAS_NZ] = 1.0
        S[S_NZ : S_NZ + nu] = al._nz
        S[S_BZ : S_BZ + nu] = al._Bz_full
    S[S_COND] = al.cond_att
    if len(ctrl.events) > NU_MAX:
        raise ValueError(f"{len(ctrl.events)} events, S holds {NU_MAX}")
    for n, (t, text) in enumerate(ctrl.events):
        b = S_EV + EV_W * n
        if (mo := _RE_REMOVED.fullmatch(text)) is not None:
            row = (t, EV_REMOVED, int(mo[1]) - 1, 0.0, mo[2] is not None)
        elif (mo := _RE_OFF.fullmatch(text)) is not None:
            row = (t, EV_SWITCHED_OFF, int(mo[1]) - 1, float(mo[2]), mo[3] is not None)
        else:
            raise ValueError(f"unknown event text {text!r}")
        S[b : b + EV_W] = row
    S[S_NEV] = len(ctrl.events)
    return P, S


def events(S: np.ndarray) -> list[tuple[float, str]]:
    """The events recorded in ``S``, formatted as ``BacksteppingSMC.events`` holds them."""
    res: list[tuple[float, str]] = []
    for n in range(int(S[S_NEV])):
        t, kind, i, xi, dropped = S[S_EV + EV_W * n : S_EV + EV_W * (n + 1)].tolist()
        tail = "; yaw dropped" if dropped else ""
        if kind == EV_REMOVED:
            res.append((t, f"rotor{int(i) + 1} removed (failure){tail}"))
        else:
            res.append((t, f"rotor{int(i) + 1} switched off (eq. 24 failed, ξ̂={xi:.2f}){tail}"))
    return res


def unpack(ctrl: BacksteppingSMC, S: np.ndarray, out: np.ndarray | None = None) -> None:
    """Write a kernel state back into the Python controller (the inverse of :func:`pack`), e.g.
    after a compiled flight, so that ``ctrl.events``, ``ctrl.alloc.mode`` and the rest read as
    if the Python controller had flown. The allocator's matrices are rebuilt by numpy from the
    discrete state (active rotors, frame, gains), i.e. they carry numpy's bits. ``out``: also
    restore ``desired_rpy`` and ``telemetry`` from the last step's output."""
    al = ctrl.alloc
    nu = al.nu
    S = np.asarray(S, dtype=float)
    ctrl._integ = S[S_INTEG : S_INTEG + 3].tolist()
    ctrl._prev_tilt = (tuple(S[S_PREV : S_PREV + 2].tolist()) if S[S_PREV_OK] != 0.0
                       else None)
    ctrl._tilt_rate = tuple(S[S_TRATE : S_TRATE + 2].tolist())
    ctrl._eq24_fail_since = float(S[S_FAIL_SINCE]) if S[S_FAIL_OK] != 0.0 else None
    ctrl._classes = S[S_CLASSES : S_CLASSES + nu].astype(int)
    ctrl._max_class = int(S[S_MAXCLASS])
    ctrl._f_lat_b = tuple(S[S_FLAT : S_FLAT + 2].tolist())
    ctrl.events = events(S)
    al.active = S[S_ACTIVE : S_ACTIVE + nu] != 0.0
    al.failed = [int(i) for i in S[S_FAILED : S_FAILED + int(S[S_NFAILED])]]
    al.yaw_dropped = bool(S[S_YAWDROP])
    al.frame_angle = float(S[S_FRAME_ANGLE])
    al.est_gain = S[S_EST : S_EST + nu].copy()
    al._used_gain = S[S_USED : S_USED + nu].copy()
    al._rebuild()
    al.u_cmd = S[S_UCMD : S_UCMD + nu].copy()
    al.u = S[S_U : S_U + nu].copy()
    al.equiv_gain = S[S_EQUIV : S_EQUIV + nu].copy()
    al.xi_hat = float(S[S_XI])
    al.yaw_fraction = float(S[S_YAWFRAC])
    al.mode_index = int(S[S_MODE])
    if out is not None:
        ctrl.desired_rpy[:] = out[O_RPY : O_RPY + 3]
        ctrl.telemetry[:] = out[O_TEL : O_TEL + len(ctrl.telemetry)]


def events_from_state(
    P: np.ndarray, S: np.ndarray, ctrl: BacksteppingSMC | None = None
) -> list[tuple[float, str]]:
    """:func:`events` with the signature the observer kernels use (``P`` and ``ctrl`` unused)."""
    return events(S)
