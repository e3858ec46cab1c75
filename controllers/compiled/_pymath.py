"""Python's own float semantics as numba functions, for kernels that must equal CPython bit
for bit: ``min``/``max`` (the second argument only when strictly smaller/larger) and CPython
3.11's ``math.hypot``, which is CPython's correctly rounded ``vector_norm`` rather than libm's
``hypot`` (numba's ``math.hypot`` calls libm, which differs in the last bit for ≈ 0.6 % of
inputs). Python 3.12 rewrote ``vector_norm``; on 3.12+ the kernels still agree to 1e-15.

Shared by the PID and backstepping laws (``controllers/pid.py``, ``controllers/backstepping.py``).
numba's cache does not track this file for its callers: after editing it, delete
``controllers/__pycache__/*.nbi, *.nbc``.
"""

from __future__ import annotations

import math

from numba import njit

#: Dekker's splitting constant 2**27 + 1 (CPython's T27)
_T27 = 134217729.0


@njit(cache=True)
def pmin(a: float, b: float) -> float:
    # Python's min(a, b): b only if b < a
    return b if b < a else a


@njit(cache=True)
def pmax(a: float, b: float) -> float:
    # Python's max(a, b): b only if b > a
    return b if b > a else a


@njit(cache=True)
def py_hypot(a: float, b: float) -> float:
    """CPython 3.11's ``math.hypot(a, b)`` (``vector_norm`` in Modules/mathmodule.c)."""
    x0 = abs(a)
    x1 = abs(b)
    mx = 0.0
    if x0 > mx:
        mx = x0
    if x1 > mx:
        mx = x1
    if math.isinf(mx):
        return mx
    if math.isnan(x0) or math.isnan(x1):
        return math.nan
    if mx == 0.0:
        return mx
    max_e = math.frexp(mx)[1]
    csum = 1.0
    frac1 = 0.0
    frac2 = 0.0
    frac3 = 0.0
    if max_e < -1023:
        # ldexp(1, -max_e) would overflow: CPython divides by max instead (both subnormal)
        for k in range(2):
            x = (x0 if k == 0 else x1) / mx
            x = x * x
            oldcsum = csum
            csum += x
            frac1 += (oldcsum - csum) + x
        return mx * math.sqrt(csum - 1.0 + frac1)
    scale = math.ldexp(1.0, -max_e)
    for k in range(2):
        x = (x0 if k == 0 else x1) * scale
        t = x * _T27
        hi = t - (t - x)
        lo = x - hi
        x = hi * hi
        oldcsum = csum
        csum += x
        frac1 += (oldcsum - csum) + x
        x = 2.0 * hi * lo
        oldcsum = csum
        csum += x
        frac2 += (oldcsum - csum) + x
        frac3 += lo * lo
    h = math.sqrt(csum - 1.0 + (frac1 + frac2 + frac3))
    x = h
    t = x * _T27
    hi = t - (t - x)
    lo = x - hi
    x = -hi * hi
    oldcsum = csum
    csum += x
    frac1 += (oldcsum - csum) + x
    x = -2.0 * hi * lo
    oldcsum = csum
    csum += x
    frac2 += (oldcsum - csum) + x
    x = -lo * lo
    oldcsum = csum
    csum += x
    frac3 += (oldcsum - csum) + x
    x = csum - 1.0 + (frac1 + frac2 + frac3)
    return (h + x / (2.0 * h)) / scale
