"""RBF-SMC: sliding-mode control with an adaptive RBF network for the lumped fault term.

Seed 000's comparison controller "RBF-SMC", its ref. [7]: Shi, Cheng, Yin et al., *Actuator
fault tolerant controlling using adaptive radical basis function neural network SMC for
quadrotor UAV*, CCDC 2019. That paper is not available to us, so this module implements the
standard adaptive-RBF sliding-mode form (Liu Jinkun, *Radial Basis Function (RBF) Neural
Network Control for Mechanical Systems*, Springer/Tsinghua 2013, ch. "Adaptive RBF control
based on the sliding mode"), per channel ``ẍ = f_n + b u + Δ`` with ``e = x − x_d``::

    s = ė + c e
    h_j = exp(−‖ξ − c_j‖² / (2 b_w²)),  ξ = (e/e_scale, ė/v_scale),  j = 1..N
    f̂ = Wᵀ h                                                  (estimate of Δ)
    u = (1/b) [ẍ_d − f_n − f̂ − c ė − η sat(s/φ) − k s]
    Ẇ = γ (s h − σ W)                                          (σ-modification)

so that ``ṡ = (Δ − f̂) − η sat(s/φ) − k s``; with ``V = s²/2 + W̃ᵀW̃/(2γ)`` the pure law
``Ẇ = γ s h`` cancels the cross term. The surface and the law are
:class:`controllers.smc.SlidingChannel` with β = 0 and ``f = f_n + f̂``.

Choices (ours):

* **σ-modification leakage** ``−γ σ W`` (Ioannou & Kokotović): without it the weights drift
  under noise and the approximation error (no persistent excitation); it bounds W at the cost
  of a small bias.
* **Normalised inputs**: ξ = (e/e_scale, ė/v_scale) so one width b_w serves both coordinates;
  the N centres lie on the diagonal ``c_j = (l_j, l_j)``, ``l_j`` evenly spaced in [−1, 1]
  (the 2 × N layout of Liu's examples, N = 5 by default).
* Weights integrated with forward Euler at ``ctx.dt`` after the control of the step; **no
  update while the channel's output is clipped** (the network would learn the saturation).
* ``ctx.knowledge`` is ignored: the network learns the fault; f_n is the fault-free model
  (gravity, drag, gyroscopic terms).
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
class RBFSMCGains:
    """Gains of :class:`RBFSMC` (ours, tuned on the analytic models of the unit tests).

    ``*_pos``: one float for x, y, z or three; ``*_att``: one float or three (roll, pitch, yaw).
    """

    # --- position (s in m/s)
    #: 1/s, surface slope c
    c_pos: Gain = field(default=1.5, metadata=rng(gt=0))
    #: 1/s, linear reaching gain k
    k_pos: Gain = field(default=2.0, metadata=rng(gt=0))
    #: m/s², switching gain η
    eta_pos: Gain = field(default=0.3, metadata=rng(ge=0))
    #: m/s, boundary layer φ of sat(s/φ)
    phi_pos: Gain = field(default=0.2, metadata=rng(gt=0))
    #: 1/s², adaptation rate γ (W in m/s², s in m/s)
    gamma_pos: Gain = field(default=5.0, metadata=rng(gt=0))
    #: s, σ-modification leakage: W decays at the rate γσ (1/s) when s = 0
    sigma_pos: Gain = field(default=0.01, metadata=rng(ge=0))
    #: m, input normalisation of e
    e_scale_pos: float = field(default=1.0, metadata=rng(gt=0))
    #: m/s, input normalisation of ė
    v_scale_pos: float = field(default=1.0, metadata=rng(gt=0))
    # --- attitude (s in rad/s)
    #: 1/s
    c_att: Gain = field(default=10.0, metadata=rng(gt=0))
    #: 1/s
    k_att: Gain = field(default=15.0, metadata=rng(gt=0))
    #: rad/s²
    eta_att: Gain = field(default=1.0, metadata=rng(ge=0))
    #: rad/s
    phi_att: Gain = field(default=0.5, metadata=rng(gt=0))
    #: 1/s² (W in rad/s², s in rad/s)
    gamma_att: Gain = field(default=50.0, metadata=rng(gt=0))
    #: s
    sigma_att: Gain = field(default=0.01, metadata=rng(ge=0))
    #: rad
    e_scale_att: float = field(default=0.5, metadata=rng(gt=0))
    #: rad/s
    v_scale_att: float = field(default=2.0, metadata=rng(gt=0))
    # --- network
    #: Gaussian centres per channel
    n_centres: int = field(default=5, metadata=rng(ge=1))
    #: Gaussian width b_w, normalised units
    width: float = field(default=0.5, metadata=rng(gt=0))
    # --- common
    #: rad
    max_tilt: float = field(default=math.radians(35.0), metadata=rng(gt=0, lt=math.pi / 2))
    #: "zero", "rate" or "filtered" (README)
    attitude_derivative: Literal["zero", "rate", "filtered"] = "zero"
    #: s
    deriv_tau: float = field(default=0.02, metadata=rng(gt=0))


class RBFNet:
    """Gaussian RBF network of one channel: ``f̂ = Wᵀh(ξ)`` and its adaptive law.

    Plain lists of floats (N ≈ 5): a numpy call per channel would cost more than the maths.
    """

    __slots__ = ("c", "gamma", "h", "inv2b2", "inv_e", "inv_v", "leak", "w")

    def __init__(self, n: int, width: float, e_scale: float, v_scale: float, gamma: float,
                 sigma: float):
        self.c = [-1.0 + 2.0 * j / (n - 1) for j in range(n)] if n > 1 else [0.0]
        self.inv2b2 = 1.0 / (2.0 * width * width)
        self.inv_e = 1.0 / e_scale
        self.inv_v = 1.0 / v_scale
        self.gamma = gamma
        self.leak = sigma
        self.w = [0.0] * n
        self.h = [0.0] * n

    def reset(self) -> None:
        n = len(self.w)
        self.w = [0.0] * n
        self.h = [0.0] * n

    def output(self, e: float, de: float) -> float:
        """Hidden layer at ξ = (e/e_scale, ė/v_scale) (stored) and ``f̂ = Wᵀh``."""
        xe = e * self.inv_e
        xv = de * self.inv_v
        k = self.inv2b2
        h = [math.exp(-((xe - c) ** 2 + (xv - c) ** 2) * k) for c in self.c]
        self.h = h
        return sum(wj * hj for wj, hj in zip(self.w, h, strict=True))

    def adapt(self, s: float, dt: float) -> None:
        """``W += dt γ (s h − σ W)`` with the hidden layer of the last :meth:`output`."""
        g, lk = self.gamma * dt, self.leak
        self.w = [wj + g * (s * hj - lk * wj) for wj, hj in zip(self.w, self.h, strict=True)]


class RBFSMC(CascadeBase):
    """Adaptive RBF sliding-mode cascade; ``compute`` returns ``[Fz, τx, τy, τz]``.

    Knowledge: none (``ctx.knowledge``, ``ctx.bounds`` and ``diag`` are ignored). Telemetry:
    the six surfaces and the six network outputs f̂ (m/s², rad/s²).
    """

    name = "rbf_smc"
    output = "wrench"
    #: compiled twin for the fast flight path (uav_mj/fastpath.py), tested equal to compute
    kernel = "controllers.compiled.rbf_smc"
    Gains = RBFSMCGains

    def __init__(self, ctx: ControllerContext, gains: RBFSMCGains | None = None):
        g = RBFSMCGains() if gains is None else gains
        self.ctx = ctx
        self.gains = g
        self._init_cascade(
            ctx.params, ctx.dt, g.max_tilt, g.attitude_derivative, g.deriv_tau,
            ("s_x", "s_y", "s_z", "s_roll", "s_pitch", "s_yaw",
             "fhat_x", "fhat_y", "fhat_z", "fhat_roll", "fhat_pitch", "fhat_yaw"),
        )
        if int(g.n_centres) != g.n_centres or g.n_centres < 1:
            raise ConfigError(f"must be an integer ≥ 1, got {g.n_centres!r}", key="n_centres")
        check_positive("width", g.width)
        chans, nets = [], []
        for grp in ("pos", "att"):
            get = lambda n, grp=grp: getattr(g, f"{n}_{grp}")  # noqa: E731
            for n in ("c", "k", "phi", "gamma", "e_scale", "v_scale"):
                check_positive(f"{n}_{grp}", get(n))
            for n in ("eta", "sigma"):
                check_positive(f"{n}_{grp}", get(n), allow_zero=True)
            c, k, eta, phi, gam, sig = (
                triple(get(n), f"{n}_{grp}") for n in ("c", "k", "eta", "phi", "gamma", "sigma")
            )
            for i in range(3):
                switching_function("sat", phi[i], key=f"phi_{grp}")
                chans.append(SlidingChannel(alpha=c[i], k=k[i], eta=eta[i], switching="sat",
                                            width=phi[i]))
                nets.append(RBFNet(int(g.n_centres), g.width, float(get("e_scale")),
                                   float(get("v_scale")), gam[i], sig[i]))
        self.channels = tuple(chans)
        self.nets = tuple(nets)
        P = ctx.params
        self.kl = tuple(float(v) for v in P.drag_linear)
        self.kq = tuple(float(v) for v in P.drag_quadratic)
        self.kw = tuple(float(v) for v in P.drag_angular)

    def reset(self) -> None:
        self._reset_cascade()
        for c in self.channels:
            c.s = 0.0
        for n in self.nets:
            n.reset()

    def compute(
        self, t: float, meas: Measurement, ref: ReferenceSample, diag: Diagnosis | None = None
    ) -> np.ndarray:
        """One control step: SMC with ``f = f_n + f̂``, then the weight updates."""
        x, y, z, vx, vy, vz, phi, th, psi, dphi, dth, dpsi, _, _, _ = self.state(meas)
        xd, yd, zd = ref.pos_w.tolist()
        vxd, vyd, vzd = ref.vel_w.tolist()
        axd, ayd, azd = ref.acc_w.tolist()
        cx, cy, cz, cphi, cth, cpsi = self.channels
        nx, ny, nz, nphi, nth, npsi = self.nets
        m, kl, kq = self.mass, self.kl, self.kq
        e = (x - xd, y - yd, z - zd)
        de = (vx - vxd, vy - vyd, vz - vzd)
        fh = [nx.output(e[0], de[0]), ny.output(e[1], de[1]), nz.output(e[2], de[2])]
        fnx = -(kl[0] + kq[0] * abs(vx)) * vx / m
        fny = -(kl[1] + kq[1] * abs(vy)) * vy / m
        fnz = -(kl[2] + kq[2] * abs(vz)) * vz / m - self.g
        ax = cx.law(e[0], de[0], axd, fnx + fh[0], 1.0)
        ay = cy.law(e[1], de[1], ayd, fny + fh[1], 1.0)
        az = cz.law(e[2], de[2], azd, fnz + fh[2], 1.0)
        psi_d = float(ref.yaw)
        T, phi_d, th_d, ax_l, ay_l, az_l = self.attitude_command(ax, ay, az, psi_d)
        dphi_d, dth_d, dpsi_d, ddphi_d, ddth_d, ddpsi_d = self.attitude_reference(phi_d, th_d, ref)
        kw = self.kw
        Ixx, Iyy, Izz = self.Ixx, self.Iyy, self.Izz
        ea = (phi - phi_d, th - th_d, wrap(psi - psi_d))
        dea = (dphi - dphi_d, dth - dth_d, dpsi - dpsi_d)
        fh += [nphi.output(ea[0], dea[0]), nth.output(ea[1], dea[1]), npsi.output(ea[2], dea[2])]
        fphi = self.a1 * dth * dpsi - kw[0] / Ixx * dphi
        fth = self.a2 * dphi * dpsi - kw[1] / Iyy * dth
        fpsi = self.a3 * dphi * dth - kw[2] / Izz * dpsi
        tx = cphi.law(ea[0], dea[0], ddphi_d, fphi + fh[3], 1.0 / Ixx)
        ty = cth.law(ea[1], dea[1], ddth_d, fth + fh[4], 1.0 / Iyy)
        tz = cpsi.law(ea[2], dea[2], ddpsi_d, fpsi + fh[5], 1.0 / Izz)
        out = self.clip_wrench(T, tx, ty, tz)
        # adaptation (forward Euler), frozen on a channel whose output was limited
        dt = self.dt
        To, txo, tyo, tzo = out.tolist()
        thrust_free = To == T and az_l == az
        tilt_free = ax_l == ax and ay_l == ay
        if tilt_free:
            nx.adapt(cx.s, dt)
            ny.adapt(cy.s, dt)
        if thrust_free:
            nz.adapt(cz.s, dt)
        if txo == tx:
            nphi.adapt(cphi.s, dt)
        if tyo == ty:
            nth.adapt(cth.s, dt)
        if tzo == tz:
            npsi.adapt(cpsi.s, dt)
        tel = self.telemetry
        tel[0], tel[1], tel[2] = cx.s, cy.s, cz.s
        tel[3], tel[4], tel[5] = cphi.s, cth.s, cpsi.s
        tel[6:12] = fh
        rpy = self.desired_rpy
        rpy[0], rpy[1], rpy[2] = phi_d, th_d, psi_d
        return out
