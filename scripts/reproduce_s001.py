"""Reproduce seed 001 §4 (Wang, Zhao, Bai et al., JZU 2018): the EKF fault-observer bank and the
self-reconfiguring backstepping SMC on the tilted hex, in MuJoCo.

``python scripts/reproduce_s001.py [--out DIR] [--quick] [--no-runs] [--jobs N] [--ablations]``

Flies the S001 scenarios and writes into DIR (default ``runs/s001``):

* ``fig5_fading_memory.png``: the lift-factor estimate of observer 1 from k̂ = 0 with
  S = 1.0, 1.04, 1.08 (``scenarios/s001_observer_S1{00,04,08}.toml``), against the paper's
  convergence times; also flown with the bank at 500 Hz (not with ``--quick``), since S acts per
  step and the paper gives no sample time;
* ``fig6_all_observers.png``: all six observers converging at once
  (``scenarios/s001_observer_all.toml``);
* ``fig7_two_faults.png``: rotor 3 abrupt to 74 % at 0.1 s, rotor 6 gradual to 68 % from 0.25 s
  (``scenarios/s001_observer_fig7.toml``): raw estimates, trusted estimates, truth;
* ``fig9_gain_fault.png``, ``fig10_failure.png``: roll, pitch, yaw of the paper's two flight
  experiments (rotor 6 gain fault at 2 s; rotor 5 failure at 3.8 s), each flown alone from
  ``scenarios/s001_flight.toml``, with the fault, the diagnosis and the reconfiguration marked;
  ``fig_flight.png``: the scenario as written (both faults in one flight), with the paper's
  yaw-free reconfiguration as printed (no yaw-rate damping) for comparison;
* ``table.md`` (the numbers unrounded in ``table.json``): convergence times and estimate noise
  per S, Fig. 6 and Fig. 7 results, and per flight fault the detection time, the attitude
  excursion, the peak deviation, the roll jump and the recovery time, against the paper;
* ``runs/<case>/`` (unless ``--no-runs``): each flight's run folder (README "Output contract");
* with ``--ablations``: ``ablations.md``, the design choices of docs/seed001.md flown both ways
  (q_acc, the observability gate, the gain-fault size, noise-free sensors) and the hover
  feasibility after the failure against β6.

Every number ``docs/seed001.md`` quotes comes from this script:
``python scripts/reproduce_s001.py --out docs/figures/seed001 --no-runs --ablations``.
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
from dataclasses import dataclass
from pathlib import Path
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np

from uav_mj.analysis import convergence_time
from uav_mj.metrics import compute_metrics
from uav_mj.outputs import cell, write_json
from uav_mj.scenario import parse_override, scenario_from_dict, set_dotted
from uav_mj.simulation import Simulation

REPO = Path(__file__).resolve().parent.parent
SCEN = REPO / "scenarios"

#: Seed 001 §4, Fig. 5: time at which the estimate reaches the set value ("到达设定值"), s, read
#: as instants on the figure's axis (the estimation starts at 0.06 s): S = 1.0 "more than 0.2 s",
#: S = 1.04 "about 0.14 s", S = 1.08 "about 0.11 s".
PAPER_FIG5 = {1.0: (">", 0.2), 1.04: ("≈", 0.14), 1.08: ("≈", 0.11)}
PAPER_FIG5_START = 0.06
#: Fig. 6: all observers start at 0.025 s and are near the set values at about 0.10 s; the
#: conclusion: "accurate after 0.08 s".
PAPER_FIG6 = (0.025, 0.10)
#: Figs. 9–10: attitude after the rotor 6 gain fault, [φ, θ, ψ] in degrees from [0, 0, 30];
#: stable again at about 2.5 s; rotor 5 failure: a 12° roll jump, roll recovered within 0.5 s.
PAPER_GAIN_ATT = (-6.0, 6.0, 38.0)
PAPER_GAIN_RECOVERY = 0.5
PAPER_FAIL_ROLL_JUMP = 12.0
PAPER_FAIL_RECOVERY = 0.5
#: Convergence band of the estimates (fraction of the set value): the time after which
#: |ĝ − g| stays within it.
BAND = 0.05
#: Attitude recovery band, degrees: the time after the fault from which the roll and pitch
#: tracking errors |φ − φd|, |θ − θd| stay below it until the next fault (or the end). About
#: ten times the pre-fault RMS tracking error (0.12–0.14° in wind); ``table.json`` also has the
#: times for 1, 2 and 3°.
ATT_BAND = 1.5
OTHER_BANDS = (1.0, 2.0, 3.0)
#: Tail of a Fig. 5 flight over which the estimate noise is measured (after convergence), s.
NOISE_TAIL = 0.4
ATT = ("roll", "pitch", "yaw")


@dataclass(frozen=True)
class Case:
    key: str
    label: str
    path: str
    overrides: tuple[str, ...] = ()
    drop_faults: tuple[int, ...] = ()


def cases(quick: bool) -> list[Case]:
    out = [
        Case(f"fig5_S{s}", f"Fig. 5, S = {s / 100:g}", f"s001_observer_S{s}.toml")
        for s in (100, 104, 108)
    ]
    if not quick:
        out += [
            Case(f"fig5_S{s}_500Hz", f"Fig. 5, S = {s / 100:g}, bank at 500 Hz",
                 f"s001_observer_S{s}.toml", ("observer.rate_hz=500.0",))
            for s in (100, 104, 108)
        ]
    out += [
        Case("fig6", "Fig. 6, all six observers", "s001_observer_all.toml"),
        Case("fig7", "Fig. 7, rotor 3 step + rotor 6 ramp", "s001_observer_fig7.toml"),
        Case("fig9", "Fig. 9, rotor 6 gain fault alone", "s001_flight.toml",
             ("sim.duration_s=3.8",) if quick else (), drop_faults=(1,)),
        Case("fig10", "Fig. 10, rotor 5 failure alone", "s001_flight.toml", drop_faults=(0,)),
        Case("flight", "s001_flight (both faults)", "s001_flight.toml"),
    ]
    if not quick:
        out.append(Case("flight_paper", "s001_flight, yaw free as printed (no yaw damping)",
                        "s001_flight.toml", ("controller.gains.yaw_rate_damping=0.0",)))
    return out


#: ``--ablations``: the design choices docs/seed001.md justifies, each flown both ways.
ABLATIONS = (
    Case("abl_qacc_1e-4", "no fault, 5 s, wind; q_acc = 1e-4 (the first default)",
         "s001_flight.toml",
         ("faults=[]", "sim.duration_s=5.0", "observer.gains.q_acc=[1e-4, 1e-4, 1e-4]")),
    Case("abl_qacc_1e-3", "no fault, 5 s, wind; q_acc = 1e-3 (default)", "s001_flight.toml",
         ("faults=[]", "sim.duration_s=5.0")),
    Case("abl_nogate", "s001_flight without the observability gate (min_excitation = 0)",
         "s001_flight.toml", ("observer.gains.min_excitation=0.0",)),
    Case("abl_sev03", "s001_flight with β6 = 0.3", "s001_flight.toml",
         ("faults.0.profile.value=0.3",)),
    Case("abl_sev05", "s001_flight with β6 = 0.5", "s001_flight.toml",
         ("faults.0.profile.value=0.5",)),
    Case("abl_noise_free", "no fault, 3 s, no wind, noise-free sensors (R at its floors)",
         "s001_flight.toml", ("faults=[]", "sim.duration_s=3.0", "sensors={}", "wind={}")),
)


def feasibility_rows(params: Any, betas: Sequence[float] = (0.0, 0.3, 0.4, 0.5, 0.6)
                     ) -> list[dict[str, Any]]:
    """Largest total thrust F_z the hex can hold with zero roll and pitch torque, rotor 5
    failed and rotor 6 at 1 − β6, every command within its limits (a linear programme on
    ``B4``): hover is feasible only while it exceeds the weight (yaw ignored, as after the
    failure)."""
    from scipy.optimize import linprog

    B4 = np.asarray(params.B4, dtype=float)
    lo, hi = np.asarray(params.ctrl_min), np.asarray(params.ctrl_max)
    rows = []
    for beta in betas:
        g = np.ones(B4.shape[1])
        g[4], g[5] = 0.0, 1.0 - beta
        r = linprog(-(B4[0] * g), A_eq=B4[1:3] * g, b_eq=np.zeros(2),
                    bounds=list(zip(lo, hi, strict=True)))
        rows.append({"beta6": beta, "max_Fz_N": float(-r.fun), "weight_N":
                     float(params.mass * params.gravity)})
    return rows


def ablation_row(r: dict[str, Any]) -> dict[str, Any]:
    tr, m = r["trace"], r["metrics"]
    names = [str(n) for n in tr["obs_telemetry_names"]]
    nu = tr["est_gain"].shape[1]
    nis = tr["obs_telemetry"][:, [names.index(f"nis_mean_{k + 1}") for k in range(nu)]]
    late = tr["t"] > 0.1
    healthy = not r["fault_specs"]  # with faults the statistic peaks in every transient
    return {
        "label": r["case"].label,
        "window_stat_peak": float(nis[late].max()) if healthy else math.nan,
        "window_stat_median": float(np.median(nis[late])) if healthy else math.nan,
        "delta2": float(r["observer"]["delta"]) ** 2,
        "false_alarm_count": m["false_alarm_count"],
        "false_alarm_actuators": m["false_alarm_actuators"],
        "crashed": m["crashed"],
        "max_tilt_deg": m["max_tilt_deg"],
        "bank_events": r["bank_events"],
        "ctrl_events": r["ctrl_events"],
        "R": [m.get("observer_r_omega"), m.get("observer_r_acc")],
    }


def write_ablations(rows: list[dict[str, Any]], feas: list[dict[str, Any]], path: Path) -> None:
    L = ["# Seed 001: design choices flown both ways (`reproduce_s001.py --ablations`)", "",
         "Window statistic: the window mean of νᵀS⁻¹ν (≈ 6 for a consistent filter; the window "
         "test passes below δ²), largest over the six filters after 0.1 s.", "",
         "| case | window statistic peak / median | δ² | false alarms | crashed | max tilt (°) "
         "| bank events | controller events |", "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        ev = "; ".join(f"{t:.3f} s {s}" for t, s in r["bank_events"]) or "none"
        cev = "; ".join(f"{t:.3f} s {s}" for t, s in r["ctrl_events"]) or "none"
        fa = f"{r['false_alarm_count']}" + (
            f" ({', '.join(r['false_alarm_actuators'])})" if r["false_alarm_actuators"] else "")
        L.append(f"| {r['label']} | {cell(r['window_stat_peak'], 2)} / "
                 f"{cell(r['window_stat_median'], 2)} "
                 f"| {r['delta2']:.2f} | {fa} | {cell(r['crashed'])} | {r['max_tilt_deg']:.1f} "
                 f"| {ev} | {cev} |")
    L += ["", "Hover feasibility after the rotor 5 failure with rotor 6 at 1 − β6 (largest F_z "
          "with zero roll/pitch torque, commands in [0, 25] N; linear programme on B4):", "",
          "| β6 | max F_z (N) | weight (N) | margin |", "|---|---|---|---|"]
    for f in feas:
        L.append(f"| {f['beta6']:g} | {f['max_Fz_N']:.1f} | {f['weight_N']:.1f} "
                 f"| {100 * (f['max_Fz_N'] / f['weight_N'] - 1):+.1f} % |")
    path.write_text("\n".join(L) + "\n")


# ------------------------------------------------------------------------------- flights


def load_case(c: Case):
    """The case's scenario: the file, minus the dropped faults, plus ``--set``-style overrides."""
    path = SCEN / c.path
    data = tomllib.loads(path.read_text())
    if c.drop_faults:
        data["faults"] = [f for k, f in enumerate(data.get("faults", []))
                          if k not in c.drop_faults]
    for text in c.overrides:
        key, value = parse_override(text)
        set_dotted(data, key, value)
    return scenario_from_dict(data, source=str(path))


