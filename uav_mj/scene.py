"""Assemble the flight scene with dm_control's ``mjcf`` object model.

The airframe file (``models/<name>/<name>.xml``) is the root model, so its MJCF names (rotor
sites, actuators, sensors) stay verbatim in Python. An arena model — floor, light, reference-path
markers, wind indicator, an overview camera — is built as its own ``mjcf.RootElement`` and
attached to it (``root.attach(arena)``; its names get the ``arena/`` prefix). We attach the arena
to the airframe rather than the reverse because MuJoCo allows a free joint only on a top-level
body, and attaching the airframe would move its free joint under an attachment frame and rename
every rotor. After compilation the hot loop uses ``mujoco`` directly.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # dm_control probes GL on import; we never need a window

import copy
import math
from dataclasses import dataclass, field

import mujoco
import numpy as np
from dm_control import mjcf

from uav_mj.config import rng
from uav_mj.paths import airframe_xml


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
    root = mjcf.from_path(str(airframe_xml(airframe)))
    if timestep is not None:
        root.option.timestep = timestep
    if integrator is not None:
        root.option.integrator = integrator
    root.visual.quality.shadowsize = 0
    root.visual.quality.offsamples = 0
    root.visual.headlight.ambient = (0.45, 0.45, 0.45)
    root.visual.headlight.diffuse = (0.6, 0.6, 0.6)
    root.visual.headlight.specular = (0.0, 0.0, 0.0)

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
    root.attach(a)
    xml = root.to_xml_string()
    model = mujoco.MjModel.from_xml_string(xml, root.get_assets())
    return model, xml
