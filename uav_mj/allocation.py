"""Control allocation: body wrench [Fz, τx, τy, τz] → actuator commands.

:class:`PseudoInverseAllocator` solves ``B diag(g) u = w − B b`` with the weighted-least-squares
pseudo-inverse, where ``B`` is the airframe's effectiveness matrix (``NominalParams.B4``, derived
from the compiled model), ``g`` the effectiveness it believes each actuator has (1 nominal; the
fault oracle's or the observer bank's estimate when the scenario grants that knowledge) and ``b``
a known actuator bias. On saturation it gives up yaw first (the weakest axis of a multirotor),
then clips: roll, pitch and thrust keep priority.

It can take actuators out (``remove``) and drop a wrench axis (``drop_axis``), which seed 001's
reconfiguration needs; ``controllers/reconfig.py`` builds the paper's full logic on top.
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
        changed = not np.array_equal(gain, self.gain)
        if bias is not None and not np.array_equal(bias, self.bias):
            self.bias = np.array(bias, dtype=float)
        if changed:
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
        self._Bb = self.B @ self.bias
        # the yaw column alone, to scale yaw back on saturation
        self._Py = P[:, 3].copy()
        self._P_noyaw = P.copy()
        self._P_noyaw[:, 3] = 0.0

    # --- hot path ------------------------------------------------------------------------
    def allocate(self, wrench: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Actuator commands (nu,) realising ``wrench`` as closely as the limits allow."""
        w = wrench - self._Bb if self.bias.any() else wrench
        u0 = self._P_noyaw @ w
        uy = self._Py * w[3]
        u = u0 + uy
        lo, hi = self.u_min, self.u_max
        if (u < lo).any() or (u > hi).any():
            # largest yaw fraction λ ∈ [0, 1] that keeps u0 + λ·uy inside the box
            lam = 1.0
            for j in range(self.nu):
                if uy[j] > 0 and u[j] > hi[j]:
                    lam = min(lam, max(0.0, (hi[j] - u0[j]) / uy[j]))
                elif uy[j] < 0 and u[j] < lo[j]:
                    lam = min(lam, max(0.0, (lo[j] - u0[j]) / uy[j]))
            u = u0 + lam * uy
        u = np.clip(u, lo, hi, out=out)
        u[~self.active] = 0.0
        return u
