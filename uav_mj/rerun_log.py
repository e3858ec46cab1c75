"""The Rerun recording of a flight (``flight.rrd``), logged in columns.

Nothing is logged inside the physics loop: the finished trace (arrays at the control rate, see
:mod:`uav_mj.trace`) is sent with one ``send_columns`` call per entity. Rerun's cost is mostly
per row of each entity (a row id and a time stamp, compressed and written), so each plot of the
default blueprint is one entity holding all its series as one multi-instance ``Scalars``
column, and an entity whose series are all piecewise constant (fault truth, the diagnosed
class) is logged only at the samples on both sides of each change, which reproduces it exactly.
The vehicle is the airframe's own MJCF geometry, logged once (static) in the vehicle frame and
moved by one ``Transform3D`` column. :class:`Recording` writes it in two parts, which
:func:`uav_mj.runner.fly_run` runs on a thread of its own: the fixed part during the flight,
the columns beside ``trace.npz`` (docs/outputs.md "Cost" has the numbers).

Timeline ``sim_time`` (a duration: seconds of simulated time). Entity tree (docs/outputs.md),
SI units as in ``trace.npz``; ``<act>`` is each actuator's MJCF name (``rotor1`` …)::

    position                  x, y, z, x_ref, y_ref, z_ref           m      pos_w, ref_pos_w
    attitude                  roll, pitch, yaw, roll_des …           rad    euler_rpy, desired_rpy
    rates                     p, q, r                                rad/s  omega_b
    rotors                    <act> cmd …, <act> applied …           N      thrust_cmd,
                                                                            actuator_force
    actuators/<act>           cmd, applied (a wrench airframe's channels, instead of rotors)
    faults/gain               <act> truth …, <act> estimate … (bank)        fault_gain, est_gain
    faults/bias               <act> bias …                           N      fault_bias
    faults/class              <act> class … (with a bank)                   fault_class
    faults/onsets             TextLog: scheduled fault onsets (truth)
    diagnosis                 TextLog: the observer bank's events (and a divergence)
    world/vehicle             Transform3D (pos_w, quat_wxyz) at ≤ 200 Hz, moving
      geometry/{boxes,capsules,cylinders,ellipsoids,meshes}   the MJCF visual geoms (static)
      rotors                  the rotor discs, coloured by fault truth where it changes
      thrust                  arrows ∝ applied force (at ≤ 50 Hz)
    world/path, world/reference   LineStrips3D: flown and reference paths (≤ 4000 points)
    video                     AssetVideo (flight.mp4) + VideoFrameReference per frame
    scenario                  TextDocument: the resolved scenario (TOML)
"""

from __future__ import annotations

import functools
import time
import uuid
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from uav_mj.rotations import quat_wxyz_to_xyzw

if TYPE_CHECKING:
    import rerun as rr
    import rerun.blueprint as rrb

    from uav_mj.simulation import FlightResult

TIMELINE = "sim_time"
APPLICATION_ID = "uav_mj"
#: 3-D thrust arrows: at most this rate (the plots keep the full control rate).
ARROW_RATE_HZ = 50.0
#: 3-D pose (world/vehicle): at most this rate; it is drawn, the plots carry the numbers.
POSE_RATE_HZ = 200.0
#: Points of world/path and world/reference at most.
PATH_POINTS = 4000

_AXIS_RGB = {"x": (220, 50, 47), "y": (40, 160, 60), "z": (38, 110, 210)}
_RPY_RGB = {"roll": (220, 50, 47), "pitch": (40, 160, 60), "yaw": (38, 110, 210)}
_PQR_RGB = {"p": (220, 50, 47), "q": (40, 160, 60), "r": (38, 110, 210)}
_HEALTHY = (40, 200, 80)
_DEGRADED = (255, 140, 0)
_FAILED = (240, 20, 20)


def time_column(t: np.ndarray | list[float]) -> rr.TimeColumn:
    """``sim_time`` column from seconds, rounded to whole nanoseconds (not truncated)."""
    import rerun as rr

    ns = np.round(np.asarray(t, dtype=float) * 1e9).astype(np.int64)
    return rr.TimeColumn(TIMELINE, duration=ns.astype("timedelta64[ns]"))


def _lighter(rgb: tuple[int, int, int]) -> tuple[int, int, int]:
    return tuple(int(c + 0.55 * (255 - c)) for c in rgb)  # type: ignore[return-value]


