"""Offscreen video of a flight: MuJoCo's ``Renderer`` through EGL, streamed to ``flight.mp4``.

What a frame shows (see docs/outputs.md):

* the vehicle, seen by a *chase* camera that follows it smoothly (or the airframe's ``track``
  camera, or the arena's ``overview`` camera, or any camera of the model by name);
* the reference path (green line) with the current setpoint (green sphere), and the flown path
  so far (blue line), drawn as user geoms added to ``renderer.scene`` after ``update_scene``;
* one arrow per force actuator along its thrust axis, length ∝ the force MuJoCo applies
  (``data.actuator_force``), coloured by the fault *truth*: green healthy, orange degraded
  (loss or bias), red failed; a degraded or failed rotor also gets a translucent sphere of that
  colour around its hub, and a rotor the observer bank *diagnoses* as faulty a purple disc;
* an overlay burnt into the pixels (MuJoCo's offscreen renderer draws no text): time, active
  faults (truth) and diagnosed faults, plus a one-line legend.

Rendering only reads ``MjModel``/``MjData`` and the in-progress trace: the renderer works on a
private copy of the model (its visual settings are changed for speed), ``mjv_updateScene`` only
fills the scene, and every frame is rendered from the ``on_sample`` hook of
:meth:`uav_mj.simulation.Simulation.run` at the video frame rate, never at the physics rate.

Speed on a GPU-less machine (Mesa llvmpipe) comes mostly from drawing less geometry: the floor
plane as a coarse grid (MuJoCo draws a plane as quads ``size[2]`` apart), coarse tessellation of
round geoms, line geoms for the paths, the arena's 80 marker spheres hidden; and from cheap
lighting (no shadows, reflections, skybox, haze, post-processing or multisampling).
:func:`benchmark_fps` measures it; docs/outputs.md lists what each setting is worth.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # headless by default; MUJOCO_GL=glfw etc. still wins

import copy
import math
import re
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import mujoco
import numpy as np

from uav_mj.errors import ConfigError, UavMjError

if TYPE_CHECKING:
    from uav_mj.scenario import OutputSpec
    from uav_mj.simulation import Simulation

# colours (RGBA, 0..1)
HEALTHY = (0.15, 0.85, 0.3, 1.0)
DEGRADED = (1.0, 0.55, 0.0, 1.0)
FAILED = (0.95, 0.08, 0.08, 1.0)
DIAGNOSED = (0.7, 0.2, 0.95, 0.55)
REFERENCE = (0.1, 0.75, 0.25, 1.0)
FLOWN = (0.1, 0.35, 1.0, 1.0)
SETPOINT = (0.1, 0.75, 0.25, 0.8)

_LEGEND = (
    ("reference", REFERENCE),
    ("flown", FLOWN),
    ("thrust: ok", HEALTHY),
    ("degraded", DEGRADED),
    ("failed", FAILED),
    ("diagnosed", DIAGNOSED),
)

#: Scene flags switched off: each costs a full extra pass (or more) on a software rasteriser.
_SLOW_FLAGS = (
    mujoco.mjtRndFlag.mjRND_SHADOW,
    mujoco.mjtRndFlag.mjRND_REFLECTION,
    mujoco.mjtRndFlag.mjRND_SKYBOX,
    mujoco.mjtRndFlag.mjRND_FOG,
    mujoco.mjtRndFlag.mjRND_HAZE,
    mujoco.mjtRndFlag.mjRND_POST_PROCESSING,
)
#: Tessellation of spheres, capsules, cylinders and arrows (MuJoCo default 28 × 16, about half
#: of the frame time of the arena with its marker spheres on llvmpipe).
_NUMSLICES, _NUMSTACKS = 12, 6
_Z3 = np.zeros(3)
_EYE9 = np.eye(3).ravel()
_REF_MARKER = re.compile(r"arena/ref\d+")
#: Grid cells per half side of a plane geom when drawn.
_PLANE_QUADS = 8


class RenderError(UavMjError, RuntimeError):
    """Offscreen rendering or video encoding is not available on this machine."""


def configure_ffmpeg() -> str:
    """Point mediapy at the ffmpeg binary of the ``imageio-ffmpeg`` wheel; returns its path.

    No system ffmpeg is needed. :class:`VideoRecorder` and :func:`benchmark_fps` call it.
    """
    import imageio_ffmpeg
    import mediapy

    exe = imageio_ffmpeg.get_ffmpeg_exe()
    mediapy.set_ffmpeg(exe)
    return exe


def read_video(path: str | Path) -> tuple[np.ndarray, float]:
    """Decode an mp4 to ``(frames (n, h, w, 3) uint8, fps)`` with imageio-ffmpeg's ffmpeg.

    ``mediapy.read_video`` (1.2.7) passes ``-vsync``, an option ffmpeg 7.1 and later no longer
    accept (imageio-ffmpeg 0.8 ships ffmpeg 9), so reading goes through imageio-ffmpeg's own
    reader; writing with mediapy is unaffected.
    """
    import imageio_ffmpeg

    gen = imageio_ffmpeg.read_frames(str(path))
    meta = next(gen)
    w, h = meta["size"]
    frames = [np.frombuffer(b, dtype=np.uint8).reshape(h, w, 3) for b in gen]
    arr = np.stack(frames) if frames else np.zeros((0, h, w, 3), dtype=np.uint8)
    return arr, float(meta["fps"])


def frame_every(sim: Simulation, fps: float) -> int:
    """Physics steps between two video frames, a multiple of the control period.

    ``Simulation.run`` calls ``on_sample`` only between control periods, so the interval is
    rounded to whole control periods; the frame rate actually rendered is
    ``1 / (frame_every · dt_physics)``.
    """
    dt = sim.sc.sim.dt_physics
    div = sim.ctrl_div
    return max(1, round(1.0 / (fps * dt * div))) * div


def _has_display() -> bool:
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def _make_renderer(model: mujoco.MjModel, height: int, width: int) -> mujoco.Renderer:
    """``mujoco.Renderer`` on an offscreen context; EGL when no display exists.

    MuJoCo picks its GL backend once, from ``MUJOCO_GL``, when ``mujoco`` is first imported.
    uav-mj sets ``MUJOCO_GL=egl`` before it imports mujoco, but a script may have imported
    mujoco first (backend: GLFW, which needs a display); then, without a display, the EGL
    context class is swapped in for this renderer.
    """
    from mujoco.rendering.classic import gl_context

    backend = getattr(gl_context, "_MUJOCO_GL", "egl")
    swap = backend in ("", "glfw", "enable", "enabled", "on", "true", "1") and not _has_display()
    saved = gl_context.GLContext
    try:
        if swap:
            from mujoco.egl import GLContext as EGLContext

            gl_context.GLContext = EGLContext
        return mujoco.Renderer(model, height, width, max_geom=2000)
    except Exception as exc:
        used = "egl" if swap else (backend or "glfw")
        raise RenderError(
            f"offscreen rendering failed (MuJoCo GL backend {used!r}): {exc}. On a headless "
            "machine use MUJOCO_GL=egl (uav-mj's default) with Mesa's EGL installed "
            "(e.g. apt-get install libegl1 libgl1-mesa-dri)"
        ) from exc
    finally:
        gl_context.GLContext = saved


def _font(size: int) -> Any:
    """DejaVu Sans Mono from matplotlib's data (a declared dependency), else PIL's default."""
    import importlib.util

    from PIL import ImageFont

    spec = importlib.util.find_spec("matplotlib")
    if spec is not None and spec.submodule_search_locations:
        for loc in spec.submodule_search_locations:
            p = Path(loc) / "mpl-data" / "fonts" / "ttf" / "DejaVuSansMono.ttf"
            if p.exists():
                return ImageFont.truetype(str(p), size)
    return ImageFont.load_default(size)


def _rgb255(c: tuple[float, ...]) -> tuple[int, int, int]:
    return (round(255 * c[0]), round(255 * c[1]), round(255 * c[2]))


class TextAtlas:
    """Printable ASCII of a monospace font, rendered once (PIL) and blitted with numpy.

    PIL draws a line of text in ~0.5 ms; composing cached glyph tiles costs a few µs, and the
    per-frame overlay (time changes every frame) stays well under a millisecond.
    """

    def __init__(self, size: int):
        from PIL import Image, ImageDraw

        font = _font(size)
        _, top, _, bottom = font.getbbox("Mg|_(")
        self.advance = max(1, round(font.getlength("M")))
        self.height = max(1, bottom - min(0, top) + 1)
        tiles = np.zeros((95, self.height, self.advance), dtype=np.uint8)
        for k in range(95):
            im = Image.new("L", (self.advance, self.height), 0)
            ImageDraw.Draw(im).text((0, 0), chr(32 + k), font=font, fill=255)
            tiles[k] = np.asarray(im)
        self._tiles = tiles

    def mask(self, text: str) -> np.ndarray:
        """Coverage (0..255) of ``text``, shape (height, advance · len(text)); non-ASCII → '?'."""
        codes = np.frombuffer(text.encode("ascii", "replace"), dtype=np.uint8).astype(np.intp)
        codes = np.clip(codes - 32, 0, 94)
        return self._tiles[codes].transpose(1, 0, 2).reshape(self.height, -1)

    def draw(self, img: np.ndarray, x: int, y: int, text: str, rgb: tuple[int, int, int]) -> int:
        """Blend ``text`` into ``img`` (H, W, 3) uint8 at (x, y), clipped; returns the end x."""
        m = self.mask(text)
        h = min(m.shape[0], img.shape[0] - y)
        w = min(m.shape[1], img.shape[1] - x)
        if h <= 0 or w <= 0:
            return x + m.shape[1]
        a = m[:h, :w, None].astype(np.uint16)
        reg = img[y : y + h, x : x + w]
        col = np.array(rgb, dtype=np.uint16)
        reg[:] = ((reg * (255 - a) + col * a + 127) // 255).astype(np.uint8)
        return x + m.shape[1]


def _thin(pts: np.ndarray, min_len: float) -> np.ndarray:
    """Keep about one point per ``min_len`` of arc length (and the first and last points).

    Shorter segments are invisible; a hover would otherwise draw hundreds of them.
    """
    if len(pts) < 3:
        return pts
    arc = np.concatenate(([0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))))
    cell = np.floor(arc / min_len)
    keep = np.flatnonzero(np.diff(cell, prepend=-1.0) > 0)
    if keep[-1] != len(pts) - 1:
        keep = np.append(keep, len(pts) - 1)
    return pts[keep]


@dataclass(frozen=True)
class _Force:
    """A force-producing actuator drawn as an arrow."""

    index: int  # actuator index
    name: str
    site: int  # site id where the force acts
    axis_s: np.ndarray  # unit force direction in the site frame
    gear: float  # |force gear|: N per unit actuator force
    hover: float  # nominal hover force, N (arrow length reference)
    at_com: bool  # acts at the centre of mass (a wrench airframe's thrust channel)


class FlightRenderer:
    """Renders frames of a :class:`~uav_mj.simulation.Simulation` (no file I/O).

    Parameters
    ----------
    sim : Simulation
        The flight; only read.
    width, height : int
        Frame size, pixels.
    camera : str
        ``chase`` (default), ``track`` (the airframe's camera), ``overview`` (the arena's), or
        the name of any camera in the model.
    fps : float
        Frame rate the frames are rendered at (smoothing time constants of the chase camera).
    max_path_segments : int
        Cap on the line segments of the flown path (and of the reference path).
    overlay : bool
        Burn the text overlay into the frames.
    """

    def __init__(
        self,
        sim: Simulation,
        *,
        width: int = 640,
        height: int = 480,
        camera: str = "chase",
        fps: float = 30.0,
        max_path_segments: int = 100,
        overlay: bool = True,
    ):
        self.sim = sim
        m = sim.model
        self.width, self.height = int(width), int(height)
        self.dt_frame = frame_every(sim, fps) * sim.sc.sim.dt_physics
        # private copy: visual settings for speed and the frame size, never the sim's model
        mr = copy.deepcopy(m)
        mr.vis.global_.offwidth = max(self.width, mr.vis.global_.offwidth)
        mr.vis.global_.offheight = max(self.height, mr.vis.global_.offheight)
        mr.vis.quality.offsamples = 0
        mr.vis.quality.shadowsize = 0
        mr.vis.quality.numslices = _NUMSLICES
        mr.vis.quality.numstacks = _NUMSTACKS
        # a plane is drawn as a grid of quads size[2] apart (scene.py: 0.1 m, i.e. 160 000 quads
        # for the 40 m floor, ~12 ms/frame on llvmpipe); a coarse grid looks the same under a
        # directional light, and the texture is unaffected
        for g in np.flatnonzero(mr.geom_type == mujoco.mjtGeom.mjGEOM_PLANE):
            half = float(max(mr.geom_size[g, 0], mr.geom_size[g, 1]))
            if half > 0:
                mr.geom_size[g, 2] = max(float(mr.geom_size[g, 2]), half / _PLANE_QUADS)
        # the arena's reference marker spheres: the video draws the reference as a line and a
        # setpoint sphere instead (80 spheres clutter a close-up chase view, and cost ~4 ms)
        for g in range(mr.ngeom):
            if _REF_MARKER.fullmatch(mr.geom(g).name):
                mr.geom_rgba[g, 3] = 0.0  # alpha 0: mjv_updateScene skips the geom
        self._model = mr
        self._camera_arg = self._resolve_camera(camera)
        self.camera = camera
        self.renderer = _make_renderer(mr, self.height, self.width)
        scn = self.renderer.scene
        for f in _SLOW_FLAGS:
            scn.flags[f] = 0
        self._opt = mujoco.MjvOption()

        body = sim.body
        self._body = body
        self._radius = self._vehicle_radius(mr, body)
        self._forces = self._force_actuators(sim, self._radius)
        self._arrow_len = 0.9 * self._radius  # at hover thrust
        self._arrow_width = max(0.006, 0.035 * self._radius)

        # reference path: evaluated once over the whole flight (the reference is a pure function)
        ts = np.linspace(0.0, sim.sc.sim.duration_s, max_path_segments + 1)
        self._min_seg = 0.02 * self._radius  # shorter segments are invisible: merged
        self._ref_path = _thin(np.array([sim.reference(float(t)).pos_w for t in ts]), self._min_seg)
        n_max = len(sim.trace.arrays["t"])
        self._path_stride = max(1, math.ceil(n_max / max_path_segments))

        # chase camera state (deterministic: advanced once per rendered frame)
        self._cam = mujoco.MjvCamera()
        self._cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        self._cam.distance = max(1.0, 7.0 * self._radius)
        self._cam.elevation = -22.0
        self._lookat: np.ndarray | None = None
        self._azimuth: float | None = None

        self.overlay = overlay
        self._atlas = TextAtlas(max(10, round(self.height / 30))) if overlay else None
        self._atlas_small = TextAtlas(max(9, round(self.height / 42))) if overlay else None
        self.frames = 0

    # ---------------------------------------------------------------------------------------
    def _resolve_camera(self, camera: str) -> str | None:
        """The model camera to render from, or None for the chase camera."""
        m = self._model
        names = [m.camera(i).name for i in range(m.ncam)]
        if camera == "chase":
            return None
        aliases = {"overview": "arena/overview"}
        name = aliases.get(camera, camera)
        if name in names:
            return name
        raise ConfigError(
            f"unknown camera {camera!r}; expected one of {', '.join(('chase', *names))}"
            + (" ('overview' is the arena's camera)" if "arena/overview" in names else ""),
            key="output.camera",
        )

    @staticmethod
    def _force_actuators(sim: Simulation, radius: float) -> dict[int, _Force]:
        """Actuator index → its force arrow, for every actuator whose gear has a force part."""
        m, p = sim.model, sim.params
        out = {}
        for i in range(m.nu):
            if m.actuator_trntype[i] != mujoco.mjtTrn.mjTRN_SITE:
                continue
            g = np.array(m.actuator_gear[i, :3], dtype=float)
            gn = float(np.linalg.norm(g))
            if gn == 0.0:  # a pure torque channel (wrench_quad's torque_x/y/z): no arrow
                continue
            hover = abs(float(p.hover_ctrl[i])) * gn
            if hover <= 0.0:
                hover = p.weight / max(1, m.nu)
            at_com = float(np.linalg.norm(p.rotor_pos_b[i])) < 0.2 * radius
            site = int(m.actuator_trnid[i, 0])
            out[i] = _Force(i, m.actuator(i).name, site, g / gn, gn, hover, at_com)
        return out

    @staticmethod
    def _vehicle_radius(m: mujoco.MjModel, body: int) -> float:
        """Radius of the vehicle's visual geoms about its origin, m (sets camera and arrows)."""
        r = 0.0
        for g in range(m.ngeom):
            b = m.geom_bodyid[g]
            # bodies of the vehicle: the root body and anything below it
            while b > body:
                b = m.body_parentid[b]
            if b != body:
                continue
            r = max(r, float(np.linalg.norm(m.geom_pos[g])) + float(m.geom_rbound[g]))
        return r if r > 0 else 0.3

    # ---------------------------------------------------------------------------------------
    def _update_chase(self, d: mujoco.MjData) -> None:
        pos = d.xpos[self._body]
        tr = self.sim.trace
        n = tr.n
        yaw = float(tr.arrays["ref_yaw"][n - 1]) if n else float(self.sim.reference(0.0).yaw)
        target_az = math.degrees(yaw) + 35.0  # behind the commanded heading, a little to the side
        if self._lookat is None:
            self._lookat = np.array(pos, dtype=float)
            self._azimuth = target_az
        else:
            a = 1.0 - math.exp(-self.dt_frame / 0.08)  # keeps the vehicle centred, no shake
            self._lookat += a * (pos - self._lookat)
            da = (target_az - self._azimuth + 180.0) % 360.0 - 180.0
            self._azimuth += (1.0 - math.exp(-self.dt_frame / 1.0)) * da
        self._cam.lookat[:] = self._lookat
        self._cam.azimuth = self._azimuth

    def _add(self, scn: mujoco.MjvScene) -> Any:
        if scn.ngeom >= scn.maxgeom:
            return None
        g = scn.geoms[scn.ngeom]
        scn.ngeom += 1
        return g

    def _line(self, scn: mujoco.MjvScene, a: np.ndarray, b: np.ndarray, rgba, width: float):
        g = self._add(scn)
        if g is None:
            return
        mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_LINE, _Z3, _Z3, _EYE9, rgba)
        mujoco.mjv_connector(g, mujoco.mjtGeom.mjGEOM_LINE, width, a, b)

    def _polyline(self, scn, pts: np.ndarray, rgba, width: float) -> None:
        for k in range(len(pts) - 1):
            self._line(scn, pts[k], pts[k + 1], rgba, width)

    def _decorate(self, scn: mujoco.MjvScene, d: mujoco.MjData) -> None:
        sim = self.sim
        rgba = np.empty(4, dtype=np.float32)
        # reference path and the flown path so far
        rgba[:] = REFERENCE
        self._polyline(scn, self._ref_path, rgba.copy(), 2.0)
        tr = sim.trace
        n = tr.n
        if n >= 2:
            P = tr.arrays["pos_w"]
            idx = np.arange(0, n, self._path_stride)
            if idx[-1] != n - 1:
                idx = np.append(idx, n - 1)
            pts = _thin(np.vstack([P[idx], d.xpos[self._body][None]]), self._min_seg)
            rgba[:] = FLOWN
            self._polyline(scn, pts, rgba.copy(), 3.0)
        if n:  # current setpoint
            g = self._add(scn)
            if g is not None:
                rgba[:] = SETPOINT
                s = 0.12 * self._radius
                mujoco.mjv_initGeom(
                    g,
                    mujoco.mjtGeom.mjGEOM_SPHERE,
                    np.array([s, s, s]),
                    tr.arrays["ref_pos_w"][n - 1],
                    _EYE9,
                    rgba,
                )
        # thrust arrows and fault marks (truth), diagnosis marks
        faults = sim.faults
        diag = sim.diagnosis
        force = d.actuator_force
        halo = HEALTHY  # worst health of the actuators acting at the CoM (wrench channels)
        halo_diag = False
        for i in range(sim.model.nu):
            col = self.rotor_health(faults, i)
            f = self._forces.get(i)
            diagnosed = diag is not None and diag.fault_class[i] > 0
            if f is None or f.at_com:
                if col is FAILED or (col is DEGRADED and halo is HEALTHY):
                    halo = col
                halo_diag |= diagnosed
            if f is None:
                continue
            R = d.site_xmat[f.site].reshape(3, 3)
            p0 = d.site_xpos[f.site]
            axis = R @ f.axis_s
            length = float(np.clip(force[i] * f.gear / f.hover, 0.0, 3.0)) * self._arrow_len
            if length > 1e-4 and (g := self._add(scn)) is not None:
                rgba[:] = col
                mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_ARROW, _Z3, _Z3, _EYE9, rgba)
                mujoco.mjv_connector(
                    g, mujoco.mjtGeom.mjGEOM_ARROW, self._arrow_width, p0, p0 + length * axis
                )
            if f.at_com:
                continue
            if col is not HEALTHY and (g := self._add(scn)) is not None:
                rgba[:] = col
                rgba[3] = 0.45
                s = np.full(3, 0.3 * self._radius)
                mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_SPHERE, s, p0, R.ravel(), rgba)
            if diagnosed and (g := self._add(scn)) is not None:
                rgba[:] = DIAGNOSED
                s = np.array([0.42 * self._radius, 0.004, 0.0])  # (radius, half-height)
                c = p0 - 0.01 * axis
                mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_CYLINDER, s, c, R.ravel(), rgba)
        # channel actuators (or forces at the CoM): a flat halo around the body
        R = d.xmat[self._body]
        c = d.xipos[self._body]
        for col, on, scale in ((halo, halo is not HEALTHY, 0.75), (DIAGNOSED, halo_diag, 0.9)):
            if on and (g := self._add(scn)) is not None:
                rgba[:] = col
                rgba[3] = min(rgba[3], 0.4)
                s = np.array([scale * self._radius, 0.003, 0.0])  # (radius, half-height)
                mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_CYLINDER, s, c, R, rgba)

    @staticmethod
    def rotor_health(faults: Any, i: int) -> tuple:
        """Truth colour of actuator ``i``: failed, degraded (loss or bias) or healthy."""
        if faults.failed[i] or faults.gain[i] == 0.0:
            return FAILED
        if faults.gain[i] < 1.0 - 1e-9 or abs(faults.bias[i]) > 1e-12:
            return DEGRADED
        return HEALTHY

    # ---------------------------------------------------------------------------------------
    def overlay_lines(self, sim: Simulation | None = None) -> list[tuple[str, tuple]]:
        """The overlay text, line by line, with its colour (what :meth:`render` burns in)."""
        sim = sim or self.sim
        d = sim.data
        names = sim.params.actuator_names
        fl = sim.faults
        truth = []
        for i, name in enumerate(names):
            if fl.failed[i] or fl.gain[i] == 0.0:
                truth.append(f"{name} FAILED")
            else:
                parts = []
                if fl.gain[i] < 1.0 - 1e-9:
                    parts.append(f"gain {fl.gain[i]:.2f}")
                if abs(fl.bias[i]) > 1e-12:
                    parts.append(f"bias {fl.bias[i]:+.2f}")
                if parts:
                    truth.append(f"{name} " + " ".join(parts))
        diag = sim.diagnosis
        if sim.observer is None:
            diag_txt, diag_col = "diagnosed: (no observer)", (0.75, 0.75, 0.75)
        elif diag is None:
            diag_txt, diag_col = "diagnosed: -", (0.75, 0.75, 0.75)
        else:
            kinds = {1: "gain fault", 2: "failure"}
            found = [
                f"{names[i]} {kinds.get(int(c), f'class {int(c)}')} "
                f"(est. gain {diag.est_gain[i]:.2f})"
                for i, c in enumerate(diag.fault_class)
                if c > 0
            ]
            diag_txt = "diagnosed: " + (", ".join(found) if found else "healthy")
            diag_col = DIAGNOSED if found else HEALTHY
        sc = sim.sc
        return [
            (
                f"t = {d.time:6.2f} s   {sc.name}  ({sc.sim.airframe}, {sc.controller.name})",
                (1, 1, 1),
            ),
            (
                "faults (truth): " + (", ".join(truth) if truth else "none"),
                (FAILED if any("FAILED" in s for s in truth) else DEGRADED) if truth else HEALTHY,
            ),
            (diag_txt, diag_col),
        ]

    def _burn_overlay(self, img: np.ndarray) -> None:
        lines = self.overlay_lines()
        big, small = self._atlas, self._atlas_small
        pad = 4
        band = min(img.shape[0], 2 * pad + big.height * len(lines))
        img[:band] >>= 2  # darken the band: text stays readable over any background
        for k, (text, col) in enumerate(lines):
            big.draw(img, pad + 2, pad + k * big.height, text, _rgb255(col))
        # legend, bottom left
        y0 = img.shape[0] - small.height - 2 * pad
        if y0 > band:
            img[y0:] >>= 2
            x = pad + 2
            for text, col in _LEGEND:
                light = tuple(c + 0.35 * (1.0 - c) for c in col[:3])  # readable on dark
                x = small.draw(img, x, y0 + pad, text, _rgb255(light)) + 2 * small.advance

    def render(self, sim: Simulation | None = None) -> np.ndarray:
        """One frame of the current state, ``(height, width, 3)`` uint8 (a new array)."""
        sim = sim or self.sim
        d = sim.data
        r = self.renderer
        if self._camera_arg is None:
            self._update_chase(d)
            r.update_scene(d, self._cam, self._opt)
        else:
            r.update_scene(d, self._camera_arg, self._opt)
        self._decorate(r.scene, d)
        img = r.render()
        if self.overlay:
            self._burn_overlay(img)
        self.frames += 1
        return img

    def close(self) -> None:
        self.renderer.close()


