"""Fault campaigns: many faulty flights of one base scenario, swept, flown in parallel, tabled.

A campaign file (TOML, documented in ``docs/campaigns.md``) names a base scenario and the axes to
sweep. :func:`load_campaign` expands it into a list of :class:`Flight`\\ s, each an ordinary,
fully resolved :class:`~uav_mj.scenario.Scenario`, and validates every one of them *before* any
flight starts: an unknown axis, a value out of range, an unknown controller or actuator is a
:class:`~uav_mj.errors.ConfigError` naming the campaign file and the axis (or ``[set]`` key,
variant, ``[fault]`` key) it came from.

:func:`run_campaign` flies them with one flight function, :func:`run_flight`, a pure function of a
plain-dict task, so the local process pool and Ray tasks produce the same rows for the same
campaign (the simulation is deterministic per scenario and seed). Results are written as they come
in: one JSON line per flight appended (and fsynced) to ``results.jsonl`` by the driver, the only
writer; ``results.parquet`` is rebuilt from it at the end, on Ctrl-C and on ``--resume``. Why a
journal and not parquet directly: a parquet file is only valid once its footer is written, so it
cannot be appended to flight by flight, while a line-oriented journal survives a kill at any point
(a torn last line is dropped on reading, and cut off into ``results.jsonl.torn`` before the next
append). Every other file is written beside its name and renamed over it (never half a file),
and pool workers exit when the driver dies. Parquet is what the report and users read: typed
columns, nulls, one file.

Output folder::

    OUT/campaign.toml         copy of the campaign file
    OUT/campaign.json         manifest: name, base, flight ids, columns (resume checks it)
    OUT/results.jsonl         journal, one row per finished flight (latest line per id wins)
    OUT/results.jsonl.torn    bytes cut out of the journal after a crash (only then)
    OUT/results.parquet       the table, one row per flight, ordered by flight index
    OUT/flights/<id>/scenario.toml   every flight, written before the first one starts
    OUT/flights/<id>/...      trace.npz, metrics.json, model.xml with --save-runs; error.txt
    OUT/report.md, OUT/*.png  see :mod:`uav_mj.report`
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import hashlib
import itertools
import json
import math
import multiprocessing
import os
import signal
import socket
import sys
import tempfile
import threading
import time
import tomllib
import traceback
import types
import typing
import zlib
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from uav_mj.config import one_line, parse, read_text, read_toml, rng
from uav_mj.errors import ConfigError
from uav_mj.paths import REPO_ROOT
from uav_mj.scenario import Scenario, _set_dotted, scenario_from_dict, scenario_to_dict
from uav_mj.types import CLASS_NAMES

# ---------------------------------------------------------------------------------------------
# The campaign file
# ---------------------------------------------------------------------------------------------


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
    type: Literal["loss", "bias", "failure", "none"] = "loss"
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
    "diverged",
    "divergence",
    "physics_steps",
)
TIMING_COLUMNS = ("wall_s", "sim_wall_s", "real_time_factor", "host")
#: Columns that differ between two runs of the same campaign (machine, load): never compared.
NONDETERMINISTIC_COLUMNS = frozenset(TIMING_COLUMNS)
#: Observer metrics read from ``compute_metrics`` (per fault, else flight level) when present.
_OBSERVER_METRICS = (
    "detection_time_s",
    "isolation_correct",
    "false_alarm_count",
    "false_alarm_time_s",
    "beta_error",
)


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


# --- helpers ----------------------------------------------------------------------------------


def _bare(exc: ConfigError) -> str:
    """The message of a :class:`ConfigError` without its ``source: [key]`` prefix."""
    text = str(exc)
    if exc.source and text.startswith(f"{exc.source}: "):
        text = text[len(exc.source) + 2 :]
    if exc.key and text.startswith(f"[{exc.key}] "):
        text = text[len(exc.key) + 3 :]
    return text


def _flatten(
    table: dict[str, Any], prefix: str = "", *, stop: Callable[[dict], bool] | None = None
):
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
    return f'"{key}"' if "." in key else key


def _check_scenario_key(key: str, source: str, where: str) -> None:
    """Does ``key`` address a scenario value (the schema of :class:`Scenario`)?

    Free-form tables (``controller.gains``, ``observer.gains``) accept any sub-key here; their
    keys are checked against the controller's own gains class when each flight is validated.
    """
    tp: Any = Scenario
    path: list[str] = []
    for p in key.split("."):
        here = ".".join(path) or "the top level"
        origin = typing.get_origin(tp)
        if dataclasses.is_dataclass(tp):
            hints = typing.get_type_hints(tp)
            names = [f.name for f in dataclasses.fields(tp) if f.init and f.name != "source"]
            if p not in names:
                raise ConfigError(
                    f"unknown scenario key {'.'.join([*path, p])!r}: {here} has "
                    f"{', '.join(sorted(names))}",
                    source=source,
                    key=where,
                )
            tp = hints[p]
        elif origin is dict:
            return
        elif origin is tuple:
            args = typing.get_args(tp)
            if not p.isdigit():
                raise ConfigError(
                    f"{here} is an array: address an element by index ({here}.0), got {p!r}",
                    source=source,
                    key=where,
                )
            tp = (
                args[0]
                if len(args) == 2 and args[1] is Ellipsis
                else args[min(int(p), len(args) - 1)]
            )
        elif origin in (typing.Union, types.UnionType):
            members = [a for a in typing.get_args(tp) if dataclasses.is_dataclass(a)]
            tuples = [a for a in typing.get_args(tp) if typing.get_origin(a) is tuple]
            hit = [m for m in members if p in {f.name for f in dataclasses.fields(m)}]
            if hit:
                tp = typing.get_type_hints(hit[0])[p]
            elif tuples and p.isdigit():
                tp = typing.get_args(tuples[0])[0]
            else:
                fields = sorted({f.name for m in members for f in dataclasses.fields(m)})
                raise ConfigError(
                    f"unknown scenario key {'.'.join([*path, p])!r}"
                    + (f": {here} has {', '.join(fields)}" if fields else f": {here} is a value"),
                    source=source,
                    key=where,
                )
        else:
            raise ConfigError(
                f"{here} is a value, not a table: cannot address {p!r} inside it",
                source=source,
                key=where,
            )
        path.append(p)


def _resolve_base(text: str, campaign_path: Path, source: str) -> Path:
    p = Path(text)
    tried = [p] if p.is_absolute() else [campaign_path.parent / p, REPO_ROOT / p]
    for cand in tried:
        if cand.is_file():
            return cand.resolve()
    raise ConfigError(
        f"base scenario not found; tried {', '.join(str(c) for c in tried)}",
        source=source,
        key="campaign.base",
    )


# --- axes --------------------------------------------------------------------------------------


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


# --- models used for checks before flying -------------------------------------------------------

_MODELS: dict[str, Any] = {}


def _airframe_model(airframe: str) -> Any:
    import mujoco

    from uav_mj.paths import airframe_xml

    if airframe not in _MODELS:
        _MODELS[airframe] = mujoco.MjModel.from_xml_path(str(airframe_xml(airframe)))
    return _MODELS[airframe]


_COMPONENTS_OK: set[str] = set()


def _check_components(sc: Scenario) -> None:
    """Build the flight's controller and observer as the simulation will (on the nominal
    parameters of the bare airframe model), so that a controller that rejects this airframe,
    knowledge mode or gain set fails here and not in every one of its flights.

    Cached per distinct (airframe, controller, observer) table: a campaign has few of them.
    """
    from uav_mj.config import to_dict
    from uav_mj.control.controller import ControllerContext
    from uav_mj.control.registry import controller_class, observer_class
    from uav_mj.params import NominalParams
    from uav_mj.types import FaultBounds

    key = json.dumps(
        [sc.sim.airframe, sc.sim.dt_physics, to_dict(sc.controller), to_dict(sc.observer)],
        sort_keys=True,
    )
    if key in _COMPONENTS_OK:
        return
    airframe, dt = sc.sim.airframe, sc.sim.dt_physics
    p = NominalParams.from_model(_airframe_model(airframe), airframe)
    ctrl = sc.controller
    cls = controller_class(ctrl.name)
    gains = parse(cls.Gains, ctrl.gains, source=sc.source, prefix="controller.gains")
    nu = p.nu

    def oracle(t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return np.ones(nu), np.zeros(nu), np.zeros(4)

    ctx = ControllerContext(
        params=p,
        dt=round(1.0 / (ctrl.rate_hz * dt)) * dt,
        knowledge=ctrl.knowledge,
        bounds=FaultBounds(F=ctrl.bounds_F, D=ctrl.bounds_D),
        oracle=oracle if ctrl.knowledge == "oracle" else None,
    )
    try:
        cls(ctx, gains)
    except ConfigError:
        raise
    except Exception as exc:  # a bug would fail every flight of this controller: say it now
        raise ConfigError(
            f"controller {ctrl.name!r} cannot be built for {airframe}: {type(exc).__name__}: {exc}",
            key="controller",
        ) from exc
    obs = sc.observer
    if obs.enabled:
        if p.kind != "rotor":
            raise ConfigError(
                f"the observer bank needs a rotor airframe; {airframe!r} has channel actuators",
                key="observer.enabled",
            )
        ocls = observer_class(obs.name)
        og = parse(ocls.Gains, obs.gains, source=sc.source, prefix="observer.gains")
        try:
            ocls(p, og, round(1.0 / (obs.rate_hz * dt)) * dt)
        except ConfigError:
            raise
        except Exception as exc:
            raise ConfigError(
                f"observer {obs.name!r} cannot be built for {airframe}: "
                f"{type(exc).__name__}: {exc}",
                key="observer",
            ) from exc
    _COMPONENTS_OK.add(key)


# --- planning -----------------------------------------------------------------------------------


class _Planner:
    def __init__(self, path: Path, data: dict[str, Any], source: str):
        self.path = path
        self.src = source
        cf = parse(_CampaignFile, data, source=source)
        self.cf = cf
        head = cf.campaign
        self.name = head.name or path.stem
        self.base = _resolve_base(head.base, path, source)
        self.base_raw = read_toml(self.base, what="base scenario")

        # [set], [[variants]], [axes]: (key → origin) for every assignment, checked once here
        self.set_items = _flatten(cf.set)
        for key in self.set_items:
            self._check_key(key, f"set.{_q(key)}")
        self.fault_template = self._parse_fault_template(cf.fault)
        self.variants: list[tuple[str, dict[str, Any]]] = []
        labels = set()
        for i, var in enumerate(cf.variants):
            where = f"variants[{i}]"
            if "label" not in var or not isinstance(var["label"], str) or not var["label"]:
                raise ConfigError('every variant needs a label = "..."', source=source, key=where)
            if var["label"] in labels:
                raise ConfigError(
                    f"duplicate variant label {var['label']!r}", source=source, key=where
                )
            labels.add(var["label"])
            items = _flatten({k: v for k, v in var.items() if k != "label"})
            for key in items:
                self._check_key(key, f"{where}.{_q(key)}")
                if key in self.set_items:
                    raise ConfigError(
                        f"{key!r} is set both in [set] and in this variant",
                        source=source,
                        key=where,
                    )
            self.variants.append((var["label"], items))
        self.axes = _parse_axes(cf.axes, source)
        variant_keys = {k for _, items in self.variants for k in items}
        for ax in self.axes:
            self._check_key(ax.key, ax.where)
            if ax.key in self.set_items:
                raise ConfigError(
                    f"{ax.key!r} is both swept and set in [set]", source=source, key=ax.where
                )
            if ax.key in variant_keys:
                raise ConfigError(
                    f"{ax.key!r} is both swept here and set by a variant",
                    source=source,
                    key=ax.where,
                )
        all_keys = {*self.set_items, *variant_keys, *(a.key for a in self.axes)}
        if "wind.mean_w" in all_keys and any(k in all_keys for k in WIND_KEYS):
            raise ConfigError(
                "set either wind.mean_w or wind.speed/wind.direction_deg, not both",
                source=source,
                key="wind.mean_w",
            )
        self.has_fault = bool(cf.fault) or any(k in FAULT_KEYS for k in all_keys)

    def _check_key(self, key: str, where: str) -> None:
        if key in FAULT_KEYS or key in WIND_KEYS:
            return
        if key.startswith("fault."):
            raise ConfigError(
                f"unknown fault key {key!r}; the fault axes are {', '.join(FAULT_KEYS)}",
                source=self.src,
                key=where,
            )
        if key in ("name", "description"):
            raise ConfigError(
                "a flight's name is its campaign and flight id; it cannot be swept or set",
                source=self.src,
                key=where,
            )
        _check_scenario_key(key, self.src, where)

    def _parse_fault_template(self, raw: dict[str, Any]) -> dict[str, Any]:
        tmpl = parse(FaultTemplate, raw, source=self.src, prefix="fault")
        return dataclasses.asdict(tmpl)

    # -----------------------------------------------------------------------------------------
    def assignments(self) -> list[list[tuple[str, Any, str]]]:
        """Every flight's (key, value, origin) list, in flight order."""
        seed = self.cf.campaign.seed
        dims: list[list[list[tuple[str, Any, str]]]] = []
        zips: dict[str, list[_Axis]] = {}
        order: list[Any] = []
        per_flight: list[_Axis] = []
        for ax in self.axes:
            s = ax.spec
            if s.per_flight:
                per_flight.append(ax)
                continue
            ax.levels = (
                list(s.values) if s.random is None else _draw(s, _axis_rng(seed, ax.key), s.n)
            )
            if s.zip is None:
                order.append(ax)
            else:
                if s.zip not in zips:
                    zips[s.zip] = []
                    order.append(s.zip)
                zips[s.zip].append(ax)
        for item in order:
            group = [item] if isinstance(item, _Axis) else zips[item]
            n = len(group[0].levels)
            for ax in group[1:]:
                if len(ax.levels) != n:
                    raise ConfigError(
                        f"zipped axes need the same number of values: {group[0].key!r} has {n}, "
                        f"{ax.key!r} has {len(ax.levels)} (zip = {item!r})",
                        source=self.src,
                        key=ax.where,
                    )
            dims.append([[(ax.key, ax.levels[i], ax.where) for ax in group] for i in range(n)])
        if self.variants:
            dims.append(
                [
                    [("variant", label, f"variants[{i}]")]
                    + [(k, v, f"variants[{i}].{_q(k)}") for k, v in items.items()]
                    for i, (label, items) in enumerate(self.variants)
                ]
            )
        fixed = [(k, v, f"set.{_q(k)}") for k, v in self.set_items.items()]
        flights = [
            fixed + [a for level in combo for a in level] for combo in itertools.product(*dims)
        ]
        for ax in per_flight:
            draws = _draw(ax.spec, _axis_rng(seed, ax.key), len(flights))
            for fl, v in zip(flights, draws, strict=True):
                fl.append((ax.key, v, ax.where))
        return flights

    # -----------------------------------------------------------------------------------------
    def build(self, index: int, assigns: list[tuple[str, Any, str]], validate: bool) -> Flight:
        origin = {k: w for k, _, w in assigns}
        values = {k: v for k, v, _ in assigns}
        data = copy.deepcopy(self.base_raw)
        data.pop("name", None)
        data.pop("description", None)
        label = f"flight {index}"

        def fail(msg: str, key: str | None) -> ConfigError:
            where = origin.get(key, key) if key else None
            shown = ", ".join(
                f"{k}={v!r}" for k, v in values.items() if origin[k].split(".")[0] != "set"
            )
            return ConfigError(
                f"{label}{f' ({shown})' if shown else ''}: {msg}", source=self.src, key=where
            )

        fault_index = -1
        fault = dict(self.fault_template) if self.has_fault else None
        wind_speed = wind_dir = None
        for key, value, _ in assigns:
            if key == "variant":
                continue
            if key in FAULT_KEYS:
                fault[key.split(".", 1)[1]] = value  # type: ignore[index]
            elif key == "wind.speed":
                wind_speed = value
            elif key == "wind.direction_deg":
                wind_dir = value
            else:
                try:
                    _set_dotted(data, key, copy.deepcopy(value))
                except (IndexError, ValueError, TypeError, KeyError, AttributeError) as exc:
                    raise fail(f"cannot address {key!r} in the base scenario ({exc})", key) from exc
        if wind_speed is not None or wind_dir is not None:
            for k, v in (("wind.speed", wind_speed), ("wind.direction_deg", wind_dir)):
                if v is not None and (isinstance(v, bool) or not isinstance(v, int | float)):
                    raise fail(f"expected a number, got {v!r}", k)
            if wind_speed is not None and (wind_speed < 0 or not math.isfinite(wind_speed)):
                raise fail(f"a wind speed is ≥ 0 m/s, got {wind_speed!r}", "wind.speed")
            base_w = data.get("wind", {}).get("mean_w", [0.0, 0.0, 0.0])
            speed = float(wind_speed) if wind_speed is not None else math.hypot(*base_w[:2])
            ang = math.radians(float(wind_dir or 0.0))
            mean_w = [speed * math.cos(ang), speed * math.sin(ang), float(base_w[2])]
            data.setdefault("wind", {})["mean_w"] = [round(c, 12) for c in mean_w]
        if fault is not None:
            try:
                f = parse(FaultTemplate, fault, source=self.src, prefix="fault")
            except ConfigError as exc:
                raise fail(_bare(exc), exc.key) from exc
            if f.type != "none":
                if not f.actuator:
                    raise fail(
                        "which actuator? set fault.actuator in [fault] or sweep it",
                        "fault.actuator",
                    )
                if f.type == "loss" and not 0.0 <= f.severity <= 1.0:
                    raise fail(
                        f"a loss severity is ρ in [0, 1], got {f.severity!r}", "fault.severity"
                    )
                if f.type == "failure":
                    prof: dict[str, Any] = {"kind": "step", "t0": f.onset_s, "value": 1.0}
                elif f.profile == "ramp":
                    prof = {
                        "kind": "ramp",
                        "t0": f.onset_s,
                        "duration": f.ramp_s,
                        "value": f.severity,
                    }
                else:
                    prof = {"kind": "step", "t0": f.onset_s, "value": f.severity}
                if f.end_s is not None:
                    prof["t1"] = f.end_s
                faults = data.setdefault("faults", [])
                if not isinstance(faults, list):
                    raise fail("the base scenario's faults must be an array of tables", None)
                fault_index = len(faults)
                faults.append({"actuator": f.actuator, "type": f.type, "profile": prof})
        elif data.get("faults"):
            fault_index = 0
        data["name"] = f"{self.name}-{index}"

        def blame(key: str | None) -> str | None:
            """The campaign key a scenario error key comes from (None: the base scenario)."""
            if key is None:
                return None
            if key in ("controller", "observer"):  # the registry: unknown or broken name
                return f"{key}.name" if f"{key}.name" in origin else None
            if fault_index >= 0 and key.startswith(f"faults[{fault_index}]"):
                rest = key[len(f"faults[{fault_index}]") :]
                cands = [
                    fk
                    for part, fk in (
                        (".actuator", "fault.actuator"),
                        (".type", "fault.type"),
                        (".profile.value", "fault.severity"),
                        (".profile.duration", "fault.ramp_s"),
                        (".profile.t1", "fault.end_s"),
                        (".profile.t0", "fault.onset_s"),
                        (".profile", "fault.end_s"),
                        (".profile", "fault.onset_s"),
                    )
                    if rest.startswith(part)
                ]
                swept = [fk for fk in cands if fk in origin]
                return (swept or cands or ["fault"])[0]
            dotted = key.replace("[", ".").replace("]", "")
            best = None
            for k in origin:
                if k == "variant":
                    continue
                if dotted == k or dotted.startswith(k + ".") or k.startswith(dotted + "."):
                    best = k if best is None or len(k) > len(best) else best
            return best

        def scenario_error(exc: ConfigError) -> ConfigError:
            msg = _bare(exc)
            ekey = exc.key
            if ekey is None and msg.startswith(("controller ", "observer ")):
                ekey = msg.split(" ", 1)[0]  # the registry could not import a registered name
            key = blame(ekey)
            if exc.key and key != exc.key:
                msg += f" (scenario key {exc.key})"
            if key is None:
                msg += f" (from the base scenario {self.base})"
            return fail(msg, key)

        try:
            sc = scenario_from_dict(data, source=self.src, resolve_gains=validate)
        except ConfigError as exc:
            raise scenario_error(exc) from exc
        if validate:
            self._check_flyable(sc, scenario_error, fail, fault_index)
        sdict = scenario_to_dict(sc)
        body = {k: v for k, v in sdict.items() if k not in ("name", "description")}
        digest = hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()[:8]
        fid = f"{index:04d}-{digest}"
        sc = sc.replace(
            name=f"{self.name}-{fid}", description=f"campaign {self.name}, flight {fid}"
        )
        params = self._descriptors(sc, values, fault_index)
        return Flight(index, fid, sc, params, fault_index)

    def _check_flyable(self, sc: Scenario, scenario_error, fail, fault_index: int) -> None:
        """What Simulation would reject, checked without building the scene."""
        from uav_mj.faults import FaultLayer
        from uav_mj.simulation import _divider

        try:
            FaultLayer(_airframe_model(sc.sim.airframe), sc.faults)
            dt = sc.sim.dt_physics
            _divider(sc.controller.rate_hz, dt, "controller.rate_hz", None)
            if sc.observer.enabled:
                _divider(sc.observer.rate_hz, dt, "observer.rate_hz", None)
            _check_components(sc)
        except ConfigError as exc:
            raise scenario_error(exc) from exc
        if fault_index >= 0:
            t0 = sc.faults[fault_index].t0
            if t0 >= sc.sim.duration_s:
                raise fail(
                    f"the fault starts at {t0:g} s, after the flight ends "
                    f"(sim.duration_s = {sc.sim.duration_s:g} s)",
                    "fault.onset_s",
                )

    def _descriptors(
        self, sc: Scenario, values: dict[str, Any], fault_index: int
    ) -> dict[str, Any]:
        f = sc.faults[fault_index] if fault_index >= 0 else None
        if f is None:
            severity = 0.0
        elif f.type == "failure":
            severity = 1.0  # seed 001: β = 1
        else:
            severity = getattr(f.profile, "value", None)
        d: dict[str, Any] = {
            "variant": values.get("variant") or self._label(sc, values),
            "airframe": sc.sim.airframe,
            "controller": sc.controller.name,
            "knowledge": sc.controller.knowledge,
            "observer": sc.observer.name if sc.observer.enabled else None,
            "seed": sc.sim.seed,
            "wind_speed_mps": float(math.hypot(*sc.wind.mean_w[:2])),
            "fault_actuator": f.actuator if f else None,
            "fault_type": f.type if f else "none",
            "fault_profile": (f.profile.kind if f.type != "failure" else "step") if f else None,
            "fault_onset_s": f.t0 if f else None,
            "fault_ramp_s": getattr(f.profile, "duration", None) if f else None,
            "severity": severity,
        }
        for col in self.axis_columns:
            d[col] = values.get(col)
        return d

    def _label(self, sc: Scenario, values: dict[str, Any]) -> str:
        group = self.cf.report.group_by
        if group:
            parts = []
            for g in group:
                v = values.get(g)
                if v is None:
                    v = {
                        "controller": sc.controller.name,
                        "knowledge": sc.controller.knowledge,
                        "airframe": sc.sim.airframe,
                    }.get(g)
                parts.append(f"{g.rsplit('.', 1)[-1]}={v}" if g not in ("controller",) else str(v))
            return " ".join(parts)
        label = sc.controller.name
        if sc.controller.knowledge != "none":
            label += f"/{sc.controller.knowledge}"
        for ax in self.axes:
            k = ax.key
            if k.startswith(("controller.", "observer.")) and k not in (
                "controller.name",
                "controller.knowledge",
            ):
                label += f" {k.rsplit('.', 1)[-1]}={values[k]}"
        return label

    @property
    def axis_columns(self) -> tuple[str, ...]:
        cols = [a.key for a in self.axes]
        for _, items in self.variants:
            cols += [k for k in items if k not in cols]
        return tuple(c for c in cols if c not in DESCRIPTOR_COLUMNS)


