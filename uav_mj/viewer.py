"""Live viewer: ``uav-mj view SCENARIO`` flies a scenario in MuJoCo's passive viewer window.

The flight is :meth:`uav_mj.simulation.Simulation.run` itself (Python or compiled callback,
as the scenario's ``sim.backend`` says); the viewer is its ``on_sample`` hook, called every
*chunk* of physics steps (whole control periods, about one window frame of simulated time at the
chosen speed). The hook only reads the flight: it waits until the wall clock reaches the
chunk's time (real time × ``--speed``, :class:`Pacer`), writes the overlay text (time, the
active faults: truth; the observer bank's diagnosis) and the user-scene marks (a sphere around
each degraded or failed rotor in the video's colours, a disc on each rotor the bank diagnoses),
then ``sync``\\ s the window.

Keys (``launch_passive``'s ``key_callback``; the passive viewer leaves time to the caller, so
pause and single step are ours): space pauses and resumes, → (right arrow) flies one chunk
while paused. Closing the window ends the flight.

Without a display (``DISPLAY`` and ``WAYLAND_DISPLAY`` unset), or when no window can be opened,
:func:`view` prints one line saying so, pointing to ``uav-mj fly --video`` and ``uav-mj
replay``, and returns 2.
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
import threading
import time
import warnings
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from uav_mj.scenario import Scenario
    from uav_mj.simulation import Simulation

#: GLFW key codes the passive viewer hands to ``key_callback``
KEY_SPACE = 32
KEY_RIGHT = 262
#: Window frames per second of simulated time × speed (the chunk the hook is called after)
FRAME_HZ = 60.0
#: A flight that falls more than this behind the clock (s of wall time, a slow machine or a
#: debugger) is re-anchored instead of rushed to catch up
MAX_LAG_S = 0.25
#: The overlay's clock line is rewritten at most this often (s of wall time)
TEXT_EVERY_S = 0.2

NO_DISPLAY = (
    "the live viewer needs a display ({why}); record a video instead with "
    "'uav-mj fly SCENARIO --video', or open a run's recording with 'uav-mj replay RUN_DIR'"
)


class _ClosedError(Exception):
    """The window was closed: the flight stops there."""


class Pacer:
    """Real time × ``speed`` with pause and single step, on an injectable clock.

    The flight calls :meth:`wait_s` with the simulated time it is about to show and sleeps
    that long; :meth:`on_key` is the viewer's key callback (another thread: each call changes
    one flag under a lock). While paused, :meth:`may_advance` is false except once per
    → press.
    """

    def __init__(self, speed: float = 1.0, clock: Callable[[], float] = time.monotonic):
        if not (speed > 0 and math.isfinite(speed)):
            raise ValueError(f"speed must be > 0, got {speed!r}")
        self.speed = float(speed)
        self.clock = clock
        self.paused = False
        self._steps = 0
        self._anchor: tuple[float, float] | None = None  # (wall, sim) time that match
        self._lock = threading.Lock()

    def on_key(self, keycode: int) -> None:
        with self._lock:
            if keycode == KEY_SPACE:
                self.paused = not self.paused
                self._steps = 0
                self._anchor = None  # resume from now: no burst to catch up the pause
            elif keycode == KEY_RIGHT and self.paused:
                self._steps += 1

    def may_advance(self) -> bool:
        """Whether the next chunk may be flown now (running, or one step asked while paused)."""
        with self._lock:
            if not self.paused:
                return True
            if self._steps > 0:
                self._steps -= 1
                self._anchor = None  # a single step is shown at once
                return True
            return False

    def wait_s(self, sim_t: float) -> float:
        """Wall seconds to wait before showing simulated time ``sim_t`` (0 when late)."""
        now = self.clock()
        with self._lock:
            if self._anchor is None:
                self._anchor = (now, sim_t)
                return 0.0
            wall0, sim0 = self._anchor
            lag = wall0 + (sim_t - sim0) / self.speed - now
            if lag < -MAX_LAG_S:
                self._anchor = (now, sim_t)
                return 0.0
            return max(0.0, lag)


def chunk_steps(dt: float, ctrl_div: int, speed: float, frame_hz: float = FRAME_HZ) -> int:
    """Physics steps per shown frame: ``speed / frame_hz`` of simulated time, rounded to whole
    control periods (``Simulation.run`` calls its hook between control periods only)."""
    return max(1, round(speed / (frame_hz * dt * ctrl_div))) * ctrl_div


def display_problem() -> str | None:
    """Why no window can be opened here, or None when one may be."""
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        return "DISPLAY and WAYLAND_DISPLAY are unset"
    try:
        import glfw
    except Exception as exc:  # the glfw package or its library is missing
        return f"GLFW cannot be loaded: {exc}"
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        ok = glfw.init()  # the viewer initialises GLFW again: a no-op once initialised
        if ok:
            # launch_passive opens its window on a thread and waits for it without a timeout:
            # a display without OpenGL would hang it, so try an invisible window here first
            glfw.window_hint(glfw.VISIBLE, glfw.FALSE)
            win = glfw.create_window(1, 1, "uav-mj probe", None, None)
            glfw.default_window_hints()
            if win:
                glfw.destroy_window(win)
    why = "; ".join(str(w.message) for w in caught)
    if not ok:
        return f"GLFW cannot open the display: {why or 'glfw.init() failed'}"
    if not win:
        return f"no OpenGL window can be created: {why or 'glfw.create_window() failed'}"
    return None


def overlay_texts(sim: Simulation, pacer: Pacer) -> tuple[str, str]:
    """The overlay's two columns: labels and values (time, faults, diagnosis, keys)."""
    from uav_mj.render import FlightRenderer

    # the video's overlay text, written once in uav_mj.render (it reads only ``sim``)
    lines = FlightRenderer.overlay_lines(_SimOnly(sim))
    # ASCII only: the viewer's font has no glyph for × or →
    state = ("paused (space: resume, right arrow: step)" if pacer.paused
             else f"x{pacer.speed:g} (space: pause)")
    labels = ["flight", "faults", "diagnosis", "speed"]
    values = [text for text, _ in lines]
    values[1] = values[1].removeprefix("faults (truth): ")
    values[2] = values[2].removeprefix("diagnosed: ")
    return "\n".join(labels), "\n".join([*values[:3], state])