def actuator_root(res: FlightResult) -> str:
    """``rotors`` for rotor airframes, ``actuators`` for the channel actuators of a wrench one."""
    return "rotors" if res.params.kind == "rotor" else "actuators"


Series = tuple[str, int, str, tuple[int, int, int]]  # trace key, column, legend, colour


def scalar_entities(res: FlightResult) -> dict[str, list[Series]]:
    """Entity path → its series (trace key, column, legend name, colour), in logging order.

    Each entity is one multi-instance ``Scalars`` column: one row id and one time stamp per
    sample for all its series. Rerun's cost is mostly per row of each entity (a 20 000-sample
    entity costs about as much as 10 more series in it), so there is one entity per plot of
    the default blueprint: the flown position with its reference, the attitude with the
    controller's desired one, the body rates, every rotor's command and applied force (one plot:
    a faulty rotor's pair splits, the others overlap; a wrench airframe's channels differ in
    unit and keep one entity and plot each), the effectiveness truth with the bank's estimate,
    the bias truth and the diagnosed class. An entity whose series are all piecewise constant
    is logged only around its changes.
    """
    out: dict[str, list[Series]] = {}
    xyz, rpy = "xyz", ("roll", "pitch", "yaw")
    out["position"] = [("pos_w", k, a, _AXIS_RGB[a]) for k, a in enumerate(xyz)] + [
        ("ref_pos_w", k, f"{a}_ref", _lighter(_AXIS_RGB[a])) for k, a in enumerate(xyz)
    ]
    out["attitude"] = [("euler_rpy", k, a, _RPY_RGB[a]) for k, a in enumerate(rpy)] + [
        ("desired_rpy", k, f"{a}_des", _lighter(_RPY_RGB[a])) for k, a in enumerate(rpy)
    ]
    out["rates"] = [("omega_b", k, a, _PQR_RGB[a]) for k, a in enumerate("pqr")]
    tr = res.trace
    # an observer flew (its gains are recorded): known before the flight, so the plan of a
    # recording opened during it (:class:`Recording`) is the plan of the finished one
    has_bank = res.observer_gains is not None
    names = res.params.actuator_names
    hue = [_hue(i, len(names)) for i in range(len(names))]
    if actuator_root(res) == "rotors":
        out["rotors"] = [
            ("thrust_cmd", i, f"{n} cmd", _darker(hue[i])) for i, n in enumerate(names)
        ] + [("actuator_force", i, f"{n} applied", hue[i]) for i, n in enumerate(names)]
    else:
        for i, n in enumerate(names):
            out[f"actuators/{n}"] = [
                ("thrust_cmd", i, "cmd", _darker(hue[i])),
                ("actuator_force", i, "applied", hue[i]),
            ]
    out["faults/gain"] = [
        ("fault_gain", i, f"{n} truth", _darker(hue[i])) for i, n in enumerate(names)
    ]
    if has_bank:
        out["faults/gain"] += [
            ("est_gain", i, f"{n} estimate", hue[i]) for i, n in enumerate(names)
        ]
    out["faults/bias"] = [
        ("fault_bias", i, f"{n} bias", _darker(hue[i])) for i, n in enumerate(names)
    ]
    # an observer that estimates biases and an external force (the joint diagnoser) reports
    # them in its telemetry: f̂ beside the bias truth, d̂/m as a plot of its own
    onames = [str(x) for x in tr["obs_telemetry_names"]] if "obs_telemetry_names" in tr else []
    if has_bank and all(f"fhat_{i + 1}" in onames for i in range(len(names))):
        out["faults/bias"] += [
            ("obs_telemetry", onames.index(f"fhat_{i + 1}"), f"{n} estimate", hue[i])
            for i, n in enumerate(names)
        ]
    if has_bank:
        out["faults/class"] = [
            ("fault_class", i, f"{n} class", hue[i]) for i, n in enumerate(names)
        ]
    if has_bank and all(f"dhat_{a}" in onames for a in xyz):
        out["diagnosis/external_accel"] = [
            ("obs_telemetry", onames.index(f"dhat_{a}"), f"d̂ {a}", _AXIS_RGB[a]) for a in xyz
        ]
    return out


