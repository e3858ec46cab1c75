"""Close the loop: the seed 001 diagnosis feeding fault-tolerant control (what neither paper does).

``python scripts/close_the_loop.py [--out DIR] [--quick] [--jobs N]``

(a) **The quad's RGFTSMC with estimated fault knowledge.** Seed 000's law divides by (1 − ρ)
    and treats ρ as known; on the Pixhawk quad the simulation's allocator realises its wrench
    with the rotor gains the scenario grants: the truth (``oracle``), none (``bounds``: nominal
    gains, only the Assumption 2 bounds), the EKF bank's ĝ (``estimated``, 4 filters, R set
    from the scenario's sensors) or the joint diagnoser's ĝ and f̂ (``joint``, one filter over
    all rotors, controllers/observers/joint.py; ``--controllers`` flies other wrench laws).
    Flown on ``scenarios/s000_quad.toml`` with ``--set`` overrides
    only, in four fault sets: the scenario as written (every rotor −36 %, thrust and torque
    biases, the paper's disturbances), the same with the sensor noise of
    ``scenarios/s000_fault_noisy.toml``, the same faults without the disturbances, and one rotor
    losing 48 % (seed 000's ρ1) with nothing else. Table: RMSE and peak position error after the
    fault at 12 s, recovery time (error back below 5 cm for good), and the share of the oracle's
    improvement over bounds that the diagnosis recovers, (RMSE_b − RMSE_e)/(RMSE_b − RMSE_o).
(b) **A hex rotor failure**: rotor 5 fails at 1 s of a 2 m hover (``scenarios/s001_flight.toml``
    without its gain fault). The cascaded PID on the nominal allocation, the backstepping SMC
    without reconfiguration, with the paper's reconfiguration as printed (yaw free) and with our
    yaw-rate damping in the null space (the scenario's setting). Table: crashed (the metrics'
    flag: diverged, flipped, or on the floor), fell (the same floor test with its time: the CoM
    came down to the airframe's resting height on its landing gear, read from the model), max
    tilt, roll/pitch extremes after the failure, altitude loss, final position error.

Writes ``DIR/closed_loop.md`` and ``DIR/closed_loop.json`` (default ``runs/closed_loop``) and the
figures ``quad_estimated.png``, ``hex_failure.png``. ``docs/seed001.md`` "Closing the loop"
quotes ``python scripts/close_the_loop.py --out docs/figures/closed_loop``.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
import tomllib
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import mujoco
import numpy as np

from uav_mj.analysis import convergence_time
from uav_mj.metrics import compute_metrics, tilt_deg
from uav_mj.outputs import cell, write_json
from uav_mj.scenario import load_scenario
from uav_mj.simulation import Simulation

REPO = Path(__file__).resolve().parent.parent
QUAD = REPO / "scenarios" / "s000_quad.toml"
HEX = REPO / "scenarios" / "s001_flight.toml"
#: Fault onset of seed 000's scenario, s.
T_FAULT_QUAD = 12.0
#: Position-error band for "recovered", m (the project's hover tolerance).
RECOVERY_BAND = 0.05
#: Window before the fault for the pre-fault RMSE, s (after the initial convergence).
PRE_WINDOW = 4.0
MODES = ("oracle", "bounds", "estimated", "joint")
#: The observer of each estimated mode: "estimated" the seed 001 bank (single-rotor
#: hypotheses), "joint" the joint diagnoser of all rotors (controllers/observers/joint.py).
OBSERVER = {"estimated": "ekf_bank", "joint": "joint_ekf"}
#: Bank settings of the closed-loop runs (the seed 001 scenarios' rate; R from the sensors).
BANK = ("observer.enabled=true", "observer.rate_hz=1000.0")


def sensor_overrides(path: Path, sensors: Sequence[str]) -> tuple[str, ...]:
    """``--set`` overrides that give a flight the ``[sensors.NAME]`` tables of ``path``."""
    with path.open("rb") as fh:
        tables = tomllib.load(fh).get("sensors", {})
    return tuple(f"sensors.{n}.{k}={v!r}" for n in sensors for k, v in tables.get(n, {}).items())


#: scenarios/s000_fault_noisy.toml's sensors (Pixhawk MPU-6000-class IMU, 100 Hz motion capture)
NOISY = REPO / "scenarios" / "s000_fault_noisy.toml"
IMU = ("gyro", "accelerometer", "attitude")
MOCAP = ("position", "velocity")
NOISE = sensor_overrides(NOISY, IMU + MOCAP)
QUAD_SETS: dict[str, tuple[str, tuple[str, ...]]] = {
    "s000": ("seed 000 scenario as written (4 rotors −36 %, biases, disturbances)", ()),
    "s000_noisy": ("seed 000 scenario as written, with the sensor noise of "
                   "scenarios/s000_fault_noisy.toml", NOISE),
    "s000_posvel": ("seed 000 scenario as written, with only the position and velocity noise of "
                    "scenarios/s000_fault_noisy.toml", sensor_overrides(NOISY, MOCAP)),
    "s000_imu": ("seed 000 scenario as written, with only the gyro, accelerometer and attitude "
                 "noise of scenarios/s000_fault_noisy.toml", sensor_overrides(NOISY, IMU)),
    "s000_nodist": ("same faults, no disturbances", ("disturbances=[]",)),
    "push": ("no fault, a 2 m/s² world-vertical push at 12 s (a false alarm test: a sudden push "
             "looks like a common rotor bias until the tilt tells them apart)",
             ("faults=[]", 'disturbances=[{kind="accel", axis="z", profile={kind="step", '
              't0=12.0, value=2.0}}]')),
    "rotor1": ("rotor 1 −48 % only (seed 000's ρ1), no biases, no disturbances",
               ('faults=[{actuator="rotor1", type="loss", '
                'profile={kind="step", t0=12.0, value=0.48}}]', "disturbances=[]")),
}
T_FAIL_HEX = 1.0
HEX_BASE = ("faults=[{actuator=\"rotor5\", type=\"failure\", t0=1.0}]",)
HEX_CASES: dict[str, tuple[str, tuple[str, ...]]] = {
    "pid": ("cascaded PID, nominal allocation (no diagnosis)",
            ("controller.name=pid", "controller.gains={}", "observer.enabled=false")),
    "bsmc_fixed": ("backstepping SMC, no reconfiguration",
                   ("controller.gains.reconfigure=false",)),
    "bsmc_paper": ("backstepping SMC + bank, reconfiguration as printed (yaw free)",
                   ("controller.gains.yaw_rate_damping=0.0",)),
    "bsmc_damped": ("backstepping SMC + bank, reconfiguration + yaw-rate damping (scenario)", ()),
}


# ------------------------------------------------------------------------------- helpers


def rest_height(model: mujoco.MjModel) -> float:
    """Height of the free body's origin (CoM) above the floor when it rests level on its lowest
    collision geometry (landing gear), m: from the compiled model's geom bounding boxes."""
    d = mujoco.MjData(model)
    d.qpos[:] = model.qpos0
    d.qpos[0:3] = 0.0
    d.qpos[3:7] = (1.0, 0.0, 0.0, 0.0)
    mujoco.mj_kinematics(model, d)
    body = int(model.jnt_bodyid[0])
    low = math.inf
    for g in range(model.ngeom):
        if model.geom_bodyid[g] != body or not (model.geom_contype[g] or model.geom_conaffinity[g]):
            continue
        c, h = model.geom_aabb[g, :3], model.geom_aabb[g, 3:]
        R = d.geom_xmat[g].reshape(3, 3)
        z = d.geom_xpos[g, 2] + R[2] @ c - np.abs(R[2]) @ h
        low = min(low, float(z))
    return -low