def load_campaign(
    path: str | Path, *, validate: bool = True, max_flights: int | None = None
) -> Campaign:
    """Read, expand and validate a campaign file; nothing is flown.

    ``validate=False`` skips the controller/observer gain resolution and the pre-flight checks
    (used to count the flights of a campaign whose controllers do not exist yet).
    """
    path = Path(path)
    src = str(path)
    text = read_text(path, what="campaign file")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"not valid TOML: {one_line(str(exc))}", source=src) from None
    pl = _Planner(path, data, src)
    plans = pl.assignments()
    if max_flights is not None:
        plans = plans[:max_flights]
    flights = tuple(pl.build(i, a, validate) for i, a in enumerate(plans))
    return Campaign(
        name=pl.name,
        description=pl.cf.campaign.description,
        source=src,
        base=pl.base,
        seed=pl.cf.campaign.seed,
        flights=flights,
        axis_columns=pl.axis_columns,
        success=pl.cf.success,
        text=text,
    )


# ---------------------------------------------------------------------------------------------
# The flight function (the same for every executor)
# ---------------------------------------------------------------------------------------------


def flight_task(c: Campaign, fl: Flight, out: Path, save_runs: bool) -> dict[str, Any]:
    """The plain-dict input of :func:`run_flight` (picklable, no live objects)."""
    return {
        "flight_id": fl.flight_id,
        "index": fl.index,
        "scenario": scenario_to_dict(fl.scenario),
        "scenario_path": str(out / "flights" / fl.flight_id / "scenario.toml"),
        "params": fl.params,
        "fault_index": fl.fault_index,
        "columns": list(c.columns),
        "success": dataclasses.asdict(c.success),
        "save_runs": save_runs,
    }


