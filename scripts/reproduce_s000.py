"""Reproduce seed 000 §4 (Zhang, Wu, Zheng, CTA 2023): RGFTSMC-Θ and its comparison set on the
paper's fault scenario, in MuJoCo, on the wrench benchmark and on the Pixhawk quad.

``python scripts/reproduce_s000.py [--out DIR] [--quick] [--airframe A ...] [--only KEY ...]
[--modes oracle,bounds,none,estimated] [--noisy] [--jobs N] [--no-runs]``

Scenarios: ``scenarios/s000_fault.toml`` (``wrench_quad``), ``scenarios/s000_quad.toml``
(``pixhawk_quad``) and, with ``--noisy``, ``scenarios/s000_fault_noisy.toml`` (the wrench
benchmark with the project's usual sensor noise). On each it flies:

* the comparison set of seed 000 §4: RGFTSMC-Θ (the scenario as written: Table 2, oracle),
  RGFTSMC-sat (sat(s/Δ), Δ = 0.2, in the attitude loop as the paper compares it), RBF-SMC,
  NFTSMC, TSMC (= ``ftsmc``, seed 002's controller, seed 000's ref. [16]) and the PID baseline,
  plus RGFTSMC-sgn (eq. 11 as printed: the chattering reference). The comparison controllers
  read no fault knowledge (``knowledge = "none"``; on a rotor airframe that also means a
  fault-unaware allocator);
* RGFTSMC-Θ in the other knowledge modes of ``--modes``: ``bounds`` (only F, D of
  Assumption 2; ρ taken as 0), ``none``, and ``estimated`` (ρ̂ from the observer bank), which
  runs only where the scenario file sets ``[observer] enabled = true`` and otherwise leaves a
  "not run" row saying why;
* two fault-free flights of RGFTSMC-Θ for the finite-time check (Lemma 1, eq. 14), with the
  desired-attitude derivatives of eq. 12 (``attitude_derivative = "filtered"``) and without
  (``"zero"``, the scenarios' choice): :func:`finite_time_rows`.

Writes into DIR:

* ``<scenario>/fig3_position.png``, ``fig4_trajectory_3d.png``, ``fig5_attitude.png``,
  ``fig6_attitude_error.png``, ``fig7_position_error.png``: the paper's Figs. 3–7;
  ``fig_chattering.png`` (Θ / sat / sgn torque commands), ``fig_modes.png`` (knowledge modes);
* ``<scenario>/table.md`` (per airframe) and ``table.md`` (all), with the same numbers
  unrounded in ``table.json``;
* ``runs/<scenario>/<key>/`` (unless ``--no-runs``): each flight's run folder (README "Output
  contract"), from which every table number can be recomputed (:func:`run_row`).

``--quick`` (smoke runs, the test's): 6 s flights with every fault and disturbance moved to
t = 4 s. Every number ``docs/seed000.md`` quotes comes from
``python scripts/reproduce_s000.py --out docs/figures/seed000 --no-runs --noisy``.
"""

from __future__ import annotations

import argparse
import math
import os
import shutil
import sys
import tempfile
import time
import tomllib
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np

from controllers.rgftsmc import reaching_time
from controllers.smc import exponential_reaching_time, gftsm_settling_time
from uav_mj.analysis import convergence_time, rmse, total_variation_rate
from uav_mj.outputs import write_json, write_run
from uav_mj.scenario import Scenario, load_scenario
from uav_mj.simulation import FlightResult, Simulation
from uav_mj.trace import load_trace

REPO = Path(__file__).resolve().parent.parent
SCENARIOS = {
    "s000_fault": ("wrench_quad", REPO / "scenarios" / "s000_fault.toml"),
    "s000_quad": ("pixhawk_quad", REPO / "scenarios" / "s000_quad.toml"),
    "s000_fault_noisy": ("wrench_quad", REPO / "scenarios" / "s000_fault_noisy.toml"),
}
AIRFRAMES = ("wrench_quad", "pixhawk_quad")

#: Seed 000 §4: all faults and disturbances start at t = 12 s.
T_FAULT = 12.0
#: ``--quick``: flight length and fault time (s).
QUICK_DURATION, QUICK_FAULT = 6.0, 4.0
#: Convergence bands of the tables (m): the paper gives none.
BANDS = (0.05, 0.01)
#: RMSE "before the fault" is over this window before the onset (the steady tracking; the
#: initial 5.5 m transient is what the convergence time measures).
BEFORE_S = 4.0
#: Chattering "after recovery" is measured from this long after the onset.
SETTLE_S = 2.0
#: Recovery band: back below max(5 mm, 2 × the run's own peak error in the pre-fault window).
REC_MIN = 0.005
#: Fault-free flight length of the finite-time check (s), and its tolerances ε per channel
#: (x, y, z in m; roll, pitch, yaw in rad).
FT_DURATION = 8.0
FT_EPS = (1e-3,) * 6
CHANNELS = ("x", "y", "z", "roll", "pitch", "yaw")
NO_FAULTS = ("faults=[]", "disturbances=[]")


