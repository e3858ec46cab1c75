"""The Rerun recording: valid file, entity tree, values equal to trace.npz, replay command."""

from __future__ import annotations

import json
import shutil
import subprocess
from collections import defaultdict

import mujoco
import numpy as np
import pyarrow as pa
import pytest
import rerun as rr
from conftest import make_scenario

from uav_mj.cli import main
from uav_mj.replay import ReplayError, recording_path, replay, rerun_executable
from uav_mj.rerun_log import _packed, _stacked, change_points, vehicle_geometry, write_rrd
from uav_mj.runner import fly_to_folder
from uav_mj.simulation import Simulation
from uav_mj.trace import load_trace

TABLES = {
    "initial": {"pos_w": [0.0, 0.0, 1.0]},
    "reference": {"kind": "helix", "center_w": [0.0, 1.0, 1.0], "radius": 1.0},
    "faults": [
        {"actuator": "rotor2", "type": "loss", "profile": {"kind": "step", "t0": 0.4, "value": 0.3}}
    ],
}


def _read(path) -> dict[str, dict[str, list]]:
    """entity → column → list of (time ns | None, value) rows, read with Rerun's own reader."""
    out: dict[str, dict[str, list]] = defaultdict(lambda: defaultdict(list))
    for chunk in rr.chunk.RrdReader(path).stream():
        rb = chunk.to_record_batch()
        names = rb.schema.names
        times = (
            rb.column("sim_time").cast(pa.int64()).to_pylist()
            if "sim_time" in names
            else [None] * rb.num_rows
        )
        for name in names:
            if name == "sim_time" or name.startswith("rerun."):
                continue
            for t, v in zip(times, rb.column(name).to_pylist(), strict=True):
                out[chunk.entity_path][name].append((t, v))
    return out


