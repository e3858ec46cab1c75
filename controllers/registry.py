"""Name → controller / observer class. Add one line here to register your own.

Entries are import paths, imported on first use, so a broken or optional controller does not
stop the others from loading.
"""

from __future__ import annotations

import importlib
from typing import Any

from uav_mj.errors import ConfigError

CONTROLLERS: dict[str, str] = {
    "pid": "controllers.pid:CascadedPID",
    "ftsmc": "controllers.ftsmc:FTSMC",
    "rgftsmc": "controllers.rgftsmc:RGFTSMC",
    "nftsmc": "controllers.nftsmc:NFTSMC",
    "rbf_smc": "controllers.rbf_smc:RBFSMC",
    "backstepping_smc": "controllers.backstepping:BacksteppingSMC",
    "template": "controllers.template:TemplateController",
}

OBSERVERS: dict[str, str] = {
    "ekf_bank": "controllers.observers.ekf_bank:EKFBank",
}


def _load(table: dict[str, str], name: str, what: str) -> Any:
    if name not in table:
        raise ConfigError(
            f"unknown {what} {name!r}; expected one of {', '.join(sorted(table))}", key=what
        )
    module, _, attr = table[name].partition(":")
    try:
        return getattr(importlib.import_module(module), attr)
    except (ImportError, AttributeError) as exc:  # pragma: no cover - message path
        raise ConfigError(f"{what} {name!r} ({table[name]}) cannot be loaded: {exc}") from exc


def controller_class(name: str) -> Any:
    """The controller class registered as ``name``."""
    return _load(CONTROLLERS, name, "controller")


def observer_class(name: str) -> Any:
    """The observer class registered as ``name``."""
    return _load(OBSERVERS, name, "observer")


def available_controllers() -> list[str]:
    """Names whose module imports (used by ``uav-mj list``)."""
    out = []
    for name in sorted(CONTROLLERS):
        try:
            controller_class(name)
        except ConfigError:
            continue
        out.append(name)
    return out