@dataclass(frozen=True)
class Case:
    key: str
    label: str
    overrides: tuple[str, ...] = ()
    #: "comparison" (Figs. 3–7), "mode" (knowledge modes), "finite_time" (fault-free)
    group: str = "comparison"


def _other(name: str) -> tuple[str, ...]:
    """Another controller with its default gains and no fault knowledge."""
    return (f'controller.name="{name}"', "controller.gains={}", 'controller.knowledge="none"')


COMPARISON = (
    Case("rgftsmc_theta", "RGFTSMC-Θ"),
    Case("rgftsmc_sat", "RGFTSMC-sat",
         ('controller.gains.switching="sat"', 'controller.gains.switching_pos="theta"')),
    Case("rgftsmc_sgn", "RGFTSMC-sgn", ('controller.gains.switching="sgn"',)),
    Case("rbf_smc", "RBF-SMC", _other("rbf_smc")),
    Case("nftsmc", "NFTSMC", _other("nftsmc")),
    Case("tsmc", "TSMC (ftsmc)", _other("ftsmc")),
    Case("pid", "PID", _other("pid")),
)
MODES = ("oracle", "bounds", "none", "estimated")
FINITE_TIME = (
    Case("ft_filtered", "RGFTSMC-Θ, fault-free, θ̇d θ̈d filtered",
         (*NO_FAULTS, 'controller.gains.attitude_derivative="filtered"'), "finite_time"),
    Case("ft_zero", "RGFTSMC-Θ, fault-free, θ̇d = θ̈d = 0",
         (*NO_FAULTS, 'controller.gains.attitude_derivative="zero"'), "finite_time"),
)
#: The paper's Figs. 3–6 compare these; Fig. 7 compares RGFTSMC-Θ with TSMC.
FIG_KEYS = ("rgftsmc_theta", "rgftsmc_sat", "rbf_smc", "nftsmc")
COLORS = {"rgftsmc_theta": "C0", "rgftsmc_sat": "C1", "rgftsmc_sgn": "C7", "rbf_smc": "C2",
          "nftsmc": "C4", "tsmc": "C3", "pid": "C5", "rgftsmc_theta_bounds": "C8",
          "rgftsmc_theta_none": "C9"}


def mode_case(mode: str) -> Case:
    """RGFTSMC-Θ (the scenario's gains) with fault knowledge ``mode``."""
    return Case(f"rgftsmc_theta_{mode}", f"RGFTSMC-Θ, {mode}",
                (f'controller.knowledge="{mode}"',), "mode")


def cases_for(path: Path, modes: Sequence[str], only: Sequence[str] | None
              ) -> tuple[list[Case], list[tuple[Case, str]]]:
    """The flights of one scenario, and the (case, reason) of those that cannot run."""
    raw = tomllib.loads(path.read_text())
    cases = list(COMPARISON)
    skipped = []
    for mode in modes:
        if mode == raw.get("controller", {}).get("knowledge", "none"):
            continue  # that is RGFTSMC-Θ itself
        c = mode_case(mode)
        if mode == "estimated" and raw.get("sim", {}).get("airframe") == "wrench_quad":
            skipped.append((c, "the observer bank estimates rotor lift factors: it needs a rotor "
                               "airframe, and wrench_quad has channel actuators"))
            continue
        if mode == "estimated" and not raw.get("observer", {}).get("enabled", False):
            skipped.append((c, f"{path.name} has no `[observer] enabled = true` (the observer "
                               "bank, seed 001 issue); the row fills in once it has"))
            continue
        cases.append(c)
    if not raw.get("sensors"):  # Lemma 1 is checked noise-free (the noise floor exceeds ε)
        cases += list(FINITE_TIME)
    if only:
        cases = [c for c in cases if c.key in only]
        skipped = [(c, r) for c, r in skipped if c.key in only]
    return cases, skipped


def timing_overrides(path: Path, duration: float | None, fault_time: float | None
                     ) -> tuple[str, ...]:
    """``--set``-style overrides moving every fault and disturbance to ``fault_time``."""
    if fault_time is None:
        return ()
    raw = tomllib.loads(path.read_text())
    out = [f"faults.{i}.profile.t0={fault_time}" for i in range(len(raw.get("faults", [])))]
    out += [f"disturbances.{i}.profile.t0={fault_time}"
            for i in range(len(raw.get("disturbances", [])))]
    return tuple(out)


