"""Reference trajectories with analytic velocity and acceleration.

``hover``: hold ``pos_w``/``yaw``. ``step``: jump from ``start_w`` to ``pos_w`` (and yaw) at
``t0`` (seed 002's set-point, velocity and acceleration zero). ``helix``: seed 000's
``P_r = [cx + r cos ωt, cy + r sin ωt, z0 + v_z t]`` (defaults give ``[cos t, sin t + 2, 5 + t]``).
``waypoints``: minimum-jerk segments between ``[x, y, z, yaw]`` points, each ``segment_s`` long.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from uav_mj.config import rng
from uav_mj.errors import ConfigError
from uav_mj.types import ReferenceSample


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


class Reference:
    """Evaluates a :class:`ReferenceSpec`; ``sample(t, out)`` fills ``out`` in place."""

    def __init__(self, spec: ReferenceSpec):
        self.spec = spec
        self.sample = {
            "hover": self._hover,
            "step": self._step,
            "helix": self._helix,
            "waypoints": self._waypoints,
        }[spec.kind]
        if spec.kind == "waypoints":
            first = (*spec.start_w, spec.start_yaw)
            self._pts = np.array([first, *spec.points], dtype=float)

    def __call__(self, t: float) -> ReferenceSample:
        out = ReferenceSample()
        self.sample(t, out)
        return out

    def _hover(self, t: float, out: ReferenceSample) -> None:
        out.pos_w[:] = self.spec.pos_w
        out.vel_w[:] = 0.0
        out.acc_w[:] = 0.0
        out.yaw, out.yaw_rate, out.yaw_acc = self.spec.yaw, 0.0, 0.0

    def _step(self, t: float, out: ReferenceSample) -> None:
        s = self.spec
        after = t >= s.t0
        out.pos_w[:] = s.pos_w if after else s.start_w
        out.vel_w[:] = 0.0
        out.acc_w[:] = 0.0
        out.yaw, out.yaw_rate, out.yaw_acc = (s.yaw if after else s.start_yaw), 0.0, 0.0

    def _helix(self, t: float, out: ReferenceSample) -> None:
        s = self.spec
        w, r = s.omega, s.radius
        c, si = math.cos(w * t), math.sin(w * t)
        cx, cy, cz = s.center_w
        out.pos_w[0], out.pos_w[1], out.pos_w[2] = cx + r * c, cy + r * si, cz + s.climb_rate * t
        out.vel_w[0], out.vel_w[1], out.vel_w[2] = -r * w * si, r * w * c, s.climb_rate
        out.acc_w[0], out.acc_w[1], out.acc_w[2] = -r * w * w * c, -r * w * w * si, 0.0
        out.yaw, out.yaw_rate, out.yaw_acc = s.yaw, 0.0, 0.0

    def _waypoints(self, t: float, out: ReferenceSample) -> None:
        s = self.spec
        T = s.segment_s
        k = int(t // T)
        if k >= len(self._pts) - 1:
            p = self._pts[-1]
            out.pos_w[:] = p[:3]
            out.vel_w[:] = 0.0
            out.acc_w[:] = 0.0
            out.yaw, out.yaw_rate, out.yaw_acc = float(p[3]), 0.0, 0.0
            return
        a, b = self._pts[k], self._pts[k + 1]
        x = (t - k * T) / T
        # minimum-jerk blend 10x³ − 15x⁴ + 6x⁵ and its derivatives
        h = x * x * x * (10 - 15 * x + 6 * x * x)
        hd = 30 * x * x * (1 - x) ** 2 / T
        hdd = 60 * x * (1 - x) * (1 - 2 * x) / (T * T)
        d = b - a
        out.pos_w[:] = a[:3] + h * d[:3]
        out.vel_w[:] = hd * d[:3]
        out.acc_w[:] = hdd * d[:3]
        out.yaw = float(a[3] + h * d[3])
        out.yaw_rate = float(hd * d[3])
        out.yaw_acc = float(hdd * d[3])
