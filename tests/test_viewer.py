"""The live viewer (uav_mj.viewer) without a window: the headless message, the pacing and
pause/step logic on a fake clock, and a whole flight through a stand-in for launch_passive."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from uav_mj import viewer
from uav_mj.cli import main
from uav_mj.paths import SCENARIOS_DIR
from uav_mj.render import DEGRADED
from uav_mj.scenario import load_scenario
from uav_mj.simulation import Simulation

HOVER = str(SCENARIOS_DIR / "quad_hover.toml")
LOSS3 = 'faults=[{actuator = "rotor3", type = "loss", profile = {kind = "step", t0 = 0.0, ' \
        'value = 0.3}}]'


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0
        self.slept = 0.0

    def __call__(self) -> float:
        return self.t

    def sleep(self, s: float) -> None:
        assert s >= 0.0
        self.t += s
        self.slept += s


class FakeHandle:
    """What view() uses of launch_passive's handle; closes itself after ``close_after`` syncs."""

    def __init__(self, model, data, key_callback, close_after: int | None = None):
        self.data = data
        self.cam = mujoco.MjvCamera()
        self.key = key_callback
        self.user_scn = mujoco.MjvScene(model, maxgeom=50)
        self.syncs: list[float] = []
        self.texts = None
        self.close_after = close_after

    def is_running(self) -> bool:
        return self.close_after is None or len(self.syncs) < self.close_after

    def set_texts(self, texts) -> None:
        self.texts = texts

    def lock(self):
        import contextlib

        return contextlib.nullcontext()

    def sync(self) -> None:
        self.syncs.append(float(self.data.time))

    def close(self) -> None:
        pass


def test_view_without_a_display_exits_2_with_one_line_pointing_elsewhere(monkeypatch, capsys):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert main(["view", HOVER, "--speed", "2"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert "DISPLAY and WAYLAND_DISPLAY are unset" in err
    assert "--video" in err and "uav-mj replay" in err


def test_view_with_a_display_that_cannot_be_opened_exits_2(monkeypatch, capsys):
    monkeypatch.setenv("DISPLAY", ":987")  # no X server there
    assert main(["view", HOVER]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "cannot open the display" in err and "--video" in err


def test_view_checks_its_arguments_like_fly(capsys):
    assert main(["view", HOVER, "--set", "sim.bogus=1"]) == 2
    assert "[sim.bogus]" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main(["view", HOVER, "--speed", "0"])
    assert exc.value.code == 2


def test_pacer_holds_real_time_times_speed_and_reanchors_when_late():
    clock = FakeClock()
    p = viewer.Pacer(speed=2.0, clock=clock)
    assert p.wait_s(0.0) == 0.0  # the first frame anchors the clocks
    assert p.wait_s(1.0) == pytest.approx(0.5)  # 1 s of flight in 0.5 s at ×2
    clock.t += 0.5
    assert p.wait_s(1.0) == pytest.approx(0.0)
    clock.t += 0.1  # 0.1 s late for t = 1.2 (due at 0.6): shown at once, no re-anchor
    assert p.wait_s(1.2) == 0.0
    assert p.wait_s(1.5) == pytest.approx(0.15)  # due at 0.75 s after the anchor
    clock.t += 10.0  # far behind (a debugger): re-anchor instead of rushing 10 s of flight
    assert p.wait_s(1.6) == 0.0
    assert p.wait_s(2.0) == pytest.approx(0.2)


def test_pacer_pause_and_single_step_follow_the_keys():
    clock = FakeClock()
    p = viewer.Pacer(speed=1.0, clock=clock)
    p.wait_s(0.0)
    assert p.may_advance()
    p.on_key(viewer.KEY_SPACE)
    assert p.paused and not p.may_advance()
    p.on_key(viewer.KEY_RIGHT)
    p.on_key(viewer.KEY_RIGHT)
    assert p.may_advance() and p.may_advance() and not p.may_advance()  # one chunk per press
    clock.t += 30.0  # a long pause …
    p.on_key(viewer.KEY_SPACE)
    assert not p.paused and p.may_advance()
    assert p.wait_s(5.0) == 0.0  # … resumes from now (re-anchored), without a burst
    assert p.wait_s(5.5) == pytest.approx(0.5)
    p.on_key(viewer.KEY_RIGHT)  # → while running does nothing
    assert p.may_advance()


def test_chunk_steps_are_whole_control_periods_near_one_frame():
    assert viewer.chunk_steps(0.001, 1, 1.0) == 17  # 1/60 s
    assert viewer.chunk_steps(0.001, 4, 1.0) == 16
    assert viewer.chunk_steps(0.001, 1, 0.01) == 1  # slow motion: every physics step
    assert viewer.chunk_steps(0.001, 2, 10.0) == 166


def test_a_flight_through_the_viewer_is_paced_and_shows_the_fault(capsys):
    clock = FakeClock()
    handles = []

    def launch(model, data, *, key_callback, **ui):
        handles.append(FakeHandle(model, data, key_callback))
        return handles[0]

    sc = load_scenario(HOVER, [LOSS3, "sim.duration_s=0.5"])
    rc = viewer.view(sc, speed=0.5, launch=launch, clock=clock, sleep=clock.sleep, linger=False)
    assert rc == 0
    h = handles[0]
    # every chunk shown, to the end; 0.5 s of flight at ×0.5 took 1 s on the (fake) clock
    assert h.syncs[-1] == pytest.approx(0.5)
    assert np.all(np.diff(h.syncs) > 0)
    assert clock.slept == pytest.approx(1.0, abs=1e-9)
    labels, values = h.texts[2], h.texts[3]
    assert "faults" in labels
    assert "rotor3 gain 0.70" in values and "(no observer)" in values
    # the degraded rotor is marked, in the video's colour, at its hub
    assert h.user_scn.ngeom == 1
    np.testing.assert_allclose(h.user_scn.geoms[0].rgba[:3], DEGRADED[:3], rtol=1e-6)
    assert "0.50 s flown (done)" in capsys.readouterr().out


def test_closing_the_window_stops_the_flight():
    clock = FakeClock()

    def launch(model, data, *, key_callback, **ui):
        return FakeHandle(model, data, key_callback, close_after=3)

    sc = load_scenario(HOVER, ["sim.duration_s=2.0"])
    assert viewer.view(sc, launch=launch, clock=clock, sleep=clock.sleep) == 0
    assert clock.slept < 0.1  # three frames of 1/60 s, not the 2 s flight
    assert mujoco.get_mjcb_control() is None


def test_mark_rotors_marks_nothing_on_a_healthy_quad():
    sim = Simulation(load_scenario(HOVER, ["sim.duration_s=0.05"]))
    sim.run()
    scn = mujoco.MjvScene(sim.model, maxgeom=20)
    viewer.mark_rotors(scn, sim)
    assert scn.ngeom == 0
