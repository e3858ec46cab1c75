"""The reconfigurable control allocation of seed 001 (§3.2, eqs. 20–27), generic over ``nu`` rotors.

Seed 001: Wang, Zhao, Bai et al., "Fault detection and self-reconfiguration for execution units of
a Hex-Rotor UAV based on multiple fault classification", Journal of Zhejiang University
(Engineering Science) 52(7), 2018 (docs/SPEC.md).

It is part of the backstepping SMC's law (:mod:`controllers.backstepping`, whose ``step`` calls
these ``@njit`` functions on its state) and of nothing else; this module imports neither that
controller nor its handle, :class:`controllers.reconfig.ReconfigAllocator`.

Notation. Our actuators take rotor thrust (N); the fault layer applies ``thrust_i = g_i × u_i``.
Seed 001's lift factor ratio k̂_i / k̄_i is the estimated gain ĝ_i, its K̂ = diag(ĝ), and its
Ω_i² (rotor speed squared, the input) is our command u_i. The effectiveness matrix ``B4`` (rows
Fz, τx, τy, τz, per newton of thrust) comes from :class:`uav_mj.params.NominalParams`; the
paper's B (eq. 21) is ``J⁻¹ B4[1:]`` (angular acceleration per newton), which only rescales rows.

Modes (``alloc_mode`` telemetry: 0 … 3):

``nominal`` / ``gain_fault``
    Pseudo-inverse allocation with the estimated gains (eq. 22). Default
    ``weighting="scaled"``: u = (B4 diag(ĝ))⁺ w, the minimum-norm command that produces w with the
    degraded rotors (a weak rotor gets a share ∝ ĝ², it is unloaded). ``weighting="paper"``: eq. 22
    as printed, u = diag(ĝ)⁻¹ B4⁺ w (the healthy thrust distribution, each command scaled up by
    1/ĝ: the weak rotor is driven towards saturation). Both give B4 diag(ĝ) u = w exactly when
    nothing saturates. Commands are then clipped to ``[ctrl_min, ctrl_max]``.
    Saturation-equivalent gain (eq. 23): a rotor that cannot reach its command acts as
    ``k̃_i = ĝ_i u_applied,i / u_cmd,i``; ξ̂ = ‖I − K̃ K̂⁻¹‖₂ = max_i |1 − u_applied,i / u_cmd,i|.
    The mode reads ``gain_fault`` from β̂ = 1 − ĝ ≥ 0.15 on an active rotor (seed 001's β̂).
``rotor_off``
    A failed (or switched-off) rotor's column is removed: B is 4 × (nu − 1) (eq. 25).
``yaw_dropped``
    When removing the rotor leaves another near zero or negative thrust at hover (the opposite
    rotor: seed 001 eq. 25 shows rotor 4 ≈ 0 when rotor 1 fails; in our tilted hex it is exactly
    0, because the null space of the 4×5 matrix has no component on rotor 4), yaw is given up:
    rows (Fz, τ_roll, τ_pitch) only, 3 × (nu − 1) (eq. 26), with roll/pitch expressed in a body
    frame rotated about z_b so that x_b lies along the failed arm (eq. 27: B̄₃ₓ₅). The rotation
    is orthogonal on the two torque rows, so the minimum-norm solution is the same as with the
    unrotated rows; what the frame changes is how the controller splits its roll/pitch channels
    (:mod:`controllers.backstepping`), which is what the paper uses it for ("to avoid the
    asymmetry of B₃ₓ₅ in roll and pitch making the controller diverge"). "Near zero": below
    ``yaw_drop_fraction`` of the mean hover thrust, or the hover wrench not reachable at all.

Stability criterion (eq. 24). From V̇₂ = −‖σ‖ (‖Hα‖ − ρ̂ ξ̂ ρ̃ ‖A(z₂ − C z₁) + F − η̈_d + C ż₁‖)
− ZᵀQZ ≤ 0: the switching term must dominate the allocation mismatch. The paper writes
ρ̂ = √λmax(BᵀB), ρ̃ = √λmin(BᵀB); for a 3 × 6 B the latter is literally 0, and the bound it comes
from is ‖B (I − K̃K̂⁻¹) B⁺‖ ≤ ‖B‖ ξ̂ ‖B⁺‖, so we take ρ̃ = ‖B⁺‖ = 1 / σ_min(B): the criterion is
``‖Hα‖ ≥ cond(B) ξ̂ ‖demand‖`` with B = J⁻¹ B4[torque rows, active] diag(ĝ) (2 rows, in the
failed-arm frame, with yaw dropped). The controller switches a gain-faulted rotor off when it
keeps failing (its guards: :mod:`controllers.backstepping`).

Allocator settings (not scenario gains): ``min_gain`` = 0.05, the lower clip of the gains used
for allocation (an active rotor at ĝ ≈ 0 should be failed); ``refresh_tol`` = 5e-3, the
pseudo-inverse is recomputed only when a gain moved by more than this (about 3σ of the bank's
converged estimate noise, so it is not rebuilt on noise every step); ``yaw_secondary`` (ours, on
when ``yaw_rate_damping > 0``): with yaw dropped, the yaw torque the controller still passes is
realised as a *secondary* objective, in the null space of the three kept rows, scaled back so
that no command leaves its limits (``yaw_fraction`` = the λ used); roll, pitch and thrust are
never traded for it. :class:`controllers.reconfig.ReconfigAllocator` is a Python handle on these
functions (stand-alone, or ``BacksteppingSMC.alloc`` on the controller's own state).

Layout. The functions work on a law's parameter and state vectors ``P``, ``S`` (float64), of
which the allocation owns the first ``P_ALLOC_N`` and ``S_ALLOC_N`` slots (:func:`pack_allocator`
fills them; the backstepping law's own slots follow). Per-actuator blocks have ``NU_MAX`` slots,
matrix rows are stored with stride ``NU_MAX``:

==============  ============  =========================================================
``P`` offset    size          content
==============  ============  =========================================================
P_NU            1             number of rotors nu
P_PAPER         1             weighting: 1 "paper", 0 "scaled"
P_YDF           1             yaw_drop_fraction
P_GFB           1             gain_fault_beta (β̂ from which the mode is gain_fault)
P_MING          1             min_gain
P_RTOL          1             refresh_tol
P_YSEC          1             yaw_secondary (1/0)
P_MG            1             mass · gravity (the hover thrust of ``_yaw_drop_needed``)
P_B4            4 × NU_MAX    B4 rows Fz, τx, τy, τz
P_CMIN, P_CMAX  NU_MAX each   command limits
P_AZ            NU_MAX        rotor azimuths atan2(y, x)
P_FC, P_FS      NU_MAX each   cos, sin of the azimuths (the failed-arm frame)
P_JB            3 × NU_MAX    J⁻¹ B4[1:] (B of eq. 21, NumPy's product)
P_RB            NU_MAX × 2 ×  per axis rotor i: R_iᵀ B4[1:3] (NumPy's product)
                NU_MAX
P_RJB           NU_MAX × 2 ×  per axis rotor i: R_iᵀ (J⁻¹ B4[1:])[:2] (NumPy's product)
                NU_MAX
==============  ============  =========================================================

==============  ============  =========================================================
``S`` offset    size          content
==============  ============  =========================================================
S_ACTIVE        NU_MAX        rotor active (1/0)
S_NFAILED       1             number of removed rotors
S_FAILED        NU_MAX        removed rotors, in removal order
S_YAWDROP       1             yaw dropped (1/0)
S_FRAME_IDX     1             rotor whose arm is the frame's x axis (−1: angle 0)
S_FRAME_ANGLE   1             the failed-arm frame's angle, rad
S_FC, S_FS      1, 1          its cos, sin
S_EST           NU_MAX        estimated gains ĝ (last diagnosis)
S_UCMD, S_U     NU_MAX each   commanded and clipped commands of the last allocation
S_EQUIV         NU_MAX        saturation-equivalent gains k̃ (eq. 23)
S_XI            1             ξ̂ (eq. 23)
S_USED          NU_MAX        gains the allocation was built with (ĝ clipped to min_gain)
S_YAWFRAC       1             λ of the secondary yaw objective
S_MODE          1             mode index (:data:`MODES`)
S_K             1             rows of the allocation (4, or 3 with yaw dropped)
S_MFULL         NU_MAX × 4    allocation matrix (row i: rotor i, zero when removed; column 0:
                              the trim allocation per newton of Fz)
S_UG            NU_MAX        gains as used, 0 for removed rotors
S_HAS_NZ        1             the secondary yaw direction exists (1/0)
S_NZ, S_BZ      NU_MAX each   that direction n, and the achieved yaw row
S_COND          1             cond(B) of eq. 24 (inf: no rotor left)
==============  ============  =========================================================

``S[:S_ALLOC_N]`` is what ``ReconfigAllocator.reset`` restores. Arithmetic: the float semantics
of the Python allocator this code replaced (numba's ``min``/``max`` follow Python's rule for two
floats; NumPy's NaN rules where that code used NumPy: ``_npmin``/``_npmax``, ``np.max``);
matrix products are sums in index order; pseudo-inverses, least squares and singular values
come from numba's LAPACK binding. The nominal allocation is NumPy's (:func:`pack_allocator`:
the bits the recorded traces start from); every rebuild in flight is :func:`_rebuild`'s.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from uav_mj.control.layout import A_EST_GAIN, NU_MAX, O_CMD
from uav_mj.errors import ConfigError
from uav_mj.linalg import cond_wide, pinv_wide
from uav_mj.params import NominalParams

__all__ = ["MODES", "P_ALLOC_N", "S_ALLOC_N", "condition_number", "pack_allocator"]

#: allocation modes, by ``S[S_MODE]`` (the ``alloc_mode`` telemetry)
MODES = ("nominal", "gain_fault", "rotor_off", "yaw_dropped")

# --- P: the allocation's parameters (a law that uses it puts its own after P_ALLOC_N) -----------
P_NU = 0
P_PAPER = 1
P_YDF = 2
P_GFB = 3
P_MING = 4
P_RTOL = 5
P_YSEC = 6
P_MG = 7
P_B4 = 8
P_CMIN = P_B4 + 4 * NU_MAX
P_CMAX = P_CMIN + NU_MAX
P_AZ = P_CMAX + NU_MAX
P_FC = P_AZ + NU_MAX
P_FS = P_FC + NU_MAX
P_JB = P_FS + NU_MAX
P_RB = P_JB + 3 * NU_MAX
P_RJB = P_RB + NU_MAX * 2 * NU_MAX
P_ALLOC_N = P_RJB + NU_MAX * 2 * NU_MAX

# --- S: the allocation's state (likewise, the law's own after S_ALLOC_N) -------------------------
S_ACTIVE = 0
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
S_ALLOC_N = S_COND + 1

_EPS = float(np.finfo(float).eps)


# --- NumPy-semantics scalar helpers ------------------------------------------------------------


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


# --- the allocation (seed 001 eqs. 20–27; module docstring) ------------------------------------


@njit(cache=True)
def _active_index(P, S):
    """Indices of the active rotors, ascending."""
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
    """The allocation of the current mode with the gains in use: eq. 22 (all rows), eq. 25 (the
    removed rotors' columns dropped), eqs. 26–27 (yaw dropped: rows Fz and τ_roll, τ_pitch in
    the failed-arm frame); then the secondary yaw direction and eq. 24's cond(B). The only
    place that allocates (rare: a mode change, or a gain beyond ``refresh_tol``)."""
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
    M = np.empty((0, 0))  # (B diag ĝ)⁺ below, reused for the yaw direction
    if na > 0:
        if P[P_PAPER] != 0.0:
            # eq. 22 as printed: diag(ĝ)⁻¹ B⁺ (the healthy distribution, scaled up by 1/ĝ)
            M = pinv_wide(Ba, k, na)
            for ii in range(na):
                gi = S[S_USED + idx[ii]]
                for r in range(k):
                    S[S_MFULL + 4 * idx[ii] + r] = M[ii, r] / gi
        else:
            # (B diag ĝ)⁺: the minimum-norm command with the degraded rotors
            M = pinv_wide(A, k, na)
            for ii in range(na):
                for r in range(k):
                    S[S_MFULL + 4 * idx[ii] + r] = M[ii, r]
    # removed rotors keep a zero row of the matrix: the clip then commands ctrl_min
    S[S_K] = k
    # gains as used, 0 for removed rotors (k̃ with nothing saturated; the lateral force)
    for j in range(NU_MAX):
        S[S_UG + j] = S[S_USED + j] if (j < nu and S[S_ACTIVE + j] != 0.0) else 0.0
    # yaw as a secondary objective with yaw dropped: n (nu,) with rows·n = 0 and yaw·n = 1,
    # the minimum-norm such direction (null-space projection of the yaw row, A the achieved
    # rows per unit command in both weightings)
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
        Ap = M if P[P_PAPER] == 0.0 else pinv_wide(A, k, na)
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
    # the paper's B (eq. 21, angular acceleration per unit command of the active rotors, in
    # the failed-arm frame with yaw dropped) and its condition number: ρ̂ ρ̃ of eq. 24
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
        S[S_COND] = cond_wide(Bat, kk, na)


@njit(cache=True)
def _mode_without_est(P, S):
    """The mode from the state: rotor_off / yaw_dropped once a rotor is removed, else
    gain_fault when β̂ = 1 − ĝ ≥ gain_fault_beta on an active rotor (NumPy's max: a NaN among
    the active ĝ gives 'nominal')."""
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
    """Would the 4-row allocation leave a rotor near zero or negative thrust at hover (below
    ``yaw_drop_fraction`` of the mean hover thrust), or not reach the hover wrench at all?"""
    idx = _active_index(P, S)
    n = idx.size
    if n < 4:  # fewer rotors than rows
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
    if math.sqrt(ss) > 1e-6 * w0:  # the hover wrench is not reachable
        return True
    if P[P_PAPER] != 0.0:  # the hover share as eq. 22 prints it: diag(ĝ)⁻¹ B⁺ w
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
    """Give up yaw (eqs. 26–27): roll/pitch rows in the frame whose x lies on rotor i's arm."""
    S[S_FRAME_IDX] = i
    S[S_FRAME_ANGLE] = P[P_AZ + i]
    S[S_FC] = P[P_FC + i]
    S[S_FS] = P[P_FS + i]
    S[S_YAWDROP] = 1.0
    _rebuild(P, S)
    _mode_without_est(P, S)


