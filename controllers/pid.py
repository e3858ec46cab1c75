"""Cascaded PID baseline: position → attitude → body rate (flies every airframe).

The gains are normalised (accelerations per metre, rates per radian), and the outputs are scaled
by the nominal mass and inertia from :class:`~uav_mj.params.NominalParams`, so one set of gains
flies the 0.625 kg quad, the 7.5 kg hex and the 2 kg wrench benchmark.

* Position loop (PID + reference feed-forward) → desired acceleration ``a_d``; thrust and tilt
  from ``m (a_d + g e_z)`` as seed 002 eq. 28 does (φd = asin(m/U_F (Ux sψ − Uy cψ)),
  θd = atan((Ux cψ + Uy sψ)/(Uz + g))), tilt limited to ``max_tilt_deg``; the body-z thrust is
  the projection of that force on the measured body z axis.
* Attitude loop (P on the Euler error, yaw error wrapped) → desired body rates.
* Rate loop (PI) → torques ``τ = I (k_p e_ω + k_i ∫e_ω) + ω × I ω``.

Integrators are clamped and the position integrator runs only within ``i_pos_zone`` of
the reference (anti-windup on large steps).

The law is written once, as :func:`step` (the one-law form of :mod:`controllers.template`):
:meth:`CascadedPID.compute` and the compiled callback both run it. Output ``"wrench"``:
``out[O_CMD:O_CMD + 4]`` = [Fz, τx, τy, τz]; ``out[O_RPY:O_RPY + 3]`` = ``desired_rpy``;
``out[O_TEL:O_TEL + 6]`` = ``telemetry`` (``telemetry_names``). ``min``/``max`` are numba's,
which follow Python's rule for two floats (the second argument only when strictly smaller /
larger, so a NaN is returned or skipped depending on its position), not IEEE ``fmin``/``fmax``.
``math.hypot`` is numba's, i.e. libm's ``hypot``, not CPython's correctly rounded
``vector_norm``: they differ in the last bit for ≈ 0.5 % of inputs, which moved no shipped
scenario's trace by more than 4e-15 (``docs/performance.md``, "One copy of each law").

Parameter vector ``P`` (float64, ``P_N``), made by :func:`pack`:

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
P_DOB          1     disturbance_observer, the position DOB's bandwidth L (0: off)
P_DOB_LIM      1     dob_limit, m/s²
=============  ====  ==============================================

State vector ``S`` (float64, ``S_N``): ``S_I_POS`` (3) the position integrator ``i_pos``,
``S_I_RATE`` (3) the rate integrator ``i_rate``, ``S_DOB`` (3) the state ``z`` of the position
disturbance observer (``controllers/smc.py``, "position DOB"); all zero after ``reset()``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from controllers.smc import check_dob, dob_estimate, dob_update
from uav_mj.config import rng
from uav_mj.control import KernelController
from uav_mj.control.controller import ControllerContext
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

__all__ = ["P_N", "S_N", "CascadedPID", "PIDGains", "pack", "step", "unpack"]


@dataclass(frozen=True)
class PIDGains:
    kp_pos: tuple[float, float, float] = field(default=(4.0, 4.0, 6.0), metadata=rng(ge=0))
    kd_pos: tuple[float, float, float] = field(default=(3.2, 3.2, 4.5), metadata=rng(ge=0))
    ki_pos: tuple[float, float, float] = field(default=(0.5, 0.5, 1.0), metadata=rng(ge=0))
    i_pos_limit: float = field(default=2.0, metadata=rng(ge=0, doc="m/s², per axis"))
    #: integrate the position error only inside this band (m): no wind-up on large steps
    i_pos_zone: float = field(default=0.3, metadata=rng(ge=0))
    kp_att: tuple[float, float, float] = field(default=(8.0, 8.0, 4.0), metadata=rng(ge=0))
    kp_rate: tuple[float, float, float] = field(default=(30.0, 30.0, 15.0), metadata=rng(ge=0))
    ki_rate: tuple[float, float, float] = field(default=(20.0, 20.0, 5.0), metadata=rng(ge=0))
    #: large enough to cancel a 30 % rotor loss on the quad (0.06 N·m ≈ 25 rad/s² · Iy)
    i_rate_limit: float = field(default=60.0, metadata=rng(ge=0, doc="rad/s², per axis"))
    max_tilt_deg: float = field(default=35.0, metadata=rng(gt=0, lt=90))
    max_rate: float = field(default=6.0, metadata=rng(gt=0, doc="rad/s"))
    #: rad/s, bandwidth L of the position disturbance observer (ours: ``controllers/smc.py``,
    #: "position DOB"); the integrator above is too slow to hold the position through a rotor
    #: loss that no diagnosis reports (docs/seed002.md, "Holding position"). 0 (default): off
    disturbance_observer: float = field(default=0.0, metadata=rng(ge=0, doc="rad/s, 0 = off"))
    #: m/s², clamp of the disturbance estimate per world axis (anti-windup)
    dob_limit: float = field(default=3.0, metadata=rng(gt=0, doc="m/s², per axis"))


class CascadedPID(KernelController):
    """The cascaded PID; its law is this module's :func:`step`."""

    name = "pid"
    output = "wrench"
    kernel = __name__  # this module's pack/step/unpack are the law
    Gains = PIDGains
    telemetry_names = ("a_des_x", "a_des_y", "a_des_z", "rate_des_p", "rate_des_q", "rate_des_r")

    def __init__(self, ctx: ControllerContext, gains: PIDGains):
        super().__init__(ctx, gains)
        p = ctx.params
        self.m = p.mass
        self.grav = p.gravity
        self.I = [float(v) for v in np.diag(p.inertia)]
        self.dt = ctx.dt
        self.f_max = float(p.B4[0] @ p.ctrl_max)
        check_dob(gains.disturbance_observer, gains.dob_limit, self.dt)
        self.reset()

    @property
    def i_pos(self) -> list[float]:
        """Position integrator (m/s², the clamped ∑ k_i e dt per axis), current."""
        return self._S[S_I_POS:S_I_POS + 3].tolist()

    @property
    def i_rate(self) -> list[float]:
        """Rate integrator (rad/s², per axis), current."""
        return self._S[S_I_RATE:S_I_RATE + 3].tolist()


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
P_DOB = 30
P_DOB_LIM = 31
P_N = 32

