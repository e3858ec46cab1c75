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
from numba import njit

from uav_mj.config import rng
from uav_mj.profiles import ROW_N, Profile, value_at

AXES = {"x": 0, "y": 1, "z": 2}
#: disturbance kind → its code in the profile rows' ``type`` column (the owner is the axis)
DIST_KIND = {"force": 0, "accel": 1, "torque": 2, "ang_accel": 3}
#: rows of gust noise drawn at a time (:meth:`Environment.draw_gust_block`)
GUST_BLOCK = 4096

# layout of the packed parameters P (float64) read by apply_into / disturbance_into
(E_MASS, E_I, E_DL, E_DQ, E_DA, E_A, E_B, E_MEAN, E_ND, E_ACTIVE, E_HAS_DRAG, E_GUSTS,
 E_VERT) = 0, 1, 4, 7, 10, 13, 14, 15, 18, 19, 20, 21, 22
ENVP_N = 23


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


@njit(cache=True)
def gust_step(P, gust, noise, row):
    """One physics step of the gusts: per axis the first-order Gauss–Markov process
    ``g ← a g + b n``, ``a = exp(−dt/τ)``, ``b = σ √(1 − a²)`` (stationary std σ, correlation
    time τ: a first-order low-pass of white noise, one pole per axis, the simplest form of the
    Dryden turbulence spectrum of MIL-F-8785C, *Flying Qualities of Piloted Airplanes*, US DoD,
    1980), ``n`` the standard normal draws of row ``row`` of the flat gust noise table;
    vertical gusts only when enabled."""
    a = P[E_A]
    b = P[E_B]
    gust[0] = a * gust[0] + b * noise[3 * row]
    gust[1] = a * gust[1] + b * noise[3 * row + 1]
    gust[2] = (a * gust[2] + b * noise[3 * row + 2]) if P[E_VERT] != 0.0 else 0.0


@njit(cache=True)
def apply_into(P, rows, t, R, qvel, gust, xfrc, wind_w, dist_f, dist_t):
    """The external wrench at ``t`` into ``xfrc`` (world force, world torque at the CoM).

    Disturbances (profile rows, owner = axis, type = :data:`DIST_KIND`): force in world axes,
    ``accel`` as ``m d`` (seed 000's d1 enters z̈ as written), torque in body axes, ``ang_accel``
    as ``I d``; the body torque is rotated to world by ``R`` (``data.xmat`` of the body,
    row-major). Drag (README "Physics"): with the air-relative body velocity
    ``v_r = Rᵀ (v − w)``, ``w = mean + gust``, ``F_b = −(D_lin ∘ v_r + D_quad ∘ |v_r| ∘ v_r)``
    and ``τ_b = −D_ang ∘ ω_b`` (``qvel`` of the free joint: world linear, body angular
    velocity). The gust state must already be stepped (:func:`gust_step`). Writes the truth
    the recorder logs: ``wind_w``, ``dist_f``/``dist_t`` (world disturbance force/torque).
    """
    if P[E_ACTIVE] == 0.0:
        return
    fw0 = 0.0
    fw1 = 0.0
    fw2 = 0.0
    tb0 = 0.0
    tb1 = 0.0
    tb2 = 0.0
    for k in range(int(P[E_ND])):
        o = k * ROW_N
        v = value_at(rows, o, t)
        if v == 0.0:
            continue
        kind = rows[o + 1]
        a = int(rows[o])
        if kind == 0.0:  # force, world
            if a == 0:
                fw0 += v
            elif a == 1:
                fw1 += v
            else:
                fw2 += v
        elif kind == 1.0:  # accel, world: m d
            mv = P[E_MASS] * v
            if a == 0:
                fw0 += mv
            elif a == 1:
                fw1 += mv
            else:
                fw2 += mv
        elif kind == 2.0:  # torque, body
            if a == 0:
                tb0 += v
            elif a == 1:
                tb1 += v
            else:
                tb2 += v
        else:  # ang_accel, body: I d
            iv = P[E_I + a] * v
            if a == 0:
                tb0 += iv
            elif a == 1:
                tb1 += iv
            else:
                tb2 += iv
    dist_f[0] = fw0
    dist_f[1] = fw1
    dist_f[2] = fw2
    # body-frame disturbance torque to world
    tw0 = R[0] * tb0 + R[1] * tb1 + R[2] * tb2
    tw1 = R[3] * tb0 + R[4] * tb1 + R[5] * tb2
    tw2 = R[6] * tb0 + R[7] * tb1 + R[8] * tb2
    dist_t[0] = tw0
    dist_t[1] = tw1
    dist_t[2] = tw2
    if P[E_HAS_DRAG] != 0.0:
        wx = P[E_MEAN] + gust[0]
        wy = P[E_MEAN + 1] + gust[1]
        wz = P[E_MEAN + 2] + gust[2]
        wind_w[0] = wx
        wind_w[1] = wy
        wind_w[2] = wz
        vx = qvel[0] - wx
        vy = qvel[1] - wy
        vz = qvel[2] - wz
        # world → body
        bx = R[0] * vx + R[3] * vy + R[6] * vz
        by = R[1] * vx + R[4] * vy + R[7] * vz
        bz = R[2] * vx + R[5] * vy + R[8] * vz
        fbx = -(P[E_DL] * bx + P[E_DQ] * abs(bx) * bx)
        fby = -(P[E_DL + 1] * by + P[E_DQ + 1] * abs(by) * by)
        fbz = -(P[E_DL + 2] * bz + P[E_DQ + 2] * abs(bz) * bz)
        fw0 += R[0] * fbx + R[1] * fby + R[2] * fbz
        fw1 += R[3] * fbx + R[4] * fby + R[5] * fbz
        fw2 += R[6] * fbx + R[7] * fby + R[8] * fbz
        tbx = -P[E_DA] * qvel[3]
        tby = -P[E_DA + 1] * qvel[4]
        tbz = -P[E_DA + 2] * qvel[5]
        tw0 += R[0] * tbx + R[1] * tby + R[2] * tbz
        tw1 += R[3] * tbx + R[4] * tby + R[5] * tbz
        tw2 += R[6] * tbx + R[7] * tby + R[8] * tbz
    xfrc[0] = fw0
    xfrc[1] = fw1
    xfrc[2] = fw2
    xfrc[3] = tw0
    xfrc[4] = tw1
    xfrc[5] = tw2


