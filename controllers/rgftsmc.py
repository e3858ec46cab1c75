"""RGFTSMC: robust global fast terminal sliding-mode fault-tolerant control (seed 000 §3).

Zhang, Wu, Zheng, *Finite-time fault tolerant control of quadrotor UAV with actuator faults*,
Control Theory & Applications 40(7), 2023.

Fault model (eq. 1): ``U_j = u_j (1 − ρ_j) + α_j f_j`` on the four channels [thrust, τx, τy, τz].

* Attitude (eqs. 4–12, 20–28): ``s = ė + δ e + σ e^{n/m}``, reaching law ``ṡ = −k s − η sgn s``,
  ``u_θ = 1/(1 − ρ3) [(θ̈_d − f_θ − δ θ̇_e − σ (n/m) θ_e^{n/m−1} θ̇_e − D3 sgn s + ṡ1)/g_θ
  − α3 F3 sgn s]``, ``f_θ = (Iz − Ix)/Iy φ̇ψ̇ − K5 l/Iy θ̇``, ``g_θ = 1/Iy`` (J_r γ̇ = 0,
  SPEC §2.3); roll and yaw alike. This is :meth:`controllers.smc.SlidingChannel.law` with
  α = δ, β = σ, power n/m, k_pow = 0.
* Position (eqs. 31–39): seed 000 writes ``E = P_r − P``; we use ``e = P − P_r`` on every
  channel, for which the surface is ``s = −S`` and the same law results (see
  :mod:`controllers.smc`). Eq. 35 prints ``Ṡ = kS + η sgn S``; SPEC §4.2 reads it as the
  closed-loop ``Ṡ = −kS − η sgn S``, which is what eq. 36 achieves when the "+ṡ" it adds is
  ``+(kS + η sgn S)``: we implement that closed loop (reading eq. 35 as −kS − η sgn S *and*
  adding it with eq. 36's + sign would be unstable).
* Eq. 36 ``u1z = (z̈_d + … + K3/m ż + g − α1 f1 − d1 + ṡ_z)/(1 − ρ1)``, eq. 37 read as
  ``u1 = m u1z/(cos φ_d cos θ_d)`` (SPEC typo fix), eqs. 38–39 for φ_d, θ_d, with eq. 38's
  cos θ_d applied to both terms (the inversion of eq. 31 needs it; eq. 38 prints it on the
  first term only). These are exactly seed 002 eq. 28 (:func:`controllers.smc.thrust_and_attitude`),
  which we use. The fault division and the bias are applied to the total thrust:
  ``u1 = (m |a| − f1)/(1 − ρ1)``, identical to eq. 36–37 on z, and consistent with the fault
  acting on U1 for x and y too (the paper's eq. 32 leaves ρ1 out of x, y).
* Switching (eqs. 29–30): ``sgn`` → ``Θ(s) = s/(|s| + τ)`` (odd version, SPEC §4.2) or
  ``sat(s/Δ)``, in both loops (the paper replaces sgn by Θ in the position reaching law too).
* Singularity (ours): the σ (n/m) e^{n/m−1} ė term of eq. 12 is unbounded at e = 0 (the paper
  does not treat it). We reuse seed 002's non-singular switch (eqs. 26–27) with a small
  ``epsilon`` (1e-3), which changes the surface only for |e| < ε.
* Drag: f terms use ``ctx.params.drag_linear`` (+ ``drag_quadratic`` |v| v) per world axis
  for K1..K3 (exact for a level body; the physics applies it in body axes) and
  ``drag_angular`` as the paper's K4 l, K5 l, K6 (torque per unit rate, N·m·s/rad).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from controllers.smc import (
    CascadeBase,
    SlidingChannel,
    check_positive,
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
class RGFTSMCGains:
    """Gains of :class:`RGFTSMC`; defaults = seed 000 Table 2 (the row printed "n_i = 0.10" is
    the η_i, SPEC §4.2).

    Each ``*_pos`` gain is one float for x, y, z or three (x, y, z); each ``*_att`` gain one
    float or three (roll, pitch, yaw). The exponent pair is shared per group. Table 2's attitude
    gains assume large torques: on I = 1.25 kg·m² the 1 m step needs ≈ 100 N·m per axis; for the
    Pixhawk quad use e.g. delta_att = 8, sigma_att = 6, k_att = 15 (README).
    """

    # --- position channels x, y, z (s in m/s, u in m/s²)
    #: 1/s, δ_{x,y,z} (eq. 34)
    delta_pos: Gain = field(default=1.0, metadata=rng(gt=0))
    #: m^(1−n/m)/s, σ_{x,y,z}
    sigma_pos: Gain = field(default=1.0, metadata=rng(gt=0))
    #: exponent n/m, m > n positive odd (eq. 34)
    m_pos: int = field(default=15, metadata=rng(gt=0, odd=True))
    n_pos: int = field(default=13, metadata=rng(gt=0, odd=True))
    #: 1/s, k_{x,y,z} (eq. 35)
    k_pos: Gain = field(default=5.0, metadata=rng(gt=0))
    #: m/s², η_{x,y,z}
    eta_pos: Gain = field(default=0.10, metadata=rng(ge=0))
    #: m, non-singular region of σ (n/m) e^{n/m−1} (ours, seed 002 eq. 27)
    epsilon_pos: float = field(default=1e-3, metadata=rng(gt=0))
    # --- attitude channels φ, θ, ψ (s in rad/s, u in N·m)
    #: 1/s, δ_{φ,θ,ψ} (eq. 8)
    delta_att: Gain = field(default=15.0, metadata=rng(gt=0))
    #: rad^(1−n/m)/s, σ_{φ,θ,ψ}
    sigma_att: Gain = field(default=13.0, metadata=rng(gt=0))
    m_att: int = field(default=15, metadata=rng(gt=0, odd=True))
    n_att: int = field(default=13, metadata=rng(gt=0, odd=True))
    #: 1/s, k_{1,2,3} (eq. 11)
    k_att: Gain = field(default=60.0, metadata=rng(gt=0))
    #: rad/s², η_{1,2,3}
    eta_att: Gain = field(default=0.10, metadata=rng(ge=0))
    #: rad
    epsilon_att: float = field(default=1e-3, metadata=rng(gt=0))
    # --- switching
    #: "theta" (eq. 30, odd), "sat" (eq. 29) or "sgn" (eq. 11)
    switching: Literal["theta", "sat", "sgn"] = "theta"
    #: position loop; "" = same as ``switching`` (the paper's sat variant changes the attitude
    #: loop only: set switching = "sat", switching_pos = "theta" for that)
    switching_pos: Literal["", "theta", "sat", "sgn"] = ""
    #: Θ width τ (Table 2), in units of s
    tau: float = field(default=0.015, metadata=rng(gt=0))
    #: sat boundary layer Δ (seed 000 §4), in units of s
    Delta: float = field(default=0.2, metadata=rng(gt=0))
    # --- limits and references (ours)
    #: the ρ used in 1/(1 − ρ) is clipped to [0, rho_max]
    rho_max: float = field(default=0.9, metadata=rng(ge=0, lt=1))
    #: rad
    max_tilt: float = field(default=math.radians(35.0), metadata=rng(gt=0, lt=math.pi / 2))
    #: φ̇_d, θ̇_d, φ̈_d, θ̈_d: "zero", "rate" or "filtered" (README)
    attitude_derivative: Literal["zero", "rate", "filtered"] = "zero"
    #: s
    deriv_tau: float = field(default=0.02, metadata=rng(gt=0))


def reaching_time(
    s0: float, b: float, k: float, eta: float, switching: str = "theta", width: float = 0.015
) -> float:
    """Time for the reaching law ``ṡ = −k s − η w(s)`` (seed 000 eq. 11 with sgn replaced by w,
    eqs. 29–30) to bring |s| from |s0| down to ``b`` ≥ 0; 0 if |s0| ≤ b. Exact, closed form:

    * ``"sgn"``: ``(1/k) ln((k|s0| + η)/(k b + η))`` (b = 0: eq. 11's finite reaching time);
    * ``"theta"`` (Θ = s/(|s| + τ), width = τ): with ``c = kτ + η``,
      ``(τ/c) ln(|s0|/b) + η/(c k) · ln((k|s0| + c)/(k b + c))`` (partial fractions of
      ``(s + τ)/(s (k s + c))``); infinite for b = 0: Θ is linear near 0, so s only decays
      exponentially inside |s| ≲ τ — with Θ the surface is reached to a band, not exactly;
    * ``"sat"`` (width = Δ): ``(1/k) ln((k|s0| + η)/(k max(b, Δ) + η))`` outside the layer, then
      ``ln(min(|s0|, Δ)/b)/(k + η/Δ)`` inside it.

    Any extra dissipation (the D, F terms of eq. 12 against a smaller true disturbance) makes it
    an upper bound; k > 0, η ≥ 0.
    """
    a = abs(s0)
    if a <= b:
        return 0.0
    if switching == "sgn":
        return math.log((k * a + eta) / (k * b + eta)) / k
    if b <= 0.0:
        return math.inf
    if switching == "theta":
        c = k * width + eta
        return width / c * math.log(a / b) + eta / (c * k) * math.log((k * a + c) / (k * b + c))
    if switching == "sat":
        t = 0.0
        if a > width:
            s1 = max(b, width)
            t += math.log((k * a + eta) / (k * s1 + eta)) / k
            a = s1
        if a > b:
            t += math.log(a / b) / (k + eta / width)
        return t
    raise ConfigError(f"unknown switching function {switching!r}; expected theta, sat or sgn",
                      key="switching")


def _check_exponent(m: int, n: int, key: str) -> float:
    if int(m) != m or int(n) != n or not 0 < n < m:
        raise ConfigError(
            f"m, n must be integers with 0 < n < m (seed 000 eq. 8), got m={m!r}, n={n!r}",
            key=key,
        )
    return n / m


class RGFTSMC(CascadeBase):
    """Seed 000 RGFTSMC cascade; ``compute`` returns ``[Fz, τx, τy, τz]`` (N, N·m, body).

    What each ``ctx.knowledge`` mode reads (channel order [z/thrust, roll, pitch, yaw]):

    * ``"oracle"``: ``ctx.oracle(t) -> (gain (nu,), bias (nu,), dist (4,))`` every step.
      Channel bias ``f = B4 @ bias`` (N, N·m), channel disturbance ``d = dist`` (m/s², rad/s²).
      Wrench airframe (actuators = channels): ``ρ_j = 1 − gain_j``; thrust: ``f1`` and ``d1``
      compensated exactly as eq. 36 does; attitude: eq. 12's ``α_j F_j`` and ``D_j`` are
      ``max(|f_j(t)|, bounds.F_j)`` and ``max(|d_j(t)|, bounds.D_j)``. Rotor airframe: the
      simulation's fault-aware allocator realises the wrench with the true rotor gains and
      biases, so here ``ρ = 0``, ``f1 = 0`` and ``F = bounds.F``; ``d1`` exact, ``D`` as above.
    * ``"bounds"``: ``ρ = 0``; ``F = ctx.bounds.F``, ``D = ctx.bounds.D`` (Assumption 2); on
      thrust the robust term ``(D1 + F1/m) w(s_z)`` replaces eq. 36's exact ``−α1 f1 − d1``.
    * ``"estimated"``: as ``"bounds"``, and, when ``diag`` is given on the wrench airframe,
      ``ρ̂_j = 1 − diag.est_gain_j``. Rotor airframe: ρ = 0 (allocation handles ρ̂).
    * ``"none"``: ``ρ = 0``, ``F = D = 0``.

    ρ is clipped to ``[0, rho_max]`` before the 1/(1 − ρ) division.
    """

    name = "rgftsmc"
    output = "wrench"
    #: compiled twin for the fast flight path (uav_mj/fastpath.py), tested equal to compute
    kernel = "controllers.compiled.rgftsmc"
    Gains = RGFTSMCGains

    def __init__(self, ctx: ControllerContext, gains: RGFTSMCGains | None = None):
        g = RGFTSMCGains() if gains is None else gains
        self.ctx = ctx
        self.gains = g
        self._init_cascade(
            ctx.params, ctx.dt, g.max_tilt, g.attitude_derivative, g.deriv_tau,
            ("s_x", "s_y", "s_z", "s_roll", "s_pitch", "s_yaw",
             "rho_z", "rho_roll", "rho_pitch", "rho_yaw"),
        )
        if ctx.knowledge not in ("none", "oracle", "bounds", "estimated"):
            raise ConfigError(
                f"unknown knowledge {ctx.knowledge!r}; expected none, oracle, bounds or "
                "estimated",
                key="knowledge",
            )
        if ctx.knowledge == "oracle" and ctx.oracle is None:
            raise ConfigError("knowledge 'oracle' needs ctx.oracle", key="knowledge")
        if not 0.0 <= g.rho_max < 1.0:
            raise ConfigError(f"must lie in [0, 1), got {g.rho_max!r}", key="rho_max")
        sw_pos = g.switching_pos or g.switching
        widths = {"theta": g.tau, "sat": g.Delta, "sgn": 1.0}
        for key, sw in (("switching", g.switching), ("switching_pos", sw_pos)):
            switching_function(sw, widths.get(sw, 1.0), key=key)
        self.channels = self._group(g, "pos", sw_pos, widths[sw_pos]) + self._group(
            g, "att", g.switching, widths[g.switching]
        )
        P = ctx.params
        B4 = np.asarray(P.B4, dtype=float)
        self._B4 = B4
        self.channel_faults = P.kind == "wrench"
        diagonal = B4.shape == (4, 4) and np.allclose(B4, np.diag(np.diag(B4)))
        if self.channel_faults and not diagonal:
            raise ConfigError(
                f"a 'wrench' airframe must have one actuator per channel [thrust, τx, τy, τz] "
                f"(diagonal B4), got B4 = {B4.tolist()}",
                source=P.airframe,
            )
        self.kl = tuple(float(v) for v in P.drag_linear)
        self.kq = tuple(float(v) for v in P.drag_quadratic)
        self.kw = tuple(float(v) for v in P.drag_angular)
        if ctx.knowledge in ("bounds", "estimated", "oracle"):
            self.F0 = tuple(float(v) for v in ctx.bounds.F)
            self.D0 = tuple(float(v) for v in ctx.bounds.D)
        else:
            self.F0 = (0.0,) * 4
            self.D0 = (0.0,) * 4
        for name, v in (("bounds.F", self.F0), ("bounds.D", self.D0)):
            if min(v) < 0.0:
                raise ConfigError(f"must be ≥ 0, got {v!r}", key=name)

    @staticmethod
    def _group(g: RGFTSMCGains, grp: str, sw: str, width: float) -> tuple[SlidingChannel, ...]:
        get = lambda n: getattr(g, f"{n}_{grp}")  # noqa: E731
        a = _check_exponent(get("m"), get("n"), f"m_{grp}, n_{grp}")
        for n in ("delta", "sigma", "k", "epsilon"):
            check_positive(f"{n}_{grp}", get(n))
        check_positive(f"eta_{grp}", get("eta"), allow_zero=True)
        de, si, k, eta = (triple(get(n), f"{n}_{grp}") for n in ("delta", "sigma", "k", "eta"))
        return tuple(
            SlidingChannel(alpha=de[i], beta=si[i], power=a, eps=float(get("epsilon")), k=k[i],
                           eta=eta[i], switching=sw, width=width)
            for i in range(3)
        )

    def reset(self) -> None:
        self._reset_cascade()
        for c in self.channels:
            c.s = 0.0

    def _faults(self, t: float, diag: Diagnosis | None):
        """``(ρ (4), F (4), D (4), f1, d1)`` per the knowledge mode (class docstring)."""
        kn = self.ctx.knowledge
        rmax = self.gains.rho_max
        if kn == "oracle":
            gain, bias, dist = self.ctx.oracle(t)  # type: ignore[misc]
            fb = (self._B4 @ np.asarray(bias, dtype=float)).tolist()
            d = np.asarray(dist, dtype=float).tolist()
            D = tuple(max(abs(d[j]), self.D0[j]) for j in range(4))
            if self.channel_faults:
                rho = tuple(min(max(1.0 - float(v), 0.0), rmax) for v in gain)
                F = tuple(max(abs(fb[j]), self.F0[j]) for j in range(4))
                return rho, F, D, fb[0], d[0]
            # Rotor airframe: the simulation's fault-aware allocator solves B diag(1 − ρ) u =
            # w − B·bias with the true gains and biases, so the wrench this law returns is
            # delivered as is; compensating f1 here too would remove the thrust bias twice
            # (measured on S000-quad: a 0.17 m steady z error). The bounds stay as robustness.
            return (0.0,) * 4, self.F0, D, 0.0, d[0]
        if kn == "estimated" and diag is not None and self.channel_faults:
            rho = tuple(min(max(1.0 - float(v), 0.0), rmax) for v in diag.est_gain.tolist())
            return rho, self.F0, self.D0, 0.0, 0.0
        return (0.0,) * 4, self.F0, self.D0, 0.0, 0.0

    def compute(
        self, t: float, meas: Measurement, ref: ReferenceSample, diag: Diagnosis | None = None
    ) -> np.ndarray:
        """One control step (seed 000 eqs. 12, 27–28, 34–39)."""
        x, y, z, vx, vy, vz, phi, th, psi, dphi, dth, dpsi, _, _, _ = self.state(meas)
        xd, yd, zd = ref.pos_w.tolist()
        vxd, vyd, vzd = ref.vel_w.tolist()
        axd, ayd, azd = ref.acc_w.tolist()
        cx, cy, cz, cphi, cth, cpsi = self.channels
        rho, F, D, f1, d1 = self._faults(t, diag)
        m, kl, kq = self.mass, self.kl, self.kq
        # position, eqs. 32/36: f = −K/m v (− g + d1 on z); oracle: d1 and f1 exact (eq. 36),
        # bounds: robust (D1 + F1/m) w(s_z)
        fx = -(kl[0] + kq[0] * abs(vx)) * vx / m
        fy = -(kl[1] + kq[1] * abs(vy)) * vy / m
        fz = -(kl[2] + kq[2] * abs(vz)) * vz / m - self.g + d1
        ax = cx.law(x - xd, vx - vxd, axd, fx, 1.0)
        ay = cy.law(y - yd, vy - vyd, ayd, fy, 1.0)
        Dz = D[0] + F[0] / m if self.ctx.knowledge != "oracle" else 0.0
        az = cz.law(z - zd, vz - vzd, azd, fz, 1.0, Dz)
        psi_d = float(ref.yaw)
        T, phi_d, th_d, _, _, _ = self.attitude_command(ax, ay, az, psi_d)
        u1 = (T - f1) / (1.0 - rho[0])  # eqs. 36–37: divide by (1 − ρ1), remove the bias f1
        dphi_d, dth_d, dpsi_d, ddphi_d, ddth_d, ddpsi_d = self.attitude_reference(phi_d, th_d, ref)
        # attitude, eqs. 12, 27, 28
        kw = self.kw
        Ixx, Iyy, Izz = self.Ixx, self.Iyy, self.Izz
        f_phi = self.a1 * dth * dpsi - kw[0] / Ixx * dphi
        f_th = self.a2 * dphi * dpsi - kw[1] / Iyy * dth
        f_psi = self.a3 * dphi * dth - kw[2] / Izz * dpsi
        tx = cphi.law(phi - phi_d, dphi - dphi_d, ddphi_d, f_phi, 1.0 / Ixx, D[1], rho[1], F[1])
        ty = cth.law(th - th_d, dth - dth_d, ddth_d, f_th, 1.0 / Iyy, D[2], rho[2], F[2])
        tz = cpsi.law(wrap(psi - psi_d), dpsi - dpsi_d, ddpsi_d, f_psi, 1.0 / Izz, D[3], rho[3],
                      F[3])
        tel = self.telemetry
        tel[0], tel[1], tel[2] = cx.s, cy.s, cz.s
        tel[3], tel[4], tel[5] = cphi.s, cth.s, cpsi.s
        tel[6], tel[7], tel[8], tel[9] = rho
        rpy = self.desired_rpy
        rpy[0], rpy[1], rpy[2] = phi_d, th_d, psi_d
        return self.clip_wrench(u1, tx, ty, tz)