def fly_case(c: Case, runs_dir: str | None = None) -> dict[str, Any]:
    """Fly one case (in a worker process); returns its trace, metrics and events."""
    sc = load_case(c)
    sim = Simulation(sc)
    res = sim.run()
    if res.diverged:
        raise RuntimeError(f"{c.key} diverged: {res.divergence}")
    if runs_dir is not None:
        from uav_mj.outputs import write_run

        write_run(res, Path(runs_dir) / c.key)
    m = compute_metrics(res)
    return {
        "case": c,
        "trace": res.trace,
        "metrics": m,
        "bank_events": [(float(t), s) for t, s in res.events],
        "ctrl_events": [(float(t), s) for t, s in getattr(sim.controller, "events", [])],
        "observer": dict(sc.observer.gains),
        "observer_rate_hz": sc.observer.rate_hz,
        "fault_specs": [(f.actuator, f.type, f.t0) for f in sc.faults],
        "ctrl_max": np.asarray(res.params.ctrl_max, dtype=float).tolist(),
        "wall_s": res.wall_s,
        "duration_s": sc.sim.duration_s,
    }


# ------------------------------------------------------------------------------- observer figures


def _raw_gain(tr: dict[str, np.ndarray]) -> np.ndarray:
    """(N, nu) raw filter gain states ĝ_i (``obs_telemetry`` ``ghat_k``)."""
    names = [str(n) for n in tr["obs_telemetry_names"]]
    nu = tr["est_gain"].shape[1]
    return tr["obs_telemetry"][:, [names.index(f"ghat_{k + 1}") for k in range(nu)]]