def _num(x: Any) -> Any:
    if isinstance(x, np.generic):
        return x.item()
    return x


def _trace_isolation(tr: dict[str, np.ndarray], names: list[str], j: int) -> tuple[Any, Any]:
    """Isolated actuator and class of the true faulty one at the end of the flight (trace)."""
    fc = tr.get("fault_class")
    if fc is None or not len(fc) or (fc[-1] < 0).all():
        return None, None
    last = fc[-1]
    faulty = np.flatnonzero(last > 0)
    if len(faulty):
        # several declared faulty: the one the bank believes weakest (lowest 1 − β̂)
        est = tr["est_gain"][-1][faulty]
        pick = int(np.nanargmin(est)) if np.isfinite(est).any() else 0
        isolated = names[int(faulty[pick])]
    else:
        isolated = "none"
    cls = CLASS_NAMES[int(last[j])] if j >= 0 and 0 <= int(last[j]) < len(CLASS_NAMES) else None
    return isolated, cls


def _crash_reason(m: dict[str, Any], tr: dict[str, np.ndarray], floor_z: float) -> str:
    if m["diverged"]:
        return f"diverged: {m['divergence']}"
    from uav_mj.metrics import tilt_deg

    t = tr["t"]
    tilt = tilt_deg(tr["quat_wxyz"])
    over = np.flatnonzero(tilt > 90.0)
    low = np.flatnonzero(tr["pos_w"][:, 2] < floor_z + 0.05)
    first_over = t[over[0]] if len(over) else math.inf
    first_low = t[low[0]] if len(low) else math.inf
    if first_over <= first_low and len(over):
        return f"flipped: tilt {tilt.max():.0f}° > 90° (first at t = {first_over:.2f} s)"
    if len(low):
        return f"hit the floor at t = {first_low:.2f} s"
    return "crashed"