@njit(cache=True)
def _fail(P, S, i):
    """Remove rotor ``i`` (eq. 25); True if yaw had to be dropped as a consequence."""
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
    """Use the estimated effectiveness ĝ (``aux``'s est_gain; failed rotors' values are
    ignored): rebuilt only when an active rotor's gain, clipped to ``min_gain``, moved by more
    than ``refresh_tol``; then the mode."""
    nu = int(P[P_NU])
    mg = P[P_MING]
    tol = P[P_RTOL]
    tot = 0.0
    for j in range(nu):
        v = aux[A_EST_GAIN + j]
        S[S_EST + j] = v
        tot += v
    if not math.isnan(tot):  # no NaN: the test on floats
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
    """Rotor commands for the body wrench [Fz, τx, τy, τz] into ``out[O_CMD:]`` (and ``S_U``),
    clipped to the limits, with eq. 23's k̃ and ξ̂. With yaw dropped τz is ignored, or
    (``yaw_secondary``) realised only in the null space of the kept rows and only as far as the
    limits allow (``S_YAWFRAC``)."""
    nu = int(P[P_NU])
    if S[S_YAWDROP] != 0.0:
        c, s = S[S_FC], S[S_FS]
        w0, w1, w2, w3 = Fz, c * tx + s * ty, -s * tx + c * ty, 0.0
        four = False
    else:
        w0, w1, w2, w3 = Fz, tx, ty, tz
        four = True
    for i in range(nu):  # zero rows for removed rotors
        b = S_MFULL + 4 * i
        acc = S[b] * w0 + S[b + 1] * w1 + S[b + 2] * w2
        if four:
            acc = acc + S[b + 3] * w3
        S[S_UCMD + i] = acc
    if S[S_HAS_NZ] != 0.0 and tz != 0.0:
        # secondary yaw: u0 + λ n (τz − τz(u0)), λ ∈ [0, 1] the largest keeping every active
        # command in its limits (u0's own excursions are left to the clip: λ never makes them
        # worse)
        bz = 0.0
        for i in range(nu):
            bz += S[S_BZ + i] * S[S_UCMD + i]
        d = tz - bz
        lam = 1.0
        for i in range(nu):
            y = S[S_NZ + i] * d
            if y != 0.0:  # np.flatnonzero: NaN counts as non-zero
                u0 = S[S_UCMD + i]
                room = P[P_CMAX + i] - u0 if y > 0 else P[P_CMIN + i] - u0
                lam = min(lam, max(0.0, room / y))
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
    # eq. 23: a rotor that cannot reach its command acts as k̃ = ĝ u_applied / u_cmd;
    # ξ̂ = max |1 − u_applied / u_cmd| over the active rotors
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
    # np.max semantics: a NaN anywhere gives NaN; initial=0 (the deviations are ≥ 0 anyway)
    S[S_XI] = math.nan if math.isnan(tot) else max(xi, 0.0)


