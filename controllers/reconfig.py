"""Reconfigurable control allocation of seed 001 §3.2 (eqs. 20–27), generic over ``nu`` rotors.

Notation. Our actuators take rotor thrust (N); the fault layer applies ``thrust_i = g_i × u_i``.
Seed 001's lift factor ratio k̂_i / k̄_i is the estimated gain ĝ_i, its K̂ = diag(ĝ), and its
Ω_i² (rotor speed squared, the input) is our command u_i. The effectiveness matrix ``B4`` (rows
Fz, τx, τy, τz, per newton of thrust) comes from :class:`uav_mj.params.NominalParams`; the
paper's B (eq. 21) is ``J⁻¹ B4[1:]`` (angular acceleration per newton), which only rescales rows.

Modes
-----
``nominal`` / ``gain_fault``
    Pseudo-inverse allocation with the estimated gains (eq. 22). Default
    ``weighting="scaled"``: u = (B4 diag(ĝ))⁺ w, the minimum-norm command that produces w with the
    degraded rotors (a weak rotor gets a share ∝ ĝ², it is unloaded). ``weighting="paper"``: eq. 22
    as printed, u = diag(ĝ)⁻¹ B4⁺ w (the healthy thrust distribution, each command scaled up by
    1/ĝ: the weak rotor is driven towards saturation). Both give B4 diag(ĝ) u = w exactly when
    nothing saturates. Commands are then clipped to ``[ctrl_min, ctrl_max]``.
    Saturation-equivalent gain (eq. 23): a rotor that cannot reach its command acts as
    ``k̃_i = ĝ_i u_applied,i / u_cmd,i``; ξ̂ = ‖I − K̃ K̂⁻¹‖₂ = max_i |1 − u_applied,i / u_cmd,i|.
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
    (see :class:`controllers.backstepping.BacksteppingSMC`), which is what the paper uses it for
    ("to avoid the asymmetry of B₃ₓ₅ in roll and pitch making the controller diverge").

Stability criterion (eq. 24)
----------------------------
From V̇₂ = −‖σ‖ (‖Hα‖ − ρ̂ ξ̂ ρ̃ ‖A(z₂ − C z₁) + F − η̈_d + C ż₁‖) − ZᵀQZ ≤ 0: the switching term
must dominate the allocation mismatch. The paper writes ρ̂ = √λmax(BᵀB), ρ̃ = √λmin(BᵀB); for a
3 × 6 B the latter is literally 0, and the bound it comes from is ‖B (I − K̃K̂⁻¹) B⁺‖ ≤ ‖B‖ ξ̂ ‖B⁺‖,
so we take ρ̃ = ‖B⁺‖ = 1 / σ_min(B): the criterion is ``‖Hα‖ ≥ cond(B) ξ̂ ‖demand‖`` with
B = J⁻¹ B4[torque rows, active] diag(ĝ). :meth:`ReconfigAllocator.stability_ok` evaluates it; the
controller switches a gain-faulted rotor off when it keeps failing.
"""

from __future__ import annotations

import math

import numpy as np

from uav_mj.errors import ConfigError
from uav_mj.params import NominalParams

__all__ = ["MODES", "ReconfigAllocator", "condition_number", "stability_criterion"]

MODES = ("nominal", "gain_fault", "rotor_off", "yaw_dropped")


def condition_number(B: np.ndarray) -> float:
    """σ_max / σ_min of B (k, n), k ≤ n; inf if rank-deficient. ρ̂ ρ̃ of eq. 24 (module doc)."""
    sv = np.linalg.svd(B, compute_uv=False)
    return float(sv[0] / sv[-1]) if sv.size and sv[-1] > 0 else math.inf