@njit(cache=True)
def disturbance_into(P, rows, t, out, o):
    """The channel disturbance ``[d_z (m/s²), d_φ, d_θ, d_ψ (rad/s²)]`` at ``t`` into
    ``out[o:o + 4]``: what the oracle grants (a z force as F/m, a body torque as τ/I)."""
    for c in range(4):
        out[o + c] = 0.0
    for k in range(int(P[E_ND])):
        r = k * ROW_N
        v = value_at(rows, r, t)
        kind = rows[r + 1]
        a = int(rows[r])
        if kind == 1.0 and a == 2:
            out[o] += v
        elif kind == 0.0 and a == 2:
            out[o] += v / P[E_MASS]
        elif kind == 3.0:
            out[o + 1 + a] += v
        elif kind == 2.0:
            out[o + 1 + a] += v / P[E_I + a]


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
        self._a = math.exp(-self.dt / wind.gust_tau_s)
        self._b = wind.gust_std * math.sqrt(1.0 - self._a * self._a)
        self.has_gusts = self.has_drag and wind.gust_std > 0
        #: The gust state (world, m/s), stepped by :func:`gust_step`.
        self.gust = np.zeros(3)
        #: The disturbance schedule as profile rows (owner = axis, type = DIST_KIND code).
        rows = [s_.profile.row(float(AXES[s_.axis]), float(DIST_KIND[s_.kind]))
                for s_ in self.dist]
        self.rows = np.array(rows, dtype=float).ravel() if rows else np.zeros(ROW_N)
        self.params = self.pack()
        # MjData's buffers never move: views of the body's rows, made once
        self._xfrc = data.xfrc_applied[body_id]
        self._xmat = data.xmat[body_id]
        self._noise = np.empty(0)
        self._k = 0

    def pack(self) -> np.ndarray:
        """The parameter vector :func:`apply_into` and :func:`disturbance_into` read (``E_*``)."""
        P = np.zeros(ENVP_N)
        P[E_MASS] = self.mass
        P[E_I:E_I + 3] = self.I
        P[E_DL:E_DL + 3] = self.D_lin
        P[E_DQ:E_DQ + 3] = self.D_quad
        P[E_DA:E_DA + 3] = self.D_ang
        P[E_A], P[E_B] = self._a, self._b
        P[E_MEAN:E_MEAN + 3] = self.wind.mean_w
        P[E_ND] = len(self.dist)
        P[E_ACTIVE] = self.active
        P[E_HAS_DRAG] = self.has_drag
        P[E_GUSTS] = self.has_gusts
        P[E_VERT] = self.wind.vertical_gusts
        return P

    def draw_gust_block(self) -> np.ndarray:
        """The next :data:`GUST_BLOCK` rows (× 3 axes) of standard normal gust noise. Both
        callbacks draw in these blocks, in this order, so they read the same numbers."""
        return self._rng.standard_normal((GUST_BLOCK, 3))

    def reset(self) -> None:
        self._rng.bit_generator.state = self._seed_state
        self.gust[:] = 0.0
        if self.wind.gust_std > 0:
            # start the gust process in its stationary distribution
            self.gust[:] = self._rng.standard_normal(3) * self.wind.gust_std
        self._noise = np.empty(0)
        self._k = 0
        self.wind_w[:] = self.wind.mean_w
        self.data.xfrc_applied[self.body] = 0.0

    def disturbance(self, t: float) -> np.ndarray:
        """Channel disturbance [d_z (m/s²), d_φ, d_θ, d_ψ (rad/s²)] at t, for the oracle."""
        d = np.zeros(4)
        disturbance_into(self.params, self.rows, float(t), d, 0)
        return d

    def apply(self, t: float) -> None:
        """Write the total external wrench at time ``t`` (called every physics step)."""
        if not self.active:
            return
        if self.has_gusts:
            if self._k >= len(self._noise) // 3:
                self._noise = self.draw_gust_block().ravel()
                self._k = 0
            gust_step(self.params, self.gust, self._noise, self._k)
            self._k += 1
        d = self.data
        apply_into(self.params, self.rows, float(t), self._xmat, d.qvel, self.gust, self._xfrc,
                   self.wind_w, self.dist_force_w, self.dist_torque_w)