def scenario_for(path: Path, case: Case, duration: float | None, fault_time: float | None
                 ) -> Scenario:
    ov = list(case.overrides)
    if case.group == "finite_time":
        dur = min(duration, FT_DURATION) if duration is not None else FT_DURATION
    else:
        ov = list(timing_overrides(path, duration, fault_time)) + ov
        dur = duration
    return load_scenario(path, ov, duration=dur)


# ------------------------------------------------------------------------------- figures of merit


def fault_time(sc: Scenario) -> float:
    """Onset of the first fault or disturbance (inf without any)."""
    t0 = [f.t0 for f in sc.faults] + [d.profile.t0 for d in sc.disturbances]
    return min(t0) if t0 else math.inf


def run_row(tr: dict[str, np.ndarray], sc: Scenario, diverged: bool = False,
            divergence: str | None = None) -> dict[str, Any]:
    """The table row of one flight, from its trace (truth, never what the controller saw).

    ``e = pos_w − ref_pos_w``, |e| its norm. ``conv_5cm``, ``conv_1cm``: first time after which
    |e| stays below 5 cm / 1 cm until the fault (:func:`uav_mj.analysis.convergence_time` on
    t < t_f; NaN: never). ``rmse_before``: over the ``BEFORE_S`` seconds before the onset;
    ``rmse_after``, ``peak_after``: from the onset to the end. ``recovery``: time from the
    onset until |e| stays below ``rec_band`` = max(5 mm, 2 × the peak |e| of the pre-fault
    window) (0: never left it; NaN: never back). Chattering: total variation per second
    (``total_variation_rate``) of the commanded thrust (N/s) and of the three commanded torques
    summed (N·m/s), over the whole flight and from ``SETTLE_S`` after the onset
    (``tv_tau_late``). Peak commanded |Fz| and max over axes of |τ| (``wrench_cmd``: what the
    controller asked for; on the wrench airframe the actuators clip it at 100 N / ±100 N·m).
    ``att_err_after``: peak |attitude − desired| after the onset (rad, roll, pitch, yaw).
    """
    t = tr["t"]
    tf = fault_time(sc)
    e = tr["pos_w"] - tr["ref_pos_w"]
    en = np.linalg.norm(e, axis=1)
    w = tr["wrench_cmd"]
    pre = t < tf
    win = pre & (t >= tf - BEFORE_S)
    post = t >= tf
    late = t >= tf + SETTLE_S
    att = tr["euler_rpy"] - tr["desired_rpy"]
    att[:, 2] = (att[:, 2] + math.pi) % (2 * math.pi) - math.pi
    peak_before = float(en[win].max()) if win.any() else math.nan
    rec_band = max(REC_MIN, 2 * peak_before) if win.any() else REC_MIN
    row: dict[str, Any] = {
        "controller": sc.controller.name,
        "knowledge": sc.controller.knowledge,
        "switching": sc.controller.gains.get("switching", ""),
        "t_fault": tf,
        "duration": float(t[-1]) if len(t) else 0.0,
        "diverged": bool(diverged),
        "divergence": divergence,
        "conv_5cm": convergence_time(t[pre], en[pre], BANDS[0]) if pre.any() else math.nan,
        "conv_1cm": convergence_time(t[pre], en[pre], BANDS[1]) if pre.any() else math.nan,
        "rmse_before": rmse(e[win]) if win.any() else math.nan,
        "peak_before": peak_before,
        "rmse_after": rmse(e[post]) if post.any() else math.nan,
        "peak_after": float(en[post].max()) if post.any() else math.nan,
        "rec_band": rec_band,
        "recovery": convergence_time(t, en, rec_band, t_from=tf) if post.any() else math.nan,
        "final_err": float(en[-1]) if len(en) else math.nan,
        "tv_fz": float(total_variation_rate(w[:, :1], t)[0]),
        "tv_tau": float(total_variation_rate(w[:, 1:], t).sum()),
        "tv_tau_late": float(total_variation_rate(w[late, 1:], t[late]).sum())
        if late.sum() > 1 else math.nan,
        "peak_fz": float(np.abs(w[:, 0]).max()),
        "peak_tau": float(np.abs(w[:, 1:]).max()),
        "att_err_after": np.abs(att[post]).max(axis=0).tolist() if post.any() else [],
    }
    return row


def _gain(g: dict[str, Any], name: str, j: int) -> float:
    v = g[name]
    return float(v[j]) if isinstance(v, list | tuple) else float(v)