def run_flight(task: dict[str, Any]) -> dict[str, Any]:
    """Fly one task; never raises. Returns ``{"row": ..., "files": {name: bytes}}``.

    A diverged or crashed flight is a row with ``status = "crashed"`` and its reason; an exception
    anywhere (building the model, the controller) is a row with ``status = "error"`` and the
    exception, and ``files["error.txt"]`` holds the traceback.
    """
    t_wall = time.perf_counter()
    row: dict[str, Any] = dict.fromkeys(task["columns"])
    row.update(task["params"])
    row["flight_id"] = task["flight_id"]
    row["index"] = task["index"]
    files: dict[str, bytes] = {}
    try:
        from uav_mj.metrics import compute_metrics
        from uav_mj.simulation import Simulation

        sc = scenario_from_dict(task["scenario"], source=task["scenario_path"])
        res = Simulation(sc).run()
        m = compute_metrics(res)
        tr = res.trace
        for k in METRIC_COLUMNS:
            if k in m:
                row[k] = _num(m[k])
        fi = task["fault_index"]
        fm = m["faults"][fi] if 0 <= fi < len(m["faults"]) else {}
        for k in ("rmse_before_m", "rmse_after_m", "max_err_after_m", "recovery_time_s"):
            row[k] = _num(fm.get(k))
        for k in _OBSERVER_METRICS:
            v = fm.get(k, m.get(k))
            row[k] = _num(v)
        names = list(res.params.actuator_names)
        j = names.index(row["fault_actuator"]) if row["fault_actuator"] in names else -1
        iso, cls = _trace_isolation(tr, names, j)
        row["isolated_actuator"] = fm.get("isolated_actuator", iso)
        row["diagnosed_class"] = fm.get("diagnosed_class", cls)
        row["sim_wall_s"] = res.wall_s
        row["real_time_factor"] = _num(m.get("real_time_factor"))
        crashed = bool(m["crashed"])
        row["crashed"] = crashed
        row["status"] = "crashed" if crashed else "ok"
        if crashed:
            row["crash_reason"] = _crash_reason(m, tr, sc.arena.floor_z)
        ok = task["success"]
        final = m["final_pos_err_m"]
        row["success"] = bool(
            not crashed
            and math.isfinite(final)
            and final <= ok["max_final_err_m"]
            and m["max_tilt_deg"] <= ok["max_tilt_deg"]
        )
        if task["save_runs"]:
            from uav_mj.outputs import write_run

            with tempfile.TemporaryDirectory() as tmp:
                write_run(res, tmp)
                files = {p.name: p.read_bytes() for p in Path(tmp).iterdir() if p.is_file()}
    except Exception as exc:  # a flight's bug must not stop the campaign: it becomes a row
        row["status"] = "error"
        row["crashed"] = None
        row["success"] = None
        row["error"] = f"{type(exc).__name__}: {exc}"
        files["error.txt"] = traceback.format_exc().encode()
    row["wall_s"] = time.perf_counter() - t_wall
    row["host"] = f"{socket.gethostname()}:{os.getpid()}"
    return {"row": row, "files": files}


