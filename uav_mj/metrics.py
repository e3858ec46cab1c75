"""Flight metrics computed from the trace (truth), never from what the controller saw."""

from __future__ import annotations

from typing import Any

import numpy as np

from uav_mj.analysis import convergence_time, total_variation_rate
from uav_mj.analysis import rmse as _rmse
from uav_mj.simulation import FlightResult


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
    crashed = bool(
        res.diverged or (len(t) and (tilt.max() > 90.0 or tr["pos_w"][:, 2].min() < floor_z + 0.05))
    )
    out: dict[str, Any] = {
        "scenario": sc.name,
        "airframe": sc.sim.airframe,
        "controller": sc.controller.name,
        "knowledge": sc.controller.knowledge,
        "seed": sc.sim.seed,
        "duration_s": dur,
        "physics_steps": res.physics_steps,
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
        item: dict[str, Any] = {
            "actuator": f.actuator,
            "type": f.type,
            "profile": f.profile.kind,
            "onset_s": t0,
        }
        if f.type in ("loss", "bias") and hasattr(f.profile, "value"):
            item["value"] = f.profile.value
        item["rmse_before_m"] = _rmse(err[before])
        item["rmse_after_m"] = _rmse(err[after])
        item["max_err_after_m"] = float(en[after].max()) if after.any() else float("nan")
        band = max(0.1, 2 * item["rmse_before_m"]) if before.any() else 0.1
        item["recovery_time_s"] = convergence_time(t, en, band, t_from=t0)
        faults.append(item)
    out["faults"] = faults
    out["events"] = [{"t": float(a), "text": b} for a, b in res.events]
    return out