@njit(cache=True)
def _trim_command(P, S, j, Fz):
    """Rotor j's command for the wrench [Fz, 0, 0, 0] (weight only), clipped to its limits;
    the state is not changed."""
    # = row j of the allocation times [Fz, 0, 0, 0]: the zero entries add exact zeros
    return _npmin(_npmax(S[S_MFULL + 4 * j] * Fz, P[P_CMIN + j]), P[P_CMAX + j])


@njit(cache=True)
def _trim_margin(P, S, Fz):
    """Smallest distance of the trim allocation ([Fz, 0, 0, 0]) to the command limits, in units
    of the mean trim thrust per active rotor: 0 means a rotor is already at a limit when only
    the weight is carried. The state is not changed."""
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
    return min(lo_min, hi_min)


@njit(cache=True)
def _eq24_rhs(cond, xi, demand):
    """Right-hand side of eq. 24, cond(B) ξ̂ ‖demand‖ (ρ̃ read as 1/σ_min(B): module doc)."""
    return cond * xi * demand


# --- Python side: the nominal allocation ---------------------------------------------------------


def condition_number(B: np.ndarray) -> float:
    """σ_max / σ_min of B (k, n), k ≤ n; inf if rank-deficient: ρ̂ ρ̃ of eq. 24 (NumPy's SVD)."""
    sv = np.linalg.svd(B, compute_uv=False)
    return float(sv[0] / sv[-1]) if sv.size and sv[-1] > 0 else math.inf