@pytest.fixture(scope="module")
def flown(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    sc = make_scenario(sim={"duration_s": 1.0}, **TABLES)
    fly_to_folder(sc, out)
    return out, load_trace(out / "trace.npz"), _read(out / "flight.rrd")


def test_rrd_passes_rerun_verify(flown):
    out, _, _ = flown
    proc = subprocess.run(
        [rerun_executable(), "rrd", "verify", str(out / "flight.rrd")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_entity_tree(flown):
    _, _, data = flown
    expected = {
        "/position",
        "/attitude",
        "/rates",
        "/rotors",
        "/faults/gain",
        "/faults/bias",
        "/faults/onsets",
        "/world/vehicle",
        "/world/vehicle/geometry/boxes",
        "/world/vehicle/geometry/capsules",
        "/world/vehicle/geometry/cylinders",
        "/world/vehicle/rotors",
        "/world/vehicle/thrust",
        "/world/path",
        "/world/reference",
        "/scenario",
    }
    assert expected <= set(data), sorted(expected - set(data))
    # no observer bank in this flight: no estimate series, no diagnosed class
    assert "/faults/class" not in data
    assert data["/faults/gain"]["SeriesLines:names"][0][1] == [
        f"rotor{i} truth" for i in range(1, 5)
    ]
    # legend names: one multi-instance Scalars entity per plot
    assert data["/position"]["SeriesLines:names"][0][1] == [
        "x",
        "y",
        "z",
        "x_ref",
        "y_ref",
        "z_ref",
    ]
    assert data["/rotors"]["SeriesLines:names"][0][1] == [
        *(f"rotor{i} cmd" for i in range(1, 5)),
        *(f"rotor{i} applied" for i in range(1, 5)),
    ]
    assert rr.chunk.RrdReader(flown[0] / "flight.rrd").blueprints(), "no default blueprint"


def _series(data, entity):
    rows = sorted(data[entity]["Scalars:scalars"], key=lambda r: r[0])
    t = np.array([r[0] for r in rows], dtype=np.int64)
    v = np.array([r[1] for r in rows], dtype=float)
    return t, v


def test_values_equal_trace(flown):
    _, tr, data = flown
    t_ns = np.round(tr["t"] * 1e9).astype(np.int64)
    # continuous: every control sample, no sample dropped, each series exactly the trace's
    for entity in ("/position", "/attitude", "/rates", "/rotors"):
        t, _ = _series(data, entity)
        assert len(t) == len(tr["t"]) and np.array_equal(t, t_ns), entity
    _, v = _series(data, "/position")
    assert np.array_equal(v[:, :3], tr["pos_w"]) and np.array_equal(v[:, 3:], tr["ref_pos_w"])
    _, v = _series(data, "/attitude")
    assert np.array_equal(v[:, :3], tr["euler_rpy"])
    assert np.array_equal(v[:, 3:], tr["desired_rpy"])
    _, v = _series(data, "/rates")
    assert np.array_equal(v, tr["omega_b"])
    _, v = _series(data, "/rotors")
    assert np.array_equal(v[:, :4], tr["thrust_cmd"])
    assert np.array_equal(v[:, 4:], tr["actuator_force"])
    # piecewise constant: logged around its change only, and exactly the trace when held
    t, v = _series(data, "/faults/gain")
    assert len(t) < 10
    held = v[np.searchsorted(t, t_ns, side="right") - 1]
    assert np.array_equal(held, tr["fault_gain"])
    assert held[0, 1] == 1.0 and held[-1, 1] == pytest.approx(0.7)
    # the pose, at 200 Hz (every 5th control sample and the last); Rerun stores transforms in
    # float32 (relative precision 6e-8)
    rows = sorted(data["/world/vehicle"]["Transform3D:translation"], key=lambda r: r[0])
    k = np.searchsorted(t_ns, [r[0] for r in rows])
    assert list(k) == [*range(0, len(t_ns), 5)] + ([len(t_ns) - 1] if (len(t_ns) - 1) % 5 else [])
    pos = np.array([r[1] for r in rows]).reshape(-1, 3)
    assert np.allclose(pos, tr["pos_w"][k], rtol=2e-7, atol=1e-9)
    rows = sorted(data["/world/vehicle"]["Transform3D:quaternion"], key=lambda r: r[0])
    q_xyzw = np.array([r[1] for r in rows]).reshape(-1, 4)
    assert np.allclose(q_xyzw, tr["quat_wxyz"][k][:, [1, 2, 3, 0]], rtol=0, atol=1e-7)
    # the fault onset is a text log entry at its time
    (t_on, text), *_ = data["/faults/onsets"]["TextLog:text"]
    assert t_on == 400_000_000 and "rotor2" in text[0]


def test_pose_at_a_time_is_the_trace_pose(flown):
    """Latest-at the vehicle's pose at an off-grid time: the trace's pose at the last logged
    sample not after it, so the 3-D view shows the vehicle where it was, with no lag."""
    _, tr, data = flown
    rows = sorted(data["/world/vehicle"]["Transform3D:translation"], key=lambda r: r[0])
    t_rows = np.array([r[0] for r in rows])
    for t_query in (0.4567, 0.7123):
        j = np.searchsorted(t_rows, round(t_query * 1e9), side="right") - 1
        i = int(np.argmin(np.abs(tr["t"] - t_rows[j] * 1e-9)))
        assert 0 <= t_query - tr["t"][i] < 0.005  # the pose is at most one 200 Hz step old
        assert np.allclose(rows[j][1], tr["pos_w"][i], rtol=2e-7, atol=1e-9)


def _static_rows(path, entity):
    """component → value of ``entity``'s static chunks; and whether it has temporal chunks."""
    static, temporal = {}, False
    for chunk in rr.chunk.RrdReader(path).stream():
        if chunk.entity_path != entity:
            continue
        if not chunk.is_static:
            temporal = True
            continue
        rb = chunk.to_record_batch()
        for name in rb.schema.names:
            if not name.startswith("rerun."):
                static[name] = rb.column(name).to_pylist()[-1]
    return static, temporal


def _z_axis(q_xyzw) -> np.ndarray:
    """Where the unit quaternion (x, y, z, w) turns +z."""
    x, y, z, w = q_xyzw
    return np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])


def test_vehicle_geometry_is_the_mjcf_and_static(flown):
    """The 3-D vehicle is the airframe's own MJCF visual geoms, logged once (static)."""
    out, _, _ = flown
    rrd = out / "flight.rrd"
    counts = {"boxes": 6, "capsules": 4, "cylinders": 4}  # pixhawk_quad.xml: plates, pixhawk,
    for name, n in counts.items():  # battery, marker; 4 arms; 4 motors (the props are rotors)
        shape, temporal = _static_rows(rrd, f"/world/vehicle/geometry/{name}")
        assert shape and not temporal, name
        assert len(shape[f"{name.capitalize()}3D:colors"]) == n, name
    # arm1 is fromto="0.03 0 0 0.1275 0 0": Rerun's capsule runs from its translation along
    # its rotated +z for its length
    caps, _ = _static_rows(rrd, "/world/vehicle/geometry/capsules")
    p0 = np.array(caps["Capsules3D:translations"][0])
    rot_z = _z_axis(caps["Capsules3D:quaternions"][0])
    ends = sorted([tuple(p0), tuple(p0 + caps["Capsules3D:lengths"][0] * rot_z)])
    assert np.allclose(ends, [(0.03, 0, 0), (0.1275, 0, 0)], atol=1e-6)
    # the rotor discs: the 6-inch props (r = 0.0762 m) at the rotor sites
    discs, temporal = _static_rows(rrd, "/world/vehicle/rotors")
    # their colour follows the fault truth: temporal only (a static colour would shadow it)
    assert temporal and "Cylinders3D:colors" not in discs
    assert np.allclose(discs["Cylinders3D:radii"], 0.0762, atol=1e-7)
    hubs = [(0.1275, 0, 0.027), (0, 0.1275, 0.027), (-0.1275, 0, 0.027), (0, -0.1275, 0.027)]
    assert np.allclose(discs["Cylinders3D:centers"], hubs, atol=1e-6)
    # the thrust arrows start at the hubs (static: they do not move in the vehicle frame)
    arrows, temporal = _static_rows(rrd, "/world/vehicle/thrust")
    assert temporal and np.allclose(arrows["Arrows3D:origins"], hubs, atol=1e-6)


def test_rotor_colours_follow_fault_truth(flown):
    _, _, data = flown
    rows = sorted(data["/world/vehicle/rotors"]["Cylinders3D:colors"], key=lambda r: r[0])
    healthy, degraded = _packed((40, 200, 80)), _packed((255, 140, 0))
    # logged where the truth changes only: at the start, and at rotor2's onset (0.4 s)
    assert [r[0] for r in rows] == [0, 400_000_000]
    assert rows[0][1] == [healthy] * 4
    assert rows[1][1] == [healthy, degraded, healthy, healthy]


def test_vehicle_geometry_meshes_and_welded_bodies():
    """Meshes go into the vehicle frame; a welded child body's geoms come along, a jointed
    child's and the collision group's do not."""
    xml = """<mujoco><asset>
      <mesh name="tet" vertex="0 0 0  0.1 0 0  0 0.1 0  0 0 0.1"/></asset>
      <worldbody><body name="v" pos="1 2 3" euler="0 0 90"><freejoint/>
        <geom type="box" size="0.1 0.1 0.1" rgba="1 0 0 1"/>
        <geom type="sphere" size="0.05" group="3"/>
        <body name="welded" pos="0.5 0 0"><geom type="mesh" mesh="tet" pos="0 0.2 0"/>
          <geom type="sphere" size="0.02" pos="0 0 0.3" rgba="0 0 1 1"/></body>
        <body name="hinged"><joint type="hinge"/><geom type="box" size="1 1 1"/></body>
        <site name="hub" pos="0.4 0 0" zaxis="1 0 0"/>
      </body></worldbody>
      <actuator><general name="rotor1" site="hub" gear="0 0 1 0 0 0"/></actuator></mujoco>"""
    model = mujoco.MjModel.from_xml_string(xml)
    geo = vehicle_geometry(model)
    assert set(geo.shapes) == {"boxes", "ellipsoids", "meshes"} and geo.discs is None
    # a rotor with no cylinder at its site: a thin disc of 0.45 arm lengths, normal to its axis
    disc = vehicle_geometry(model, ("rotor1",)).discs
    assert np.allclose(disc["centers"], [[0.4, 0, 0]]) and np.allclose(disc["radii"], [0.18])
    x, y, z, w = disc["quaternions"][0]
    assert np.allclose(
        [2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)], [1, 0, 0]
    )
    assert len(geo.shapes["boxes"]["centers"]) == 1  # the hinged body's box is left out
    assert np.allclose(geo.shapes["ellipsoids"]["centers"], [[0.5, 0.0, 0.3]])
    assert np.allclose(geo.shapes["ellipsoids"]["half_sizes"], [[0.02] * 3])
    assert geo.shapes["ellipsoids"]["colors"][0] == 0x0000FFFF
    verts = geo.shapes["meshes"]["vertex_positions"]
    tet = np.array([[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0], [0, 0, 0.1]])
    expected = tet + np.array([0.5, 0.2, 0.0])
    assert np.allclose(np.sort(verts, axis=0), np.sort(expected, axis=0), atol=1e-9)
    assert geo.shapes["meshes"]["triangle_indices"].shape == (4, 3)


