"""Assemble the flight scene with dm_control's ``mjcf`` object model.

The airframe file (``models/<name>/<name>.xml``) is the root model, so its MJCF names (rotor
sites, actuators, sensors) stay verbatim in Python. An arena model — floor, light, reference-path
markers, wind indicator, an overview camera — is built as its own ``mjcf.RootElement`` and
attached to it (``root.attach(arena)``; its names get the ``arena/`` prefix). We attach the arena
to the airframe rather than the reverse because MuJoCo allows a free joint only on a top-level
body, and attaching the airframe would move its free joint under an attachment frame and rename
every rotor. After compilation the hot loop uses ``mujoco`` directly.

A **user's model** (``sim.airframe`` = a path to an MJCF file, e.g. a MuJoCo Menagerie drone)
is read with ``mujoco.MjSpec`` instead (it may use features ``dm_control``'s schema does not
know), checked (:func:`uav_mj.params.check_user_airframe`), converted where the testbed needs
it, and gets the same arena, attached through ``MjSpec.attach`` with the same ``arena/``
prefix. The conversions (README "Airframes"):

* rotors without a bias (``<motor>``: ``biastype="none"``) get ``biastype="affine"`` with
  ``biasprm = 0``: the same force, but a bias fault written to ``biasprm[0]`` now acts;
* a model that declares ``<numeric name="motor_tau">`` gets first-order motor lag on its rotors
  (``dyntype="filterexact"``, as the built-ins); by default a user's model keeps its dynamics;
* the sensors the testbed reads (:data:`uav_mj.sensors.SENSOR_NAMES`) that the model lacks are
  added on its ``imu`` site (a site at the vehicle's centre of mass where it has none);
* unnamed actuators are named ``rotor1`` … (faults name actuators);
* mesh and texture folders become absolute, so the returned XML compiles anywhere.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # dm_control probes GL on import; we never need a window

import copy
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from dm_control import mjcf

from uav_mj.config import rng
from uav_mj.errors import ConfigError
from uav_mj.paths import AIRFRAMES, airframe_xml


@dataclass(frozen=True)
class ArenaSpec:
    """What the scenario adds to the airframe."""

    floor_z: float = field(default=-1.0, metadata=rng(doc="m; the flights start in the air"))
    floor_size: float = field(default=20.0, metadata=rng(gt=0))
    #: Marker spheres on the reference path, as model geoms (for MuJoCo's own viewer). Off by
    #: default: even without contacts each static geom costs MuJoCo's collision pipeline time
    #: (80 spheres: 3.7 → 6.2 µs per step on the quad), and our video draws the path itself.
    reference_markers: int = field(default=0, metadata=rng(ge=0, doc="spheres on the path"))
    wind_indicator: bool = True


def build_scene(
    airframe: str,
    arena: ArenaSpec,
    *,
    reference_points: np.ndarray | None = None,
    wind_w: tuple[float, float, float] = (0.0, 0.0, 0.0),
    timestep: float | None = None,
    integrator: str | None = None,
) -> tuple[mujoco.MjModel, str]:
    """Compile the flight scene; returns the model and its MJCF text (for the run folder).

    ``airframe`` is a built-in name or the absolute path of a user's MJCF file (module
    docstring; :class:`uav_mj.scenario.SimSpec` resolves relative paths).

    Building the scene through ``dm_control.mjcf`` costs ≈ 60 ms, more than a 10 s compiled
    flight; a campaign builds the same few scenes hundreds of times. So each process keeps the
    last compiled scenes (keyed by everything that goes into them, the airframe file's
    modification time included) and hands out a copy (``mj_copyModel``): the fault layer writes
    the copy's actuator parameters, never the cached model's.
    """
    path = airframe_xml(airframe)
    pts = None
    if reference_points is not None and arena.reference_markers > 0:
        pts = np.asarray(reference_points, dtype=float).tobytes()
    key = (
        str(path), path.stat().st_mtime_ns, arena, pts, tuple(float(v) for v in wind_w),
        timestep, integrator,
    )
    hit = _SCENES.get(key)
    if hit is None:
        hit = _build_scene(airframe, arena, reference_points, wind_w, timestep, integrator)
        _SCENES[key] = hit
        while len(_SCENES) > _SCENES_MAX:
            _SCENES.pop(next(iter(_SCENES)))
    model, xml = hit
    return copy.copy(model), xml


#: Compiled scenes of this process (oldest first), see :func:`build_scene`.
_SCENES: dict[tuple, tuple[mujoco.MjModel, str]] = {}
_SCENES_MAX = 16


def _build_scene(
    airframe: str,
    arena: ArenaSpec,
    reference_points: np.ndarray | None,
    wind_w: tuple[float, float, float],
    timestep: float | None,
    integrator: str | None,
) -> tuple[mujoco.MjModel, str]:
    a = _arena(arena, reference_points, wind_w)
    if airframe not in AIRFRAMES:
        return _build_user_scene(airframe_xml(airframe), a, timestep, integrator)
    root = mjcf.from_path(str(airframe_xml(airframe)))
    if timestep is not None:
        root.option.timestep = timestep
    if integrator is not None:
        root.option.integrator = integrator
    _visual(root.visual)
    root.attach(a)
    xml = root.to_xml_string()
    model = mujoco.MjModel.from_xml_string(xml, root.get_assets())
    return model, xml


def _visual(visual: object) -> None:
    """Cheap, even rendering (no shadow maps, no multisampling); an mjcf or MjSpec ``visual``."""
    v: Any = visual
    v.quality.shadowsize = 0
    v.quality.offsamples = 0
    v.headlight.ambient = (0.45, 0.45, 0.45)
    v.headlight.diffuse = (0.6, 0.6, 0.6)
    v.headlight.specular = (0.0, 0.0, 0.0)


def _arena(
    arena: ArenaSpec,
    reference_points: np.ndarray | None,
    wind_w: tuple[float, float, float],
) -> mjcf.RootElement:
    """Floor, light, overview camera, reference markers and wind indicator, as a model."""
    a = mjcf.RootElement(model="arena")
    a.asset.add(
        "texture",
        name="grid",
        type="2d",
        builtin="checker",
        rgb1=(0.82, 0.84, 0.86),
        rgb2=(0.72, 0.74, 0.77),
        width=256,
        height=256,
        mark="edge",
        markrgb=(0.6, 0.6, 0.62),
    )
    a.asset.add("material", name="grid", texture="grid", texrepeat=(20, 20), reflectance=0.0)
    s = arena.floor_size
    a.worldbody.add(
        "geom",
        name="floor",
        type="plane",
        size=(s, s, 0.1),
        pos=(0, 0, arena.floor_z),
        material="grid",
        group=0,
    )
    a.worldbody.add(
        "light", name="sun", directional=True, castshadow=False, pos=(0, 0, 10), dir=(0.2, 0.3, -1)
    )
    a.worldbody.add(
        "camera", name="overview", pos=(6.0, -6.0, 6.0), xyaxes=(0.707, 0.707, 0, -0.4, 0.4, 0.82)
    )
    if reference_points is not None and arena.reference_markers > 0 and len(reference_points):
        pts = np.asarray(reference_points)
        idx = np.unique(np.linspace(0, len(pts) - 1, arena.reference_markers).astype(int))
        for k, i in enumerate(idx):
            a.worldbody.add(
                "geom",
                name=f"ref{k}",
                type="sphere",
                size=(0.02,),
                pos=tuple(pts[i]),
                rgba=(0.1, 0.7, 0.2, 0.6),
                contype=0,
                conaffinity=0,
                group=1,
            )
    speed = math.hypot(*wind_w)
    if arena.wind_indicator and speed > 0:
        d = np.array(wind_w) / speed
        start = np.array([-2.0, 2.0, arena.floor_z + 1.0])
        a.worldbody.add(
            "geom",
            name="wind",
            type="capsule",
            fromto=(*start, *(start + d * (0.3 + 0.15 * speed))),
            size=(0.03,),
            rgba=(0.2, 0.5, 1.0, 0.8),
            contype=0,
            conaffinity=0,
            group=1,
        )
    return a


_INTEGRATORS = {
    "Euler": mujoco.mjtIntegrator.mjINT_EULER,
    "RK4": mujoco.mjtIntegrator.mjINT_RK4,
    "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT,
    "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
}

#: MuJoCo sensor type of each sensor the testbed reads (uav_mj.sensors.SENSOR_NAMES), all on
#: the IMU site.
_SENSOR_TYPES = {
    "body_gyro": mujoco.mjtSensor.mjSENS_GYRO,
    "body_linacc": mujoco.mjtSensor.mjSENS_ACCELEROMETER,
    "body_quat": mujoco.mjtSensor.mjSENS_FRAMEQUAT,
    "mocap_pos": mujoco.mjtSensor.mjSENS_FRAMEPOS,
    "mocap_vel": mujoco.mjtSensor.mjSENS_FRAMELINVEL,
}


def _compile(spec: mujoco.MjSpec, source: str) -> mujoco.MjModel:
    try:
        return spec.compile()
    except ValueError as exc:
        msg = " ".join(str(exc).split())
        raise ConfigError(f"MuJoCo cannot compile it: {msg}", source=source,
                          key="sim.airframe") from None


def _build_user_scene(
    path: Path, arena: mjcf.RootElement, timestep: float | None, integrator: str | None
) -> tuple[mujoco.MjModel, str]:
    """A user's MJCF multirotor (module docstring): checked, converted, with the arena."""
    from uav_mj.params import check_user_airframe, find_vehicle_body, motor_lag
    from uav_mj.sensors import SENSOR_NAMES

    src = str(path)
    try:
        spec = mujoco.MjSpec.from_file(src)
    except ValueError as exc:
        msg = " ".join(str(exc).split())
        raise ConfigError(f"not a readable MJCF model: {msg}", source=src,
                          key="sim.airframe") from None
    # the scene's XML is compiled again away from the model's folder (the run folder's
    # model.xml, the Rerun recording's geometry): name its asset folders absolutely
    base = Path(spec.modelfiledir or path.parent)
    for attr in ("meshdir", "texturedir"):
        d = Path(getattr(spec, attr) or ".")
        setattr(spec, attr, str(d if d.is_absolute() else (base / d).resolve()))
    raw = _compile(spec, src)
    check_user_airframe(raw, src)
    tau = motor_lag(raw, src)
    root = find_vehicle_body(raw)

    for i, act in enumerate(spec.actuators):
        if not act.name:
            act.name = f"rotor{i + 1}"
        if act.biastype == mujoco.mjtBias.mjBIAS_NONE:
            # force = gain·ctrl + biasprm·[1, length, velocity] = gain·ctrl: the same physics,
            # but a bias written to biasprm[0] by the fault layer now acts
            act.biastype = mujoco.mjtBias.mjBIAS_AFFINE
            act.biasprm = np.zeros(len(act.biasprm))
        if tau is not None:
            act.dyntype = mujoco.mjtDyn.mjDYN_FILTEREXACT
            dynprm = np.zeros(len(act.dynprm))
            dynprm[0] = tau[act.id]
            act.dynprm = dynprm

    body = next(b for b in spec.bodies if b.id == root)
    imu = mujoco.mj_name2id(raw, mujoco.mjtObj.mjOBJ_SITE, "imu")
    if imu >= 0 and raw.site_bodyid[imu] != root:
        raise ConfigError("its site 'imu' is not on the vehicle body: expected the IMU site "
                          "there (the testbed reads its sensors from it)", source=src,
                          key="sim.airframe")
    for key, name in SENSOR_NAMES.items():
        want = _SENSOR_TYPES[name]
        i = mujoco.mj_name2id(raw, mujoco.mjtObj.mjOBJ_SENSOR, name)
        if i >= 0:
            if raw.sensor_type[i] != want:
                raise ConfigError(
                    f"its sensor {name!r} is a {mujoco.mjtSensor(raw.sensor_type[i]).name}: "
                    f"expected a {want.name} ({key}), or no sensor of that name",
                    source=src, key="sim.airframe")
            continue
        if imu < 0:  # no IMU site: one at the centre of mass, in body axes
            body.add_site(name="imu", pos=raw.body_ipos[root], group=5, size=[0.005, 0, 0])
            imu = 0
        spec.add_sensor(name=name, type=want, objtype=mujoco.mjtObj.mjOBJ_SITE, objname="imu")

    if timestep is not None:
        spec.option.timestep = timestep
    if integrator is not None:
        spec.option.integrator = _INTEGRATORS[integrator]
    _visual(spec.visual)
    spec.attach(mujoco.MjSpec.from_string(arena.to_xml_string()), prefix="arena/",
                frame=spec.worldbody.add_frame())
    model = _compile(spec, src)
    return model, spec.to_xml()
