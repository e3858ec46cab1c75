"""Flight metrics computed from the trace (truth), never from what the controller saw.

With an observer bank in the flight (trace ``fault_class`` ≥ 0) the metrics also score its
diagnosis against the fault truth (``fault_gain``, ``fault_bias``); definitions in
:func:`diagnosis_metrics`. Nothing here is ever shown to a controller.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from uav_mj.analysis import convergence_time, total_variation_rate
from uav_mj.analysis import rmse as _rmse
from uav_mj.simulation import FlightResult
from uav_mj.types import BIAS, CLASS_NAMES, FAILURE, GAIN_FAULT, HEALTHY, NOT_ISOLATED


def tilt_deg(quat_wxyz: np.ndarray) -> np.ndarray:
    """Angle between body z and world z, degrees."""
    q = np.asarray(quat_wxyz)
    zz = 1.0 - 2.0 * (q[:, 1] ** 2 + q[:, 2] ** 2)
    return np.degrees(np.arccos(np.clip(zz, -1.0, 1.0)))


def compute_metrics(res: FlightResult) -> dict[str, Any]:
    tr = res.trace
    t = tr["t"]
    sc = res.scenario
    err = tr["pos_w"] - tr["ref_pos_w"]
    en = np.linalg.norm(err, axis=1) if len(t) else np.zeros(0)
    tilt = tilt_deg(tr["quat_wxyz"]) if len(t) else np.zeros(0)
    dur = float(t[-1]) if len(t) else 0.0
    floor_z = sc.arena.floor_z
    # on the floor: the CoM within 5 cm of its resting height (skids on the ground), or flipped
    ground = floor_z + res.rest_height_m + 0.05
    crashed = bool(
        res.diverged or (len(t) and (tilt.max() > 90.0 or tr["pos_w"][:, 2].min() < ground))
    )
    out: dict[str, Any] = {
        "scenario": sc.name,
        "airframe": sc.sim.airframe,
        "controller": sc.controller.name,
        "knowledge": sc.controller.knowledge,
        "seed": sc.sim.seed,
        "duration_s": dur,
        "physics_steps": res.physics_steps,
        "backend": res.backend,
        "wall_s": res.wall_s,
        "real_time_factor": dur / res.wall_s if res.wall_s > 0 else float("nan"),
        "rmse_pos_m": _rmse(err),
        "max_pos_err_m": float(en.max()) if len(en) else float("nan"),
        "final_pos_err_m": float(en[-1]) if len(en) else float("nan"),
        "max_tilt_deg": float(tilt.max()) if len(tilt) else float("nan"),
        "diverged": res.diverged,
        "divergence": res.divergence,
        "crashed": crashed,
        "torque_tv_per_s": total_variation_rate(tr["wrench_cmd"][:, 1:], t).tolist()
        if len(t) > 1
        else [0.0, 0.0, 0.0],
        "peak_torque_Nm": np.abs(tr["wrench_cmd"][:, 1:]).max(axis=0).tolist() if len(t) else [],
    }
    faults = []
    for f in sc.faults:
        t0 = f.t0
        before = t < t0
        after = t >= t0
        # a fault the flight never reached (it ended, or diverged, before the onset) has no
        # figures after onset: NaN (null in metrics.json), never a recovery that did not happen
        occurred = bool(after.any())
        item: dict[str, Any] = {
            "actuator": f.actuator,
            "type": f.type,
            "profile": f.profile.kind,
            "onset_s": t0,
            "occurred": occurred,
        }
        if f.type in ("loss", "bias") and hasattr(f.profile, "value"):
            item["value"] = f.profile.value
        item["rmse_before_m"] = _rmse(err[before])
        item["rmse_after_m"] = _rmse(err[after])
        item["max_err_after_m"] = float(en[after].max()) if occurred else math.nan
        band = max(0.1, 2 * item["rmse_before_m"]) if before.any() else 0.1
        item["recovery_time_s"] = (
            convergence_time(t, en, band, t_from=t0) if occurred else math.nan
        )
        faults.append(item)
    out["faults"] = faults
    out["events"] = [{"t": float(a), "text": b} for a, b in res.events]
    diag = diagnosis_metrics(tr, sc.faults, list(res.params.actuator_names))
    if diag is not None:
        flight, per_fault = diag
        out.update(flight)
        for item, extra in zip(faults, per_fault, strict=True):
            item.update(extra)
        if res.observer_gains is not None:
            out["observer_r_omega"] = res.observer_gains.get("r_omega")
            out["observer_r_acc"] = res.observer_gains.get("r_acc")
    return out


#: Fraction of a fault window, at its end, over which β̂ is compared with the truth.
BETA_TAIL_FRACTION = 1.0 / 3.0
#: β below which seed 001 calls a lift-factor deviation environmental, not a fault (§2).
BETA_HEALTHY = 0.15


def _episodes(flag: np.ndarray) -> int:
    """Number of runs of True in a boolean series (rising edges, a run at the start counts)."""
    if not len(flag):
        return 0
    f = flag.astype(np.int8)
    return int(f[0] + np.count_nonzero(np.diff(f) == 1))


def true_class(gain: float, bias: float = 0.0) -> str:
    """Seed 001 §2 class of a true effectiveness 1 − β: failure (0), gain fault, healthy; a
    rotor with a nominal gain and a non-zero additive bias is in the bias class."""
    beta = 1.0 - gain
    if gain <= 1e-9:
        return CLASS_NAMES[FAILURE]
    if beta >= BETA_HEALTHY:
        return CLASS_NAMES[GAIN_FAULT]
    return CLASS_NAMES[BIAS] if abs(bias) > 1e-12 else CLASS_NAMES[HEALTHY]


def diagnosis_metrics(
    tr: dict[str, np.ndarray], faults: Any, names: list[str]
) -> tuple[dict[str, Any], list[dict[str, Any]]] | None:
    """Score the observer bank's diagnosis against the fault truth (None without a bank).

    Per trace sample and actuator the truth is *healthy* when its effectiveness is exactly
    nominal and it has no bias (``fault_gain == 1``, ``fault_bias == 0``), otherwise *faulty*;
    the bank *flags* an actuator (raises an alarm) when ``fault_class > 0``; it *isolates* it
    when the class is one that names a cause (gain fault, failure, bias), not "not isolated".

    Flight level (also without faults):

    * ``false_alarm_count``: episodes (runs of consecutive samples) in which the bank flags an
      actuator that is healthy in truth, summed over actuators;
    * ``false_alarm_time_s``: total time of those samples, summed over actuators (s);
    * ``false_alarm_actuators``: the actuators concerned;
    * ``missed_detection_count``, ``wrong_isolation_count``, ``not_isolated_count``: the per-fault
      flags below, summed over the faults that occurred (a missed detection is never counted as a
      wrong isolation nor as a false alarm);
    * ``faults_all_isolated``, ``detection_time_max_s``, ``beta_error_max``: over the faults that
      move the truth, every one isolated correctly, the latest detection (NaN if one is missed)
      and the largest β̂ error (False / NaN without such a fault).

    Per fault (``faults[k]`` of the scenario; its window runs from onset ``t0`` to the profile's
    ``t1`` or the end of the flight):

    * ``detection_time_s``: first time in the window at which the bank flags the fault's
      actuator, minus ``t0`` (NaN if never);
    * ``missed_detection``: the fault occurred and the bank raised no alarm at all in its window
      (no actuator flagged);
    * ``not_isolated``: an alarm was raised but the fault's actuator ends the window in the
      "not isolated" class;
    * ``wrong_isolation``: an alarm was raised, and the fault's actuator is not isolated at the end
      of the window while a healthy one is flagged;
    * ``isolation_correct``: the fault's actuator is flagged at the end of the window, and no
      actuator that is healthy in truth is flagged anywhere in the window (another truly faulty
      actuator may be: seed 001 Fig. 7 has two);
    * ``isolated_actuator``: the fault's actuator if flagged at the end of the window, else the
      flagged healthy one with the lowest ĝ, else ``"none"``;
    * ``diagnosed_class`` / ``true_class``: the bank's class of the actuator at the end of the
      window, and the truth's (seed 001 §2: β < 0.15 healthy, failure at zero effectiveness);
    * ``beta_error``: mean |β̂ − β| over the last third of the window (after convergence), with
      β̂ = 1 − ``est_gain`` and β = 1 − ``fault_gain`` sample by sample (a ramp is compared with
      its current value); ``beta_hat``, ``beta_true``: the means of each over that interval.
    """
    fc = tr.get("fault_class")
    if fc is None or not len(fc) or not (fc >= 0).any():
        return None
    t = tr["t"]
    gain, bias = tr["fault_gain"], tr["fault_bias"]
    est = tr["est_gain"]
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    truth_faulty = (np.abs(gain - 1.0) > 1e-9) | (np.abs(bias) > 1e-12)
    flagged = fc > 0
    false_flag = flagged & ~truth_faulty
    per_act = [_episodes(false_flag[:, j]) for j in range(fc.shape[1])]
    isolating = flagged & (fc != NOT_ISOLATED)
    flight = {
        "false_alarm_count": int(sum(per_act)),
        "false_alarm_time_s": float(np.count_nonzero(false_flag) * dt),
        "false_alarm_actuators": [names[j] for j, n in enumerate(per_act) if n],
    }
    items = []
    t_end_flight = float(t[-1]) + dt
    for f in faults:
        j = names.index(f.actuator)
        t0 = float(f.t0)
        t1 = min(float(getattr(f.profile, "t1", math.inf)), t_end_flight)
        win = (t >= t0) & (t < t1)
        item: dict[str, Any] = {}
        idx = np.flatnonzero(win)
        if not len(idx):
            item.update(detection_time_s=math.nan, isolation_correct=False,
                        missed_detection=False, not_isolated=False, wrong_isolation=False,
                        isolated_actuator="none", diagnosed_class=None, true_class=None,
                        beta_error=math.nan, beta_hat=math.nan, beta_true=math.nan)
            items.append(item)
            continue
        hit = idx[flagged[idx, j]]
        det = float(t[hit[0]] - t0) if len(hit) else math.nan
        last = idx[-1]
        flagged_end = bool(isolating[last, j])
        wrong = bool(false_flag[idx].any())
        alarm = bool(flagged[idx].any())
        # a fault whose profile never moves the truth (a loss of 0) cannot be missed
        real = bool(truth_faulty[idx, j].any())
        if flagged_end:
            isolated = names[j]
        else:
            others = np.flatnonzero(false_flag[last])
            isolated = names[int(others[np.argmin(est[last, others])])] if len(others) else "none"
        t_tail = t0 + (1.0 - BETA_TAIL_FRACTION) * (t1 - t0)
        tail = idx[t[idx] >= t_tail]
        beta_hat = 1.0 - est[tail, j]
        beta_true = 1.0 - gain[tail, j]
        item.update(
            detection_time_s=det,
            missed_detection=real and not alarm,
            not_isolated=bool(fc[last, j] == NOT_ISOLATED),
            wrong_isolation=bool(alarm and not flagged_end and false_flag[last].any()),
            isolation_correct=bool(flagged_end and not wrong),
            isolated_actuator=isolated,
            diagnosed_class=CLASS_NAMES[int(fc[last, j])] if fc[last, j] >= 0 else None,
            true_class=true_class(float(gain[last, j]), float(bias[last, j])),
            beta_error=float(np.mean(np.abs(beta_hat - beta_true))),
            beta_hat=float(np.mean(beta_hat)),
            beta_true=float(np.mean(beta_true)),
        )
        items.append(item)
    for key in ("missed_detection", "wrong_isolation", "not_isolated"):
        flight[f"{key}_count"] = int(sum(bool(it[key]) for it in items))
    # several faults in one flight (campaigns/hex_fault_pairs.toml): all of them at once
    real = [it for f, it in zip(faults, items, strict=True)
            if truth_faulty[:, names.index(f.actuator)].any()]
    flight["faults_all_isolated"] = bool(real) and all(it["isolation_correct"] for it in real)
    flight["detection_time_max_s"] = (max(it["detection_time_s"] for it in real)
                                      if real else math.nan)
    flight["beta_error_max"] = max((it["beta_error"] for it in real), default=math.nan)
    return flight, items
