"""Validation of nested TOML tables into frozen dataclasses.

One generic parser serves scenarios, campaigns and controller gains: unknown keys, wrong types
and out-of-range values are errors that name the file, the dotted key, what was expected and what
was received. Ranges come from field metadata: ``field(default=..., metadata=rng(gt=0))``.
Every number read into a ``float`` is finite (TOML has ``nan`` and ``inf``, and a NaN slips
through every ``<``/``>`` range test), unless its field says ``rng(allow_inf=True)``: then +inf
is allowed too ("never"), NaN never. Nothing is ever evaluated as code.

:func:`read_toml` (:func:`read_text`) is the one way a file the user names is read: a missing
file, a folder, a device, an unreadable, binary or non-UTF-8 file is a :class:`ConfigError`
naming it.
"""

from __future__ import annotations

import dataclasses
import math
import stat
import tomllib
import types
import typing
from pathlib import Path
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
    allow_inf: bool = False,
    doc: str = "",
) -> dict[str, Any]:
    """Field metadata describing the valid range of a value (element-wise for tuples).

    ``allow_inf``: +inf is a valid value of this float (e.g. a profile's end time ``t1``);
    without it every float must be finite.
    """
    return {
        "gt": gt, "ge": ge, "lt": lt, "le": le, "length": length, "odd": odd,
        "allow_inf": allow_inf, "doc": doc,
    }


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
        inf_ok = bool(meta.get("allow_inf")) and v == math.inf
        bad = (
            (meta.get("gt") is not None and not v > meta["gt"])
            or (meta.get("ge") is not None and not v >= meta["ge"])
            or (meta.get("lt") is not None and not v < meta["lt"])
            or (meta.get("le") is not None and not inf_ok and not v <= meta["le"])
            or (not math.isfinite(v) and not inf_ok)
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


def _finite_float(value: Any, key: str, source: str | None, allow_inf: bool) -> float:
    """``float(value)``, which must be finite (or +inf where the key allows it).

    The one place every scenario, campaign and gain float passes: TOML's ``nan`` would pass any
    range test (every comparison with NaN is false) and blow the flight up at run time.
    """
    expected = "a finite number or inf" if allow_inf else "a finite number"
    try:
        x = float(value)
    except OverflowError:  # an integer beyond the float range
        raise ConfigError(f"expected {expected}, got {value!r}", source=source, key=key) from None
    if not math.isfinite(x) and not (allow_inf and x == math.inf):
        raise ConfigError(f"expected {expected}, got {value!r}", source=source, key=key)
    return x


def convert(
    tp: Any, value: Any, key: str, source: str | None, *, allow_inf: bool = False
) -> Any:
    """Convert a TOML value to the annotated type ``tp`` or raise :class:`ConfigError`.

    Floats must be finite; ``allow_inf`` (from the field's :func:`rng`) also admits +inf.
    """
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
                return convert(arg, value, key, source, allow_inf=allow_inf)
            except ConfigError as exc:
                errors.append(exc)
        raise ConfigError(f"expected {_describe(tp)}, got {value!r}", source=source, key=key)
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise ConfigError(f"expected {_describe(tp)}, got {value!r}", source=source, key=key)
        args = get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(
                convert(args[0], v, f"{key}[{i}]", source, allow_inf=allow_inf)
                for i, v in enumerate(value)
            )
        if len(value) != len(args):
            raise ConfigError(
                f"expected {_describe(tp)}, got {len(value)} values: {value!r}",
                source=source,
                key=key,
            )
        pairs = enumerate(zip(args, value, strict=True))
        return tuple(
            convert(a, v, f"{key}[{i}]", source, allow_inf=allow_inf) for i, (a, v) in pairs
        )
    if origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"expected a table, got {value!r}", source=source, key=key)
        return dict(value)
    if dataclasses.is_dataclass(tp):
        return parse(tp, value, source=source, prefix=key)
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"expected a number, got {value!r}", source=source, key=key)
        return _finite_float(value, key, source, allow_inf)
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
        allow_inf = bool(f.metadata.get("allow_inf"))
        value = convert(hints[name], data[name], key, source, allow_inf=allow_inf)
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


#: Larger than any scenario or campaign file: refuse before reading a big binary into memory.
MAX_CONFIG_BYTES = 16 * 1024 * 1024


def read_text(path: str | Path, *, what: str = "scenario file") -> str:
    """The text of the file ``path`` the user named, or a :class:`ConfigError`.

    Every way the path can be something other than a text file is one error naming the file:
    missing, a folder, a device, unreadable, too large, or not UTF-8 (a binary file). ``what``
    names the kind of file in the messages.
    """
    p = Path(path)
    src = str(p)
    try:
        st = p.stat()
    except FileNotFoundError:
        raise ConfigError(f"{what} not found: {p}") from None
    except OSError as exc:  # e.g. a path through a file, a permission, a loop of links
        raise ConfigError(f"cannot open the {what}: {exc.strerror}", source=src) from None
    if stat.S_ISDIR(st.st_mode):
        raise ConfigError(f"expected a {what} (TOML text), got a folder", source=src)
    if not (stat.S_ISREG(st.st_mode) or stat.S_ISFIFO(st.st_mode)):
        # /dev/zero and the like would never end; a pipe (<(...)) does
        raise ConfigError(f"expected a {what} (TOML text), got a device or socket", source=src)
    if st.st_size > MAX_CONFIG_BYTES:
        raise ConfigError(
            f"expected a {what} (TOML text), got {st.st_size / 1e6:.0f} MB", source=src
        )
    try:
        with open(p, "rb") as fh:
            raw = fh.read(MAX_CONFIG_BYTES + 1)
    except OSError as exc:
        raise ConfigError(f"cannot read the {what}: {exc.strerror}", source=src) from None
    if len(raw) > MAX_CONFIG_BYTES:
        raise ConfigError(f"expected a {what} (TOML text), got more than 16 MB", source=src)
    try:
        # utf-8-sig: a byte-order mark some editors write is not an error
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ConfigError(
            f"not a UTF-8 text file (byte 0x{raw[exc.start]:02x} at offset {exc.start}); "
            f"expected a {what} in TOML",
            source=src,
        ) from None


def read_toml(path: str | Path, *, what: str = "scenario file") -> dict[str, Any]:
    """Read (:func:`read_text`) and parse the TOML file ``path``, or a :class:`ConfigError`."""
    text = read_text(path, what=what)
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"not valid TOML: {one_line(str(exc))}", source=str(path)) from None


def one_line(text: str) -> str:
    """``text`` with its line breaks folded into spaces: every error is one line."""
    return " ".join(text.split("\n")) if "\n" in text else text


def bare_message(exc: ConfigError) -> str:
    """The message of a :class:`ConfigError` without its ``source: [key]`` prefix."""
    text = str(exc)
    if exc.source and text.startswith(f"{exc.source}: "):
        text = text[len(exc.source) + 2 :]
    if exc.key and text.startswith(f"[{exc.key}] "):
        text = text[len(exc.key) + 3 :]
    return text


def located(exc: ConfigError, source: str | None, key: str | None = None) -> ConfigError:
    """``exc`` naming ``source`` (and ``key``) where it names none: components that check their
    own tables (sensors, registry, renderer) do not know which file they came from."""
    if (exc.source or source is None) and (exc.key or key is None):
        return exc
    return ConfigError(bare_message(exc), source=exc.source or source, key=exc.key or key)