def stability_criterion(B_att: np.ndarray, xi_hat: float, h_alpha_norm: float,
                        demand_norm: float, cond: float | None = None
                        ) -> tuple[bool, float, float]:
    """Seed 001 eq. 24 as a test: ``(ok, lhs, rhs)`` with lhs = ‖Hα‖, rhs = cond(B) ξ̂ ‖demand‖.

    ``B_att`` (k, n): angular acceleration per unit command of the active rotors (k = 3, or 2
    with yaw dropped). ``cond`` may be given to skip the SVD.
    """
    if xi_hat <= 0:
        return True, float(h_alpha_norm), 0.0
    c = condition_number(B_att) if cond is None else cond
    rhs = c * xi_hat * demand_norm
    return bool(h_alpha_norm >= rhs), float(h_alpha_norm), float(rhs)


class ReconfigAllocator:
    """Seed 001 reconfiguring allocator: healthy / gain fault / rotor off / yaw dropped.

    Parameters
    ----------
    params : NominalParams
        Nominal airframe (``B4``, ``ctrl_min/max``, ``inertia``, ``rotor_pos_b``, mass).
    weighting : {"scaled", "paper"}
        ``(B diag ĝ)⁺`` or eq. 22 as printed ``diag(ĝ)⁻¹ B⁺`` (module docstring).
    yaw_drop_fraction : float
        After a failure, yaw is dropped if the 4-row hover solution leaves an active rotor below
        this fraction of the mean hover thrust (or if the hover wrench is not reachable at all).
    gain_fault_beta : float
        β̂ from which the mode reads ``gain_fault`` (seed 001: 0.15).
    min_gain : float
        Lower clip of the gains used for allocation (an active rotor at ĝ ≈ 0 should be failed).
    refresh_tol : float
        The pseudo-inverse is recomputed only when a gain moved by more than this (5e-3: about
        3σ of the bank's converged estimate noise, so it is not rebuilt on noise every step).
    yaw_secondary : bool
        With yaw dropped, use the yaw torque the caller still passes (e.g. a yaw-rate damping
        demand) as a *secondary* objective, in the null space of the three kept rows, scaled
        back so that no command leaves its limits (ours; the paper ignores yaw then, and the
        craft spins up). Roll, pitch and thrust are never traded for it.
    """

    def __init__(self, params: NominalParams, weighting: str = "scaled",
                 yaw_drop_fraction: float = 0.05, gain_fault_beta: float = 0.15,
                 min_gain: float = 0.05, refresh_tol: float = 5e-3,
                 yaw_secondary: bool = False):
        if weighting not in ("scaled", "paper"):
            raise ConfigError(f"weighting must be 'scaled' or 'paper', got {weighting!r}",
                              key="controller.gains.weighting")
        B4 = np.asarray(params.B4, dtype=float)
        if B4.shape[0] != 4:
            raise ConfigError(f"params.B4 must have 4 rows, has shape {B4.shape}")
        self.params = params
        self.B4 = B4
        self.nu = B4.shape[1]
        self.weighting = weighting
        self.yaw_drop_fraction = float(yaw_drop_fraction)
        self.gain_fault_beta = float(gain_fault_beta)
        self.min_gain = float(min_gain)
        self.refresh_tol = float(refresh_tol)
        self.yaw_secondary = bool(yaw_secondary)
        self.Jinv = np.linalg.inv(np.asarray(params.inertia, dtype=float))
        self.ctrl_min = np.asarray(params.ctrl_min, dtype=float)
        self.ctrl_max = np.asarray(params.ctrl_max, dtype=float)
        pos = np.asarray(params.rotor_pos_b, dtype=float)
        self.azimuth = np.arctan2(pos[:, 1], pos[:, 0])
        self.reset()

    # -- state --------------------------------------------------------------------------------

    def reset(self) -> None:
        nu = self.nu
        self.active = np.ones(nu, dtype=bool)
        self.failed: list[int] = []
        self.yaw_dropped = False
        self.frame_angle = 0.0
        self.est_gain = np.ones(nu)
        self.u_cmd = np.zeros(nu)
        self.u = np.zeros(nu)
        self.equiv_gain = np.ones(nu)
        self.xi_hat = 0.0
        self._used_gain = np.ones(nu)
        self.yaw_fraction = 0.0
        self._rebuild()
        self._update_mode()

    @property
    def used_gain(self) -> np.ndarray:
        """Gains the allocation uses (ĝ clipped to ``min_gain``; 0 for removed rotors)."""
        return self._ug.copy()

    @property
    def mode(self) -> str:
        """``nominal``, ``gain_fault``, ``rotor_off`` or ``yaw_dropped``."""
        return MODES[self.mode_index]

    def _update_mode(self, est: list[float] | None = None) -> None:
        if self.failed:
            self.mode_index = 3 if self.yaw_dropped else 2
            return
        if est is not None:  # set_gains' float list (no NaN): the same test on floats
            thr = self.gain_fault_beta
            act = self.active.tolist()
            self.mode_index = int(any(a and 1.0 - v >= thr for v, a in zip(est, act, strict=True)))
            return
        beta = 1.0 - self.est_gain[self.active]
        self.mode_index = int(bool(beta.size and beta.max() >= self.gain_fault_beta))

    def set_gains(self, est_gain: np.ndarray) -> None:
        """Use the estimated effectiveness ĝ (nu,) (failed rotors' values are ignored)."""
        g = np.asarray(est_gain, dtype=float)
        if g.shape != (self.nu,):
            raise ConfigError(f"est_gain must have shape ({self.nu},), got {g.shape}")
        self.est_gain = g.copy()
        gl = g.tolist()
        if not math.isnan(sum(gl)):  # no NaN (else numpy's semantics below): test in floats
            mg, tol = self.min_gain, self.refresh_tol
            act = self.active.tolist()
            for v, u, a in zip(gl, self._ug_l, act, strict=True):
                if a and abs((v if v >= mg else mg) - u) > tol:
                    self._used_gain = np.maximum(g, mg)
                    self._rebuild()
                    break
            self._update_mode(gl)
            return
        g_use = np.maximum(g, self.min_gain)
        diff = np.abs(g_use - self._used_gain)
        diff[~self.active] = 0.0
        if diff.max() > self.refresh_tol:
            self._used_gain = g_use
            self._rebuild()
        self._update_mode()

    def fail(self, i: int, auto_drop_yaw: bool = True) -> bool:
        """Remove rotor ``i`` (eq. 25). Returns True if yaw had to be dropped as a consequence."""
        if not 0 <= i < self.nu:
            raise ConfigError(f"rotor index must be in [0, {self.nu}), got {i}")
        if not self.active[i]:
            return False
        self.active[i] = False
        self.failed.append(int(i))
        self._rebuild()
        self._update_mode()
        if auto_drop_yaw and not self.yaw_dropped and self.yaw_drop_needed():
            self.drop_yaw(i)
            return True
        return False

    def drop_yaw(self, axis_rotor: int | None = None) -> None:
        """Give up yaw (eqs. 26–27); roll/pitch rows in the frame whose x lies on the failed arm."""
        if axis_rotor is None:
            axis_rotor = self.failed[0] if self.failed else None
        self.frame_angle = float(self.azimuth[axis_rotor]) if axis_rotor is not None else 0.0
        self.yaw_dropped = True
        self._rebuild()
        self._update_mode()

    def yaw_drop_needed(self) -> bool:
        """Would the 4-row allocation leave a rotor near zero or negative thrust at hover?"""
        p = self.params
        act = self.active
        n = int(act.sum())
        if n < 4:
            return True
        B = self.B4[:, act] * self._used_gain[act]
        w = np.array([p.mass * p.gravity, 0.0, 0.0, 0.0])
        u, *_ = np.linalg.lstsq(B, w, rcond=None)
        if np.linalg.norm(B @ u - w) > 1e-6 * w[0]:
            return True
        if self.weighting == "paper":
            u = np.linalg.pinv(self.B4[:, act]) @ w / self._used_gain[act]
        return bool(u.min() < self.yaw_drop_fraction * w[0] / n)

    # -- allocation ---------------------------------------------------------------------------

    @property
    def frame_cos_sin(self) -> tuple[float, float]:
        """(cos, sin) of the failed-arm frame angle (1, 0 unless yaw dropped)."""
        return math.cos(self.frame_angle), math.sin(self.frame_angle)

    def rotation(self) -> np.ndarray:
        """(2, 2) Rᵀ: body (τx, τy) → failed-arm frame components (identity unless yaw dropped)."""
        c, s = self.frame_cos_sin
        return np.array([[c, s], [-s, c]])

    def _rows(self) -> np.ndarray:
        """Allocation rows (k, nu): B4, or [Fz; Rᵀ(τx, τy)] (failed-arm frame) with yaw dropped."""
        if not self.yaw_dropped:
            return self.B4
        return np.vstack([self.B4[:1], self.rotation() @ self.B4[1:3]])

    def _rebuild(self) -> None:
        act = self.active
        rows = self._rows()
        g = self._used_gain[act]
        Ba = rows[:, act]
        if self.weighting == "scaled":
            M = np.linalg.pinv(Ba * g)
        else:
            M = np.linalg.pinv(Ba) / g[:, None]
        self._M = M
        self._Mfull = np.zeros((self.nu, M.shape[1]))
        self._Mfull[act] = M
        # per-step helpers: the Fz column (trim allocation), gains as used (0 when removed)
        self._trim_col = self._Mfull[:, 0].copy()
        self._ug = np.where(act, self._used_gain, 0.0)
        self._ug_l = self._used_gain.tolist()
        # yaw as a secondary objective with yaw dropped: n (nu,) with rows·n = 0 and yaw·n = 1,
        # the minimum-norm such direction (null-space projection of the yaw row)
        self._nz = None
        if self.yaw_dropped and self.yaw_secondary:
            Bz = self.B4[3, act] * g
            A = Ba * g  # achieved rows per unit command (both weightings)
            v = Bz - np.linalg.pinv(A) @ (A @ Bz)
            den = float(Bz @ v)
            if den > 1e-9 * float(Bz @ Bz):
                nz = np.zeros(self.nu)
                nz[act] = v / den
                self._nz = nz
                self._Bz_full = np.where(act, self.B4[3] * self._used_gain, 0.0)
        # removed rotors get ctrl_min: their row of _Mfull is zero and the clip applies it
        self._lo = self.ctrl_min
        self._lo_l = self._lo.tolist()
        self._hi_l = self.ctrl_max.tolist()
        # the paper's B (eq. 21): angular acceleration per unit command of the active rotors
        JB = self.Jinv @ self.B4[1:]
        if self.yaw_dropped:
            JB = self.rotation() @ JB[:2]
        self.B_att = JB[:, act] * g
        self.cond_att = condition_number(self.B_att)

    def demand_rows(self, wrench4: np.ndarray) -> np.ndarray:
        """The wrench [Fz, τx, τy, τz] in the allocation's rows and frame."""
        w = np.asarray(wrench4, dtype=float)
        if not self.yaw_dropped:
            return w
        return np.concatenate([w[:1], self.rotation() @ w[1:3]])

    def allocate(self, wrench4) -> np.ndarray:
        """Rotor commands (nu,) N for the body wrench [Fz, τx, τy, τz].

        With yaw dropped τz is ignored, or (``yaw_secondary``) realised only in the null space
        of the kept rows and only as far as the limits allow (``yaw_fraction``).
        """
        if self.yaw_dropped:
            Fz, tx, ty = float(wrench4[0]), float(wrench4[1]), float(wrench4[2])
            c, s = self.frame_cos_sin
            w = np.array([Fz, c * tx + s * ty, -s * tx + c * ty])
        else:
            w = np.asarray(wrench4, dtype=float)
        u_cmd = self._Mfull @ w  # zero rows for removed rotors
        if self._nz is not None and len(wrench4) > 3 and float(wrench4[3]) != 0.0:
            u_cmd = self._add_secondary_yaw(u_cmd, float(wrench4[3]))
        u = np.minimum(np.maximum(u_cmd, self._lo), self.ctrl_max)
        self.u_cmd = u_cmd
        self.u = u
        ul, cl = u.tolist(), u_cmd.tolist()
        if ul == cl:  # nothing saturated: k̃ = ĝ, ξ̂ = 0
            self.equiv_gain = self._ug.copy()
            self.xi_hat = 0.0
            return u
        # eq. 23: a rotor that cannot reach its command acts as k̃ = ĝ u_applied / u_cmd
        ratio = [(a / c if abs(c) > 1e-9 else 1.0) if on else 0.0
                 for a, c, on in zip(ul, cl, self.active.tolist(), strict=True)]
        self.equiv_gain = self._used_gain * np.array(ratio)
        dev = [abs(1.0 - r) for r, on in zip(ratio, self.active.tolist(), strict=True) if on]
        xi = max(dev, default=0.0)
        # np.max semantics: a NaN anywhere gives NaN; initial=0 (the deviations are ≥ 0 anyway)
        self.xi_hat = math.nan if math.isnan(sum(dev)) else max(xi, 0.0)
        return u

    def _add_secondary_yaw(self, u0: np.ndarray, tz: float) -> np.ndarray:
        """u0 + λ n (τz − τz(u0)), λ ∈ [0, 1] the largest keeping every active command in
        its limits (u0's own excursions are left to the clip: λ never makes them worse)."""
        nz = self._nz
        uy = nz * (tz - float(self._Bz_full @ u0))
        lam = 1.0
        lo, hi = self._lo_l, self._hi_l
        for y, u, lo_j, hi_j in zip(uy.tolist(), u0.tolist(), lo, hi, strict=True):
            if y != 0.0:  # np.flatnonzero(uy): NaN counts as non-zero
                room = hi_j - u if y > 0 else lo_j - u
                lam = min(lam, max(0.0, room / y))
        self.yaw_fraction = lam
        return u0 + lam * uy

    def trim_allocation(self, Fz: float) -> np.ndarray:
        """Commands (nu,) for the wrench [Fz, 0, 0, 0] (weight only), clipped to the limits.

        Does not change the allocator's state (``u``, ``xi_hat``, ...)."""
        # = _Mfull @ demand_rows([Fz, 0, 0, 0]): the zero entries add exact zeros
        u = self._trim_col * float(Fz)
        return np.minimum(np.maximum(u, self._lo), self.ctrl_max)

    def trim_margin(self, Fz: float) -> float:
        """Smallest distance of the trim allocation ([Fz, 0, 0, 0]) to the command limits.

        In units of the mean trim thrust per active rotor: 0 means a rotor is already at a limit
        when only the weight is carried. Does not change the allocator's state.
        """
        act = self.active
        u = self._M @ self.demand_rows(np.array([Fz, 0.0, 0.0, 0.0]))
        mean = Fz / max(int(act.sum()), 1)
        if mean <= 0:
            return 0.0
        lo = (u - self.ctrl_min[act]) / mean
        hi = (self.ctrl_max[act] - u) / mean
        return float(min(lo.min(), hi.min()))

    def stability_ok(self, h_alpha_norm: float, demand_norm: float) -> tuple[bool, float, float]:
        """Seed 001 eq. 24 for the last allocation: ``(ok, ‖Hα‖, cond(B) ξ̂ ‖demand‖)``."""
        return stability_criterion(self.B_att, self.xi_hat, h_alpha_norm, demand_norm,
                                   cond=self.cond_att)

    def achieved(self, u: np.ndarray, gains: np.ndarray | None = None) -> np.ndarray:
        """Body wrench [Fz, τx, τy, τz] that commands ``u`` produce with ``gains`` (default ĝ)."""
        g = self.est_gain if gains is None else np.asarray(gains, dtype=float)
        return self.B4 @ (g * np.asarray(u, dtype=float))
