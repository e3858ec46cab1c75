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

The law is written once, in :func:`step` (a :class:`~uav_mj.control.KernelController`): the
Python and the compiled callback both run it. The weights W and the hidden layers h of the six
networks are kernel state. ``‖ξ − c‖²`` is written ``d * d``; the law was once a Python copy
whose traces this changes only in the last bit (libm's ``pow(x, 2.0)`` is not always ``x·x``).
The sum below keeps one detail of that copy:

* ``Σ w_j h_j`` is summed left to right from ``0.0``, as Python 3.11's ``sum()`` did (Python
  ≥ 3.12 sums floats with compensation).

``P`` (float64, ``p_size(n)``, n = ``n_centres``)::

    0 .. CASCADE_N-1     cascade block of controllers.smc (constants, 6 channel blocks)
    B_KL, B_KQ, B_KW     drag_linear, drag_quadratic, drag_angular (3 each)
    B_DT                 control period dt (the Euler step of the weights)
    B_N                  n, centres per network
    B_NET + i·(NET_HDR + n)   network i (x, y, z, φ, θ, ψ): NET_INV_E (1/e_scale),
                         NET_INV_V (1/v_scale), NET_INV2B2 (1/(2 b_w²)), NET_GAMMA (γ),
                         NET_LEAK (σ), then NET_C: the n centres

``S`` (float64, ``s_size(n)``)::

    0 .. 11              the four desired-attitude filters of controllers.smc
    S_NET + i·2n         network i: W (n weights), then h (n, the hidden layer of the last
                         output)

``out``: ``O_CMD..O_CMD+3`` the clipped wrench ``[Fz, τx, τy, τz]``, ``O_RPY`` desired_rpy,
``O_TEL..O_TEL+11`` telemetry ``s_x … s_yaw, fhat_x … fhat_yaw``. ``t``, ``aux`` and the
diagnosis are not read. :func:`unpack` writes the weights and hidden layers into ``nets[i]``
(``w``, ``h``) and the surfaces into ``channels[i].s``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numba import njit

