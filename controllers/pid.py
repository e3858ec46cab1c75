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
the reference (anti-windup on large steps). Plain floats and ``math`` in the per-step code.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from uav_mj.config import rng
from uav_mj.control.controller import ControllerContext
from uav_mj.types import Diagnosis, Measurement, ReferenceSample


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


class CascadedPID:
    name = "pid"
    output = "wrench"
    #: compiled twin for the fast flight path (uav_mj/fastpath.py), tested equal to compute
    kernel = "controllers.compiled.pid"
    Gains = PIDGains
    telemetry_names = ("a_des_x", "a_des_y", "a_des_z", "rate_des_p", "rate_des_q", "rate_des_r")

    def __init__(self, ctx: ControllerContext, gains: PIDGains):
        self.ctx = ctx
        self.g = gains
        p = ctx.params
        self.m = p.mass
        self.grav = p.gravity
        self.I = [float(v) for v in np.diag(p.inertia)]
        self.dt = ctx.dt
        self.f_max = float(p.B4[0] @ p.ctrl_max)
        self.telemetry = np.zeros(len(self.telemetry_names))
        self.desired_rpy = np.zeros(3)
        self._w = np.zeros(4)
        self.reset()

    def reset(self) -> None:
        self.i_pos = [0.0, 0.0, 0.0]
        self.i_rate = [0.0, 0.0, 0.0]
        self.desired_rpy[:] = 0.0
        self.telemetry[:] = 0.0

    def compute(
        self, t: float, meas: Measurement, ref: ReferenceSample, diag: Diagnosis | None
    ) -> np.ndarray:
        g = self.g
        dt = self.dt
        # .tolist(): Python floats are ~5× cheaper than NumPy scalars in scalar arithmetic
        px, py, pz = meas.pos_w.tolist()
        vx, vy, vz = meas.vel_w.tolist()
        rx, ry, rz = ref.pos_w.tolist()
        rvx, rvy, rvz = ref.vel_w.tolist()
        rax, ray, raz = ref.acc_w.tolist()
        ex, ey, ez = rx - px, ry - py, rz - pz
        lim = g.i_pos_limit
        ip = self.i_pos
        kp, kd, ki = g.kp_pos, g.kd_pos, g.ki_pos
        zone = g.i_pos_zone
        if abs(ex) < zone:
            ip[0] = min(lim, max(-lim, ip[0] + ki[0] * ex * dt))
        if abs(ey) < zone:
            ip[1] = min(lim, max(-lim, ip[1] + ki[1] * ey * dt))
        if abs(ez) < zone:
            ip[2] = min(lim, max(-lim, ip[2] + ki[2] * ez * dt))
        ax = rax + kp[0] * ex + kd[0] * (rvx - vx) + ip[0]
        ay = ray + kp[1] * ey + kd[1] * (rvy - vy) + ip[1]
        az = raz + kp[2] * ez + kd[2] * (rvz - vz) + ip[2]
        # limit the tilt the horizontal demand implies
        azg = max(az + self.grav, 0.2 * self.grav)
        tmax = math.tan(math.radians(g.max_tilt_deg))
        h = math.hypot(ax, ay)
        if h > tmax * azg:
            s = tmax * azg / h
            ax, ay = ax * s, ay * s
        yaw_d = ref.yaw
        cy, sy = math.cos(yaw_d), math.sin(yaw_d)
        norm = math.sqrt(ax * ax + ay * ay + azg * azg)
        # seed 002 eq. 28 with accelerations (Ux = ax, ...)
        roll_d = math.asin(max(-1.0, min(1.0, (ax * sy - ay * cy) / norm)))
        pitch_d = math.atan2(ax * cy + ay * sy, azg)
        roll, pitch, yaw = meas.euler_rpy.tolist()
        # thrust along the measured body z: project m (a_d + g e_z)
        cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
        cyaw, syaw = math.cos(yaw), math.sin(yaw)
        zb = (cr * sp * cyaw + sr * syaw, cr * sp * syaw - sr * cyaw, cr * cp)
        fz = self.m * (ax * zb[0] + ay * zb[1] + azg * zb[2])
        fz = min(max(fz, 0.0), self.f_max)

        ka = g.kp_att
        e_r = roll_d - roll
        e_p = pitch_d - pitch
        e_y = math.atan2(math.sin(yaw_d - yaw), math.cos(yaw_d - yaw))
        mr = g.max_rate
        # Euler-rate demand mapped to body rates (small-angle T⁻¹ ≈ I, plus the yaw coupling)
        pd = min(mr, max(-mr, ka[0] * e_r)) - sp * (ref.yaw_rate)
        qd = min(mr, max(-mr, ka[1] * e_p))
        rd = min(mr, max(-mr, ka[2] * e_y + ref.yaw_rate))
        p, q, r = meas.omega_b.tolist()
        kr, kir = g.kp_rate, g.ki_rate
        ir = self.i_rate
        lim = g.i_rate_limit
        ep, eq, er = pd - p, qd - q, rd - r
        ir[0] = min(lim, max(-lim, ir[0] + kir[0] * ep * dt))
        ir[1] = min(lim, max(-lim, ir[1] + kir[1] * eq * dt))
        ir[2] = min(lim, max(-lim, ir[2] + kir[2] * er * dt))
        Ix, Iy, Iz = self.I
        # gyroscopic term ω × Iω
        gx = q * r * (Iz - Iy)
        gy = p * r * (Ix - Iz)
        gz = p * q * (Iy - Ix)
        w = self._w
        w[0] = fz
        w[1] = Ix * (kr[0] * ep + ir[0]) + gx
        w[2] = Iy * (kr[1] * eq + ir[1]) + gy
        w[3] = Iz * (kr[2] * er + ir[2]) + gz
        dr = self.desired_rpy
        dr[0], dr[1], dr[2] = roll_d, pitch_d, yaw_d
        tl = self.telemetry
        tl[0], tl[1], tl[2], tl[3], tl[4], tl[5] = ax, ay, az, pd, qd, rd
        return w
