"""Name → controller / observer class, without editing the package.

A scenario's ``controller.name`` (and ``observer.name``) is either

* a **registered name**: an entry point of the group ``uav_mj.controllers``
  (``uav_mj.observers``) declared by any installed package; uav-mj declares its own laws the
  same way (``pyproject.toml``), so a researcher's package registers exactly as the shipped
  controllers do::

      [project.entry-points."uav_mj.controllers"]
      my_law = "my_pkg.my_law:MyController"

* or an **import path** ``"module:Class"`` (``"my_pkg.my_law:MyController"``), for a file on
  ``sys.path`` that is not packaged at all.

Entries are imported on first use, so a broken or optional law does not stop the others from
loading. The core never imports the ``controllers`` package itself.
"""

from __future__ import annotations

import functools
import importlib
from importlib.metadata import entry_points
from typing import Any

from uav_mj.errors import ConfigError

GROUPS = {"controller": "uav_mj.controllers", "observer": "uav_mj.observers"}


@functools.cache
def registered(what: str) -> dict[str, str]:
    """``name -> "module:Class"`` of every installed entry point of ``what``'s group."""
    eps = entry_points(group=GROUPS[what])
    table: dict[str, str] = {}
    for ep in sorted(eps, key=lambda e: e.name):
        table.setdefault(ep.name, ep.value)
    return table


def _import(path: str, what: str, name: str) -> Any:
    module, sep, attr = path.partition(":")
    if not sep or not module or not attr:
        raise ConfigError(f"{what} {name!r}: expected a registered name or 'module:Class', "
                          f"got {path!r}", key=what)
    try:
        obj: Any = importlib.import_module(module)
        for part in attr.split("."):
            obj = getattr(obj, part)
    except (ImportError, AttributeError) as exc:
        raise ConfigError(f"{what} {name!r} ({path}) cannot be loaded: "
                          f"{type(exc).__name__}: {exc}", key=what) from exc
    if not isinstance(obj, type):
        raise ConfigError(f"{what} {name!r} ({path}) is not a class", key=what)
    return obj


def load(what: str, name: str) -> Any:
    """The class that ``name`` (registered name or ``module:Class``) stands for."""
    table = registered(what)
    if name in table:
        return _import(table[name], what, name)
    if ":" in name:
        return _import(name, what, name)
    known = ", ".join(sorted(table)) or "none (is uav-mj installed? pip install -e .)"
    raise ConfigError(f"unknown {what} {name!r}; expected one of {known}, or 'module:Class'",
                      key=what)


def controller_class(name: str) -> Any:
    """The controller class ``name`` stands for."""
    return load("controller", name)


def observer_class(name: str) -> Any:
    """The observer class ``name`` stands for."""
    return load("observer", name)


def available(what: str) -> list[tuple[str, str, Any]]:
    """``(name, "module:Class", class or the error text)`` of every registered entry."""
    out = []
    for name, path in registered(what).items():
        try:
            out.append((name, path, load(what, name)))
        except ConfigError as exc:
            out.append((name, path, str(exc)))
    return out
