"""External forces on the vehicle: scheduled disturbances, wind and aerodynamic drag.

All of it is written to ``data.xfrc_applied`` of the vehicle body (world-frame force and torque
at the CoM) once per physics step, from the control callback.

Drag model (documented in README "Physics"): with the air-relative velocity in body axes
``v_r = Rᵀ (v − w)`` (w the wind), the drag force is ``F_b = −(D_lin ∘ v_r + D_quad ∘ |v_r| ∘ v_r)``
and the rotational drag torque ``τ_b = −D_ang ∘ ω_b``. The coefficients are the model's
``drag_linear``, ``drag_quadratic``, ``drag_angular`` custom numerics. For the wrench benchmark
``D_lin = (K1, K2, K3)`` and ``D_ang = (K4 l, K5 l, K6)`` give seed 000 eq. 2 (with body rates
standing in for Euler rates: the small-angle reading of that equation).

Wind is a mean velocity plus gusts: a first-order Gauss–Markov process per axis with standard
deviation ``gust_std`` and correlation time ``gust_tau_s`` (a one-pole Dryden-like model), drawn
from its own seeded generator so it never shifts the sensor noise stream.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import mujoco
import numpy as np

from uav_mj.config import rng
from uav_mj.profiles import Profile

AXES = {"x": 0, "y": 1, "z": 2}


@dataclass(frozen=True)
class DisturbanceSpec:
    """A scheduled external disturbance on one axis.

    ``kind``: ``force`` (N, world axes), ``torque`` (N·m, body axes), ``accel`` (m/s², world;
    applied as m·d so that seed 000's d1 enters z̈ as written), ``ang_accel`` (rad/s², body;
    applied as I·d, seed 000's d2…d4).
    """

    kind: Literal["force", "torque", "accel", "ang_accel"]
    axis: Literal["x", "y", "z"]
    profile: Profile


@dataclass(frozen=True)
class WindSpec:
    """Mean wind (world, m/s) plus Gauss–Markov gusts."""

    mean_w: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gust_std: float = field(default=0.0, metadata=rng(ge=0, doc="m/s, per axis"))
    gust_tau_s: float = field(default=1.0, metadata=rng(gt=0, doc="correlation time, s"))
    vertical_gusts: bool = False


class Environment:
    """Evaluates disturbances, wind and drag and writes them into ``xfrc_applied``."""

    def __init__(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        body_id: int,
        disturbances: tuple[DisturbanceSpec, ...],
        wind: WindSpec,
        drag_linear: np.ndarray,
        drag_quadratic: np.ndarray,
        drag_angular: np.ndarray,
        mass: float,
        inertia_diag: np.ndarray,
        rng_wind: np.random.Generator,
    ):
        self.data = data
        self.body = body_id
        self.dist = tuple(disturbances)
        self.wind = wind
        self.D_lin = [float(v) for v in drag_linear]
        self.D_quad = [float(v) for v in drag_quadratic]
        self.D_ang = [float(v) for v in drag_angular]
        self.mass = float(mass)
        self.I = [float(v) for v in inertia_diag]
        self.dt = float(model.opt.timestep)
        self._rng = rng_wind
        self._seed_state = rng_wind.bit_generator.state
        self.has_drag = any(self.D_lin + self.D_quad + self.D_ang)
        self.has_wind = any(wind.mean_w) or wind.gust_std > 0
        self.active = bool(self.dist) or self.has_drag or self.has_wind
        #: Truth, logged: wind velocity (world) and the disturbance force/torque (world).
        self.wind_w = np.array(wind.mean_w, dtype=float)
        self.dist_force_w = np.zeros(3)
        self.dist_torque_w = np.zeros(3)
        self._gust = [0.0, 0.0, 0.0]
        self._a = math.exp(-self.dt / wind.gust_tau_s)
        self._b = wind.gust_std * math.sqrt(1.0 - self._a * self._a)
        self._noise = np.empty((0, 3))
        self._k = 0

    def reset(self) -> None:
        self._rng.bit_generator.state = self._seed_state
        self._gust = [0.0, 0.0, 0.0]
        if self.wind.gust_std > 0:
            # start the gust process in its stationary distribution
            self._gust = list(self._rng.standard_normal(3) * self.wind.gust_std)
        self._noise = np.empty((0, 3))
        self._k = 0
        self.wind_w[:] = self.wind.mean_w
        self.data.xfrc_applied[self.body] = 0.0

    def _gust_step(self) -> None:
        if self._k >= len(self._noise):
            self._noise = self._rng.standard_normal((4096, 3))
            self._k = 0
        n = self._noise[self._k]
        self._k += 1
        a, b, g = self._a, self._b, self._gust
        g[0] = a * g[0] + b * n[0]
        g[1] = a * g[1] + b * n[1]
        g[2] = (a * g[2] + b * n[2]) if self.wind.vertical_gusts else 0.0

    def disturbance(self, t: float) -> np.ndarray:
        """Channel disturbance [d_z (m/s²), d_φ, d_θ, d_ψ (rad/s²)] at t, for the oracle."""
        d = np.zeros(4)
        for s in self.dist:
            v = s.profile(t)
            if s.kind == "accel" and s.axis == "z":
                d[0] += v
            elif s.kind == "force" and s.axis == "z":
                d[0] += v / self.mass
            elif s.kind == "ang_accel":
                d[1 + AXES[s.axis]] += v
            elif s.kind == "torque":
                d[1 + AXES[s.axis]] += v / self.I[AXES[s.axis]]
        return d

    def apply(self, t: float) -> None:
        """Write the total external wrench at time ``t`` (called every physics step)."""
        if not self.active:
            return
        d = self.data
        xf = d.xfrc_applied[self.body]
        R = d.xmat[self.body].tolist()
        fw = [0.0, 0.0, 0.0]
        tb = [0.0, 0.0, 0.0]
        for s in self.dist:
            v = s.profile(t)
            if v == 0.0:
                continue
            a = AXES[s.axis]
            if s.kind == "force":
                fw[a] += v
            elif s.kind == "accel":
                fw[a] += self.mass * v
            elif s.kind == "torque":
                tb[a] += v
            else:
                tb[a] += self.I[a] * v
        self.dist_force_w[:] = fw
        # body-frame disturbance torque to world
        tw = [
            R[0] * tb[0] + R[1] * tb[1] + R[2] * tb[2],
            R[3] * tb[0] + R[4] * tb[1] + R[5] * tb[2],
            R[6] * tb[0] + R[7] * tb[1] + R[8] * tb[2],
        ]
        self.dist_torque_w[:] = tw
        if self.has_drag:
            if self.wind.gust_std > 0:
                self._gust_step()
            w = self.wind.mean_w
            g = self._gust
            wx, wy, wz = w[0] + g[0], w[1] + g[1], w[2] + g[2]
            self.wind_w[0], self.wind_w[1], self.wind_w[2] = wx, wy, wz
            qv = d.qvel.tolist()
            # free joint: qvel[0:3] world linear velocity, qvel[3:6] body angular velocity
            vx, vy, vz = qv[0] - wx, qv[1] - wy, qv[2] - wz
            # world → body
            bx = R[0] * vx + R[3] * vy + R[6] * vz
            by = R[1] * vx + R[4] * vy + R[7] * vz
            bz = R[2] * vx + R[5] * vy + R[8] * vz
            Dl, Dq = self.D_lin, self.D_quad
            fbx = -(Dl[0] * bx + Dq[0] * abs(bx) * bx)
            fby = -(Dl[1] * by + Dq[1] * abs(by) * by)
            fbz = -(Dl[2] * bz + Dq[2] * abs(bz) * bz)
            fw[0] += R[0] * fbx + R[1] * fby + R[2] * fbz
            fw[1] += R[3] * fbx + R[4] * fby + R[5] * fbz
            fw[2] += R[6] * fbx + R[7] * fby + R[8] * fbz
            Da = self.D_ang
            tbx, tby, tbz = -Da[0] * qv[3], -Da[1] * qv[4], -Da[2] * qv[5]
            tw[0] += R[0] * tbx + R[1] * tby + R[2] * tbz
            tw[1] += R[3] * tbx + R[4] * tby + R[5] * tbz
            tw[2] += R[6] * tbx + R[7] * tby + R[8] * tbz
        xf[0], xf[1], xf[2] = fw
        xf[3], xf[4], xf[5] = tw