def estimate_noise(t: np.ndarray, g: np.ndarray, tail: float = NOISE_TAIL) -> float:
    """RMS of ĝ about a straight-line fit over the last ``tail`` seconds (the estimate's noise
    after convergence; the line removes what is left of a slow convergence, as with S = 1)."""
    m = t >= t[-1] - tail
    tt, gg = t[m], g[m]
    A = np.vstack([tt, np.ones_like(tt)]).T
    coef, *_ = np.linalg.lstsq(A, gg, rcond=None)
    return float(np.sqrt(np.mean((gg - A @ coef) ** 2)))


def convergence_row(r: dict[str, Any]) -> dict[str, Any]:
    """Per filter: time after the start to stay within ±BAND of the true gain; noise after."""
    tr = r["trace"]
    t = tr["t"]
    g = _raw_gain(tr)
    truth = tr["fault_gain"]
    t0 = float(r["observer"]["t_start"])
    conv = [convergence_time(t, g[:, i] - truth[:, i], BAND, t_from=t0)
            for i in range(g.shape[1])]
    noise = [estimate_noise(t, g[:, i]) for i in range(g.shape[1])]
    return {
        "S": float(r["observer"]["S"]),
        "rate_hz": float(r["observer_rate_hz"]),
        "t_start": t0,
        "conv_after_start_s": conv,
        "conv_mean_after_start_s": float(np.mean(conv)),
        "conv_abs_mean_s": float(np.mean(conv)) + t0,
        "noise_rms": noise,
        "noise_rms_mean": float(np.mean(noise)),
        "final_mean": float(np.mean(g[-1])),
    }


