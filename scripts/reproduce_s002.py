"""Reproduce seed 002 §4 (Liao, Zong, Ma, CTA 2015): the S002 step flown by FTSMC in MuJoCo.

``python scripts/reproduce_s002.py [--out DIR] [--duration T] [--quick] [--no-runs] [--sweep]``

Flies ``scenarios/s002_step.toml`` with the sat boundary layer (eq. 29) and with sgn (eq. 19 as
printed), each with the scenario's sensor noise and noise-free (ideal sensors, every physics
step), and ``scenarios/s002_step_loss.toml`` (30 % loss of rotor 1 at t = 3 s). Writes into DIR:

* ``fig6_position.png``, ``fig7_attitude.png``, ``fig8_torque.png``: the paper's Figs. 6–8
  (position and attitude tracking, actuator torques against the paper's 0.3 N·m peak and the
  0.6375 N·m limit); ``fig_chattering.png`` (sat vs sgn), ``fig_reaching.png`` (|s| of the
  attitude channels against the eq. 25 bound), ``fig_loss.png`` (the 30 % loss);
* ``table.md`` (and the same numbers unrounded in ``table.json``): step response per axis,
  torques and chattering, the finite-time check, the loss case;
* ``runs/<case>/`` (unless ``--no-runs``): each flight's run folder (README "Output contract"),
  from which every table number can be recomputed;
* with ``--sweep``: ``sweep.md``, one gain changed at a time from the scenario's (the tuning
  record of ``docs/seed002.md``).

Every number ``docs/seed002.md`` quotes comes from this script:
``python scripts/reproduce_s002.py --out docs/figures/seed002 --no-runs --sweep``.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np

from controllers.smc import ftsmc_reaching_time, nonsingular_gains, nonsingular_power
from uav_mj.analysis import StepMetrics, convergence_time, step_metrics, total_variation_rate
from uav_mj.outputs import write_json
from uav_mj.scenario import load_scenario
from uav_mj.simulation import FlightResult, Simulation

REPO = Path(__file__).resolve().parent.parent
STEP = REPO / "scenarios" / "s002_step.toml"
LOSS = REPO / "scenarios" / "s002_step_loss.toml"

#: Seed 002 §4: "执行器输出力矩的峰值为 0.3 Nm" (peak actuator torque 0.3 N·m).
PAPER_PEAK_NM = 0.3
#: Seed 002 §4: 5 N × 0.1275 m, the largest roll/pitch torque one rotor pair can give.
LIMIT_NM = 0.6375
#: Ideal sensors: no noise, no bias, sampled every physics step (the paper's simulation).
NOISE_FREE = ("sensors={}",)
SGN = ("controller.gains.switching=sgn",)
#: Settling band of the tables (seed 002 gives none; 2 % is the usual one).
BAND = 0.02
QUICK_S = 4.5
ATT = ("roll", "pitch", "yaw")
AXES = ("x", "y", "z", "ψ")


@dataclass(frozen=True)
class Case:
    key: str
    label: str
    path: Path
    overrides: tuple[str, ...] = ()


CASES = (
    Case("sat-noise", "sat, noise", STEP),
    Case("sat-clean", "sat, noise-free", STEP, NOISE_FREE),
    Case("sgn-noise", "sgn, noise", STEP, SGN),
    Case("sgn-clean", "sgn, noise-free", STEP, SGN + NOISE_FREE),
    Case("sat-noise-loss", "sat, noise, 30 % loss rotor 1", LOSS),
)


# ------------------------------------------------------------------------------- flights


def fly(path: Path, overrides: Sequence[str] = (), duration: float | None = None) -> FlightResult:
    """One flight of a scenario file with ``--set``-style overrides."""
    sc = load_scenario(path, list(overrides), duration=duration)
    res = Simulation(sc).run()
    if res.diverged:
        raise RuntimeError(f"{path.name} {list(overrides)} diverged: {res.divergence}")
    return res


# ------------------------------------------------------------------------------- figures of merit


def _gain(gains: dict[str, Any], name: str, j: int) -> float:
    v = gains[name]
    return float(v[j]) if isinstance(v, list | tuple) else float(v)


def step_rows(tr: dict[str, np.ndarray]) -> dict[str, StepMetrics]:
    """Step metrics (``uav_mj.analysis.step_metrics``, 2 % band, last 1 s for the steady-state
    error) of x, y, z (truth ``pos_w``) and ψ (truth ``euler_rpy``) from the initial value to the
    reference at the end of the flight."""
    t = tr["t"]
    out = {}
    for i, a in enumerate("xyz"):
        y = tr["pos_w"][:, i]
        out[a] = step_metrics(t, y, float(y[0]), float(tr["ref_pos_w"][-1, i]), band=BAND)
    psi = tr["euler_rpy"][:, 2]
    out["ψ"] = step_metrics(t, psi, float(psi[0]), float(tr["ref_yaw"][-1]), band=BAND)
    return out


def torque_row(tr: dict[str, np.ndarray]) -> dict[str, list[float]]:
    """Peak |τ| (N·m) and total variation per second (N·m/s) of the commanded torques
    (``wrench_cmd[:, 1:4]``, what the controller asked for; ``metrics.json`` uses the same)."""
    tau = tr["wrench_cmd"][:, 1:4]
    return {
        "peak": np.abs(tau).max(axis=0).tolist(),
        "tv": total_variation_rate(tau, tr["t"]).tolist(),
    }


def nominal_reaching_time(s0: float, k1: float, k2: float, r: float, D: float,
                          target: float) -> float:
    """Time for ``d|s|/dt = −k1|s| − D − k2|s|^r`` (the eq. 19 closed loop outside the layer on
    an exact, undisturbed model, Δ = 0) to bring |s| from |s0| down to ``target``:
    ``∫ ds / (k1 s + D + k2 s^r)``, trapezoid rule on 20 001 points."""
    a = abs(s0)
    if a <= target:
        return 0.0
    s = np.linspace(target, a, 20001)
    f = 1.0 / (k1 * s + D + k2 * s**r)
    return float(np.sum(0.5 * (f[1:] + f[:-1]) * np.diff(s)))


def reaching_rows(
    tr: dict[str, np.ndarray], gains: dict[str, Any], B4: np.ndarray, inertia: np.ndarray
) -> list[dict[str, Any]]:
    """The finite-time check of the attitude channels (seed 002 eqs. 19–25) on one flight.

    For each of roll, pitch, yaw, with the sliding variable s the controller logged
    (``ctrl_telemetry``):

    * ``s0`` = s at the first control step (t = 0). For yaw that is the ψd = 0.3 rad step with
      a constant reference afterwards; for roll and pitch it is the initial state of their own
      surface, ``φd(0)``, ``θd(0)`` being the position loop's first tilt command (eq. 28);
    * ``target`` = δ with sat (reaching the boundary layer |s| ≤ δ, eq. 29), 0 with sgn
      (reaching the surface: the first sign change of s);
    * ``t_meas`` = first time |s| ≤ target (sat) or s changes sign (sgn);
    * ``t_bound`` = eq. 25 from s0 (``controllers.smc.ftsmc_reaching_time``; the time to s = 0,
      so also a bound for reaching |s| ≤ δ);
    * ``t_nominal`` = :func:`nominal_reaching_time` (what the law gives on an exact model);
    * the premise of eqs. 21–25, |Δ| ≤ D, audited: the lumped disturbance the channel saw,
      ``Δ_k = (s_{k+1} − s_k)/dt + k1 s_k + (D + k2|s_k|^r) w(s_k)`` (ṡ minus what the law
      gives on the exact model), its maximum over the reaching phase, the part of it due to the
      motor lag, ``(τ_applied − τ_cmd)/I`` (τ_applied = B4 · actuator_force), and the part due
      to the desired attitude moving while the law takes φ̇d = 0 (``−(α + β h'(e)) φ̇d``;
      0 for yaw), and ``t_premise``: the time from which |Δ| ≤ D holds to the end of the flight
      (NaN: never).
    """
    t = tr["t"]
    names = [str(n) for n in tr["ctrl_telemetry_names"]]
    switching = str(gains["switching"])
    r = float(gains["r_att"])
    a = int(gains["q_att"]) / int(gains["p_att"])
    applied = tr["actuator_force"] @ np.asarray(B4, dtype=float).T
    rows = []
    for j, ch in enumerate(ATT):
        s = tr["ctrl_telemetry"][:, names.index(f"s_{ch}")]
        k1, k2, D, delta, alpha, beta, eps = (
            _gain(gains, f"{n}_att", j)
            for n in ("k1", "k2", "D", "delta", "alpha", "beta", "epsilon")
        )
        s0 = float(s[0])
        if switching == "sat":
            target = delta
            hit = np.flatnonzero(np.abs(s) <= delta)
            w = np.clip(s / delta, -1.0, 1.0)
        else:
            target = 0.0
            hit = np.flatnonzero(np.sign(s) != np.sign(s0))
            w = np.sign(s)
        i_r = int(hit[0]) if len(hit) else len(s) - 1
        t_meas = float(t[i_r] - t[0]) if len(hit) else math.nan
        dt = np.diff(t)
        delta_all = np.diff(s) / dt + k1 * s[:-1] + (D + k2 * np.abs(s[:-1]) ** r) * w[:-1]
        lag = (applied[:-1, 1 + j] - tr["wrench_cmd"][:-1, 1 + j]) / float(inertia[j])
        if ch == "yaw":
            ref = np.zeros_like(lag)
        else:
            e = tr["euler_rpy"][:, j] - tr["desired_rpy"][:, j]
            k3, k4 = nonsingular_gains(a, eps)
            dh = np.array([nonsingular_power(float(x), a, eps, k3, k4)[1] for x in e[:-1]])
            ref = -(alpha + beta * dh) * np.diff(tr["desired_rpy"][:, j]) / dt
        ph = slice(0, max(i_r, 1))
        # With sgn the 1 kHz loop chatters and the finite difference of s is dominated by the
        # ±(D + k2|s|^r) switching: the premise can only be audited with the boundary layer.
        t_premise = max_s_premise = math.nan
        if switching == "sat":
            bad = np.flatnonzero(np.abs(delta_all) > D)
            i_p = 0 if not len(bad) else int(bad[-1]) + 1
            if i_p < len(delta_all):
                t_premise = float(t[i_p] - t[0])
                max_s_premise = float(np.abs(s[i_p:]).max())
        e0 = float(tr["euler_rpy"][0, j] - (tr["ref_yaw"][0] if ch == "yaw"
                                            else tr["desired_rpy"][0, j]))
        rows.append({
            "channel": ch,
            "switching": switching,
            "e0": e0,
            "s0": s0,
            "target": target,
            "t_meas": t_meas,
            "t_bound": ftsmc_reaching_time(s0, k1, k2, r),
            "t_nominal": nominal_reaching_time(s0, k1, k2, r, D, target),
            "D": D,
            "max_delta": float(np.abs(delta_all[ph]).max()),
            "max_delta_lag": float(np.abs(lag[ph]).max()),
            "max_delta_ref": float(np.abs(ref[ph]).max()),
            "t_premise": t_premise,
            "max_s_premise": max_s_premise,
            "max_s_after": float(np.abs(s[i_r:]).max()),
        })
    return rows


#: Band around the new steady offset after a fault (m for x, y, z; rad for ψ).
OFFSET_BAND = 0.005


def loss_row(tr: dict[str, np.ndarray], t_fault: float, tail_s: float = 1.0) -> dict[str, Any]:
    """The rotor-loss response: per axis x, y, z, ψ (m, rad) the largest |e| after the fault,
    the steady offset (mean signed e over the last ``tail_s``) and the time after the fault from
    which e stays within ±``OFFSET_BAND`` of that offset; the steady attitude tracking errors
    φ − φd, θ − θd (rad); the peak commanded torques after the fault (N·m); the steady commands
    of the rotors (N, mean over the last ``tail_s``)."""
    t = tr["t"]
    after = t >= t_fault
    tail = t >= t[-1] - tail_s
    e = np.column_stack([
        tr["pos_w"] - tr["ref_pos_w"],
        (tr["euler_rpy"][:, 2] - tr["ref_yaw"] + np.pi) % (2 * np.pi) - np.pi,
    ])
    ea = np.abs(e[after])
    offset = e[tail].mean(axis=0)
    att = tr["euler_rpy"][:, :2] - tr["desired_rpy"][:, :2]
    return {
        "t_fault": t_fault,
        "max_err": ea.max(axis=0).tolist(),
        "offset": offset.tolist(),
        "t_offset": [convergence_time(t, e[:, i] - offset[i], OFFSET_BAND, t_from=t_fault)
                     for i in range(4)],
        "att_offset": att[tail].mean(axis=0).tolist(),
        "peak_after": np.abs(tr["wrench_cmd"][after, 1:4]).max(axis=0).tolist(),
        "rotor_cmd": tr["thrust_cmd"][tail].mean(axis=0).tolist(),
    }


# ------------------------------------------------------------------------------- tables


def _f(x: float, fmt: str) -> str:
    return "—" if x is None or not math.isfinite(x) else format(x, fmt)


def _step_table(results: dict[str, dict[str, Any]]) -> list[str]:
    lines = [
        "### Step response",
        "",
        "Truth from the trace; rise 10–90 %, settling into ±2 % of the step for good, overshoot",
        "in % of the step, steady-state error = mean |y − y_ref| over the last 1 s (mm for x, y,",
        "z; mrad for ψ). — : never (the error leaves the band again before the end).",
        "",
        "| case | axis | rise (s) | settling 2 % (s) | overshoot (%) | steady-state error |",
        "|---|---|---|---|---|---|",
    ]
    for c in CASES:
        if c.key not in results:
            continue
        for ax, m in results[c.key]["step"].items():
            lines.append(
                f"| {c.label} | {ax} | {_f(m['rise_s'], '.2f')} | {_f(m['settling_s'], '.2f')} | "
                f"{_f(m['overshoot_pct'], '.1f')} | {_f(m['steady_state_error'] * 1e3, '.2f')} |"
            )
    return lines


def _torque_table(results: dict[str, dict[str, Any]]) -> list[str]:
    lines = [
        "### Actuator torques and chattering",
        "",
        f"Commanded torques. Paper: peak ≈ {PAPER_PEAK_NM} N·m; limit {LIMIT_NM} N·m (roll, pitch:",
        "5 N × 0.1275 m; the yaw limit of this quad is 0.0994 N·m). Chattering: total variation of",
        "the torque command per second, Σ|Δτ| / T (N·m/s).",
        "",
        "| case | peak τx (N·m) | peak τy (N·m) | peak τz (N·m) | max peak / 0.3 | "
        "max peak / 0.6375 | TV τx | TV τy | TV τz |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for c in CASES:
        if c.key not in results:
            continue
        q = results[c.key]["torque"]
        pk, tv = q["peak"], q["tv"]
        lines.append(
            f"| {c.label} | {pk[0]:.3f} | {pk[1]:.3f} | {pk[2]:.3f} | "
            f"{max(pk) / PAPER_PEAK_NM:.2f} | {max(pk) / LIMIT_NM:.2f} | "
            f"{tv[0]:.2f} | {tv[1]:.2f} | {tv[2]:.2f} |"
        )
    return lines


def _reaching_table(results: dict[str, dict[str, Any]]) -> list[str]:
    lines = [
        "### Finite-time check (attitude channels, noise-free)",
        "",
        "e0 = angle − desired at t = 0 (rad), s0 = s at t = 0; target |s| ≤ δ (sat) or s = 0",
        "(sgn); t_meas measured in MuJoCo, t_25 the eq. 25 bound from s0, t_nom the law on the",
        "exact, undisturbed model; max |Δ| over the reaching phase (lag part, moving-φd part)",
        "against D (rad/s²); t_premise: from when |Δ| ≤ D holds to the end (sat only), max |s|",
        "from then on (≤ δ: the layer is invariant, eq. 24); max |s| after: the largest |s| after",
        "the first entry.",
        "",
        "| case | channel | e0 (rad) | s0 (rad/s) | target | t_meas (s) | t_25 (s) | t_nom (s) | "
        "max \\|Δ\\| | lag | moving φd | D | t_premise (s) | max \\|s\\| from t_premise | "
        "max \\|s\\| after |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for c in CASES:
        if c.key not in results or "reaching" not in results[c.key]:
            continue
        for row in results[c.key]["reaching"]:
            lines.append(
                f"| {c.label} | {row['channel']} | {row['e0']:.3f} | {row['s0']:.3f} | "
                f"{row['target']:.2f} | "
                f"{_f(row['t_meas'], '.3f')} | {row['t_bound']:.3f} | {row['t_nominal']:.3f} | "
                f"{row['max_delta']:.1f} | {row['max_delta_lag']:.1f} | "
                f"{row['max_delta_ref']:.1f} | {row['D']:.1f} | {_f(row['t_premise'], '.3f')} | "
                f"{_f(row['max_s_premise'], '.2f')} | {row['max_s_after']:.2f} |"
            )
    return lines


def _loss_table(results: dict[str, dict[str, Any]]) -> list[str]:
    if "sat-noise-loss" not in results:
        return []
    q = results["sat-noise-loss"]["loss"]
    lines = [
        "### 30 % loss of rotor 1",
        "",
        f"Rotor 1 (front, +x) at 70 % from t = {q['t_fault']:g} s, unknown to the controller. "
        "Largest |e| after",
        "the fault (mm; mrad for ψ), steady offset = mean signed error over the last 1 s, and",
        f"the time after the fault from which e stays within ±{OFFSET_BAND * 1e3:g} mm "
        f"(mrad) of that offset.",
        "",
        "| axis | max \\|e\\| after fault | steady offset | on the offset ±5 after (s) |",
        "|---|---|---|---|",
    ]
    for i, ax in enumerate(AXES):
        lines.append(
            f"| {ax} | {q['max_err'][i] * 1e3:.1f} | {q['offset'][i] * 1e3:.1f} | "
            f"{_f(q['t_offset'][i], '.2f')} |"
        )
    pk = q["peak_after"]
    ao = q["att_offset"]
    cmd = q["rotor_cmd"]
    lines += [
        "",
        f"Steady attitude tracking errors: φ − φd {ao[0] * 1e3:.1f} mrad, θ − θd "
        f"{ao[1] * 1e3:.1f} mrad.",
        f"Peak torque after the fault: τx {pk[0]:.3f}, τy {pk[1]:.3f}, τz {pk[2]:.3f} N·m. "
        f"Steady rotor commands (N): {', '.join(f'{v:.3f}' for v in cmd)} "
        "(hover 1.533).",
    ]
    return lines


def write_table(results: dict[str, dict[str, Any]], path: Path, note: str) -> None:
    lines = [f"# S002 step, FTSMC in MuJoCo ({note})", ""]
    for part in (_step_table, _torque_table, _reaching_table, _loss_table):
        lines += part(results)
        lines.append("")
    path.write_text("\n".join(lines))


# ------------------------------------------------------------------------------- figures


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def figures(traces: dict[str, dict[str, np.ndarray]], results: dict[str, dict[str, Any]],
            out: Path) -> list[Path]:
    """Figs. 6–8 of seed 002 (from the sat flight with noise, the noise-free flight dashed),
    plus chattering, reaching and loss figures."""
    plt = _plt()
    paths = []
    tr, cl = traces["sat-noise"], traces.get("sat-clean")

    def save(fig, name):
        fig.tight_layout()
        p = out / name
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)

    # Fig. 6: position tracking
    fig, axs = plt.subplots(3, 1, figsize=(7, 6.5), sharex=True)
    for i, (ax, n) in enumerate(zip(axs, "xyz", strict=True)):
        ax.plot(tr["t"], tr["ref_pos_w"][:, i], "k:", lw=1.2, label=f"{n}_d")
        ax.plot(tr["t"], tr["pos_w"][:, i], "C0", lw=1.4, label=f"{n}, sat, noise")
        if cl is not None:
            ax.plot(cl["t"], cl["pos_w"][:, i], "C1--", lw=1.0, label=f"{n}, sat, noise-free")
        ax.set_ylabel(f"{n} (m)")
        ax.grid(alpha=0.3)
        ax.legend(loc="lower right", fontsize=8)
    axs[-1].set_xlabel("t (s)")
    axs[0].set_title("Seed 002 Fig. 6: position tracking (FTSMC, MuJoCo)")
    save(fig, "fig6_position.png")

    # Fig. 7: attitude tracking
    fig, axs = plt.subplots(3, 1, figsize=(7, 6.5), sharex=True)
    for i, (ax, n) in enumerate(zip(axs, ("φ", "θ", "ψ"), strict=True)):
        d = tr["ref_yaw"] if i == 2 else tr["desired_rpy"][:, i]
        ax.plot(tr["t"], d, "k:", lw=1.2, label=f"{n}_d")
        ax.plot(tr["t"], tr["euler_rpy"][:, i], "C0", lw=1.2, label=f"{n}, sat, noise")
        if cl is not None:
            ax.plot(cl["t"], cl["euler_rpy"][:, i], "C1--", lw=1.0, label=f"{n}, noise-free")
        ax.set_ylabel(f"{n} (rad)")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    axs[-1].set_xlabel("t (s)")
    axs[0].set_title("Seed 002 Fig. 7: attitude tracking")
    save(fig, "fig7_attitude.png")

    # Fig. 8: actuator torques
    fig, axs = plt.subplots(3, 1, figsize=(7, 6.5), sharex=True)
    applied = None
    if "B4" in results.get("_params", {}):
        applied = tr["actuator_force"] @ np.asarray(results["_params"]["B4"]).T
    for i, (ax, n) in enumerate(zip(axs, ("τx", "τy", "τz"), strict=True)):
        ax.plot(tr["t"], tr["wrench_cmd"][:, 1 + i], "C0", lw=0.9, label=f"{n} commanded")
        if applied is not None:
            ax.plot(tr["t"], applied[:, 1 + i], "C2", lw=0.9, alpha=0.8,
                    label=f"{n} applied (motor lag)")
        for v, color, ls, lab in ((PAPER_PEAK_NM, "C3", "--", "paper peak 0.3"),
                                  (LIMIT_NM, "k", "-", "limit 0.6375")):
            ax.axhline(v, color=color, ls=ls, lw=0.8, label=lab)
            ax.axhline(-v, color=color, ls=ls, lw=0.8)
        if i == 2:
            lim = float(results.get("_params", {}).get("yaw_limit", 0.0994))
            ax.axhline(lim, color="0.5", ls="-.", lw=0.8, label=f"yaw limit {lim:.4f}")
            ax.axhline(-lim, color="0.5", ls="-.", lw=0.8)
        ax.set_ylabel(f"{n} (N·m)")
        ax.set_ylim(-0.7, 0.7)
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=7, ncol=2)
    axs[-1].set_xlabel("t (s)")
    axs[0].set_title("Seed 002 Fig. 8: actuator torques (sat, noise)")
    save(fig, "fig8_torque.png")

    # sat vs sgn chattering (pitch torque, first 3 s)
    if "sgn-noise" in traces:
        fig, axs = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
        for ax, (a, b, title) in zip(axs, (("sat-clean", "sgn-clean", "noise-free"),
                                           ("sat-noise", "sgn-noise", "with sensor noise")),
                                     strict=True):
            for key, col in ((b, "C3"), (a, "C0")):
                if key in traces:
                    q = traces[key]
                    ax.plot(q["t"], q["wrench_cmd"][:, 2], col, lw=0.7,
                            label=f"{key.split('-')[0]}: TV τy "
                                  f"{results[key]['torque']['tv'][1]:.2f} N·m/s")
            ax.set_ylabel("τy (N·m)")
            ax.set_title(f"pitch torque command, sat (eq. 29) vs sgn (eq. 19), {title}",
                         fontsize=9)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
            ax.set_xlim(0.0, min(3.0, float(q["t"][-1])))
        axs[-1].set_xlabel("t (s)")
        save(fig, "fig_chattering.png")

    # reaching: |s| of the attitude channels and the eq. 25 bound
    if cl is not None and "reaching" in results.get("sat-clean", {}):
        names = [str(n) for n in cl["ctrl_telemetry_names"]]
        fig, axs = plt.subplots(3, 1, figsize=(7, 6.5), sharex=True)
        for ax, row in zip(axs, results["sat-clean"]["reaching"], strict=True):
            s = cl["ctrl_telemetry"][:, names.index(f"s_{row['channel']}")]
            ax.semilogy(cl["t"], np.abs(s) + 1e-6, "C0", lw=1.0, label="|s|")
            ax.axhline(row["target"], color="k", ls=":", lw=1.0, label="δ")
            ax.axvline(row["t_meas"], color="C0", ls="--", lw=0.8,
                       label=f"reached {row['t_meas']:.3f} s")
            ax.axvline(row["t_bound"], color="C3", ls="--", lw=0.8,
                       label=f"eq. 25 bound {row['t_bound']:.3f} s")
            ax.set_ylabel(f"|s_{row['channel']}| (rad/s)")
            ax.grid(alpha=0.3, which="both")
            ax.legend(fontsize=7, loc="upper right")
        axs[-1].set_xlim(0.0, min(1.5, float(cl["t"][-1])))
        axs[-1].set_xlabel("t (s)")
        axs[0].set_title("attitude sliding variables, noise-free (sat)")
        save(fig, "fig_reaching.png")

    # loss
    if "sat-noise-loss" in traces:
        q = traces["sat-noise-loss"]
        t0 = results["sat-noise-loss"]["loss"]["t_fault"]
        fig, axs = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
        for i, n in enumerate("xyz"):
            axs[0].plot(q["t"], (q["pos_w"][:, i] - q["ref_pos_w"][:, i]) * 100, lw=1.0,
                        label=f"e_{n}")
        axs[0].set_ylabel("position error (cm)")
        axs[0].set_ylim(-10, 10)
        for i, n in enumerate(("τx", "τy", "τz")):
            axs[1].plot(q["t"], q["wrench_cmd"][:, 1 + i], lw=0.8, label=n)
        axs[1].set_ylabel("torque command (N·m)")
        for ax in axs:
            ax.axvline(t0, color="k", ls="--", lw=0.8)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8, loc="upper right")
        axs[0].set_title(f"30 % loss of rotor 1 at t = {t0:g} s (sat, noise)")
        axs[-1].set_xlabel("t (s)")
        save(fig, "fig_loss.png")
    return paths


# ------------------------------------------------------------------------------- the cases


def _metrics(res: FlightResult) -> dict[str, Any]:
    """Every table number of one flight (plain floats, JSON-ready)."""
    tr = res.trace
    sc = res.scenario
    out: dict[str, Any] = {
        "step": {
            k: {"rise_s": m.rise_s, "settling_s": m.settling_s, "overshoot_pct": m.overshoot_pct,
                "steady_state_error": m.steady_state_error}
            for k, m in step_rows(tr).items()
        },
        "torque": torque_row(tr),
        "duration_s": float(tr["t"][-1]),
        "wall_s": res.wall_s,
        "gains": dict(sc.controller.gains),
    }
    if sc.faults:
        out["loss"] = loss_row(tr, float(sc.faults[0].t0))
    return out


def run_cases(duration: float | None, runs_dir: Path | None,
              log: Callable[[str], None] = print) -> tuple[dict, dict]:
    """Fly every case; returns (results, traces)."""
    results: dict[str, dict[str, Any]] = {}
    traces: dict[str, dict[str, np.ndarray]] = {}
    params = None
    for c in CASES:
        res = fly(c.path, c.overrides, duration)
        tr = res.trace
        traces[c.key] = tr
        params = res.params
        m = _metrics(res)
        if c.key.endswith("clean"):
            m["reaching"] = reaching_rows(tr, m["gains"], res.params.B4,
                                          np.diag(res.params.inertia))
        results[c.key] = m
        log(f"  {c.label}: {res.scenario.sim.duration_s:g} s flown in {res.wall_s:.1f} s")
        if runs_dir is not None:
            from uav_mj.outputs import write_run

            write_run(res, runs_dir / c.key)
    if params is not None:
        lo = np.minimum(params.B4 * params.ctrl_min, params.B4 * params.ctrl_max).sum(axis=1)
        results["_params"] = {"B4": np.asarray(params.B4).tolist(),
                              "inertia": np.diag(params.inertia).tolist(),
                              "yaw_limit": float(-lo[3])}
    return results, traces


# ------------------------------------------------------------------------------- gain sweep

#: One change at a time from the scenario's gains (labels as docs/seed002.md uses them).
SWEEP: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("scenario gains", ()),
    ("controllers/README defaults (analytic tuning)", ("controller.gains={}",)),
    ("α_pos 1.0 (×0.5)", ("controller.gains.alpha_pos=1.0",)),
    ("α_pos 3.0 (×1.5)", ("controller.gains.alpha_pos=3.0",)),
    ("k1_pos 1.25 (×0.5)", ("controller.gains.k1_pos=1.25",)),
    ("k1_pos 5.0 (×2)", ("controller.gains.k1_pos=5.0",)),
    ("D_pos 0.2 (README default)", ("controller.gains.D_pos=0.2",)),
    ("D_pos 2.4 (×2)", ("controller.gains.D_pos=2.4",)),
    ("δ_pos 0.1", ("controller.gains.delta_pos=0.1",)),
    ("δ_pos 1.0", ("controller.gains.delta_pos=1.0",)),
    ("α_att ×0.5", ("controller.gains.alpha_att=[6.0,6.0,2.5]",)),
    ("α_att ×1.5", ("controller.gains.alpha_att=[18.0,18.0,7.5]",)),
    ("β_att 1.0", ("controller.gains.beta_att=1.0",)),
    ("β_att 4.0", ("controller.gains.beta_att=4.0",)),
    ("k1_att ×0.5", ("controller.gains.k1_att=[5.0,5.0,3.0]",)),
    ("k1_att ×2", ("controller.gains.k1_att=[20.0,20.0,12.0]",)),
    ("k2_att ×0.5", ("controller.gains.k2_att=[2.0,2.0,1.0]",)),
    ("k2_att ×2", ("controller.gains.k2_att=[8.0,8.0,4.0]",)),
    ("D_att 1 (README default)", ("controller.gains.D_att=1.0",)),
    ("D_att 25, 25, 3 (the loss at hover command only)",
     ("controller.gains.D_att=[25.0,25.0,3.0]",)),
    ("D_att ×2", ("controller.gains.D_att=[80.0,80.0,6.0]",)),
    ("ε_att 0.01", ("controller.gains.epsilon_att=0.01",)),
    ("ε_att 0.1", ("controller.gains.epsilon_att=0.1",)),
    ("δ_att ×0.5", ("controller.gains.delta_att=[1.5,1.5,0.5]",)),
    ("δ_att ×2", ("controller.gains.delta_att=[6.0,6.0,2.0]",)),
    ("yaw gains = roll/pitch gains",
     ("controller.gains.alpha_att=12.0", "controller.gains.k1_att=10.0",
      "controller.gains.k2_att=4.0", "controller.gains.D_att=40.0",
      "controller.gains.delta_att=3.0", "controller.gains.epsilon_att=0.03")),
    ("switching sgn", SGN),
    ("attitude_derivative rate", ("controller.gains.attitude_derivative=rate",)),
)


def sweep_one(item: tuple[str, tuple[str, ...]]) -> dict[str, Any]:
    """One sweep variant: the S002 step with noise and the loss flight."""
    label, over = item
    row: dict[str, Any] = {"label": label, "overrides": list(over)}
    try:
        res = fly(STEP, over)
        loss = fly(LOSS, over)
    except RuntimeError as exc:
        row["error"] = str(exc)
        return row
    st = step_rows(res.trace)
    q = torque_row(res.trace)
    lt = loss.trace
    t_fault = float(loss.scenario.faults[0].t0)
    lr = loss_row(lt, t_fault)
    e_after = (lt["pos_w"] - lt["ref_pos_w"])[lt["t"] >= t_fault]
    row.update(
        settle=max(st[a].settling_s for a in "xyz"),
        overshoot=max(st[a].overshoot_pct for a in "xyz"),
        settle_yaw=st["ψ"].settling_s,
        overshoot_yaw=st["ψ"].overshoot_pct,
        peak=q["peak"],
        tv=float(sum(q["tv"])),
        loss_offset=float(np.linalg.norm(lr["offset"][:3])),
        loss_max=float(np.linalg.norm(e_after, axis=1).max()),
    )
    return row


def write_sweep(rows: list[dict[str, Any]], path: Path) -> None:
    lines = [
        "# FTSMC gain sweep on the S002 step (MuJoCo, with sensor noise)",
        "",
        "One change at a time from `scenarios/s002_step.toml`. Settling: slowest of x, y, z into",
        "±2 %; TV: Σ of the three torque total variations (N·m/s); loss: `s002_step_loss.toml`",
        "(30 % loss of rotor 1 at 3 s): |mean e| over the last 1 s and the largest |e| after the",
        "fault (position error norms). — : never settles.",
        "",
        "| variant | settling x,y,z (s) | overshoot (%) | ψ settling (s) | ψ overshoot (%) | "
        "peak τx, τy, τz (N·m) | TV (N·m/s) | loss offset (mm) | loss max (mm) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        if "error" in r:
            lines.append(f"| {r['label']} | {r['error']} | | | | | | | |")
            continue
        pk = ", ".join(f"{v:.3f}" for v in r["peak"])
        lines.append(
            f"| {r['label']} | {_f(r['settle'], '.2f')} | {r['overshoot']:.1f} | "
            f"{_f(r['settle_yaw'], '.2f')} | {r['overshoot_yaw']:.1f} | {pk} | {r['tv']:.2f} | "
            f"{r['loss_offset'] * 1e3:.1f} | {r['loss_max'] * 1e3:.1f} |"
        )
    path.write_text("\n".join(lines) + "\n")


# ------------------------------------------------------------------------------- main


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="runs/s002", help="output folder (default runs/s002)")
    ap.add_argument("--duration", type=float, default=None,
                    help="flight duration in s for every case (default: the scenario files')")
    ap.add_argument("--quick", action="store_true",
                    help=f"short flights ({QUICK_S:g} s; the fault still happens at 3 s)")
    ap.add_argument("--no-runs", action="store_true",
                    help="do not write the per-flight run folders (trace.npz, …) under OUT/runs")
    ap.add_argument("--sweep", action="store_true", help="also write the gain sweep sweep.md")
    ap.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1),
                    help="processes for --sweep")
    a = ap.parse_args(argv)
    if a.duration is not None and not a.duration > 0:
        ap.error(f"--duration must be > 0, got {a.duration}")
    duration = a.duration if a.duration is not None else (QUICK_S if a.quick else None)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    runs = None if a.no_runs else out / "runs"
    t_wall = time.perf_counter()
    print(f"reproduce_s002: flying {len(CASES)} cases → {out}")
    results, traces = run_cases(duration, runs)
    note = (f"durations: {results['sat-noise']['duration_s']:g} s step, "
            f"{results['sat-noise-loss']['duration_s']:g} s loss; noise seed 0")
    write_table(results, out / "table.md", note)
    write_json(out / "table.json", results)
    for p in figures(traces, results, out):
        print(f"  wrote {p}")
    print(f"  wrote {out / 'table.md'}")
    if a.sweep:
        print(f"reproduce_s002: gain sweep, {len(SWEEP)} variants × 2 flights")
        if a.jobs > 1:
            with ProcessPoolExecutor(a.jobs) as ex:
                rows = list(ex.map(sweep_one, SWEEP))
        else:
            rows = [sweep_one(item) for item in SWEEP]
        write_sweep(rows, out / "sweep.md")
        write_json(out / "sweep.json", rows)
        print(f"  wrote {out / 'sweep.md'}")
    print(f"reproduce_s002: done in {time.perf_counter() - t_wall:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