class _SimOnly:
    """What :meth:`FlightRenderer.overlay_lines` reads of its renderer: the simulation."""

    def __init__(self, sim: Simulation):
        self.sim = sim


def mark_rotors(scn: Any, sim: Simulation) -> None:
    """User-scene geoms: a sphere around each degraded/failed rotor (truth, the video's
    colours) and a disc on each rotor the observer bank diagnoses."""
    import mujoco

    from uav_mj.render import DIAGNOSED, HEALTHY, FlightRenderer

    scn.ngeom = 0
    p, d = sim.params, sim.data
    if p.kind != "rotor":
        return
    R = d.xmat[sim.body].reshape(3, 3)
    c = d.xipos[sim.body]
    arm = float(np.max(np.linalg.norm(p.rotor_pos_b, axis=1)))
    diag = sim.diagnosis
    eye = np.eye(3).ravel()
    for i in range(p.nu):
        hub = c + R @ p.rotor_pos_b[i]
        col = FlightRenderer.rotor_health(sim.faults, i)
        marks = []
        if col is not HEALTHY:
            marks.append((mujoco.mjtGeom.mjGEOM_SPHERE, np.full(3, 0.4 * arm), eye,
                          (*col[:3], 0.45)))
        if diag is not None and diag.fault_class[i] > 0:
            marks.append((mujoco.mjtGeom.mjGEOM_CYLINDER, np.array([0.5 * arm, 0.004, 0.0]),
                          R.ravel(), DIAGNOSED))
        for kind, size, mat, rgba in marks:
            if scn.ngeom >= scn.maxgeom:
                return
            mujoco.mjv_initGeom(scn.geoms[scn.ngeom], kind, size, hub, mat,
                                np.asarray(rgba, dtype=np.float32))
            scn.ngeom += 1


