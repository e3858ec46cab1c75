"""Backstepping sliding-mode reconfigurable controller of seed 001 (§3.2, eq. 28; SPEC §4.3).

Attitude law (seed 001 eq. 28), per channel of η = (φ, θ, ψ), with the small-angle kinematics
η̇ ≈ ω the paper uses (T ≈ I):

    z₁ = η − η_d,   α_v = η̇_d − C z₁ (virtual control),   z₂ = η̇ − α_v = ż₁ + C z₁,
    σ = A z₁ + z₂,
    η̈_cmd = −A (z₂ − C z₁) − F + η̈_d − C ż₁ − H (σ + α sgn σ),     τ = J η̈_cmd,

so that σ̇ = −H (σ + α sgn σ). The paper does not print σ; σ = A z₁ + z₂ is the surface for which
eq. 28 is exactly that reaching law (ż₁ = z₂ − C z₁, so A ż₁ = A(z₂ − C z₁)), and it matches the
terms of eq. 24. F = −J⁻¹ (ω × J ω) is the lumped rigid-body term (for diagonal J, seed 002 eq. 7:
F = [(I_y − I_z)/I_x q r, (I_z − I_x)/I_y p r, (I_x − I_y)/I_z p q]). ``boundary > 0`` replaces
sgn σ by sat(σ / boundary) against chattering (our choice; 0 gives the paper's sgn). The paper
prints no gain values: the defaults are ours (angular-acceleration units, so they carry over
between airframes).

What we add (the paper flies attitude only): an outer PID position loop producing the desired
acceleration, mapped to thrust and tilt as in the seed 000/002 cascade (SPEC §4.1 eq. 28):
U_F = m √(U_x² + U_y² + (U_z + g)²), φ_d = asin(m (U_x sψ − U_y cψ) / U_F),
θ_d = atan((U_x cψ + U_y sψ) / (U_z + g)), with a feed-forward of the in-plane force the tilted
rotors produce (B6's F_x, F_y rows, last step's commands and gains, rotated by the measured yaw)
removed from U while yaw is controlled. η̇_d for roll and pitch is a filtered (dirty)
derivative of φ_d, θ_d; η̈_d for them is 0; yaw uses the reference's rate and acceleration.

Reconfiguration (``reconfigure=True``, the default) through :class:`ReconfigAllocator`:

* every step the bank's estimates ĝ set the allocation gains (eq. 22; the paper also corrects
  the controller for healthy-class fluctuations);
* a rotor diagnosed as failed (class 2) is removed (eq. 25), and yaw is dropped if needed
  (eqs. 26–27);
* while a rotor is in the gain-fault class, the eq. 24 criterion is checked on every step; if it
  fails continuously for ``eq24_hold`` seconds, while the trim allocation is itself close to a
  limit (``eq24_trim_margin``, our guard), the rotor with the largest β̂ is switched off and
  handled as failed (only while no rotor has been removed yet).

With yaw dropped the yaw channel is free (no yaw torque demand, ψ_d := measured ψ for the position
loop) and the roll/pitch channels are computed in the body frame rotated about z_b so that x lies
on the failed arm (eq. 27): the attitude errors, rates, F and η̈_d of roll/pitch are rotated into
that frame (small-angle: body-axis rotations ≈ Euler-angle errors), the law is applied per rotated
channel and the torque is rotated back.

``diag=None`` (no bank) or ``reconfigure=False``: nominal allocation (all gains 1, no removal).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from controllers.reconfig import ReconfigAllocator
from uav_mj.control.controller import ControllerContext
from uav_mj.errors import ConfigError
from uav_mj.types import Diagnosis, Measurement, ReferenceSample

__all__ = ["BacksteppingSMC", "BacksteppingSMCGains"]

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class BacksteppingSMCGains:
    """Gains of :class:`BacksteppingSMC` (seed 001 prints none; these are ours).

    Attributes
    ----------
    reconfigure : bool
        Use the bank's diagnosis (gain correction, rotor removal, yaw dropping). False: nominal.
    kp_pos, kd_pos, ki_pos : 3 floats
        Position PID on (x, y, z), 1/s², 1/s, 1/s³.
    i_limit : float
        Clamp of the integral term's acceleration, m/s².
    max_tilt : float
        Limit of φ_d and θ_d, rad.
    C, A, H : 3 floats
        Virtual-control gain, surface gain and reaching gain per channel (φ, θ, ψ), 1/s.
    alpha : 3 floats
        Switching gain α per channel, rad/s (the term is H α sgn σ).
    boundary : float
        Boundary layer of sat(σ/boundary), rad/s; 0 uses the paper's sgn.
    deriv_tau : float
        Time constant of the dirty derivative giving φ̇_d, θ̇_d, s (0: η̇_d = 0).
    weighting : str
        Allocation weighting, ``"scaled"`` or ``"paper"`` (see :mod:`controllers.reconfig`).
    eq24_hold : float
        How long the eq. 24 criterion must fail before a gain-faulted rotor is switched off, s.
    eq24_trim_margin : float
        Guard (ours): eq. 24 failures count only while the trim allocation (weight only) leaves
        some rotor closer than this fraction of the mean trim thrust to a command limit, i.e.
        while the gain fault itself has eaten the allocation's margin. Without it, saturation
        from a second, not yet diagnosed fault would switch off the wrong rotor.
    yaw_drop_fraction : float
        Passed to the allocator (rotor near zero thrust ⇒ drop yaw).
    yaw_rate_damping : float
        Ours, 1/s. With yaw dropped the paper leaves the yaw torque free and the hex spins up
        (≈ 10 rad/s within 3 s of a failure in MuJoCo, where the small-angle attitude loop then
        loses roll/pitch). With k > 0 the controller asks τz = −I_z k r and the allocator
        realises it only in the null space of the kept rows (thrust, roll, pitch), as far as
        the rotor limits allow: the yaw angle stays given up, its rate is damped with what is
        left. 0 (default): the paper's eqs. 26-28 as printed.
    """

    reconfigure: bool = True
    kp_pos: Vec3 = (2.0, 2.0, 4.0)
    kd_pos: Vec3 = (2.5, 2.5, 4.0)
    ki_pos: Vec3 = (0.3, 0.3, 1.0)
    i_limit: float = 2.0
    max_tilt: float = 0.5
    C: Vec3 = (6.0, 6.0, 3.0)
    A: Vec3 = (6.0, 6.0, 3.0)
    H: Vec3 = (15.0, 15.0, 8.0)
    alpha: Vec3 = (0.2, 0.2, 0.2)
    boundary: float = 0.2
    deriv_tau: float = 0.03
    weighting: str = "scaled"
    eq24_hold: float = 0.05
    eq24_trim_margin: float = 0.25
    yaw_drop_fraction: float = 0.05
    yaw_rate_damping: float = 0.0

    def __post_init__(self) -> None:
        for key in ("kp_pos", "kd_pos", "ki_pos", "C", "A", "H", "alpha"):
            v = getattr(self, key)
            if len(v) != 3 or min(v) < 0:
                raise ConfigError(f"needs 3 non-negative values, got {v!r}",
                                  key=f"controller.gains.{key}")
        for key in ("i_limit", "boundary", "deriv_tau", "eq24_hold", "eq24_trim_margin",
                    "yaw_drop_fraction", "yaw_rate_damping"):
            if getattr(self, key) < 0:
                raise ConfigError(f"must be ≥ 0, got {getattr(self, key)!r}",
                                  key=f"controller.gains.{key}")
        if not 0 < self.max_tilt < math.pi / 2:
            raise ConfigError(f"max_tilt must be in (0, π/2), got {self.max_tilt!r}",
                              key="controller.gains.max_tilt")
        if self.weighting not in ("scaled", "paper"):
            raise ConfigError(f"weighting must be 'scaled' or 'paper', got {self.weighting!r}",
                              key="controller.gains.weighting")

    @classmethod
    def from_dict(cls, d: dict) -> BacksteppingSMCGains:
        names = {f.name for f in fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ConfigError(f"unknown key(s) {sorted(unknown)}; expected some of "
                              f"{sorted(names)}", key="controller.gains")
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})


def _floats3(v) -> tuple[float, float, float]:
    return float(v[0]), float(v[1]), float(v[2])


def _wrap(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))


class BacksteppingSMC:
    """Seed 001 backstepping SMC with reconfiguring allocation; returns rotor thrusts (nu,)."""

    name = "backstepping_smc"
    output = "actuators"
    #: compiled twin for the fast flight path (uav_mj/fastpath.py), tested equal to compute
    kernel = "controllers.compiled.backstepping"
    Gains = BacksteppingSMCGains

    telemetry_names = (
        "sigma_roll", "sigma_pitch", "sigma_yaw",
        "z1_roll", "z1_pitch", "z1_yaw",
        "thrust_cmd", "xi_hat", "eq24_margin", "alloc_mode",
    )

    def __init__(self, ctx: ControllerContext, gains: BacksteppingSMCGains | None = None):
        self.ctx = ctx
        self.gains = gains if gains is not None else BacksteppingSMCGains()
        p = ctx.params
        if p.kind != "rotor":
            raise ConfigError(f"backstepping_smc needs a rotor airframe, got {p.airframe!r} "
                              f"(kind {p.kind!r})", key="controller")
        self.p = p
        self.dt = float(ctx.dt)
        self.J = np.asarray(p.inertia, dtype=float)
        self.Jinv = np.linalg.inv(self.J)
        g = self.gains
        self.alloc = ReconfigAllocator(p, weighting=g.weighting,
                                       yaw_drop_fraction=g.yaw_drop_fraction,
                                       yaw_secondary=g.yaw_rate_damping > 0)
        self._B_lat = np.asarray(p.B6, dtype=float)[:2]
        self._has_lateral = bool(np.any(np.abs(self._B_lat) > 1e-12))
        self._Jl = self.J.tolist()
        self._Jinvl = self.Jinv.tolist()
        # per-step constants of compute (hoisted; the same expressions as there)
        H, alpha = g.H, g.alpha
        self._h_alpha3 = math.sqrt(sum((H[k] * alpha[k]) ** 2 for k in range(3)))
        self._h_alpha2 = math.hypot(H[0] * alpha[0], H[1] * alpha[1])
        self._sin_max_tilt = math.sin(g.max_tilt)
        self._deriv_a = self.dt / (g.deriv_tau + self.dt) if g.deriv_tau > 0 else 0.0
        self.telemetry = np.zeros(len(self.telemetry_names))
        self.reset()

    def reset(self) -> None:
        self.alloc.reset()
        self.desired_rpy = np.zeros(3)
        self.telemetry[:] = 0.0
        self.events: list[tuple[float, str]] = []
        self._integ = [0.0, 0.0, 0.0]
        self._prev_tilt: tuple[float, float] | None = None
        self._tilt_rate = (0.0, 0.0)
        self._eq24_fail_since: float | None = None
        self._classes = np.zeros(self.p.nu, dtype=int)
        self._max_class = 0
        self._f_lat_b = (0.0, 0.0)

    # -- reconfiguration ----------------------------------------------------------------------

    def _reconfigure(self, t: float, diag: Diagnosis) -> None:
        al = self.alloc
        cls = diag.fault_class
        cl = cls.tolist() if isinstance(cls, np.ndarray) else list(cls)
        self._max_class = int(max(cl)) if cl else 0
        if self._max_class >= 2:
            act = al.active.tolist()
            for i in [j for j, c in enumerate(cl) if c == 2 and act[j]]:
                dropped = al.fail(int(i))
                self.events.append((t, f"rotor{i + 1} removed (failure)"
                                    + ("; yaw dropped" if dropped else "")))
        self._classes = cls
        al.set_gains(diag.est_gain)

    def _check_eq24(self, t: float, h_alpha_norm: float, demand_norm: float,
                    Fz: float) -> float:
        al = self.alloc
        if al.xi_hat <= 0:  # stability_criterion's shortcut (no saturation), without the call
            self._eq24_fail_since = None
            return float(h_alpha_norm) - 0.0
        ok, lhs, rhs = al.stability_ok(h_alpha_norm, demand_norm)
        # a second rotor is never switched off: with one already removed the airframe has no
        # redundancy left (the paper's criterion is for a gain fault on an otherwise healthy hex)
        if ok or self._max_class < 1 or al.failed:
            self._eq24_fail_since = None
            return lhs - rhs
        faulty = np.flatnonzero((np.asarray(self._classes) == 1) & al.active)
        if faulty.size == 0 or al.trim_margin(Fz) >= self.gains.eq24_trim_margin:
            self._eq24_fail_since = None
            return lhs - rhs
        if self._eq24_fail_since is None:
            self._eq24_fail_since = t
        elif t - self._eq24_fail_since >= self.gains.eq24_hold - 1e-9:
            i = int(faulty[np.argmin(al.est_gain[faulty])])
            dropped = al.fail(i)
            self.events.append((t, f"rotor{i + 1} switched off (eq. 24 failed, ξ̂={al.xi_hat:.2f})"
                                + ("; yaw dropped" if dropped else "")))
            self._eq24_fail_since = None
        return lhs - rhs

    # -- control ------------------------------------------------------------------------------

    def compute(self, t: float, meas: Measurement, ref: ReferenceSample,
                diag: Diagnosis | None) -> np.ndarray:
        """Rotor thrust commands (nu,) N. Scalar arithmetic on 3-vectors (numpy's per-call cost
        would dominate at this size); the allocation is one matrix product."""
        g, p = self.gains, self.p
        if g.reconfigure and diag is not None:
            self._reconfigure(t, diag)
        al = self.alloc
        yaw_free = al.yaw_dropped
        try:  # ndarrays (the simulation's); anything else goes through float() below
            roll, pitch, yaw = meas.euler_rpy.tolist()
            wx, wy, wz = meas.omega_b.tolist()
            px, py, pz = meas.pos_w.tolist()
            vx, vy, vz = meas.vel_w.tolist()
            rpx, rpy, rpz = ref.pos_w.tolist()
            rvx, rvy, rvz = ref.vel_w.tolist()
            rax, ray, raz = ref.acc_w.tolist()
        except AttributeError:
            roll, pitch, yaw = _floats3(meas.euler_rpy)
            wx, wy, wz = _floats3(meas.omega_b)
            px, py, pz = _floats3(meas.pos_w)
            vx, vy, vz = _floats3(meas.vel_w)
            rpx, rpy, rpz = _floats3(ref.pos_w)
            rvx, rvy, rvz = _floats3(ref.vel_w)
            rax, ray, raz = _floats3(ref.acc_w)
        dt = self.dt
        m = p.mass

        # --- outer position loop (our addition) → U_F, φ_d, θ_d ------------------------------
        (kp0, kp1, kp2), (kd0, kd1, kd2) = g.kp_pos, g.kd_pos
        ki, integ = g.ki_pos, self._integ
        lim = g.i_limit
        e0, e1, e2 = rpx - px, rpy - py, rpz - pz
        i0 = integ[0] + e0 * dt
        i1 = integ[1] + e1 * dt
        i2 = integ[2] + e2 * dt
        it0, it1, it2 = ki[0] * i0, ki[1] * i1, ki[2] * i2
        # anti-windup: clamp and keep the state consistent
        if it0 > lim or it0 < -lim:
            it0 = lim if it0 > 0 else -lim
            i0 = it0 / ki[0]
        if it1 > lim or it1 < -lim:
            it1 = lim if it1 > 0 else -lim
            i1 = it1 / ki[1]
        if it2 > lim or it2 < -lim:
            it2 = lim if it2 > 0 else -lim
            i2 = it2 / ki[2]
        integ[0], integ[1], integ[2] = i0, i1, i2
        U0 = rax + kp0 * e0 + kd0 * (rvx - vx) + it0
        U1 = ray + kp1 * e1 + kd1 * (rvy - vy) + it1
        U2 = raz + kp2 * e2 + kd2 * (rvz - vz) + it2
        cy, sy = math.cos(yaw), math.sin(yaw)
        if not yaw_free:
            # feed-forward of the in-plane body force the tilted rotors' trim thrusts produced
            # on the last step (B6's Fx, Fy rows with the allocation's gains): uneven thrusts
            # after a gain fault leave one the integral would remove only slowly. Not with yaw
            # free: the force then spins with the body and averages out, while chasing it would
            # make the tilt command rotate at the spin rate (tried with the yaw-rate damping's
            # slow spin in MuJoCo: a smaller position error, but larger roll/pitch tracking
            # errors after a failure and more tilt when no thrust margin is left; kept off)
            fx, fy = self._f_lat_b
            U0 -= (cy * fx - sy * fy) / m
            U1 -= (sy * fx + cy * fy) / m
        psi_d = yaw if yaw_free else float(ref.yaw)
        gz = max(U2 + p.gravity, 0.2 * p.gravity)  # never ask for less than 0.2 g upwards
        UF = m * math.sqrt(U0 ** 2 + U1 ** 2 + gz**2)
        cp, sp = math.cos(psi_d), math.sin(psi_d)
        st = self._sin_max_tilt
        phi_d = math.asin(min(max(m * (U0 * sp - U1 * cp) / UF, -st), st))
        theta_d = min(max(math.atan((U0 * cp + U1 * sp) / gz), -g.max_tilt), g.max_tilt)
        prev = self._prev_tilt
        if g.deriv_tau > 0 and prev is not None:
            a = self._deriv_a
            r0, r1 = self._tilt_rate
            r0 += a * ((phi_d - prev[0]) / dt - r0)
            r1 += a * ((theta_d - prev[1]) / dt - r1)
            self._tilt_rate = (r0, r1)
        self._prev_tilt = (phi_d, theta_d)
        drpy = self.desired_rpy
        drpy[0], drpy[1], drpy[2] = phi_d, theta_d, psi_d

        # --- attitude backstepping SMC (eq. 28) --------------------------------------------
        z10, z11, z12 = roll - phi_d, pitch - theta_d, _wrap(yaw - psi_d)
        ed0, ed1 = self._tilt_rate
        if yaw_free:
            ed2 = 0.0
            edd0 = edd1 = edd2 = 0.0
        else:
            ed2 = float(ref.yaw_rate)
            edd0 = edd1 = 0.0
            edd2 = float(ref.yaw_acc)
        # F = −J⁻¹ (ω × Jω), the lumped rigid-body term
        (J00, J01, J02), (J10, J11, J12), (J20, J21, J22) = self._Jl
        hx = J00 * wx + J01 * wy + J02 * wz
        hy = J10 * wx + J11 * wy + J12 * wz
        hz = J20 * wx + J21 * wy + J22 * wz
        cx, cyy, cz = wy * hz - wz * hy, wz * hx - wx * hz, wx * hy - wy * hx
        (I00, I01, I02), (I10, I11, I12), (I20, I21, I22) = self._Jinvl
        F0 = -(I00 * cx + I01 * cyy + I02 * cz)
        F1 = -(I10 * cx + I11 * cyy + I12 * cz)
        F2 = -(I20 * cx + I21 * cyy + I22 * cz)
        zd0, zd1, zd2 = wx - ed0, wy - ed1, wz - ed2  # η̇ ≈ ω (T ≈ I)
        if yaw_free:
            # roll/pitch channels in the failed-arm frame (eq. 27); yaw channel unused
            c, s_ = al.frame_cos_sin
            z10, z11 = c * z10 + s_ * z11, -s_ * z10 + c * z11
            zd0, zd1 = c * zd0 + s_ * zd1, -s_ * zd0 + c * zd1
            F0, F1 = c * F0 + s_ * F1, -s_ * F0 + c * F1
            edd0, edd1 = c * edd0 + s_ * edd1, -s_ * edd0 + c * edd1
        C, A, H, alpha = g.C, g.A, g.H, g.alpha
        bl = g.boundary
        # per channel: z₂, σ, the bracket of eq. 24 (dm) and the commanded acceleration
        z2 = zd0 + C[0] * z10
        s0 = A[0] * z10 + z2
        dm0 = A[0] * (z2 - C[0] * z10) + F0 - edd0 + C[0] * zd0
        z2 = zd1 + C[1] * z11
        s1 = A[1] * z11 + z2
        dm1 = A[1] * (z2 - C[1] * z11) + F1 - edd1 + C[1] * zd1
        z2 = zd2 + C[2] * z12
        s2 = A[2] * z12 + z2
        dm2 = A[2] * (z2 - C[2] * z12) + F2 - edd2 + C[2] * zd2
        # sat(σ/boundary) against chattering; boundary = 0 is the paper's sgn
        if bl > 0:
            sw0 = min(max(s0 / bl, -1.0), 1.0)
            sw1 = min(max(s1 / bl, -1.0), 1.0)
            sw2 = min(max(s2 / bl, -1.0), 1.0)
        else:
            sw0, sw1, sw2 = float(np.sign(s0)), float(np.sign(s1)), float(np.sign(s2))
        a0 = -dm0 - H[0] * (s0 + alpha[0] * sw0)
        a1 = -dm1 - H[1] * (s1 + alpha[1] * sw1)
        a2 = -dm2 - H[2] * (s2 + alpha[2] * sw2)
        if yaw_free:
            c, s_ = al.frame_cos_sin
            a0, a1, a2 = c * a0 - s_ * a1, s_ * a0 + c * a1, 0.0
            h_alpha = self._h_alpha2
            demand_norm = math.hypot(dm0, dm1)
        else:
            h_alpha = self._h_alpha3
            demand_norm = math.sqrt(dm0 ** 2 + dm1 ** 2 + dm2 ** 2)
        tx = J00 * a0 + J01 * a1 + J02 * a2
        ty = J10 * a0 + J11 * a1 + J12 * a2
        # yaw free: given up; optionally its rate damped in the allocator's null space (ours)
        tz = (-J22 * g.yaw_rate_damping * wz if yaw_free
              else J20 * a0 + J21 * a1 + J22 * a2)

        u = al.allocate((UF, tx, ty, tz))
        if self._has_lateral:
            # the in-plane force of the *trim* allocation (weight only): the steady part left
            # by uneven thrusts after a gain fault. Not the commanded u: its attitude-control
            # part, fed back through φd, θd and their derivative, closes a fast loop that
            # oscillated at 4 Hz with the scaled weighting and a 40 % loss (docs/seed001.md)
            self._f_lat_b = (self._B_lat @ (al._ug * al.trim_allocation(UF))).tolist()
        margin = self._check_eq24(t, h_alpha, demand_norm, UF) if g.reconfigure else 0.0
        tel = self.telemetry
        tel[0], tel[1], tel[2] = s0, s1, s2
        tel[3], tel[4], tel[5] = z10, z11, z12
        tel[6], tel[7] = UF, al.xi_hat
        tel[8] = margin if math.isfinite(margin) else -1e9
        tel[9] = al.mode_index
        return u
