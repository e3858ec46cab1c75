"""Scenario files: TOML → validated, frozen :class:`Scenario`.

A scenario picks an airframe, a controller and its gains, a reference, a fault schedule,
disturbances, wind, sensor noise and outputs. Every key is checked: an unknown key, a wrong type
or an out-of-range value is a :class:`~uav_mj.errors.ConfigError` naming the file, the dotted key
and what was expected. Nothing is executed; time profiles are structured tables.
See README "Scenario format" for the full schema.
"""

from __future__ import annotations

import dataclasses
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from uav_mj.config import bare_message as bare
from uav_mj.config import convert, parse, read_toml, rng, to_dict
from uav_mj.environment import DisturbanceSpec, WindSpec
from uav_mj.errors import ConfigError
from uav_mj.faults import FaultSpec, FaultType
from uav_mj.paths import AIRFRAMES
from uav_mj.profiles import parse_profile
from uav_mj.references import ReferenceSpec
from uav_mj.scene import ArenaSpec
from uav_mj.sensors import SensorsSpec

Vec3 = tuple[float, float, float]
Vec4 = tuple[float, float, float, float]


@dataclass(frozen=True)
class SimSpec:
    #: a built-in name, or a path to a user's MJCF multirotor (relative to the scenario file's
    #: folder, or absolute), stored resolved: README "Airframes"
    airframe: str = field(metadata=rng(doc=", ".join(AIRFRAMES) + " or a path to an MJCF file"))
    duration_s: float = field(default=10.0, metadata=rng(gt=0, le=3600))
    dt_physics: float = field(default=0.001, metadata=rng(gt=0, le=0.01))
    seed: int = field(default=0, metadata=rng(ge=0))
    integrator: Literal["implicitfast", "implicit", "RK4", "Euler"] = "implicitfast"
    #: control-callback implementation: "python" (every component a Python object), "compiled"
    #: (the same callback as machine code, uav_mj/fastpath/; needs kernels for the controller
    #: and observer), "auto" (compiled when both have kernels, else python)
    backend: Literal["auto", "python", "compiled"] = "auto"

    def __post_parse__(self, source: str | None, prefix: str) -> None:
        if self.airframe in AIRFRAMES:
            return
        expected = f"expected one of {', '.join(AIRFRAMES)} or a path to an MJCF file (.xml)"
        if not self.airframe.lower().endswith(".xml"):
            raise ConfigError(f"unknown airframe {self.airframe!r}; {expected}",
                              source=source, key=f"{prefix}.airframe")
        path = Path(self.airframe).expanduser()
        if not path.is_absolute():
            # relative to the scenario file ("<test>"-like sources have no folder: the cwd)
            src = Path(source) if source and not source.startswith("<") else None
            path = (src.parent if src is not None else Path.cwd()) / path
        path = path.resolve()
        if not path.is_file():
            raise ConfigError(f"airframe file {str(path)!r} does not exist; {expected}",
                              source=source, key=f"{prefix}.airframe")
        # stored absolute, so the run folder's scenario.toml flies the same file from anywhere
        object.__setattr__(self, "airframe", str(path))


@dataclass(frozen=True)
class InitialSpec:
    pos_w: Vec3 = (0.0, 0.0, 0.0)
    vel_w: Vec3 = (0.0, 0.0, 0.0)
    rpy: Vec3 = field(default=(0.0, 0.0, 0.0), metadata=rng(doc="rad, ZYX"))
    omega_b: Vec3 = (0.0, 0.0, 0.0)
    motors: Literal["hover", "off"] = "hover"