def _error_result(task: dict[str, Any], message: str) -> dict[str, Any]:
    row: dict[str, Any] = dict.fromkeys(task["columns"])
    row.update(task["params"])
    row.update(flight_id=task["flight_id"], index=task["index"], status="error", error=message)
    return {"row": row, "files": {"error.txt": message.encode()}}


# ---------------------------------------------------------------------------------------------
# Results: journal and table
# ---------------------------------------------------------------------------------------------

JOURNAL = "results.jsonl"
TABLE = "results.parquet"
MANIFEST = "campaign.json"


def _jsonable(x: Any) -> Any:
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, tuple):
        return list(x)
    raise TypeError(f"not JSON serialisable: {type(x).__name__}")


# --- crash-safe files -------------------------------------------------------------------------
#
# What a crash (SIGKILL, power cut) can leave behind, and why each file is written as it is:
# the journal is append-only, one complete line per ``write`` and fsynced, so at worst its last
# line is torn (handled by :func:`_scan_journal` and :func:`_repair_journal`); every other file
# (table, plan, flight files, report) is written beside its name and renamed over it, so it is
# always the old file or the new one, never half of one.

#: How a journal row begins (``json.dumps`` of a row whose first key is ``flight_id``): where a
#: whole row starts inside a line that an older uav-mj glued onto a torn fragment.
_ROW_START = b'{"flight_id": '
#: Where the bytes cut out of the journal go (appended, never overwritten): nothing is destroyed.
TORN = JOURNAL + ".torn"
#: At most this many notes about bad journal lines per read (then a count).
_MAX_NOTES = 5


def _fsync_dir(folder: Path) -> None:
    """Make a rename in ``folder`` survive a power cut (POSIX; a no-op where it cannot be done)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:  # Windows cannot open a directory
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


@contextlib.contextmanager
def _atomic_path(path: Path, *, durable: bool = True) -> Iterator[Path]:
    """A fresh temporary path beside ``path``, renamed over it when the block ends without error.

    A crash at any moment leaves the old file or the new one, never half of one; an error
    removes the temporary file. ``durable`` also fsyncs the file and its folder (power cuts, not
    only killed processes); the per-flight ``scenario.toml`` files skip that (10 000 fsyncs).
    The name is unique (a report may rebuild the table while the driver does) and created with
    the usual permissions (``mkstemp`` would make results readable by their owner only).
    """
    tmp = path.parent / f".{path.name}.{os.getpid()}.{os.urandom(4).hex()}.tmp"
    os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
    try:
        yield tmp
        if durable:
            fd = os.open(tmp, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    if durable:
        _fsync_dir(path.parent)


def _atomic_write(path: Path, data: bytes | str, *, durable: bool = True) -> None:
    """Write ``path`` whole or not at all (see :func:`_atomic_path`)."""
    with _atomic_path(path, durable=durable) as tmp:
        tmp.write_bytes(data.encode("utf-8") if isinstance(data, str) else data)


def _parse_row(raw: bytes) -> dict[str, Any] | None:
    """A journal row, or None if ``raw`` is not one (torn, garbage, not UTF-8, no id/index)."""
    try:
        row = json.loads(raw)
    except ValueError:  # JSONDecodeError and UnicodeDecodeError
        return None
    if (
        isinstance(row, dict)
        and isinstance(row.get("flight_id"), str)
        and type(row.get("index")) is int
    ):
        return row
    return None


@dataclass
class _JournalScan:
    """What :func:`_scan_journal` found, line by line."""

    #: (line number, row, the row's bytes without newline), in file order.
    rows: list[tuple[int, dict[str, Any], bytes]] = field(default_factory=list)
    #: (line number, the bytes that are not a row, what they are), in file order.
    bad: list[tuple[int, bytes, str]] = field(default_factory=list)
    #: Byte length of the journal up to and including its last newline.
    clean_end: int = 0
    #: The bytes after the last newline, if any (a crash while the last line was written).
    tail: bytes = b""
    #: Its line number (0: the journal ends on a newline).
    tail_line: int = 0
    #: Whether ``tail`` is nevertheless a whole row (the crash came between its ``}`` and ``\n``).
    tail_is_row: bool = False


def _scan_journal(data: bytes) -> _JournalScan:
    """Split journal bytes into complete rows and what is not a row, for a crash at any byte.

    * The bytes after the last newline are the *tail*: a row cut off by a crash while it was
      written (normal: the driver is killed at any moment), or a whole row if the crash came
      just before its newline (a JSON object parses only when whole, so this is unambiguous).
    * An interior line that is not a row cannot come from a crash of this version (a row is one
      ``write``, undone if it fails): it is reported. If it ends in a whole row (an older uav-mj
      appended a row onto a torn fragment without a newline), that row is kept.
    """
    scan = _JournalScan()
    end = data.rfind(b"\n") + 1
    scan.clean_end = end
    lines = data[:end].split(b"\n")[:-1]
    scan.tail = data[end:]
    if scan.tail:
        lines.append(scan.tail)
        scan.tail_line = len(lines)
    for n, raw in enumerate(lines, start=1):
        if not raw.strip():
            continue
        torn = n == scan.tail_line
        row = _parse_row(raw)
        if row is not None:
            scan.rows.append((n, row, raw))
            scan.tail_is_row = scan.tail_is_row or torn
            continue
        k = raw.rfind(_ROW_START, 1)
        glued = _parse_row(raw[k:]) if k > 0 else None
        if glued is not None:
            what = "begins with a torn row (ignored), then a whole row (kept)"
            scan.bad.append((n, raw[:k], what))
            scan.rows.append((n, glued, raw[k:]))
            scan.tail_is_row = scan.tail_is_row or torn
        elif torn:
            scan.bad.append((n, raw, "is torn (a crash while it was written): ignored"))
        else:
            scan.bad.append((n, raw, "is not a JSON row: ignored"))
    return scan


def read_journal(out: str | Path, *, notes: bool = True) -> dict[str, dict[str, Any]]:
    """Rows of ``results.jsonl`` by flight id (the latest line of an id wins).

    Never fails on what a crash leaves: a torn last line, or any line that is not a row, is
    skipped (its flight counts as not flown, so ``--resume`` flies it again), with a one-line note
    on stderr naming the file and line unless ``notes`` is false.
    """
    path = Path(out) / JOURNAL
    rows: dict[str, dict[str, Any]] = {}
    if not path.exists():
        return rows
    scan = _scan_journal(path.read_bytes())
    for _, row, _ in scan.rows:
        rows[row["flight_id"]] = row
    if notes and scan.bad:
        for n, _, what in scan.bad[:_MAX_NOTES]:
            print(
                f"uav-mj: note: {path}: line {n} {what}; --resume flies a flight without a "
                f"row again and moves such bytes to {TORN}",
                file=sys.stderr,
            )
        if len(scan.bad) > _MAX_NOTES:
            print(
                f"uav-mj: note: {path}: {len(scan.bad) - _MAX_NOTES} more lines are not rows",
                file=sys.stderr,
            )
    return rows


def _repair_journal(out: Path) -> None:
    """Before the driver appends: make the journal hold only complete rows, ending on a newline.

    Without this the first new row would be glued onto a torn last line, and that line (a row
    lost) would make the journal unreadable for every later read. What is cut out is appended
    (and fsynced) to ``results.jsonl.torn`` before the journal changes: a crash in between
    leaves a duplicate there, never a loss. A torn tail is truncated at the last newline (the
    usual case, cheap); a tail that is a whole row gets its newline; bad interior lines (not
    produced by a crash of this version) make the journal be rewritten, atomically.
    """
    path = out / JOURNAL
    if not path.exists():
        return
    data = path.read_bytes()
    scan = _scan_journal(data)
    if not scan.bad and not scan.tail:
        return
    if scan.bad:
        fd = os.open(out / TORN, os.O_WRONLY | os.O_APPEND | os.O_CREAT | _O_BINARY, 0o666)
        try:
            _write_all(fd, b"".join(raw + b"\n" for _, raw, _ in scan.bad))
            os.fsync(fd)
        finally:
            os.close(fd)
    if any(n != scan.tail_line for n, _, _ in scan.bad) or (scan.tail_is_row and scan.bad):
        # a bad interior line, or a torn fragment glued before a whole last row: neither can
        # be cut off the end, so the journal is rewritten from its rows (in their order)
        _atomic_write(path, b"".join(raw + b"\n" for _, _, raw in scan.rows))
        return
    fd = os.open(path, os.O_WRONLY | os.O_APPEND | _O_BINARY)
    try:
        if scan.tail_is_row:
            _write_all(fd, b"\n")
        else:
            os.ftruncate(fd, scan.clean_end)
        os.fsync(fd)
    finally:
        os.close(fd)


def _column(values: list[Any]) -> Any:
    import pyarrow as pa

    try:
        return pa.array(values)
    except (pa.ArrowInvalid, pa.ArrowTypeError, TypeError, ValueError):
        # mixed types in one column (e.g. an axis over tables): keep them, as JSON text
        return pa.array([None if v is None else json.dumps(v, default=_jsonable) for v in values])


def write_table(out: str | Path, columns: Iterable[str] | None = None) -> int:
    """Rebuild ``results.parquet`` from the journal (atomically); returns the row count."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    out = Path(out)
    rows = sorted(read_journal(out).values(), key=lambda r: r["index"])
    if columns is None:
        man = out / MANIFEST
        columns = json.loads(man.read_text())["columns"] if man.exists() else None
    cols = list(columns) if columns else list(dict.fromkeys(k for r in rows for k in r))
    extra = [k for r in rows for k in r if k not in cols]
    cols += list(dict.fromkeys(extra))
    table = pa.table({c: _column([r.get(c) for r in rows]) for c in cols})
    with _atomic_path(out / TABLE) as tmp:
        pq.write_table(table, tmp)
    return len(rows)


