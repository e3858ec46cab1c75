"""Offscreen video (EGL, headless): frames, content, overlay, and no effect on the flight."""

from __future__ import annotations

import types

import numpy as np
import pytest
from conftest import REPO, make_scenario

from uav_mj.errors import ConfigError
from uav_mj.render import (
    DEGRADED,
    FAILED,
    HEALTHY,
    FlightRenderer,
    RenderError,
    VideoRecorder,
    benchmark_fps,
    frame_every,
    read_video,
)
from uav_mj.runner import fly_to_folder
from uav_mj.scenario import load_scenario
from uav_mj.simulation import Simulation
from uav_mj.trace import load_trace
from uav_mj.types import Diagnosis

pytestmark = pytest.mark.render

HOVER = {"initial": {"pos_w": [0.0, 0.0, 1.0]}, "reference": {"kind": "hover", "pos_w": [0, 0, 1]}}


def _failure(act: str, t0: float) -> dict:
    return {"faults": [{"actuator": act, "type": "failure", "t0": t0}]}


def _near(img: np.ndarray, rgba: tuple, tol: int = 40) -> np.ndarray:
    """Mask of pixels within ``tol`` (per channel) of a colour."""
    ref = np.array([round(255 * c) for c in rgba[:3]])
    return np.all(np.abs(img.astype(int) - ref) <= tol, axis=-1)


