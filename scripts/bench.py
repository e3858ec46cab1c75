"""Benchmarks: cost per physics step against bare MuJoCo, real-time factors, rendering, campaigns.

Run ``python scripts/bench.py`` (add ``--quick`` for shorter runs, ``--only flights`` etc.).
Every figure the README quotes comes from this script; it prints a markdown table.

The ratio column is (our µs per physics step) / (MuJoCo's own ``mj_step`` on the same compiled
scene with no Python callback): the overhead of sensors, controller, observer, fault layer,
environment and recording, all in Python.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import platform
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import mujoco
import numpy as np

from uav_mj.errors import ConfigError
from uav_mj.scenario import load_scenario, scenario_from_dict
from uav_mj.sensors import PIXHAWK_MOCAP_NOISE
from uav_mj.simulation import Simulation

REPO = Path(__file__).resolve().parent.parent

NOISE = PIXHAWK_MOCAP_NOISE


def bare_mujoco_us(model: mujoco.MjModel, steps: int = 20000) -> float:
    """µs per ``mj_step`` of ``model`` with constant hover controls and no callback.

    Open-loop hover thrust drifts: left alone for tens of seconds the vehicle lands and the
    contacts make every step dearer than in flight. So the steps are taken in blocks of 500
    (0.5 s at 1 kHz), each from the airborne hover keyframe; only the stepping is timed.
    """
    d = mujoco.MjData(model)
    assert mujoco.get_mjcb_control() is None
    block = 500

    def start() -> None:
        if model.nkey:
            mujoco.mj_resetDataKeyframe(model, d, 0)
        else:
            mujoco.mj_resetData(model, d)

    start()
    mujoco.mj_step(model, d, 100)
    best = float("inf")
    for _ in range(3):
        total = 0.0
        for _ in range(max(1, steps // block)):
            start()
            t = time.perf_counter()
            mujoco.mj_step(model, d, block)
            total += time.perf_counter() - t
        best = min(best, total / (max(1, steps // block) * block) * 1e6)
    return best


def with_backend(sc, backend: str):
    """The scenario with ``sim.backend`` set (python / compiled)."""
    return dataclasses.replace(sc, sim=dataclasses.replace(sc.sim, backend=backend))


def bench_scenario(sc, repeats: int = 3) -> dict:
    """µs per physics step of a full flight (best of ``repeats`` after the first), and the
    bare-MuJoCo ratio.

    ``cold_s`` is the first flight's whole cost from scratch in this process: building the
    scene and, on the compiled path, loading the cached kernels and compiling the callback (on a
    fresh install, compiling the kernels too: seconds). That flight is never one of the timed
    ones, so a cold cache does not show as a slow step.
    """
    t0 = time.perf_counter()
    sim = Simulation(sc)
    res = sim.run()
    cold = time.perf_counter() - t0
    best = math.inf
    for _ in range(max(1, repeats)):
        res = sim.run()
        best = min(best, res.wall_s / res.physics_steps * 1e6)
    bare = bare_mujoco_us(sim.model)
    return {
        "backend": sim.backend,
        "us_per_step": best,
        "bare_us": bare,
        "ratio": best / bare,
        "rtf": 1e6 * sc.sim.dt_physics / best,
        "diverged": res.diverged,
        "cold_s": cold,
    }


def component_profile(sc, n: int = 3000) -> dict[str, float]:
    """µs per call of each piece of the control callback, on a flight's mid-course state.

    The flight is run once, then each component is timed in isolation on the final state
    (best of 3 × ``n`` calls), which is what the per-step budget is made of.
    """
    import timeit

    sim = Simulation(with_backend(sc, "python"))  # the Python components, one by one
    res = sim.run()
    d = sim.data
    meas = sim.sensors.read(d.time, 0)
    ref = sim._ref
    sim.reference.sample(d.time, ref)

    def best(f) -> float:
        return min(timeit.repeat(f, number=n, repeat=3)) / n * 1e6

    out = {
        "MuJoCo mj_step (no callback)": bare_mujoco_us(sim.model, 5000),
        "fault layer": best(lambda: sim.faults.apply(d.time)),
        "environment (drag, wind, disturbances)": best(lambda: sim.env.apply(d.time)),
        "sensors": best(lambda: sim.sensors.read(d.time, 0)),
        "reference": best(lambda: sim.reference.sample(d.time, ref)),
    }
    diag = sim.diagnosis
    out["controller compute"] = best(lambda: sim.controller.compute(d.time, meas, ref, diag))
    if sim.controller.output == "wrench":
        w = res.trace["wrench_cmd"][-1].copy()
        out["allocation"] = best(lambda: sim.allocator.allocate(w, out=sim._u))
    if sim.observer is not None:
        u = res.trace["thrust_cmd"][-1].copy()
        out["observer bank step"] = best(lambda: sim.observer.step(d.time, meas, u))

    def rec():
        sim._j = 0
        sim._record(d.time, d, ref, meas, res.trace["wrench_cmd"][-1])

    out["recorder"] = best(rec)
    out["rates: control / observer (Hz)"] = (
        sc.controller.rate_hz,
        sc.observer.rate_hz if sc.observer.enabled else 0.0,
    )
    return out


def compiled_recorder_share(sc, repeats: int = 3) -> tuple[float, float]:
    """In-loop cost of the trace recorder on the compiled path: µs per physics step, and its
    share of the flight, from the same flight flown with the recorder switched off (the
    kernel's sample capacity set to 0) and on."""
    from uav_mj import fastpath
    from uav_mj.fastpath.slot import C_NMAX

    sim = Simulation(with_backend(sc, "compiled"))
    fastpath.warm(sim)

    def per_step() -> float:
        best = float("inf")
        for _ in range(repeats):
            r = sim.run()
            best = min(best, r.wall_s / r.physics_steps * 1e6)
        return best

    full = per_step()
    n_max = int(sim._fast.cfg[C_NMAX])
    sim._fast.cfg[C_NMAX] = 0
    try:
        bare = per_step()
    finally:
        sim._fast.cfg[C_NMAX] = n_max
    return full - bare, (full - bare) / full


def flight_cases(duration: float) -> list[tuple[str, object]]:
    cases = []
    for af in ("pixhawk_quad", "tilted_hex", "wrench_quad"):
        sc = scenario_from_dict(
            {
                "name": f"{af}_pid_hover",
                "sim": {"airframe": af, "duration_s": duration},
                "initial": {"pos_w": [0.0, 0.0, 1.0]},
                "reference": {"kind": "hover", "pos_w": [0.0, 0.0, 1.0]},
                "controller": {"name": "pid", "rate_hz": 1000.0},
                "sensors": NOISE,
                "output": {"rrd": False},
            },
            source="bench",
        )
        cases.append((f"{af} · pid 1 kHz · hover, noise", sc))
    for path, label in (
        ("scenarios/s002_step.toml", "pixhawk_quad · ftsmc · S002 step"),
        ("scenarios/s000_quad.toml", "pixhawk_quad · rgftsmc · S000 faults"),
        ("scenarios/s000_fault.toml", "wrench_quad · rgftsmc · S000 faults"),
        ("scenarios/s001_flight.toml", "tilted_hex · bsmc + EKF bank 1 kHz · S001 flight"),
    ):
        p = REPO / path
        if p.exists():
            cases.append((label, load_scenario(p, ["output.rrd=false"], duration=duration)))
    p = REPO / "scenarios/s001_flight.toml"
    if p.exists():
        sc = load_scenario(
            p, ["output.rrd=false", "observer.rate_hz=500.0", "controller.rate_hz=500.0"],
            duration=duration,
        )
        cases.append(("tilted_hex · bsmc + EKF bank 500 Hz · S001 flight", sc))
        # the joint diagnoser of all rotors (controllers/observers/joint.py) in the bank's place
        sc = load_scenario(
            p, ["output.rrd=false", 'observer.name="joint_ekf"', "observer.gains={}"],
            duration=duration,
        )
        cases.append(("tilted_hex · bsmc + joint diagnoser 1 kHz · S001 flight", sc))
    return cases


def rotorpy_line(python: str | None, ours: dict[str, float]) -> str:
    """RotorPy's SE3 hover at 1 kHz on this machine, in this run, and our ratio to it."""
    import subprocess

    script = Path(__file__).resolve().parent / "bench_rotorpy.py"
    code = f"import runpy; m = runpy.run_path({str(script)!r}); print(m['rotorpy_hover_rtf']())"
    exe = python or sys.executable
    proc = subprocess.run([exe, "-c", code], capture_output=True, text=True)
    if proc.returncode != 0:
        last = (proc.stderr.strip().splitlines() or ["?"])[-1]
        return f"RotorPy: not available with {exe} ({last}); pip install rotorpy"
    rtf = float(proc.stdout.strip().splitlines()[-1])
    line = f"RotorPy 3 SE3 hover, 1 kHz: {rtf:.2f}× real time"
    for key, what in (("first", "python"), ("first_compiled", "compiled")):
        if key in ours:
            line += (f"; uav-mj quad PID hover ({what}): {ours[key]:.0f}× "
                     f"({ours[key] / rtf:.0f}× faster)")
    return line


def gym_steps_per_s(
    env_id: str, num_envs: int = 1, mode: str = "sync", steps: int = 2000, frame_skip: int = 10
) -> dict[str, float]:
    """Environment steps per second of a uav_mj.gym id (README "Gymnasium"), one env or a
    vector of ``num_envs``; the action holds the hover command (small seeded noise), so the
    episodes run to their truncation and the resets are counted in."""
    import gymnasium

    import uav_mj.gym  # noqa: F401  (registers the ids)

    if num_envs == 1:
        env = gymnasium.make(env_id, frame_skip=frame_skip)
        hover = env.unwrapped.normalise(env.unwrapped.sim.params.hover_ctrl)
    else:
        env = gymnasium.make_vec(env_id, num_envs=num_envs, vectorization_mode=mode,
                                 frame_skip=frame_skip)
        probe = gymnasium.make(env_id)
        hover = np.tile(probe.unwrapped.normalise(probe.unwrapped.sim.params.hover_ctrl),
                        (num_envs, 1))
        probe.close()
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    t0 = time.perf_counter()
    for _ in range(steps):
        out = env.step(hover + 0.02 * rng.standard_normal(hover.shape))
        if num_envs == 1 and (out[2] or out[3]):
            env.reset()
    wall = time.perf_counter() - t0
    env.close()
    n = steps * num_envs
    return {"env_steps_s": n / wall, "physics_steps_s": n * frame_skip / wall}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="short flights (CI smoke run)")
    ap.add_argument("--duration", type=float, default=None, help="flight length, s")
    ap.add_argument(
        "--only",
        choices=("flights", "recording", "render", "campaign", "rotorpy", "gym"),
        action="append",
        help="run only these sections (repeatable)",
    )
    ap.add_argument("--rounds", type=int, default=7,
                    help="recording: rounds of without/with the recording (default 7)")
    ap.add_argument("--rotorpy", action="store_true", help="also fly RotorPy's SE3 hover")
    ap.add_argument("--gym", action="store_true", help="also time the Gymnasium environment")
    ap.add_argument(
        "--profile", action="store_true", help="µs per callback component for each flight"
    )
    ap.add_argument(
        "--rotorpy-python",
        default=None,
        help="a Python interpreter that has rotorpy installed (default: this one)",
    )
    a = ap.parse_args(argv)
    sections = set(a.only or ("flights", "recording", "render", "campaign"))
    if a.rotorpy:
        sections.add("rotorpy")
    if a.gym:
        sections.add("gym")
    duration = a.duration or (1.0 if a.quick else 5.0)
    ours_rtf: dict[str, float] = {}
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, "
        f"Python {platform.python_version()}, MuJoCo {mujoco.__version__}, numpy {np.__version__}"
    )
    if "flights" in sections:
        print(
            "\n| flight | backend | µs / physics step | bare MuJoCo µs | ratio | real-time factor "
            "| first flight from scratch, s |"
        )
        print("|---|---|---:|---:|---:|---:|---:|")
        for label, sc in flight_cases(duration):
            for backend in ("python", "compiled"):
                try:
                    r = bench_scenario(with_backend(sc, backend), repeats=1 if a.quick else 3)
                except ConfigError as exc:  # no kernel for this controller/observer
                    why = str(exc).split("possible: ")[-1]
                    print(f"| {label} | {backend} | n/a: {why} | | | | |")
                    continue
                if backend == "python":
                    ours_rtf.setdefault("first", r["rtf"])
                else:
                    ours_rtf.setdefault("first_compiled", r["rtf"])
                flag = " (diverged)" if r["diverged"] else ""
                print(
                    f"| {label}{flag} | {backend} | {r['us_per_step']:.1f} | {r['bare_us']:.2f} "
                    f"| {r['ratio']:.1f}× | {r['rtf']:.0f}× | {r['cold_s']:.2f} |"
                )
    if a.profile and "flights" in sections:
        print("\ncompiled path: in-loop cost of the trace recorder")
        print("| flight | recorder µs / physics step | share of the flight |\n|---|---:|---:|")
        for label, sc in flight_cases(duration):
            try:
                us, share = compiled_recorder_share(sc)
            except ConfigError:
                continue
            print(f"| {label} | {us:.2f} | {100 * share:.1f} % |")
        for label, sc in flight_cases(duration):
            prof = component_profile(sc)
            rates = prof.pop("rates: control / observer (Hz)")
            print(f"\nprofile: {label} (control {rates[0]:g} Hz, observer {rates[1]:g} Hz)")
            print("| component | µs per call |\n|---|---:|")
            for k, v in prof.items():
                print(f"| {k} | {v:.1f} |")
    if "recording" in sections:
        import tempfile

        from uav_mj.runner import fly_run

        # what a user feels: the wall time of `uav-mj fly` (a whole run folder: the flight,
        # trace.npz, metrics, scenario) with the recording against without it, in one process,
        # alternating so that both see the same load, best of N. Beside it the extra CPU time
        # of the process (Rerun's threads included): on a shared machine the wall time swings
        # with the load, the CPU time much less.
        n_rec = 3 if a.quick else a.rounds
        print(f"\n| 20 s compiled flight (best of {n_rec}) | flight wall s | fly, no rrd s "
              "| fly + rrd s | extra wall s | extra wall / flight wall | extra CPU s "
              "| extra CPU / flight CPU | median of the paired rounds' extra wall / flight wall |")
        print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
        rec_cases = [
            ("pixhawk_quad · pid · S002 step + faults", REPO / "scenarios/quad_fault_demo.toml"),
            ("tilted_hex · bsmc + EKF bank · S001", REPO / "scenarios/s001_flight.toml"),
        ]

        def fly_timed(sc, out):
            w0, c0 = time.perf_counter(), time.process_time()
            m = fly_run(sc, out, force=True).metrics
            return m, time.perf_counter() - w0, time.process_time() - c0

        with tempfile.TemporaryDirectory() as tmp:
            for label, path in rec_cases:
                sc = with_backend(load_scenario(path, duration=20.0), "compiled")
                cases = {
                    rrd: dataclasses.replace(
                        sc, output=dataclasses.replace(sc.output, video=False, rrd=rrd)
                    )
                    for rrd in (False, True)
                }
                fly_timed(cases[True], Path(tmp) / "warm")  # kernels and Rerun loaded once
                got: dict[bool, list] = {False: [], True: []}
                for _ in range(n_rec):
                    for rrd in (False, True):
                        got[rrd].append(fly_timed(cases[rrd], Path(tmp) / f"rrd{rrd}"))
                flight = min(m["wall_s"] for m, _, _ in got[False] + got[True])
                off_w = min(w for _, w, _ in got[False])
                on_w = min(w for _, w, _ in got[True])
                off_c = min(c for _, _, c in got[False])
                on_c = min(c for _, _, c in got[True])
                # the flight's CPU time: flights alone, same process, after the others
                sim = Simulation(cases[False])
                fl_c = float("inf")
                for _ in range(3):
                    c0 = time.process_time()
                    sim.run()
                    fl_c = min(fl_c, time.process_time() - c0)
                # each round flies without, then with: the median of their differences shows
                # what a typical run costs, the best-of the floor the load allows
                paired = float(np.median([w1 - w0 for (_, w0, _), (_, w1, _)
                                          in zip(got[False], got[True], strict=True)]))
                print(f"| {label} | {flight:.3f} | {off_w:.3f} | {on_w:.3f} "
                      f"| {on_w - off_w:.3f} | {100 * (on_w - off_w) / flight:.0f} % "
                      f"| {on_c - off_c:.3f} | {100 * (on_c - off_c) / fl_c:.0f} % "
                      f"| {100 * paired / flight:.0f} % |")
    if "render" in sections:
        try:
            from uav_mj.render import benchmark_fps
        except ImportError as exc:
            print(f"\nrender: not available ({exc})")
        else:
            for af in ("pixhawk_quad", "tilted_hex"):
                fps = benchmark_fps(af, 640, 480, frames=30 if a.quick else 120)
                print(f"\nrender {af} 640×480: {fps:.0f} frames/s")
    if "campaign" in sections:
        try:
            from uav_mj.campaign import throughput
        except ImportError as exc:
            print(f"\ncampaign: not available ({exc})")
        else:
            camp = REPO / "campaigns" / "bench_small.toml"
            if camp.exists():
                f1 = throughput(camp, 1)
                f2 = throughput(camp, 2)
                print(
                    f"\ncampaign {camp.name}: {f1:.1f} flights/min (1 worker), {f2:.1f} (2), "
                    f"scaling {f2 / f1:.2f}×"
                )
    if "rotorpy" in sections:
        print("\n" + rotorpy_line(a.rotorpy_python, ours_rtf))
    if "gym" in sections:
        steps = 100 if a.quick else 3000
        print("\n| gym env (frame_skip 10, 1 kHz physics) | envs | env steps/s | physics steps/s |")
        print("|---|---:|---:|---:|")
        for env_id, n, mode in (("uav_mj/QuadHover-v0", 1, "single"),
                                ("uav_mj/HexHover-v0", 1, "single"),
                                ("uav_mj/QuadHover-v0", 4, "sync"),
                                ("uav_mj/QuadHover-v0", 2, "async")):
            r = gym_steps_per_s(env_id, n, "sync" if mode == "single" else mode,
                                steps=steps if n == 1 else steps // n)
            print(f"| {env_id} ({mode}) | {n} | {r['env_steps_s']:.0f} "
                  f"| {r['physics_steps_s']:.0f} |")
        # the same flight scripted, for scale: the environment flies the Python callback
        for name in ("quad_hover", "hex_hover"):
            sc = load_scenario(REPO / "scenarios" / f"{name}.toml", duration=1.0 if a.quick
                               else 5.0)
            res = Simulation(with_backend(sc, "python")).run()
            print(f"| scripted {name}.toml, PID, python callback | 1 | — "
                  f"| {res.physics_steps / res.wall_s:.0f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
