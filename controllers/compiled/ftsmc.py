"""Compiled kernel of :class:`controllers.ftsmc.FTSMC` (seed 002 fast terminal SMC cascade).

``step`` is ``FTSMC.compute`` expression for expression (position channels with b = 1, f = 0,
eq. 28, the desired-attitude derivatives, the attitude channels with b = 1/I, the clip), so it
equals the Python controller bit for bit. Every gain option is covered because ``pack`` reads
the constructed channels themselves: switching sgn / sat (and theta, which the class accepts
too), attitude_derivative zero / rate / filtered, one or three values per gain. ``t``, ``aux``
and the diagnosis are not read (FTSMC ignores knowledge and diag).

``P`` (float64, ``P_N``)::

    0 .. CASCADE_N-1     cascade block of controllers.compiled._smc (constants, 6 channels)
    F_D .. F_D+5         D bound per channel x, y, z, φ, θ, ψ (FTSMC.D)

``S`` (float64, ``S_N`` = 12): the four desired-attitude filters of ``_smc`` (φ̇_d, θ̇_d, φ̈_d,
θ̈_d; ``prev, y, started`` each). The sliding variables are outputs only (telemetry), not state.

``out``: ``O_CMD..O_CMD+3`` the clipped wrench ``[Fz, τx, τy, τz]``, ``O_RPY`` desired_rpy,
``O_TEL..O_TEL+5`` telemetry ``s_x, s_y, s_z, s_roll, s_pitch, s_yaw``; the other entries are
left untouched.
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
    attitude_command,
    attitude_reference,
    channel_law,
    clip_wrench,
    pack_cascade,
    pack_filters,
    put,
    sensed_state,
    wrap,
    write_surfaces,
)
from controllers.ftsmc import FTSMC
from uav_mj.control.layout import R_ACC, R_POS, R_VEL, R_YAW
from uav_mj.errors import ConfigError

#: The class whose law this kernel is; the compiled path refuses to fly it for any other
#: class (uav_mj.control.kernel.kernel_module), e.g. a copy of that class's file.
MIRRORS = "controllers.ftsmc:FTSMC"

__all__ = ["P_N", "S_N", "pack", "step"]

F_D = CASCADE_N
P_N = F_D + 6
S_N = CASCADE_S_N


def pack(ctrl: FTSMC) -> tuple[np.ndarray, np.ndarray]:
    """``(P, S0)`` from a constructed FTSMC; ``S0`` is its current filter state (the reset
    state right after ``ctrl.reset()``). Raises :class:`ConfigError` on anything the kernel
    cannot reproduce."""
    if not isinstance(ctrl, FTSMC):
        raise ConfigError(f"expected an FTSMC, got {type(ctrl).__name__}", key="controller")
    if len(ctrl.telemetry_names) != 6:
        raise ConfigError(f"unexpected telemetry {ctrl.telemetry_names!r}", key="telemetry")
    P = np.zeros(P_N)
    pack_cascade(ctrl, P)
    if len(ctrl.D) != 6:
        raise ConfigError(f"expected 6 D bounds, got {ctrl.D!r}", key="D")
    for j, v in enumerate(ctrl.D):
        put(P, F_D + j, v, "D_pos" if j < 3 else "D_att")
    S = np.zeros(S_N)
    pack_filters(ctrl, S)
    return P, S


@njit(cache=True)
def step(P: np.ndarray, S: np.ndarray, meas: np.ndarray, ref: np.ndarray, aux: np.ndarray,
         out: np.ndarray) -> None:
    """One ``FTSMC.compute``; ``S`` updated in place, results in ``out``."""
    x, y, z, vx, vy, vz, phi, th, psi, dphi, dth, dpsi, _, _, _ = sensed_state(meas)
    xd, yd, zd = ref[R_POS], ref[R_POS + 1], ref[R_POS + 2]
    vxd, vyd, vzd = ref[R_VEL], ref[R_VEL + 1], ref[R_VEL + 2]
    axd, ayd, azd = ref[R_ACC], ref[R_ACC + 1], ref[R_ACC + 2]
    Ux, sx = channel_law(P, K_CX, x - xd, vx - vxd, axd, 0.0, 1.0, P[F_D], 0.0, 0.0)
    Uy, sy = channel_law(P, K_CY, y - yd, vy - vyd, ayd, 0.0, 1.0, P[F_D + 1], 0.0, 0.0)
    Uz, sz = channel_law(P, K_CZ, z - zd, vz - vzd, azd, 0.0, 1.0, P[F_D + 2], 0.0, 0.0)
    psi_d = ref[R_YAW]
    UF, phi_d, th_d, _, _, _ = attitude_command(P, Ux, Uy, Uz + P[K_G], psi_d)
    dphi_d, dth_d, dpsi_d, ddphi_d, ddth_d, ddpsi_d = attitude_reference(P, S, phi_d, th_d, ref)
    tx, sphi = channel_law(P, K_CPHI, phi - phi_d, dphi - dphi_d, ddphi_d,
                           P[K_A1] * dth * dpsi, 1.0 / P[K_IXX], P[F_D + 3], 0.0, 0.0)
    ty, sth = channel_law(P, K_CTH, th - th_d, dth - dth_d, ddth_d, P[K_A2] * dphi * dpsi,
                          1.0 / P[K_IYY], P[F_D + 4], 0.0, 0.0)
    tz, spsi = channel_law(P, K_CPSI, wrap(psi - psi_d), dpsi - dpsi_d, ddpsi_d,
                           P[K_A3] * dphi * dth, 1.0 / P[K_IZZ], P[F_D + 5], 0.0, 0.0)
    write_surfaces(out, sx, sy, sz, sphi, sth, spsi, phi_d, th_d, psi_d)
    clip_wrench(P, UF, tx, ty, tz, out)