def fly(path: Path, overrides: Sequence[str], duration: float | None = None) -> dict[str, Any]:
    sc = load_scenario(path, list(overrides), duration=duration)
    sim = Simulation(sc)
    res = sim.run()
    m = compute_metrics(res)
    return {"res": res, "metrics": m, "ctrl_events": list(getattr(sim.controller, "events", [])),
            "rest_height": rest_height(sim.model), "floor_z": sc.arena.floor_z, "sim": sim}


def quad_row(job: tuple[str, str, float | None, str | None, tuple[str, ...]]) -> dict[str, Any]:
    """One quad flight (worker): fault set × knowledge mode (× controller, None: the
    scenario's), then ``extra`` overrides (``--set``)."""
    key, mode, duration, ctrl, extra = job
    know = "estimated" if mode in OBSERVER else mode
    over = (*QUAD_SETS[key][1], f"controller.knowledge={know}")
    if ctrl is not None:
        over = (*over, f"controller.name={ctrl}", "controller.gains={}")
    if mode in OBSERVER:
        over = (*over, *BANK, f'observer.name="{OBSERVER[mode]}"', "observer.gains={}")
    r = fly(QUAD, (*over, *extra), duration)
    res, m = r["res"], r["metrics"]
    tr = res.trace
    t = tr["t"]
    err = np.linalg.norm(tr["pos_w"] - tr["ref_pos_w"], axis=1)
    pre = (t >= T_FAULT_QUAD - PRE_WINDOW) & (t < T_FAULT_QUAD)
    after = t >= T_FAULT_QUAD
    row: dict[str, Any] = {
        "set": key,
        "mode": mode,
        "controller": ctrl or m["controller"],
        "duration_s": float(t[-1]),
        "rmse_pre_m": float(np.sqrt(np.mean(err[pre] ** 2))),
        "rmse_after_m": float(np.sqrt(np.mean(err[after] ** 2))),
        "rmse_after_xyz_m": np.sqrt(np.mean((tr["pos_w"] - tr["ref_pos_w"])[after] ** 2,
                                            axis=0)).tolist(),
        "peak_after_m": float(err[after].max()),
        "recovery_s": convergence_time(t, err, RECOVERY_BAND, t_from=T_FAULT_QUAD),
        # the robust z term's chatter under noise: the thrust command's spread, and how often a
        # rotor command sits at its limit
        "thrust_cmd_sd": float(tr["wrench_cmd"][after, 0].std()),
        "saturated_share": float(np.mean(
            ((tr["thrust_cmd"][after] <= r["sim"].params.ctrl_min + 1e-9)
             | (tr["thrust_cmd"][after] >= r["sim"].params.ctrl_max - 1e-9)).any(axis=1))),
        "crashed": m["crashed"],
        "wall_s": res.wall_s,
        "t": t[::20].tolist(),
        "err": err[::20].tolist(),
    }
    if mode in OBSERVER:
        faults = m["faults"]
        row.update(
            false_alarm_count=m["false_alarm_count"],
            false_alarm_time_s=m["false_alarm_time_s"],
            detections={f"{f['actuator']} {f['type']}": f["detection_time_s"] for f in faults},
            missed=sum(bool(f.get("missed_detection")) for f in faults),
            beta_error_max=max((f["beta_error"] for f in faults), default=math.nan),
            events=[(float(a), b) for a, b in res.events][:12],
            final_est_gain=tr["est_gain"][-1].tolist(),
            R=[m.get("observer_r_omega"), m.get("observer_r_acc")],
            # the bounds the robust z term was given (controller.residual_bounds applied)
            robust_z=[r["sim"].controller.ctx.bounds.F[0], r["sim"].controller.ctx.bounds.D[0]],
        )
        names = list(tr["obs_telemetry_names"])
        if "dhat_z" in names:
            # the estimate's error, what controller.residual_bounds must cover: from 0.5 s after
            # the fault (the estimate's convergence) to the end
            settled = t >= T_FAULT_QUAD + 0.5
            ot = tr["obs_telemetry"]
            nu = tr["fault_bias"].shape[1]
            ghat = ot[:, [names.index(f"ghat_{k + 1}") for k in range(nu)]]
            fhat = ot[:, [names.index(f"fhat_{k + 1}") for k in range(nu)]]
            # the rotors' lagged thrust T from the truth (force = g T + f), and the vertical
            # acceleration the diagnosis leaves unexplained: (Σ(gT + f) − Σ(ĝT + f̂))/m + d − d̂
            # (body-z thrust and world-z push added: the craft flies within 10° of level)
            g, f, force = tr["fault_gain"], tr["fault_bias"], tr["actuator_force"]
            T = (force - f) / g
            d_z = np.array([r["sim"].env.disturbance(ti)[0] for ti in t])
            mass = r["sim"].params.mass
            resid = ((force - ghat * T - fhat).sum(axis=1) / mass
                     + d_z - ot[:, names.index("dhat_z")])
            row.update(
                dz_error_max=float(np.abs(ot[settled, names.index("dhat_z")]
                                          - d_z[settled]).max()),
                fsum_error_max=float(np.abs(fhat[settled].sum(axis=1)
                                            - f[settled].sum(axis=1)).max()),
                z_residual_max=float(np.abs(resid[settled]).max()),
                z_residual_p99=float(np.percentile(np.abs(resid[settled]), 99)),
            )
    return row