def read_table(out: str | Path) -> list[dict[str, Any]]:
    """The results as a list of row dicts, from ``results.parquet`` (rebuilt if stale)."""
    import pyarrow.parquet as pq

    out = Path(out)
    table, journal = out / TABLE, out / JOURNAL
    if journal.exists() and (
        not table.exists() or journal.stat().st_mtime_ns > table.stat().st_mtime_ns
    ):
        write_table(out)
    if not table.exists():
        raise ConfigError(f"no results in {out} (neither {TABLE} nor {JOURNAL})")
    return pq.read_table(table).to_pylist()


#: Windows would translate newlines in a file opened with os.open without it.
_O_BINARY = getattr(os, "O_BINARY", 0)


def _write_all(fd: int, data: bytes) -> None:
    """``os.write`` until all of ``data`` is written (a regular file takes it in one call)."""
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view) :]


class _Journal:
    """The driver's appender of ``results.jsonl``: one complete line per row, fsynced.

    Opened after :func:`_repair_journal`, so the first row starts a clean line. A row is one
    ``write`` of the whole line on an ``O_APPEND`` descriptor (no buffer that could flush half
    a line); if that write fails part-way (disk full), the partial line is truncated away so
    the journal still ends on a row.
    """

    def __init__(self, out: Path):
        self.out = out
        _repair_journal(out)
        flags = os.O_WRONLY | os.O_APPEND | os.O_CREAT | _O_BINARY
        self.fd = os.open(out / JOURNAL, flags, 0o666)
        self.size = os.fstat(self.fd).st_size

    def write(self, result: dict[str, Any]) -> None:
        row = result["row"]
        folder = self.out / "flights" / row["flight_id"]
        folder.mkdir(parents=True, exist_ok=True)
        # the files first, whole and on disk: a row in the journal vouches for them
        for name, blob in result.get("files", {}).items():
            _atomic_write(folder / name, blob)
        line = (json.dumps(row, default=_jsonable) + "\n").encode("utf-8")
        try:
            _write_all(self.fd, line)
        except BaseException:
            with contextlib.suppress(OSError):
                os.ftruncate(self.fd, self.size)
            raise
        self.size += len(line)
        os.fsync(self.fd)

    def close(self) -> None:
        os.close(self.fd)


# ---------------------------------------------------------------------------------------------
# Executors
# ---------------------------------------------------------------------------------------------


class _Stop:
    """Ctrl-C during a campaign, handled between flights rather than wherever it lands.

    First press: stop starting flights, record the ones in progress (seconds), write the table.
    Second press: abandon the flights in progress. Third: raise :class:`KeyboardInterrupt` at
    once. A flag and not an exception, so a result is never lost between the moment it arrives
    and the moment its row is written.
    """

    def __init__(self) -> None:
        self.requests = 0
        self._previous: Any = None

    def __enter__(self) -> _Stop:
        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGINT, self._handler)
        return self

    def __exit__(self, *exc: object) -> None:
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)

    def _handler(self, signum: int, frame: Any) -> None:
        self.requests += 1
        if self.requests >= 3:
            raise KeyboardInterrupt
        print(
            "\ninterrupted: finishing the flights in progress (Ctrl-C again to abandon them)"
            if self.requests == 1
            else "\nabandoning the flights in progress",
            file=sys.stderr,
        )


#: ``prctl`` option (linux/prctl.h): signal this process when the thread that started it exits.
_PR_SET_PDEATHSIG = 1


def _exit_with_parent(parent_pid: int, *, use_prctl: bool = True, poll_s: float = 0.5) -> None:
    """End this process soon after ``parent_pid`` (the campaign driver) is gone.

    Why: a pool worker whose driver was killed (SIGKILL, the OOM killer, a lost terminal) waits
    on its task queue forever (it holds both ends of that pipe, so it never reads EOF), ≈ 320 MB
    each, and multiprocessing's resource tracker lives until the last worker lets go of its
    pipe. Linux: the kernel sends SIGTERM the moment the driver's thread that started the
    worker exits (``PR_SET_PDEATHSIG``; the pool starts its workers from the thread that runs
    the campaign, which outlives the pool). Everywhere, and as a backstop: a daemon thread sees
    ``os.getppid()`` change (an orphan is re-parented to init or a subreaper) within ``poll_s``.
    """
    if use_prctl and sys.platform.startswith("linux"):
        try:
            import ctypes

            ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
        except (OSError, AttributeError):
            pass  # no prctl: the watchdog below still ends the orphan
    if os.getppid() != parent_pid:  # the driver died before prctl took effect
        os._exit(1)

    def watch() -> None:
        while True:
            time.sleep(poll_s)
            if os.getppid() != parent_pid:
                os._exit(1)  # nothing to flush: a worker's results go only to the driver

    threading.Thread(target=watch, name="uav-mj-driver-watchdog", daemon=True).start()


def _worker_init(driver_pid: int | None = None, warm_tasks: tuple[dict, ...] = ()) -> None:
    # before the seconds of imports and compilation below: the driver may die during them
    if driver_pid is not None:
        _exit_with_parent(driver_pid)
    # Ctrl-C goes to the whole process group: the driver handles it (stop, record, consolidate)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # import the heavy modules once per worker, before its first flight is timed
    import uav_mj.metrics
    import uav_mj.simulation  # noqa: F401

    _warm_kernels(warm_tasks)


def _warm_tasks(tasks: list[dict]) -> tuple[dict, ...]:
    """One task per distinct controller/observer pair (what the compiled callback depends on)."""
    seen: dict[tuple, dict] = {}
    for t in tasks:
        sc = t["scenario"]
        ctrl = sc.get("controller", {}).get("name", "pid")
        obs = sc.get("observer", {})
        key = (ctrl, bool(obs.get("enabled", False)), obs.get("name", ""))
        seen.setdefault(key, t)
    return tuple(seen.values())


