"""Command line: ``uav-mj fly | view | list | replay | campaign | report``.

Bad input (a scenario key, a flag, a model name) exits with status 2 and one line on stderr
naming the file, the key and what was expected; a diverged flight exits with status 3 after
writing everything it logged.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import warnings
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

from uav_mj.config import one_line
from uav_mj.errors import ConfigError, UavMjError


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2, like ConfigError
        self.exit(2, f"uav-mj: error: {message}\n")


def _number(kind: type, name: str, *, zero_ok: bool = False):
    """An argparse type: a finite ``kind`` > 0 (``>= 0`` where ``zero_ok``), and a message that
    states the same rule the code applies."""
    rule = ">= 0" if zero_ok else "> 0"

    def conv(text: str):
        try:
            v = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"{name} expects a {kind.__name__}, got {text!r}"
            ) from None
        if not (v >= 0 if zero_ok else v > 0) or not math.isfinite(v):
            raise argparse.ArgumentTypeError(f"{name} must be {rule}, got {text!r}")
        return v

    return conv


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="uav-mj", description="MuJoCo testbed for fault-tolerant multirotor control")
    sub = p.add_subparsers(dest="cmd", required=True, parser_class=_Parser)

    f = sub.add_parser("fly", help="fly one scenario and write its run folder")
    f.add_argument("scenario", help="scenario TOML file (see scenarios/)")
    f.add_argument("--out", default=None, help="run folder (default runs/<scenario name>)")
    f.add_argument(
        "--force",
        action="store_true",
        help="replace a non-empty run folder --out (an earlier run) as a whole",
    )
    f.add_argument("--seed", type=_number(int, "--seed", zero_ok=True), default=None)
    f.add_argument("--duration", type=_number(float, "--duration"), default=None, help="s")
    f.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a scenario key, e.g. --set controller.gains.k1=8 (repeatable)",
    )
    f.add_argument("--video", action="store_true", help="render flight.mp4 (offscreen EGL)")
    f.add_argument("--width", type=_number(int, "--width"), default=None)
    f.add_argument("--height", type=_number(int, "--height"), default=None)
    f.add_argument("--fps", type=_number(float, "--fps"), default=None)
    f.add_argument("--camera", default=None, help="chase (default), track, overview")
    f.add_argument("--no-rrd", action="store_true", help="do not write flight.rrd")
    f.add_argument("--quiet", action="store_true", help="no progress bar, no summary")

    v = sub.add_parser("view", help="fly one scenario live in MuJoCo's viewer (needs a display)")
    v.add_argument("scenario", help="scenario TOML file (see scenarios/)")
    v.add_argument("--speed", type=_number(float, "--speed"), default=1.0,
                   help="times real time (default 1)")
    v.add_argument("--seed", type=_number(int, "--seed", zero_ok=True), default=None)
    v.add_argument("--duration", type=_number(float, "--duration"), default=None, help="s")
    v.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario key (repeatable), as for fly")

    sub.add_parser("list", help="list airframes, controllers, observers, scenarios, gym ids")

    r = sub.add_parser("replay", help="open a run's Rerun recording")
    r.add_argument("run_dir")

    c = sub.add_parser("campaign", help="run a fault campaign")
    c.add_argument("campaign")
    c.add_argument("--out", required=True)
    # 0, like no --jobs, means the CPU count (campaign.run_campaign)
    c.add_argument("--jobs", type=_number(int, "--jobs", zero_ok=True), default=None)
    c.add_argument("--executor", choices=("process", "ray"), default="process")
    c.add_argument("--address", default=None, help="Ray cluster address")
    c.add_argument("--resume", action="store_true")
    c.add_argument("--save-runs", action="store_true", help="keep each flight's run folder")
    c.add_argument("--quiet", action="store_true")
    c.add_argument("--max-flights", type=_number(int, "--max-flights"), default=None,
                   help="fly only the first N flights of the plan (a reduced run)")

    rp = sub.add_parser("report", help="write the markdown report of a campaign")
    rp.add_argument("campaign_dir")
    return p


def _cmd_fly(a: argparse.Namespace) -> int:
    from uav_mj.runner import fly_run
    from uav_mj.scenario import check_faults_in_flight, load_scenario

    overrides = list(a.set)
    for flag, key in (
        ("width", "output.width"),
        ("height", "output.height"),
        ("fps", "output.fps"),
        ("camera", "output.camera"),
    ):
        v = getattr(a, flag)
        if v is not None:
            overrides.append(f"{key}={v!r}" if isinstance(v, str) else f"{key}={v}")
    if a.video:
        overrides.append("output.video=true")
    if a.no_rrd:
        overrides.append("output.rrd=false")
    sc = load_scenario(a.scenario, overrides, seed=a.seed, duration=a.duration)
    check_faults_in_flight(sc)
    out = Path(a.out) if a.out else Path("runs") / sc.name
    run = fly_run(sc, out, force=a.force, progress=not a.quiet)
    metrics = run.metrics
    if not a.quiet:
        rtf = metrics.get("real_time_factor", float("nan"))
        print(
            f"{sc.name}: {metrics['duration_s']:.2f} s flown in {metrics['wall_s']:.2f} s "
            f"({rtf:.0f}× real time); RMSE {metrics['rmse_pos_m']:.3f} m, "
            f"max tilt {metrics['max_tilt_deg']:.1f}°"
        )
        for f in metrics.get("faults", []):
            det = f.get("detection_time_s")
            det_txt = f", detected after {det:.3f} s" if isinstance(det, float) else ""
            if not f.get("occurred", True):
                det_txt = " (not reached: the flight stopped before it)"
            print(f"  fault {f['actuator']} {f['type']} at {f['onset_s']:.2f} s{det_txt}")
        for name in run.files:  # this flight's files: the folder holds nothing else
            print(f"  wrote {out / name}")
    if metrics["diverged"]:
        print(f"uav-mj: flight diverged: {metrics['divergence']}", file=sys.stderr)
        return 3
    return 0


def _cmd_view(a: argparse.Namespace) -> int:
    from uav_mj.scenario import load_scenario
    from uav_mj.viewer import view

    sc = load_scenario(a.scenario, list(a.set), seed=a.seed, duration=a.duration)
    return view(sc, speed=a.speed)


def _cmd_list() -> int:
    from uav_mj.control.kernel import KernelController
    from uav_mj.control.registry import GROUPS, available
    from uav_mj.paths import AIRFRAMES, SCENARIOS_DIR

    def mark(obj: object) -> str:
        # how sim.backend = "auto" flies it: "*" compiled (the law is the kernel, or a twin
        # mirrors the class), "" Python only, "!" the entry does not load
        if not isinstance(obj, type):
            return "!"
        if issubclass(obj, KernelController) or getattr(obj, "kernel", None):
            return "*"
        return ""

    print("airframes:   " + ", ".join(AIRFRAMES))
    broken = []
    for what in ("controller", "observer"):
        rows = available(what)
        print(f"{what + 's:':13s}" + ", ".join(n + mark(c) for n, _, c in rows))
        broken += [f"  {n} ({p}): {c}" for n, p, c in rows if not isinstance(c, type)]
    print("             (* flies the compiled callback, docs/performance.md; entry points "
          f"{GROUPS['controller']!r} / {GROUPS['observer']!r}, or 'module:Class' in a scenario)")
    for line in broken:
        print(line)
    scen = sorted(p.name for p in SCENARIOS_DIR.glob("*.toml"))
    print("scenarios:   " + (", ".join(scen) if scen else "(none)") + f"  (in {SCENARIOS_DIR})")
    try:  # the optional extra "gym"
        from uav_mj.gym import ENV_IDS, GENERIC_ID
    except ImportError as exc:
        print(f"gym ids:     (gymnasium not installed: pip install -e '.[gym]'; {exc})")
    else:
        print("gym ids:     " + ", ".join([e.id for e in ENV_IDS] + [GENERIC_ID])
              + "  (import uav_mj.gym; README \"Gymnasium\")")
    return 0


def _cmd_replay(a: argparse.Namespace) -> int:
    from uav_mj.replay import replay

    return replay(Path(a.run_dir))


def _cmd_campaign(a: argparse.Namespace) -> int:
    from uav_mj.campaign import main_campaign
    from uav_mj.config import read_toml

    # the campaign file is read by uav_mj.campaign; a folder, a binary or an unreadable file
    # is refused here first, with the one-line message every user-given file gets
    read_toml(a.campaign, what="campaign file")
    return main_campaign(a)


def _warning_line(message, category, filename, lineno, file=None, line=None) -> None:
    """A warning is one line on stderr, like an error (no source line, no file path)."""
    print(f"uav-mj: warning: {one_line(str(message))}", file=file or sys.stderr)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    warnings.showwarning = _warning_line
    try:
        if args.cmd == "fly":
            return _cmd_fly(args)
        if args.cmd == "view":
            return _cmd_view(args)
        if args.cmd == "list":
            return _cmd_list()
        if args.cmd == "replay":
            return _cmd_replay(args)
        if args.cmd == "campaign":
            return _cmd_campaign(args)
        if args.cmd == "report":
            from uav_mj.campaign.report import main_report

            return main_report(args)
    except ConfigError as exc:
        print(f"uav-mj: error: {one_line(str(exc))}", file=sys.stderr)
        return 2
    except UavMjError as exc:
        print(f"uav-mj: error: {one_line(str(exc))}", file=sys.stderr)
        return 1
    return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