def fig7_row(r: dict[str, Any]) -> dict[str, Any]:
    """Both faults: detection, isolation, estimate error; the four healthy observers' largest
    excursions (raw filter state and trusted estimate) after the start."""
    tr, m = r["trace"], r["metrics"]
    t = tr["t"]
    g = _raw_gain(tr)
    faulty = {m_["actuator"] for m_ in m["faults"]}
    names = [str(n) for n in tr["actuator_names"]]
    healthy = [j for j, n in enumerate(names) if n not in faulty]
    after = t >= float(r["observer"]["t_start"]) + 0.01
    return {
        "faults": [{k: f[k] for k in ("actuator", "profile", "onset_s", "value",
                                      "detection_time_s", "isolation_correct",
                                      "diagnosed_class", "beta_hat", "beta_true",
                                      "beta_error")} for f in m["faults"]],
        "false_alarm_count": m["false_alarm_count"],
        "healthy_raw_max_dev": float(np.abs(g[after][:, healthy] - 1.0).max()),
        "healthy_trusted_max_dev": float(np.abs(tr["est_gain"][after][:, healthy] - 1.0).max()),
        "events": r["bank_events"],
    }


# ------------------------------------------------------------------------------- flight figures


def _first_event(events: list[tuple[float, str]], t0: float, text: str) -> float:
    for t, s in events:
        if t >= t0 - 1e-9 and text in s:
            return t
    return math.nan


