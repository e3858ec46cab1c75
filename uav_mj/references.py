"""Reference trajectories with analytic velocity and acceleration.

``hover``: hold ``pos_w``/``yaw``. ``step``: jump from ``start_w`` to ``pos_w`` (and yaw) at
``t0`` (seed 002's set-point, velocity and acceleration zero). ``helix``: seed 000's
``P_r = [cx + r cos ωt, cy + r sin ωt, z0 + v_z t]`` (defaults give ``[cos t, sin t + 2, 5 + t]``).
``waypoints``: minimum-jerk segments between ``[x, y, z, yaw]`` points, each ``segment_s`` long.

Written once: :func:`sample_into` is the law, a numba function over the packed parameters
(:meth:`Reference.pack`); :meth:`Reference.sample` (the Python callback) and the compiled
callback (:mod:`uav_mj.fastpath`) both call it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numba import njit

from uav_mj.config import rng
from uav_mj.control import layout as lay
from uav_mj.errors import ConfigError
from uav_mj.types import ReferenceSample

#: reference kind → the code :func:`sample_into` reads at ``P[RP_KIND]``
KIND = {"hover": 0, "step": 1, "helix": 2, "waypoints": 3}

# layout of the packed parameters P (float64)
(RP_KIND, RP_POS, RP_YAW, RP_START, RP_START_YAW, RP_T0, RP_CENTER, RP_RADIUS, RP_OMEGA,
 RP_CLIMB, RP_SEG) = 0, 1, 4, 5, 8, 9, 10, 13, 14, 15, 16
REFP_N = 17


@dataclass(frozen=True)
class ReferenceSpec:
    kind: Literal["hover", "step", "helix", "waypoints"] = "hover"
    pos_w: tuple[float, float, float] = (0.0, 0.0, 1.0)
    yaw: float = 0.0
    start_w: tuple[float, float, float] = (0.0, 0.0, 0.0)
    start_yaw: float = 0.0
    t0: float = field(default=0.0, metadata=rng(ge=0))
    center_w: tuple[float, float, float] = (0.0, 2.0, 5.0)
    radius: float = field(default=1.0, metadata=rng(ge=0))
    omega: float = 1.0
    climb_rate: float = 1.0
    points: tuple[tuple[float, float, float, float], ...] = ()
    segment_s: float = field(default=2.0, metadata=rng(gt=0))

    def __post_parse__(self, source: str | None, prefix: str) -> None:
        if self.kind == "waypoints" and len(self.points) < 1:
            raise ConfigError(
                "kind = 'waypoints' needs at least one [x, y, z, yaw] point",
                source=source,
                key=f"{prefix}.points",
            )


@njit(cache=True)
def sample_into(P, pts, t, out):
    """The reference at ``t`` into ``out`` (layout :data:`uav_mj.control.layout` ``R_*``).

    ``P`` is :meth:`Reference.pack`'s parameter vector, ``pts`` the waypoints as a flat
    ``[x, y, z, yaw] × n`` array (starting point first; unused by the other kinds).
    """
    kind = int(P[RP_KIND])
    for c in range(lay.REF_N):
        out[c] = 0.0
    if kind == 0:  # hover: hold pos_w, yaw
        for c in range(3):
            out[lay.R_POS + c] = P[RP_POS + c]
        out[lay.R_YAW] = P[RP_YAW]
    elif kind == 1:  # step: start_w until t0, then pos_w (seed 002's set-point)
        after = t >= P[RP_T0]
        for c in range(3):
            out[lay.R_POS + c] = P[RP_POS + c] if after else P[RP_START + c]
        out[lay.R_YAW] = P[RP_YAW] if after else P[RP_START_YAW]
    elif kind == 2:
        # helix, seed 000: P_r = [cx + r cos ωt, cy + r sin ωt, z0 + v_z t] and its derivatives
        w = P[RP_OMEGA]
        r = P[RP_RADIUS]
        c_ = math.cos(w * t)
        si = math.sin(w * t)
        out[lay.R_POS] = P[RP_CENTER] + r * c_
        out[lay.R_POS + 1] = P[RP_CENTER + 1] + r * si
        out[lay.R_POS + 2] = P[RP_CENTER + 2] + P[RP_CLIMB] * t
        out[lay.R_VEL] = -r * w * si
        out[lay.R_VEL + 1] = r * w * c_
        out[lay.R_VEL + 2] = P[RP_CLIMB]
        out[lay.R_ACC] = -r * w * w * c_
        out[lay.R_ACC + 1] = -r * w * w * si
        out[lay.R_YAW] = P[RP_YAW]
    else:
        # waypoints: minimum-jerk segments, h(x) = 10x³ − 15x⁴ + 6x⁵ with x = (t − kT)/T
        T = P[RP_SEG]
        k = int(t // T)
        npts = pts.size // 4
        if k >= npts - 1:  # past the last point: hold it
            for c in range(3):
                out[lay.R_POS + c] = pts[4 * (npts - 1) + c]
            out[lay.R_YAW] = pts[4 * (npts - 1) + 3]
            return
        x = (t - k * T) / T
        h = x * x * x * (10 - 15 * x + 6 * x * x)
        hd = 30 * x * x * (1 - x) ** 2 / T
        hdd = 60 * x * (1 - x) * (1 - 2 * x) / (T * T)
        for c in range(4):
            a = pts[4 * k + c]
            d = pts[4 * (k + 1) + c] - a
            if c < 3:
                out[lay.R_POS + c] = a + h * d
                out[lay.R_VEL + c] = hd * d
                out[lay.R_ACC + c] = hdd * d
            else:
                out[lay.R_YAW] = a + h * d
                out[lay.R_YAW_RATE] = hd * d
                out[lay.R_YAW_ACC] = hdd * d


class Reference:
    """Evaluates a :class:`ReferenceSpec`; ``sample(t, out)`` fills ``out`` in place."""

    def __init__(self, spec: ReferenceSpec):
        self.spec = spec
        self.params, self.points = self.pack()
        self._buf = np.zeros(lay.REF_N)

    def pack(self) -> tuple[np.ndarray, np.ndarray]:
        """The arrays :func:`sample_into` reads: parameters ``P`` (``RP_*``) and the flat
        waypoint table (start point first; one dummy point for the other kinds)."""
        s = self.spec
        P = np.zeros(REFP_N)
        P[RP_KIND] = KIND[s.kind]
        P[RP_POS:RP_POS + 3] = s.pos_w
        P[RP_YAW] = s.yaw
        P[RP_START:RP_START + 3] = s.start_w
        P[RP_START_YAW] = s.start_yaw
        P[RP_T0] = s.t0
        P[RP_CENTER:RP_CENTER + 3] = s.center_w
        P[RP_RADIUS], P[RP_OMEGA], P[RP_CLIMB] = s.radius, s.omega, s.climb_rate
        P[RP_SEG] = s.segment_s
        if s.kind == "waypoints":
            first = (*s.start_w, s.start_yaw)
            pts = np.array([first, *s.points], dtype=float).ravel()
        else:
            pts = np.zeros(4)
        return P, pts

    @property
    def buffer(self) -> np.ndarray:
        """The latest sample taken by :meth:`sample`, layout ``R_*`` (what the recorder reads)."""
        return self._buf

    def __call__(self, t: float) -> ReferenceSample:
        out = ReferenceSample()
        self.sample(t, out)
        return out

    def sample(self, t: float, out: ReferenceSample) -> None:
        """The reference at ``t`` into ``out`` (:func:`sample_into`)."""
        b = self._buf
        sample_into(self.params, self.points, float(t), b)
        out.pos_w[:] = b[lay.R_POS:lay.R_POS + 3]
        out.vel_w[:] = b[lay.R_VEL:lay.R_VEL + 3]
        out.acc_w[:] = b[lay.R_ACC:lay.R_ACC + 3]
        yaw, yaw_rate, yaw_acc = b[lay.R_YAW:lay.R_YAW + 3].tolist()
        out.yaw, out.yaw_rate, out.yaw_acc = yaw, yaw_rate, yaw_acc
