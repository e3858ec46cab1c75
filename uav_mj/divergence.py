"""What counts as a numerical blow-up: declared and checked once, by both control callbacks.

A flight stops (exit status 3, everything logged so far written) at the first control tick
where MuJoCo raised one of :data:`BAD_WARNINGS` (its instability warnings), the state holds a
NaN, or a generalised velocity exceeds :data:`VEL_LIMIT`; or where the controller returned a
non-finite command (checked before it reaches MuJoCo).

:func:`check_state` and :func:`command_finite` are the checks (numba functions: the Python
callback, ``Simulation._callback``, and the compiled one, :mod:`uav_mj.fastpath`, call them),
:func:`describe` the one wording of what they found.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
from numba import njit

#: MuJoCo's warnings that mean the integration has blown up (not merely a full contact buffer).
BAD_WARNINGS = (
    mujoco.mjtWarning.mjWARN_BADQPOS,
    mujoco.mjtWarning.mjWARN_BADQVEL,
    mujoco.mjtWarning.mjWARN_BADQACC,
    mujoco.mjtWarning.mjWARN_BADCTRL,
)
#: The same, as the int64 indices :func:`check_state` reads.
BAD_WARNING_IDS = np.array([int(w) for w in BAD_WARNINGS], dtype=np.int64)
#: |qvel| beyond this (m/s or rad/s) is a numerical blow-up, not a flight.
VEL_LIMIT = 1.0e4

#: What a check found: 0 nothing; a bad warning is ``WARNING + 16 k`` (k its index in
#: :data:`BAD_WARNINGS`).
OK, COMMAND, WARNING, NAN_VEL, BEYOND_LIMIT = 0, 1, 2, 3, 4


@njit(cache=True)
def check_state(warn, stride, bad, qvel, lim):
    """The state check of a control tick: the first of the ``bad`` warnings whose count
    ``warn[stride · w]`` is non-zero, else a non-finite velocity, else a component of
    ``qvel[0:6]`` beyond ``lim``; :data:`OK` when none."""
    for k in range(bad.size):
        if warn[stride * bad[k]] != 0:
            return WARNING + 16 * k
    tot = qvel[0] + qvel[1] + qvel[2] + qvel[3] + qvel[4] + qvel[5]
    if not math.isfinite(tot):
        return NAN_VEL
    for c in range(6):
        if abs(qvel[c]) > lim:
            return BEYOND_LIMIT
    return OK


@njit(cache=True)
def command_finite(u, nu):
    """Whether the commands ``u[0:nu]`` are all finite (their sum is)."""
    tot = 0.0
    for j in range(nu):
        tot += u[j]
    return math.isfinite(tot)


def describe(code: int, controller: str = "", u: object = None) -> str:
    """The message of a check's finding (the same on both callbacks)."""
    if code == COMMAND:
        return f"controller {controller!r} returned a non-finite command {u}"
    if code % 16 == WARNING:
        name = mujoco.mjtWarning(int(BAD_WARNINGS[code // 16])).name
        return f"MuJoCo warning {name} (instability)"
    if code == NAN_VEL:
        return "non-finite velocity"
    return f"velocity beyond {VEL_LIMIT:g} (numerical blow-up)"
