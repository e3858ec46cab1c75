"""Compiled kernel of :class:`controllers.rgftsmc.RGFTSMC` (seed 000 robust global FTSMC).

``step`` is ``RGFTSMC.compute`` with ``RGFTSMC._faults`` inlined, expression for expression:
drag terms, the position channels, eq. 28, the (1 − ρ1) division and bias removal on the
thrust, the attitude channels with ρ, F, D, and the clip. Python's ``max``/``min`` are
:func:`~controllers.compiled._smc.pymax`/``pymin`` (same operand kept on ties and NaN).

Knowledge modes, from ``aux`` (channel order [z/thrust, roll, pitch, yaw]):

* ``"oracle"``: ``aux[A_OR_GAIN:+nu]``, ``aux[A_OR_BIAS:+nu]``, ``aux[A_OR_DIST:+4]`` are
  what ``ctx.oracle(t)`` returns at this step. Wrench airframe: ρ_j = clip(1 − gain_j),
  ``f = B4 @ bias`` (F_j = max(|f_j|, bounds.F_j), f1 = f_0), d1 = dist_0; rotor airframe:
  ρ = 0, F = bounds.F, f1 = 0, d1 = dist_0. D_j = max(|dist_j|, bounds.D_j) on both.
* ``"estimated"``: with ``aux[A_DIAG]`` ≠ 0 on the wrench airframe ρ_j = clip(1 −
  ``aux[A_EST_GAIN + j]``); otherwise as ``"bounds"``.
* ``"bounds"``: ρ = 0, F = bounds.F, D = bounds.D; ``"none"``: all zero.

The one deliberate difference: ``B4 @ bias`` is summed here left to right, where numpy hands it
to BLAS (its own order, fused multiply-adds). On a diagonal B4 (the only case where it is used:
the wrench airframe) every off-diagonal product is an exact zero, so the results are still
bit-identical; a B4 with round-off off-diagonals would differ in the last bit of f.

``P`` (float64, ``P_N``)::

    0 .. CASCADE_N-1     cascade block of controllers.compiled._smc (constants, 6 channels)
    G_KNOW               knowledge: 0 none, 1 oracle, 2 bounds, 3 estimated
    G_CHF                1.0 on a wrench airframe (channel faults: ρ, f act per channel)
    G_RHO_MAX            gains.rho_max
    G_NU                 actuator count nu (≤ NU_MAX)
    G_F0 .. +3           bounds.F (zeros for knowledge "none")
    G_D0 .. +3           bounds.D (zeros for knowledge "none")
    G_KL, G_KQ, G_KW     drag_linear, drag_quadratic, drag_angular (3 each)
    G_B4 .. +4·NU_MAX    B4, row-major with row stride NU_MAX (first nu columns used)

``S`` (float64, ``S_N`` = 12): the four desired-attitude filters of ``_smc``.

``out``: ``O_CMD..O_CMD+3`` the clipped wrench, ``O_RPY`` desired_rpy, ``O_TEL..O_TEL+9``
telemetry ``s_x … s_yaw, rho_z, rho_roll, rho_pitch, rho_yaw``; other entries untouched.
"""

from __future__ import annotations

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
    pymax,
    pymin,
    sensed_state,
    wrap,
    write_surfaces,
)
from controllers.rgftsmc import RGFTSMC
from uav_mj.control.layout import (
    A_DIAG,
    A_EST_GAIN,
    A_OR_BIAS,
    A_OR_DIST,
    A_OR_GAIN,
    NU_MAX,
    O_TEL,
    R_ACC,
    R_POS,
    R_VEL,
    R_YAW,
)
from uav_mj.errors import ConfigError

#: The class whose law this kernel is; the compiled path refuses to fly it for any other
#: class (uav_mj.control.kernel.kernel_module), e.g. a copy of that class's file.
MIRRORS = "controllers.rgftsmc:RGFTSMC"

__all__ = ["KNOWLEDGE_CODES", "P_N", "S_N", "pack", "step"]

KNOWLEDGE_CODES = {"none": 0.0, "oracle": 1.0, "bounds": 2.0, "estimated": 3.0}
KN_ORACLE = 1.0
KN_ESTIMATED = 3.0

G_KNOW = CASCADE_N
G_CHF = G_KNOW + 1
G_RHO_MAX = G_KNOW + 2
G_NU = G_KNOW + 3
G_F0 = G_KNOW + 4
G_D0 = G_F0 + 4
G_KL = G_D0 + 4
G_KQ = G_KL + 3
G_KW = G_KQ + 3
G_B4 = G_KW + 3
P_N = G_B4 + 4 * NU_MAX
S_N = CASCADE_S_N