def view(
    sc: Scenario,
    *,
    speed: float = 1.0,
    launch: Callable[..., Any] | None = None,
    clock: Callable[[], float] = time.monotonic,
    sleep: Callable[[float], None] = time.sleep,
    linger: bool = True,
) -> int:
    """Fly ``sc`` in the passive viewer at real time × ``speed``; the exit status.

    ``launch`` stands in for ``mujoco.viewer.launch_passive``, ``clock`` and ``sleep`` for the
    wall clock (tests: with them no display is needed, and no time passes). ``linger`` keeps
    the window open after the flight until it is closed. Returns 0, 2 (no window), 3 (the
    flight diverged).
    """
    from uav_mj.simulation import Simulation

    if launch is None:
        why = display_problem()
        if why is not None:
            print("uav-mj: error: " + NO_DISPLAY.format(why=why), file=sys.stderr)
            return 2
        import mujoco.viewer

        launch = mujoco.viewer.launch_passive
    sim = Simulation(sc)
    sim.reset()
    pacer = Pacer(speed, clock)
    try:
        # the panels start hidden (Tab / Shift+Tab show them): the flight fills the window
        handle = launch(sim.model, sim.data, key_callback=pacer.on_key, show_left_ui=False,
                        show_right_ui=False)
    except Exception as exc:  # GLFW up, but no window or GL context
        print("uav-mj: error: " + NO_DISPLAY.format(why=f"the viewer failed to open: {exc}"),
              file=sys.stderr)
        return 2
    _follow(handle, sim)
    every = chunk_steps(sc.sim.dt_physics, sim.ctrl_div, speed)
    refresh = _Refresh(handle, pacer, clock)

    def show(s: Simulation, step: int) -> None:
        while True:
            if not handle.is_running():
                raise _ClosedError
            if pacer.may_advance():
                break
            refresh(s)  # paused: keep the window (and its overlay) alive
            sleep(1.0 / FRAME_HZ)
        sleep(pacer.wait_s(float(s.data.time)))
        refresh(s)

    result = None
    # run removes its control callback itself when the hook raises
    with contextlib.suppress(_ClosedError):
        result = sim.run(on_sample=show, sample_every=every)
    if result is not None:
        if handle.is_running():  # the steps after the last chunk: show where the flight ended
            sleep(pacer.wait_s(float(sim.data.time)))
            refresh(sim)
        status = "diverged: " + str(result.divergence) if result.diverged else "done"
        print(f"{sc.name}: {result.trace['t'][-1]:.2f} s flown ({status})"
              + ("; close the window to exit" if linger else ""))
        while linger and handle.is_running():
            refresh(sim)
            sleep(1.0 / FRAME_HZ)
    handle.close()
    return 3 if result is not None and result.diverged else 0


def _follow(handle: Any, sim: Simulation) -> None:
    """The viewer's camera tracks the vehicle, from behind and above, at a distance that
    frames it (a few arm lengths)."""
    import mujoco

    arm = float(np.max(np.linalg.norm(sim.params.rotor_pos_b, axis=1)))
    with handle.lock():
        cam = handle.cam
        cam.type = mujoco.mjtCamera.mjCAMERA_TRACKING
        cam.trackbodyid = sim.body
        cam.distance = max(1.0, 8.0 * arm)
        cam.elevation = -20.0
        cam.azimuth = 135.0


class _Refresh:
    """Shows the flight's state in the window: rotor marks and ``sync`` every frame, the
    overlay text when it changes (faults, diagnosis, pause) and otherwise every
    :data:`TEXT_EVERY_S` for the clock: ``set_texts`` waits for the viewer's next frame, so
    calling it every frame would halve the frame rate."""

    def __init__(self, handle: Any, pacer: Pacer, clock: Callable[[], float]):
        self.handle, self.pacer, self.clock = handle, pacer, clock
        self._shown: tuple[str, str] | None = None
        self._at = -math.inf

    def __call__(self, sim: Simulation) -> None:
        import mujoco

        labels, values = overlay_texts(sim, self.pacer)
        now = self.clock()
        rest = values.split("\n", 1)[-1]  # all but the time line
        if (self._shown is None or rest != self._shown[1].split("\n", 1)[-1]
                or now - self._at >= TEXT_EVERY_S):
            self.handle.set_texts((mujoco.mjtFontScale.mjFONTSCALE_150,
                                   mujoco.mjtGridPos.mjGRID_TOPLEFT, labels, values))
            self._shown, self._at = (labels, values), now
        with self.handle.lock():
            mark_rotors(self.handle.user_scn, sim)
        self.handle.sync()