S_I_POS = 0
S_I_RATE = 3
S_DOB = 6
S_N = 9


def pack(ctrl: CascadedPID) -> tuple[np.ndarray, np.ndarray]:
    """``(P, S0)`` of a :class:`CascadedPID`: its constants, and the zero integrators."""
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
    # evaluated once here with Python's math, not every step (the same value)
    P[P_TMAX] = math.tan(math.radians(g.max_tilt_deg))
    P[P_MAX_RATE] = g.max_rate
    P[P_DOB] = g.disturbance_observer
    P[P_DOB_LIM] = g.dob_limit
    return P, np.zeros(S_N)


def unpack(ctrl: CascadedPID, S: np.ndarray, out: np.ndarray | None = None) -> None:
    """A kernel state flown elsewhere (the compiled callback) becomes the controller's own:
    ``i_pos``, ``i_rate``, ``desired_rpy``, ``telemetry`` read it and ``compute`` continues."""
    ctrl.adopt(S, out)


@njit(cache=True)
def step(P, S, meas, ref, aux, out) -> None:
    """One control step; ``S`` updated in place, results in ``out``."""
    dt = P[P_DT]
    px, py, pz = meas[M_POS], meas[M_POS + 1], meas[M_POS + 2]
    vx, vy, vz = meas[M_VEL], meas[M_VEL + 1], meas[M_VEL + 2]
    rx, ry, rz = ref[R_POS], ref[R_POS + 1], ref[R_POS + 2]
    rvx, rvy, rvz = ref[R_VEL], ref[R_VEL + 1], ref[R_VEL + 2]
    rax, ray, raz = ref[R_ACC], ref[R_ACC + 1], ref[R_ACC + 2]
    # --- position PID + reference feed-forward → desired acceleration a_d
    ex, ey, ez = rx - px, ry - py, rz - pz
    lim = P[P_I_POS_LIM]
    zone = P[P_I_POS_ZONE]
    # anti-windup: integrate only within i_pos_zone of the reference, clamp to ±i_pos_limit
    if abs(ex) < zone:
        S[S_I_POS] = min(lim, max(-lim, S[S_I_POS] + P[P_KI_POS] * ex * dt))
    if abs(ey) < zone:
        S[S_I_POS + 1] = min(lim, max(-lim, S[S_I_POS + 1] + P[P_KI_POS + 1] * ey * dt))
    if abs(ez) < zone:
        S[S_I_POS + 2] = min(lim, max(-lim, S[S_I_POS + 2] + P[P_KI_POS + 2] * ez * dt))
    ax = rax + P[P_KP_POS] * ex + P[P_KD_POS] * (rvx - vx) + S[S_I_POS]
    ay = ray + P[P_KP_POS + 1] * ey + P[P_KD_POS + 1] * (rvy - vy) + S[S_I_POS + 1]
    az = raz + P[P_KP_POS + 2] * ez + P[P_KD_POS + 2] * (rvz - vz) + S[S_I_POS + 2]
    # position DOB (ours, off at L = 0): ask for a_d − d̂
    L = P[P_DOB]
    dx = dy = dz = 0.0
    if L > 0.0:
        dx, dy, dz = dob_estimate(S, S_DOB, L, P[P_DOB_LIM], vx, vy, vz)
        ax -= dx
        ay -= dy
        az -= dz
    # limit the tilt the horizontal demand implies (the vertical part never below 0.2 g)
    grav = P[P_GRAV]
    azg = max(az + grav, 0.2 * grav)
    tmax = P[P_TMAX]
    h = math.hypot(ax, ay)
    limited = azg != az + grav
    if h > tmax * azg:
        s = tmax * azg / h
        ax, ay = ax * s, ay * s
        limited = True
    yaw_d = ref[R_YAW]
    cy, sy = math.cos(yaw_d), math.sin(yaw_d)
    norm = math.sqrt(ax * ax + ay * ay + azg * azg)
    # seed 002 eq. 28 with accelerations (Ux = ax, ...)
    roll_d = math.asin(max(-1.0, min(1.0, (ax * sy - ay * cy) / norm)))
    pitch_d = math.atan2(ax * cy + ay * sy, azg)
    roll, pitch, yaw = meas[M_EULER], meas[M_EULER + 1], meas[M_EULER + 2]
    # thrust along the measured body z: project m (a_d + g e_z), clipped to [0, f_max]
    cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
    cyaw, syaw = math.cos(yaw), math.sin(yaw)
    zb0 = cr * sp * cyaw + sr * syaw
    zb1 = cr * sp * syaw - sr * cyaw
    zb2 = cr * cp
    fz = P[P_M] * (ax * zb0 + ay * zb1 + azg * zb2)
    if L > 0.0:
        # the commanded acceleration after the limits; a limit freezes the DOB
        frozen = limited or fz > P[P_FMAX] or fz < 0.0
        dob_update(S, S_DOB, L, P[P_DOB_LIM], dt, vx, vy, vz, dx, dy, dz, ax, ay, azg - grav,
                   frozen)
    fz = min(max(fz, 0.0), P[P_FMAX])

    # --- attitude P (yaw error wrapped) → desired body rates, limited to ±max_rate
    e_r = roll_d - roll
    e_p = pitch_d - pitch
    e_y = math.atan2(math.sin(yaw_d - yaw), math.cos(yaw_d - yaw))
    mr = P[P_MAX_RATE]
    yaw_rate = ref[R_YAW_RATE]
    # Euler-rate demand mapped to body rates (small-angle T⁻¹ ≈ I, plus the yaw coupling)
    pd = min(mr, max(-mr, P[P_KP_ATT] * e_r)) - sp * (yaw_rate)
    qd = min(mr, max(-mr, P[P_KP_ATT + 1] * e_p))
    rd = min(mr, max(-mr, P[P_KP_ATT + 2] * e_y + yaw_rate))
    # --- rate PI (integrator clamped to ±i_rate_limit): τ = I (k_p e_ω + k_i ∫e_ω) + ω × Iω
    p, q, r = meas[M_OMEGA], meas[M_OMEGA + 1], meas[M_OMEGA + 2]
    lim = P[P_I_RATE_LIM]
    ep, eq, er = pd - p, qd - q, rd - r
    S[S_I_RATE] = min(lim, max(-lim, S[S_I_RATE] + P[P_KI_RATE] * ep * dt))
    S[S_I_RATE + 1] = min(lim, max(-lim, S[S_I_RATE + 1] + P[P_KI_RATE + 1] * eq * dt))
    S[S_I_RATE + 2] = min(lim, max(-lim, S[S_I_RATE + 2] + P[P_KI_RATE + 2] * er * dt))
    Ix, Iy, Iz = P[P_I], P[P_I + 1], P[P_I + 2]
    # gyroscopic term ω × Iω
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
