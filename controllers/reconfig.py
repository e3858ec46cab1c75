"""A Python handle on seed 001's reconfigurable control allocation (§3.2, eqs. 20–27).

The allocation is part of the backstepping SMC's law and is written once, as ``@njit``
functions in :mod:`controllers.reconfig_law` (its module docstring documents the modes, eq. 22's
two weightings, eq. 23 and our reading of eq. 24); :mod:`controllers.backstepping` flies them.
:class:`ReconfigAllocator` calls those functions on a state of that law's layout: its own
(``ReconfigAllocator(params, ...)``, to study the allocation alone) or a controller's
(``BacksteppingSMC.alloc``, which reads and, through the methods, changes the state that
controller flies with). It computes nothing itself.
"""

from __future__ import annotations

import numpy as np

from controllers.reconfig_law import (
    MODES,
    P_GFB,
    P_MING,
    P_PAPER,
    P_RTOL,
    P_YDF,
    P_YSEC,
    S_ACTIVE,
    S_ALLOC_N,
    S_COND,
    S_EQUIV,
    S_EST,
    S_FAILED,
    S_FC,
    S_FRAME_ANGLE,
    S_FS,
    S_MODE,
    S_NFAILED,
    S_U,
    S_UCMD,
    S_UG,
    S_XI,
    S_YAWDROP,
    S_YAWFRAC,
    _allocate,
    _drop_yaw,
    _eq24_rhs,
    _fail,
    _set_gains,
    _trim_command,
    _trim_margin,
    _yaw_drop_needed,
    condition_number,
    pack_allocator,
)
from uav_mj.control.layout import A_EST_GAIN, AUX_N, O_CMD, OUT_N
from uav_mj.errors import ConfigError
from uav_mj.params import NominalParams

__all__ = ["MODES", "ReconfigAllocator", "condition_number", "stability_criterion"]


def stability_criterion(B_att: np.ndarray | None, xi_hat: float, h_alpha_norm: float,
                        demand_norm: float, cond: float | None = None
                        ) -> tuple[bool, float, float]:
    """Seed 001 eq. 24 as a test: ``(ok, lhs, rhs)`` with lhs = ‖Hα‖, rhs = cond(B) ξ̂ ‖demand‖.

    ``B_att`` (k, n): angular acceleration per unit command of the active rotors (k = 3, or 2
    with yaw dropped). ``cond`` may be given to skip the SVD.
    """
    if xi_hat <= 0:  # no saturation: the law's shortcut
        return True, float(h_alpha_norm), 0.0
    c = condition_number(B_att) if cond is None else cond
    rhs = _eq24_rhs(float(c), float(xi_hat), float(demand_norm))
    return bool(h_alpha_norm >= rhs), float(h_alpha_norm), float(rhs)