def change_points(x: np.ndarray) -> np.ndarray | None:
    """The sample indices that describe ``x`` (n,) or (n, k) exactly if it is piecewise
    constant, else None (log it at full rate).

    The first and last samples and the samples on both sides of every change of any column:
    drawn with linear interpolation, or queried latest-at, they give the full-rate series back
    exactly. ``x`` is sparse when that keeps at most a quarter of its samples.
    """
    X = x.reshape(len(x), -1)
    n = len(X)
    if n < 8:
        return None
    # one column's changes are among all columns' changes: a first column that changes too
    # often settles it at 1/k of the cost (the continuous signals, which are most of them)
    if 2 * np.count_nonzero(X[1:, 0] != X[:-1, 0]) + 2 > n // 4:
        return None
    # NaN != NaN: a NaN series is never sparse. Column by column: NumPy's any(axis=1) over
    # rows of a few values costs 3-5× more than k whole-column comparisons
    changed = X[1:, 0] != X[:-1, 0]
    for c in range(1, X.shape[1]):
        changed |= X[1:, c] != X[:-1, c]
    ch = np.flatnonzero(changed) + 1
    if 2 * len(ch) + 2 > n // 4:
        return None
    return np.unique(np.concatenate(([0, n - 1], ch - 1, ch)))


def _stacked(tr: Any, ser: list[Series]) -> np.ndarray:
    """(n, len(ser)) float: the series' columns side by side, copied a whole array at a time
    where consecutive series are consecutive columns of one trace key (most of them)."""
    X = np.empty((len(tr["t"]), len(ser)))
    i = 0
    while i < len(ser):
        key, c0 = ser[i][0], ser[i][1]
        j = i + 1
        while j < len(ser) and ser[j][0] == key and ser[j][1] == c0 + (j - i):
            j += 1
        a = np.asarray(tr[key])
        X[:, i:j] = a.reshape(len(a), -1)[:, c0 : c0 + (j - i)]
        i = j
    return X


def _packed(rgb: tuple[int, int, int]) -> int:
    """0xRRGGBBAA: Rerun converts a packed colour ~10× faster than a tuple."""
    return (rgb[0] << 24) | (rgb[1] << 16) | (rgb[2] << 8) | 0xFF


def _hue(i: int, n: int) -> tuple[int, int, int]:
    import colorsys

    r, g, b = colorsys.hsv_to_rgb(i / max(1, n), 0.75, 0.95)
    return (round(255 * r), round(255 * g), round(255 * b))


def _darker(rgb: tuple[int, int, int]) -> tuple[int, int, int]:
    return tuple(int(0.6 * c) for c in rgb)  # type: ignore[return-value]


def default_blueprint(res: FlightResult, *, video: bool = False) -> rrb.Blueprint:
    """3-D view (+ video, event log) | position, attitude, rates | rotors, faults."""
    import rerun.blueprint as rrb

    root = actuator_root(res)
    names = res.params.actuator_names
    left: list[Any] = [rrb.Spatial3DView(origin="world", name="3-D")]
    if video:
        left.append(rrb.Spatial2DView(origin="video", name="Video"))
    left.append(
        rrb.TextLogView(origin="/", contents=["/diagnosis", "/faults/onsets"], name="Events")
    )
    shares = [3, 3, 1] if video else [4, 1]
    middle = rrb.Vertical(
        rrb.TimeSeriesView(origin="position", name="Position (m)"),
        rrb.TimeSeriesView(origin="attitude", name="Attitude (rad)"),
        rrb.TimeSeriesView(origin="rates", name="Body rates (rad/s)"),
    )
    if root == "rotors":
        actuators: Any = rrb.TimeSeriesView(
            origin="rotors", name="Rotor thrust: cmd vs applied (N)"
        )
    else:
        actuators = rrb.Grid(
            *[rrb.TimeSeriesView(origin=f"actuators/{n}", name=f"{n} (N, N·m)") for n in names],
            grid_columns=2,
        )
    views = [
        actuators,
        rrb.TimeSeriesView(origin="faults/gain", name="Effectiveness: truth vs estimate"),
        rrb.TimeSeriesView(
            origin="faults",
            contents=["faults/bias", "faults/class"],
            name="Bias (truth, estimate) and diagnosed class",
        ),
    ]
    onames = res.trace.get("obs_telemetry_names", [])
    if {"dhat_x", "dhat_y", "dhat_z"} <= {str(x) for x in onames}:
        views.append(rrb.TimeSeriesView(origin="diagnosis/external_accel",
                                        name="External acceleration estimate (m/s²)"))
    right = rrb.Vertical(*views, row_shares=[2, *([1] * (len(views) - 1))])
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(*left, row_shares=shares),
            middle,
            right,
            column_shares=[4, 3, 3],
        ),
        rrb.TimePanel(state="expanded"),
        collapse_panels=False,
    )