class VideoRecorder:
    """The ``on_sample`` hook that renders a flight and streams it to an mp4 file.

    ``sim.run(on_sample=rec, sample_every=rec.sample_every)``; then :meth:`close`, then check
    :attr:`error` (a rendering or encoding failure stops the frames, never the flight). Frames are
    rendered at ``t = 0, Δ, 2Δ, …`` with ``Δ = sample_every · dt_physics`` (the requested fps
    rounded to whole control periods) and the mp4 is encoded at ``1/Δ`` frames per second, so
    it plays in real time. ``frame_times`` holds the simulation time of every frame.
    """

    def __init__(self, sim: Simulation, output: OutputSpec, path: str | Path):
        import mediapy

        configure_ffmpeg()
        self.path = Path(path)
        self.sample_every = frame_every(sim, output.fps)
        self.fps = 1.0 / (self.sample_every * sim.sc.sim.dt_physics)
        self.renderer = FlightRenderer(
            sim, width=output.width, height=output.height, camera=output.camera, fps=output.fps
        )
        self.frame_times: list[float] = []
        #: The first rendering or encoding error; frames stop there, the flight does not.
        self.error: Exception | None = None
        self.render_s = 0.0
        self.encode_s = 0.0
        gop = max(1, round(2 * self.fps))
        # x264: no B-frames (Rerun's video decoder and frame-accurate seeking), a keyframe every
        # 2 s, "veryfast" (the encoder shares the CPU with the software rasteriser)
        self._writer = mediapy.VideoWriter(
            self.path,
            shape=(self.renderer.height, self.renderer.width),
            fps=self.fps,
            codec="h264",
            crf=20,
            ffmpeg_args=["-preset", "veryfast", "-bf", "0", "-g", str(gop)],
        )
        try:
            self._writer.__enter__()
        except Exception as exc:
            self.renderer.close()
            raise RenderError(f"cannot start ffmpeg to write {self.path}: {exc}") from exc
        self._open = True

    def __call__(self, sim: Simulation, step: int) -> None:
        if self.error is not None:
            return
        try:
            t0 = time.perf_counter()
            img = self.renderer.render(sim)
            t1 = time.perf_counter()
            self._writer.add_image(img)
            self.encode_s += time.perf_counter() - t1
            self.render_s += t1 - t0
        except Exception as exc:  # the flight goes on; the caller reports it (self.error)
            self.error = exc
            return
        self.frame_times.append(float(sim.data.time))

    @property
    def n_frames(self) -> int:
        return len(self.frame_times)

    def close(self) -> None:
        """Finish the mp4 (waits for ffmpeg) and free the GL context; safe to call twice."""
        if not self._open:
            return
        self._open = False
        t0 = time.perf_counter()
        try:
            self._writer.close()
        except Exception as exc:
            self.error = self.error or exc
        finally:
            self.renderer.close()
            self.encode_s += time.perf_counter() - t0

    def stats(self) -> dict[str, Any]:
        """Timings and frame counts for metrics.json."""
        n = self.n_frames
        return {
            "video_frames": n,
            "video_fps": self.fps,
            "video_size": [self.renderer.width, self.renderer.height],
            "video_camera": self.renderer.camera,
            "video_render_s": self.render_s,
            "video_encode_s": self.encode_s,
            "video_render_fps": n / self.render_s if self.render_s > 0 else float("nan"),
        }


