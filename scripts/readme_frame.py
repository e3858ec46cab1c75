"""Regenerate the README picture: a frame of the main job's video after the rotor failure.

    python scripts/readme_frame.py [--out docs/figures/readme_frame.png] [--at 4.3]

Flies ``scenarios/s001_flight.toml`` with video exactly as the README's first command does,
then saves the frame nearest ``--at`` seconds.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))


def main(argv: list[str] | None = None) -> int:
    from uav_mj.cli import main as cli
    from uav_mj.render import read_video

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(REPO / "docs/figures/readme_frame.png"))
    ap.add_argument("--at", type=float, default=4.3, help="time of the frame, s")
    ap.add_argument("--scenario", default=str(REPO / "scenarios/s001_flight.toml"))
    a = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        rc = cli(["fly", a.scenario, "--out", tmp, "--video", "--no-rrd", "--quiet"])
        if rc not in (0, 3):
            return rc
        frames, fps = read_video(Path(tmp) / "flight.mp4")
    k = min(len(frames) - 1, round(a.at * fps))
    import matplotlib.image

    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    matplotlib.image.imsave(a.out, frames[k])
    print(f"wrote {a.out} (frame {k} of {len(frames)}, t ≈ {k / fps:.2f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
