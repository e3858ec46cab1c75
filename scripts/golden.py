"""Golden traces: fly every shipped scenario on both callbacks and record, or compare, the traces.

A refactor that must keep behaviour bit for bit writes them before it starts and checks them
after::

    python scripts/golden.py write runs/golden        # before
    python scripts/golden.py check runs/golden        # after: exit 1 on any difference

``check`` reports, per scenario, backend and trace field, whether the arrays are equal bit for
bit, and otherwise the largest absolute difference (a libm or LAPACK difference is ≤ 1e-12 and
must be named as the reason where accepted); a field that is new since the golden traces is
listed, not counted (it changes no existing value). Traces are machine-specific (floating point), so
they are a tool for one machine, not committed files and not a CI test.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
BACKENDS = ("python", "compiled")


def _fly(path: Path, backend: str, duration: float | None) -> dict[str, np.ndarray]:
    from uav_mj.scenario import load_scenario
    from uav_mj.simulation import Simulation

    sc = load_scenario(path, [f'sim.backend="{backend}"'], duration=duration)
    sim = Simulation(sc)
    res = sim.run()
    return {k: np.asarray(v) for k, v in res.trace.items()}


def _scenarios(only: list[str]) -> list[Path]:
    paths = sorted((ROOT / "scenarios").glob("*.toml"))
    return [p for p in paths if not only or p.stem in only]


def write(folder: Path, only: list[str], duration: float | None) -> int:
    folder.mkdir(parents=True, exist_ok=True)
    index = {}
    for path in _scenarios(only):
        for backend in BACKENDS:
            t0 = time.perf_counter()
            tr = _fly(path, backend, duration)
            np.savez(folder / f"{path.stem}.{backend}.npz", **tr)
            index[f"{path.stem}.{backend}"] = len(tr.get("t", ()))
            print(f"{path.stem:24s} {backend:8s} {len(tr.get('t', ())):6d} samples "
                  f"{time.perf_counter() - t0:6.1f} s")
    (folder / "index.json").write_text(json.dumps({"duration": duration, "runs": index},
                                                  indent=1))
    return 0


def check(folder: Path, only: list[str], tol: float) -> int:
    meta = json.loads((folder / "index.json").read_text())
    bad = 0
    for path in _scenarios(only):
        for backend in BACKENDS:
            ref_file = folder / f"{path.stem}.{backend}.npz"
            if not ref_file.exists():
                print(f"{path.stem:24s} {backend:8s} no golden trace (new scenario?)")
                continue
            ref = dict(np.load(ref_file))
            tr = _fly(path, backend, meta["duration"])
            worst, exact = 0.0, True
            notes: list[str] = []
            added: list[str] = []
            for k in sorted(set(ref) | set(tr)):
                if k in tr and k not in ref:
                    added.append(k)  # a new field changes no existing value: noted, not a failure
                    continue
                if k not in tr:
                    notes.append(f"{k}: only in golden")
                    exact = False
                    continue
                a, b = ref[k], tr[k]
                if a.shape != b.shape or a.dtype != b.dtype:
                    notes.append(f"{k}: {a.shape}/{a.dtype} -> {b.shape}/{b.dtype}")
                    exact = False
                    continue
                if a.tobytes() == b.tobytes():
                    continue
                exact = False
                if a.dtype.kind == "f":
                    d = float(np.nanmax(np.abs(a - b))) if a.size else 0.0
                    worst = max(worst, d)
                    notes.append(f"{k}: max |Δ| {d:.3g}")
                else:
                    notes.append(f"{k}: differs")
            verdict = "bit for bit" if exact else (
                f"≤ {worst:.3g}" if not notes or (worst <= tol and all("max" in n for n in notes))
                else "DIFFERS")
            if verdict == "DIFFERS" or (not exact and worst > tol):
                bad += 1
            extra = f"  (new fields: {', '.join(added)})" if added else ""
            print(f"{path.stem:24s} {backend:8s} {verdict}" + (f"  ({'; '.join(notes[:4])})"
                                                             if notes else "") + extra)
    print(f"{bad} run(s) differ beyond {tol:g}")
    return 1 if bad else 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("mode", choices=["write", "check"])
    ap.add_argument("folder", type=Path)
    ap.add_argument("--only", nargs="*", default=[], help="scenario stems (default: all)")
    ap.add_argument("--duration", type=float, default=None,
                    help="fly each scenario this long (default: its own duration)")
    ap.add_argument("--tol", type=float, default=1e-12, help="accepted max |Δ| (check)")
    a = ap.parse_args(argv)
    if a.mode == "write":
        return write(a.folder, a.only, a.duration)
    return check(a.folder, a.only, a.tol)


if __name__ == "__main__":
    sys.exit(main())