def _warm_kernels(warm_tasks: tuple[dict, ...]) -> None:
    """Compile the compiled-path callbacks before the clock starts (≈ 2 s per pair, once)."""
    from uav_mj.fastpath import warm
    from uav_mj.simulation import Simulation

    for t in warm_tasks:
        try:
            warm(Simulation(scenario_from_dict(t["scenario"], source=t["scenario_path"])))
        except Exception:  # the flight itself reports its error in its row
            continue


def _warm(_: int) -> int:
    time.sleep(0.02)  # long enough that an idle worker takes the next one, not this one again
    return os.getpid()


_BROKEN = (
    "the worker process died while this flight (or one flying beside it) ran: a segfault or "
    "out of memory; --resume flies it again"
)
#: How often (s) an executor loop looks at the Ctrl-C flag while flights are in progress.
_POLL_S = 0.2


def _run_serial(tasks: list[dict], on_result, on_start, jobs: int, stop: _Stop) -> None:
    _warm_kernels(_warm_tasks(tasks))
    on_start()
    for t in tasks:
        if stop.requests:
            return
        on_result(run_flight(t))


def _terminate(ex: ProcessPoolExecutor) -> None:
    """Stop the workers now (they ignore SIGINT; interpreter exit would wait for them)."""
    kill = getattr(ex, "terminate_workers", None)  # Python ≥ 3.14
    if kill is not None:
        kill()
        return
    procs = getattr(ex, "_processes", None) or {}
    for p in list(procs.values()):
        p.terminate()


def _run_pool(tasks: list[dict], on_result, on_start, jobs: int, stop: _Stop) -> None:
    """Local process pool ("spawn": no state inherited from the driver, same on every OS)."""
    ctx = multiprocessing.get_context("spawn")
    pending = deque(tasks)
    while pending and not stop.requests:
        ex = ProcessPoolExecutor(
            max_workers=jobs, mp_context=ctx, initializer=_worker_init,
            initargs=(os.getpid(), _warm_tasks(list(pending))),
        )
        inflight: dict[Future, dict] = {}
        abandon = False
        try:
            # the clock starts once every worker is up (and has compiled its kernels)
            seen: set[int] = set()
            for _ in range(10_000):
                seen |= {f.result() for f in [ex.submit(_warm, i) for i in range(jobs)]}
                if len(seen) >= jobs:
                    break
            on_start()
            broken = False
            while pending or inflight:
                if stop.requests >= 2:
                    abandon = True
                    _terminate(ex)
                    return
                if stop.requests:
                    pending.clear()
                    inflight = {f: t for f, t in inflight.items() if not f.cancel()}
                    if not inflight:
                        return
                # a bounded window: memory stays flat for 10 000 flights, and a broken pool
                # costs at most these flights
                while pending and len(inflight) < 2 * jobs:
                    t = pending.popleft()
                    inflight[ex.submit(run_flight, t)] = t
                done, _ = wait(inflight, timeout=_POLL_S, return_when=FIRST_COMPLETED)
                for fut in done:
                    t = inflight.pop(fut)
                    try:
                        result = fut.result()
                    except BrokenProcessPool:
                        broken = True
                        result = _error_result(t, _BROKEN)
                    on_result(result)
                if broken:
                    for t in inflight.values():
                        on_result(_error_result(t, _BROKEN))
                    break  # a fresh pool for what is left
        finally:
            ex.shutdown(wait=not abandon, cancel_futures=True)


def _run_ray(
    tasks: list[dict], on_result, on_start, jobs: int, stop: _Stop, address: str | None
) -> None:
    try:
        import ray
    except ImportError:
        raise ConfigError(
            "--executor ray needs Ray: pip install 'uav-mj[ray]'", key="--executor"
        ) from None
    started = False
    if not ray.is_initialized():
        if address:
            ray.init(address=address, log_to_driver=False)
        else:
            ray.init(num_cpus=jobs, include_dashboard=False, log_to_driver=False)
        started = True
    try:
        cpus = int(ray.cluster_resources().get("CPU", jobs)) if address else jobs
        remote = ray.remote(num_cpus=1)(run_flight)
        pending = deque(tasks)
        inflight: dict[Any, dict] = {}
        on_start()
        while pending or inflight:
            if stop.requests:
                pending.clear()
                if stop.requests >= 2 or not inflight:
                    for ref in inflight:
                        ray.cancel(ref, force=True)
                    return
            while pending and len(inflight) < 2 * max(cpus, 1):
                t = pending.popleft()
                inflight[remote.remote(t)] = t
            done, _ = ray.wait(list(inflight), num_returns=1, timeout=_POLL_S)
            for ref in done:
                t = inflight.pop(ref)
                try:
                    result = ray.get(ref)
                except Exception as exc:  # a worker or node died (run_flight never raises)
                    result = _error_result(t, f"Ray task failed: {type(exc).__name__}: {exc}")
                on_result(result)
    finally:
        if started:
            ray.shutdown()


# ---------------------------------------------------------------------------------------------
# Running a campaign
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class CampaignResult:
    """What :func:`run_campaign` did."""

    out: Path
    total: int
    skipped: int
    ran: tuple[str, ...]
    ok: int
    crashed: int
    errors: int
    interrupted: bool
    wall_s: float
    #: Flights per minute over the flights flown this time (from the first submission).
    flights_per_min: float


