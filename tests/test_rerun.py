"""The Rerun recording: valid file, entity tree, values equal to trace.npz, replay command."""

from __future__ import annotations

import shutil
import subprocess
from collections import defaultdict

import numpy as np
import pyarrow as pa
import pytest
import rerun as rr
from conftest import make_scenario

from uav_mj.cli import main
from uav_mj.replay import ReplayError, recording_path, replay, rerun_executable
from uav_mj.rerun_log import change_points, write_rrd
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
        *(f"/position/{a}" for a in "xyz"),
        *(f"/attitude/{a}" for a in ("roll", "pitch", "yaw")),
        *(f"/rates/{a}" for a in "pqr"),
        *(f"/rotors/rotor{i}" for i in range(1, 5)),
        *(f"/faults/rotor{i}/gain_truth" for i in range(1, 5)),
        *(f"/faults/rotor{i}/bias_truth" for i in range(1, 5)),
        "/faults/onsets",
        "/world/vehicle",
        "/world/vehicle/arms",
        "/world/vehicle/rotors",
        "/world/vehicle/thrust",
        "/world/path",
        "/world/reference",
        "/scenario",
    }
    assert expected <= set(data), sorted(expected - set(data))
    # no observer bank in this flight: no estimate series
    assert not any(p.endswith("/gain_est") or p.endswith("/class") for p in data)
    # legend names
    assert data["/position/x"]["SeriesLines:names"][0][1] == ["x", "x_ref"]
    assert data["/rotors/rotor1"]["SeriesLines:names"][0][1] == ["cmd", "applied"]
    assert rr.chunk.RrdReader(flown[0] / "flight.rrd").blueprints(), "no default blueprint"


def _series(data, entity):
    rows = sorted(data[entity]["Scalars:scalars"], key=lambda r: r[0])
    t = np.array([r[0] for r in rows], dtype=np.int64)
    v = np.array([r[1] for r in rows], dtype=float)
    return t, v


def test_values_equal_trace(flown):
    _, tr, data = flown
    t_ns = np.round(tr["t"] * 1e9).astype(np.int64)
    t, v = _series(data, "/position/x")  # continuous: every control sample
    assert np.array_equal(t, t_ns)
    assert np.array_equal(v[:, 0], tr["pos_w"][:, 0])
    assert np.array_equal(v[:, 1], tr["ref_pos_w"][:, 0])
    t, v = _series(data, "/attitude/pitch")
    assert np.array_equal(v[:, 0], tr["euler_rpy"][:, 1])
    assert np.array_equal(v[:, 1], tr["desired_rpy"][:, 1])
    t, v = _series(data, "/rotors/rotor3")
    assert np.array_equal(v[:, 0], tr["thrust_cmd"][:, 2])
    assert np.array_equal(v[:, 1], tr["actuator_force"][:, 2])
    # piecewise constant: logged around its change only, and exactly the trace when held
    t, v = _series(data, "/faults/rotor2/gain_truth")
    assert len(t) < 10
    held = v[np.searchsorted(t, t_ns, side="right") - 1, 0]
    assert np.array_equal(held, tr["fault_gain"][:, 1])
    assert held[0] == 1.0 and held[-1] == pytest.approx(0.7)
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


def test_logged_in_columns_not_rows(flown):
    """One data chunk per entity: what send_columns produces (rr.log would make one per row)."""
    out, _, _ = flown
    counts: dict[str, int] = defaultdict(int)
    for chunk in rr.chunk.RrdReader(out / "flight.rrd").stream():
        if not chunk.is_static:
            counts[chunk.entity_path] += 1
    assert counts["/position/x"] == 1 and counts["/rotors/rotor1"] == 1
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
    assert {"/actuators/thrust", "/actuators/torque_x", "/faults/torque_z/gain_truth"} <= set(data)
    assert not any(p.startswith("/rotors") for p in data)


def test_no_rrd_when_disabled(tmp_path):
    sc = make_scenario(sim={"duration_s": 0.2}, **TABLES, output={"rrd": False})
    fly_to_folder(sc, tmp_path)
    assert (tmp_path / "trace.npz").exists() and not (tmp_path / "flight.rrd").exists()


def test_change_points():
    x = np.array([1.0] * 10 + [0.5] * 10 + [0.2] * 20)
    keep = change_points(x)[0]
    assert list(keep) == [0, 9, 10, 19, 20, 39]
    assert change_points(np.sin(np.arange(40.0)))[0] is None
    assert change_points(np.full(40, np.nan))[0] is None  # NaN never equals itself: dense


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