def finite_time_rows(res: FlightResult, eps: Sequence[float] = FT_EPS) -> list[dict[str, Any]]:
    """Seed 000's finite-time claim (eq. 11 reaching + Lemma 1, eq. 14) checked per channel on
    one fault-free RGFTSMC flight.

    What "initial state" means here. Lemma 1 is a statement about the closed loop the law
    *designs*, ``ṡ = −k s − η w(s)`` then, on the surface, ``ė = −δ e − σ e^{n/m}``. In this
    cascade that loop exists only once nothing is limited: the paper has no actuator limits,
    ours clip the thrust and torques (``ctrlrange``) and the tilt (35°), and from the S000 start
    (errors of 1, 2, 5 m and π/3) every channel starts saturated. The position channels act
    through the attitude loop (their u1x, u1y become φd, θd, realised by it), the roll and
    pitch references are the position loop's output, and yaw is coupled to roll and pitch by
    the Euler kinematics, so no channel's designed loop holds while another one is limited.
    Hence x0 := the state at ``t0``, the first instant after which no actuator command sits at
    its range limit and the desired tilt is below its limit, for every channel alike.

    From x0, per channel (k, δ, σ, m, n, η from the gains; the switching term's total gain
    ``η_tot`` = η + D_j + F_j g_j, what eq. 12 puts in front of w(s) in this knowledge mode):

    * ``t_r`` = :func:`controllers.rgftsmc.reaching_time` from |s(t0)| to the band
      ``b = σ ε^{n/m}/2`` (exact for the designed reaching law; Θ reaches a band, not 0);
    * inside |s| ≤ b and for |e| ≥ ε, ``Ẇ ≤ −δ W − (σ − b/ε^{n/m}) W^{n/m} = −δW − (σ/2)W^{n/m}``
      with W = |e|, so Lemma 1 (``controllers.smc.gftsm_settling_time``) with σ/2 bounds the
      time to |e| = ε from ``W_r`` = the largest |e| during the reaching phase [t0, t0 + t_r];
    * ``t_meas`` = the first time after t0 from which |e| stays ≤ ε
      (:func:`uav_mj.analysis.convergence_time`), to compare with ``bound = t_r + t_s``.

    Also, as the paper states it (eqs. 19/43, from the flight's true initial state, no limits):
    ``t_paper`` = eq. 11's reaching time from s(0) plus eq. 14 from |e(0)|, against the measured
    ``t_meas0`` from t = 0. The errors: position ``pos_w − ref_pos_w``; attitude
    ``euler_rpy − desired_rpy`` (yaw wrapped) — truth, as the flight is noise-free.
    """
    tr, sc, P = res.trace, res.scenario, res.params
    g = sc.controller.gains
    t = tr["t"]
    names = [str(n) for n in tr["ctrl_telemetry_names"]]
    S = np.column_stack([tr["ctrl_telemetry"][:, names.index(f"s_{c}")] for c in CHANNELS])
    att = tr["euler_rpy"] - tr["desired_rpy"]
    att[:, 2] = (att[:, 2] + math.pi) % (2 * math.pi) - math.pi
    E = np.hstack([tr["pos_w"] - tr["ref_pos_w"], att])
    u = tr["thrust_cmd"]
    lo, hi = np.asarray(P.ctrl_min), np.asarray(P.ctrl_max)
    tol = 1e-9 * np.maximum(1.0, np.abs(hi - lo))
    limited = ((u <= lo + tol) | (u >= hi - tol)).any(axis=1)
    d = tr["desired_rpy"]
    tilt = np.arccos(np.clip(np.cos(d[:, 0]) * np.cos(d[:, 1]), -1.0, 1.0))
    limited |= tilt >= float(g["max_tilt"]) - 1e-6
    bad = np.flatnonzero(limited)
    i0 = int(bad[-1]) + 1 if len(bad) else 0
    if i0 >= len(t):  # limited until the end: the designed loop never exists
        return [{"channel": ch, "t0": math.nan, "s0": math.nan, "eps": eps[c], "band": math.nan,
                 "eta_tot": math.nan, "t_r": math.nan, "W_r": math.nan, "t_s": math.nan,
                 "bound": math.nan, "t_meas": math.nan, "holds": False, "residual": math.nan,
                 "t_paper": math.nan, "t_meas0": math.nan} for c, ch in enumerate(CHANNELS)]
    t0 = float(t[i0])
    kn = sc.controller.knowledge
    F, D = sc.controller.bounds_F, sc.controller.bounds_D
    I = np.diag(P.inertia)
    rows = []
    for c, ch in enumerate(CHANNELS):
        grp, j = ("pos", c) if c < 3 else ("att", c - 3)
        k, de, si, eta = (_gain(g, f"{n}_{grp}", j) for n in ("k", "delta", "sigma", "eta"))
        m, n = int(g[f"m_{grp}"]), int(g[f"n_{grp}"])
        sw = str(g["switching_pos"] or g["switching"]) if grp == "pos" else str(g["switching"])
        width = float(g["tau"]) if sw == "theta" else float(g["Delta"])
        eta_tot = eta
        if kn != "none":
            if grp == "att":
                eta_tot += D[j + 1] + F[j + 1] / float(I[j])
            elif ch == "z" and kn != "oracle":
                eta_tot += D[0] + F[0] / float(P.mass)
        a = n / m
        b = si * eps[c] ** a / 2.0
        s0 = float(S[i0, c])
        t_r = reaching_time(s0, b, k, eta_tot, sw, width)
        ph = (t >= t0) & (t <= t0 + t_r)
        W_r = float(np.abs(E[ph, c]).max()) if ph.any() else abs(float(E[i0, c]))
        t_s = gftsm_settling_time(W_r, de, si / 2.0, m, n) if W_r > eps[c] else 0.0
        t_meas = convergence_time(t, E[:, c], eps[c], t_from=t0)
        t_paper = (exponential_reaching_time(float(S[0, c]), k, eta) if eta > 0 else math.inf) \
            + gftsm_settling_time(abs(float(E[0, c])), de, si, m, n)
        rows.append({
            "channel": ch, "t0": t0, "s0": s0, "eps": eps[c], "band": b, "eta_tot": eta_tot,
            "t_r": t_r, "W_r": W_r, "t_s": t_s, "bound": t_r + t_s, "t_meas": t_meas,
            "holds": bool(t_meas <= t_r + t_s),
            "residual": float(np.abs(E[t >= t0 + 4.0, c]).max()) if (t >= t0 + 4.0).any()
            else math.nan,
            "t_paper": t_paper, "t_meas0": convergence_time(t, E[:, c], eps[c]),
        })
    return rows


