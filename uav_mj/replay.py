"""``uav-mj replay DIR``: open a run's ``flight.rrd`` in the Rerun viewer, or say how to.

The recording is checked before it is offered (:func:`check_recording`): an empty, truncated or
corrupt file is an error (exit 2, one line), not a viewer that opens on nothing.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

from uav_mj.errors import ConfigError

#: Seconds the check of one recording may take (it reads every chunk of the file).
CHECK_TIMEOUT_S = 120.0


class ReplayError(ConfigError):
    """The run folder or its recording is missing, or the recording is not a valid one.

    A path the user gave that is not what it should be: exit status 2, like every bad input.
    """


def recording_path(run_dir: str | Path) -> Path:
    """``run_dir/flight.rrd`` (or ``run_dir`` itself when it is an .rrd file); must exist."""
    p = Path(run_dir)
    if p.is_file() and p.suffix != ".rrd":
        raise ReplayError(f"expected a run folder or an .rrd file, got the file {p}")
    rrd = p if p.suffix == ".rrd" else p / "flight.rrd"
    if not rrd.is_file():
        if not p.exists():
            raise ReplayError(f"run folder not found: {p}")
        raise ReplayError(
            f"no Rerun recording at {rrd} (was the flight run with --no-rrd? "
            "`uav-mj fly SCENARIO --out DIR` writes DIR/flight.rrd)"
        )
    return rrd


#: Run in a child process (python -c): a corrupt file may make Rerun's reader log to the
#: terminal from native code, or abort; neither may reach the user's one line, or this process.
_CHECK_CODE = """
import json, sys, warnings
warnings.simplefilter("ignore")
try:
    import rerun as rr
except Exception as exc:
    print(json.dumps({"ok": None, "why": f"rerun-sdk cannot be imported: {exc}"}))
    sys.exit(0)
try:
    reader = rr.chunk.RrdReader(sys.argv[1])
    if not reader.recordings():
        raise ValueError("it holds no recording")
    reader.store()  # needs the footer and manifest every complete recording ends with
    n = sum(1 for _ in reader.stream())  # decodes every chunk
    if n == 0:
        raise ValueError("it holds no data")
    print(json.dumps({"ok": True, "chunks": n}))
except Exception as exc:
    print(json.dumps({"ok": False, "why": " ".join(str(exc).split())}))
"""


def _why_invalid(why: str) -> str:
    """Rerun's reason, shortened to what a person can act on."""
    low = why.lower()
    if "too small" in low:
        return "it is empty or cut off at its start"
    if "not an rrd file" in low:
        return "it is not a Rerun recording"
    if "footer" in low or "manifest" in low:
        return "it is incomplete (truncated: no footer)"
    if "exceeds file size" in low or "unexpected end" in low or "unexpected eof" in low:
        # rerun-sdk 0.45 reads up to the cut before it looks for the footer
        return "it is incomplete (truncated: a message runs past the end of the file)"
    return why if len(why) < 200 else why[:197] + "..."


def check_recording(rrd: str | Path) -> int:
    """Check that ``rrd`` is a complete, readable Rerun recording; returns its chunk count.

    Rerun's own reader opens it, finds a recording and the footer every complete file ends
    with, and decodes every chunk; then ``rerun rrd verify`` checks it where the executable is
    installed. Raises :class:`ReplayError` saying why it is not valid.
    """
    rrd = Path(rrd)
    env = dict(os.environ, RUST_LOG="off")
    try:
        proc = subprocess.run(
            [sys.executable, "-c", _CHECK_CODE, str(rrd)],
            capture_output=True, text=True, timeout=CHECK_TIMEOUT_S, env=env,
        )
    except subprocess.TimeoutExpired:
        raise ReplayError(
            f"{rrd}: could not be checked within {CHECK_TIMEOUT_S:g} s"
        ) from None
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("{")]
    result = json.loads(lines[-1]) if lines else {
        "ok": False, "why": f"the reader stopped (exit status {proc.returncode})"
    }
    if result["ok"] is None:
        raise ReplayError(f"{rrd}: cannot be checked: {result['why']}")
    if not result["ok"]:
        raise ReplayError(f"{rrd}: not a valid Rerun recording: {_why_invalid(result['why'])}")
    exe = rerun_executable()
    if Path(exe).is_file() or shutil.which(exe):
        try:
            ver = subprocess.run(
                [exe, "rrd", "verify", str(rrd)],
                capture_output=True, text=True, timeout=CHECK_TIMEOUT_S, env=env,
            )
        except (OSError, subprocess.TimeoutExpired):
            ver = None  # the reader's check above stands
        if ver is not None and ver.returncode != 0:
            out = " ".join((ver.stdout + " " + ver.stderr).split())
            raise ReplayError(
                f"{rrd}: not a valid Rerun recording: `rerun rrd verify` failed: "
                + (out if len(out) < 200 else out[:197] + "...")
            )
    return int(result["chunks"])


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
    Raises :class:`ReplayError` (exit status 2 from the CLI) when the recording is missing or
    not valid (:func:`check_recording`).
    """
    rrd = recording_path(run_dir)
    check_recording(rrd)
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