def _decimate(n: int, max_n: int) -> np.ndarray:
    """Indices of at most ``max_n`` evenly spaced samples out of ``n`` (first and last kept)."""
    if n <= max_n:
        return np.arange(n)
    return np.linspace(0, n - 1, max_n).round().astype(int)  # spaced > 1 apart: distinct


def _every(n: int, step: int) -> np.ndarray:
    """0, step, 2·step, … and the last index n − 1."""
    idx = np.arange(0, n, step)
    return idx if not n or idx[-1] == n - 1 else np.append(idx, n - 1)


#: MuJoCo's viewer shows geom groups 0–2 by default (the airframes put collision geoms in 3).
VISUAL_GROUPS = (0, 1, 2)
_HEALTH_PACKED = np.array([_packed(c) for c in (_HEALTHY, _DEGRADED, _FAILED)], dtype=np.uint32)


@dataclass(frozen=True)
class VehicleGeometry:
    """The visual geoms of the vehicle's root body (and the bodies welded to it), in its frame.

    ``shapes`` maps an archetype (``boxes``, ``capsules``, ``cylinders``, ``ellipsoids``,
    ``meshes``) to its keyword arguments; ``discs`` holds the rotor discs, one per actuator in
    actuator order (the cylinder geom at each rotor's site; a thin disc drawn from the rotor's
    position and axis where the model has none), taken out of ``cylinders``.
    """

    shapes: dict[str, dict[str, Any]]
    discs: dict[str, np.ndarray] | None


def _rgba(model: Any, g: int) -> np.ndarray:
    """A geom's colour as MuJoCo's viewer draws it: its material's unless its own is set."""
    rgba = model.geom_rgba[g]
    mat = model.geom_matid[g]
    if mat >= 0 and np.allclose(rgba, (0.5, 0.5, 0.5, 1.0)):
        return model.mat_rgba[mat]
    return rgba


def _pack_rgba(rgba: np.ndarray) -> np.ndarray:
    c = np.clip(np.round(np.asarray(rgba, dtype=float) * 255.0), 0, 255).astype(np.uint32)
    c = c.reshape(-1, 4)
    return (c[:, 0] << 24) | (c[:, 1] << 16) | (c[:, 2] << 8) | c[:, 3]


def _z_to_xyzw(a: np.ndarray) -> np.ndarray:
    """The shortest rotation taking +z to the unit vector ``a``, as a quaternion (x, y, z, w)."""
    q = np.array([-a[1], a[0], 0.0, 1.0 + a[2]])  # (z × a, 1 + z·a), normalised below
    n = np.linalg.norm(q)
    return np.array([1.0, 0.0, 0.0, 0.0]) if n < 1e-9 else q / n


