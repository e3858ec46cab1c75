"""Structured time profiles for faults and disturbances (never expressions).

In a scenario a profile is an inline table, e.g. ``{kind = "step", t0 = 12.0, value = 0.48}``,
``{kind = "ramp", t0 = 0.25, duration = 0.3, value = 0.32}``,
``{kind = "sine", t0 = 12.0, amplitude = 3.0, frequency_hz = 0.15}``.
All profiles are 0 before ``t0`` (and after ``t1`` when given).

Each profile is evaluated by one function, :func:`value_at`, compiled: the Python callback
calls it through ``Profile.__call__`` and the compiled callback (:mod:`uav_mj.fastpath`)
calls it on the same row of floats (:meth:`row`), so there is one implementation of each shape.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numba import njit

from uav_mj.config import convert, parse, rng
from uav_mj.errors import ConfigError

#: A profile as a row of floats, the form :func:`value_at` reads:
#: ``[owner, type, kind, t0, t1, value, duration, amplitude, frequency_hz, phase_rad, offset]``;
#: ``owner`` and ``type`` are the user's (a fault's actuator and kind, a disturbance's axis and
#: kind), ``kind`` is the shape's index in :data:`PROFILE_KINDS`.
ROW_N = 11
K_CONSTANT, K_STEP, K_RAMP, K_SINE = 0, 1, 2, 3


@njit(cache=True)
def value_at(r, o, t):
    """The value at time ``t`` of the profile in row ``r[o:o + ROW_N]``."""
    kind = r[o + 2]
    t0 = r[o + 3]
    t1 = r[o + 4]
    if kind <= K_STEP:  # constant, step: value on [t0, t1)
        return r[o + 5] if t0 <= t < t1 else 0.0
    if t < t0 or t >= t1:
        return 0.0
    if kind == K_RAMP:  # linear from 0 at t0 to value at t0 + duration, then held
        x = (t - t0) / r[o + 6]
        return r[o + 5] * (x if x < 1.0 else 1.0)
    # sine, with absolute time t in the phase, as seed 000 writes its biases (3 sin(0.3πt))
    return r[o + 10] + r[o + 7] * math.sin(2.0 * math.pi * r[o + 8] * t + r[o + 9])


class _Shape:
    """What every profile shares: its row and its value through :func:`value_at`."""

    def row(self, owner: float = 0.0, typ: float = 0.0) -> list[float]:
        """This profile as a row of :data:`ROW_N` floats (see :data:`ROW_N`)."""
        g = getattr
        return [owner, typ, float(_KIND_CODE[self.kind]), self.t0, self.t1,
                float(g(self, "value", 0.0)), float(g(self, "duration", 0.0)),
                float(g(self, "amplitude", 0.0)), float(g(self, "frequency_hz", 0.0)),
                float(g(self, "phase_rad", 0.0)), float(g(self, "offset", 0.0))]

    def __call__(self, t: float) -> float:
        r = self.__dict__.get("_row")
        if r is None:  # built once per (frozen) profile
            r = np.array(self.row())
            object.__setattr__(self, "_row", r)
        return value_at(r, 0, t)


@dataclass(frozen=True)
class Constant(_Shape):
    """``value`` from ``t0`` (default 0) on."""

    kind: Literal["constant"] = "constant"
    value: float = 0.0
    t0: float = field(default=0.0, metadata=rng(ge=0))
    t1: float = field(default=math.inf, metadata=rng(allow_inf=True, doc="s; inf: never ends"))


@dataclass(frozen=True)
class Step(_Shape):
    """Abrupt fault: 0 before ``t0``, ``value`` from ``t0`` until ``t1``."""

    kind: Literal["step"] = "step"
    t0: float = field(default=0.0, metadata=rng(ge=0))
    value: float = 0.0
    t1: float = field(default=math.inf, metadata=rng(allow_inf=True, doc="s; inf: never ends"))


@dataclass(frozen=True)
class Ramp(_Shape):
    """Gradual fault: linear from 0 at ``t0`` to ``value`` at ``t0 + duration``, then held."""

    kind: Literal["ramp"] = "ramp"
    t0: float = field(default=0.0, metadata=rng(ge=0))
    duration: float = field(default=1.0, metadata=rng(gt=0))
    value: float = 0.0
    t1: float = field(default=math.inf, metadata=rng(allow_inf=True, doc="s; inf: never ends"))


@dataclass(frozen=True)
class Sine(_Shape):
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


Profile = Constant | Step | Ramp | Sine
PROFILE_KINDS: dict[str, type] = {"constant": Constant, "step": Step, "ramp": Ramp, "sine": Sine}
_KIND_CODE = {"constant": K_CONSTANT, "step": K_STEP, "ramp": K_RAMP, "sine": K_SINE}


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