def flight_rows(r: dict[str, Any]) -> list[dict[str, Any]]:
    """Per fault of a flight: detection and reconfiguration times and the attitude response.

    Window: from the fault's onset t0 to the next fault's onset (or the end). Pre-fault attitude:
    the mean over the 0.5 s before t0.

    * ``excursion_deg``: [min, max] of roll, pitch, yaw (absolute, degrees) in the window, the
      form of the paper's "[−6°, 6°, 38°]";
    * ``peak_dev_deg``: largest |angle − pre-fault angle| of roll, pitch, yaw in the window
      (yaw left out of the recovery once it is given up);
    * ``roll_jump_deg``: largest |roll − pre-fault roll| within 0.5 s of t0 (the paper's "12°");
    * ``recovery_s``: time after t0 from which the roll and pitch tracking errors |φ − φd|,
      |θ − θd| stay below ``ATT_BAND`` until the window ends (NaN: not within the window);
    * ``reconfig_s``: time after t0 of the controller's reconfiguration event (removal / yaw drop)
      or, for a gain fault, of the bank's class change (the controller re-allocates with the
      estimates from then on);
    * ``yaw_drift_deg``, ``yaw_rate_mean``: yaw change over the window and the mean yaw rate in
      its second half (yaw given up after a failure).
    """
    tr, m = r["trace"], r["metrics"]
    t = tr["t"]
    e = np.degrees(np.unwrap(tr["euler_rpy"], axis=0))
    d = np.degrees(tr["desired_rpy"])
    err = np.abs(e[:, :2] - d[:, :2]).max(axis=1)
    onsets = [f[2] for f in r["fault_specs"]]
    rows = []
    for f in m["faults"]:
        t0 = float(f["onset_s"])
        later = [o for o in onsets if o > t0 + 1e-9]
        t1 = min(later) if later else float(t[-1]) + 1e-9
        w = (t >= t0) & (t < t1)
        pre = (t >= t0 - 0.5) & (t < t0)
        e_pre = e[pre].mean(axis=0)
        dev = np.abs(e[w] - e_pre).max(axis=0)
        jump = (t >= t0) & (t < t0 + 0.5)
        tw, ew = t[w], err[w]
        rec = convergence_time(tw, ew, ATT_BAND, t_from=t0)
        if f["type"] == "failure":
            rc = _first_event(r["ctrl_events"], t0, "removed") - t0
        else:
            rc = _first_event(r["ctrl_events"], t0, "switched off") - t0
            if not math.isfinite(rc):
                rc = _first_event(r["bank_events"], t0, f"{f['actuator']}: gain fault") - t0
        second = (t >= 0.5 * (t0 + t1)) & (t < t1)
        det = f.get("detection_time_s")
        k_det = int(np.searchsorted(t, t0 + det)) if det is not None and math.isfinite(det) else -1
        at_det = (e[min(k_det, len(t) - 1)] - e_pre).tolist() if k_det >= 0 else [math.nan] * 3
        # rotors commanded at their upper limit for more than 20 % of the window's second half
        top = tr["thrust_cmd"][second] >= np.asarray(r["ctrl_max"]) - 1e-6
        names = [str(n) for n in tr["actuator_names"]]
        saturated = [names[j] for j in np.flatnonzero(top.mean(axis=0) > 0.2)] if second.any() \
            else []
        rows.append({
            "actuator": f["actuator"],
            "type": f["type"],
            "value": f.get("value", 1.0),
            "onset_s": t0,
            "window_s": [t0, float(min(t1, t[-1]))],
            "detection_time_s": f.get("detection_time_s"),
            "diagnosed_class": f.get("diagnosed_class"),
            "isolation_correct": f.get("isolation_correct"),
            "beta_hat": f.get("beta_hat"),
            "beta_error": f.get("beta_error"),
            "reconfig_s": rc,
            "pre_deg": e_pre.tolist(),
            "excursion_deg": [[float(e[w, i].min()), float(e[w, i].max())] for i in range(3)],
            "peak_dev_deg": dev.tolist(),
            "roll_jump_deg": float(np.abs(e[jump, 0] - e_pre[0]).max()),
            "dev_at_detection_deg": at_det,
            "saturated_rotors": saturated,
            "recovery_s": rec,
            "recovery_by_band_s": {f"{b:g}": convergence_time(tw, ew, b, t_from=t0)
                                   for b in sorted((*OTHER_BANDS, ATT_BAND))},
            "track_err_max_deg": float(ew.max()),
            "yaw_drift_deg": float(e[w, 2][-1] - e[w, 2][0]),
            "yaw_rate_mean": float(tr["omega_b"][second, 2].mean()) if second.any() else math.nan,
        })
    return rows


def flight_summary(r: dict[str, Any]) -> dict[str, Any]:
    m = r["metrics"]
    return {
        "crashed": m["crashed"],
        "max_tilt_deg": m["max_tilt_deg"],
        "false_alarm_count": m["false_alarm_count"],
        "final_pos_err_m": m["final_pos_err_m"],
        "min_z_m": float(r["trace"]["pos_w"][:, 2].min()),
        "bank_events": r["bank_events"],
        "ctrl_events": r["ctrl_events"],
    }