def default_jobs() -> int:
    """CPUs this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - macOS, Windows
        return os.cpu_count() or 1


def _rows_of_record(out: Path) -> dict[str, dict[str, Any]]:
    """The finished rows: from the journal, or from ``results.parquet`` when that is newer.

    The parquet file is newer than the journal after every consolidation (same rows) and after
    a user deleted rows from it to fly them again; then the journal is rewritten to match, so
    that the rows deleted from the table stay deleted.
    """
    import pyarrow.parquet as pq

    rows = read_journal(out)
    table, journal = out / TABLE, out / JOURNAL
    if table.exists() and (
        not journal.exists() or table.stat().st_mtime_ns > journal.stat().st_mtime_ns
    ):
        kept = {r["flight_id"]: r for r in pq.read_table(table).to_pylist()}
        if set(kept) != set(rows):
            ordered = sorted(kept.values(), key=lambda r: r["index"])
            text = "".join(json.dumps(r, default=_jsonable) + "\n" for r in ordered)
            _atomic_write(journal, text)
            rows = kept
    return rows


def _prepare_out(c: Campaign, out: Path, resume: bool) -> set[str]:
    """Check the output folder against the campaign; returns the ids already done."""
    man_path = out / MANIFEST
    done_rows = _rows_of_record(out) if resume else read_journal(out)
    ids = [f.flight_id for f in c.flights]
    if done_rows and not resume:
        raise ConfigError(
            f"{out} already holds results of {len(done_rows)} flights: pass --resume to continue "
            "that campaign, or choose a new --out",
            key="--out",
        )
    if resume and man_path.exists():
        old = json.loads(man_path.read_text())
        if old.get("flights") != ids:
            changed = len(set(old.get("flights", [])) ^ set(ids))
            raise ConfigError(
                f"the campaign changed since {out} was started ({changed} flight ids differ): "
                "--resume continues the same campaign only; choose a new --out",
                source=c.source,
            )
    return {k for k, r in done_rows.items() if r.get("status") in ("ok", "crashed") and k in ids}


def _write_plan(c: Campaign, out: Path) -> None:
    from uav_mj.scenario import dump_scenario

    out.mkdir(parents=True, exist_ok=True)
    # every file whole or absent after a crash (a half campaign.json would stop --resume; a half
    # scenario.toml would never be rewritten, as existing ones are kept)
    _atomic_write(out / "campaign.toml", c.text)
    manifest = {
        "name": c.name,
        "description": c.description,
        "source": c.source,
        "base": str(c.base),
        "seed": c.seed,
        "axis_columns": list(c.axis_columns),
        "columns": list(c.columns),
        "success": dataclasses.asdict(c.success),
        "flights": [f.flight_id for f in c.flights],
    }
    _atomic_write(out / MANIFEST, json.dumps(manifest, indent=1) + "\n")
    for fl in c.flights:
        d = out / "flights" / fl.flight_id
        if not (d / "scenario.toml").exists():
            d.mkdir(parents=True, exist_ok=True)
            with _atomic_path(d / "scenario.toml", durable=False) as tmp:
                dump_scenario(fl.scenario, tmp)


def run_campaign(
    campaign: str | Path | Campaign,
    out: str | Path,
    *,
    jobs: int | None = None,
    executor: Literal["process", "ray", "serial"] = "process",
    address: str | None = None,
    resume: bool = False,
    save_runs: bool = False,
    quiet: bool = False,
    report: bool = True,
    max_flights: int | None = None,
) -> CampaignResult:
    """Validate every flight, then fly those not done yet; write the table (and the report).

    ``executor``: ``"process"`` (local pool of ``jobs`` workers, default the CPU count),
    ``"ray"`` (Ray tasks; a local Ray of ``jobs`` CPUs, or the cluster at ``address``) or
    ``"serial"`` (in this process: debugging). Ctrl-C records the flights in progress, writes
    the partial table and re-raises :class:`KeyboardInterrupt`. A second driver on the same
    ``out`` while this one runs is refused (a :class:`ConfigError`): two journals never mix.
    """
    from uav_mj.outputs import folder_lock

    with folder_lock(out):
        return _run_campaign(
            campaign, out, jobs=jobs, executor=executor, address=address, resume=resume,
            save_runs=save_runs, quiet=quiet, report=report, max_flights=max_flights)


def _run_campaign(
    campaign: str | Path | Campaign,
    out: str | Path,
    *,
    jobs: int | None,
    executor: Literal["process", "ray", "serial"],
    address: str | None,
    resume: bool,
    save_runs: bool,
    quiet: bool,
    report: bool,
    max_flights: int | None,
) -> CampaignResult:
    c = (
        campaign
        if isinstance(campaign, Campaign)
        else load_campaign(campaign, max_flights=max_flights)
    )
    out = Path(out)
    if executor not in ("process", "ray", "serial"):
        raise ConfigError(
            f"unknown executor {executor!r}; expected process or ray", key="--executor"
        )
    if executor == "ray":
        try:
            import ray  # noqa: F401
        except ImportError:
            raise ConfigError(
                "--executor ray needs Ray: pip install 'uav-mj[ray]'", key="--executor"
            ) from None
    done = _prepare_out(c, out, resume)
    _write_plan(c, out)
    jobs = jobs or default_jobs()
    todo = [f for f in c.flights if f.flight_id not in done]
    tasks = [flight_task(c, f, out, save_runs) for f in todo]
    jobs = max(1, min(jobs, len(tasks))) if tasks else jobs
    counts = {"ok": 0, "crashed": 0, "error": 0}
    ran: list[str] = []
    bar = None
    if not quiet:
        from tqdm import tqdm

        print(
            f"campaign {c.name}: {len(c.flights)} flights, {len(done)} already done, "
            f"{len(tasks)} to fly "
            + (
                f"on the Ray cluster at {address}"
                if executor == "ray" and address
                else f"on {jobs} {'Ray CPUs' if executor == 'ray' else 'workers'}"
            ),
            file=sys.stderr,
        )
        bar = tqdm(total=len(tasks), unit="flight", dynamic_ncols=True, file=sys.stderr)
    journal = _Journal(out)

    def on_result(result: dict[str, Any]) -> None:
        row = result["row"]
        journal.write(result)
        counts[row["status"]] += 1
        ran.append(row["flight_id"])
        if bar is not None:
            bar.set_postfix_str(
                f"crashed {counts['crashed']}, errors {counts['error']}", refresh=False
            )
            bar.update(1)
        if row["status"] == "error" and not quiet:
            print(f"\nflight {row['flight_id']}: {row['error']}", file=sys.stderr)

    t0 = time.perf_counter()
    started: list[float] = []

    def on_start() -> None:
        # the workers are up: flights/min and the ETA count from here, not from their start-up
        if not started:
            started.append(time.perf_counter())
            if bar is not None:
                bar.reset(total=len(tasks))

    stop = _Stop()
    interrupted = False
    try:
        with stop:
            if not tasks:
                pass
            elif executor == "process":
                _run_pool(tasks, on_result, on_start, jobs, stop)
            elif executor == "ray":
                _run_ray(tasks, on_result, on_start, jobs, stop, address)
            else:
                _run_serial(tasks, on_result, on_start, jobs, stop)
    except KeyboardInterrupt:  # a third Ctrl-C, or one outside the main thread
        interrupted = True
    finally:
        journal.close()
        if bar is not None:
            bar.close()
        t_end = time.perf_counter()
        write_table(out, c.columns)
    interrupted = interrupted or stop.requests > 0
    wall = t_end - t0
    flown = t_end - (started[0] if started else t0)
    res = CampaignResult(
        out=out,
        total=len(c.flights),
        skipped=len(done),
        ran=tuple(ran),
        ok=counts["ok"],
        crashed=counts["crashed"],
        errors=counts["error"],
        interrupted=interrupted,
        wall_s=wall,
        flights_per_min=60.0 * len(ran) / flown if ran and flown > 0 else float("nan"),
    )
    if report:
        from uav_mj.report import write_report

        try:
            write_report(out)
        except Exception as exc:  # the table is what matters; a report bug must not hide it
            print(f"uav-mj: report failed: {type(exc).__name__}: {exc}", file=sys.stderr)
    if interrupted:
        raise KeyboardInterrupt(res)
    return res


def throughput(
    campaign_path: str | Path,
    jobs: int,
    *,
    max_flights: int | None = None,
    executor: Literal["process", "ray"] = "process",
) -> float:
    """Flights per minute of ``campaign_path`` on ``jobs`` workers (``scripts/bench.py``).

    Flies the campaign (or its first ``max_flights``) into a temporary folder, without report;
    the clock starts when the workers are up (their start-up, about a second, is not counted).
    """
    with tempfile.TemporaryDirectory(prefix="uav_mj_bench_") as tmp:
        r = run_campaign(
            campaign_path,
            Path(tmp) / "c",
            jobs=jobs,
            executor=executor,
            quiet=True,
            report=False,
            max_flights=max_flights,
        )
    return r.flights_per_min


def main_campaign(args: Any) -> int:
    """``uav-mj campaign``: 0 done, 1 some flights raised an error, 130 interrupted."""
    try:
        r = run_campaign(
            args.campaign,
            args.out,
            jobs=args.jobs,
            executor=args.executor,
            address=args.address,
            resume=args.resume,
            save_runs=args.save_runs,
            quiet=args.quiet,
        )
    except KeyboardInterrupt as exc:
        r = exc.args[0] if exc.args and isinstance(exc.args[0], CampaignResult) else None
        if r is not None:
            print(
                f"interrupted: {r.skipped + len(r.ran)} of {r.total} flights in "
                f"{Path(r.out) / TABLE}; continue with --resume",
                file=sys.stderr,
            )
        return 130
    if not args.quiet:
        print(
            f"{r.total} flights ({r.skipped} from before): {r.ok} ok, {r.crashed} crashed, "
            f"{r.errors} errors; {r.flights_per_min:.1f} flights/min\n"
            f"  table  {r.out / TABLE}\n  report {r.out / 'report.md'}"
        )
    return 1 if r.errors else 0