def test_model_that_does_not_compile_alone_costs_the_geometry_only(tmp_path):
    res = Simulation(make_scenario(sim={"duration_s": 0.1}, **TABLES)).run()
    res.model_xml = '<mujoco><asset><mesh name="m" file="not_here.stl"/></asset></mujoco>'
    with pytest.warns(UserWarning, match="no vehicle geometry"):
        write_rrd(res, tmp_path / "f.rrd")
    data = _read(tmp_path / "f.rrd")
    assert "/world/vehicle" in data and "/position" in data
    assert not any(p.startswith("/world/vehicle/geometry") for p in data)


def test_logged_in_columns_not_rows(flown):
    """One data chunk per entity: what send_columns produces (rr.log would make one per row)."""
    out, _, _ = flown
    counts: dict[str, int] = defaultdict(int)
    for chunk in rr.chunk.RrdReader(out / "flight.rrd").stream():
        if not chunk.is_static:
            counts[chunk.entity_path] += 1
    assert counts["/position"] == 1 and counts["/rotors"] == 1
    assert counts["/world/vehicle"] == 1


@pytest.mark.render
def test_video_frames_in_recording(tmp_path):
    sc = make_scenario(
        sim={"duration_s": 0.5},
        **TABLES,
        output={"video": True, "width": 160, "height": 120, "fps": 20},
    )
    metrics = fly_to_folder(sc, tmp_path)
    data = _read(tmp_path / "flight.rrd")
    assert data["/video"]["AssetVideo:blob"], "no video asset"
    refs = data["/video"]["VideoFrameReference:timestamp"]
    n = metrics["outputs"]["video_frames"]
    assert len(refs) == n == 11  # t = 0, 0.05, …, 0.5 s
    assert [r[0] for r in refs] == [round(k * 0.05e9) for k in range(n)]


