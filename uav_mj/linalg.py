"""Small dense linear algebra for the allocators' in-flight rebuilds (numba).

The fault-aware allocator (:mod:`uav_mj.allocation`) and seed 001's reconfigurable allocation
(``controllers/reconfig_law.py``) rebuild a pseudo-inverse of a 3 × n or 4 × n effectiveness
matrix whenever the effectiveness they believe changes, which under a continuous estimate (the
joint diagnoser) is every control step. LAPACK's SVD costs ≈ 20 µs there; the closed forms
below ≈ 1 µs, with the SVD kept as the fallback where the closed form would lose digits.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

#: Below this pivot of the Cholesky factor of A Aᵀ (relative to its trace) the normal equations
#: would lose more than ~10 digits (cond(A) ≳ 1e3): the pseudo-inverse is then the SVD's.
_GRAM_PIVOT = 1e-6


@njit(cache=True)
def pinv_wide(A, k, na):
    """A⁺ (na × k) of A (k × na), k ≤ na: Aᵀ (A Aᵀ)⁻¹ through the Cholesky factor of the k × k
    Gram matrix, which is the Moore–Penrose inverse when A has full row rank. That is ≈ 20×
    cheaper than LAPACK's SVD at these sizes, and it is what an allocator's rebuild in flight
    costs (the joint diagnoser moves ĝ on every step). A rank-deficient or badly conditioned
    A (pivot below ``_GRAM_PIVOT`` × trace, cond ≳ 1e3), or k > na, gets ``np.linalg.pinv``
    (SVD)."""
    if k <= na:
        L = np.empty((k, k))
        tr = 0.0
        for r in range(k):
            for c in range(r + 1):
                s = 0.0
                for j in range(na):
                    s += A[r, j] * A[c, j]
                L[r, c] = s
            tr += L[r, r]
        ok = tr > 0.0
        for c in range(k):
            if not ok:
                break
            s = L[c, c]
            for j in range(c):
                s -= L[c, j] * L[c, j]
            if not s > _GRAM_PIVOT * tr:
                ok = False
                break
            d = math.sqrt(s)
            L[c, c] = d
            for r in range(c + 1, k):
                s = L[r, c]
                for j in range(c):
                    s -= L[r, j] * L[c, j]
                L[r, c] = s / d
        if ok:
            M = np.empty((na, k))
            y = np.empty(k)
            for j in range(na):
                # (A Aᵀ) xᵀ = A[:, j]: row j of Aᵀ (A Aᵀ)⁻¹, the Gram matrix being symmetric
                for r in range(k):
                    s = A[r, j]
                    for c in range(r):
                        s -= L[r, c] * y[c]
                    y[r] = s / L[r, r]
                for r in range(k - 1, -1, -1):
                    s = y[r]
                    for c in range(r + 1, k):
                        s -= L[c, r] * y[c]
                    y[r] = s / L[r, r]
                for r in range(k):
                    M[j, r] = y[r]
            return M
    return np.linalg.pinv(A)


@njit(cache=True)
def cond_wide(B, kk, na):
    """σ_max / σ_min of B (kk × na), kk ∈ {2, 3} ≤ na, from the eigenvalues of B Bᵀ in closed
    form (trigonometric for 3 × 3: O. K. Smith, "Eigenvalues of a symmetric 3 × 3 matrix",
    Commun. ACM 4(4), 1961); inf when rank-deficient. Where λ_min < 1e-8 λ_max the closed form
    has lost digits to cancellation, and LAPACK's SVD decides."""
    G = np.empty((kk, kk))
    for r in range(kk):
        for c in range(r + 1):
            s = 0.0
            for j in range(na):
                s += B[r, j] * B[c, j]
            G[r, c] = s
            G[c, r] = s
    lo = hi = 0.0
    if kk == 2:
        m = 0.5 * (G[0, 0] + G[1, 1])
        d = math.sqrt(0.25 * (G[0, 0] - G[1, 1]) ** 2 + G[1, 0] * G[1, 0])
        hi, lo = m + d, m - d
    elif kk == 3:
        p1 = G[0, 1] * G[0, 1] + G[0, 2] * G[0, 2] + G[1, 2] * G[1, 2]
        q = (G[0, 0] + G[1, 1] + G[2, 2]) / 3.0
        p2 = (G[0, 0] - q) ** 2 + (G[1, 1] - q) ** 2 + (G[2, 2] - q) ** 2 + 2.0 * p1
        if p2 <= 0.0:
            hi = lo = q
        else:
            p = math.sqrt(p2 / 6.0)
            b00, b11, b22 = (G[0, 0] - q) / p, (G[1, 1] - q) / p, (G[2, 2] - q) / p
            b01, b02, b12 = G[0, 1] / p, G[0, 2] / p, G[1, 2] / p
            r = 0.5 * (b00 * (b11 * b22 - b12 * b12) - b01 * (b01 * b22 - b12 * b02)
                       + b02 * (b01 * b12 - b11 * b02))
            r = -1.0 if r < -1.0 else (1.0 if r > 1.0 else r)
            phi = math.acos(r) / 3.0
            hi = q + 2.0 * p * math.cos(phi)
            lo = q + 2.0 * p * math.cos(phi + 2.0 * math.pi / 3.0)
    if kk > 3 or kk > na or not lo > 1e-8 * hi:
        sv = np.linalg.svd(B, full_matrices=False)[1]
        return sv[0] / sv[-1] if sv[-1] > 0 else math.inf
    return math.sqrt(hi / lo)