# ------------------------------------------------------------------------------- figures


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def figures(res: dict[str, dict[str, Any]], out: Path) -> list[Path]:
    plt = _plt()
    paths: list[Path] = []

    def save(fig, name):
        fig.tight_layout()
        p = out / name
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)

    # Fig. 5: observer 1 with the three S
    fig, ax = plt.subplots(figsize=(7, 4))
    colors = {100: "tab:blue", 104: "tab:orange", 108: "tab:green"}
    for s, col in colors.items():
        r = res[f"fig5_S{s}"]
        tr = r["trace"]
        g = _raw_gain(tr)[:, 0]
        row = convergence_row(r)
        ax.plot(tr["t"], g, color=col, lw=1.2,
                label=f"S = {s / 100:g}: within ±5 % from "
                      f"{row['conv_after_start_s'][0] + row['t_start']:.3f} s")
        _, val = PAPER_FIG5[s / 100]
        ax.axvline(val, color=col, ls=":", lw=1)
    ax.axhspan(1 - BAND, 1 + BAND, color="0.85", zorder=0)
    ax.axvline(PAPER_FIG5_START, color="k", ls="--", lw=0.8)
    ax.set_xlim(0, 0.6)
    ax.set_ylim(-0.05, 1.2)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("k̂₁ / k̄₁ (observer 1)")
    ax.set_title("Fig. 5: fading memory S (dotted: the paper's times; dashed: start 0.06 s)")
    ax.legend(loc="lower right", fontsize=8)
    save(fig, "fig5_fading_memory.png")

    # Fig. 6: all six observers
    r = res["fig6"]
    tr = r["trace"]
    g = _raw_gain(tr)
    fig, ax = plt.subplots(figsize=(7, 4))
    for i in range(g.shape[1]):
        ax.plot(tr["t"], g[:, i], lw=1.0, label=f"observer {i + 1}")
    ax.axhspan(1 - BAND, 1 + BAND, color="0.85", zorder=0)
    ax.axvline(PAPER_FIG6[0], color="k", ls="--", lw=0.8)
    ax.axvline(PAPER_FIG6[1], color="r", ls=":", lw=1, label="paper: near the set value")
    ax.set_xlim(0, 0.4)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("k̂ᵢ / k̄ᵢ")
    ax.set_title("Fig. 6: the six observers from k̂ = 0 at 0.025 s (S = 1.04)")
    ax.legend(fontsize=7, ncol=2, loc="lower right")
    save(fig, "fig6_all_observers.png")

    # Fig. 7: rotor 3 step, rotor 6 ramp
    r = res["fig7"]
    tr = r["trace"]
    t = tr["t"]
    g = _raw_gain(tr)
    fig, axs = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    for i in range(g.shape[1]):
        axs[0].plot(t, g[:, i], lw=1.0, label=f"observer {i + 1}")
    for i in (2, 5):
        axs[0].plot(t, tr["fault_gain"][:, i], "k--", lw=0.8)
    axs[0].set_ylabel("raw k̂ᵢ / k̄ᵢ")
    axs[0].set_ylim(0.5, 1.15)
    axs[0].legend(fontsize=7, ncol=3, loc="lower left")
    axs[0].set_title("Fig. 7: rotor 3 → 74 % at 0.1 s, rotor 6 → 68 % from 0.25 s (dashed: truth)")
    for i in range(g.shape[1]):
        axs[1].plot(t, tr["est_gain"][:, i], lw=1.0)
    for tt, text in r["bank_events"]:
        axs[1].axvline(tt, color="r", ls=":", lw=0.8)
        axs[1].text(tt, 0.55, " " + text.split(",")[0], fontsize=7, rotation=90, va="bottom")
    axs[1].set_ylabel("trusted estimate (1 − β̂)")
    axs[1].set_ylim(0.5, 1.15)
    axs[1].set_xlabel("t (s)")
    save(fig, "fig7_two_faults.png")

    def attitude(ax3, r, color, label, marks=True):
        tr = r["trace"]
        t = tr["t"]
        e = np.degrees(np.unwrap(tr["euler_rpy"], axis=0))
        for i, ax in enumerate(ax3):
            ax.plot(t, e[:, i], color=color, lw=1.0, label=label)
            ax.set_ylabel(f"{ATT[i]} (°)")
        if not marks:
            return
        for act, typ, t0 in r["fault_specs"]:
            for ax in ax3:
                ax.axvline(t0, color="r", ls="--", lw=0.8)
            ax3[0].text(t0, ax3[0].get_ylim()[1], f" {act} {typ}", fontsize=7, va="top",
                        color="r")
        for tt, _ in r["ctrl_events"] + r["bank_events"]:
            for ax in ax3:
                ax.axvline(tt, color="g", ls=":", lw=0.8)

    for key, name, title in (
        ("fig9", "fig9_gain_fault.png",
         "Fig. 9: rotor 6 gain fault (β = 0.4) at 2 s; red: fault, green: diagnosis; "
         "grey: the paper's [−6°, 6°, 38°]"),
        ("fig10", "fig10_failure.png",
         "Fig. 10: rotor 5 failure at 3.8 s; red: fault, green: diagnosis/reconfiguration"),
    ):
        fig, ax3 = plt.subplots(3, 1, figsize=(7, 6.5), sharex=True)
        attitude(ax3, res[key], "tab:blue", "MuJoCo")
        if key == "fig9":
            for ax, v in zip(ax3, PAPER_GAIN_ATT, strict=True):
                ax.axhline(v, color="0.5", ls=":", lw=0.8)
        ax3[0].set_title(title, fontsize=9)
        ax3[-1].set_xlabel("t (s)")
        save(fig, name)

    fig, axs = plt.subplots(4, 1, figsize=(7, 8), sharex=True)
    if "flight_paper" in res:
        attitude(axs[:3], res["flight_paper"], "0.6", "yaw free as printed", marks=False)
    attitude(axs[:3], res["flight"], "tab:blue", "with yaw-rate damping (scenario)")
    tr = res["flight"]["trace"]
    for i, c in ((4, "tab:purple"), (5, "tab:brown")):
        axs[3].plot(tr["t"], tr["est_gain"][:, i], color=c, lw=1.0, label=f"1 − β̂, rotor {i + 1}")
        axs[3].plot(tr["t"], tr["fault_gain"][:, i], color=c, ls="--", lw=0.8)
    axs[3].set_ylabel("gain")
    axs[3].legend(fontsize=7)
    axs[0].legend(fontsize=7, loc="lower left")
    axs[0].set_title("s001_flight: rotor 6 −40 % at 2 s, rotor 5 failure at 3.8 s", fontsize=9)
    axs[-1].set_xlabel("t (s)")
    save(fig, "fig_flight.png")
    return paths