@dataclass(frozen=True)
class ControllerSpec:
    name: str = "pid"
    rate_hz: float = field(default=1000.0, metadata=rng(gt=0))
    knowledge: Literal["none", "oracle", "bounds", "estimated"] = "none"
    #: Seed 000 Assumption 2 bounds per channel [z, roll, pitch, yaw]: |f| ≤ F, |d| ≤ D.
    bounds_F: Vec4 = field(default=(0.0, 0.0, 0.0, 0.0), metadata=rng(ge=0))
    bounds_D: Vec4 = field(default=(0.0, 0.0, 0.0, 0.0), metadata=rng(ge=0))
    #: knowledge = "estimated": the share of bounds_F / bounds_D the robust terms keep for what
    #: the observer estimates (its ``estimates``: rotor biases → F, external acceleration → D on
    #: z), i.e. the bound on the estimate's error |f − f̂|, |d − d̂|; 1: trust it for nothing.
    residual_bounds: float = field(default=1.0, metadata=rng(ge=0, le=1))
    gains: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class ObserverSpec:
    enabled: bool = False
    name: str = "ekf_bank"
    rate_hz: float = field(default=500.0, metadata=rng(gt=0))
    gains: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class OutputSpec:
    video: bool = False
    rrd: bool = True
    width: int = field(default=640, metadata=rng(ge=16, le=4096))
    height: int = field(default=480, metadata=rng(ge=16, le=4096))
    fps: float = field(default=30.0, metadata=rng(gt=0, le=240))
    camera: str = "chase"


@dataclass(frozen=True)
class Scenario:
    sim: SimSpec
    name: str = "scenario"
    description: str = ""
    initial: InitialSpec = InitialSpec()
    reference: ReferenceSpec = ReferenceSpec()
    controller: ControllerSpec = ControllerSpec()
    observer: ObserverSpec = ObserverSpec()
    faults: tuple[FaultSpec, ...] = ()
    disturbances: tuple[DisturbanceSpec, ...] = ()
    wind: WindSpec = WindSpec()
    sensors: SensorsSpec = SensorsSpec()
    output: OutputSpec = OutputSpec()
    arena: ArenaSpec = ArenaSpec()
    #: Where it was read from (not part of the file).
    source: str | None = field(default=None, compare=False)

    def replace(self, **kw: Any) -> Scenario:
        return dataclasses.replace(self, **kw)


_TOP = {f.name for f in dataclasses.fields(Scenario)} - {"source"}


def _parse_faults(raw: Any, source: str | None) -> tuple[FaultSpec, ...]:
    if not isinstance(raw, list):
        raise ConfigError("expected an array of tables [[faults]]", source=source, key="faults")
    out = []
    for k, item in enumerate(raw):
        key = f"faults[{k}]"
        if not isinstance(item, dict):
            raise ConfigError(f"expected a table, got {item!r}", source=source, key=key)
        allowed = {"actuator", "type", "profile", "t0"}
        for name in item:
            if name not in allowed:
                raise ConfigError(
                    f"unknown key {name!r}; expected one of {', '.join(sorted(allowed))}",
                    source=source,
                    key=f"{key}.{name}",
                )
        for req in ("actuator", "type"):
            if req not in item:
                raise ConfigError("missing required key", source=source, key=f"{key}.{req}")
        actuator = convert(str, item["actuator"], f"{key}.actuator", source)
        ftype = convert(FaultType, item["type"], f"{key}.type", source)
        if ftype == "failure":
            if "profile" in item:
                prof = parse_profile(item["profile"], source=source, key=f"{key}.profile")
            elif "t0" in item:
                t0 = convert(float, item["t0"], f"{key}.t0", source)
                prof = parse_profile(
                    {"kind": "step", "t0": t0, "value": 1.0}, source=source, key=f"{key}.t0"
                )
            else:
                raise ConfigError(
                    "a failure needs t0 (or a profile)", source=source, key=f"{key}.t0"
                )
        else:
            if "t0" in item:
                raise ConfigError(
                    "t0 belongs inside the profile table for loss and bias faults",
                    source=source,
                    key=f"{key}.t0",
                )
            if "profile" not in item:
                raise ConfigError("missing required key", source=source, key=f"{key}.profile")
            prof = parse_profile(item["profile"], source=source, key=f"{key}.profile")
        out.append(FaultSpec(actuator=actuator, type=ftype, profile=prof))
    return tuple(out)


def _parse_disturbances(raw: Any, source: str | None) -> tuple[DisturbanceSpec, ...]:
    if not isinstance(raw, list):
        raise ConfigError(
            "expected an array of tables [[disturbances]]", source=source, key="disturbances"
        )
    out = []
    for k, item in enumerate(raw):
        key = f"disturbances[{k}]"
        if not isinstance(item, dict):
            raise ConfigError(f"expected a table, got {item!r}", source=source, key=key)
        rest = {n: v for n, v in item.items() if n != "profile"}
        if "profile" not in item:
            raise ConfigError("missing required key", source=source, key=f"{key}.profile")
        prof = parse_profile(item["profile"], source=source, key=f"{key}.profile")
        tmp = parse(_DistHead, rest, source=source, prefix=key)
        out.append(DisturbanceSpec(kind=tmp.kind, axis=tmp.axis, profile=prof))
    return tuple(out)