def hex_row(job: tuple[str, float | None]) -> dict[str, Any]:
    """One hex flight (worker)."""
    key, duration = job
    r = fly(HEX, (*HEX_BASE, *HEX_CASES[key][1]), duration)
    res, m = r["res"], r["metrics"]
    tr = res.trace
    t = tr["t"]
    e = np.degrees(tr["euler_rpy"])
    after = t >= T_FAIL_HEX
    z = tr["pos_w"][:, 2]
    clearance = z - r["floor_z"] - r["rest_height"]
    fell = bool((clearance < 0.05).any())
    tl = tilt_deg(tr["quat_wxyz"])
    return {
        "case": key,
        "label": HEX_CASES[key][0],
        "duration_s": float(t[-1]),
        "crashed": bool(m["crashed"]),
        "fell": fell,
        "fell_at_s": float(t[np.argmax(clearance < 0.05)]) if fell else math.nan,
        "max_tilt_deg": m["max_tilt_deg"],
        "roll_range_deg": [float(e[after, 0].min()), float(e[after, 0].max())],
        "pitch_range_deg": [float(e[after, 1].min()), float(e[after, 1].max())],
        "altitude_loss_m": float(z[0] - z.min()),
        "final_pos_err_m": m["final_pos_err_m"],
        "yaw_rate_final": float(tr["omega_b"][-1, 2]),
        "yaw_rate_max_abs": float(np.abs(tr["omega_b"][after, 2]).max()),
        "spin_5_after_s": (float(t[after][np.argmax(np.abs(tr["omega_b"][after, 2]) > 5.0)]
                                 - T_FAIL_HEX)
                           if (np.abs(tr["omega_b"][after, 2]) > 5.0).any() else math.nan),
        "detected_after_s": next((float(a) - T_FAIL_HEX for a, b in res.events
                                  if "rotor5: failure" in b), math.nan),
        "rest_height_m": r["rest_height"],
        "events": [(float(a), b) for a, b in res.events],
        "ctrl_events": [(float(a), b) for a, b in r["ctrl_events"]],
        "t": t[::10].tolist(),
        "tilt": tl[::10].tolist(),
        "z": z[::10].tolist(),
        "wall_s": res.wall_s,
    }


