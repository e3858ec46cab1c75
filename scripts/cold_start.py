"""Cold-start cost of the compiled flight path: numba compilation and per-process preparation.

    python scripts/cold_start.py               # warm disk cache: a fresh process per flight
    python scripts/cold_start.py --empty-cache # first run after installing (deletes the caches)

Each scenario is flown in its own fresh Python process, which prints the time to import
``uav_mj.simulation``, to build the Simulation, and to fly (preparation included) — once with
the scenario's compiled backend as it comes, and the flight's own ``wall_s``. With
``--empty-cache`` this project's numba cache (:mod:`uav_mj._cache`, and any ``*.nbi`` or
``*.nbc`` beside the sources) is deleted first, so the first process compiles every kernel it
needs and the later ones find the cache the earlier ones wrote.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent

SCENARIOS = (
    "scenarios/quad_hover.toml",
    "scenarios/s002_step.toml",
    "scenarios/s000_quad.toml",
    "scenarios/s001_flight.toml",
)

_CHILD = r"""
import json, sys, time
t0 = time.perf_counter()
sys.path.insert(0, {repo!r})
from uav_mj.scenario import load_scenario
from uav_mj.simulation import Simulation
t1 = time.perf_counter()
sim = Simulation(load_scenario({path!r}, ["output.rrd=false"]))
t2 = time.perf_counter()
res = sim.run()
t3 = time.perf_counter()
print(json.dumps({{"import_s": t1 - t0, "build_s": t2 - t1, "first_run_s": t3 - t2,
                   "wall_s": res.wall_s, "backend": sim.backend,
                   "duration_s": sim.sc.sim.duration_s}}))
"""


def clear_caches() -> int:
    """Delete this project's numba cache (:mod:`uav_mj._cache`) and any cache files numba wrote
    beside the sources; returns how many files went."""
    import shutil

    from uav_mj._cache import numba_cache_dir

    n = 0
    folder = numba_cache_dir()
    if folder.is_dir():
        n += sum(1 for f in folder.rglob("*") if f.is_file())
        shutil.rmtree(folder)
    for pattern in ("*.nbi", "*.nbc"):
        for f in REPO.glob(f"**/__pycache__/{pattern}"):
            if ".venv" in f.parts:
                continue
            f.unlink()
            n += 1
    return n


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--empty-cache", action="store_true", help="delete the numba caches first")
    ap.add_argument("scenarios", nargs="*", default=list(SCENARIOS))
    a = ap.parse_args(argv)
    if a.empty_cache:
        print(f"deleted {clear_caches()} numba cache files")
    print("| scenario | backend | import s | build s | first run s (compile included) | "
          "flight wall s | whole process s |")
    print("|---|---|---:|---:|---:|---:|---:|")
    for s in a.scenarios:
        path = str((REPO / s).resolve())
        t = time.perf_counter()
        out = subprocess.run(
            [sys.executable, "-c", _CHILD.format(repo=str(REPO), path=path)],
            capture_output=True, text=True, check=False,
        )
        if out.returncode != 0:
            print(f"| {s} | error: {out.stderr.strip().splitlines()[-1]} | | | | | |")
            continue
        r = json.loads(out.stdout.strip().splitlines()[-1])
        print(
            f"| {s} | {r['backend']} | {r['import_s']:.2f} | {r['build_s']:.2f} | "
            f"{r['first_run_s']:.2f} | {r['wall_s']:.3f} | {time.perf_counter() - t:.1f} |"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