def vehicle_geometry(model: Any, rotors: tuple[str, ...] = ()) -> VehicleGeometry:
    """Export the compiled model's visual geoms of the vehicle, once, for static logging.

    The vehicle is the body with the free joint; every geom whose body is welded to it (no joint
    of its own in between) is placed in the vehicle's frame from the model's reference pose
    (``mj_kinematics`` at ``qpos0``). A geom on a jointed child body would need its own pose
    per sample, which the trace does not hold: such geoms are left out.

    ``rotors``: names of the rotor actuators (site transmissions), whose discs are coloured by
    fault truth; each gets the cylinder geom centred within its radius of the actuator's site
    with its axis along the site's z (the thrust axis), the widest if several (the propeller,
    not the motor), or else a thin disc of 0.45 arm lengths at the site.
    """
    import mujoco

    free = np.flatnonzero(model.jnt_type == mujoco.mjtJoint.mjJNT_FREE)
    if not len(free):
        return VehicleGeometry({}, None)
    root = int(model.jnt_bodyid[free[0]])
    welded = np.zeros(model.nbody, dtype=bool)
    welded[root] = True
    for b in range(root + 1, model.nbody):  # parents come before children in MuJoCo's order
        welded[b] = welded[model.body_parentid[b]] and model.body_jntnum[b] == 0
    d = mujoco.MjData(model)
    mujoco.mj_kinematics(model, d)
    r0 = d.xmat[root].reshape(3, 3)
    p0 = d.xpos[root]
    geoms = [
        g
        for g in range(model.ngeom)
        if welded[model.geom_bodyid[g]] and model.geom_group[g] in VISUAL_GROUPS
    ]
    pos = {g: r0.T @ (d.geom_xpos[g] - p0) for g in geoms}
    rot = {g: r0.T @ d.geom_xmat[g].reshape(3, 3) for g in geoms}

    def quat_xyzw(r: np.ndarray) -> np.ndarray:
        q = np.empty(4)
        mujoco.mju_mat2Quat(q, r.ravel())
        return quat_wxyz_to_xyzw(q)

    gt = mujoco.mjtGeom
    by_type: dict[int, list[int]] = {}
    for g in geoms:
        by_type.setdefault(int(model.geom_type[g]), []).append(g)
    discs: dict[str, np.ndarray] | None = None
    taken: set[int] = set()
    if rotors:
        sites = []
        for name in rotors:
            a = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, name)
            sites.append(int(model.actuator_trnid[a, 0]))
        site_p = np.array([r0.T @ (d.site_xpos[s] - p0) for s in sites])
        site_z = np.array([r0.T @ d.site_xmat[s].reshape(3, 3)[:, 2] for s in sites])
        arm = float(np.max(np.linalg.norm(site_p, axis=1)))
        cyl = by_type.get(int(gt.mjGEOM_CYLINDER), [])
        cols: dict[str, list[Any]] = {k: [] for k in ("centers", "quaternions", "radii", "lengths")}
        for sp, sz in zip(site_p, site_z, strict=True):
            near = [
                g
                for g in cyl
                if g not in taken
                and np.linalg.norm(pos[g] - sp) < model.geom_size[g][0]
                and abs(rot[g][:, 2] @ sz) > 0.99
            ]
            if near:
                g = max(near, key=lambda g: model.geom_size[g][0])
                taken.add(g)
                disc = (pos[g], quat_xyzw(rot[g]), model.geom_size[g][0], 2 * model.geom_size[g][1])
            else:
                disc = (sp, _z_to_xyzw(sz), 0.45 * arm, 0.004 * arm)
            for k, v in zip(("centers", "quaternions", "radii", "lengths"), disc, strict=True):
                cols[k].append(v)
        discs = {k: np.array(v, dtype=float) for k, v in cols.items()}

    def common(gs: list[int]) -> dict[str, Any]:
        return {
            "quaternions": np.array([quat_xyzw(rot[g]) for g in gs]),
            "colors": _pack_rgba(np.array([_rgba(model, g) for g in gs])),
        }

    shapes: dict[str, dict[str, Any]] = {}
    gs = by_type.get(int(gt.mjGEOM_BOX), [])
    if gs:
        shapes["boxes"] = {
            "half_sizes": model.geom_size[gs],
            "centers": np.array([pos[g] for g in gs]),
            **common(gs),
        }
    gs = by_type.get(int(gt.mjGEOM_CAPSULE), [])
    if gs:  # Rerun's capsule runs from its translation along +z; MuJoCo's is centred
        shapes["capsules"] = {
            "lengths": 2 * model.geom_size[gs, 1],
            "radii": model.geom_size[gs, 0],
            "translations": np.array([pos[g] - rot[g][:, 2] * model.geom_size[g][1] for g in gs]),
            **common(gs),
        }
    gs = [g for g in by_type.get(int(gt.mjGEOM_CYLINDER), []) if g not in taken]
    if gs:
        shapes["cylinders"] = {
            "lengths": 2 * model.geom_size[gs, 1],
            "radii": model.geom_size[gs, 0],
            "centers": np.array([pos[g] for g in gs]),
            **common(gs),
        }
    gs = by_type.get(int(gt.mjGEOM_ELLIPSOID), []) + by_type.get(int(gt.mjGEOM_SPHERE), [])
    if gs:
        sphere = (model.geom_type[gs] == gt.mjGEOM_SPHERE)[:, None]
        size = model.geom_size[gs]
        shapes["ellipsoids"] = {
            "half_sizes": np.where(sphere, size[:, :1], size),  # a sphere: size = (r, 0, 0)
            "centers": np.array([pos[g] for g in gs]),
            **common(gs),
        }
    gs = by_type.get(int(gt.mjGEOM_MESH), [])
    if gs:  # one mesh: every mesh geom's triangles, moved into the vehicle frame
        verts, faces, vcol, base = [], [], [], 0
        for g in gs:
            m = model.geom_dataid[g]
            va, fa = model.mesh_vertadr[m], model.mesh_faceadr[m]
            v = model.mesh_vert[va : va + model.mesh_vertnum[m]]
            f = model.mesh_face[fa : fa + model.mesh_facenum[m]]
            verts.append(pos[g] + v @ rot[g].T)
            faces.append(f + base)
            vcol.append(np.full(len(v), _pack_rgba(_rgba(model, g))[0], dtype=np.uint32))
            base += len(v)
        shapes["meshes"] = {
            "vertex_positions": np.concatenate(verts),
            "triangle_indices": np.concatenate(faces),
            "vertex_colors": np.concatenate(vcol),
        }
    return VehicleGeometry(shapes, discs)