def pack(ctrl: RGFTSMC) -> tuple[np.ndarray, np.ndarray]:
    """``(P, S0)`` from a constructed RGFTSMC; ``S0`` is its current filter state (the reset
    state right after ``ctrl.reset()``). Raises :class:`ConfigError` on anything the kernel
    cannot reproduce."""
    if not isinstance(ctrl, RGFTSMC):
        raise ConfigError(f"expected an RGFTSMC, got {type(ctrl).__name__}", key="controller")
    if len(ctrl.telemetry_names) != 10:
        raise ConfigError(f"unexpected telemetry {ctrl.telemetry_names!r}", key="telemetry")
    P = np.zeros(P_N)
    pack_cascade(ctrl, P)
    code = KNOWLEDGE_CODES.get(ctrl.ctx.knowledge)
    if code is None:
        raise ConfigError(f"unknown knowledge {ctrl.ctx.knowledge!r}", key="knowledge")
    put(P, G_KNOW, code, "knowledge")
    B4 = np.asarray(ctrl._B4, dtype=float)
    nu = B4.shape[1] if B4.ndim == 2 else 0
    if B4.shape != (4, nu) or not 1 <= nu <= NU_MAX:
        raise ConfigError(f"B4 must be (4, nu) with nu ≤ {NU_MAX}, got {B4.shape}", key="B4")
    if ctrl.channel_faults and nu != 4:
        # _faults indexes ρ per channel from the nu actuators: one actuator per channel
        raise ConfigError(f"a wrench airframe needs nu = 4, got {nu}", key="B4")
    put(P, G_CHF, 1.0 if ctrl.channel_faults else 0.0, "channel_faults")
    rho_max = ctrl.gains.rho_max
    if not 0.0 <= rho_max < 1.0:
        raise ConfigError(f"must lie in [0, 1), got {rho_max!r}", key="rho_max")
    put(P, G_RHO_MAX, rho_max, "rho_max")
    put(P, G_NU, nu, "nu")
    for name, o, vals, n in (("bounds.F", G_F0, ctrl.F0, 4), ("bounds.D", G_D0, ctrl.D0, 4),
                             ("drag_linear", G_KL, ctrl.kl, 3),
                             ("drag_quadratic", G_KQ, ctrl.kq, 3),
                             ("drag_angular", G_KW, ctrl.kw, 3)):
        if len(vals) != n:
            raise ConfigError(f"expected {n} values, got {vals!r}", key=name)
        for j in range(n):
            put(P, o + j, vals[j], name)
    for j in range(4):
        for i in range(nu):
            put(P, G_B4 + j * NU_MAX + i, B4[j, i], "B4")
    S = np.zeros(S_N)
    pack_filters(ctrl, S)
    return P, S


@njit(cache=True)
def _rho(gain: float, rmax: float) -> float:
    return pymin(pymax(1.0 - gain, 0.0), rmax)


@njit(cache=True)
def _faults(P: np.ndarray, aux: np.ndarray) -> tuple[
    float, float, float, float, float, float, float, float, float, float, float, float, float,
    float,
]:
    """``RGFTSMC._faults``: ``(ρ0..ρ3, F0..F3, D0..D3, f1, d1)``."""
    kn = P[G_KNOW]
    rmax = P[G_RHO_MAX]
    if kn == KN_ORACLE:
        d0 = aux[A_OR_DIST]
        D0 = pymax(abs(d0), P[G_D0])
        D1 = pymax(abs(aux[A_OR_DIST + 1]), P[G_D0 + 1])
        D2 = pymax(abs(aux[A_OR_DIST + 2]), P[G_D0 + 2])
        D3 = pymax(abs(aux[A_OR_DIST + 3]), P[G_D0 + 3])
        if P[G_CHF] != 0.0:
            nu = int(P[G_NU])
            f0 = 0.0
            f1 = 0.0
            f2 = 0.0
            f3 = 0.0
            for i in range(nu):
                b = aux[A_OR_BIAS + i]
                f0 += P[G_B4 + i] * b
                f1 += P[G_B4 + NU_MAX + i] * b
                f2 += P[G_B4 + 2 * NU_MAX + i] * b
                f3 += P[G_B4 + 3 * NU_MAX + i] * b
            return (_rho(aux[A_OR_GAIN], rmax), _rho(aux[A_OR_GAIN + 1], rmax),
                    _rho(aux[A_OR_GAIN + 2], rmax), _rho(aux[A_OR_GAIN + 3], rmax),
                    pymax(abs(f0), P[G_F0]), pymax(abs(f1), P[G_F0 + 1]),
                    pymax(abs(f2), P[G_F0 + 2]), pymax(abs(f3), P[G_F0 + 3]),
                    D0, D1, D2, D3, f0, d0)
        return (0.0, 0.0, 0.0, 0.0, P[G_F0], P[G_F0 + 1], P[G_F0 + 2], P[G_F0 + 3],
                D0, D1, D2, D3, 0.0, d0)
    if kn == KN_ESTIMATED and aux[A_DIAG] != 0.0 and P[G_CHF] != 0.0:
        return (_rho(aux[A_EST_GAIN], rmax), _rho(aux[A_EST_GAIN + 1], rmax),
                _rho(aux[A_EST_GAIN + 2], rmax), _rho(aux[A_EST_GAIN + 3], rmax),
                P[G_F0], P[G_F0 + 1], P[G_F0 + 2], P[G_F0 + 3],
                P[G_D0], P[G_D0 + 1], P[G_D0 + 2], P[G_D0 + 3], 0.0, 0.0)
    return (0.0, 0.0, 0.0, 0.0, P[G_F0], P[G_F0 + 1], P[G_F0 + 2], P[G_F0 + 3],
            P[G_D0], P[G_D0 + 1], P[G_D0 + 2], P[G_D0 + 3], 0.0, 0.0)