def test_video_file_frames_size_and_content(tmp_path):
    sc = load_scenario(
        REPO / "scenarios" / "quad_hover.toml",
        ["output.video=true", "output.width=320", "output.height=240", "output.fps=20"],
        duration=1.0,
    )
    metrics = fly_to_folder(sc, tmp_path)
    frames, fps = read_video(tmp_path / "flight.mp4")
    dt = sc.sim.dt_physics
    every = round(1 / (20 * dt))  # 50 physics steps at 1 kHz: divides the control period
    expected = 1 + round(sc.sim.duration_s / dt) // every  # t = 0, 0.05, …, 1.0 s
    assert frames.shape == (expected, 240, 320, 3)
    assert fps == pytest.approx(20.0, rel=0.01)
    assert metrics["outputs"]["video_frames"] == expected
    for f in frames[[0, len(frames) // 2, -1]]:
        assert f.std() > 20, "blank frame"
        # the chase camera looks at the vehicle: its green thrust arrows and teal/orange rotor
        # discs are in the middle of the picture (H.264 shifts colours a little: tol 45)
        mid = f[60:180, 80:240]
        arrows = _near(mid, HEALTHY, 45).sum()
        discs = _near(mid, (0.1, 0.65, 0.65), 45).sum() + _near(mid, (0.95, 0.35, 0.1), 45).sum()
        assert arrows > 30, f"no thrust arrows near the centre ({arrows} px)"
        assert discs > 30, f"no rotor discs near the centre ({discs} px)"


def test_fault_changes_overlay_and_marks_rotor():
    sc = make_scenario(sim={"duration_s": 1.0}, **HOVER, **_failure("rotor2", 0.5))
    sim = Simulation(sc)
    rend = FlightRenderer(sim, width=320, height=240)
    shots: dict[str, tuple[np.ndarray, list]] = {}

    def grab(s: Simulation, step: int) -> None:
        key = "healthy" if s.data.time < 0.5 else "failed"
        shots[key] = (rend.render(s), rend.overlay_lines(s))

    sim.run(on_sample=grab, sample_every=frame_every(sim, 10.0))
    rend.close()
    (img_ok, text_ok), (img_bad, text_bad) = shots["healthy"], shots["failed"]
    assert text_ok[1][0] == "faults (truth): none"
    assert "rotor2 FAILED" in text_bad[1][0]
    assert text_bad[1][1] == FAILED
    # the overlay's second line turns red (text colour FAILED); before the fault it is green
    line2 = slice(4 + rend._atlas.height, 4 + 2 * rend._atlas.height)
    red_ok = _near(img_ok[line2], FAILED, 30).sum()
    red_bad = _near(img_bad[line2], FAILED, 30).sum()
    assert red_ok == 0 and red_bad > 50, (red_ok, red_bad)
    # below the overlay, the failed rotor gets a red marker in the scene
    scene_ok = _near(img_ok[40:-20], FAILED, 60).sum()
    scene_bad = _near(img_bad[40:-20], FAILED, 60).sum()
    assert scene_bad > scene_ok + 100, (scene_ok, scene_bad)


def test_overlay_text_truth_and_diagnosis():
    sim = Simulation(make_scenario(sim={"duration_s": 0.2}, **HOVER))
    sim.reset()
    rend = FlightRenderer(sim, width=160, height=120)
    try:
        names = sim.params.actuator_names
        stub = types.SimpleNamespace(
            data=types.SimpleNamespace(time=1.25),
            params=sim.params,
            sc=sim.sc,
            faults=types.SimpleNamespace(
                gain=np.array([0.7, 1.0, 0.0, 1.0]),
                bias=np.array([0.0, 0.3, 0.0, 0.0]),
                failed=np.array([False, False, True, False]),
            ),
            observer=object(),
            diagnosis=Diagnosis(
                est_gain=np.array([0.72, 1.0, 0.03, 1.0]), fault_class=np.array([1, 0, 2, 0])
            ),
        )
        lines = [text for text, _ in rend.overlay_lines(stub)]
        assert lines[0].startswith("t =   1.25 s")
        assert lines[1] == (
            f"faults (truth): {names[0]} gain 0.70, {names[1]} bias +0.30, {names[2]} FAILED"
        )
        assert lines[2] == (
            f"diagnosed: {names[0]} gain fault (est. gain 0.72), "
            f"{names[2]} failure (est. gain 0.03)"
        )
        stub.diagnosis = Diagnosis(est_gain=np.ones(4), fault_class=np.zeros(4, dtype=int))
        assert rend.overlay_lines(stub)[2][0] == "diagnosed: healthy"
        stub.observer = None
        assert rend.overlay_lines(stub)[2][0] == "diagnosed: (no observer)"
        # a degraded (not failed) rotor is drawn orange
        assert rend.rotor_health(stub.faults, 0) is DEGRADED
        assert rend.rotor_health(stub.faults, 2) is FAILED
    finally:
        rend.close()


def test_video_and_recording_never_touch_the_trajectory(tmp_path):
    # a fault and a moving reference, so that every component is exercised
    tables = {
        "initial": {"pos_w": [0.0, 0.0, 1.0]},
        "reference": {"kind": "step", "pos_w": [0.3, -0.2, 1.2]},
        "faults": [
            {
                "actuator": "rotor3",
                "type": "loss",
                "profile": {"kind": "step", "t0": 0.3, "value": 0.4},
            }
        ],
        "sensors": {"gyro": {"noise_std": 0.003}},
    }
    plain = make_scenario(sim={"duration_s": 0.8}, **tables, output={"video": False, "rrd": False})
    full = make_scenario(
        sim={"duration_s": 0.8},
        **tables,
        output={"video": True, "rrd": True, "width": 160, "height": 120},
    )
    fly_to_folder(plain, tmp_path / "plain")
    fly_to_folder(full, tmp_path / "full")
    assert not (tmp_path / "plain" / "flight.mp4").exists()
    assert not (tmp_path / "plain" / "flight.rrd").exists()
    assert (tmp_path / "full" / "flight.mp4").exists() and (
        tmp_path / "full" / "flight.rrd"
    ).exists()
    a = load_trace(tmp_path / "plain" / "trace.npz")
    b = load_trace(tmp_path / "full" / "trace.npz")
    assert a.keys() == b.keys()
    for k in a:
        eq = a[k].dtype.kind == "f"
        assert np.array_equal(a[k], b[k], equal_nan=eq), f"{k} differs with video/recording on"


@pytest.mark.parametrize("airframe", ["tilted_hex", "wrench_quad"])
def test_other_airframes_render_the_vehicle(airframe):
    sim = Simulation(make_scenario(airframe, sim={"duration_s": 0.3}, **HOVER))
    sim.run()
    rend = FlightRenderer(sim, width=320, height=240)
    try:
        img = rend.render()
    finally:
        rend.close()
    assert img.shape == (240, 320, 3) and img.std() > 20
    # the vehicle sits in the middle, on a light-grey floor: many non-floor pixels there
    mid = img[70:170, 100:220].astype(int)
    greyish = (mid.max(axis=-1) - mid.min(axis=-1)) < 12
    assert (~greyish).sum() > 300


@pytest.mark.parametrize("camera", ["track", "overview", "arena/overview"])
def test_model_cameras(camera):
    sim = Simulation(make_scenario(sim={"duration_s": 0.2}, **HOVER))
    sim.run()
    rend = FlightRenderer(sim, width=160, height=120, camera=camera)
    try:
        assert rend.render().std() > 10
    finally:
        rend.close()


def test_unknown_camera_is_a_config_error():
    sim = Simulation(make_scenario(sim={"duration_s": 0.2}, **HOVER))
    with pytest.raises(ConfigError, match=r"\[output.camera\] unknown camera 'side'.*chase, track"):
        FlightRenderer(sim, camera="side")


def test_frame_interval_is_whole_control_periods(tmp_path):
    sc = make_scenario(sim={"duration_s": 0.5}, **HOVER, controller={"rate_hz": 500})
    sim = Simulation(sc)
    assert frame_every(sim, 30.0) == 34  # 1 / (30 Hz · 2 ms) = 16.7 → 17 control periods
    rec = VideoRecorder(sim, sc.output, tmp_path / "v.mp4")
    try:
        sim.run(on_sample=rec, sample_every=rec.sample_every)
    finally:
        rec.close()
    assert np.allclose(np.diff(rec.frame_times), 0.034)
    assert rec.n_frames == 1 + 500 // 34
    assert rec.fps == pytest.approx(1 / 0.034)


def test_benchmark_fps_runs():
    assert benchmark_fps(frames=8, width=160, height=120) > 1.0


def test_video_failure_keeps_the_flight(tmp_path, monkeypatch):
    real = FlightRenderer.render
    calls = []

    def flaky(self, sim=None):
        calls.append(1)
        if len(calls) > 2:
            raise RuntimeError("GPU on fire")
        return real(self, sim)

    monkeypatch.setattr(FlightRenderer, "render", flaky)
    sc = make_scenario(
        sim={"duration_s": 0.5}, **HOVER, output={"video": True, "width": 160, "height": 120}
    )
    with pytest.raises(
        RenderError, match=r"flight\.mp4: video stopped after 2 frames: GPU on fire"
    ):
        fly_to_folder(sc, tmp_path)
    tr = load_trace(tmp_path / "trace.npz")  # the flight itself was not cut short
    assert tr["t"][-1] == pytest.approx(0.5)
    assert (tmp_path / "metrics.json").exists() and (tmp_path / "flight.rrd").exists()
