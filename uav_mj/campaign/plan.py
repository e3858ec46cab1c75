"""Planning: a campaign file expanded into its flights, every one checked before any flies.

:func:`load_campaign` reads the file, crosses its axes and variants (:class:`_Planner`), and
builds each flight's scenario from the base scenario. With ``validate`` every flight is also
checked for what the simulation would reject (fault layer, rate dividers, and the controller
and observer built once per distinct configuration), so a bad value fails here, naming the
campaign key it came from, and not as an error row after hours of flying.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import itertools
import json
import math
import tomllib
import types
import typing
from pathlib import Path
from typing import Any

import numpy as np

from uav_mj.campaign.axes import _Axis, _axis_rng, _draw, _parse_axes
from uav_mj.campaign.schema import (
    DESCRIPTOR_COLUMNS,
    FAULT_KEYS,
    WIND_KEYS,
    Campaign,
    FaultTemplate,
    Flight,
    _CampaignFile,
    _flatten,
    _q,
)
from uav_mj.config import one_line, parse, read_text, read_toml
from uav_mj.errors import ConfigError
from uav_mj.paths import REPO_ROOT
from uav_mj.scenario import Scenario, scenario_from_dict, scenario_to_dict, set_dotted

# --- helpers ----------------------------------------------------------------------------------


def _bare(exc: ConfigError) -> str:
    """The message of a :class:`ConfigError` without its ``source: [key]`` prefix."""
    text = str(exc)
    if exc.source and text.startswith(f"{exc.source}: "):
        text = text[len(exc.source) + 2 :]
    if exc.key and text.startswith(f"[{exc.key}] "):
        text = text[len(exc.key) + 3 :]
    return text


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
    """Build the flight's controller and observer with the simulation's own builder
    (:func:`uav_mj.simulation.build_laws`, on the nominal parameters of the bare airframe
    model), so that a controller that rejects this airframe, knowledge mode or gain set fails
    here and not in every one of its flights.

    Cached per distinct (airframe, controller, observer, sensors) table: a campaign has few.
    """
    from uav_mj.config import to_dict
    from uav_mj.params import NominalParams
    from uav_mj.simulation import build_laws

    key = json.dumps(
        [sc.sim.airframe, sc.sim.dt_physics, to_dict(sc.controller), to_dict(sc.observer),
         to_dict(sc.sensors)],
        sort_keys=True,
    )
    if key in _COMPONENTS_OK:
        return
    airframe = sc.sim.airframe
    p = NominalParams.from_model(_airframe_model(airframe), airframe)
    nu = p.nu

    def oracle(t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return np.ones(nu), np.zeros(nu), np.zeros(4)

    try:
        build_laws(sc, p, oracle=oracle)
    except ConfigError:
        raise
    except Exception as exc:  # a bug would fail every flight of this law: say it now
        laws = f"controller {sc.controller.name!r}" + (
            f" or observer {sc.observer.name!r}" if sc.observer.enabled else "")
        raise ConfigError(
            f"{laws} cannot be built for {airframe}: {type(exc).__name__}: {exc}",
            key="controller",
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
                    set_dotted(data, key, copy.deepcopy(value))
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

        try:
            FaultLayer(_airframe_model(sc.sim.airframe), sc.faults)
            _check_components(sc)  # rates, gains, laws: the simulation's own builder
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