def test_events_and_divergence_are_text_logs(tmp_path):
    res = Simulation(make_scenario(sim={"duration_s": 0.3}, **TABLES)).run()
    res.events = [(0.25, "rotor2: gain fault (est. gain 0.70)")]
    res.diverged, res.divergence = True, "test (t = 0.300 s)"
    write_rrd(res, tmp_path / "f.rrd")
    logs = _read(tmp_path / "f.rrd")["/diagnosis"]
    texts = {t: v[0] for t, v in logs["TextLog:text"]}
    assert texts[250_000_000] == "rotor2: gain fault (est. gain 0.70)"
    assert any("diverged" in v for v in texts.values())
    assert {v[0] for _, v in logs["TextLog:level"]} == {"WARN", "ERROR"}


def test_wrench_airframe_uses_actuators_root(tmp_path):
    sc = make_scenario(
        "wrench_quad",
        sim={"duration_s": 0.3},
        initial={"pos_w": [0.0, 0.0, 1.0]},
        reference={"kind": "hover", "pos_w": [0, 0, 1]},
    )
    res = Simulation(sc).run()
    write_rrd(res, tmp_path / "w.rrd")
    data = _read(tmp_path / "w.rrd")
    assert {"/actuators/thrust", "/actuators/torque_x", "/faults/gain"} <= set(data)
    names = data["/faults/gain"]["SeriesLines:names"][0][1]
    assert names == ["thrust truth", "torque_x truth", "torque_y truth", "torque_z truth"]
    assert not any(p.startswith("/rotors") for p in data)
    # its MJCF geometry is drawn, with no rotor discs to colour (it has no rotors)
    assert "/world/vehicle/geometry/boxes" in data and "/world/vehicle/rotors" not in data


