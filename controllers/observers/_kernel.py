"""Compiled (numba) kernels of the EKF fault-observer bank (issue 8, performance).

:func:`filter_step6` is :meth:`EKFBank._filter_step6 <controllers.observers.ekf_bank.EKFBank>`
written as explicit loops over the ``nu`` filters and their small fixed-size matrices: the same
mathematics (state prediction, covariance prediction with √S folded into Φ̄, the optional
``q_thrust_rel`` term, the update with H = [I₆ 0], νᵀS⁻¹ν and ln|S|, the Joseph form, the
symmetrisation, the every-8th-step divergence guards of ``_clamp_bank``), writing in place into
the bank's arrays. The batched numpy path stays the reference and the fallback: these kernels
exist only to remove the fixed cost of some forty small numpy calls per bank step.

What differs from the numpy path, and why results agree to ≈ 1e-13 rather than bit for bit:

* the 6×6 innovation covariance S is factorised once by Cholesky, S = L Lᵀ (S is symmetric
  positive definite: R > 0); the gain rows K = P⁻Hᵀ L⁻ᵀ L⁻¹, S⁻¹ν, ln|S| = 2 ln Π L_jj and the
  Joseph term K S Kᵀ = (P⁻Hᵀ L⁻ᵀ)(P⁻Hᵀ L⁻ᵀ)ᵀ all come from it (divisions by L_jj as products
  with 1/L_jj), where numpy inverts S by LU (``inv``), factorises it again for ``slogdet`` and
  multiplies K S Kᵀ out;
* every product numpy hands to ``matmul`` (C₆ base, ω G, Φ̄ P Φ̄ᵀ, Γ̄Γ̄ᵀ, the update products) is
  summed here in a fixed order, where BLAS uses its own (fused multiply-adds included); the
  structural zeros of Φ̄ (its a-columns, the a- and g-rows) are skipped, which drops exact
  ``+ 0·x`` terms only;
* every other expression is evaluated in the numpy path's order.

:func:`decision_accumulate` is the part of :meth:`FaultDecision.update
<controllers.observers.decision.FaultDecision.update>` that runs at every bank step (window
buffer, running sum, window test, trusted estimates, forgotten deviance, the "nothing can change"
fast paths); it is elementwise and bit for bit equal to numpy (its once-per-window exact re-sum
reproduces numpy's pairwise summation). The rare class transitions stay in Python.
:func:`drag_specific_force_into` and :func:`observable_into` are the two other per-step helpers
(bit for bit equal to ``drag_specific_force`` and ``EKFBank._observable``).

``available()`` says whether numba is importable. Without numba the functions below are plain
(slow) Python with the same results, never used by the bank.

Compilation: ``cache=True`` writes the machine code next to this file (``__pycache__``), so only
the first run after an install or an edit pays the compile time (measured in
``tests/test_ekf_kernel.py``).
"""

from __future__ import annotations

import math

import numpy as np

try:  # numba is a dependency; without it the bank falls back to its numpy path
    import numba
except ImportError:  # pragma: no cover - depends on the environment
    numba = None

__all__ = [
    "available",
    "bank_constants",
    "decision_accumulate",
    "drag_specific_force_into",
    "filter_step6",
    "filter_step_into",
    "filter_work_size",
    "observable_into",
    "pairwise_sum",
    "pairwise_sum_into",
]

#: decision_accumulate's return codes (a value ≥ 0 is the new ``isolated`` rotor).
NO_CHANGE = -2
TRANSITIONS = -3


def available() -> bool:
    """True when numba is importable (the compiled kernels can be used)."""
    return numba is not None


if numba is not None:
    # IEEE semantics kept (no fastmath: no reassociation, no FMA contraction); numpy's error model
    # (x/0 → inf, no ZeroDivisionError check); no GIL needed.
    _njit = numba.njit(cache=True, error_model="numpy", nogil=True)
else:  # pragma: no cover - depends on the environment

    def _njit(fn):
        return fn


# ----------------------------------------------------------------------------------------------
# The filter bank
# ----------------------------------------------------------------------------------------------


def bank_constants(bank) -> tuple:
    """The constant trailing arguments of :func:`filter_step6` for an ``EKFBank``, in order."""
    g = bank.gains
    lo, hi = g.gain_bounds
    return (bank._Cbase, bank._Gstack, bank._A0, bank._A0S, float(bank._sqS), bank._Qmat,
            bank._Rmat, float(g.q_thrust_rel) ** 2, float(lo), float(hi), float(g.p_gain_max))


