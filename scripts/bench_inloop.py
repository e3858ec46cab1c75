"""In-loop cost of each Python component of a flight, by switching them off one at a time.

This attributes the *Python* callback (``sim.backend = "python"``); the compiled path
(``uav_mj/fastpath/``) is measured as a whole by ``scripts/bench.py``.

    python scripts/bench_inloop.py [--scenario scenarios/s002_step.toml] [--duration 3]

Timed alone (``scripts/bench.py --profile``) each component looks cheaper than it is inside the
flight loop, where the interpreter runs between MuJoCo's C code with cold caches. Here the
full flight is timed, then again with the controller replaced by a constant hover wrench, then
also without the recorder, the sensors and the environment; each difference is that
component's cost per physics step in the loop. The stubbed flights fly differently (they just
hold the hover thrust), which does not change what the remaining components cost.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402

from uav_mj.scenario import load_scenario  # noqa: E402
from uav_mj.simulation import Simulation  # noqa: E402


def per_step(sim: Simulation, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        r = sim.run()
        best = min(best, r.wall_s / r.physics_steps * 1e6)
    return best


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default=str(REPO / "scenarios/s002_step.toml"))
    ap.add_argument("--duration", type=float, default=3.0)
    ap.add_argument("--repeats", type=int, default=3)
    a = ap.parse_args(argv)
    # the Python callback: its components are what this script switches off
    sc = load_scenario(a.scenario, ["output.rrd=false", 'sim.backend="python"'],
                       duration=a.duration)
    sim = Simulation(sc)
    if sim.controller.output != "wrench":
        print("this attribution needs a controller with output = 'wrench'", file=sys.stderr)
        return 2
    hover = np.array([sim.params.weight, 0.0, 0.0, 0.0])
    rows = [("full flight", per_step(sim, a.repeats))]
    stubs = [
        ("controller", lambda: setattr(sim.controller, "compute", lambda *_: hover)),
        ("recorder", lambda: setattr(sim, "_record", lambda *_: None)),
        ("sensors", lambda: setattr(sim.sensors, "read", lambda t, k: sim.sensors.meas)),
        ("environment", lambda: setattr(sim.env, "apply", lambda t: None)),
    ]
    print(f"{sc.name}: µs per physics step")
    print("| switched off | flight µs/step | component in the loop |\n|---|---:|---:|")
    print(f"| nothing | {rows[0][1]:.1f} | |")
    prev = rows[0][1]
    for name, off in stubs:
        off()
        now = per_step(sim, a.repeats)
        print(f"| + {name} | {now:.1f} | {prev - now:.1f} |")
        prev = now
    print(f"| (rest: MuJoCo step, callback, allocation, loop) | | {prev:.1f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