@functools.lru_cache(maxsize=8)
def _geometry_archetypes(model_xml: str, rotors: tuple[str, ...]) -> list[tuple[str, Any]]:
    """(entity path, static archetype) of a flight's model, built once per model and process:
    a campaign records many flights of one airframe, and the arrays are the same each time."""
    import mujoco
    import rerun as rr

    geo = vehicle_geometry(mujoco.MjModel.from_xml_string(model_xml), rotors)
    archetype = {
        "boxes": rr.Boxes3D,
        "capsules": rr.Capsules3D,
        "cylinders": rr.Cylinders3D,
        "ellipsoids": rr.Ellipsoids3D,
        "meshes": rr.Mesh3D,
    }
    out = []
    for name, kw in geo.shapes.items():
        solid = {} if name == "meshes" else {"fill_mode": "solid"}
        out.append((f"world/vehicle/geometry/{name}", archetype[name](**kw, **solid)))
    if geo.discs is not None:
        # no colour here: it is temporal (fault truth), and static data would shadow it
        out.append(
            (
                "world/vehicle/rotors",
                rr.Cylinders3D(**geo.discs, labels=list(rotors), fill_mode="solid"),
            )
        )
    return out


def health_state(gain: np.ndarray, bias: np.ndarray) -> np.ndarray:
    """(n, nu) int: 0 healthy, 1 degraded (gain below 1 or a bias), 2 failed (gain ≤ 0), truth."""
    deg = (gain < 1.0 - 1e-9) | (np.abs(bias) > 1e-12)
    return deg.astype(np.int8) + (gain <= 0.0)


def _vehicle_static(rec: rr.RecordingStream, res: FlightResult) -> bool:
    """The static MJCF geometry and the thrust arrows' origins; True when the rotor discs are
    among the geometry (their colours are temporal, :func:`_vehicle_motion`)."""
    import rerun as rr

    p = res.params
    rotors = tuple(p.actuator_names) if p.kind == "rotor" else ()
    shapes: list[tuple[str, Any]] = []
    try:
        shapes = _geometry_archetypes(res.model_xml, rotors) if res.model_xml else []
    except ValueError as exc:  # a scene whose assets live only in memory: no 3-D vehicle
        warnings.warn(
            f"flight.rrd: no vehicle geometry, the flight's model does not compile alone ({exc})",
            stacklevel=2,
        )
    for path, arch in shapes:
        rec.log(path, arch, static=True, strict=True)
    if not rotors:
        return False
    # the origins (the rotor hubs) do not move in the vehicle frame: static, with the style
    rec.log(
        "world/vehicle/thrust",
        rr.Arrows3D.from_fields(origins=np.asarray(p.rotor_pos_b, dtype=float), radii=0.008,
                                colors=_packed((250, 180, 0))),
        static=True,
        strict=True,
    )
    return any(path == "world/vehicle/rotors" for path, _ in shapes)


