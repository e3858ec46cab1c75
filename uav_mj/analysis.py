"""Time-domain figures of merit shared by the reproduction scripts and campaigns.

All functions take plain arrays (a trace's ``t`` and a signal) and return floats; NaN means
"never" (e.g. a signal that never settles). Definitions (used in every doc table):

* rise time: from 10 % to 90 % of the step, first crossings;
* settling time (band b, default 2 %): the last time |y − y_final| > b·|step|, measured from
  the step time;
* overshoot: max excursion beyond the final value, in % of the step;
* steady-state error: mean |y − y_final| over the last ``tail_s`` seconds;
* convergence time: the first time after which |e| stays below a band;
* chattering: total variation of a command per second, Σ|Δu| / T.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class StepMetrics:
    rise_s: float
    settling_s: float
    overshoot_pct: float
    steady_state_error: float


def step_metrics(
    t: np.ndarray,
    y: np.ndarray,
    y0: float,
    y_final: float,
    *,
    t_step: float = 0.0,
    band: float = 0.02,
    tail_s: float = 1.0,
) -> StepMetrics:
    """Step-response figures of ``y(t)`` for a step from ``y0`` to ``y_final`` at ``t_step``."""
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    step = y_final - y0
    if step == 0:
        raise ValueError("step_metrics needs y_final != y0")
    after = t >= t_step
    ta, ya = t[after], y[after]
    frac = (ya - y0) / step
    i10 = np.flatnonzero(frac >= 0.1)
    i90 = np.flatnonzero(frac >= 0.9)
    rise = float(ta[i90[0]] - ta[i10[0]]) if len(i10) and len(i90) else math.nan
    outside = np.flatnonzero(np.abs(ya - y_final) > band * abs(step))
    if not len(outside):
        settling = 0.0
    elif outside[-1] == len(ya) - 1:
        settling = math.nan
    else:
        settling = float(ta[outside[-1] + 1] - t_step)
    over = float(max(0.0, np.max((ya - y_final) * np.sign(step))) / abs(step) * 100.0)
    tail = ta >= ta[-1] - tail_s
    sse = float(np.mean(np.abs(ya[tail] - y_final)))
    return StepMetrics(rise, settling, over, sse)


def convergence_time(t: np.ndarray, err: np.ndarray, band: float, t_from: float = 0.0) -> float:
    """First time (from ``t_from``) after which |err| stays ≤ band; NaN if it never does."""
    t = np.asarray(t)
    e = np.abs(np.asarray(err))
    m = t >= t_from
    ta, ea = t[m], e[m]
    bad = np.flatnonzero(ea > band)
    if not len(bad):
        return 0.0
    if bad[-1] == len(ea) - 1:
        return math.nan
    return float(ta[bad[-1] + 1] - t_from)


def total_variation_rate(u: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Σ|Δu| per second, per column (chattering)."""
    u = np.asarray(u, dtype=float)
    if len(t) < 2:
        return np.zeros(u.shape[1:])
    return np.abs(np.diff(u, axis=0)).sum(axis=0) / (t[-1] - t[0])


def rmse(e: np.ndarray) -> float:
    """Root mean square of the (row-wise) error norm; NaN for no samples."""
    e = np.asarray(e, dtype=float)
    if e.ndim == 1:
        e = e[:, None]
    return float(math.sqrt(np.mean(np.sum(e * e, axis=1)))) if len(e) else math.nan
