"""What counts as a numerical blow-up: declared once, checked by both control callbacks.

A flight stops (exit status 3, everything logged so far written) at the first control tick
where MuJoCo raised one of :data:`BAD_WARNINGS` (its instability warnings), the state holds a
NaN, or a generalised velocity exceeds :data:`VEL_LIMIT`.
"""

from __future__ import annotations

import mujoco

#: MuJoCo's warnings that mean the integration has blown up (not merely a full contact buffer).
BAD_WARNINGS = (
    mujoco.mjtWarning.mjWARN_BADQPOS,
    mujoco.mjtWarning.mjWARN_BADQVEL,
    mujoco.mjtWarning.mjWARN_BADQACC,
    mujoco.mjtWarning.mjWARN_BADCTRL,
)
#: |qvel| beyond this (m/s or rad/s) is a numerical blow-up, not a flight.
VEL_LIMIT = 1.0e4