class ReconfigAllocator:
    """Seed 001 reconfiguring allocator: healthy / gain fault / rotor off / yaw dropped.

    Parameters (the allocator settings of :mod:`controllers.reconfig_law`)
    ----------
    params : NominalParams
        Nominal airframe (``B4``, ``ctrl_min/max``, ``inertia``, ``rotor_pos_b``, mass).
    weighting : {"scaled", "paper"}
        ``(B diag ĝ)⁺`` or eq. 22 as printed ``diag(ĝ)⁻¹ B⁺``.
    yaw_drop_fraction : float
        After a failure, yaw is dropped if the 4-row hover solution leaves an active rotor below
        this fraction of the mean hover thrust (or if the hover wrench is not reachable at all).
    gain_fault_beta : float
        β̂ from which the mode reads ``gain_fault`` (seed 001: 0.15).
    min_gain : float
        Lower clip of the gains used for allocation.
    refresh_tol : float
        The pseudo-inverse is recomputed only when a gain moved by more than this.
    yaw_secondary : bool
        With yaw dropped, realise the τz passed in only in the null space of the three kept rows
        and only as far as the limits allow (ours).
    """

    def __init__(self, params: NominalParams, weighting: str = "scaled",
                 yaw_drop_fraction: float = 0.05, gain_fault_beta: float = 0.15,
                 min_gain: float = 0.05, refresh_tol: float = 5e-3,
                 yaw_secondary: bool = False):
        P, S = pack_allocator(params, weighting, yaw_drop_fraction, gain_fault_beta, min_gain,
                              refresh_tol, yaw_secondary)
        self._attach(params, P, S, S.copy())

    @classmethod
    def of(cls, ctrl) -> ReconfigAllocator:
        """The allocator of a :class:`~controllers.backstepping.BacksteppingSMC`, on its state."""
        al = cls.__new__(cls)
        al._attach(ctrl.p, ctrl._P, ctrl._S, ctrl._S0)
        return al

    def _attach(self, params, P, S, S0) -> None:
        self.params = params
        self.B4 = np.asarray(params.B4, dtype=float)
        self.nu = self.B4.shape[1]
        self.ctrl_min = np.asarray(params.ctrl_min, dtype=float)
        self.ctrl_max = np.asarray(params.ctrl_max, dtype=float)
        self._P, self._S, self._S0 = P, S, S0
        self._aux = np.zeros(AUX_N)
        self._out = np.zeros(OUT_N)

    # -- settings ------------------------------------------------------------------------------
    @property
    def weighting(self) -> str:
        return "paper" if self._P[P_PAPER] != 0.0 else "scaled"

    @property
    def yaw_secondary(self) -> bool:
        return bool(self._P[P_YSEC])

    @property
    def yaw_drop_fraction(self) -> float:
        return float(self._P[P_YDF])

    @property
    def gain_fault_beta(self) -> float:
        return float(self._P[P_GFB])

    @property
    def min_gain(self) -> float:
        return float(self._P[P_MING])

    @property
    def refresh_tol(self) -> float:
        return float(self._P[P_RTOL])

    # -- state ---------------------------------------------------------------------------------
    def reset(self) -> None:
        """Back to the nominal allocation (the allocator's part of the state only)."""
        self._S[:S_ALLOC_N] = self._S0[:S_ALLOC_N]

    def _vec(self, offset: int) -> np.ndarray:
        return self._S[offset:offset + self.nu].copy()

    @property
    def mode_index(self) -> int:
        return int(self._S[S_MODE])

    @property
    def mode(self) -> str:
        """``nominal``, ``gain_fault``, ``rotor_off`` or ``yaw_dropped``."""
        return MODES[self.mode_index]

    @property
    def active(self) -> np.ndarray:
        return self._S[S_ACTIVE:S_ACTIVE + self.nu] != 0.0

    @property
    def failed(self) -> list[int]:
        """Removed rotors, in removal order."""
        return [int(i) for i in self._S[S_FAILED:S_FAILED + int(self._S[S_NFAILED])]]

    @property
    def yaw_dropped(self) -> bool:
        return bool(self._S[S_YAWDROP])

    @property
    def frame_angle(self) -> float:
        """Angle of the failed-arm frame (eq. 27), rad; 0 unless yaw dropped."""
        return float(self._S[S_FRAME_ANGLE])

    @property
    def frame_cos_sin(self) -> tuple[float, float]:
        return float(self._S[S_FC]), float(self._S[S_FS])

    def rotation(self) -> np.ndarray:
        """(2, 2) Rᵀ: body (τx, τy) → failed-arm frame components (identity unless yaw dropped)."""
        c, s = self.frame_cos_sin
        return np.array([[c, s], [-s, c]])

    @property
    def est_gain(self) -> np.ndarray:
        return self._vec(S_EST)

    @property
    def used_gain(self) -> np.ndarray:
        """Gains the allocation uses (ĝ clipped to ``min_gain``; 0 for removed rotors)."""
        return self._vec(S_UG)

    @property
    def u_cmd(self) -> np.ndarray:
        return self._vec(S_UCMD)

    @property
    def u(self) -> np.ndarray:
        return self._vec(S_U)

    @property
    def equiv_gain(self) -> np.ndarray:
        """Saturation-equivalent gains k̃ of the last allocation (eq. 23)."""
        return self._vec(S_EQUIV)

    @property
    def xi_hat(self) -> float:
        """ξ̂ of the last allocation (eq. 23)."""
        return float(self._S[S_XI])

    @property
    def yaw_fraction(self) -> float:
        """λ of the last secondary-yaw allocation."""
        return float(self._S[S_YAWFRAC])

    @property
    def cond_att(self) -> float:
        """cond(B) of eq. 24 for the current rows, rotors and gains."""
        return float(self._S[S_COND])

    # -- the law's operations --------------------------------------------------------------------
    def set_gains(self, est_gain: np.ndarray) -> None:
        """Use the estimated effectiveness ĝ (nu,) (failed rotors' values are ignored)."""
        g = np.asarray(est_gain, dtype=float)
        if g.shape != (self.nu,):
            raise ConfigError(f"est_gain must have shape ({self.nu},), got {g.shape}")
        self._aux[A_EST_GAIN:A_EST_GAIN + self.nu] = g
        _set_gains(self._P, self._S, self._aux)

    def fail(self, i: int) -> bool:
        """Remove rotor ``i`` (eq. 25). Returns True if yaw had to be dropped as a consequence."""
        if not 0 <= i < self.nu:
            raise ConfigError(f"rotor index must be in [0, {self.nu}), got {i}")
        return bool(_fail(self._P, self._S, int(i)))

    def drop_yaw(self, axis_rotor: int | None = None) -> None:
        """Give up yaw (eqs. 26–27); roll/pitch rows in the frame whose x lies on the arm of
        ``axis_rotor`` (default: the first failed rotor)."""
        if axis_rotor is None:
            if not self.failed:
                raise ConfigError("drop_yaw needs a rotor: none has failed")
            axis_rotor = self.failed[0]
        _drop_yaw(self._P, self._S, int(axis_rotor))

    def yaw_drop_needed(self) -> bool:
        """Would the 4-row allocation leave a rotor near zero or negative thrust at hover?"""
        return bool(_yaw_drop_needed(self._P, self._S))

    def allocate(self, wrench4) -> np.ndarray:
        """Rotor commands (nu,) N for the body wrench [Fz, τx, τy, τz]."""
        w = [float(v) for v in wrench4]
        _allocate(self._P, self._S, w[0], w[1], w[2], w[3], self._out)
        return self._out[O_CMD:O_CMD + self.nu].copy()

    def trim_allocation(self, Fz: float) -> np.ndarray:
        """Commands (nu,) for the wrench [Fz, 0, 0, 0] (weight only), clipped to the limits;
        the state is not changed."""
        return np.array([_trim_command(self._P, self._S, j, float(Fz)) for j in range(self.nu)])

    def trim_margin(self, Fz: float) -> float:
        """Smallest distance of the trim allocation to the command limits, in units of the mean
        trim thrust per active rotor; the state is not changed."""
        return float(_trim_margin(self._P, self._S, float(Fz)))

    def stability_ok(self, h_alpha_norm: float, demand_norm: float) -> tuple[bool, float, float]:
        """Seed 001 eq. 24 for the last allocation: ``(ok, ‖Hα‖, cond(B) ξ̂ ‖demand‖)``."""
        return stability_criterion(None, self.xi_hat, h_alpha_norm, demand_norm,
                                   cond=self.cond_att)