# ------------------------------------------------------------------------------- table


def write_table(summary: dict[str, Any], path: Path, note: str) -> None:
    L = [f"# Seed 001 reproduced in MuJoCo ({note})", ""]
    L += ["## Fig. 5: fading-memory factor S", "",
          f"Estimate of each observer from k̂ = 0 (start {PAPER_FIG5_START} s) to the true gain "
          f"1; convergence = the time after which |ĝ − 1| ≤ {BAND:g} for good (mean over the "
          f"six observers; the paper plots one). Noise = RMS about a line over the last "
          f"{NOISE_TAIL:g} s.", "",
          "| S | bank rate | converged at t (s) | after the start (s) | paper (t on its axis) "
          "| noise RMS |", "|---|---|---|---|---|---|"]
    for row in summary["fig5"]:
        sym, val = PAPER_FIG5[row["S"]]
        L.append(f"| {row['S']:g} | {row['rate_hz']:g} Hz | {row['conv_abs_mean_s']:.3f} "
                 f"| {row['conv_mean_after_start_s']:.3f} | {sym} {val:g} s "
                 f"| {row['noise_rms_mean']:.2e} |")
    f6 = summary["fig6"]
    L += ["", "## Fig. 6: all six observers at once (S = 1.04)", "",
          f"Start {f6['t_start']:g} s; within ±5 % of the true gain at t = "
          + ", ".join(f"{c + f6['t_start']:.3f}" for c in f6["conv_after_start_s"])
          + f" s (observers 1–6; mean {f6['conv_abs_mean_s']:.3f} s, "
          f"{f6['conv_mean_after_start_s']:.3f} s after the start). Paper: start "
          f"{PAPER_FIG6[0]} s, near the set values at ≈ {PAPER_FIG6[1]} s (0.08 s after).",
          f"Noise RMS afterwards {f6['noise_rms_mean']:.2e}."]
    f7 = summary["fig7"]
    L += ["", "## Fig. 7: rotor 3 abrupt to 74 % at 0.1 s, rotor 6 gradual to 68 % from 0.25 s",
          "", "| fault | detection after onset (s) | isolation | class | β̂ (last third) "
          "| β true | abs. error |", "|---|---|---|---|---|---|---|"]
    for f in f7["faults"]:
        L.append(f"| {f['actuator']} {f['profile']} {f['value']:g} at {f['onset_s']:g} s "
                 f"| {cell(f['detection_time_s'])} | {cell(f['isolation_correct'])} "
                 f"| {f['diagnosed_class']} | {cell(f['beta_hat'])} | {cell(f['beta_true'])} "
                 f"| {cell(f['beta_error'], 4)} |")
    L += ["", f"The four healthy observers: false alarms {f7['false_alarm_count']}; largest "
          f"|ĝ − 1| of their raw filter states {f7['healthy_raw_max_dev']:.3f}, of their "
          f"trusted estimates {f7['healthy_trusted_max_dev']:.3f}. Bank events: "
          + "; ".join(f"{t:.3f} s {s}" for t, s in f7["events"]) + "."]
    L += ["", "## Figs. 9–10: flights (tilted hex, 2 m hover, 3.2–4.0 m/s wind, initial yaw 30°)",
          "", f"Recovery: the time after the fault from which |φ − φd| and |θ − θd| stay below "
          f"{ATT_BAND:g}° until the next fault or the end (— : not within the window). "
          "Excursion: [min, max] of the absolute angles in the window (°).", "",
          "| flight | fault | detection (s) | reconfig. (s) | roll [min, max] | pitch "
          "[min, max] | yaw [min, max] | dev. at detection r/p/y | peak dev. r/p/y | roll jump "
          "| recovery (s) | β̂ error | saturated (2nd half) |",
          "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for key, label in summary["flight_labels"].items():
        for f in summary["flights"][key]:
            ex = f["excursion_deg"]
            L.append(
                f"| {label} | {f['actuator']} {f['type']}"
                + (f" {f['value']:g}" if f["type"] == "loss" else "")
                + f" at {f['onset_s']:g} s | {cell(f['detection_time_s'])} "
                f"| {cell(f['reconfig_s'])} "
                f"| [{ex[0][0]:.1f}, {ex[0][1]:.1f}] | [{ex[1][0]:.1f}, {ex[1][1]:.1f}] "
                f"| [{ex[2][0]:.1f}, {ex[2][1]:.1f}] | "
                + "/".join(f"{v:+.1f}" for v in f["dev_at_detection_deg"]) + " | "
                + "/".join(f"{v:.1f}" for v in f["peak_dev_deg"])
                + f" | {f['roll_jump_deg']:.1f} | {cell(f['recovery_s'], 2)} "
                f"| {cell(f['beta_error'], 4)} | {', '.join(f['saturated_rotors']) or '—'} |")
    L += ["", "Paper: rotor 6 gain fault at 2 s → attitude ≈ [−6°, 6°, 38°] from [0, 0, 30°], "
          "stable again at ≈ 2.5 s (0.5 s); rotor 5 failure at 3.8 s → a 12° roll jump, roll "
          "recovered within ≈ 0.5 s, yaw given up, pitch degraded.", "",
          "| flight | crashed | max tilt (°) | false alarms | final position error (m) "
          "| yaw drift after the failure (°) | mean yaw rate, 2nd half (rad/s) |",
          "|---|---|---|---|---|---|---|"]
    for key, label in summary["flight_labels"].items():
        s = summary["flight_summary"][key]
        fail = [f for f in summary["flights"][key] if f["type"] == "failure"]
        drift = cell(fail[0]["yaw_drift_deg"], 0) if fail else "—"
        rate = cell(fail[0]["yaw_rate_mean"], 2) if fail else "—"
        L.append(f"| {label} | {cell(s['crashed'])} | {s['max_tilt_deg']:.1f} "
                 f"| {s['false_alarm_count']} | {s['final_pos_err_m']:.3f} | {drift} | {rate} |")
    path.write_text("\n".join(L) + "\n")


def summarise(res: dict[str, dict[str, Any]]) -> dict[str, Any]:
    fig5 = [convergence_row(res[k]) for k in res if k.startswith("fig5_")]
    flight_labels = {k: res[k]["case"].label for k in ("fig9", "fig10", "flight", "flight_paper")
                     if k in res}
    return {
        "fig5": fig5,
        "fig6": convergence_row(res["fig6"]),
        "fig7": fig7_row(res["fig7"]),
        "flight_labels": flight_labels,
        "flights": {k: flight_rows(res[k]) for k in flight_labels},
        "flight_summary": {k: flight_summary(res[k]) for k in flight_labels},
        "wall_s": {k: res[k]["wall_s"] for k in res},
    }


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="runs/s001", help="output folder (default runs/s001)")
    ap.add_argument("--quick", action="store_true",
                    help="the paper's cases only (no 500 Hz bank, no as-printed flight), "
                         "Fig. 9 flight cut at 3.8 s")
    ap.add_argument("--no-runs", action="store_true",
                    help="do not write the per-flight run folders under OUT/runs")
    ap.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1),
                    help="worker processes (default: 2 or the CPU count)")
    ap.add_argument("--ablations", action="store_true",
                    help="also fly the design-choice comparisons (ablations.md)")
    a = ap.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    runs = None if a.no_runs else str(out / "runs")
    todo = cases(a.quick) + (list(ABLATIONS) if a.ablations else [])
    t_wall = time.perf_counter()
    print(f"reproduce_s001: flying {len(todo)} cases → {out}")
    if a.jobs > 1:
        with ProcessPoolExecutor(a.jobs) as ex:
            done = list(ex.map(fly_case, todo, [runs] * len(todo)))
    else:
        done = [fly_case(c, runs) for c in todo]
    res = {r["case"].key: r for r in done}
    for r in done:
        print(f"  {r['case'].label}: {r['duration_s']:g} s flown in {r['wall_s']:.1f} s")
    summary = summarise(res)
    if a.ablations:
        abl = [ablation_row(res[c.key]) for c in ABLATIONS]
        feas = feasibility_rows(Simulation(load_case(todo[-1])).params)
        write_ablations(abl, feas, out / "ablations.md")
        summary["ablations"] = abl
        summary["feasibility"] = feas
        print(f"  wrote {out / 'ablations.md'}")
    note = "noise seed 0 (observer cases), 1 (flights); " + (
        "--quick" if a.quick else "full run")
    write_table(summary, out / "table.md", note)
    write_json(out / "table.json", summary)
    for p in figures(res, out):
        print(f"  wrote {p}")
    print(f"  wrote {out / 'table.md'} ({time.perf_counter() - t_wall:.1f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