def _vehicle_motion(rec: rr.RecordingStream, res: FlightResult, t: np.ndarray,
                    discs: bool) -> None:
    """Pose (≤ 200 Hz), rotor health colours where they change, thrust arrows (≤ 50 Hz)."""
    import rerun as rr

    tr, p = res.trace, res.params
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 1.0
    idx = _every(len(t), max(1, round(1.0 / (POSE_RATE_HZ * dt))))
    rec.send_columns(
        "world/vehicle",
        indexes=[time_column(t[idx])],
        columns=rr.Transform3D.columns(
            translation=tr["pos_w"][idx], quaternion=quat_wxyz_to_xyzw(tr["quat_wxyz"][idx])
        ),
        strict=True,
    )
    if p.kind != "rotor":
        return
    # disc colour = fault truth, sent only at the samples where some rotor's state changes
    state = health_state(tr["fault_gain"], tr["fault_bias"])
    if len(state) and discs:
        change = np.flatnonzero(np.any(np.diff(state, axis=0, prepend=state[:1] - 1), axis=1))
        rec.send_columns(
            "world/vehicle/rotors",
            indexes=[time_column(t[change])],
            columns=rr.Cylinders3D.columns(colors=_HEALTH_PACKED[state[change]].ravel()).partition(
                np.full(len(change), p.nu)
            ),
            strict=True,
        )
    # thrust arrows (vehicle frame), decimated: the 3-D view needs no 1 kHz
    pos_b = np.asarray(p.rotor_pos_b, dtype=float)
    axis_b = np.asarray(p.rotor_axis_b, dtype=float)
    arm = float(np.max(np.linalg.norm(pos_b, axis=1)))
    idx = _every(len(t), max(1, round(1.0 / (ARROW_RATE_HZ * dt))))
    force = tr["actuator_force"][idx]
    hover = np.maximum(np.abs(np.asarray(p.hover_ctrl, dtype=float)), 1e-6)
    scale = 0.8 * arm / hover  # hover thrust = 0.8 arm lengths
    vec = force[:, :, None] * scale[None, :, None] * axis_b[None]
    rec.send_columns(
        "world/vehicle/thrust",
        indexes=[time_column(t[idx])],
        columns=rr.Arrows3D.columns(vectors=vec.reshape(-1, 3)).partition(np.full(len(idx), p.nu)),
        strict=True,
    )


