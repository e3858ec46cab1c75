"""Exception hierarchy of uav-mj.

Every error a user can cause derives from :class:`UavMjError`, and mixes in the matching
built-in (``ValueError``, ``RuntimeError``) so generic ``except`` clauses still work.
"""

from __future__ import annotations


class UavMjError(Exception):
    """Base class of every error raised by uav-mj."""


class ConfigError(UavMjError, ValueError):
    """A scenario, campaign, CLI flag or model name is invalid.

    The message names the file, the key, what was expected and what was received.
    """

    def __init__(self, message: str, *, source: str | None = None, key: str | None = None):
        self.source = source
        self.key = key
        where = ""
        if source:
            where += f"{source}: "
        if key:
            where += f"[{key}] "
        super().__init__(f"{where}{message}")


class DivergenceError(UavMjError, RuntimeError):
    """The flight blew up numerically (NaN state, MuJoCo instability warning).

    Raised from inside the flight loop; the simulation catches it, writes everything logged
    up to ``t`` and reports the reason.
    """

    def __init__(self, reason: str, t: float):
        self.reason = reason
        self.t = t
        super().__init__(f"flight diverged at t = {t:.4f} s: {reason}")
