"""NFTSMC: non-singular fast terminal sliding mode with extended state observers.

Seed 000's comparison controller "NFTSMC", its ref. [15]: Zhao, Xiao, Jiang et al., *Fast
nonsingular terminal sliding mode trajectory tracking control of a quadrotor UAV based on
extended state observers*, Control and Decision 37(9), 2022. That paper is not available to us
(no copy in the project, no search access when this was written), so this module implements the
standard published forms it builds on, and says so:

* NFTSM surface (Yang & Yang, Int. J. Robust Nonlinear Control 21(16), 2011; Feng, Yu & Man,
  Automatica 38(12), 2002), per channel with ``e = x − x_d``::

      s = e + |e|^{γ1} sgn(e)/α + |ė|^{γ2} sgn(ė)/β,   1 < γ2 < 2,  γ1 > γ2,

  with the fast reaching law ``−k s − (η + k2 |s|^r) w(s)`` (w = sgn or sat(s/δ)); the law and
  its singularity guard are :class:`controllers.smc.NonsingularTerminalChannel`.
* Linear ESO (Han's ESO in Gao's linear, bandwidth-parametrised form, "Scaling and bandwidth-
  parameterization based controller tuning", ACC 2003) per channel, for ``ẍ = f0 + b0 u + w``
  with w the lumped disturbance (faults, mismatch, disturbances)::

      ε = z1 − y;  ż1 = z2 − β1 ε;  ż2 = z3 − β2 ε + f0 + b0 u;  ż3 = −β3 ε,
      β1 = 3 ω0,  β2 = 3 ω0²,  β3 = ω0³,

  integrated with forward Euler at ``ctx.dt`` after the control of the step is computed (so
  the control uses the estimate z3 made from data up to the previous step). The law then uses
  ``f = f0 + z3``: the switching gain η only has to cover the estimation error.

Choices (ours): position ``f0 + b0 u`` is the acceleration the commanded thrust gives at the
*measured* attitude, ``(U_F/m) R(φ, θ, ψ) e_z − g e_z`` minus the nominal drag, so the ESO does
not mistake the attitude loop's lag for a disturbance; attitude ``b0 u = τ/I`` with the clipped
torque, ``f0`` the gyroscopic and drag terms of seed 000 eq. 2. ``ctx.knowledge`` is ignored:
this controller has no fault knowledge, it estimates.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from controllers.smc import (
    CascadeBase,
    NonsingularTerminalChannel,
    check_positive,
    check_range,
    switching_function,
    triple,
    wrap,
)
from uav_mj.config import rng
from uav_mj.control.controller import ControllerContext
from uav_mj.errors import ConfigError
from uav_mj.types import Diagnosis, Measurement, ReferenceSample

Gain = float | tuple[float, float, float]


@dataclass(frozen=True)
class NFTSMCGains:
    """Gains of :class:`NFTSMC` (ours; tuned on the analytic models of the unit tests).

    ``*_pos``: one float for x, y, z or three; ``*_att``: one float or three (roll, pitch, yaw).
    s has the units of e (m, rad).
    """

    # --- position
    #: m^(γ1−1), weight 1/α of |e|^γ1
    alpha_pos: Gain = field(default=2.0, metadata=rng(gt=0))
    #: m^(γ2−1)/s^γ2, weight 1/β of |ė|^γ2
    beta_pos: Gain = field(default=1.5, metadata=rng(gt=0))
    #: γ1 > γ2
    gamma1_pos: float = field(default=2.0, metadata=rng(gt=1))
    #: 1 < γ2 < 2
    gamma2_pos: float = field(default=1.5, metadata=rng(gt=1, lt=2))
    #: 1/s², linear reaching gain
    k_pos: Gain = field(default=2.0, metadata=rng(gt=0))
    #: m^(1−r)/s², power reaching gain
    k2_pos: Gain = field(default=1.0, metadata=rng(gt=0))
    r_pos: float = field(default=0.5, metadata=rng(gt=0, lt=1))
    #: m/s², switching gain covering the ESO error
    eta_pos: Gain = field(default=0.2, metadata=rng(ge=0))
    #: m, boundary layer of sat(s/δ)
    delta_pos: Gain = field(default=0.05, metadata=rng(gt=0))
    #: rad/s, ESO bandwidth ω0
    omega_pos: Gain = field(default=10.0, metadata=rng(gt=0))
    # --- attitude
    #: rad^(γ1−1)
    alpha_att: Gain = field(default=2.0, metadata=rng(gt=0))
    #: rad^(γ2−1)/s^γ2
    beta_att: Gain = field(default=10.0, metadata=rng(gt=0))
    gamma1_att: float = field(default=2.0, metadata=rng(gt=1))
    gamma2_att: float = field(default=1.5, metadata=rng(gt=1, lt=2))
    #: 1/s²
    k_att: Gain = field(default=40.0, metadata=rng(gt=0))
    #: rad^(1−r)/s²
    k2_att: Gain = field(default=10.0, metadata=rng(gt=0))
    r_att: float = field(default=0.5, metadata=rng(gt=0, lt=1))
    #: rad/s²
    eta_att: Gain = field(default=1.0, metadata=rng(ge=0))
    #: rad
    delta_att: Gain = field(default=0.02, metadata=rng(gt=0))
    #: rad/s
    omega_att: Gain = field(default=25.0, metadata=rng(gt=0))
    # --- common
    #: "sat" or "sgn" ("theta" also accepted, width = delta)
    switching: Literal["sat", "sgn", "theta"] = "sat"
    #: rad
    max_tilt: float = field(default=math.radians(35.0), metadata=rng(gt=0, lt=math.pi / 2))
    #: "zero", "rate" or "filtered" (README)
    attitude_derivative: Literal["zero", "rate", "filtered"] = "zero"
    #: s
    deriv_tau: float = field(default=0.02, metadata=rng(gt=0))


class LinearESO:
    """Third-order linear extended state observer of one channel (module docstring).

    ``z1, z2, z3``: estimates of x, ẋ and the lumped disturbance w (units of ẍ).
    ``angle``: wrap the innovation to (−π, π] (yaw).
    """

    __slots__ = ("angle", "b1", "b2", "b3", "dt", "started", "z1", "z2", "z3")

    def __init__(self, omega0: float, dt: float, angle: bool = False):
        self.b1, self.b2, self.b3 = 3.0 * omega0, 3.0 * omega0**2, omega0**3
        self.dt = dt
        self.angle = angle
        self.z1 = self.z2 = self.z3 = 0.0
        self.started = False

    def reset(self) -> None:
        self.z1 = self.z2 = self.z3 = 0.0
        self.started = False

    def start(self, y: float, dy: float) -> None:
        """Initialise on the first sample: z1 = y, z2 = ẏ, z3 = 0."""
        self.z1, self.z2, self.z3 = y, dy, 0.0
        self.started = True

    def update(self, y: float, fb: float) -> None:
        """One Euler step with measurement y and model acceleration ``fb = f0 + b0 u``."""
        eps = self.z1 - y
        if self.angle:
            eps = wrap(eps)
        dt = self.dt
        z1 = self.z1 + dt * (self.z2 - self.b1 * eps)
        self.z2 += dt * (self.z3 - self.b2 * eps + fb)
        self.z3 -= dt * self.b3 * eps
        self.z1 = wrap(z1) if self.angle else z1


class NFTSMC(CascadeBase):
    """NFTSM + linear ESO cascade; ``compute`` returns ``[Fz, τx, τy, τz]`` (N, N·m, body).

    Knowledge: none (``ctx.knowledge``, ``ctx.bounds`` and ``diag`` are ignored). Telemetry:
    the six surfaces and the six ESO disturbance estimates z3 (m/s², rad/s²).
    """

    name = "nftsmc"
    output = "wrench"
    #: compiled twin for the fast flight path (uav_mj/fastpath.py), tested equal to compute
    kernel = "controllers.compiled.nftsmc"
    Gains = NFTSMCGains

    def __init__(self, ctx: ControllerContext, gains: NFTSMCGains | None = None):
        g = NFTSMCGains() if gains is None else gains
        self.ctx = ctx
        self.gains = g
        self._init_cascade(
            ctx.params, ctx.dt, g.max_tilt, g.attitude_derivative, g.deriv_tau,
            ("s_x", "s_y", "s_z", "s_roll", "s_pitch", "s_yaw",
             "w_x", "w_y", "w_z", "w_roll", "w_pitch", "w_yaw"),
        )
        switching_function(g.switching, 1.0)
        self.channels = self._group(g, "pos") + self._group(g, "att")
        om = triple(g.omega_pos, "omega_pos") + triple(g.omega_att, "omega_att")
        check_positive("omega_pos", g.omega_pos)
        check_positive("omega_att", g.omega_att)
        self.eso = tuple(LinearESO(om[i], ctx.dt, angle=(i == 5)) for i in range(6))
        P = ctx.params
        self.kl = tuple(float(v) for v in P.drag_linear)
        self.kq = tuple(float(v) for v in P.drag_quadratic)
        self.kw = tuple(float(v) for v in P.drag_angular)

    @staticmethod
    def _group(g: NFTSMCGains, grp: str) -> tuple[NonsingularTerminalChannel, ...]:
        get = lambda n: getattr(g, f"{n}_{grp}")  # noqa: E731
        g1, g2 = float(get("gamma1")), float(get("gamma2"))
        if not (1.0 < g2 < 2.0 and g1 > g2):
            raise ConfigError(
                f"need 1 < gamma2 < 2 and gamma1 > gamma2, got gamma1={g1!r}, gamma2={g2!r}",
                key=f"gamma1_{grp}, gamma2_{grp}",
            )
        for n in ("alpha", "beta", "k", "k2"):
            check_positive(f"{n}_{grp}", get(n))
        check_positive(f"eta_{grp}", get("eta"), allow_zero=True)
        check_range(f"r_{grp}", get("r"), 0.0, 1.0)
        if g.switching != "sgn":
            check_positive(f"delta_{grp}", get("delta"))
        al, be, k, k2, eta, de = (
            triple(get(n), f"{n}_{grp}") for n in ("alpha", "beta", "k", "k2", "eta", "delta")
        )
        return tuple(
            NonsingularTerminalChannel(alpha=al[i], beta=be[i], gamma1=g1, gamma2=g2, k=k[i],
                                       eta=eta[i], k_pow=k2[i], r=float(get("r")),
                                       switching=g.switching, width=de[i])
            for i in range(3)
        )

    def reset(self) -> None:
        self._reset_cascade()
        for c in self.channels:
            c.s = 0.0
        for o in self.eso:
            o.reset()

    def compute(
        self, t: float, meas: Measurement, ref: ReferenceSample, diag: Diagnosis | None = None
    ) -> np.ndarray:
        """One control step: NFTSM laws with ``f = f0 + z3``, then the ESO updates."""
        x, y, z, vx, vy, vz, phi, th, psi, dphi, dth, dpsi, _, _, _ = self.state(meas)
        ex, ey, ez, ephi, eth, epsi = self.eso
        if not ex.started:
            for o, yy, dy in zip(self.eso, (x, y, z, phi, th, psi),
                                 (vx, vy, vz, dphi, dth, dpsi), strict=True):
                o.start(yy, dy)
        xd, yd, zd = ref.pos_w.tolist()
        vxd, vyd, vzd = ref.vel_w.tolist()
        axd, ayd, azd = ref.acc_w.tolist()
        cx, cy, cz, cphi, cth, cpsi = self.channels
        m, kl, kq = self.mass, self.kl, self.kq
        # nominal drift of each position channel (drag per world axis, gravity on z)
        f0x = -(kl[0] + kq[0] * abs(vx)) * vx / m
        f0y = -(kl[1] + kq[1] * abs(vy)) * vy / m
        f0z = -(kl[2] + kq[2] * abs(vz)) * vz / m - self.g
        ax = cx.law(x - xd, vx - vxd, axd, f0x + ex.z3, 1.0)
        ay = cy.law(y - yd, vy - vyd, ayd, f0y + ey.z3, 1.0)
        az = cz.law(z - zd, vz - vzd, azd, f0z + ez.z3, 1.0)
        psi_d = float(ref.yaw)
        T, phi_d, th_d, _, _, _ = self.attitude_command(ax, ay, az, psi_d)
        dphi_d, dth_d, dpsi_d, ddphi_d, ddth_d, ddpsi_d = self.attitude_reference(phi_d, th_d, ref)
        kw = self.kw
        Ixx, Iyy, Izz = self.Ixx, self.Iyy, self.Izz
        f0phi = self.a1 * dth * dpsi - kw[0] / Ixx * dphi
        f0th = self.a2 * dphi * dpsi - kw[1] / Iyy * dth
        f0psi = self.a3 * dphi * dth - kw[2] / Izz * dpsi
        tx = cphi.law(phi - phi_d, dphi - dphi_d, ddphi_d, f0phi + ephi.z3, 1.0 / Ixx)
        ty = cth.law(th - th_d, dth - dth_d, ddth_d, f0th + eth.z3, 1.0 / Iyy)
        tz = cpsi.law(wrap(psi - psi_d), dpsi - dpsi_d, ddpsi_d, f0psi + epsi.z3, 1.0 / Izz)
        out = self.clip_wrench(T, tx, ty, tz)
        # ESO step with what was actually commanded (after the limits)
        T, tx, ty, tz = out.tolist()
        sf, cf = math.sin(phi), math.cos(phi)
        st, ct = math.sin(th), math.cos(th)
        ss, cs = math.sin(psi), math.cos(psi)
        a = T / m
        ex.update(x, a * (cf * st * cs + sf * ss) + f0x)
        ey.update(y, a * (cf * st * ss - sf * cs) + f0y)
        ez.update(z, a * cf * ct + f0z)
        ephi.update(phi, f0phi + tx / Ixx)
        eth.update(th, f0th + ty / Iyy)
        epsi.update(psi, f0psi + tz / Izz)
        tel = self.telemetry
        tel[0], tel[1], tel[2] = cx.s, cy.s, cz.s
        tel[3], tel[4], tel[5] = cphi.s, cth.s, cpsi.s
        tel[6], tel[7], tel[8] = ex.z3, ey.z3, ez.z3
        tel[9], tel[10], tel[11] = ephi.z3, eth.z3, epsi.z3
        rpy = self.desired_rpy
        rpy[0], rpy[1], rpy[2] = phi_d, th_d, psi_d
        return out
