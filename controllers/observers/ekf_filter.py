"""The EKF predict/update of every filter of the bank, and the bank's small per-step helpers.

Called by the bank's one compiled step (:func:`controllers.observers.ekf_bank.step`, the law
that flies on both callbacks); nothing here decides anything. The model and the equations are in
the :mod:`controllers.observers.ekf_bank` docstring (seed 001 eqs. 5–18, SPEC §5);
:func:`filter_step_into` is that filter written as explicit loops over the ``nu`` filters and
their small fixed-size matrices, in place, allocation-free:

* the state prediction (seed 001 eqs. 5, 9, 10 with our motor-lag and drag model) and the
  augmented Jacobian Φ̄_i (eqs. 13–15) with √S folded in, S Φ̄ P Φ̄ᵀ = (√S Φ̄) P (√S Φ̄)ᵀ (eq. 18);
* the covariance prediction with the optional ``q_thrust_rel`` term Γ̄ Q_u Γ̄ᵀ (eq. 16);
* the update with H = [I₆ 0] (eq. 17), νᵀS⁻¹ν and ln|S| for the decision, the Joseph form,
  the symmetrisation, and the every-8th-step divergence guards.

How it computes (fixed: the golden traces are bit for bit, so any change of order is a change of
results):

* the 6×6 innovation covariance S is factorised once by Cholesky, S = L Lᵀ (S is symmetric
  positive definite: R > 0); the gain rows K = P⁻Hᵀ L⁻ᵀ L⁻¹, S⁻¹ν, ln|S| = 2 ln Π L_jj and the
  Joseph term K S Kᵀ = (P⁻Hᵀ L⁻ᵀ)(P⁻Hᵀ L⁻ᵀ)ᵀ all come from it (divisions by L_jj as products
  with 1/L_jj);
* every sum is taken in a fixed order; the structural zeros of Φ̄ (its a-columns, the a- and
  g-rows) are skipped, which drops exact ``+ 0·x`` terms only;
* IEEE semantics (no fastmath: no reassociation, no FMA contraction), numpy's error model.

:func:`pairwise_sum_into` is numpy's pairwise summation (the decision re-sums its window with it
once per window, so the running sum never drifts); :func:`drag_specific_force_into` and
:func:`observable_into` are the drag specific force and the observability gate of one step.

numba caching: ``cache=True`` writes the machine code next to this file (``__pycache__``); it
does not notice edits to these functions from the functions that call them in ``ekf_bank``:
after editing this file, delete the package's ``__pycache__/*.nbi, *.nbc``.
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = [
    "drag_specific_force_into",
    "filter_step_into",
    "filter_work_size",
    "motor_lag_into",
    "observable_into",
    "pairwise_sum_into",
]

# IEEE semantics kept (no fastmath: no reassociation, no FMA contraction); numpy's error model
# (x/0 → inf, no ZeroDivisionError check); no GIL needed.
_njit = numba.njit(cache=True, error_model="numpy", nogil=True)


@_njit
def filter_work_size(nu):
    """Floats of work space :func:`filter_step_into` needs for ``nu`` filters."""
    return 12 * nu + 400


@_njit
def filter_step_into(x, P, nis, nis_logdet, Tm, Tn, base, z, a_drag, use_drag, clamp, Cbase,
                     Gstack, A0, A0S, sqS, Qmat, Rmat, q2, gain_lo, gain_hi, p_gain_max, work):
    """One predict/update of all ``nu`` filters, in place (seed 001 eq. 18; model: ekf_bank).

    Parameters (arrays float64; ``nu`` filters)
    ----------
    x : (nu, 7)
        States [p, q, r, a_x, a_y, a_z, g_i]; overwritten with the updated states.
    P : (nu, 7, 7)
        Covariances; overwritten with the updated (symmetrised) covariances.
    nis, nis_logdet : (nu,)
        Written: νᵀS⁻¹ν and νᵀS⁻¹ν + ln|S| of each filter.
    Tm, Tn : (nu,)
        Lagged thrusts: the period mean T̄ (drives ω⁺) and the value at the sample T⁺ (a⁺).
    base : (nu,)
        Gains every other filter assumes for each rotor (1 healthy, the trusted estimate of a
        rotor declared faulty: the re-basing of the decision).
    z : (6,)
        Measurement [gyro; accelerometer].
    a_drag : (3,), use_drag : bool
        Drag specific force, added to the predicted a⁺ when ``use_drag``.
    clamp : bool
        Apply the divergence guards (gain bounds, cap of the gain variance) after the update.
    Cbase, Gstack, A0, A0S, sqS, Qmat, Rmat
        Constants of the bank (``ekf_bank.pack``): [dt J⁻¹B_τ; B_F/m] (6, nu); the map
        ω ↦ [M(ω)dt, ½M(ω)dt, √S M(ω)dt] (3, 27), M(ω) = J⁻¹([Jω]× − [ω]×J); A0 = I − dt J⁻¹D_ω
        and √S A0 (3, 3); √S; Q_x (7, 7); R (6, 6).
    q2 : float
        ``q_thrust_rel ** 2`` (the Γ̄ Q_u Γ̄ᵀ term is skipped when 0).
    gain_lo, gain_hi, p_gain_max : float
        ``gain_bounds`` and ``p_gain_max`` of the divergence guards.
    work : (≥ filter_work_size(nu),)
        Work space, contents irrelevant: the function allocates nothing, so the compiled
        flight path can run it from a ``cfunc``.
    """
    nu = x.shape[0]
    o = 0
    C6 = work[o:o + 6 * nu].reshape((6, nu))  # d[ω⁺; a⁺]/dg_j
    o += 6 * nu
    gam = work[o:o + 6 * nu].reshape((6, nu))
    o += 6 * nu
    w0 = work[o:o + 6]  # [dt·ω̇, a] with the assumed gains
    GG = work[o + 6:o + 42].reshape((6, 6))  # Σ_j γ_j γ_jᵀ over all rotors
    A = work[o + 42:o + 51].reshape((3, 3))  # √S ∂ω⁺/∂ω
    Ah = work[o + 51:o + 60].reshape((3, 3))  # A0 + ½ dt M(ω)
    phi = work[o + 60:o + 66]  # √S ∂[ω⁺; a⁺]/∂g_i
    xp = work[o + 66:o + 73]
    T = work[o + 73:o + 122].reshape((7, 7))  # Φ̄ P
    Pp = work[o + 122:o + 171].reshape((7, 7))  # P⁻
    S = work[o + 171:o + 207].reshape((6, 6))
    L = work[o + 207:o + 243].reshape((6, 6))  # only its strict lower part is read
    rdiag = work[o + 243:o + 249]  # 1 / L_jj
    V = work[o + 249:o + 291].reshape((7, 6))
    K = work[o + 291:o + 333].reshape((7, 6))
    KHP = work[o + 333:o + 382].reshape((7, 7))
    v = work[o + 382:o + 388]
    y = work[o + 388:o + 394]
    inn = work[o + 394:o + 400]
    # --- quantities shared by all filters ----------------------------------------------------
    # C6[:, j] = d[ω⁺; a⁺]/dg_j for every rotor j (period-mean thrust for ω, end thrust for a);
    # w0 = [dt·ω̇, a] with the assumed gains (base)
    for r in range(6):
        acc = 0.0
        for j in range(nu):
            c = Cbase[r, j] * (Tm[j] if r < 3 else Tn[j])
            C6[r, j] = c
            acc += c * base[j]
        w0[r] = acc
    if use_drag:
        for r in range(3):
            w0[3 + r] += a_drag[r]
    if q2 > 0.0:
        # Γ̄_i Γ̄_iᵀ = Σ_{j≠i} γ_j γ_jᵀ = (all columns) − (own column i), γ_j = C6[:, j] base_j
        # (seed 001 eq. 16: Γ̄_i is Γ with column i zeroed; Γ's column j is ∂x⁺/∂ln T_j)
        for r in range(6):
            for j in range(nu):
                gam[r, j] = C6[r, j] * base[j]
        for r in range(6):
            for s in range(6):
                acc = 0.0
                for j in range(nu):
                    acc += gam[r, j] * gam[s, j]
                GG[r, s] = acc

    for f in range(nu):
        o0 = x[f, 0]
        o1 = x[f, 1]
        o2 = x[f, 2]
        d = x[f, 6] - base[f]  # the filter's own gain relative to what the others assume
        # --- state prediction ------------------------------------------------------------------
        # ω⁺ = (A0 + ½ dt M(ω)) ω + inputs, since J⁻¹(ω × Jω) = −½ M(ω) ω; the rate Jacobian
        # √S ∂ω⁺/∂ω = √S (A0 + dt M(ω)) (√S folded in)
        for r in range(3):
            for c in range(3):
                k = 3 * r + c
                m1 = o0 * Gstack[0, 9 + k] + o1 * Gstack[1, 9 + k] + o2 * Gstack[2, 9 + k]
                m2 = o0 * Gstack[0, 18 + k] + o1 * Gstack[1, 18 + k] + o2 * Gstack[2, 18 + k]
                Ah[r, c] = m1 + A0[r, c]
                A[r, c] = m2 + A0S[r, c]
        # rotor i's input column moved into the state Jacobian (eqs. 13–15), √S folded in
        for r in range(6):
            phi[r] = C6[r, f] * sqS
        for r in range(6):
            xp[r] = C6[r, f] * d + w0[r]
        for r in range(3):
            xp[r] += Ah[r, 0] * o0 + Ah[r, 1] * o1 + Ah[r, 2] * o2
        xp[6] = x[f, 6]

        # --- covariance prediction: P⁻ = Φ̄ P Φ̄ᵀ (+ q² Γ̄Γ̄ᵀ) + Q, structural zeros skipped ------
        for c in range(7):
            p6 = P[f, 6, c]
            for r in range(3):
                T[r, c] = (A[r, 0] * P[f, 0, c] + A[r, 1] * P[f, 1, c] + A[r, 2] * P[f, 2, c]
                           + phi[r] * p6)
            for r in range(3, 6):
                T[r, c] = phi[r] * p6
            T[6, c] = sqS * p6
        for r in range(7):
            t6 = T[r, 6]
            for s in range(3):
                Pp[r, s] = T[r, 0] * A[s, 0] + T[r, 1] * A[s, 1] + T[r, 2] * A[s, 2] + t6 * phi[s]
            for s in range(3, 6):
                Pp[r, s] = t6 * phi[s]
            Pp[r, 6] = t6 * sqS
        if q2 > 0.0:
            # Γ̄ Γ̄ᵀ = (all columns) − (own column i)
            for r in range(6):
                for s in range(6):
                    Pp[r, s] += q2 * (GG[r, s] - gam[r, f] * gam[s, f])
        for r in range(7):
            for s in range(7):
                Pp[r, s] += Qmat[r, s]

        # --- update with H = [I6 0] -------------------------------------------------------------
        for r in range(6):
            inn[r] = z[r] - xp[r]
            for s in range(6):
                S[r, s] = Pp[r, s] + Rmat[r, s]
        # Cholesky S = L Lᵀ from S's lower triangle; ln|S| = 2 ln Π L_jj
        det_l = 1.0
        for j in range(6):
            acc = S[j, j]
            for k in range(j):
                acc -= L[j, k] * L[j, k]
            ljj = math.sqrt(acc)
            det_l *= ljj
            rd = 1.0 / ljj
            rdiag[j] = rd
            for i in range(j + 1, 6):
                acc = S[i, j]
                for k in range(j):
                    acc -= L[i, k] * L[j, k]
                L[i, j] = acc * rd
        logdet = 2.0 * math.log(det_l)
        # rows of V = P⁻Hᵀ L⁻ᵀ (forward solves) and of K = P⁻Hᵀ S⁻¹ = V L⁻¹ (back solves)
        for r in range(7):
            for i in range(6):
                acc = Pp[r, i]
                for k in range(i):
                    acc -= L[i, k] * V[r, k]
                V[r, i] = acc * rdiag[i]
            for i in range(5, -1, -1):
                acc = V[r, i]
                for k in range(i + 1, 6):
                    acc -= L[k, i] * K[r, k]
                K[r, i] = acc * rdiag[i]
        # y = S⁻¹ ν, νᵀS⁻¹ν
        for i in range(6):
            acc = inn[i]
            for k in range(i):
                acc -= L[i, k] * v[k]
            v[i] = acc * rdiag[i]
        for i in range(5, -1, -1):
            acc = v[i]
            for k in range(i + 1, 6):
                acc -= L[k, i] * y[k]
            y[i] = acc * rdiag[i]
        q = 0.0
        for k in range(6):
            q += y[k] * inn[k]
        nis[f] = q
        nis_logdet[f] = q + logdet
        for r in range(7):  # x⁺ = x⁻ + K ν
            acc = 0.0
            for k in range(6):
                acc += K[r, k] * inn[k]
            x[f, r] = xp[r] + acc
        # Joseph form (I − KH)P⁻(I − KH)ᵀ + KRKᵀ, expanded exactly (for any K) with H = [I6 0]:
        #   P⁺ = K S Kᵀ + P⁻ − K H P⁻ − (K H P⁻)ᵀ,  K S Kᵀ = (K L)(K L)ᵀ = V Vᵀ, symmetrised.
        # Joseph keeps P symmetric positive definite under round-off and for a non-optimal gain,
        # where the short form (I − KH)P⁻ can lose definiteness (filterpy's choice too); the
        # averaging of (r, s) and (s, r) removes the round-off asymmetry.
        for r in range(7):
            for s in range(7):
                acc = 0.0
                for k in range(6):
                    acc += K[r, k] * Pp[s, k]
                KHP[r, s] = acc
        for r in range(7):
            for s in range(r, 7):
                acc = 0.0
                for k in range(6):
                    acc += V[r, k] * V[s, k]  # V Vᵀ, symmetric bit for bit
                a = acc + Pp[r, s] - KHP[r, s] - KHP[s, r]
                b = acc + Pp[s, r] - KHP[s, r] - KHP[r, s]
                p_ = (a + b) * 0.5
                P[f, r, s] = p_
                P[f, s, r] = p_

    # --- divergence guards (not part of the filter) ----------------------------------------------
    # the gain state is clamped to gain_bounds, and a gain variance above p_gain_max scales the
    # gain row and column of every filter's P so that P_gg = p_gain_max: a switched-off rotor is
    # unobservable and S inflates its variance by S per step. The caller applies them every 8th
    # step only, which is enough (S⁸ ≈ 1.37 for S = 1.04) and they are inactive in normal use.
    if clamp:
        over = False
        bad = False
        for f in range(nu):
            g_ = x[f, 6]
            if g_ < gain_lo:
                g_ = gain_lo
            if g_ > gain_hi:
                g_ = gain_hi
            x[f, 6] = g_
            p66 = P[f, 6, 6]
            if p66 != p66:
                bad = True  # NaN anywhere: the cap is not applied (the flight diverges anyway)
            elif p66 > p_gain_max:
                over = True
        if over and not bad:
            for f in range(nu):
                fac = math.sqrt(min(1.0, p_gain_max / P[f, 6, 6]))
                for c in range(7):
                    P[f, 6, c] *= fac
                for r in range(7):
                    P[f, r, 6] *= fac


# ----------------------------------------------------------------------------------------------
# Per-step helpers of the bank and of the decision
# ----------------------------------------------------------------------------------------------


@_njit
def _pairwise_block(a, lo, n):
    """numpy's pairwise summation of ``a[lo:lo + n]`` for n ≤ 128 (8 accumulators)."""
    if n < 8:
        res = 0.0
        for i in range(lo, lo + n):
            res += a[i]
        return res
    r0 = a[lo]
    r1 = a[lo + 1]
    r2 = a[lo + 2]
    r3 = a[lo + 3]
    r4 = a[lo + 4]
    r5 = a[lo + 5]
    r6 = a[lo + 6]
    r7 = a[lo + 7]
    i = 8
    stop = n - n % 8
    while i < stop:
        r0 += a[lo + i]
        r1 += a[lo + i + 1]
        r2 += a[lo + i + 2]
        r3 += a[lo + i + 3]
        r4 += a[lo + i + 4]
        r5 += a[lo + i + 5]
        r6 += a[lo + i + 6]
        r7 += a[lo + i + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[lo + i]
        i += 1
    return res


@_njit
def pairwise_sum_into(a, lo, n, st):
    """``a[lo:lo + n].sum()`` exactly as numpy computes it (pairwise: blocks of 8 within 128).

    numpy splits a longer run in two halves (the first a multiple of 8) recursively; the
    recursion is unrolled with explicit stacks (numba's cache cannot reload recursive functions:
    it once segfaulted), here four stacks (start, length, combine flag, partial sums) in the
    float64 array ``st``, ``4 · cap`` long; the recursion depth needs 1 + 2·depth ≤ 93 entries
    for any run below 2⁵³, so cap = 128 suffices. Allocation-free."""
    if n <= 128:
        return _pairwise_block(a, lo, n)
    cap = st.size // 4
    st_lo = st[0:cap]
    st_n = st[cap:2 * cap]
    st_combine = st[2 * cap:3 * cap]
    vals = st[3 * cap:4 * cap]
    nv = 0
    st_lo[0] = lo
    st_n[0] = n
    st_combine[0] = 0.0
    top = 1
    while top > 0:
        top -= 1
        lo_ = int(st_lo[top])
        n_ = int(st_n[top])
        if st_combine[top] != 0.0:  # both halves done: left + right
            nv -= 1
            vals[nv - 1] = vals[nv - 1] + vals[nv]
        elif n_ <= 128:
            vals[nv] = _pairwise_block(a, lo_, n_)
            nv += 1
        else:
            n2 = n_ // 2
            n2 -= n2 % 8
            st_combine[top] = 1.0
            st_lo[top + 1] = lo_ + n2  # right half, summed second
            st_n[top + 1] = n_ - n2
            st_combine[top + 1] = 0.0
            st_lo[top + 2] = lo_  # left half, summed first
            st_n[top + 2] = n2
            st_combine[top + 2] = 0.0
            top += 3
    return vals[0]


@_njit
def observable_into(t, T_next, thrust_min, excited_since, window, out):
    """The observability gate: ``out[i]`` = rotor i excited for at least one ``window``.

    Excited: its modelled thrust ``T_next[i]`` at least ``thrust_min[i]`` (``min_excitation`` ×
    its hover thrust). ``excited_since`` (s, in place) is +inf while a rotor is below, the time
    it came back above otherwise (−inf at reset: the lag state starts at the first command, in
    steady state, so the rotor counts as excited from the start).
    """
    for i in range(T_next.shape[0]):
        if T_next[i] < thrust_min[i]:
            excited_since[i] = np.inf
        elif excited_since[i] == np.inf:
            excited_since[i] = t
        out[i] = t - excited_since[i] >= window - 1e-9


@_njit
def motor_lag_into(T, Tm, Tn, u, meanf, decay, started):
    """The first-order motor lag, exact for a command ``u`` held over the period (nominal
    ``motor_tau``, not the truth): the period mean ``Tm = u + (T − u)·meanf`` and the thrust at
    the next sample ``Tn = T = u + (T − u)·decay``. The lag state starts at the first command
    (steady state): ``started[0]`` is 0 until then. Every observer that models the lag calls it.
    """
    nu = T.shape[0]
    if started[0] == 0.0:
        for j in range(nu):
            T[j] = u[j]
        started[0] = 1.0
    for j in range(nu):
        d = T[j] - u[j]
        Tm[j] = d * meanf[j] + u[j]
        tn = d * decay[j] + u[j]
        Tn[j] = tn
        T[j] = tn


@_njit
def drag_specific_force_into(out, drag_lin, drag_quad, mass, vel_w, quat_wxyz):
    """Aerodynamic drag seen by the accelerometer, m/s², body axes, into ``out`` (3,).

    Convention assumed for ``params.drag_linear`` / ``drag_quadratic`` (per body axis; ours, the
    model READMEs define the coefficients): ``F_b = −(c_lin ⊙ v_b + c_quad ⊙ |v_b| ⊙ v_b)``,
    v_b = Rᵀ v_w the body-axis velocity (air at rest: the bank cannot see the wind, q_acc covers
    it), R the body-to-world rotation of the unit quaternion ``quat_wxyz``.
    """
    w = quat_wxyz[0]
    x = quat_wxyz[1]
    y = quat_wxyz[2]
    z = quat_wxyz[3]
    vx = vel_w[0]
    vy = vel_w[1]
    vz = vel_w[2]
    vb0 = (1 - 2 * (y * y + z * z)) * vx + 2 * (x * y + w * z) * vy + 2 * (x * z - w * y) * vz
    vb1 = 2 * (x * y - w * z) * vx + (1 - 2 * (x * x + z * z)) * vy + 2 * (y * z + w * x) * vz
    vb2 = 2 * (x * z + w * y) * vx + 2 * (y * z - w * x) * vy + (1 - 2 * (x * x + y * y)) * vz
    out[0] = -(drag_lin[0] * vb0 + drag_quad[0] * abs(vb0) * vb0) / mass
    out[1] = -(drag_lin[1] * vb1 + drag_quad[1] * abs(vb1) * vb1) / mass
    out[2] = -(drag_lin[2] * vb2 + drag_quad[2] * abs(vb2) * vb2) / mass