@njit(cache=True)
def step(P: np.ndarray, S: np.ndarray, meas: np.ndarray, ref: np.ndarray, aux: np.ndarray,
         out: np.ndarray) -> None:
    """One ``RGFTSMC.compute``; ``S`` updated in place, results in ``out``."""
    x, y, z, vx, vy, vz, phi, th, psi, dphi, dth, dpsi, _, _, _ = sensed_state(meas)
    xd, yd, zd = ref[R_POS], ref[R_POS + 1], ref[R_POS + 2]
    vxd, vyd, vzd = ref[R_VEL], ref[R_VEL + 1], ref[R_VEL + 2]
    axd, ayd, azd = ref[R_ACC], ref[R_ACC + 1], ref[R_ACC + 2]
    rho0, rho1, rho2, rho3, F0, F1, F2, F3, D0, D1, D2, D3, f1, d1 = _faults(P, aux)
    m = P[K_MASS]
    fx = -(P[G_KL] + P[G_KQ] * abs(vx)) * vx / m
    fy = -(P[G_KL + 1] + P[G_KQ + 1] * abs(vy)) * vy / m
    fz = -(P[G_KL + 2] + P[G_KQ + 2] * abs(vz)) * vz / m - P[K_G] + d1
    ax, sx = channel_law(P, K_CX, x - xd, vx - vxd, axd, fx, 1.0, 0.0, 0.0, 0.0)
    ay, sy = channel_law(P, K_CY, y - yd, vy - vyd, ayd, fy, 1.0, 0.0, 0.0, 0.0)
    Dz = D0 + F0 / m if P[G_KNOW] != KN_ORACLE else 0.0
    az, sz = channel_law(P, K_CZ, z - zd, vz - vzd, azd, fz, 1.0, Dz, 0.0, 0.0)
    psi_d = ref[R_YAW]
    T, phi_d, th_d, _, _, _ = attitude_command(P, ax, ay, az, psi_d)
    u1 = (T - f1) / (1.0 - rho0)
    dphi_d, dth_d, dpsi_d, ddphi_d, ddth_d, ddpsi_d = attitude_reference(P, S, phi_d, th_d, ref)
    Ixx, Iyy, Izz = P[K_IXX], P[K_IYY], P[K_IZZ]
    f_phi = P[K_A1] * dth * dpsi - P[G_KW] / Ixx * dphi
    f_th = P[K_A2] * dphi * dpsi - P[G_KW + 1] / Iyy * dth
    f_psi = P[K_A3] * dphi * dth - P[G_KW + 2] / Izz * dpsi
    tx, sphi = channel_law(P, K_CPHI, phi - phi_d, dphi - dphi_d, ddphi_d, f_phi, 1.0 / Ixx, D1,
                           rho1, F1)
    ty, sth = channel_law(P, K_CTH, th - th_d, dth - dth_d, ddth_d, f_th, 1.0 / Iyy, D2, rho2,
                          F2)
    tz, spsi = channel_law(P, K_CPSI, wrap(psi - psi_d), dpsi - dpsi_d, ddpsi_d, f_psi,
                           1.0 / Izz, D3, rho3, F3)
    write_surfaces(out, sx, sy, sz, sphi, sth, spsi, phi_d, th_d, psi_d)
    out[O_TEL + 6] = rho0
    out[O_TEL + 7] = rho1
    out[O_TEL + 8] = rho2
    out[O_TEL + 9] = rho3
    clip_wrench(P, u1, tx, ty, tz, out)