@dataclass(frozen=True)
class _DistHead:
    kind: Literal["force", "torque", "accel", "ang_accel"]
    axis: Literal["x", "y", "z"]


def set_dotted(
    data: dict[str, Any],
    dotted: str,
    value: Any,
    *,
    source: str | None = None,
    origin: str = "--set",
) -> None:
    """``data[a][b]... = value`` for ``dotted = "a.b..."`` (digits index arrays).

    ``origin`` names the flag that asked for it (``--set k=v``, ``--seed``). A path through a
    value that is not a table (``sim = 5`` in the file, then ``--seed``) is a ConfigError naming
    the file and the key that is not a table, never a TypeError. (Campaigns call it too, and
    catch the ConfigError as the ValueError it also is.)
    """
    parts = dotted.split(".")
    if not all(parts):
        raise ConfigError(f"{origin}: empty part in the key {dotted!r}", key="--set")
    cur: Any = data
    for i, p in enumerate(parts):
        here = ".".join(parts[:i])
        last = i == len(parts) - 1
        if isinstance(cur, dict):
            if last:
                cur[p] = value
                return
            if p not in cur:
                cur[p] = [] if parts[i + 1].isdigit() else {}
            cur = cur[p]
        elif isinstance(cur, list):
            if not p.isdigit():
                raise ConfigError(
                    f"{origin}: {here} is an array; expected an index, got {p!r}",
                    source=source,
                    key=here,
                )
            idx = int(p)
            if idx >= len(cur):
                raise ConfigError(
                    f"{origin}: {here} has {len(cur)} entries; index {idx} is out of range",
                    source=source,
                    key=here,
                )
            if last:
                cur[idx] = value
                return
            cur = cur[idx]
        else:
            raise ConfigError(
                f"expected a table, got {cur!r} (so {origin} cannot set {dotted})",
                source=source,
                key=here,
            )


def parse_override(text: str) -> tuple[str, Any]:
    """``key.path=value``: the value is one TOML value; a bare word (no quotes) is a string.

    ``tomllib`` parses ``v = <value>`` as a whole document, so a value with a line break could
    define more keys (``"1\\nsim2 = 5"``) that would be dropped without a word: anything but one
    value is an error.
    """
    if "=" not in text:
        raise ConfigError(f"--set expects key=value, got {text!r}", key="--set")
    key, _, val = text.partition("=")
    key, val = key.strip(), val.strip()
    if not key:
        raise ConfigError(f"--set expects key=value, got {text!r}", key="--set")
    try:
        doc = tomllib.loads(f"v = {val}")
    except tomllib.TOMLDecodeError:
        if "\n" in val or "\r" in val:
            raise ConfigError(
                f"--set {text!r}: expected one TOML value, got several lines", key="--set"
            ) from None
        return key, val  # a bare word: a string
    extra = sorted(set(doc) - {"v"})
    if extra:
        raise ConfigError(
            f"--set {text!r}: expected one TOML value; the text also defines "
            f"{', '.join(extra)}",
            key="--set",
        )
    return key, doc["v"]


def scenario_from_dict(
    data: dict[str, Any], *, source: str | None = None, resolve_gains: bool = True
) -> Scenario:
    """Validate a raw scenario table."""
    if not isinstance(data, dict):
        raise ConfigError("a scenario must be a table", source=source)
    unknown = sorted(set(data) - _TOP)
    if unknown:
        raise ConfigError(
            f"unknown top-level key {unknown[0]!r}; expected one of {', '.join(sorted(_TOP))}",
            source=source,
            key=unknown[0],
        )
    if "sim" not in data:
        raise ConfigError("missing required table [sim]", source=source, key="sim")
    kw: dict[str, Any] = {}
    simple = {
        "sim": SimSpec,
        "initial": InitialSpec,
        "reference": ReferenceSpec,
        "controller": ControllerSpec,
        "observer": ObserverSpec,
        "wind": WindSpec,
        "sensors": SensorsSpec,
        "output": OutputSpec,
        "arena": ArenaSpec,
    }
    for name, cls in simple.items():
        if name in data:
            kw[name] = parse(cls, data[name], source=source, prefix=name)
    for name in ("name", "description"):
        if name in data:
            kw[name] = convert(str, data[name], name, source)
    if "faults" in data:
        kw["faults"] = _parse_faults(data["faults"], source)
    if "disturbances" in data:
        kw["disturbances"] = _parse_disturbances(data["disturbances"], source)
    sc = Scenario(source=source, **kw)
    if resolve_gains:
        sc = resolve(sc)
    return sc