class Recording:
    """``flight.rrd`` written in two parts: :meth:`__init__` what the scenario and the model fix
    (the file and its blueprint, the scenario text, each plot's legend, the vehicle's geometry),
    which :func:`uav_mj.runner.fly_run` does on a thread while the flight runs, and
    :meth:`finish` the flight's columns.

    ``plan``: the flight's result, or before the flight :meth:`uav_mj.simulation.Simulation.
    result_stub` (no samples, the same names, params, model and observer). ``video``: whether
    the recording will embed a video (the blueprint's video view).
    """

    def __init__(self, plan: FlightResult, path: str | Path, *, video: bool = False):
        t_import = time.perf_counter()
        import rerun as rr
        import tomli_w

        from uav_mj.scenario import scenario_to_dict

        t0 = time.perf_counter()
        self.import_s = t0 - t_import
        self.path = Path(path)
        sc = plan.scenario
        rec = rr.RecordingStream(APPLICATION_ID, recording_id=uuid.uuid4(), send_properties=False)
        rec.save(self.path, default_blueprint=default_blueprint(plan, video=video))
        self.rec: rr.RecordingStream | None = rec
        try:
            rec.send_recording_name(f"{sc.name} (seed {sc.sim.seed})")
            rec.log(
                "scenario",
                rr.TextDocument(
                    "```toml\n" + tomli_w.dumps(scenario_to_dict(sc)) + "```",
                    media_type="text/markdown",
                ),
                static=True,
                strict=True,
            )
            self.entities = scalar_entities(plan)
            # the static SeriesLines go as raw component batches (the archetype path costs
            # ~0.3 ms of Python per entity)
            d_name = rr.SeriesLines.descriptor_names()
            d_color = rr.SeriesLines.descriptor_colors()
            for ent, ser in self.entities.items():
                rec.log(
                    ent,
                    [
                        rr.components.NameBatch([label for _, _, label, _ in ser]).described(
                            d_name
                        ),
                        rr.components.ColorBatch(
                            np.array([_packed(rgb) for *_, rgb in ser], dtype=np.uint32)
                        ).described(d_color),
                    ],
                    static=True,
                    strict=True,
                )
            self.discs = _vehicle_static(rec, plan)
        except BaseException:
            self.close()
            raise
        self.open_s = time.perf_counter() - t0

    def close(self) -> None:
        """Flush and close the file (what :meth:`finish` ends with; alone: an abandoned
        recording, which the caller removes)."""
        if self.rec is not None:
            rec, self.rec = self.rec, None
            # disconnect flushes the batcher and closes the file (its writer thread is
            # joined): a flush() before it would wait for the writer once more
            rec.disconnect()

    def finish(
        self,
        res: FlightResult,
        *,
        video_path: str | Path | None = None,
        frame_times: np.ndarray | list[float] | None = None,
    ) -> dict[str, Any]:
        """Send the flight's columns and close the file; returns timings for metrics.json."""
        import rerun as rr

        rec = self.rec
        if rec is None:
            raise RuntimeError(f"{self.path}: the recording is closed")
        t0 = time.perf_counter()
        sc = res.scenario
        tr = res.trace
        t = np.asarray(tr["t"], dtype=float)
        has_video = video_path is not None and frame_times is not None and len(frame_times) > 0
        entities = self.entities
        n_sparse = 0
        try:
            if len(t):
                tc = time_column(t)
                d_scalar = rr.Scalars.descriptor_scalars()
                for ent, ser in entities.items():
                    k = len(ser)
                    X = _stacked(tr, ser)
                    keep = change_points(X)
                    index = tc
                    if keep is not None:
                        # piecewise constant: the samples around each change are the series
                        n_sparse += 1
                        index, X = time_column(t[keep]), X[keep]
                    offs = np.arange(0, k * len(X) + 1, k, dtype=np.int32)
                    rec.send_columns(
                        ent,
                        indexes=[index],
                        columns=[
                            rr.ComponentColumn(
                                d_scalar, rr.components.ScalarBatch(X.ravel()), offsets=offs
                            )
                        ],
                        strict=True,
                    )
                _vehicle_motion(rec, res, t, self.discs)
                for ent, key, rgb in (
                    ("world/path", "pos_w", (30, 90, 255)),
                    ("world/reference", "ref_pos_w", (30, 190, 70)),
                ):
                    idx = _decimate(len(t), PATH_POINTS)
                    rec.log(
                        ent,
                        rr.LineStrips3D([tr[key][idx]], colors=_packed(rgb), radii=0.006),
                        static=True,
                        strict=True,
                    )
            if res.events:
                te = np.array([e[0] for e in res.events], dtype=float)
                rec.send_columns(
                    "diagnosis",
                    indexes=[time_column(te)],
                    columns=rr.TextLog.columns(
                        text=[e[1] for e in res.events], level=["WARN"] * len(te)
                    ),
                    strict=True,
                )
            if sc.faults:
                onsets = sorted((f.t0, f"{f.actuator}: {f.type} ({f.profile.kind})")
                                for f in sc.faults)
                rec.send_columns(
                    "faults/onsets",
                    indexes=[time_column([o[0] for o in onsets])],
                    columns=rr.TextLog.columns(
                        text=[f"fault onset (truth) {o[1]}" for o in onsets],
                        level=["INFO"] * len(onsets),
                    ),
                    strict=True,
                )
            if res.diverged:
                rec.send_columns(
                    "diagnosis",
                    indexes=[time_column([float(t[-1]) if len(t) else 0.0])],
                    columns=rr.TextLog.columns(
                        text=[f"flight diverged: {res.divergence}"], level=["ERROR"]
                    ),
                    strict=True,
                )
            if has_video:
                asset = rr.AssetVideo(path=video_path)
                rec.log("video", asset, static=True, strict=True)
                pts = asset.read_frame_timestamps_nanos()
                ft = np.asarray(frame_times, dtype=float)
                k = min(len(pts), len(ft))
                rec.send_columns(
                    "video",
                    indexes=[time_column(ft[:k])],
                    columns=rr.VideoFrameReference.columns_nanos(pts[:k]),
                    strict=True,
                )
        finally:
            self.close()
        t1 = time.perf_counter()
        return {
            # the recording's own time: its two parts, not the flight between them
            "rrd_s": self.open_s + (t1 - t0),
            "rrd_open_s": self.open_s,
            "rrd_import_s": self.import_s,
            "rrd_bytes": self.path.stat().st_size if self.path.exists() else 0,
            "rrd_entities": len(entities),
            "rrd_series": sum(len(v) for v in entities.values()),
            "rrd_entities_sparse": n_sparse,
        }


def write_rrd(
    res: FlightResult,
    path: str | Path,
    *,
    video_path: str | Path | None = None,
    frame_times: np.ndarray | list[float] | None = None,
) -> dict[str, Any]:
    """Write the Rerun recording of a finished flight; returns timings for metrics.json.

    ``video_path`` / ``frame_times``: the flight's mp4 and the simulation time of each of its
    frames (from :class:`uav_mj.render.VideoRecorder`), embedded as an ``AssetVideo``.
    """
    has_video = video_path is not None and frame_times is not None and len(frame_times) > 0
    return Recording(res, path, video=has_video).finish(
        res, video_path=video_path, frame_times=frame_times
    )