def recovered_share(rows: dict[str, dict[str, Any]], mode: str = "estimated") -> float:
    """(RMSE_bounds − RMSE_mode) / (RMSE_bounds − RMSE_oracle) after the fault, in %."""
    o, b, e = (rows[k]["rmse_after_m"] for k in ("oracle", "bounds", mode))
    if not b - o > 1e-9:
        return math.nan
    return 100.0 * (b - e) / (b - o)


# ------------------------------------------------------------------------------- output


def write_md(quad: dict[str, dict[str, dict[str, Any]]], hexr: list[dict[str, Any]],
             path: Path, note: str) -> None:
    L = [f"# Closing the loop ({note})", ""]
    if quad:
        L += _quad_md(quad)
    if hexr:
        L += _hex_md(hexr)
    path.write_text("\n".join(L) + "\n")


def _group(key: str) -> tuple[str, str]:
    """``"set"`` or ``"set|controller"`` → (fault set label, controller)."""
    k, _, ctrl = key.partition("|")
    return QUAD_SETS[k][0], ctrl


def _quad_md(quad: dict[str, dict[str, dict[str, Any]]]) -> list[str]:
    L = ["## (a) Pixhawk quad: oracle vs bounds vs estimated (seed 001 EKF bank, 4 single-rotor "
         "filters) vs joint (joint diagnoser of all rotors)", "",
         f"Fault at {T_FAULT_QUAD:g} s. RMSE before: over the {PRE_WINDOW:g} s before the fault. "
         f"Recovery: error ≤ {RECOVERY_BAND * 100:g} cm for good (— : never). Share recovered = "
         "(RMSE_bounds − RMSE_mode) / (RMSE_bounds − RMSE_oracle) after the fault.", "",
         "| fault set | controller | mode | RMSE before (m) | RMSE after (m) | peak after (m) "
         "| x / y / z after (mm) | recovery (s) | thrust command sd after (N) "
         "| a rotor at its limit | share of the oracle's gain recovered |",
         "|---|---|---|---|---|---|---|---|---|---|---|"]
    for key, rows in quad.items():
        label, _ = _group(key)
        for mode in MODES:
            r = rows[mode]
            share = recovered_share(rows, mode) if mode in OBSERVER else math.nan
            L.append(f"| {label} | {r['controller']} | {mode} | {r['rmse_pre_m']:.4f} "
                     f"| {r['rmse_after_m']:.4f} | {r['peak_after_m']:.3f} | "
                     + " / ".join(f"{1e3 * v:.1f}" for v in r["rmse_after_xyz_m"])
                     + f" | {cell(r['recovery_s'], 2)} | {r['thrust_cmd_sd']:.2f} "
                       f"| {100 * r['saturated_share']:.0f} % | "
                     + (f"{0.0 if abs(share) < 0.5 else share:.0f} %"
                        if math.isfinite(share) else "")
                     + " |")
    L += ["", "Diagnosis in the estimated runs:", ""]
    for key, rows in quad.items():
        label, _ = _group(key)
        for mode in OBSERVER:
            e = rows[mode]
            det = ", ".join(f"{a} {cell(v)} s" for a, v in e["detections"].items())
            ev = "; ".join(f"{t:.3f} s {s}" for t, s in e["events"]) or "none"
            L.append(f"* {label}, {e['controller']}, {mode} ({OBSERVER[mode]}): events {ev}; "
                     f"detection after onset {det or '—'}; missed {e['missed']}; "
                     f"false alarms {e['false_alarm_count']} "
                     f"({e['false_alarm_time_s']:.2f} rotor·s); final ĝ "
                     + "[" + ", ".join(f"{g:.3f}" for g in e["final_est_gain"]) + "]"
                     + f"; robust z term bounds F = {e['robust_z'][0]:.3g} N, "
                       f"D = {e['robust_z'][1]:.3g} m/s²"
                     + (f"; from 0.5 s after the fault max |d̂_z − d_z| "
                        f"{e['dz_error_max']:.2f} m/s², max |Σf̂ − Σf| {e['fsum_error_max']:.2f} N"
                        f", vertical acceleration unexplained max {e['z_residual_max']:.2f} "
                        f"(p99 {e['z_residual_p99']:.2f}) m/s²"
                        if "dz_error_max" in e else ""))
    return [*L, ""]


