"""The joint diagnoser's numbers (docs/diagnosis.md): campaign tables and healthy 20 s flights.

``python scripts/joint_diagnosis.py --hex DIR --quad DIR [--out FILE] [--healthy]``

``--hex`` / ``--quad``: folders written by ``uav-mj campaign campaigns/hex_fault_pairs.toml``
and ``campaigns/quad_faults.toml`` (a reduced run: ``--max-flights N``). From their
``results.parquet`` this prints (and writes as markdown to ``--out``):

* hex, two losses per flight, per severity: flights, both faults isolated correctly, latest
  detection time (median / max), largest |β̂ − β| (median / max), missed detections, not
  isolated, final position error; the healthy flights (severity 0): false alarms per flight-hour;
* quad, per fault case: the same columns, and for the biases whether they were flagged (any
  class other than healthy on the rotor: bias, or not isolated naming it) within 1 s.

``--healthy`` also flies two 20 s healthy noisy flights (the tilted hex in s001's gusty wind,
the quad hovering) with the joint diagnoser and counts their alarms.

``--speed`` times the compiled s001 flight (tilted hex, backstepping SMC, gusty wind, 1 kHz
physics) with no observer, the joint diagnoser (with and without the controller's
reconfiguration, at 1 kHz and 500 Hz) and the seed 001 bank, and seed 000's quad flight with the
joint diagnoser in ``estimated`` mode: CPU time per physics step (the flights interleaved,
best of ``--repeats``; CPU time because the wall time of a shared machine swings with its load).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np
import pyarrow.parquet as pq

from uav_mj.campaign.report import diagnosis_summary, diagnosis_table

REPO = Path(__file__).resolve().parent.parent
JOINT = ('observer.name="joint_ekf"', "observer.enabled=true", "observer.rate_hz=1000.0",
         "observer.gains={}")


def rows(folder: Path) -> list[dict[str, Any]]:
    return pq.read_table(folder / "results.parquet").to_pylist()


def healthy_flights() -> list[str]:
    from uav_mj.metrics import compute_metrics
    from uav_mj.scenario import load_scenario
    from uav_mj.simulation import Simulation

    md = ["| 20 s healthy flight | alarms (events) | false alarms | max abs(1 − ĝ) at the end "
          "| real-time factor |", "|---|---|---|---|---|"]
    for path, over, label in (
        ("scenarios/s001_flight.toml", ("faults=[]",), "tilted hex, bsmc, 3.2–4.0 m/s gusty wind"),
        ("scenarios/quad_hover.toml", (), "Pixhawk quad, PID, hover"),
    ):
        sc = load_scenario(REPO / path, [*JOINT, "sim.backend=compiled", *over], duration=20.0)
        res = Simulation(sc).run()
        m = compute_metrics(res)
        dev = float(np.abs(1.0 - res.trace["est_gain"][-1]).max())
        md.append(f"| {label} | {len(res.events)} | {m['false_alarm_count']} | {dev:.3f} "
                  f"| {m['real_time_factor']:.0f} |")
    return md


def speed(repeats: int = 7, duration: float = 6.0) -> list[str]:
    import time

    from uav_mj.scenario import load_scenario
    from uav_mj.simulation import Simulation

    hexp, quadp = REPO / "scenarios/s001_flight.toml", REPO / "scenarios/s000_quad.toml"
    cases = [
        ("tilted hex, s001 flight: no observer", hexp, ("observer.enabled=false",)),
        ("… joint diagnoser 1 kHz, controller `reconfigure = false`", hexp,
         (*JOINT, "controller.gains.reconfigure=false")),
        ("… joint diagnoser 1 kHz (the scenario with `observer.name = \"joint_ekf\"`)", hexp,
         JOINT),
        ("… joint diagnoser 500 Hz, controller 1 kHz", hexp, (*JOINT, "observer.rate_hz=500.0")),
        ("… seed 001 bank 1 kHz (the scenario as shipped)", hexp, ()),
        ("Pixhawk quad, s000 faults, RGFTSMC: oracle", quadp, ()),
        ("… joint diagnoser 1 kHz, `knowledge = \"estimated\"`", quadp,
         (*JOINT, "controller.knowledge=estimated")),
    ]
    sims = []
    for _, path, over in cases:
        sc = load_scenario(path, [*over, "output.rrd=false", "sim.backend=compiled"],
                           duration=duration)
        sim = Simulation(sc)
        sim.run()  # kernels loaded, callback compiled
        sims.append(sim)
    best = [math.inf] * len(cases)
    for _ in range(repeats):
        for i, sim in enumerate(sims):
            c0 = time.process_time()
            res = sim.run()
            best[i] = min(best[i], (time.process_time() - c0) / res.physics_steps * 1e6)
    md = [f"| compiled, {duration:g} s flights, CPU time, best of {repeats} | µs / physics step "
          "| real-time factor |", "|---|---:|---:|"]
    for (label, _, _), us, sim in zip(cases, best, sims, strict=True):
        md.append(f"| {label} | {us:.1f} | {1e6 * sim.sc.sim.dt_physics / us:.0f}× |")
    md += ["", "| the hex's diagnoser step alone, tight loop, CPU time | µs / step |", "|---|---:|"]
    for kib in (0, 256, 1024):
        md.append(f"| touching {kib} KiB between steps "
                  f"| {filter_step_us(kib * 1024, repeats):.2f} |")
    return md


def filter_step_us(pollute_bytes: int = 0, repeats: int = 7, n: int = 10000) -> float:
    """CPU µs of one joint-diagnoser step on the hex in a tight loop (noisy hover measurements),
    writing one value per cache line of ``pollute_bytes`` between steps (that loop's own time
    subtracted), as MuJoCo's step evicts the filter's data in flight."""
    import time

    from numba import njit

    from controllers.observers import joint as jm
    from uav_mj.control import layout as lay
    from uav_mj.params import NominalParams
    from uav_mj.scene import ArenaSpec, build_scene

    p = NominalParams.from_model(build_scene("tilted_hex", ArenaSpec())[0], "tilted_hex")
    obs = jm.JointEKF(p, dt=0.001)
    P, S0 = obs.kernel_P, obs.kernel_S.copy()
    meas = np.zeros(lay.MEAS_N)
    meas[lay.M_QUAT], meas[lay.M_ACC + 2] = 1.0, 9.81
    u = np.asarray(p.hover_ctrl, dtype=float).copy()
    diag, tel = np.zeros(lay.diag_n(obs.nu)), np.zeros(len(obs.telemetry_names))
    noise = np.random.default_rng(0).normal(size=(4096, lay.MEAS_N)) * 0.01
    noise[:, lay.M_QUAT:lay.M_QUAT + 4] = 0.0
    junk = np.zeros(max(1, pollute_bytes // 8))

    @njit
    def loop(P, S, meas, noise, u, diag, tel, junk, n, touch):
        m = meas.copy()
        for k in range(n):
            for i in range(m.size):
                m[i] = meas[i] + noise[k % noise.shape[0], i]
            jm.step(P, S, 0.5 + 0.001 * k, m, u, diag, tel)
            if touch:
                for i in range(0, junk.size, 8):
                    junk[i] += 1.0

    @njit
    def touch_only(junk, n):
        for _ in range(n):
            for i in range(0, junk.size, 8):
                junk[i] += 1.0

    args = (P, meas, noise, u, diag, tel, junk)
    touch = pollute_bytes > 0

    def run(S: np.ndarray, k: int) -> None:
        loop(args[0], S, *args[1:], k, touch)

    run(S0.copy(), 10)
    touch_only(junk, 10)
    best = math.inf
    for _ in range(repeats):
        S = S0.copy()
        run(S, 2000)  # converged, mid-flight-like state
        c0 = time.process_time()
        run(S, n)
        c1 = time.process_time()
        touch_only(junk, n if touch else 0)
        c2 = time.process_time()
        best = min(best, ((c1 - c0) - (c2 - c1)) / n * 1e6)
    return best


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--hex", type=Path, nargs="*", default=None,
                    help="hex_fault_pairs campaign folder(s), pooled")
    ap.add_argument("--quad", type=Path, default=None, help="quad_faults campaign folder")
    ap.add_argument("--healthy", action="store_true", help="also fly the 20 s healthy flights")
    ap.add_argument("--speed", action="store_true",
                    help="time the hex and quad flights with and without the diagnoser")
    ap.add_argument("--repeats", type=int, default=7, help="--speed: best of this many")
    ap.add_argument("--out", type=Path, default=None, help="write the tables here (markdown)")
    a = ap.parse_args(argv)
    md: list[str] = []
    if a.hex:
        rs = [r for d in a.hex for r in rows(d)]
        winds = sorted({r["wind_speed_mps"] for r in rs})
        md += [f"### Hex, two rotors lose the same share ({len(rs)} flights, mean wind "
               f"{', '.join(f'{w:g}' for w in winds)} m/s)", ""]
        md += diagnosis_table(diagnosis_summary(rs, "faults.0.profile.value"),
                              "severity (0: healthy)")
        gap = diagnosis_summary([r for r in rs if (r["faults.0.profile.value"] or 0) >= 0.2],
                                lambda r: round(1000 * (r["faults.1.profile.t0"] - 3.0)))
        md += ["", "Severity ≥ 0.2, per onset gap:", "",
               *diagnosis_table(gap, "second loss after the first, ms")]
        md += [""]
    if a.quad:
        rs = rows(a.quad)
        md += [f"### Quad, single / double losses and ±bias ({len(rs)} flights)", ""]

        def case(r: dict[str, Any]) -> str:
            v0, v1 = r["faults.0.profile.value"], r["faults.1.profile.value"]
            if r["faults.0.type"] == "bias":
                return f"bias {v0:+.1f} N"
            return f"loss {v0:.1f} + {v1:.1f}" if v1 else f"loss {v0:.1f}"

        md += [*diagnosis_table(diagnosis_summary(rs, case), "case", within_1s=True), ""]
    if a.healthy:
        md += [*healthy_flights(), ""]
    if a.speed:
        md += [*speed(a.repeats), ""]
    text = "\n".join(md)
    print(text)
    if a.out:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