def test_no_rrd_when_disabled(tmp_path):
    sc = make_scenario(sim={"duration_s": 0.2}, **TABLES, output={"rrd": False})
    fly_to_folder(sc, tmp_path)
    assert (tmp_path / "trace.npz").exists() and not (tmp_path / "flight.rrd").exists()


@pytest.mark.parametrize("part", ["__init__", "finish"])
def test_failed_recording_keeps_the_run_folder_and_raises(tmp_path, monkeypatch, part):
    # the recording fails while it opens (during the flight) or while it sends the columns
    # (beside trace.npz): the rest of the run folder is written, then the error is raised
    import uav_mj.rerun_log as rerun_log

    real = getattr(rerun_log.Recording, part)

    def broken(self, *args, **kw):
        if part == "finish":  # half a recording on disk, then the failure
            real(self, *args, **kw)
        raise RuntimeError("no space for flight.rrd")

    monkeypatch.setattr(rerun_log.Recording, part, broken)
    with pytest.raises(RuntimeError, match="no space"):
        fly_to_folder(make_scenario(sim={"duration_s": 0.1}, **TABLES), tmp_path / "run")
    assert (tmp_path / "run" / "trace.npz").exists()
    assert (tmp_path / "run" / "metrics.json").exists()
    assert not (tmp_path / "run" / "flight.rrd").exists()


def test_recording_timings_reach_the_metrics(tmp_path):
    # the recording is written in a thread beside trace.npz; metrics.json waits for it
    metrics = fly_to_folder(make_scenario(sim={"duration_s": 0.2}, **TABLES), tmp_path)
    out = metrics["outputs"]
    assert out["rrd_bytes"] == (tmp_path / "flight.rrd").stat().st_size > 0
    assert out["rrd_s"] > 0 and out["rrd_entities"] >= 4
    on_disk = json.loads((tmp_path / "metrics.json").read_text())
    assert on_disk["outputs"]["rrd_bytes"] == out["rrd_bytes"]


def test_failed_trace_write_waits_for_the_recording(tmp_path, monkeypatch):
    # a run folder that cannot be written: one line naming --out, and the recording's thread
    # is joined before the error leaves (nothing goes on writing into the staging folder)
    import threading

    import uav_mj.outputs as outputs
    from uav_mj.errors import ConfigError

    def full(*args, **kw):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(outputs, "save_trace", full)
    with pytest.raises(ConfigError, match="No space left"):
        fly_to_folder(make_scenario(sim={"duration_s": 0.2}, **TABLES), tmp_path / "run")
    assert not any(th.name == "uav-mj rrd" for th in threading.enumerate())
    assert not (tmp_path / "run").exists()


def test_diverged_flight_records_up_to_the_divergence(tmp_path):
    """A flight that blows up: flight.rrd holds every trace sample up to then, and the
    divergence."""
    kick = {"kind": "torque", "axis": "x", "profile": {"kind": "step", "t0": 0.2, "value": 1e6}}
    sc = make_scenario(sim={"duration_s": 1.0}, **TABLES, disturbances=[kick])
    metrics = fly_to_folder(sc, tmp_path)
    assert metrics["diverged"] is True
    t = load_trace(tmp_path / "trace.npz")["t"]
    data = _read(tmp_path / "flight.rrd")
    rows = data["/position"]["Scalars:scalars"]
    assert [r[0] for r in rows] == list(np.round(t * 1e9).astype(np.int64))
    assert 200 <= len(t) < 1001
    assert any("diverged" in v[0] for _, v in data["/diagnosis"]["TextLog:text"])


def test_change_points():
    x = np.array([1.0] * 10 + [0.5] * 10 + [0.2] * 20)
    assert list(change_points(x)) == [0, 9, 10, 19, 20, 39]
    assert change_points(np.sin(np.arange(40.0))) is None
    assert change_points(np.full(40, np.nan)) is None  # NaN never equals itself: dense
    # columns changing at different samples: the union, so every column is exact
    y = np.column_stack([x, np.array([0.0] * 30 + [1.0] * 10)])
    assert list(change_points(y)) == [0, 9, 10, 19, 20, 29, 30, 39]
    # dense in a later column only (the first is constant): dense, not cut to the first's
    z = np.column_stack([np.ones(40), np.sin(np.arange(40.0))])
    assert change_points(z) is None and change_points(z[:, ::-1]) is None


