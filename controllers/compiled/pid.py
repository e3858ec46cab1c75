"""Compiled kernel of :class:`controllers.pid.CascadedPID` (the cascaded PID baseline).

Mirrors ``CascadedPID.compute`` statement by statement (position PID with the ``i_pos_zone``
gate and clamped integrator, tilt limit, seed 002 eq. 28 thrust and tilt, attitude P with the
wrapped yaw error, rate PI with ``ω × Iω``), in the same operation order, so the kernel equals
the Python controller bit for bit (``tests/test_compiled_pid_bsmc.py`` checks it). Two details
make that hold:

* Python's ``min``/``max`` of two floats are not IEEE ``fmin``/``fmax`` (a NaN argument is
  returned or skipped depending on its position): :func:`pmin`, :func:`pmax` reproduce them;
* ``math.hypot`` in CPython is not libm's ``hypot`` (it is CPython's own correctly rounded
  ``vector_norm``; numba calls libm, which differs in the last bit in ≈ 0.5 % of cases):
  :func:`py_hypot` is CPython 3.11's algorithm (the project's interpreter; 3.12 rewrote it
  with ``fma``, which may round differently in rare cases).

``tan(radians(max_tilt_deg))``, which ``compute`` evaluates every call, is evaluated once by
:func:`pack` with Python's ``math`` (the same value). The controller's output is always
``"wrench"``: ``out[O_CMD:O_CMD + 4]`` = [Fz, τx, τy, τz]; ``out[O_RPY:O_RPY + 3]`` =
``desired_rpy``; ``out[O_TEL:O_TEL + 6]`` = ``telemetry`` (``CascadedPID.telemetry_names``).
The rest of ``out`` is not written.

Parameter vector ``P`` (float64, ``P_N``):

=============  ====  ==============================================
offset         size  content
=============  ====  ==============================================
P_DT           1     control period dt, s
P_M            1     nominal mass, kg
P_GRAV         1     gravity, m/s²
P_I            3     diag(inertia) Ix, Iy, Iz, kg·m²
P_FMAX         1     f_max = B4[0] · ctrl_max, N
P_KP_POS       3     kp_pos
P_KD_POS       3     kd_pos
P_KI_POS       3     ki_pos
P_I_POS_LIM    1     i_pos_limit
P_I_POS_ZONE   1     i_pos_zone
P_KP_ATT       3     kp_att
P_KP_RATE      3     kp_rate
P_KI_RATE      3     ki_rate
P_I_RATE_LIM   1     i_rate_limit
P_TMAX         1     tan(radians(max_tilt_deg))
P_MAX_RATE     1     max_rate
=============  ====  ==============================================

State vector ``S`` (float64, ``S_N``): ``S_I_POS`` (3) the position integrator ``i_pos``,
``S_I_RATE`` (3) the rate integrator ``i_rate``. :func:`pack` reads the controller's current
state (after ``reset()``: a fresh one); :func:`unpack` writes a kernel state back.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from controllers.compiled._pymath import pmax, pmin, py_hypot
from controllers.pid import CascadedPID
from uav_mj.control.layout import (
    M_EULER,
    M_OMEGA,
    M_POS,
    M_VEL,
    O_CMD,
    O_RPY,
    O_TEL,
    R_ACC,
    R_POS,
    R_VEL,
    R_YAW,
    R_YAW_RATE,
)

#: The class whose law this kernel is; the compiled path refuses to fly it for any other
#: class (uav_mj.control.kernel.kernel_module), e.g. a copy of that class's file.
MIRRORS = "controllers.pid:CascadedPID"

__all__ = ["P_N", "S_N", "pack", "step", "unpack"]

P_DT = 0
P_M = 1
P_GRAV = 2
P_I = 3
P_FMAX = 6
P_KP_POS = 7
P_KD_POS = 10
P_KI_POS = 13
P_I_POS_LIM = 16
P_I_POS_ZONE = 17
P_KP_ATT = 18
P_KP_RATE = 21
P_KI_RATE = 24
P_I_RATE_LIM = 27
P_TMAX = 28
P_MAX_RATE = 29
P_N = 30

S_I_POS = 0
S_I_RATE = 3
S_N = 6

def pack(ctrl: CascadedPID) -> tuple[np.ndarray, np.ndarray]:
    """``(P, S)`` of a :class:`~controllers.pid.CascadedPID` in its current state (after
    ``reset()``: the state a fresh controller starts from)."""
    if not isinstance(ctrl, CascadedPID):
        raise TypeError(f"pack needs a CascadedPID, got {type(ctrl).__name__}")
    g = ctrl.g
    P = np.zeros(P_N)
    P[P_DT] = ctrl.dt
    P[P_M] = ctrl.m
    P[P_GRAV] = ctrl.grav
    P[P_I : P_I + 3] = ctrl.I
    P[P_FMAX] = ctrl.f_max
    P[P_KP_POS : P_KP_POS + 3] = g.kp_pos
    P[P_KD_POS : P_KD_POS + 3] = g.kd_pos
    P[P_KI_POS : P_KI_POS + 3] = g.ki_pos
    P[P_I_POS_LIM] = g.i_pos_limit
    P[P_I_POS_ZONE] = g.i_pos_zone
    P[P_KP_ATT : P_KP_ATT + 3] = g.kp_att
    P[P_KP_RATE : P_KP_RATE + 3] = g.kp_rate
    P[P_KI_RATE : P_KI_RATE + 3] = g.ki_rate
    P[P_I_RATE_LIM] = g.i_rate_limit
    P[P_TMAX] = math.tan(math.radians(g.max_tilt_deg))
    P[P_MAX_RATE] = g.max_rate
    S = np.zeros(S_N)
    S[S_I_POS : S_I_POS + 3] = ctrl.i_pos
    S[S_I_RATE : S_I_RATE + 3] = ctrl.i_rate
    return P, S


def unpack(ctrl: CascadedPID, S: np.ndarray, out: np.ndarray | None = None) -> None:
    """Write a kernel state back into the Python controller (the inverse of :func:`pack`);
    ``out``: also restore ``desired_rpy`` and ``telemetry`` from the last step's output."""
    ctrl.i_pos = [float(v) for v in S[S_I_POS : S_I_POS + 3]]
    ctrl.i_rate = [float(v) for v in S[S_I_RATE : S_I_RATE + 3]]
    if out is not None:
        ctrl.desired_rpy[:] = out[O_RPY : O_RPY + 3]
        ctrl.telemetry[:] = out[O_TEL : O_TEL + len(ctrl.telemetry)]