def _hex_md(hexr: list[dict[str, Any]]) -> list[str]:
    L = [f"## (b) Tilted hex, rotor 5 fails at {T_FAIL_HEX:g} s of a 2 m hover "
          "(3.2–4.0 m/s wind)", "",
          "crashed: the metrics' flag (diverged, tilt > 90°, or on the floor). fell: the CoM came "
          f"within 5 cm of its resting height on the landing gear "
          f"({hexr[0]['rest_height_m']:.3f} m above the floor, from the model's collision "
          "geometry), i.e. the hex hit the ground.", "",
          "| controller | crashed | fell (at s) | max tilt (°) | roll after (°) | pitch after (°) "
          "| altitude loss (m) | final pos. error (m) | peak yaw rate (rad/s) "
          "| yaw rate past 5 rad/s after (s) | failure declared after (s) |",
          "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in hexr:
        fell = f"yes ({r['fell_at_s']:.2f})" if r["fell"] else "no"
        L.append(f"| {r['label']} | {cell(r['crashed'])} | {fell} | {r['max_tilt_deg']:.1f} "
                 f"| [{r['roll_range_deg'][0]:.1f}, {r['roll_range_deg'][1]:.1f}] "
                 f"| [{r['pitch_range_deg'][0]:.1f}, {r['pitch_range_deg'][1]:.1f}] "
                 f"| {r['altitude_loss_m']:.2f} | {r['final_pos_err_m']:.2f} "
                 f"| {r['yaw_rate_max_abs']:.1f} | {cell(r['spin_5_after_s'], 2)} "
                 f"| {cell(r['detected_after_s'])} |")
    return L


def figures(quad: dict[str, dict[str, dict[str, Any]]], hexr: list[dict[str, Any]],
            out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    if quad:
        paths.append(_quad_figure(plt, quad, out))
    if hexr:
        paths.append(_hex_figure(plt, hexr, out))
    return paths


def _quad_figure(plt, quad: dict[str, dict[str, dict[str, Any]]], out: Path) -> Path:
    fig, axs = plt.subplots(len(quad), 1, figsize=(7, 2.4 * len(quad)), squeeze=False)
    for ax, (key, rows) in zip(axs[:, 0], quad.items(), strict=True):
        for mode, c in zip(MODES, ("k", "tab:red", "tab:blue", "tab:green"), strict=True):
            r = rows[mode]
            ax.semilogy(r["t"], np.maximum(r["err"], 1e-4), color=c, lw=1.0, label=mode)
        ax.axvline(T_FAULT_QUAD, color="r", ls="--", lw=0.8)
        ax.set_xlim(T_FAULT_QUAD - 3, rows["oracle"]["t"][-1])
        ax.set_ylabel("|p − p_r| (m)")
        ax.set_title(" ".join(_group(key)), fontsize=8)
        ax.legend(fontsize=7)
    axs[-1, 0].set_xlabel("t (s)")
    fig.tight_layout()
    p = out / "quad_estimated.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    return p


def _hex_figure(plt, hexr: list[dict[str, Any]], out: Path) -> Path:
    fig, axs = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    for r in hexr:
        axs[0].plot(r["t"], r["tilt"], lw=1.0, label=r["label"])
        axs[1].plot(r["t"], r["z"], lw=1.0)
    axs[0].axhline(90, color="0.5", ls=":")
    axs[0].set_ylabel("tilt (°)")
    axs[0].set_ylim(0, 185)
    axs[0].legend(fontsize=7)
    axs[1].axhline(hexr[0]["rest_height_m"], color="0.5", ls=":", label="resting on the floor")
    axs[1].set_ylabel("altitude (m)")
    axs[1].legend(fontsize=7)
    for ax in axs:
        ax.axvline(T_FAIL_HEX, color="r", ls="--", lw=0.8)
    axs[1].set_xlabel("t (s)")
    axs[0].set_title("Tilted hex, rotor 5 failure at 1 s", fontsize=9)
    fig.tight_layout()
    p = out / "hex_failure.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="runs/closed_loop",
                    help="output folder (default runs/closed_loop)")
    ap.add_argument("--quick", action="store_true",
                    help="quad: 16 s flights (4 s after the fault), the single-rotor set only; "
                         "hex: 6 s, PID and damped reconfiguration only")
    ap.add_argument("--sets", nargs="*", choices=sorted(QUAD_SETS), default=None,
                    help="quad fault sets to fly (default: all; --quick: rotor1; none given: "
                         "the hex part only)")
    ap.add_argument("--controllers", nargs="*", default=None,
                    help="quad: fly these wrench controllers (registry names, default gains) "
                         "instead of the scenario's rgftsmc")
    ap.add_argument("--set", action="append", default=[], metavar="[MODE:]KEY=VALUE",
                    help="quad: a scenario override after the script's own, for every flight or "
                         "only MODE's (one of " + ", ".join(MODES) + "), e.g. "
                         "joint:observer.gains.report_accel=false; repeatable")
    ap.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1))
    a = ap.parse_args(argv)
    extra: dict[str, list[str]] = {m: [] for m in MODES}
    for s in a.set:
        head, sep, rest = s.partition(":")
        if sep and head in MODES and "=" not in head:
            extra[head].append(rest)
        elif sep and "=" not in head:
            ap.error(f"--set {s!r}: {head!r} is not a mode (expected one of {', '.join(MODES)})")
        else:
            for m in MODES:
                extra[m].append(s)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    sets = a.sets if a.sets is not None else (["rotor1"] if a.quick else list(QUAD_SETS))
    qdur = 16.0 if a.quick else None
    hdur = 6.0 if a.quick else 8.0
    hcases = ["pid", "bsmc_damped"] if a.quick else list(HEX_CASES)
    ctrls: list[str | None] = list(a.controllers) if a.controllers else [None]
    qjobs = [(k, mode, qdur, c, tuple(extra[mode])) for k in sets for c in ctrls for mode in MODES]
    hjobs = [(k, hdur) for k in hcases]
    t_wall = time.perf_counter()
    print(f"close_the_loop: {len(qjobs)} quad + {len(hjobs)} hex flights → {out}")
    if a.jobs > 1:
        with ProcessPoolExecutor(a.jobs) as ex:
            qrows = list(ex.map(quad_row, qjobs))
            hexr = list(ex.map(hex_row, hjobs))
    else:
        qrows = [quad_row(j) for j in qjobs]
        hexr = [hex_row(j) for j in hjobs]
    quad: dict[str, dict[str, dict[str, Any]]] = {}
    for r in qrows:
        key = r["set"] if not a.controllers else f"{r['set']}|{r['controller']}"
        quad.setdefault(key, {})[r["mode"]] = r
    note = "--quick" if a.quick else "full run"
    if a.set:
        note += ", " + " ".join(f"--set {s}" for s in a.set)
    write_md(quad, hexr, out / "closed_loop.md", note)
    summary = {"quad": {k: {m: {kk: vv for kk, vv in v.items() if kk not in ("t", "err")}
                            for m, v in rows.items()}
                        | {f"share_recovered_pct_{mode}": recovered_share(rows, mode)
                           for mode in OBSERVER}
                        for k, rows in quad.items()},
               "hex": [{k: v for k, v in r.items() if k not in ("t", "tilt", "z")}
                       for r in hexr]}
    write_json(out / "closed_loop.json", summary)
    for p in figures(quad, hexr, out):
        print(f"  wrote {p}")
    print(f"  wrote {out / 'closed_loop.md'} ({time.perf_counter() - t_wall:.1f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
