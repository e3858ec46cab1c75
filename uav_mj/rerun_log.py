"""The Rerun recording of a flight (``flight.rrd``), logged in columns after the flight.

Nothing is logged inside the physics loop: the finished trace (arrays at the control rate, see
:mod:`uav_mj.trace`) is sent with one ``send_columns`` call per entity. A Rerun row costs a row
id and a time stamp whatever it holds, so what is plotted together shares an entity, and a
piecewise-constant series (fault truth, a hover reference) is logged only at the samples on
both sides of each change, which reproduces it exactly.

Timeline ``sim_time`` (a duration: seconds of simulated time). Entity tree (docs/outputs.md),
SI units as in ``trace.npz``; ``<act>`` is each actuator's MJCF name (``rotor1`` …; the channels
``thrust``, ``torque_x`` … of a wrench airframe live under ``actuators/`` instead of ``rotors/``)::

    position/{x,y,z}               series x, x_ref …        m      pos_w, ref_pos_w
    attitude/{roll,pitch,yaw}      series roll, roll_des …  rad    euler_rpy, desired_rpy
    rates/{p,q,r}                                           rad/s  omega_b
    rotors/<act>                   series cmd, applied      N      thrust_cmd, actuator_force
    faults/<act>/gain_truth, faults/<act>/bias_truth               fault_gain, fault_bias
    faults/<act>/gain_est, faults/<act>/class  (with a bank)       est_gain, fault_class
    faults/onsets                  TextLog: scheduled fault onsets (truth)
    diagnosis                      TextLog: the observer bank's events (and a divergence)
    world/vehicle                  Transform3D (pos_w, quat_wxyz) at ≤ 200 Hz, with
      body, heading, arms, rotors    static geometry (rotor circles coloured by fault truth),
      thrust                         arrows ∝ applied force (at ≤ 50 Hz)
    world/path, world/reference    LineStrips3D: flown and reference paths (≤ 4000 points)
    video                          AssetVideo (flight.mp4) + VideoFrameReference per frame
    scenario                       TextDocument: the resolved scenario (TOML)
"""

from __future__ import annotations