# ------------------------------------------------------------------------------- flights


def _fly(job: tuple[str, str, Case, float | None, float | None, str]) -> dict[str, Any]:
    """Worker: fly one case, write its run folder, return its row (and finite-time rows)."""
    scen, path, case, duration, tfault, run_dir = job
    sc = scenario_for(Path(path), case, duration, tfault)
    t_wall = time.perf_counter()
    res = Simulation(sc).run()
    wall = time.perf_counter() - t_wall
    folder = Path(run_dir) / scen / case.key
    write_run(res, folder, extra={"case": case.key, "label": case.label})
    out: dict[str, Any] = {"scenario": scen, "key": case.key, "label": case.label,
                           "group": case.group, "folder": str(folder), "wall_s": wall}
    out["row"] = run_row(res.trace, sc, res.diverged, res.divergence)
    if case.group == "finite_time":
        out["finite_time"] = finite_time_rows(res)
    return out


def fly_all(jobs: list[tuple], n_jobs: int) -> list[dict[str, Any]]:
    from tqdm import tqdm

    results = []
    bar = tqdm(total=len(jobs), unit="flight", desc="S000 flights")
    try:
        if n_jobs <= 1:
            for j in jobs:
                bar.set_postfix_str(f"{j[0]}/{j[2].key}")
                results.append(_fly(j))
                bar.update()
        else:
            with ProcessPoolExecutor(max_workers=n_jobs) as pool:
                futs = {pool.submit(_fly, j): j for j in jobs}
                for f in as_completed(futs):
                    j = futs[f]
                    bar.set_postfix_str(f"{j[0]}/{j[2].key}")
                    results.append(f.result())
                    bar.update()
    finally:
        bar.close()
    return results


# ------------------------------------------------------------------------------- tables


def _f(x: Any, fmt: str, scale: float = 1.0) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "—"
    return format(x * scale, fmt)