def pack_allocator(params: NominalParams, weighting: str = "scaled",
                   yaw_drop_fraction: float = 0.05, gain_fault_beta: float = 0.15,
                   min_gain: float = 0.05, refresh_tol: float = 5e-3,
                   yaw_secondary: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """``(P, S)`` of the allocation alone (``P_ALLOC_N``, ``S_ALLOC_N`` long; a law puts them
    at the start of its own vectors): the airframe's constants, the settings (module
    docstring) and the nominal allocation, all rotors active and ĝ = 1. That allocation, its
    condition number and the rotated rows are NumPy's (the bits the recorded traces start
    from); every rebuild in flight is the kernel's.
    """
    if weighting not in ("scaled", "paper"):
        raise ConfigError(f"weighting must be 'scaled' or 'paper', got {weighting!r}",
                          key="controller.gains.weighting")
    B4 = np.asarray(params.B4, dtype=float)
    if B4.shape[0] != 4:
        raise ConfigError(f"params.B4 must have 4 rows, has shape {B4.shape}")
    nu = B4.shape[1]
    if nu > NU_MAX:
        raise ConfigError(f"{nu} actuators, the law handles at most {NU_MAX}")
    Jinv = np.linalg.inv(np.asarray(params.inertia, dtype=float))
    pos = np.asarray(params.rotor_pos_b, dtype=float)
    azimuth = np.arctan2(pos[:, 1], pos[:, 0])
    P = np.zeros(P_ALLOC_N)
    P[P_NU] = nu
    P[P_PAPER] = 1.0 if weighting == "paper" else 0.0
    P[P_YDF] = float(yaw_drop_fraction)
    P[P_GFB] = float(gain_fault_beta)
    P[P_MING] = float(min_gain)
    P[P_RTOL] = float(refresh_tol)
    P[P_YSEC] = 1.0 if yaw_secondary else 0.0
    P[P_MG] = params.mass * params.gravity
    for r in range(4):
        P[P_B4 + r * NU_MAX : P_B4 + r * NU_MAX + nu] = B4[r]
    P[P_CMIN : P_CMIN + nu] = np.asarray(params.ctrl_min, dtype=float)
    P[P_CMAX : P_CMAX + nu] = np.asarray(params.ctrl_max, dtype=float)
    P[P_AZ : P_AZ + nu] = azimuth
    JB = Jinv @ B4[1:]
    for r in range(3):
        P[P_JB + r * NU_MAX : P_JB + r * NU_MAX + nu] = JB[r]
    for i in range(nu):
        angle = float(azimuth[i])
        c, s = math.cos(angle), math.sin(angle)
        P[P_FC + i], P[P_FS + i] = c, s
        # Rᵀ, body (τx, τy) → the frame whose x lies on rotor i's arm (eq. 27)
        R = np.array([[c, s], [-s, c]])
        RB, RJB = R @ B4[1:3], R @ JB[:2]
        for r in range(2):
            b = i * 2 * NU_MAX + r * NU_MAX
            P[P_RB + b : P_RB + b + nu] = RB[r]
            P[P_RJB + b : P_RJB + b + nu] = RJB[r]

    S = np.zeros(S_ALLOC_N)
    act = np.ones(nu, dtype=bool)
    g = np.ones(nu)
    S[S_ACTIVE : S_ACTIVE + nu] = 1.0
    S[S_FRAME_IDX] = -1.0
    S[S_FC], S[S_FS] = math.cos(0.0), math.sin(0.0)
    S[S_EST : S_EST + nu] = 1.0
    S[S_EQUIV : S_EQUIV + nu] = 1.0
    S[S_USED : S_USED + nu] = g
    S[S_K] = 4
    # the nominal allocation as _rebuild builds it, in NumPy (see above)
    M = np.linalg.pinv(B4[:, act] * g[act]) if weighting == "scaled" else (
        np.linalg.pinv(B4[:, act]) / g[act][:, None])
    for i in range(nu):
        S[S_MFULL + 4 * i : S_MFULL + 4 * i + 4] = M[i]
    S[S_UG : S_UG + nu] = g
    S[S_COND] = condition_number(JB[:, act] * g[act])
    return P, S