import time
import uuid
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

    What is plotted together shares an entity (one time column and one row id per sample for
    all its series, which is what a Rerun row costs): each position axis with its reference,
    each attitude angle with the controller's desired value, each actuator's command with the
    force MuJoCo applied.
    """
    out: dict[str, list[Series]] = {}
    for k, ax in enumerate("xyz"):
        c = _AXIS_RGB[ax]
        out[f"position/{ax}"] = [
            ("pos_w", k, ax, c),
            ("ref_pos_w", k, f"{ax}_ref", _lighter(c)),
        ]
    for k, a in enumerate(("roll", "pitch", "yaw")):
        c = _RPY_RGB[a]
        out[f"attitude/{a}"] = [
            ("euler_rpy", k, a, c),
            ("desired_rpy", k, f"{a}_des", _lighter(c)),
        ]
    for k, a in enumerate("pqr"):
        out[f"rates/{a}"] = [("omega_b", k, a, _PQR_RGB[a])]
    root = actuator_root(res)
    tr = res.trace
    has_bank = bool(len(tr["fault_class"])) and bool((tr["fault_class"] >= 0).any())
    names = res.params.actuator_names
    for i, name in enumerate(names):
        c = _hue(i, len(names))
        out[f"{root}/{name}"] = [
            ("thrust_cmd", i, "cmd", _darker(c)),
            ("actuator_force", i, "applied", c),
        ]
    for i, name in enumerate(names):
        c = _hue(i, len(names))
        out[f"faults/{name}/gain_truth"] = [("fault_gain", i, f"{name} gain (truth)", _darker(c))]
        out[f"faults/{name}/bias_truth"] = [("fault_bias", i, f"{name} bias (truth)", _darker(c))]
        if has_bank:
            out[f"faults/{name}/gain_est"] = [("est_gain", i, f"{name} gain (estimated)", c)]
            out[f"faults/{name}/class"] = [("fault_class", i, f"{name} class", c)]
    return out


def change_points(x: np.ndarray) -> list[np.ndarray | None]:
    """Per column of ``x`` (n,) or (n, k): the indices that describe it exactly if it is
    piecewise constant, else None (log it at full rate).

    The first and last samples and the samples on both sides of every change: drawn with
    linear interpolation, or queried latest-at, they give the full-rate series back exactly.
    A column is sparse when that keeps at most a quarter of its samples.
    """
    X = x.reshape(len(x), -1)
    n = len(X)
    if n < 8:
        return [None] * X.shape[1]
    diff = X[1:] != X[:-1]  # NaN != NaN: a NaN series is never sparse
    counts = diff.sum(axis=0)
    out: list[np.ndarray | None] = []
    for j, c in enumerate(counts):
        if 2 * c + 2 > n // 4:
            out.append(None)
            continue
        ch = np.flatnonzero(diff[:, j]) + 1
        out.append(np.unique(np.concatenate(([0, n - 1], ch - 1, ch))))
    return out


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
    unit = "N" if root == "rotors" else "N, N·m"
    rotor_views = [rrb.TimeSeriesView(origin=f"{root}/{n}", name=f"{n} ({unit})") for n in names]
    right = rrb.Vertical(
        rrb.Grid(*rotor_views, grid_columns=2),
        rrb.TimeSeriesView(
            origin="faults",
            contents=[f"faults/{n}/gain_truth" for n in names]
            + [f"faults/{n}/gain_est" for n in names],
            name="Effectiveness: truth vs estimate",
        ),
        rrb.TimeSeriesView(
            origin="faults",
            contents=[f"faults/{n}/bias_truth" for n in names]
            + [f"faults/{n}/class" for n in names],
            name="Bias (truth) and diagnosed class",
        ),
        row_shares=[2, 1, 1],
    )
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


def _circle_b(center: np.ndarray, axis: np.ndarray, radius: float, n: int = 24) -> np.ndarray:
    """A circle of ``radius`` about ``center`` in the plane normal to ``axis`` (body frame)."""
    a = axis / (np.linalg.norm(axis) or 1.0)
    ref = np.array([1.0, 0.0, 0.0]) if abs(a[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(a, ref)
    u /= np.linalg.norm(u)
    v = np.cross(a, u)
    th = np.linspace(0.0, 2 * np.pi, n + 1)
    return center + radius * (np.outer(np.cos(th), u) + np.outer(np.sin(th), v))


def _decimate(n: int, max_n: int) -> np.ndarray:
    """Indices of at most ``max_n`` evenly spaced samples out of ``n`` (first and last kept)."""
    if n <= max_n:
        return np.arange(n)
    return np.unique(np.linspace(0, n - 1, max_n).round().astype(int))


def _every(n: int, step: int) -> np.ndarray:
    """0, step, 2·step, … and the last index n − 1."""
    idx = np.arange(0, n, step)
    return idx if not n or idx[-1] == n - 1 else np.append(idx, n - 1)


def _health_rgb(gain: np.ndarray, bias: np.ndarray) -> np.ndarray:
    """(n, nu, 3) uint8: green healthy, orange degraded, red failed (truth)."""
    out = np.empty((*gain.shape, 3), dtype=np.uint8)
    out[:] = _HEALTHY
    deg = (gain < 1.0 - 1e-9) | (np.abs(bias) > 1e-12)
    out[deg] = _DEGRADED
    out[gain <= 0.0] = _FAILED
    return out


def _log_vehicle(rec: rr.RecordingStream, res: FlightResult, t: np.ndarray) -> None:
    """Pose (≤ 200 Hz), static body geometry, rotor health colours where they change, thrust
    arrows (≤ 50 Hz)."""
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
    pos_b = np.asarray(p.rotor_pos_b, dtype=float)
    axis_b = np.asarray(p.rotor_axis_b, dtype=float)
    arm = float(np.max(np.linalg.norm(pos_b, axis=1))) if len(pos_b) else 0.0
    size = arm if arm > 1e-6 else 0.15  # wrench airframes act at the CoM: a nominal size
    rec.log(
        "world/vehicle/body",
        rr.Boxes3D(
            half_sizes=[[0.3 * size, 0.3 * size, 0.08 * size]],
            colors=_packed((60, 60, 70)),
            fill_mode="solid",
        ),
        static=True,
        strict=True,
    )
    rec.log(
        "world/vehicle/heading",
        rr.Arrows3D(
            vectors=[[0.6 * size, 0.0, 0.0]], colors=_packed((220, 30, 30)), radii=0.01 * size
        ),
        static=True,
        strict=True,
    )
    is_rotor = p.kind == "rotor"
    if is_rotor and arm > 1e-6:
        rec.log(
            "world/vehicle/arms",
            rr.LineStrips3D(
                [[[0.0, 0.0, 0.0], list(c)] for c in pos_b],
                colors=_packed((40, 40, 45)),
                radii=0.012,
            ),
            static=True,
            strict=True,
        )
        circles = [_circle_b(pos_b[i], axis_b[i], 0.45 * arm) for i in range(p.nu)]
        rec.log(
            "world/vehicle/rotors",
            rr.LineStrips3D(circles, radii=0.006, labels=list(p.actuator_names)),
            static=True,
            strict=True,
        )
        # rotor colour = fault truth, logged only where it changes
        rgb = _health_rgb(tr["fault_gain"], tr["fault_bias"])
        change = np.flatnonzero(np.any(np.diff(rgb, axis=0, prepend=rgb[:1] + 1) != 0, axis=(1, 2)))
        if len(change):
            rec.send_columns(
                "world/vehicle/rotors",
                indexes=[time_column(t[change])],
                columns=rr.LineStrips3D.columns(colors=rgb[change].reshape(-1, 3)).partition(
                    np.full(len(change), p.nu)
                ),
                strict=True,
            )
        # thrust arrows (body frame), decimated: the 3-D view needs no 1 kHz
        idx = _every(len(t), max(1, round(1.0 / (ARROW_RATE_HZ * dt))))
        force = tr["actuator_force"][idx]
        hover = np.maximum(np.abs(np.asarray(p.hover_ctrl, dtype=float)), 1e-6)
        scale = 0.8 * arm / hover  # hover thrust = 0.8 arm lengths
        vec = force[:, :, None] * scale[None, :, None] * axis_b[None]
        org = np.broadcast_to(pos_b, vec.shape)
        rec.send_columns(
            "world/vehicle/thrust",
            indexes=[time_column(t[idx])],
            columns=rr.Arrows3D.columns(
                vectors=vec.reshape(-1, 3), origins=np.ascontiguousarray(org).reshape(-1, 3)
            ).partition(np.full(len(idx), p.nu)),
            strict=True,
        )
        rec.log(
            "world/vehicle/thrust",
            rr.Arrows3D.from_fields(radii=0.008, colors=_packed((250, 180, 0))),
            static=True,
            strict=True,
        )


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
    t_import = time.perf_counter()
    import rerun as rr

    from uav_mj.scenario import scenario_to_dict

    t0 = time.perf_counter()
    path = Path(path)
    sc = res.scenario
    tr = res.trace
    t = np.asarray(tr["t"], dtype=float)
    has_video = video_path is not None and frame_times is not None and len(frame_times) > 0
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=uuid.uuid4(), send_properties=False)
    rec.save(path, default_blueprint=default_blueprint(res, video=has_video))
    try:
        rec.send_recording_name(f"{sc.name} (seed {sc.sim.seed})")
        import tomli_w

        rec.log(
            "scenario",
            rr.TextDocument(
                "```toml\n" + tomli_w.dumps(scenario_to_dict(sc)) + "```",
                media_type="text/markdown",
            ),
            static=True,
            strict=True,
        )
        entities = scalar_entities(res)
        n_sparse = 0
        if len(t):
            tc = time_column(t)
            # the static SeriesLines go as raw component batches (the archetype path costs
            # ~0.3 ms of Python per entity), the scalars as one list column per entity
            d_scalar = rr.Scalars.descriptor_scalars()
            d_name = rr.SeriesLines.descriptor_names()
            d_color = rr.SeriesLines.descriptor_colors()
            keys = dict.fromkeys(key for ser in entities.values() for key, *_ in ser)
            sparse = {k: change_points(tr[k]) for k in keys}
            for ent, ser in entities.items():
                k = len(ser)
                X = np.empty((len(t), k))
                for m, (key, col, _, _) in enumerate(ser):
                    X[:, m] = tr[key][:, col]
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
                keeps = [sparse[key][col] for key, col, _, _ in ser]
                index = tc
                if all(kp is not None for kp in keeps):
                    # piecewise constant: the samples around each change are the series
                    n_sparse += 1
                    keep = np.unique(np.concatenate(keeps))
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
            _log_vehicle(rec, res, t)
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
            onsets = sorted((f.t0, f"{f.actuator}: {f.type} ({f.profile.kind})") for f in sc.faults)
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
        rec.flush()
    finally:
        rec.disconnect()
    t1 = time.perf_counter()
    return {
        "rrd_s": t1 - t0,
        "rrd_import_s": t0 - t_import,
        "rrd_bytes": path.stat().st_size if path.exists() else 0,
        "rrd_entities": len(entities),
        "rrd_series": sum(len(v) for v in entities.values()),
        "rrd_entities_sparse": n_sparse,
    }