@njit(cache=True)
def step(P, S, meas, ref, aux, out) -> None:
    """One ``CascadedPID.compute``; ``S`` updated in place, results in ``out``."""
    dt = P[P_DT]
    px, py, pz = meas[M_POS], meas[M_POS + 1], meas[M_POS + 2]
    vx, vy, vz = meas[M_VEL], meas[M_VEL + 1], meas[M_VEL + 2]
    rx, ry, rz = ref[R_POS], ref[R_POS + 1], ref[R_POS + 2]
    rvx, rvy, rvz = ref[R_VEL], ref[R_VEL + 1], ref[R_VEL + 2]
    rax, ray, raz = ref[R_ACC], ref[R_ACC + 1], ref[R_ACC + 2]
    ex, ey, ez = rx - px, ry - py, rz - pz
    lim = P[P_I_POS_LIM]
    zone = P[P_I_POS_ZONE]
    if abs(ex) < zone:
        S[S_I_POS] = pmin(lim, pmax(-lim, S[S_I_POS] + P[P_KI_POS] * ex * dt))
    if abs(ey) < zone:
        S[S_I_POS + 1] = pmin(lim, pmax(-lim, S[S_I_POS + 1] + P[P_KI_POS + 1] * ey * dt))
    if abs(ez) < zone:
        S[S_I_POS + 2] = pmin(lim, pmax(-lim, S[S_I_POS + 2] + P[P_KI_POS + 2] * ez * dt))
    ax = rax + P[P_KP_POS] * ex + P[P_KD_POS] * (rvx - vx) + S[S_I_POS]
    ay = ray + P[P_KP_POS + 1] * ey + P[P_KD_POS + 1] * (rvy - vy) + S[S_I_POS + 1]
    az = raz + P[P_KP_POS + 2] * ez + P[P_KD_POS + 2] * (rvz - vz) + S[S_I_POS + 2]
    grav = P[P_GRAV]
    azg = pmax(az + grav, 0.2 * grav)
    tmax = P[P_TMAX]
    h = py_hypot(ax, ay)
    if h > tmax * azg:
        s = tmax * azg / h
        ax, ay = ax * s, ay * s
    yaw_d = ref[R_YAW]
    cy, sy = math.cos(yaw_d), math.sin(yaw_d)
    norm = math.sqrt(ax * ax + ay * ay + azg * azg)
    roll_d = math.asin(pmax(-1.0, pmin(1.0, (ax * sy - ay * cy) / norm)))
    pitch_d = math.atan2(ax * cy + ay * sy, azg)
    roll, pitch, yaw = meas[M_EULER], meas[M_EULER + 1], meas[M_EULER + 2]
    cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
    cyaw, syaw = math.cos(yaw), math.sin(yaw)
    zb0 = cr * sp * cyaw + sr * syaw
    zb1 = cr * sp * syaw - sr * cyaw
    zb2 = cr * cp
    fz = P[P_M] * (ax * zb0 + ay * zb1 + azg * zb2)
    fz = pmin(pmax(fz, 0.0), P[P_FMAX])

    e_r = roll_d - roll
    e_p = pitch_d - pitch
    e_y = math.atan2(math.sin(yaw_d - yaw), math.cos(yaw_d - yaw))
    mr = P[P_MAX_RATE]
    yaw_rate = ref[R_YAW_RATE]
    pd = pmin(mr, pmax(-mr, P[P_KP_ATT] * e_r)) - sp * (yaw_rate)
    qd = pmin(mr, pmax(-mr, P[P_KP_ATT + 1] * e_p))
    rd = pmin(mr, pmax(-mr, P[P_KP_ATT + 2] * e_y + yaw_rate))
    p, q, r = meas[M_OMEGA], meas[M_OMEGA + 1], meas[M_OMEGA + 2]
    lim = P[P_I_RATE_LIM]
    ep, eq, er = pd - p, qd - q, rd - r
    S[S_I_RATE] = pmin(lim, pmax(-lim, S[S_I_RATE] + P[P_KI_RATE] * ep * dt))
    S[S_I_RATE + 1] = pmin(lim, pmax(-lim, S[S_I_RATE + 1] + P[P_KI_RATE + 1] * eq * dt))
    S[S_I_RATE + 2] = pmin(lim, pmax(-lim, S[S_I_RATE + 2] + P[P_KI_RATE + 2] * er * dt))
    Ix, Iy, Iz = P[P_I], P[P_I + 1], P[P_I + 2]
    gx = q * r * (Iz - Iy)
    gy = p * r * (Ix - Iz)
    gz = p * q * (Iy - Ix)
    out[O_CMD] = fz
    out[O_CMD + 1] = Ix * (P[P_KP_RATE] * ep + S[S_I_RATE]) + gx
    out[O_CMD + 2] = Iy * (P[P_KP_RATE + 1] * eq + S[S_I_RATE + 1]) + gy
    out[O_CMD + 3] = Iz * (P[P_KP_RATE + 2] * er + S[S_I_RATE + 2]) + gz
    out[O_RPY] = roll_d
    out[O_RPY + 1] = pitch_d
    out[O_RPY + 2] = yaw_d
    out[O_TEL] = ax
    out[O_TEL + 1] = ay
    out[O_TEL + 2] = az
    out[O_TEL + 3] = pd
    out[O_TEL + 4] = qd
    out[O_TEL + 5] = rd
