"""Structured time profiles for faults and disturbances (never expressions).

In a scenario a profile is an inline table, e.g. ``{kind = "step", t0 = 12.0, value = 0.48}``,
``{kind = "ramp", t0 = 0.25, duration = 0.3, value = 0.32}``,
``{kind = "sine", t0 = 12.0, amplitude = 3.0, frequency_hz = 0.15}``.
All profiles are 0 before ``t0`` (and after ``t1`` when given).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal

from uav_mj.config import convert, parse, rng
from uav_mj.errors import ConfigError


@dataclass(frozen=True)
class Constant:
    """``value`` from ``t0`` (default 0) on."""

    kind: Literal["constant"] = "constant"
    value: float = 0.0
    t0: float = field(default=0.0, metadata=rng(ge=0))
    t1: float = field(default=math.inf, metadata=rng(allow_inf=True, doc="s; inf: never ends"))

    def __call__(self, t: float) -> float:
        return self.value if self.t0 <= t < self.t1 else 0.0


@dataclass(frozen=True)
class Step:
    """Abrupt fault: 0 before ``t0``, ``value`` from ``t0`` until ``t1``."""

    kind: Literal["step"] = "step"
    t0: float = field(default=0.0, metadata=rng(ge=0))
    value: float = 0.0
    t1: float = field(default=math.inf, metadata=rng(allow_inf=True, doc="s; inf: never ends"))

    def __call__(self, t: float) -> float:
        return self.value if self.t0 <= t < self.t1 else 0.0


@dataclass(frozen=True)
class Ramp:
    """Gradual fault: linear from 0 at ``t0`` to ``value`` at ``t0 + duration``, then held."""

    kind: Literal["ramp"] = "ramp"
    t0: float = field(default=0.0, metadata=rng(ge=0))
    duration: float = field(default=1.0, metadata=rng(gt=0))
    value: float = 0.0
    t1: float = field(default=math.inf, metadata=rng(allow_inf=True, doc="s; inf: never ends"))

    def __call__(self, t: float) -> float:
        if t < self.t0 or t >= self.t1:
            return 0.0
        x = (t - self.t0) / self.duration
        return self.value * (x if x < 1.0 else 1.0)


@dataclass(frozen=True)
class Sine:
    """``offset + amplitude · sin(2π frequency_hz · t + phase_rad)`` for t in [t0, t1).

    The phase uses absolute time t, as seed 000 writes its biases (e.g. 3 sin(0.3πt)).
    """

    kind: Literal["sine"] = "sine"
    t0: float = field(default=0.0, metadata=rng(ge=0))
    amplitude: float = 0.0
    frequency_hz: float = field(default=0.0, metadata=rng(ge=0))
    phase_rad: float = 0.0
    offset: float = 0.0
    t1: float = field(default=math.inf, metadata=rng(allow_inf=True, doc="s; inf: never ends"))

    def __call__(self, t: float) -> float:
        if t < self.t0 or t >= self.t1:
            return 0.0
        return self.offset + self.amplitude * math.sin(
            2.0 * math.pi * self.frequency_hz * t + self.phase_rad
        )


Profile = Constant | Step | Ramp | Sine
PROFILE_KINDS: dict[str, type] = {"constant": Constant, "step": Step, "ramp": Ramp, "sine": Sine}


def parse_profile(data: Any, *, source: str | None, key: str) -> Profile:
    """Parse an inline-table profile; the ``kind`` key picks the class."""
    if isinstance(data, int | float) and not isinstance(data, bool):
        # a bare number is a constant; finite, as every scenario float (uav_mj.config)
        return Constant(value=convert(float, data, key, source))
    if not isinstance(data, dict) or "kind" not in data:
        raise ConfigError(
            f"expected a profile table with kind = one of {', '.join(PROFILE_KINDS)}, got {data!r}",
            source=source,
            key=key,
        )
    kind = data["kind"]
    if kind not in PROFILE_KINDS:
        raise ConfigError(
            f"unknown profile kind {kind!r}; expected one of {', '.join(PROFILE_KINDS)}",
            source=source,
            key=f"{key}.kind",
        )
    prof = parse(PROFILE_KINDS[kind], data, source=source, prefix=key)
    if prof.t1 <= prof.t0:
        raise ConfigError(
            f"t1 must be later than t0 (t0 = {prof.t0}, t1 = {prof.t1})", source=source, key=key
        )
    return prof


def onset(p: Profile) -> float:
    """Time the profile first becomes active."""
    return p.t0
