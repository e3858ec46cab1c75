"""The ``[axes]`` table: parse and check each axis, and draw the levels of a random one.

Every random axis draws from its own generator, keyed by the campaign seed and the axis name
(:func:`_axis_rng`), so adding or removing an axis leaves the draws of the others unchanged.
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from uav_mj.campaign.schema import AxisSpec, _flatten, _q
from uav_mj.config import parse
from uav_mj.errors import ConfigError


@dataclass
class _Axis:
    key: str
    spec: AxisSpec
    where: str
    levels: list[Any] = field(default_factory=list)


def _is_axis_table(v: dict) -> bool:
    return "values" in v or "random" in v


def _parse_axes(raw: dict[str, Any], source: str) -> list[_Axis]:
    axes = []
    for key, v in _flatten(raw, stop=_is_axis_table).items():
        where = f"axes.{_q(key)}"
        if isinstance(v, list):
            v = {"values": v}
        if not isinstance(v, dict):
            raise ConfigError(
                f"an axis needs values = [...] or random = ...; got {v!r} (a value every flight "
                "shares belongs in [set])",
                source=source,
                key=where,
            )
        spec = parse(AxisSpec, v, source=source, prefix=where)
        _check_axis(spec, source, where)
        axes.append(_Axis(key=key, spec=spec, where=where))
    return axes


def _check_axis(s: AxisSpec, source: str, where: str) -> None:
    def bad(msg: str, sub: str | None = None) -> ConfigError:
        return ConfigError(msg, source=source, key=f"{where}.{sub}" if sub else where)

    if s.random is None:
        if s.values is None:
            raise bad("an axis needs values = [...] (a grid) or random = ... (draws)")
        if not s.values:
            raise bad("values is empty: an axis needs at least one value", "values")
        for name in ("low", "high", "mean", "std", "n", "decimals"):
            if getattr(s, name) is not None:
                raise bad(f"{name} only applies to random axes (random = ...)", name)
        if s.per_flight:
            raise bad("per_flight only applies to random axes", "per_flight")
        return
    if s.random == "choice":
        if not s.values:
            raise bad("random = 'choice' draws from values = [...]: give at least one", "values")
    elif s.values is not None:
        raise bad(f"values does not go with random = {s.random!r}", "values")
    if s.random in ("uniform", "loguniform", "integers"):
        for name in ("low", "high"):
            if getattr(s, name) is None:
                raise bad(f"random = {s.random!r} needs low and high", name)
        if s.random == "integers":
            for name in ("low", "high"):
                if getattr(s, name) != int(getattr(s, name)):
                    raise bad(
                        f"random = 'integers' needs integer bounds, got {getattr(s, name)}", name
                    )
            if s.low > s.high:
                raise bad(f"bad range: low = {s.low:g} > high = {s.high:g}", "low")
        elif not s.low < s.high:
            raise bad(f"bad range: low = {s.low:g} must be < high = {s.high:g}", "low")
        if s.random == "loguniform" and s.low <= 0:
            raise bad(f"random = 'loguniform' needs low > 0, got {s.low:g}", "low")
    if s.random == "normal":
        for name in ("mean", "std"):
            if getattr(s, name) is None:
                raise bad("random = 'normal' needs mean and std", name)
    if s.random != "normal":
        for name in ("mean", "std"):
            if getattr(s, name) is not None:
                raise bad(f"{name} only applies to random = 'normal'", name)
    if s.random in ("normal", "choice"):
        for name in ("low", "high"):
            if getattr(s, name) is not None:
                raise bad(f"{name} does not go with random = {s.random!r}", name)
    if (s.n is None) == (not s.per_flight):
        raise bad(
            "a random axis needs n = <draws> (levels crossed with the other axes) or "
            "per_flight = true (a fresh draw for every flight), not both"
        )
    if s.per_flight and s.zip is not None:
        raise bad("a per_flight axis cannot be zipped", "zip")


def _draw(s: AxisSpec, gen: np.random.Generator, size: int) -> list[Any]:
    if s.random == "uniform":
        x = gen.uniform(s.low, s.high, size)
    elif s.random == "loguniform":
        x = np.exp(gen.uniform(math.log(s.low), math.log(s.high), size))
    elif s.random == "normal":
        x = gen.normal(s.mean, s.std, size)
    elif s.random == "integers":
        return [int(v) for v in gen.integers(int(s.low), int(s.high), size, endpoint=True)]
    else:  # choice
        return [s.values[int(i)] for i in gen.integers(0, len(s.values), size)]
    if s.decimals is not None:
        x = np.round(x, s.decimals)
    return [float(v) for v in x]


def _axis_rng(seed: int, key: str) -> np.random.Generator:
    # one stream per axis, keyed by its name: adding or removing an axis leaves the others' draws
    return np.random.default_rng([seed, zlib.crc32(key.encode())])