def resolve(sc: Scenario) -> Scenario:
    """Validate the controller/observer gains against their dataclasses; fill in defaults."""
    from uav_mj.control.registry import controller_class, observer_class

    try:
        cls = controller_class(sc.controller.name)
    except ConfigError as exc:  # the registry knows the name, not the file or the key
        raise ConfigError(bare(exc), source=sc.source, key="controller.name") from exc
    gains = parse(cls.Gains, sc.controller.gains, source=sc.source, prefix="controller.gains")
    ctrl = dataclasses.replace(sc.controller, gains=to_dict(gains))
    obs = sc.observer
    if obs.enabled:
        try:
            ocls = observer_class(obs.name)
        except ConfigError as exc:
            raise ConfigError(bare(exc), source=sc.source, key="observer.name") from exc
        og = parse(ocls.Gains, obs.gains, source=sc.source, prefix="observer.gains")
        obs = dataclasses.replace(obs, gains=to_dict(og))
    for k, f in enumerate(sc.faults):
        if f.type == "failure" and f.profile.kind != "step":
            raise ConfigError(
                f"a failure is a step (rotor dead from t0); got a {f.profile.kind!r} profile",
                source=sc.source,
                key=f"faults[{k}].profile",
            )
    if sc.controller.knowledge == "estimated" and not obs.enabled:
        raise ConfigError(
            "knowledge = 'estimated' needs an observer bank: set [observer] enabled = true",
            source=sc.source,
            key="controller.knowledge",
        )
    return dataclasses.replace(sc, controller=ctrl, observer=obs)


def load_scenario(
    path: str | Path,
    overrides: list[str] | tuple[str, ...] = (),
    *,
    seed: int | None = None,
    duration: float | None = None,
) -> Scenario:
    """Read, override (``--set``), validate and resolve a scenario file.

    Every problem is a :class:`ConfigError` naming the file (:func:`uav_mj.config.read_toml`:
    a folder, a binary file, an unreadable one), the key and what was expected.
    """
    src = str(Path(path))
    data = read_toml(path, what="scenario file")
    for text in overrides:
        key, value = parse_override(text)
        set_dotted(data, key, value, source=src, origin=f"--set {text!r}")
    # --seed and --duration go through the same path as --set: a [sim] that is not a table is
    # the same one-line error
    if seed is not None:
        set_dotted(data, "sim.seed", seed, source=src, origin="--seed")
    if duration is not None:
        set_dotted(data, "sim.duration_s", duration, source=src, origin="--duration")
    return scenario_from_dict(data, source=src)


def check_faults_in_flight(sc: Scenario) -> None:
    """Reject a fault that starts at or after the end of the flight.

    It never acts, so every figure computed for it (recovery time, RMSE after onset) would
    describe something that did not happen. Campaigns reject their swept fault with the same
    message; ``uav-mj fly`` applies it to every fault of the scenario.
    """
    end = sc.sim.duration_s
    for k, f in enumerate(sc.faults):
        if f.t0 >= end:
            key = f"faults[{k}].t0" if f.type == "failure" else f"faults[{k}].profile.t0"
            raise ConfigError(
                f"the fault starts at {f.t0:g} s, after the flight ends "
                f"(sim.duration_s = {end:g} s)",
                source=sc.source,
                key=key,
            )


def scenario_to_dict(sc: Scenario) -> dict[str, Any]:
    """The fully resolved scenario as a TOML-ready table (defaults filled in)."""
    d = to_dict(sc)
    d.pop("source", None)
    return d


def dump_scenario(sc: Scenario, path: str | Path) -> None:
    """Write the resolved scenario (``scenario.toml`` of a run folder)."""
    import tomli_w

    Path(path).write_text(tomli_w.dumps(scenario_to_dict(sc)))
