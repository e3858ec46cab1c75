"""Compiled kernel of :class:`controllers.nftsmc.NFTSMC` (NFTSM cascade + linear ESOs).

``step`` is ``NFTSMC.compute`` expression for expression: start of the six ESOs on the first
sample, the nominal drift of each channel, the position NFTSM laws with ``f = f0 + z3``, eq. 28,
the desired-attitude derivatives, the attitude laws with ``b = 1/I``, the clip, then the ESO
Euler steps with the *clipped* wrench (``LinearESO.update``, yaw innovation and estimate
wrapped). The NFTSM surface and law are :func:`controllers.compiled._smc.nt_surface` /
:func:`~controllers.compiled._smc.nt_law`. Written in the Python operation order, the kernel
equals the Python controller bit for bit (``tests/test_compiled_nftsmc_rbf.py``). ``t``,
``aux`` and the diagnosis are not read: NFTSMC has no fault knowledge, whatever
``ctx.knowledge`` says.

``P`` (float64, ``P_N``)::

    0 .. K_CH-1          cascade constants of controllers.compiled._smc (K_MASS … K_FD)
    K_CH .. +6·NT_N      six NFTSM channel blocks x, y, z, φ, θ, ψ (_smc's NT_* layout)
    N_KL, N_KQ, N_KW     drag_linear, drag_quadratic, drag_angular (3 each)
    N_ESO + i·E_N        ESO i (x, y, z, φ, θ, ψ): E_B1, E_B2, E_B3 (β1 = 3ω0, β2 = 3ω0²,
                         β3 = ω0³, as the object computed them), E_DT (its dt), E_ANGLE (1.0:
                         innovation and z1 wrapped; the yaw ESO)

``S`` (float64, ``S_N`` = 36)::

    0 .. 11              the four desired-attitude filters of _smc (prev, y, started each)
    S_ESO + i·Z_N        ESO i: Z_1, Z_2, Z_3 (z1, z2, z3), Z_STARTED (0.0 / 1.0)

``out``: ``O_CMD..O_CMD+3`` the clipped wrench ``[Fz, τx, τy, τz]``, ``O_RPY`` desired_rpy,
``O_TEL..O_TEL+11`` telemetry ``s_x … s_yaw, w_x … w_yaw`` (the surfaces, then z3 after this
step's ESO update); the other entries are left untouched.

:func:`pack` reads the controller's *current* state (after ``reset()``: a fresh one);
:func:`unpack` writes a kernel state back (ESOs, filters, and from ``out`` the surfaces,
``desired_rpy`` and ``telemetry``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from controllers.compiled._smc import (
    CASCADE_S_N,
    K_A1,
    K_A2,
    K_A3,
    K_G,
    K_IXX,
    K_IYY,
    K_IZZ,
    K_MASS,
    K_NT_PHI,
    K_NT_PSI,
    K_NT_TH,
    K_NT_X,
    K_NT_Y,
    K_NT_Z,
    NT_CASCADE_N,
    attitude_command,
    attitude_reference,
    clip_wrench,
    nt_law,
    pack_filters,
    pack_nt_cascade,
    put,
    sensed_state,
    unpack_filters,
    wrap,
    write_surfaces,
)
from controllers.nftsmc import NFTSMC, LinearESO
from uav_mj.control.layout import O_CMD, O_RPY, O_TEL, R_ACC, R_POS, R_VEL, R_YAW
from uav_mj.errors import ConfigError

#: The class whose law this kernel is; the compiled path refuses to fly it for any other
#: class (uav_mj.control.kernel.kernel_module), e.g. a copy of that class's file.
MIRRORS = "controllers.nftsmc:NFTSMC"

__all__ = ["P_N", "S_N", "pack", "step", "unpack"]

# --- P: after the NFTSM cascade block
N_KL = NT_CASCADE_N
N_KQ = N_KL + 3
N_KW = N_KQ + 3
N_ESO = N_KW + 3
E_B1 = 0
E_B2 = 1
E_B3 = 2
E_DT = 3
E_ANGLE = 4
E_N = 5
P_N = N_ESO + 6 * E_N

# --- S: after the filter block
S_ESO = CASCADE_S_N
Z_1 = 0
Z_2 = 1
Z_3 = 2
Z_STARTED = 3
Z_N = 4
S_N = S_ESO + 6 * Z_N

_TEL = 12
_ESO_NAMES = ("omega_pos x", "omega_pos y", "omega_pos z", "omega_att roll", "omega_att pitch",
              "omega_att yaw")


def pack(ctrl: NFTSMC) -> tuple[np.ndarray, np.ndarray]:
    """``(P, S0)`` from a constructed NFTSMC; ``S0`` is its current state (the reset state right
    after ``ctrl.reset()``: zeros, ESOs not started). Raises :class:`ConfigError` on anything
    the kernel cannot reproduce."""
    if not isinstance(ctrl, NFTSMC):
        raise ConfigError(f"expected an NFTSMC, got {type(ctrl).__name__}", key="controller")
    if len(ctrl.telemetry_names) != _TEL:
        raise ConfigError(f"unexpected telemetry {ctrl.telemetry_names!r}", key="telemetry")
    P = np.zeros(P_N)
    pack_nt_cascade(ctrl, P)
    for name, o, vals in (("drag_linear", N_KL, ctrl.kl), ("drag_quadratic", N_KQ, ctrl.kq),
                          ("drag_angular", N_KW, ctrl.kw)):
        if len(vals) != 3:
            raise ConfigError(f"expected 3 values, got {vals!r}", key=name)
        for j in range(3):
            put(P, o + j, vals[j], name)
    eso = ctrl.eso
    if len(eso) != 6 or not all(type(o) is LinearESO for o in eso):
        raise ConfigError(f"expected 6 LinearESO, got {eso!r}", key="eso")
    S = np.zeros(S_N)
    pack_filters(ctrl, S)
    for i, o in enumerate(eso):
        p, s = N_ESO + i * E_N, S_ESO + i * Z_N
        for j, name in ((E_B1, "b1"), (E_B2, "b2"), (E_B3, "b3"), (E_DT, "dt")):
            put(P, p + j, getattr(o, name), f"{_ESO_NAMES[i]}: {name}")
        P[p + E_ANGLE] = 1.0 if o.angle else 0.0
        for j, name in ((Z_1, "z1"), (Z_2, "z2"), (Z_3, "z3")):
            S[s + j] = getattr(o, name)
        S[s + Z_STARTED] = 1.0 if o.started else 0.0
    return P, S


def unpack(ctrl: NFTSMC, S: np.ndarray, out: np.ndarray | None = None) -> None:
    """Write a kernel state back into the Python controller (the inverse of :func:`pack`);
    ``out``: also the last step's surfaces (``channel.s``), ``desired_rpy`` and ``telemetry``.
    ``channel.dterm`` is not restored: ``compute`` recomputes it before any use."""
    unpack_filters(ctrl, S)
    for i, o in enumerate(ctrl.eso):
        s = S_ESO + i * Z_N
        o.z1 = float(S[s + Z_1])
        o.z2 = float(S[s + Z_2])
        o.z3 = float(S[s + Z_3])
        o.started = bool(S[s + Z_STARTED] != 0.0)
    if out is not None:
        for i, c in enumerate(ctrl.channels):
            c.s = float(out[O_TEL + i])
        ctrl.desired_rpy[:] = out[O_RPY:O_RPY + 3]
        ctrl.telemetry[:] = out[O_TEL:O_TEL + _TEL]


@njit(cache=True)
def _eso_update(P: np.ndarray, S: np.ndarray, i: int, y: float, fb: float) -> float:
    """``LinearESO.update`` of ESO ``i``; returns the new z3 (the telemetry)."""
    p = N_ESO + i * E_N
    s = S_ESO + i * Z_N
    z1 = S[s + Z_1]
    z2 = S[s + Z_2]
    z3 = S[s + Z_3]
    angle = P[p + E_ANGLE] != 0.0
    eps = z1 - y
    if angle:
        eps = wrap(eps)
    dt = P[p + E_DT]
    z1n = z1 + dt * (z2 - P[p + E_B1] * eps)
    S[s + Z_2] = z2 + dt * (z3 - P[p + E_B2] * eps + fb)
    z3n = z3 - dt * P[p + E_B3] * eps
    S[s + Z_3] = z3n
    S[s + Z_1] = wrap(z1n) if angle else z1n
    return z3n


@njit(cache=True)
def _eso_start(S: np.ndarray, i: int, y: float, dy: float) -> None:
    s = S_ESO + i * Z_N
    S[s + Z_1] = y
    S[s + Z_2] = dy
    S[s + Z_3] = 0.0
    S[s + Z_STARTED] = 1.0


@njit(cache=True)
def step(P: np.ndarray, S: np.ndarray, meas: np.ndarray, ref: np.ndarray, aux: np.ndarray,
         out: np.ndarray) -> None:
    """One ``NFTSMC.compute``; ``S`` updated in place, results in ``out``."""
    x, y, z, vx, vy, vz, phi, th, psi, dphi, dth, dpsi, _, _, _ = sensed_state(meas)
    # Python tests the x ESO only (all six start together)
    if S[S_ESO + Z_STARTED] == 0.0:
        _eso_start(S, 0, x, vx)
        _eso_start(S, 1, y, vy)
        _eso_start(S, 2, z, vz)
        _eso_start(S, 3, phi, dphi)
        _eso_start(S, 4, th, dth)
        _eso_start(S, 5, psi, dpsi)
    xd, yd, zd = ref[R_POS], ref[R_POS + 1], ref[R_POS + 2]
    vxd, vyd, vzd = ref[R_VEL], ref[R_VEL + 1], ref[R_VEL + 2]
    axd, ayd, azd = ref[R_ACC], ref[R_ACC + 1], ref[R_ACC + 2]
    m = P[K_MASS]
    f0x = -(P[N_KL] + P[N_KQ] * abs(vx)) * vx / m
    f0y = -(P[N_KL + 1] + P[N_KQ + 1] * abs(vy)) * vy / m
    f0z = -(P[N_KL + 2] + P[N_KQ + 2] * abs(vz)) * vz / m - P[K_G]
    ax, sx = nt_law(P, K_NT_X, x - xd, vx - vxd, axd, f0x + S[S_ESO + Z_3], 1.0, 0.0, 0.0, 0.0)
    ay, sy = nt_law(P, K_NT_Y, y - yd, vy - vyd, ayd, f0y + S[S_ESO + Z_N + Z_3], 1.0, 0.0,
                    0.0, 0.0)
    az, sz = nt_law(P, K_NT_Z, z - zd, vz - vzd, azd, f0z + S[S_ESO + 2 * Z_N + Z_3], 1.0,
                    0.0, 0.0, 0.0)
    psi_d = ref[R_YAW]
    T, phi_d, th_d, _, _, _ = attitude_command(P, ax, ay, az, psi_d)
    dphi_d, dth_d, dpsi_d, ddphi_d, ddth_d, ddpsi_d = attitude_reference(P, S, phi_d, th_d, ref)
    Ixx, Iyy, Izz = P[K_IXX], P[K_IYY], P[K_IZZ]
    f0phi = P[K_A1] * dth * dpsi - P[N_KW] / Ixx * dphi
    f0th = P[K_A2] * dphi * dpsi - P[N_KW + 1] / Iyy * dth
    f0psi = P[K_A3] * dphi * dth - P[N_KW + 2] / Izz * dpsi
    tx, sphi = nt_law(P, K_NT_PHI, phi - phi_d, dphi - dphi_d, ddphi_d,
                      f0phi + S[S_ESO + 3 * Z_N + Z_3], 1.0 / Ixx, 0.0, 0.0, 0.0)
    ty, sth = nt_law(P, K_NT_TH, th - th_d, dth - dth_d, ddth_d,
                     f0th + S[S_ESO + 4 * Z_N + Z_3], 1.0 / Iyy, 0.0, 0.0, 0.0)
    tz, spsi = nt_law(P, K_NT_PSI, wrap(psi - psi_d), dpsi - dpsi_d, ddpsi_d,
                      f0psi + S[S_ESO + 5 * Z_N + Z_3], 1.0 / Izz, 0.0, 0.0, 0.0)
    clip_wrench(P, T, tx, ty, tz, out)
    # ESO step with what was actually commanded (after the limits)
    T = out[O_CMD]
    tx = out[O_CMD + 1]
    ty = out[O_CMD + 2]
    tz = out[O_CMD + 3]
    sf = math.sin(phi)
    cf = math.cos(phi)
    st = math.sin(th)
    ct = math.cos(th)
    ss = math.sin(psi)
    cs = math.cos(psi)
    a = T / m
    out[O_TEL + 6] = _eso_update(P, S, 0, x, a * (cf * st * cs + sf * ss) + f0x)
    out[O_TEL + 7] = _eso_update(P, S, 1, y, a * (cf * st * ss - sf * cs) + f0y)
    out[O_TEL + 8] = _eso_update(P, S, 2, z, a * cf * ct + f0z)
    out[O_TEL + 9] = _eso_update(P, S, 3, phi, f0phi + tx / Ixx)
    out[O_TEL + 10] = _eso_update(P, S, 4, th, f0th + ty / Iyy)
    out[O_TEL + 11] = _eso_update(P, S, 5, psi, f0psi + tz / Izz)
    write_surfaces(out, sx, sy, sz, sphi, sth, spsi, phi_d, th_d, psi_d)
