"""Control allocation: body wrench [Fz, τx, τy, τz] → actuator commands.

:class:`PseudoInverseAllocator` solves ``B diag(g) u = w − B b`` with the weighted-least-squares
pseudo-inverse, where ``B`` is the airframe's effectiveness matrix (``NominalParams.B4``, derived
from the compiled model), ``g`` the effectiveness it believes each actuator has (1 nominal; the
fault oracle's or the observer bank's estimate when the scenario grants that knowledge) and ``b``
a known actuator bias. On saturation it gives up yaw first (the weakest axis of a multirotor),
then clips: roll, pitch and thrust keep priority.

It can take actuators out (``remove``) and drop a wrench axis (``drop_axis``), which seed 001's
reconfiguration needs; the paper's full logic is the backstepping SMC's own allocation
(``controllers/backstepping.py``, with ``controllers/reconfig.py`` its Python handle).
"""

from __future__ import annotations

import numpy as np

AXES = ("thrust", "roll", "pitch", "yaw")


class PseudoInverseAllocator:
    def __init__(self, B4: np.ndarray, u_min: np.ndarray, u_max: np.ndarray):
        self.B = np.array(B4, dtype=float)
        self.nu = self.B.shape[1]
        self.u_min = np.array(u_min, dtype=float)
        self.u_max = np.array(u_max, dtype=float)
        self.reset()

    def reset(self) -> None:
        self.gain = np.ones(self.nu)
        self.bias = np.zeros(self.nu)
        self.active = np.ones(self.nu, dtype=bool)
        self.axes = np.ones(4, dtype=bool)
        self._rebuild()

    # --- configuration (rare; each rebuilds the pseudo-inverse) -------------------------
    def set_effectiveness(self, gain: np.ndarray, bias: np.ndarray | None = None) -> None:
        """Believed actuator effectiveness (1 − ρ̂) and bias; rebuilds only on change."""
        gain = np.asarray(gain, dtype=float)
        if bias is not None and not np.array_equal(bias, self.bias):
            # a time-varying bias (sine faults) changes every step: refresh B b, not the inverse
            self.bias = np.array(bias, dtype=float)
            self._set_bias_terms()
        if not np.array_equal(gain, self.gain):
            self.gain = gain.copy()
            self._rebuild()

    def remove(self, i: int) -> None:
        """Take actuator ``i`` out of the allocation (its command becomes 0)."""
        self.active[i] = False
        self._rebuild()

    def drop_axis(self, axis: str) -> None:
        """Stop allocating one wrench axis (``"yaw"`` after a failure, seed 001 eq. 27)."""
        self.axes[AXES.index(axis)] = False
        self._rebuild()

    def _rebuild(self) -> None:
        g = np.where(self.active & (self.gain > 1e-6), self.gain, 0.0)
        Be = self.B * g[None, :]
        rows = np.flatnonzero(self.axes)
        P = np.zeros((self.nu, 4))
        P[:, rows] = np.linalg.pinv(Be[rows])
        self.P = P
        # the yaw column alone, to scale yaw back on saturation
        self._Py = P[:, 3].copy()
        self._P_noyaw = P.copy()
        self._P_noyaw[:, 3] = 0.0
        # float copies for the hot path
        self._P_rows = P[:, :3].tolist()
        self._Py_list = self._Py.tolist()
        self._set_bias_terms()
        self._lo = self.u_min.tolist()
        self._hi = self.u_max.tolist()
        self._active_list = self.active.tolist()

    def _set_bias_terms(self) -> None:
        self._Bb = self.B @ self.bias
        self._Bb_list = self._Bb.tolist()
        self._has_bias = bool(self.bias.any())

    # --- hot path ------------------------------------------------------------------------
    def allocate(self, wrench: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Actuator commands (nu,) realising ``wrench`` as closely as the limits allow.

        Written on Python floats: for nu ≤ 6 a hand-rolled 4-column product is ~10× cheaper
        than the NumPy calls it replaces (this runs every control step).
        """
        w0, w1, w2, w3 = wrench.tolist()
        if self._has_bias:
            b = self._Bb_list
            w0, w1, w2, w3 = w0 - b[0], w1 - b[1], w2 - b[2], w3 - b[3]
        lo, hi = self._lo, self._hi
        u0 = [r[0] * w0 + r[1] * w1 + r[2] * w2 for r in self._P_rows]
        uy = [py * w3 for py in self._Py_list]
        lam = 1.0
        for j in range(self.nu):
            u = u0[j] + uy[j]
            if u > hi[j] and uy[j] > 0.0:
                lam = min(lam, max(0.0, (hi[j] - u0[j]) / uy[j]))
            elif u < lo[j] and uy[j] < 0.0:
                lam = min(lam, max(0.0, (lo[j] - u0[j]) / uy[j]))
        res = [0.0] * self.nu
        for j in range(self.nu):
            if self._active_list[j]:
                u = u0[j] + lam * uy[j]
                res[j] = hi[j] if u > hi[j] else (lo[j] if u < lo[j] else u)
        if out is None:
            return np.array(res)
        out[:] = res
        return out
