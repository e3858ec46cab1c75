"""Compiled kernel of :class:`controllers.rbf_smc.RBFSMC` (adaptive RBF-network SMC cascade).

``step`` is ``RBFSMC.compute`` expression for expression: the three position networks
(``RBFNet.output``: hidden layer stored, ``f̂ = Wᵀh``), the position laws (linear surface,
``SlidingChannel`` with β = 0, ``f = f_n + f̂``), eq. 28, the desired-attitude derivatives, the
attitude networks and laws, the clip, then the weight updates (``RBFNet.adapt``), frozen on a
channel whose output was limited. The weights W and the hidden layers h of the six networks are
kernel state. ``t``, ``aux`` and the diagnosis are not read: RBF-SMC has no fault knowledge,
whatever ``ctx.knowledge`` says. Two details keep it bit for bit with Python 3.11
(``tests/test_compiled_nftsmc_rbf.py``):

* ``(ξ − c)**2`` in Python is libm's ``pow(|ξ − c|, 2.0)``, which is *not* always ``x·x``
  (glibc's pow differs in the last bit for ≈ 0.1 % of arguments), while numba turns a literal
  ``** 2`` into a multiplication. The exponent is therefore read from ``P[B_TWO]`` = 2.0 at run
  time, so numba calls the same libm ``pow``.
* ``sum(w_j h_j)`` is Python's left-to-right float sum starting from ``0.0`` (Python ≥ 3.12 sums
  floats with compensation: expect last-bit differences there).

``P`` (float64, ``p_size(n)``, n = ``n_centres``)::

    0 .. CASCADE_N-1     cascade block of controllers.compiled._smc (constants, 6 channels)
    B_KL, B_KQ, B_KW     drag_linear, drag_quadratic, drag_angular (3 each)
    B_DT                 control period dt (the Euler step of the weights)
    B_TWO                2.0, the exponent of (ξ − c)**2 (see above)
    B_N                  n, centres per network
    B_NET + i·(NET_HDR + n)   network i (x, y, z, φ, θ, ψ): NET_INV_E (1/e_scale),
                         NET_INV_V (1/v_scale), NET_INV2B2 (1/(2 b_w²)), NET_GAMMA (γ),
                         NET_LEAK (σ), then NET_C: the n centres

``S`` (float64, ``s_size(n)``)::

    0 .. 11              the four desired-attitude filters of _smc (prev, y, started each)
    S_NET + i·2n         network i: W (n weights), then h (n, the hidden layer of the last
                         output)

``out``: ``O_CMD..O_CMD+3`` the clipped wrench ``[Fz, τx, τy, τz]``, ``O_RPY`` desired_rpy,
``O_TEL..O_TEL+11`` telemetry ``s_x … s_yaw, fhat_x … fhat_yaw``; the other entries are left
untouched.

:func:`pack` reads the controller's *current* state (after ``reset()``: a fresh one);
:func:`unpack` writes a kernel state back (weights, hidden layers, filters, and from ``out`` the
surfaces, ``desired_rpy`` and ``telemetry``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from controllers.compiled._smc import (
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
    attitude_command,
    attitude_reference,
    channel_law,
    clip_wrench,
    pack_cascade,
    pack_filters,
    put,
    sensed_state,
    unpack_filters,
    wrap,
    write_surfaces,
)
from controllers.rbf_smc import RBFSMC, RBFNet
from uav_mj.control.layout import O_CMD, O_RPY, O_TEL, R_ACC, R_POS, R_VEL, R_YAW
from uav_mj.errors import ConfigError

#: The class whose law this kernel is; the compiled path refuses to fly it for any other
#: class (uav_mj.control.kernel.kernel_module), e.g. a copy of that class's file.
MIRRORS = "controllers.rbf_smc:RBFSMC"

__all__ = ["p_size", "pack", "s_size", "step", "unpack"]

# --- P: after the cascade block
B_KL = CASCADE_N
B_KQ = B_KL + 3
B_KW = B_KQ + 3
B_DT = B_KW + 3
B_TWO = B_DT + 1
B_N = B_TWO + 1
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

_TEL = 12
_NET_NAMES = ("x", "y", "z", "roll", "pitch", "yaw")


def p_size(n: int) -> int:
    """Length of ``P`` for ``n`` centres per network."""
    return B_NET + 6 * (NET_HDR + n)


def s_size(n: int) -> int:
    """Length of ``S`` for ``n`` centres per network."""
    return S_NET + 12 * n


def pack(ctrl: RBFSMC) -> tuple[np.ndarray, np.ndarray]:
    """``(P, S0)`` from a constructed RBFSMC; ``S0`` is its current state (the reset state
    right after ``ctrl.reset()``: zero weights and hidden layers). Raises :class:`ConfigError` on
    anything the kernel cannot reproduce."""
    if not isinstance(ctrl, RBFSMC):
        raise ConfigError(f"expected an RBFSMC, got {type(ctrl).__name__}", key="controller")
    if len(ctrl.telemetry_names) != _TEL:
        raise ConfigError(f"unexpected telemetry {ctrl.telemetry_names!r}", key="telemetry")
    nets = ctrl.nets
    if len(nets) != 6 or not all(type(net) is RBFNet for net in nets):
        raise ConfigError(f"expected 6 RBFNet, got {nets!r}", key="nets")
    n = len(nets[0].c)
    for i, net in enumerate(nets):
        if not (n >= 1 and len(net.c) == len(net.w) == len(net.h) == n):
            raise ConfigError(f"network {_NET_NAMES[i]}: c, w, h must all have n = {n} entries",
                              key="n_centres")
    P = np.zeros(p_size(n))
    pack_cascade(ctrl, P)
    for name, o, vals in (("drag_linear", B_KL, ctrl.kl), ("drag_quadratic", B_KQ, ctrl.kq),
                          ("drag_angular", B_KW, ctrl.kw)):
        if len(vals) != 3:
            raise ConfigError(f"expected 3 values, got {vals!r}", key=name)
        for j in range(3):
            put(P, o + j, vals[j], name)
    put(P, B_DT, ctrl.dt, "dt")
    P[B_TWO] = 2.0
    P[B_N] = n
    S = np.zeros(s_size(n))
    pack_filters(ctrl, S)
    for i, net in enumerate(nets):
        p, s = B_NET + i * (NET_HDR + n), S_NET + 2 * i * n
        key = f"network {_NET_NAMES[i]}"
        for j, name in ((NET_INV_E, "inv_e"), (NET_INV_V, "inv_v"), (NET_INV2B2, "inv2b2"),
                        (NET_GAMMA, "gamma"), (NET_LEAK, "leak")):
            put(P, p + j, getattr(net, name), f"{key}: {name}")
        for j in range(n):
            put(P, p + NET_C + j, net.c[j], f"{key}: c")
            S[s + j] = net.w[j]
            S[s + n + j] = net.h[j]
    return P, S


def unpack(ctrl: RBFSMC, S: np.ndarray, out: np.ndarray | None = None) -> None:
    """Write a kernel state back into the Python controller (the inverse of :func:`pack`);
    ``out``: also the last step's surfaces (``channel.s``), ``desired_rpy`` and ``telemetry``.
    ``channel.dterm`` is not restored: ``compute`` recomputes it before any use."""
    unpack_filters(ctrl, S)
    for i, net in enumerate(ctrl.nets):
        n = len(net.w)
        s = S_NET + 2 * i * n
        net.w = [float(v) for v in S[s:s + n]]
        net.h = [float(v) for v in S[s + n:s + 2 * n]]
    if out is not None:
        for i, c in enumerate(ctrl.channels):
            c.s = float(out[O_TEL + i])
        ctrl.desired_rpy[:] = out[O_RPY:O_RPY + 3]
        ctrl.telemetry[:] = out[O_TEL:O_TEL + _TEL]


@njit(cache=True)
def _output(P: np.ndarray, S: np.ndarray, i: int, e: float, de: float) -> float:
    """``RBFNet.output`` of network ``i``: stores h in ``S``, returns ``f̂ = Wᵀh``."""
    n = int(P[B_N])
    p = B_NET + i * (NET_HDR + n)
    s = S_NET + 2 * i * n
    two = P[B_TWO]
    xe = e * P[p + NET_INV_E]
    xv = de * P[p + NET_INV_V]
    k = P[p + NET_INV2B2]
    acc = 0.0  # Python's sum() starts from the int 0: 0 + x is 0.0 + x
    for j in range(n):
        c = P[p + NET_C + j]
        h = math.exp(-((xe - c) ** two + (xv - c) ** two) * k)
        S[s + n + j] = h
        acc += S[s + j] * h
    return acc


@njit(cache=True)
def _adapt(P: np.ndarray, S: np.ndarray, i: int, sv: float) -> None:
    """``RBFNet.adapt``: ``W += dt γ (s h − σ W)`` with the stored hidden layer."""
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
    """One ``RBFSMC.compute``; ``S`` updated in place, results in ``out``."""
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
    fphi = P[K_A1] * dth * dpsi - P[B_KW] / Ixx * dphi
    fth = P[K_A2] * dphi * dpsi - P[B_KW + 1] / Iyy * dth
    fpsi = P[K_A3] * dphi * dth - P[B_KW + 2] / Izz * dpsi
    tx, sphi = channel_law(P, K_CPHI, ea0, dea0, ddphi_d, fphi + fh3, 1.0 / Ixx, 0.0, 0.0, 0.0)
    ty, sth = channel_law(P, K_CTH, ea1, dea1, ddth_d, fth + fh4, 1.0 / Iyy, 0.0, 0.0, 0.0)
    tz, spsi = channel_law(P, K_CPSI, ea2, dea2, ddpsi_d, fpsi + fh5, 1.0 / Izz, 0.0, 0.0, 0.0)
    clip_wrench(P, T, tx, ty, tz, out)
    # adaptation (forward Euler), frozen on a channel whose output was limited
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