@_njit
def filter_step6(x, P, Phi, nis, nis_logdet, T6, base, z, a_drag, use_drag, clamp, Cbase,
                 Gstack, A0, A0S, sqS, Qmat, Rmat, q2, gain_lo, gain_hi, p_gain_max):
    """One predict/update of all ``nu`` filters, in place; ``EKFBank._filter_step6``'s maths.

    Parameters (arrays float64, C-contiguous; ``nu`` filters)
    ----------
    x : (nu, 7)
        States [p, q, r, a_x, a_y, a_z, g_i]; overwritten with the updated states.
    P : (nu, 7, 7)
        Covariances; overwritten with the updated (symmetrised) covariances.
    Phi : (nu, 7, 7)
        The bank's Φ̄ buffer (√S folded in); its non-structural entries are written, as the numpy
        path does (the a-columns and the a-/g-rows' zeros are never touched).
    nis, nis_logdet : (nu,)
        Written: νᵀS⁻¹ν and νᵀS⁻¹ν + ln|S| of each filter.
    T6 : (6, nu)
        Lagged thrusts as ``MotorLag.advance6`` stacks them ([T̄ ×3; T⁺ ×3]).
    base : (nu,)
        Gains every other filter assumes for each rotor.
    z : (6,)
        Measurement [gyro; accelerometer].
    a_drag : (3,), use_drag : bool
        Drag specific force, added when ``use_drag``.
    clamp : bool
        Apply ``_clamp_bank`` (gain bounds, cap of the gain variance) after the update.
    Cbase, Gstack, A0, A0S, sqS, Qmat, Rmat
        The bank's constants ``_Cbase`` (6, nu), ``_Gstack`` (3, 27), ``_A0``, ``_A0S`` (3, 3),
        ``_sqS``, ``_Qmat`` (7, 7), ``_Rmat`` (6, 6).
    q2 : float
        ``q_thrust_rel ** 2`` (the Γ̄ Q_u Γ̄ᵀ term is skipped when 0, as in numpy).
    gain_lo, gain_hi, p_gain_max : float
        ``gain_bounds`` and ``p_gain_max`` of the divergence guards.

    The arguments from ``Cbase`` on are constant for a bank: build them once as a tuple
    (:func:`bank_constants`) and pass ``*constants``.
    """
    nu = x.shape[0]
    filter_step_into(x, P, Phi, True, nis, nis_logdet, T6[0], T6[3], base, z, a_drag, use_drag,
                     clamp, Cbase, Gstack, A0, A0S, sqS, Qmat, Rmat, q2, gain_lo, gain_hi,
                     p_gain_max, np.empty(filter_work_size(nu)))


@_njit
def filter_work_size(nu):
    """Floats of work space :func:`filter_step_into` needs for ``nu`` filters."""
    return 12 * nu + 400