def table_lines(scen: str, airframe: str, res: list[dict[str, Any]],
                skipped: list[tuple[Case, str]]) -> list[str]:
    main = [r for r in res if r["group"] in ("comparison", "mode")]
    order = [c.key for c in COMPARISON] + [f"rgftsmc_theta_{m}" for m in MODES]
    main.sort(key=lambda r: order.index(r["key"]) if r["key"] in order else 99)
    tf = main[0]["row"]["t_fault"] if main else T_FAULT
    lines = [
        f"## {scen} ({airframe})",
        "",
        f"Faults and disturbances from t_f = {tf:g} s. Truth from the trace; |e| = ‖pos − ref‖. "
        "conv.: first time after which |e| stays below the band until t_f; RMSE before: the "
        f"{BEFORE_S:g} s before t_f; recovery: from t_f until |e| stays below the band given "
        "(max(5 mm, 2 × the pre-fault peak); 0: never left it); TV: total variation of the "
        "commanded thrust (N/s) and of the three torques summed (N·m/s), whole flight and from "
        f"t_f + {SETTLE_S:g} s; peaks of the commanded wrench. — : never.",
        "",
        "| controller | knowledge | conv. 5 cm (s) | conv. 1 cm (s) | RMSE before (mm) | "
        "RMSE after (mm) | peak after (mm) | recovery (s) [band mm] | final (mm) | "
        "TV Fz (N/s) | TV τ (N·m/s) | TV τ late (N·m/s) | peak Fz (N) | peak τ (N·m) | diverged |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in main:
        q = r["row"]
        div = f"yes: {q['divergence']}" if q["diverged"] else "no"
        lines.append(
            f"| {r['label']} | {q['knowledge']} | {_f(q['conv_5cm'], '.2f')} | "
            f"{_f(q['conv_1cm'], '.2f')} | {_f(q['rmse_before'], '.2f', 1e3)} | "
            f"{_f(q['rmse_after'], '.2f', 1e3)} | {_f(q['peak_after'], '.1f', 1e3)} | "
            f"{_f(q['recovery'], '.2f')} [{_f(q['rec_band'], '.0f', 1e3)}] | "
            f"{_f(q['final_err'], '.2f', 1e3)} | {_f(q['tv_fz'], '.1f')} | "
            f"{_f(q['tv_tau'], '.1f')} | {_f(q['tv_tau_late'], '.2f')} | "
            f"{_f(q['peak_fz'], '.1f')} | {_f(q['peak_tau'], '.3g')} | {div} |"
        )
    for c, reason in skipped:
        lines.append(f"| {c.label} | {c.key.rsplit('_', 1)[-1]} | not run: {reason} |"
                     + " |" * 12)
    ft = [r for r in res if r["group"] == "finite_time"]
    for r in sorted(ft, key=lambda r: r["key"]):
        lines += [
            "",
            f"### Finite-time check: {r['label']}",
            "",
            "x0 = the state at t0, when no command is at its limit any more (see "
            "`finite_time_rows`); t_r: reaching time of the designed law from |s(t0)| to the "
            "band b; t_s: Lemma 1 (eq. 14) with σ/2 from W_r = max |e| during reaching to ε; "
            "t_meas: from t0 until |e| stays ≤ ε; residual: max |e| from t0 + 4 s. Paper: "
            "eq. 11 + eq. 14 from the flight's t = 0 state (no limits), against t_meas0 from 0.",
            "",
            "| channel | t0 (s) | \\|s(t0)\\| | ε | band b | t_r (s) | W_r | t_s (s) | bound (s) | "
            "t_meas (s) | holds | residual | paper bound from t=0 (s) | t_meas0 (s) |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for q in r["finite_time"]:
            lines.append(
                f"| {q['channel']} | {_f(q['t0'], '.3f')} | {_f(abs(q['s0']), '.3g')} | "
                f"{q['eps']:g} | {_f(q['band'], '.3g')} | {_f(q['t_r'], '.3f')} | "
                f"{_f(q['W_r'], '.3g')} | {_f(q['t_s'], '.3f')} | {_f(q['bound'], '.3f')} | "
                f"{_f(q['t_meas'], '.3f')} | {'yes' if q['holds'] else 'no'} | "
                f"{_f(q['residual'], '.2g')} | "
                f"{_f(q['t_paper'], '.3f')} | {_f(q['t_meas0'], '.3f')} |"
            )
    return lines


# ------------------------------------------------------------------------------- figures


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def figures(scen: str, traces: dict[str, dict[str, np.ndarray]], labels: dict[str, str],
            tf: float, out: Path, knowledge: str = "oracle") -> list[Path]:
    """Seed 000 Figs. 3–7 and two of ours for one scenario (``knowledge``: the scenario's own
    mode, RGFTSMC-Θ's); returns the paths written."""
    plt = _plt()
    out.mkdir(parents=True, exist_ok=True)
    paths: list[Path] = []
    keys = [k for k in FIG_KEYS if k in traces]
    if not keys:
        return paths
    ref = traces[keys[0]]

    def save(fig, name):
        fig.tight_layout()
        p = out / name
        fig.savefig(p, dpi=100)
        plt.close(fig)
        paths.append(p)

    def fault_line(ax):
        if math.isfinite(tf):
            ax.axvline(tf, color="0.5", lw=0.8, ls="--")

    # Fig. 3: position
    fig, axs = plt.subplots(3, 1, figsize=(7.5, 6.5), sharex=True)
    for i, (ax, n) in enumerate(zip(axs, "xyz", strict=True)):
        ax.plot(ref["t"], ref["ref_pos_w"][:, i], "k:", lw=1.5, label=f"{n}_d")
        for k in keys:
            ax.plot(traces[k]["t"], traces[k]["pos_w"][:, i], COLORS[k], lw=1.1, label=labels[k])
        fault_line(ax)
        ax.set_ylabel(f"{n} (m)")
    axs[0].legend(fontsize=7, ncol=3)
    axs[-1].set_xlabel("t (s)")
    axs[0].set_title(f"{scen}: position (seed 000 Fig. 3)")
    save(fig, "fig3_position.png")

    # Fig. 4: 3-D trajectory
    fig = plt.figure(figsize=(6.5, 6))
    ax = fig.add_subplot(projection="3d")
    ax.plot(*ref["ref_pos_w"].T, "k:", lw=1.5, label="reference")
    for k in keys:
        ax.plot(*traces[k]["pos_w"].T, COLORS[k], lw=1.0, label=labels[k])
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.legend(fontsize=7)
    ax.set_title(f"{scen}: 3-D trajectory (Fig. 4)")
    save(fig, "fig4_trajectory_3d.png")

    # Fig. 5: attitude
    fig, axs = plt.subplots(3, 1, figsize=(7.5, 6.5), sharex=True)
    for i, (ax, n) in enumerate(zip(axs, ("φ", "θ", "ψ"), strict=True)):
        for k in keys:
            tr = traces[k]
            ax.plot(tr["t"], tr["euler_rpy"][:, i], COLORS[k], lw=1.0, label=labels[k])
        ax.plot(ref["t"], traces[keys[0]]["desired_rpy"][:, i], "k:", lw=1.2,
                label=f"{n}_d ({labels[keys[0]]})")
        fault_line(ax)
        ax.set_ylabel(f"{n} (rad)")
    axs[0].legend(fontsize=7, ncol=3)
    axs[-1].set_xlabel("t (s)")
    axs[0].set_title(f"{scen}: attitude (Fig. 5)")
    save(fig, "fig5_attitude.png")

    # Fig. 6: attitude error (full flight, log scale: the errors span 1e-6 … 1 rad)
    fig, axs = plt.subplots(3, 1, figsize=(7.5, 6.5), sharex=True)
    for i, (ax, n) in enumerate(zip(axs, ("φ", "θ", "ψ"), strict=True)):
        for k in keys:
            tr = traces[k]
            e = tr["euler_rpy"][:, i] - tr["desired_rpy"][:, i]
            e = (e + math.pi) % (2 * math.pi) - math.pi
            ax.semilogy(tr["t"], np.abs(e) + 1e-9, COLORS[k], lw=0.9, label=labels[k])
        fault_line(ax)
        ax.set_ylabel(f"|{n} − {n}_d| (rad)")
    axs[0].legend(fontsize=7, ncol=2)
    axs[-1].set_xlabel("t (s)")
    axs[0].set_title(f"{scen}: attitude error (Fig. 6)")
    save(fig, "fig6_attitude_error.png")

    # Fig. 7: position error, RGFTSMC-Θ vs TSMC (and PID)
    fig, axs = plt.subplots(3, 1, figsize=(7.5, 6.5), sharex=True)
    for i, (ax, n) in enumerate(zip(axs, "xyz", strict=True)):
        for k in ("rgftsmc_theta", "tsmc", "pid"):
            if k in traces:
                tr = traces[k]
                ax.plot(tr["t"], tr["pos_w"][:, i] - tr["ref_pos_w"][:, i], COLORS[k], lw=1.1,
                        label=labels[k])
        fault_line(ax)
        ax.set_ylabel(f"e_{n} (m)")
        ax.set_ylim(-1.0, 1.0)
    axs[0].legend(fontsize=7, ncol=3)
    axs[-1].set_xlabel("t (s)")
    axs[0].set_title(f"{scen}: position error comparison (Fig. 7; clipped to ±1 m)")
    save(fig, "fig7_position_error.png")

    # ours: chattering (torque commands around the fault; left with sgn, right Θ vs sat)
    ck = [k for k in ("rgftsmc_sgn", "rgftsmc_sat", "rgftsmc_theta") if k in traces]
    if ck:
        fig, axs = plt.subplots(3, 2, figsize=(11, 6.5), sharex=True)
        lo = tf - 2.0 if math.isfinite(tf) else 0.0
        hi = min(float(traces[ck[0]]["t"][-1]), lo + 8.0)
        for i, n in enumerate(("τx", "τy", "τz")):
            for col, keys_c in enumerate((ck, [k for k in ck if k != "rgftsmc_sgn"])):
                ax = axs[i, col]
                for k in keys_c:
                    tr = traces[k]
                    m = (tr["t"] >= lo) & (tr["t"] <= hi)
                    ax.plot(tr["t"][m], tr["wrench_cmd"][m, 1 + i], COLORS[k], lw=0.7,
                            label=labels[k])
                fault_line(ax)
                ax.set_ylabel(f"{n} (N·m)")
        for col in (0, 1):
            axs[0, col].legend(fontsize=7, ncol=3)
            axs[-1, col].set_xlabel("t (s)")
        axs[0, 0].set_title(f"{scen}: torque commands (chattering)")
        axs[0, 1].set_title("Θ and sat only")
        save(fig, "fig_chattering.png")

    # ours: knowledge modes
    mk = [k for k in ("rgftsmc_theta", "rgftsmc_theta_bounds", "rgftsmc_theta_none",
                      "rgftsmc_theta_estimated") if k in traces]
    if len(mk) > 1:
        fig, ax = plt.subplots(figsize=(7.5, 3.6))
        for k in mk:
            tr = traces[k]
            en = np.linalg.norm(tr["pos_w"] - tr["ref_pos_w"], axis=1)
            lab = labels[k] if k != "rgftsmc_theta" else f"{labels[k]}, {knowledge}"
            ax.semilogy(tr["t"], en + 1e-6, COLORS.get(k, "C6"), lw=1.0, label=lab)
        fault_line(ax)
        ax.set_xlabel("t (s)")
        ax.set_ylabel("|e| (m)")
        ax.legend(fontsize=7)
        ax.set_title(f"{scen}: RGFTSMC-Θ fault knowledge modes")
        save(fig, "fig_modes.png")
    return paths


# ------------------------------------------------------------------------------- main


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="runs/s000", help="output folder (default runs/s000)")
    ap.add_argument("--quick", action="store_true",
                    help=f"{QUICK_DURATION:g} s flights, faults at {QUICK_FAULT:g} s (smoke run)")
    ap.add_argument("--airframe", action="append", choices=AIRFRAMES,
                    help="only this airframe (repeatable; default both)")
    ap.add_argument("--only", action="append", metavar="KEY",
                    help="only these cases (e.g. rgftsmc_theta, tsmc, ft_filtered; repeatable)")
    ap.add_argument("--modes", default=",".join(MODES),
                    help=f"RGFTSMC-Θ knowledge modes to fly (default {','.join(MODES)})")
    ap.add_argument("--noisy", action="store_true",
                    help="also fly scenarios/s000_fault_noisy.toml (wrench, sensor noise)")
    ap.add_argument("--jobs", type=int, default=min(4, os.cpu_count() or 1),
                    help="parallel flights (processes)")
    ap.add_argument("--no-runs", action="store_true",
                    help="do not keep the run folders (figures and tables only)")
    a = ap.parse_args(argv)
    modes = [m.strip() for m in a.modes.split(",") if m.strip()]
    for m in modes:
        if m not in MODES:
            ap.error(f"--modes: unknown mode {m!r}; expected some of {', '.join(MODES)}")
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    airframes = set(a.airframe or AIRFRAMES)
    scens = [s for s, (af, _) in SCENARIOS.items()
             if af in airframes and (a.noisy or s != "s000_fault_noisy")]
    duration, tfault = (QUICK_DURATION, QUICK_FAULT) if a.quick else (None, None)
    tmp = Path(tempfile.mkdtemp(prefix="s000_runs_")) if a.no_runs else out / "runs"
    jobs, skipped = [], {}
    for s in scens:
        path = SCENARIOS[s][1]
        cases, skipped[s] = cases_for(path, modes, a.only)
        jobs += [(s, str(path), c, duration, tfault, str(tmp)) for c in cases]
    t_wall = time.perf_counter()
    try:
        results = fly_all(jobs, a.jobs)
        all_lines = ["# Seed 000 §4 reproduced in MuJoCo (scripts/reproduce_s000.py)", "",
                     f"Command: `python scripts/reproduce_s000.py {' '.join(argv or sys.argv[1:])}`"
                     .rstrip(), ""]
        summary: dict[str, Any] = {}
        for s in scens:
            af = SCENARIOS[s][0]
            res = [r for r in results if r["scenario"] == s]
            lines = table_lines(s, af, res, skipped[s])
            (out / s).mkdir(parents=True, exist_ok=True)
            (out / s / "table.md").write_text("\n".join(lines) + "\n")
            all_lines += [*lines, ""]
            traces = {r["key"]: load_trace(Path(r["folder"]) / "trace.npz") for r in res
                      if r["group"] != "finite_time"}
            labels = {r["key"]: r["label"] for r in res}
            tf = res[0]["row"]["t_fault"] if res else T_FAULT
            base = [r for r in res if r["key"] == "rgftsmc_theta"]
            figs = figures(s, traces, labels, tf, out / s,
                           base[0]["row"]["knowledge"] if base else "oracle")
            summary[s] = {
                "airframe": af,
                "runs": {r["key"]: {k: r[k] for k in ("label", "group", "wall_s", "row")}
                         | ({"finite_time": r["finite_time"]} if "finite_time" in r else {})
                         | ({} if a.no_runs else {"folder": r["folder"]}) for r in res},
                "skipped": {c.key: reason for c, reason in skipped[s]},
                "figures": [p.name for p in figs],
            }
        (out / "table.md").write_text("\n".join(all_lines))
        write_json(out / "table.json", summary)
    finally:
        if a.no_runs:
            shutil.rmtree(tmp, ignore_errors=True)
    print(f"{len(jobs)} flights in {time.perf_counter() - t_wall:.1f} s; tables and figures in "
          f"{out}/ (table.md)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