def test_stacked_columns_are_the_trace_columns():
    rng = np.random.default_rng(3)
    tr = {"t": np.arange(7.0), "a": rng.normal(size=(7, 3)), "b": rng.normal(size=(7, 2))}
    ser = [("a", 0, "", (0, 0, 0)), ("a", 1, "", (0, 0, 0)), ("b", 1, "", (0, 0, 0)),
           ("a", 2, "", (0, 0, 0)), ("b", 0, "", (0, 0, 0)), ("b", 1, "", (0, 0, 0))]
    want = np.column_stack([tr[k][:, c] for k, c, _, _ in ser])
    assert np.array_equal(_stacked(tr, ser), want)


def test_replay_prints_how_to_without_display(flown, monkeypatch, capsys):
    out, _, _ = flown
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert main(["replay", str(out)]) == 0
    assert f"rerun {out / 'flight.rrd'}" in capsys.readouterr().out


def test_replay_spawns_the_viewer_with_a_display(flown, monkeypatch, tmp_path):
    out, _, _ = flown
    calls = []
    monkeypatch.setenv("HOME", str(tmp_path))  # where the ffmpeg link for the viewer goes
    monkeypatch.setenv("PATH", "/usr/bin:/bin")

    real_popen = subprocess.Popen

    class FakePopen:
        """The detached viewer is faked; the recording check before it runs for real."""

        def __new__(cls, args, **kw):
            if not kw.get("start_new_session"):
                return real_popen(args, **kw)
            calls.append((args, kw))
            return super().__new__(cls)

    monkeypatch.setenv("DISPLAY", ":0")
    monkeypatch.setattr(subprocess, "Popen", FakePopen)
    assert replay(out) == 0
    ((args, kw),) = calls
    assert args == [rerun_executable(), str(out / "flight.rrd")]
    # the viewer decodes the H.264 video with an ffmpeg on its PATH: imageio-ffmpeg's is lent
    assert shutil.which("ffmpeg", path=kw["env"]["PATH"]) is not None
    assert kw["start_new_session"] is True


def test_replay_missing_recording_is_an_error(tmp_path, capsys):
    with pytest.raises(ReplayError, match=r"no Rerun recording at .*flight\.rrd"):
        recording_path(tmp_path)
    missing = tmp_path / "nope"
    assert main(["replay", str(missing)]) == 2  # a path the user gave: bad input
    assert f"run folder not found: {missing}" in capsys.readouterr().err


def test_joint_diagnoser_estimates_are_recorded(tmp_path, repo):
    # an observer that reports f̂ and d̂/m (the joint diagnoser): f̂ beside the bias truth, and
    # the external-acceleration estimate in a plot of its own, every sample equal to the trace
    from uav_mj.scenario import load_scenario

    sc = load_scenario(repo / "scenarios" / "quad_hover.toml", [
        "observer.enabled=true", 'observer.name="joint_ekf"', "observer.rate_hz=1000.0",
        "observer.gains={}", 'faults=[{actuator="rotor2", type="bias", profile={kind="step", '
        't0=0.3, value=0.3}}]'], duration=0.8)
    res = Simulation(sc).run()
    write_rrd(res, tmp_path / "j.rrd")
    data = _read(tmp_path / "j.rrd")
    tr = res.trace
    names = [str(n) for n in tr["obs_telemetry_names"]]
    t, v = _series(data, "/diagnosis/external_accel")
    assert len(t) == len(tr["t"])
    assert np.array_equal(v, tr["obs_telemetry"][:, [names.index(f"dhat_{a}") for a in "xyz"]])
    legends = data["/faults/bias"]["SeriesLines:names"][0][1]
    assert legends[4:] == [f"rotor{i} estimate" for i in range(1, 5)]
    t, v = _series(data, "/faults/bias")
    t_ns = np.round(tr["t"] * 1e9).astype(np.int64)
    assert np.array_equal(t, t_ns)  # f̂ is continuous: every sample
    fhat = tr["obs_telemetry"][:, [names.index(f"fhat_{i}") for i in range(1, 5)]]
    assert np.array_equal(v[:, 4:], fhat) and np.abs(fhat).max() > 0.0