@_njit
def filter_step_into(x, P, Phi, write_phi, nis, nis_logdet, Tm, Tn, base, z, a_drag, use_drag,
                     clamp, Cbase, Gstack, A0, A0S, sqS, Qmat, Rmat, q2, gain_lo, gain_hi,
                     p_gain_max, work):
    """:func:`filter_step6` with its work matrices in ``work`` (≥ :func:`filter_work_size`
    floats, contents irrelevant) and the lagged thrusts as ``Tm`` (period mean, T6's first three
    rows) and ``Tn`` (at the sample, its last three): allocation-free, so the compiled flight
    path (``compiled_bank``) runs the very same code. ``Phi`` is written only when
    ``write_phi``.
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
        d = x[f, 6] - base[f]
        # --- state prediction ------------------------------------------------------------------
        for r in range(3):
            for c in range(3):
                k = 3 * r + c
                m1 = o0 * Gstack[0, 9 + k] + o1 * Gstack[1, 9 + k] + o2 * Gstack[2, 9 + k]
                m2 = o0 * Gstack[0, 18 + k] + o1 * Gstack[1, 18 + k] + o2 * Gstack[2, 18 + k]
                Ah[r, c] = m1 + A0[r, c]
                a = m2 + A0S[r, c]
                A[r, c] = a
                if write_phi:
                    Phi[f, r, c] = a
        for r in range(6):
            p_ = C6[r, f] * sqS
            phi[r] = p_
            if write_phi:
                Phi[f, r, 6] = p_
        if write_phi:
            Phi[f, 6, 6] = sqS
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
        # Joseph form expanded with H = [I6 0], as in the numpy path:
        #   P⁺ = K S Kᵀ + P⁻ − K H P⁻ − (K H P⁻)ᵀ, symmetrised;  K S Kᵀ = (K L)(K L)ᵀ = V Vᵀ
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

    # --- divergence guards (``_clamp_bank``) ---------------------------------------------------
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
                bad = True  # NaN: numpy's max is NaN and the cap is not applied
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
def pairwise_sum(a, lo, n):
    """``a[lo:lo + n].sum()`` exactly as numpy computes it (pairwise: blocks of 8 within 128).

    numpy splits a longer run in two halves (the first a multiple of 8) recursively; the
    recursion is unrolled with explicit stacks (numba's cache cannot reload recursive
    functions), here allocated per call: :func:`pairwise_sum_into` takes them from the caller.
    """
    if n <= 128:
        return _pairwise_block(a, lo, n)
    return pairwise_sum_into(a, lo, n, np.empty(4 * 128))


@_njit
def pairwise_sum_into(a, lo, n, st):
    """:func:`pairwise_sum` with its four stacks (start, length, combine flag, partial sums) in
    the float64 array ``st``, ``4 · cap`` long; the recursion depth needs 1 + 2·depth ≤ 93
    entries for any run below 2⁵³, so cap = 128 suffices. Allocation-free."""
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
def decision_accumulate(buf, win_sum, k, nis, nis_logdet, n_delta2, observable, use_observable,
                        consistent, trusted, g_raw, dev, lam, dev_cap, n_faulty, n_pending,
                        g_all_healthy, faulty, base, lo, hi):
    """The every-step part of ``FaultDecision.update``, in place; returns what is left to do.

    ``buf`` (nu, N) window buffer, ``win_sum`` (nu,) its running sum (``_sum``), ``k`` the samples
    written before this one (``_k``, the caller increments it), ``n_delta2`` = N δ², ``dev`` the
    forgotten deviance, ``lam``/``dev_cap`` its factor and cap; ``n_faulty``, ``n_pending``,
    ``g_all_healthy``, ``faulty``, ``base``, ``lo``, ``hi`` as in the decision. Returns
    ``NO_CHANGE`` (−2), ``TRANSITIONS`` (−3: call ``_transitions(t, 1 − trusted)``) or, when
    several rotors are faulty and all stay in their classes, the new ``isolated`` (≥ 0).
    """
    nu, N = buf.shape
    j = k % N
    for i in range(nu):
        s = win_sum[i] + nis[i]
        s -= buf[i, j]
        win_sum[i] = s
        buf[i, j] = nis[i]
    if k + 1 >= N:
        if j == N - 1:  # exact re-sum once per window, numpy's summation order
            for i in range(nu):
                win_sum[i] = pairwise_sum(buf[i], 0, N)
        for i in range(nu):
            c = win_sum[i] < n_delta2
            if use_observable:
                c = c and observable[i]
            consistent[i] = c
            if c:
                trusted[i] = g_raw[i]
    for i in range(nu):
        m = nis_logdet[i]
        if m > dev_cap:  # np.minimum: a NaN stays NaN
            m = dev_cap
        dev[i] = dev[i] * lam + m

    if n_faulty == 0 and n_pending == 0:
        for i in range(nu):
            if not trusted[i] > g_all_healthy:  # np.min(...) > g, NaN included
                return TRANSITIONS
        return NO_CHANGE
    if n_faulty:
        for i in range(nu):
            if faulty[i]:
                base[i] = trusted[i]
    for i in range(nu):
        beta = 1.0 - trusted[i]
        if not (beta >= lo[i] and beta < hi[i]):
            return TRANSITIONS
    if n_pending != 0:
        return TRANSITIONS
    if n_faulty > 1:  # np.argmax(np.where(faulty, beta, -inf)): first maximum, NaN wins
        best = 0
        bmax = -np.inf
        for i in range(nu):
            b = 1.0 - trusted[i] if faulty[i] else -np.inf
            if b != b:
                return i
            if b > bmax or i == 0:
                bmax = b
                best = i
        return best
    return NO_CHANGE


@_njit
def observable_into(t, T_next, thrust_min, excited_since, window, out):
    """``EKFBank._observable`` in place: rotors excited for at least one window, into ``out``."""
    for i in range(T_next.shape[0]):
        if T_next[i] < thrust_min[i]:
            excited_since[i] = np.inf
        elif excited_since[i] == np.inf:
            excited_since[i] = t
        out[i] = t - excited_since[i] >= window - 1e-9


@_njit
def drag_specific_force_into(out, drag_lin, drag_quad, mass, vel_w, quat_wxyz):
    """``drag_specific_force`` into ``out`` (3,): −(c_lin ⊙ v_b + c_quad ⊙ |v_b| ⊙ v_b) / m."""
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