from controllers.smc import (
    CASCADE_N,
    CASCADE_S_N,
    K_A1,
    K_A2,
    K_A3,
    K_CPHI,
    K_CPSI,
    K_CTH,
    K_CX,
    K_CY,
    K_CZ,
    K_G,
    K_IXX,
    K_IYY,
    K_IZZ,
    K_MASS,
    CascadeBase,
    SlidingChannel,
    attitude_command,
    attitude_reference,
    channel_law,
    check_positive,
    clip_wrench,
    put,
    sensed_state,
    triple,
    unpack_surfaces,
    wrap,
    write_surfaces,
)
from uav_mj.config import rng
from uav_mj.control.controller import ControllerContext
from uav_mj.control.layout import O_CMD, O_TEL, R_ACC, R_POS, R_VEL, R_YAW
from uav_mj.errors import ConfigError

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
    """The constants and (after a flight, by ``unpack``) the weights of one channel's Gaussian
    RBF network ``f̂ = Wᵀh(ξ)`` (the output is :func:`_output`, the adaptive law
    :func:`_adapt`).

    ``c``: the n centres ``l_j`` (on the diagonal ``(l_j, l_j)``), ``inv2b2`` = 1/(2 b_w²),
    ``inv_e``, ``inv_v``: the input normalisations, ``gamma``: γ, ``leak``: σ; ``w``: the
    weights, ``h``: the hidden layer of the last output.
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


class RBFSMC(CascadeBase):
    """Adaptive RBF sliding-mode cascade; ``compute`` returns ``[Fz, τx, τy, τz]``.

    Knowledge: none (``ctx.knowledge``, ``ctx.bounds`` and ``diag`` are ignored). Telemetry:
    the six surfaces and the six network outputs f̂ (m/s², rad/s²).
    """

    name = "rbf_smc"
    output = "wrench"
    kernel = __name__  # this module's pack/step/unpack are the law
    Gains = RBFSMCGains
    telemetry_names = ("s_x", "s_y", "s_z", "s_roll", "s_pitch", "s_yaw",
                       "fhat_x", "fhat_y", "fhat_z", "fhat_roll", "fhat_pitch", "fhat_yaw")

    def __init__(self, ctx: ControllerContext, gains: RBFSMCGains | None = None):
        g = RBFSMCGains() if gains is None else gains
        self._init_cascade(ctx, g, ctx.dt, g.max_tilt, g.attitude_derivative, g.deriv_tau)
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
                # linear surface s = ė + c e (β = 0), sat(s/φ) reaching
                chans.append(SlidingChannel(alpha=c[i], k=k[i], eta=eta[i], switching="sat",
                                            width=phi[i], key=f"phi_{grp}"))
                nets.append(RBFNet(int(g.n_centres), g.width, float(get("e_scale")),
                                   float(get("v_scale")), gam[i], sig[i]))
        self.channels = tuple(chans)
        self.nets = tuple(nets)
        P = ctx.params
        self.kl = tuple(float(v) for v in P.drag_linear)
        self.kq = tuple(float(v) for v in P.drag_quadratic)
        self.kw = tuple(float(v) for v in P.drag_angular)
        self._bind()  # pack now: what the kernel cannot run is refused at construction


# --- P: after the cascade block
B_KL = CASCADE_N
B_KQ = B_KL + 3
B_KW = B_KQ + 3
B_DT = B_KW + 3
B_N = B_DT + 1
B_NET = B_N + 1
# network block header, then the n centres
NET_INV_E = 0
NET_INV_V = 1
NET_INV2B2 = 2
NET_GAMMA = 3
NET_LEAK = 4
NET_C = 5
NET_HDR = 5

# --- S: after the filter block, per network W (n) then h (n)
S_NET = CASCADE_S_N

_NET_NAMES = ("x", "y", "z", "roll", "pitch", "yaw")


def p_size(n: int) -> int:
    """Length of ``P`` for ``n`` centres per network."""
    return B_NET + 6 * (NET_HDR + n)


def s_size(n: int) -> int:
    """Length of ``S`` for ``n`` centres per network."""
    return S_NET + 12 * n


def pack(ctrl: RBFSMC) -> tuple[np.ndarray, np.ndarray]:
    """``(P, S0)`` from a constructed RBFSMC (module docstring); ``S0``: filters not started,
    zero weights and hidden layers. Raises :class:`ConfigError` on a value the kernel cannot
    run (not finite)."""
    nets = ctrl.nets
    if len(nets) != 6:
        raise ConfigError(f"expected 6 networks, got {nets!r}", key="nets")
    n = len(nets[0].c)
    for i, net in enumerate(nets):
        if not (n >= 1 and len(net.c) == len(net.w) == len(net.h) == n):
            raise ConfigError(f"network {_NET_NAMES[i]}: c, w, h must all have n = {n} entries",
                              key="n_centres")
    P = np.zeros(p_size(n))
    ctrl.pack_cascade(P)
    for name, o, vals in (("drag_linear", B_KL, ctrl.kl), ("drag_quadratic", B_KQ, ctrl.kq),
                          ("drag_angular", B_KW, ctrl.kw)):
        if len(vals) != 3:
            raise ConfigError(f"expected 3 values, got {vals!r}", key=name)
        for j in range(3):
            put(P, o + j, vals[j], name)
    put(P, B_DT, ctrl.dt, "dt")
    P[B_N] = n
    for i, net in enumerate(nets):
        p = B_NET + i * (NET_HDR + n)
        key = f"network {_NET_NAMES[i]}"
        for j, name in ((NET_INV_E, "inv_e"), (NET_INV_V, "inv_v"), (NET_INV2B2, "inv2b2"),
                        (NET_GAMMA, "gamma"), (NET_LEAK, "leak")):
            put(P, p + j, getattr(net, name), f"{key}: {name}")
        for j in range(n):
            put(P, p + NET_C + j, net.c[j], f"{key}: c")
    return P, np.zeros(s_size(n))


def unpack(ctrl: RBFSMC, S: np.ndarray, out: np.ndarray) -> None:
    """The weights and hidden layers into ``ctrl.nets``, the last step's surfaces, desired
    attitude and telemetry into the object."""
    for i, net in enumerate(ctrl.nets):
        n = len(net.w)
        s = S_NET + 2 * i * n
        net.w = [float(v) for v in S[s:s + n]]
        net.h = [float(v) for v in S[s + n:s + 2 * n]]
    unpack_surfaces(ctrl, out)


@njit(cache=True)
def _output(P: np.ndarray, S: np.ndarray, i: int, e: float, de: float) -> float:
    """Network ``i`` at ξ = (e/e_scale, ė/v_scale): stores the hidden layer
    ``h_j = exp(−‖ξ − c_j‖² / (2 b_w²))`` in ``S`` and returns ``f̂ = Wᵀh``."""
    n = int(P[B_N])
    p = B_NET + i * (NET_HDR + n)
    s = S_NET + 2 * i * n
    xe = e * P[p + NET_INV_E]
    xv = de * P[p + NET_INV_V]
    k = P[p + NET_INV2B2]
    acc = 0.0  # left to right from 0.0 (module docstring)
    for j in range(n):
        c = P[p + NET_C + j]
        de_ = xe - c
        dv = xv - c
        h = math.exp(-(de_ * de_ + dv * dv) * k)
        S[s + n + j] = h
        acc += S[s + j] * h
    return acc


@njit(cache=True)
def _adapt(P: np.ndarray, S: np.ndarray, i: int, sv: float) -> None:
    """``W += dt γ (s h − σ W)`` (forward Euler of Ẇ = γ (s h − σ W), σ-modification) with the
    hidden layer of the last :func:`_output`."""
    n = int(P[B_N])
    p = B_NET + i * (NET_HDR + n)
    s = S_NET + 2 * i * n
    g = P[p + NET_GAMMA] * P[B_DT]
    lk = P[p + NET_LEAK]
    for j in range(n):
        wj = S[s + j]
        S[s + j] = wj + g * (sv * S[s + n + j] - lk * wj)


@njit(cache=True)
def step(P: np.ndarray, S: np.ndarray, meas: np.ndarray, ref: np.ndarray, aux: np.ndarray,
         out: np.ndarray) -> None:
    """One control step: SMC with ``f = f_n + f̂``, then the weight updates."""
    x, y, z, vx, vy, vz, phi, th, psi, dphi, dth, dpsi, _, _, _ = sensed_state(meas)
    xd, yd, zd = ref[R_POS], ref[R_POS + 1], ref[R_POS + 2]
    vxd, vyd, vzd = ref[R_VEL], ref[R_VEL + 1], ref[R_VEL + 2]
    axd, ayd, azd = ref[R_ACC], ref[R_ACC + 1], ref[R_ACC + 2]
    m = P[K_MASS]
    e0 = x - xd
    e1 = y - yd
    e2 = z - zd
    de0 = vx - vxd
    de1 = vy - vyd
    de2 = vz - vzd
    fh0 = _output(P, S, 0, e0, de0)
    fh1 = _output(P, S, 1, e1, de1)
    fh2 = _output(P, S, 2, e2, de2)
    # f_n: the fault-free model (drag per world axis, gravity on z)
    fnx = -(P[B_KL] + P[B_KQ] * abs(vx)) * vx / m
    fny = -(P[B_KL + 1] + P[B_KQ + 1] * abs(vy)) * vy / m
    fnz = -(P[B_KL + 2] + P[B_KQ + 2] * abs(vz)) * vz / m - P[K_G]
    ax, sx = channel_law(P, K_CX, e0, de0, axd, fnx + fh0, 1.0, 0.0, 0.0, 0.0)
    ay, sy = channel_law(P, K_CY, e1, de1, ayd, fny + fh1, 1.0, 0.0, 0.0, 0.0)
    az, sz = channel_law(P, K_CZ, e2, de2, azd, fnz + fh2, 1.0, 0.0, 0.0, 0.0)
    psi_d = ref[R_YAW]
    T, phi_d, th_d, ax_l, ay_l, az_l = attitude_command(P, ax, ay, az, psi_d)
    dphi_d, dth_d, dpsi_d, ddphi_d, ddth_d, ddpsi_d = attitude_reference(P, S, phi_d, th_d, ref)
    Ixx, Iyy, Izz = P[K_IXX], P[K_IYY], P[K_IZZ]
    ea0 = phi - phi_d
    ea1 = th - th_d
    ea2 = wrap(psi - psi_d)
    dea0 = dphi - dphi_d
    dea1 = dth - dth_d
    dea2 = dpsi - dpsi_d
    fh3 = _output(P, S, 3, ea0, dea0)
    fh4 = _output(P, S, 4, ea1, dea1)
    fh5 = _output(P, S, 5, ea2, dea2)
    # f_n: gyroscopic and drag terms
    fphi = P[K_A1] * dth * dpsi - P[B_KW] / Ixx * dphi
    fth = P[K_A2] * dphi * dpsi - P[B_KW + 1] / Iyy * dth
    fpsi = P[K_A3] * dphi * dth - P[B_KW + 2] / Izz * dpsi
    tx, sphi = channel_law(P, K_CPHI, ea0, dea0, ddphi_d, fphi + fh3, 1.0 / Ixx, 0.0, 0.0, 0.0)
    ty, sth = channel_law(P, K_CTH, ea1, dea1, ddth_d, fth + fh4, 1.0 / Iyy, 0.0, 0.0, 0.0)
    tz, spsi = channel_law(P, K_CPSI, ea2, dea2, ddpsi_d, fpsi + fh5, 1.0 / Izz, 0.0, 0.0, 0.0)
    clip_wrench(P, T, tx, ty, tz, out)
    # adaptation (forward Euler), frozen on a channel whose output was limited (tilt, thrust or
    # torque): the network would learn the saturation
    thrust_free = out[O_CMD] == T and az_l == az
    tilt_free = ax_l == ax and ay_l == ay
    if tilt_free:
        _adapt(P, S, 0, sx)
        _adapt(P, S, 1, sy)
    if thrust_free:
        _adapt(P, S, 2, sz)
    if out[O_CMD + 1] == tx:
        _adapt(P, S, 3, sphi)
    if out[O_CMD + 2] == ty:
        _adapt(P, S, 4, sth)
    if out[O_CMD + 3] == tz:
        _adapt(P, S, 5, spsi)
    write_surfaces(out, sx, sy, sz, sphi, sth, spsi, phi_d, th_d, psi_d)
    out[O_TEL + 6] = fh0
    out[O_TEL + 7] = fh1
    out[O_TEL + 8] = fh2
    out[O_TEL + 9] = fh3
    out[O_TEL + 10] = fh4
    out[O_TEL + 11] = fh5
