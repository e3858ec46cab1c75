"""Validation of nested TOML tables into frozen dataclasses.

One generic parser serves scenarios, campaigns and controller gains: unknown keys, wrong types
and out-of-range values are errors that name the file, the dotted key, what was expected and what
was received. Ranges come from field metadata: ``field(default=..., metadata=rng(gt=0))``.
Nothing is ever evaluated as code.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from typing import Any, Literal, get_args, get_origin

from uav_mj.errors import ConfigError


def rng(
    *,
    gt: float | None = None,
    ge: float | None = None,
    lt: float | None = None,
    le: float | None = None,
    length: int | None = None,
    odd: bool = False,
    doc: str = "",
) -> dict[str, Any]:
    """Field metadata describing the valid range of a value (element-wise for tuples)."""
    return {"gt": gt, "ge": ge, "lt": lt, "le": le, "length": length, "odd": odd, "doc": doc}


def _describe(tp: Any) -> str:
    origin = get_origin(tp)
    if origin is Literal:
        return "one of " + ", ".join(repr(a) for a in get_args(tp))
    if origin in (types.UnionType, typing.Union):
        return " or ".join(_describe(a) for a in get_args(tp))
    if origin is tuple:
        args = get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return f"an array of {_describe(args[0])}"
        return f"an array of {len(args)} × {_describe(args[0])}"
    if tp is type(None):
        return "nothing"
    if dataclasses.is_dataclass(tp):
        return "a table"
    return {float: "a number", int: "an integer", str: "a string", bool: "true or false"}.get(
        tp, getattr(tp, "__name__", str(tp))
    )


def _check_range(value: Any, meta: dict[str, Any], key: str, source: str | None) -> None:
    if not meta:
        return
    n = meta.get("length")
    if n is not None and isinstance(value, tuple) and len(value) != n:
        raise ConfigError(
            f"expected {n} values, got {len(value)}: {list(value)}", source=source, key=key
        )
    items = value if isinstance(value, tuple) else (value,)
    for v in items:
        if not isinstance(v, int | float) or isinstance(v, bool):
            continue
        bad = (
            (meta.get("gt") is not None and not v > meta["gt"])
            or (meta.get("ge") is not None and not v >= meta["ge"])
            or (meta.get("lt") is not None and not v < meta["lt"])
            or (meta.get("le") is not None and not v <= meta["le"])
            or not math.isfinite(v)
        )
        if bad:
            parts = []
            for op, sym in (("gt", ">"), ("ge", "≥"), ("lt", "<"), ("le", "≤")):
                if meta.get(op) is not None:
                    parts.append(f"{sym} {meta[op]}")
            rng_txt = " and ".join(parts) if parts else "finite"
            raise ConfigError(f"expected a value {rng_txt}, got {v!r}", source=source, key=key)
        if meta.get("odd") and (int(v) != v or int(v) % 2 == 0):
            raise ConfigError(f"expected a positive odd integer, got {v!r}", source=source, key=key)


def convert(tp: Any, value: Any, key: str, source: str | None) -> Any:
    """Convert a TOML value to the annotated type ``tp`` or raise :class:`ConfigError`."""
    origin = get_origin(tp)
    if tp is Any:
        return value
    if origin is Literal:
        if value not in get_args(tp):
            raise ConfigError(f"expected {_describe(tp)}, got {value!r}", source=source, key=key)
        return value
    if origin in (types.UnionType, typing.Union):
        errors = []
        for arg in get_args(tp):
            if arg is type(None) and value is None:
                return None
            try:
                return convert(arg, value, key, source)
            except ConfigError as exc:
                errors.append(exc)
        raise ConfigError(f"expected {_describe(tp)}, got {value!r}", source=source, key=key)
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise ConfigError(f"expected {_describe(tp)}, got {value!r}", source=source, key=key)
        args = get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(convert(args[0], v, f"{key}[{i}]", source) for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(
                f"expected {_describe(tp)}, got {len(value)} values: {value!r}",
                source=source,
                key=key,
            )
        pairs = enumerate(zip(args, value, strict=True))
        return tuple(convert(a, v, f"{key}[{i}]", source) for i, (a, v) in pairs)
    if origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"expected a table, got {value!r}", source=source, key=key)
        return dict(value)
    if dataclasses.is_dataclass(tp):
        return parse(tp, value, source=source, prefix=key)
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"expected a number, got {value!r}", source=source, key=key)
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"expected an integer, got {value!r}", source=source, key=key)
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"expected true or false, got {value!r}", source=source, key=key)
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"expected a string, got {value!r}", source=source, key=key)
        return value
    raise TypeError(f"unsupported annotation {tp!r} for {key}")  # programming error


def parse(cls: type, data: Any, *, source: str | None = None, prefix: str = "") -> Any:
    """Build dataclass ``cls`` from a TOML table, rejecting unknown keys.

    A dataclass may define ``__post_parse__(self, source, prefix)`` for checks across fields.
    """
    if not isinstance(data, dict):
        raise ConfigError(f"expected a table, got {data!r}", source=source, key=prefix or None)
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        where = f"{prefix}.{unknown[0]}" if prefix else unknown[0]
        raise ConfigError(
            f"unknown key {unknown[0]!r}; expected one of {', '.join(sorted(fields))}",
            source=source,
            key=where,
        )
    kwargs = {}
    for name, f in fields.items():
        key = f"{prefix}.{name}" if prefix else name
        if name not in data:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise ConfigError(
                    f"missing required key (expected {_describe(hints[name])})",
                    source=source,
                    key=key,
                )
            continue
        value = convert(hints[name], data[name], key, source)
        _check_range(value, dict(f.metadata), key, source)
        kwargs[name] = value
    obj = cls(**kwargs)
    post = getattr(obj, "__post_parse__", None)
    if post is not None:
        post(source, prefix)
    return obj


def to_dict(obj: Any) -> Any:
    """Dataclass → plain TOML-serialisable structure (tuples → lists, None dropped)."""
    if dataclasses.is_dataclass(obj):
        out = {}
        for f in dataclasses.fields(obj):
            v = to_dict(getattr(obj, f.name))
            if v is not None:
                out[f.name] = v
        return out
    if isinstance(obj, tuple | list):
        return [to_dict(v) for v in obj]
    if isinstance(obj, dict):
        return {k: to_dict(v) for k, v in obj.items() if v is not None}
    return obj
