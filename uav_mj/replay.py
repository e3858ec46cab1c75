"""``uav-mj replay DIR``: open a run's ``flight.rrd`` in the Rerun viewer, or say how to."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

from uav_mj.errors import UavMjError


class ReplayError(UavMjError, FileNotFoundError):
    """The run folder or its recording is missing."""


def recording_path(run_dir: str | Path) -> Path:
    """``run_dir/flight.rrd`` (or ``run_dir`` itself when it is an .rrd file); must exist."""
    p = Path(run_dir)
    rrd = p if p.suffix == ".rrd" else p / "flight.rrd"
    if not rrd.is_file():
        if not p.exists():
            raise ReplayError(f"run folder not found: {p}")
        raise ReplayError(
            f"no Rerun recording at {rrd} (was the flight run with --no-rrd? "
            "`uav-mj fly SCENARIO --out DIR` writes DIR/flight.rrd)"
        )
    return rrd


def rerun_executable() -> str:
    """The ``rerun`` viewer binary of the installed rerun-sdk (next to this Python first)."""
    here = Path(sys.executable).parent / "rerun"
    if here.exists():
        return str(here)
    return shutil.which("rerun") or "rerun"


def _has_display() -> bool:
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def _viewer_env() -> dict[str, str]:
    """The viewer decodes the H.264 video with an ``ffmpeg`` on PATH: lend it imageio-ffmpeg's."""
    env = dict(os.environ)
    if shutil.which("ffmpeg", path=env.get("PATH")):
        return env
    try:
        import imageio_ffmpeg

        exe = Path(imageio_ffmpeg.get_ffmpeg_exe())
    except Exception:  # no ffmpeg at all: the viewer still shows everything but the video
        return env
    link_dir = Path.home() / ".cache" / "uav_mj" / "bin"
    link = link_dir / "ffmpeg"
    try:
        link_dir.mkdir(parents=True, exist_ok=True)
        if not link.exists():
            link.symlink_to(exe)
    except OSError:
        return env
    env["PATH"] = f"{link_dir}{os.pathsep}{env.get('PATH', '')}"
    return env


def replay(run_dir: Path, *, spawn: bool | None = None) -> int:
    """Open ``run_dir/flight.rrd`` in the viewer when a display exists, else print how to.

    Returns the exit status (0). ``spawn`` forces (True) or suppresses (False) the viewer.
    Raises :class:`ReplayError` (exit status 1 from the CLI) when the recording is missing.
    """
    rrd = recording_path(run_dir)
    exe = rerun_executable()
    if spawn is None:
        spawn = _has_display()
    if not spawn:
        print(f"no display here: open the recording on a machine with one:\n  rerun {rrd}")
        print(f"(the viewer ships with rerun-sdk: {exe})")
        return 0
    subprocess.Popen(  # detached: the viewer outlives this command
        [exe, str(rrd)], env=_viewer_env(), start_new_session=True
    )
    print(f"opened {rrd} in the Rerun viewer")
    return 0
