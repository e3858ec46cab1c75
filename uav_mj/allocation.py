"""Control allocation: body wrench [Fz, τx, τy, τz] → actuator commands.

:class:`PseudoInverseAllocator` solves ``B diag(g) u = w − B b`` with the pseudo-inverse
(minimum-norm least squares, ``u = (B diag(g))⁺ (w − B b)``), where ``B`` is the airframe's
effectiveness matrix (``NominalParams.B4``, derived from the compiled model), ``g`` the
effectiveness it believes each actuator has (1 nominal; the fault oracle's or the observer
bank's estimate when the scenario grants that knowledge) and ``b`` a known actuator bias. On
saturation it gives up yaw first (the weakest axis of a multirotor), then clips: roll, pitch and
thrust keep priority.

It can take actuators out (``remove``) and drop a wrench axis (``drop_axis``), which seed 001's
reconfiguration needs; the paper's full logic is the backstepping SMC's own allocation
(``controllers/backstepping.py``, with ``controllers/reconfig.py`` its Python handle).

Written once: the allocator's whole state is one float64 vector (layout :func:`offsets`), and
:func:`allocate_into`, :func:`set_effectiveness_into` and :func:`rebuild` are numba functions
over it; :class:`PseudoInverseAllocator` (the Python callback) and the compiled callback
(:mod:`uav_mj.fastpath`) both call them on the same vector. The one thing computed outside them
is the nominal pseudo-inverse, once per allocator, by NumPy (:meth:`PseudoInverseAllocator.reset`):
numba's ``pinv`` differs from NumPy's in the last bit for the quad's ``B``, and every flight
flown so far started from NumPy's. The rebuilds in flight use :func:`uav_mj.linalg.pinv_wide`
(closed form, the SVD where that would lose digits).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from uav_mj.linalg import pinv_wide

AXES = ("thrust", "roll", "pitch", "yaw")

# the state vector, for nu actuators: P (nu×4, row-major), B b (4), u_min (nu), u_max (nu),
# active (nu, 1/0), any bias (1), g (nu), b (nu), B (4×nu, row-major), allocated axes (4, 1/0)
AO_P, AO_BB, AO_LO, AO_HI, AO_ACT, AO_HB, AO_G, AO_B, AO_BMAT, AO_AXES = range(10)


@njit(cache=True, inline="always")
def offsets(nu):
    """Offsets of the ``AO_*`` blocks in the state vector of an ``nu``-actuator allocator."""
    o_p = 0
    o_bb = 4 * nu
    o_lo = o_bb + 4
    o_hi = o_lo + nu
    o_act = o_hi + nu
    o_hb = o_act + nu
    o_g = o_hb + 1
    o_b = o_g + nu
    o_B = o_b + nu
    o_ax = o_B + 4 * nu
    return o_p, o_bb, o_lo, o_hi, o_act, o_hb, o_g, o_b, o_B, o_ax


def state_size(nu: int) -> int:
    """Length of the state vector of an ``nu``-actuator allocator."""
    return offsets(nu)[AO_AXES] + 4


@njit(cache=True)
def rebuild(A, nu):
    """``P = (B diag(g'))⁺`` over the allocated axes (other columns 0), with ``g'_j = g_j`` for
    an active actuator whose ``g_j > 1e-6`` and 0 otherwise (a removed or failed actuator
    gets no command)."""
    o = offsets(nu)
    nr = 0
    for r in range(4):
        if A[o[AO_AXES] + r] != 0.0:
            nr += 1
    Be = np.empty((nr, nu))
    for j in range(nu):
        gj = A[o[AO_G] + j] if (A[o[AO_ACT] + j] != 0.0 and A[o[AO_G] + j] > 1e-6) else 0.0
        i = 0
        for r in range(4):
            if A[o[AO_AXES] + r] != 0.0:
                Be[i, j] = A[o[AO_BMAT] + r * nu + j] * gj
                i += 1
    Pr = pinv_wide(Be, nr, nu)
    for j in range(nu):
        i = 0
        for c in range(4):
            if A[o[AO_AXES] + c] != 0.0:
                A[o[AO_P] + 4 * j + c] = Pr[j, i]
                i += 1
            else:
                A[o[AO_P] + 4 * j + c] = 0.0


@njit(cache=True)
def set_bias_terms(A, nu):
    """``B b`` (subtracted from every wrench) and whether any bias is set."""
    o = offsets(nu)
    anyb = False
    for r in range(4):
        acc = 0.0
        for j in range(nu):
            acc += A[o[AO_BMAT] + r * nu + j] * A[o[AO_B] + j]
        A[o[AO_BB] + r] = acc
    for j in range(nu):
        if A[o[AO_B] + j] != 0.0:
            anyb = True
    A[o[AO_HB]] = 1.0 if anyb else 0.0


@njit(cache=True)
def set_effectiveness_into(A, nu, gain, og, bias, ob, with_bias):
    """Believed effectiveness ``gain[og:og + nu]`` and, when ``with_bias``, bias
    ``bias[ob:ob + nu]``; the pseudo-inverse is rebuilt only when the gain changed, ``B b``
    only when the bias did (a sine bias changes every step, the inverse rarely)."""
    o = offsets(nu)
    if with_bias:
        same = True
        for j in range(nu):
            if bias[ob + j] != A[o[AO_B] + j]:
                same = False
        if not same:
            for j in range(nu):
                A[o[AO_B] + j] = bias[ob + j]
            set_bias_terms(A, nu)
    same = True
    for j in range(nu):
        if gain[og + j] != A[o[AO_G] + j]:
            same = False
    if not same:
        for j in range(nu):
            A[o[AO_G] + j] = gain[og + j]
        rebuild(A, nu)


@njit(cache=True)
def allocate_into(A, nu, w, u):
    """Actuator commands ``u`` (nu) for the wrench ``w[0:4]``: ``u = P (w − B b)``; when that
    saturates an actuator, the yaw part of every command is scaled by the largest
    ``λ ∈ [0, 1]`` that keeps each saturating actuator at its limit, then each command is clipped
    to ``[u_min, u_max]`` (roll, pitch and thrust keep priority); inactive actuators get 0."""
    o = offsets(nu)
    w0 = w[0]
    w1 = w[1]
    w2 = w[2]
    w3 = w[3]
    if A[o[AO_HB]] != 0.0:
        w0 = w0 - A[o[AO_BB]]
        w1 = w1 - A[o[AO_BB] + 1]
        w2 = w2 - A[o[AO_BB] + 2]
        w3 = w3 - A[o[AO_BB] + 3]
    lam = 1.0
    for j in range(nu):
        r = o[AO_P] + 4 * j
        u0 = A[r] * w0 + A[r + 1] * w1 + A[r + 2] * w2
        uy = A[r + 3] * w3
        uu = u0 + uy
        hi = A[o[AO_HI] + j]
        lo = A[o[AO_LO] + j]
        if uu > hi and uy > 0.0:
            lam = min(lam, max(0.0, (hi - u0) / uy))
        elif uu < lo and uy < 0.0:
            lam = min(lam, max(0.0, (lo - u0) / uy))
    for j in range(nu):
        if A[o[AO_ACT] + j] != 0.0:
            r = o[AO_P] + 4 * j
            u0 = A[r] * w0 + A[r + 1] * w1 + A[r + 2] * w2
            uy = A[r + 3] * w3
            uu = u0 + lam * uy
            hi = A[o[AO_HI] + j]
            lo = A[o[AO_LO] + j]
            u[j] = hi if uu > hi else (lo if uu < lo else uu)
        else:
            u[j] = 0.0


@njit(cache=True)
def wrench_into(A, nu, u, out, o_out):
    """The nominal wrench ``B u`` of the commands ``u`` into ``out[o_out:o_out + 4]`` (what the
    trace logs as ``wrench_cmd`` for a controller that commands the actuators itself)."""
    o_B = offsets(nu)[AO_BMAT]
    for r in range(4):
        acc = 0.0
        for j in range(nu):
            acc += A[o_B + r * nu + j] * u[j]
        out[o_out + r] = acc


class PseudoInverseAllocator:
    """The allocator's state vector :attr:`state` and the Python handles on it."""

    def __init__(self, B4: np.ndarray, u_min: np.ndarray, u_max: np.ndarray):
        self.B = np.array(B4, dtype=float)
        self.nu = self.B.shape[1]
        self.u_min = np.array(u_min, dtype=float)
        self.u_max = np.array(u_max, dtype=float)
        #: The state every allocator function reads and writes (layout :func:`offsets`).
        self.state = np.zeros(state_size(self.nu))
        self._o = offsets(self.nu)
        # the nominal inverse, by NumPy, once (see the module docstring)
        self._P0 = np.linalg.pinv(self.B)
        self.reset()

    def _block(self, i: int, n: int) -> np.ndarray:
        return self.state[self._o[i]:self._o[i] + n]

    def reset(self) -> None:
        """Nominal: every actuator active with effectiveness 1, no bias, every axis."""
        nu = self.nu
        self._block(AO_P, 4 * nu)[:] = self._P0.ravel()
        self._block(AO_BB, 4)[:] = 0.0
        self._block(AO_LO, nu)[:] = self.u_min
        self._block(AO_HI, nu)[:] = self.u_max
        self._block(AO_ACT, nu)[:] = 1.0
        self._block(AO_HB, 1)[:] = 0.0
        self._block(AO_G, nu)[:] = 1.0
        self._block(AO_B, nu)[:] = 0.0
        self._block(AO_BMAT, 4 * nu)[:] = self.B.ravel()
        self._block(AO_AXES, 4)[:] = 1.0

    # --- views of the state -------------------------------------------------------------
    @property
    def P(self) -> np.ndarray:
        """The current pseudo-inverse (nu × 4)."""
        return self._block(AO_P, 4 * self.nu).reshape(self.nu, 4)

    @property
    def gain(self) -> np.ndarray:
        return self._block(AO_G, self.nu)

    @property
    def bias(self) -> np.ndarray:
        return self._block(AO_B, self.nu)

    @property
    def active(self) -> np.ndarray:
        """Which actuators are allocated (a bool copy)."""
        return self._block(AO_ACT, self.nu) != 0.0

    @property
    def axes(self) -> np.ndarray:
        """Which wrench axes are allocated (a bool copy, order :data:`AXES`)."""
        return self._block(AO_AXES, 4) != 0.0

    # --- configuration (rare; each rebuilds the pseudo-inverse) -------------------------
    def set_effectiveness(self, gain: np.ndarray, bias: np.ndarray | None = None) -> None:
        """Believed actuator effectiveness (1 − ρ̂) and bias; rebuilds only on change."""
        gain = self._vector(gain, self.nu, "gain")
        with_bias = bias is not None
        b = self._vector(bias, self.nu, "bias") if with_bias else gain
        set_effectiveness_into(self.state, self.nu, gain, 0, b, 0, with_bias)

    def remove(self, i: int) -> None:
        """Take actuator ``i`` out of the allocation (its command becomes 0)."""
        self.state[self._o[AO_ACT] + i] = 0.0
        rebuild(self.state, self.nu)

    def drop_axis(self, axis: str) -> None:
        """Stop allocating one wrench axis (``"yaw"`` after a failure, seed 001 eq. 27)."""
        self.state[self._o[AO_AXES] + AXES.index(axis)] = 0.0
        rebuild(self.state, self.nu)

    # --- hot path ------------------------------------------------------------------------
    def allocate(self, wrench: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Actuator commands (nu,) realising ``wrench`` as closely as the limits allow
        (:func:`allocate_into`)."""
        u = np.empty(self.nu) if out is None else out
        if u.shape != (self.nu,) or u.dtype != np.float64:
            raise ValueError(f"out must be a float64 array of shape ({self.nu},)")
        allocate_into(self.state, self.nu, self._vector(wrench, 4, "wrench"), u)
        return u

    def wrench(self, u: np.ndarray, out: np.ndarray) -> np.ndarray:
        """The nominal wrench ``B u`` into ``out`` (4,) (:func:`wrench_into`)."""
        if out.shape != (4,) or out.dtype != np.float64:
            raise ValueError("out must be a float64 array of shape (4,)")
        wrench_into(self.state, self.nu, self._vector(u, self.nu, "u"), out, 0)
        return out

    @staticmethod
    def _vector(a: np.ndarray, n: int, what: str) -> np.ndarray:
        # the numba functions index without bounds checks: the length is checked here
        v = np.ascontiguousarray(a, dtype=float)
        if v.shape != (n,):
            raise ValueError(f"{what} must have shape ({n},), got {v.shape}")
        return v