def benchmark_fps(
    airframe: str = "pixhawk_quad",
    width: int = 640,
    height: int = 480,
    frames: int = 120,
    *,
    camera: str = "chase",
    encode: bool = False,
) -> float:
    """Frames per second of the video renderer on this machine (scene update, path and rotor
    decorations, render, read-back and overlay; plus H.264 encoding when ``encode``).

    A 3 s helix with a 30 % loss on the first actuator fills the trace (so both paths are drawn
    with their full number of segments); then ``frames`` frames of its final state are rendered
    after 10 warm-up frames. Returns ``1 / median frame time``
    (robust to other processes taking the CPU for a moment), or, with ``encode``, frames over
    the total time including the wait for ffmpeg to finish.
    """
    import tempfile

    from uav_mj.paths import airframe_xml
    from uav_mj.scenario import scenario_from_dict
    from uav_mj.simulation import Simulation

    first = mujoco.MjModel.from_xml_path(str(airframe_xml(airframe))).actuator(0).name
    data: dict[str, Any] = {
        "sim": {"airframe": airframe, "duration_s": 3.0},
        "initial": {"pos_w": [0.0, 0.0, 1.0]},
        "reference": {"kind": "helix", "center_w": [0.0, 1.0, 1.0], "radius": 1.0},
        "faults": [
            {
                "actuator": first,
                "type": "loss",
                "profile": {"kind": "step", "t0": 0.5, "value": 0.3},
            }
        ],
    }
    sim = Simulation(scenario_from_dict(data, source="<benchmark>"))
    sim.run()
    rend = FlightRenderer(sim, width=width, height=height, camera=camera)
    with tempfile.TemporaryDirectory() as tmp:
        writer = None
        try:
            if encode:
                import mediapy

                configure_ffmpeg()
                writer = mediapy.VideoWriter(
                    Path(tmp) / "bench.mp4",
                    shape=(height, width),
                    fps=30.0,
                    crf=20,
                    ffmpeg_args=["-preset", "veryfast", "-bf", "0"],
                )
                writer.__enter__()
            for _ in range(10):  # llvmpipe compiles its shaders on the first frames
                rend.render()
            per_frame = np.empty(frames)
            t0 = time.perf_counter()
            for k in range(frames):
                t1 = time.perf_counter()
                img = rend.render()
                if writer is not None:
                    writer.add_image(img)
                per_frame[k] = time.perf_counter() - t1
            if writer is not None:
                writer.close()
                writer = None
                # throughput: the encoder runs in its own process; waiting for it is a cost
                return frames / (time.perf_counter() - t0)
        finally:
            if writer is not None:
                writer.close()
            rend.close()
    # the median frame time: robust to other processes briefly taking the (shared) CPU
    return float(1.0 / np.median(per_frame))
