"""The campaign file's schema and what it expands into.

The tables of a campaign file (``[campaign]``, ``[fault]``, ``[success]``, ``[report]``, one
``[axes]`` entry) as frozen dataclasses that :func:`uav_mj.config.parse` validates, the columns
of the results table, and the two products of planning: :class:`Flight` and :class:`Campaign`.
Nothing here reads a file or flies: every other module of the package builds on these names.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from uav_mj.config import rng
from uav_mj.faults import FAULT_KINDS
from uav_mj.scenario import Scenario


@dataclass(frozen=True)
class CampaignHead:
    """``[campaign]``."""

    base: str = field(metadata=rng(doc="base scenario; relative to the campaign file or repo"))
    name: str = ""
    description: str = ""
    seed: int = field(default=0, metadata=rng(ge=0, doc="seed of every random draw"))


@dataclass(frozen=True)
class FaultTemplate:
    """``[fault]``: the one fault the convenience axes ``fault.*`` build (a ``[[faults]]`` table).

    ``severity`` is ρ ∈ [0, 1] for a loss, the bias in the actuator's units (N or N·m) for a bias,
    and unused for a failure (a failure is a step: the rotor is dead from ``onset_s``).
    ``type = "none"`` flies without this fault (the fault-free baseline, false alarms).
    """

    actuator: str = ""
    type: Literal[*FAULT_KINDS, "none"] = "loss"  # type: ignore[valid-type]
    profile: Literal["step", "ramp"] = "step"
    severity: float = 0.3
    onset_s: float = field(default=5.0, metadata=rng(ge=0))
    ramp_s: float = field(default=1.0, metadata=rng(gt=0, doc="ramp duration, s"))
    end_s: float | None = field(default=None, metadata=rng(gt=0, doc="fault clears at, s"))


@dataclass(frozen=True)
class SuccessSpec:
    """``[success]``: a flight succeeds if it did not crash and ends within these limits."""

    max_final_err_m: float = field(default=0.5, metadata=rng(gt=0))
    max_tilt_deg: float = field(default=90.0, metadata=rng(gt=0, le=180))


@dataclass(frozen=True)
class ReportSpec:
    """``[report]``: ``group_by`` columns form the label the report compares (``variant``)."""

    group_by: tuple[str, ...] = ()


@dataclass(frozen=True)
class _CampaignFile:
    campaign: CampaignHead
    set: dict[str, Any] = field(default_factory=dict)
    fault: dict[str, Any] = field(default_factory=dict)
    axes: dict[str, Any] = field(default_factory=dict)
    variants: tuple[dict[str, Any], ...] = ()
    success: SuccessSpec = SuccessSpec()
    report: ReportSpec = ReportSpec()


@dataclass(frozen=True)
class AxisSpec:
    """One axis: grid ``values``, or ``random`` draws (``n`` levels, or one per flight)."""

    values: tuple[Any, ...] | None = None
    random: Literal["uniform", "loguniform", "normal", "integers", "choice"] | None = None
    low: float | None = None
    high: float | None = None
    mean: float | None = None
    std: float | None = field(default=None, metadata=rng(gt=0))
    n: int | None = field(default=None, metadata=rng(ge=1))
    per_flight: bool = False
    decimals: int | None = field(default=None, metadata=rng(ge=0, le=12))
    zip: str | None = None


#: Convenience axes building the campaign's ``[[faults]]`` table (``fault.<FaultTemplate field>``).
FAULT_KEYS = tuple(f"fault.{f.name}" for f in dataclasses.fields(FaultTemplate))
#: ``wind.speed`` (m/s) and ``wind.direction_deg`` (from +x towards +y) → ``wind.mean_w``.
WIND_KEYS = ("wind.speed", "wind.direction_deg")

#: Columns a row always has, in this order (the axis columns come after ``variant``).
ID_COLUMNS = ("flight_id", "index", "status", "crashed", "crash_reason", "success", "error")
DESCRIPTOR_COLUMNS = (
    "variant",
    "airframe",
    "controller",
    "knowledge",
    "observer",
    "seed",
    "wind_speed_mps",
    "fault_actuator",
    "fault_type",
    "fault_profile",
    "fault_onset_s",
    "fault_ramp_s",
    "severity",
)
METRIC_COLUMNS = (
    "duration_s",
    "rmse_pos_m",
    "rmse_before_m",
    "rmse_after_m",
    "max_err_after_m",
    "final_pos_err_m",
    "max_tilt_deg",
    "recovery_time_s",
    "detection_time_s",
    "isolation_correct",
    "isolated_actuator",
    "diagnosed_class",
    "false_alarm_count",
    "false_alarm_time_s",
    "beta_error",
    "missed_detection_count",
    "not_isolated_count",
    "wrong_isolation_count",
    "faults_all_isolated",
    "detection_time_max_s",
    "beta_error_max",
    "diverged",
    "divergence",
    "physics_steps",
)
TIMING_COLUMNS = ("wall_s", "sim_wall_s", "real_time_factor", "host")
#: Columns that differ between two runs of the same campaign (machine, load): never compared.
NONDETERMINISTIC_COLUMNS = frozenset(TIMING_COLUMNS)


@dataclass(frozen=True)
class Flight:
    """One planned flight: an ordinary scenario plus the campaign values that made it."""

    index: int
    flight_id: str
    scenario: Scenario
    params: dict[str, Any]
    #: Index in ``scenario.faults`` of the fault the metrics columns describe (-1: none).
    fault_index: int


@dataclass(frozen=True)
class Campaign:
    """A validated, expanded campaign."""

    name: str
    description: str
    source: str
    base: Path
    seed: int
    flights: tuple[Flight, ...]
    axis_columns: tuple[str, ...]
    success: SuccessSpec
    text: str

    @property
    def columns(self) -> tuple[str, ...]:
        """Every column of the results table, in order."""
        return (
            *ID_COLUMNS,
            *DESCRIPTOR_COLUMNS,
            *self.axis_columns,
            *METRIC_COLUMNS,
            *TIMING_COLUMNS,
        )


# --- how the file's keys are spelled ----------------------------------------------------------


def _flatten(
    table: dict[str, Any], prefix: str = "", *, stop: Callable[[dict], bool] | None = None
) -> dict[str, Any]:
    """Nested tables → dotted keys (``controller.gains.kp = 1`` ≡ ``"controller.gains.kp" = 1``)."""
    out: dict[str, Any] = {}
    for k, v in table.items():
        key = f"{prefix}.{k}" if prefix else k
        if isinstance(v, dict) and not (stop is not None and stop(v)):
            out.update(_flatten(v, key, stop=stop))
        else:
            out[key] = v
    return out


def _q(key: str) -> str:
    """``key`` as an error message spells it inside a table path (quoted when dotted)."""
    return f'"{key}"' if "." in key else key
