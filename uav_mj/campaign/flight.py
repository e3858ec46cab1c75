"""The flight function, the same for every executor: a plain-dict task in, a result row out.

:func:`flight_task` turns a planned :class:`~uav_mj.campaign.schema.Flight` into a picklable
dict; :func:`run_flight` flies it and never raises, so the serial loop, the process pool and
Ray tasks produce the same rows for the same campaign (the simulation is deterministic per
scenario and seed).
"""

from __future__ import annotations

import dataclasses
import math
import os
import socket
import tempfile
import time
import traceback
from pathlib import Path
from typing import Any

import numpy as np

from uav_mj.campaign.schema import METRIC_COLUMNS, Campaign, Flight
from uav_mj.scenario import scenario_from_dict, scenario_to_dict
from uav_mj.types import CLASS_NAMES

#: Observer metrics read from ``compute_metrics`` (per fault, else flight level) when present.
_OBSERVER_METRICS = (
    "detection_time_s",
    "isolation_correct",
    "false_alarm_count",
    "false_alarm_time_s",
    "beta_error",
)


def flight_task(c: Campaign, fl: Flight, out: Path, save_runs: bool) -> dict[str, Any]:
    """The plain-dict input of :func:`run_flight` (picklable, no live objects)."""
    return {
        "flight_id": fl.flight_id,
        "index": fl.index,
        "scenario": scenario_to_dict(fl.scenario),
        "scenario_path": str(out / "flights" / fl.flight_id / "scenario.toml"),
        "params": fl.params,
        "fault_index": fl.fault_index,
        "columns": list(c.columns),
        "success": dataclasses.asdict(c.success),
        "save_runs": save_runs,
    }


def _num(x: Any) -> Any:
    if isinstance(x, np.generic):
        return x.item()
    return x


def _trace_isolation(tr: dict[str, np.ndarray], names: list[str], j: int) -> tuple[Any, Any]:
    """Isolated actuator and class of the true faulty one at the end of the flight (trace)."""
    fc = tr.get("fault_class")
    if fc is None or not len(fc) or (fc[-1] < 0).all():
        return None, None
    last = fc[-1]
    faulty = np.flatnonzero(last > 0)
    if len(faulty):
        # several declared faulty: the one the bank believes weakest (lowest 1 − β̂)
        est = tr["est_gain"][-1][faulty]
        pick = int(np.nanargmin(est)) if np.isfinite(est).any() else 0
        isolated = names[int(faulty[pick])]
    else:
        isolated = "none"
    cls = CLASS_NAMES[int(last[j])] if j >= 0 and 0 <= int(last[j]) < len(CLASS_NAMES) else None
    return isolated, cls


def _crash_reason(m: dict[str, Any], tr: dict[str, np.ndarray], floor_z: float) -> str:
    if m["diverged"]:
        return f"diverged: {m['divergence']}"
    from uav_mj.metrics import tilt_deg

    t = tr["t"]
    tilt = tilt_deg(tr["quat_wxyz"])
    over = np.flatnonzero(tilt > 90.0)
    low = np.flatnonzero(tr["pos_w"][:, 2] < floor_z + 0.05)
    first_over = t[over[0]] if len(over) else math.inf
    first_low = t[low[0]] if len(low) else math.inf
    if first_over <= first_low and len(over):
        return f"flipped: tilt {tilt.max():.0f}° > 90° (first at t = {first_over:.2f} s)"
    if len(low):
        return f"hit the floor at t = {first_low:.2f} s"
    return "crashed"


def run_flight(task: dict[str, Any]) -> dict[str, Any]:
    """Fly one task; never raises. Returns ``{"row": ..., "files": {name: bytes}}``.

    A diverged or crashed flight is a row with ``status = "crashed"`` and its reason; an exception
    anywhere (building the model, the controller) is a row with ``status = "error"`` and the
    exception, and ``files["error.txt"]`` holds the traceback.
    """
    t_wall = time.perf_counter()
    row: dict[str, Any] = dict.fromkeys(task["columns"])
    row.update(task["params"])
    row["flight_id"] = task["flight_id"]
    row["index"] = task["index"]
    files: dict[str, bytes] = {}
    try:
        from uav_mj.metrics import compute_metrics
        from uav_mj.simulation import Simulation

        sc = scenario_from_dict(task["scenario"], source=task["scenario_path"])
        res = Simulation(sc).run()
        m = compute_metrics(res)
        tr = res.trace
        for k in METRIC_COLUMNS:
            if k in m:
                row[k] = _num(m[k])
        fi = task["fault_index"]
        fm = m["faults"][fi] if 0 <= fi < len(m["faults"]) else {}
        for k in ("rmse_before_m", "rmse_after_m", "max_err_after_m", "recovery_time_s"):
            row[k] = _num(fm.get(k))
        for k in _OBSERVER_METRICS:
            v = fm.get(k, m.get(k))
            row[k] = _num(v)
        names = list(res.params.actuator_names)
        j = names.index(row["fault_actuator"]) if row["fault_actuator"] in names else -1
        iso, cls = _trace_isolation(tr, names, j)
        row["isolated_actuator"] = fm.get("isolated_actuator", iso)
        row["diagnosed_class"] = fm.get("diagnosed_class", cls)
        row["sim_wall_s"] = res.wall_s
        row["real_time_factor"] = _num(m.get("real_time_factor"))
        crashed = bool(m["crashed"])
        row["crashed"] = crashed
        row["status"] = "crashed" if crashed else "ok"
        if crashed:
            row["crash_reason"] = _crash_reason(m, tr, sc.arena.floor_z)
        ok = task["success"]
        final = m["final_pos_err_m"]
        row["success"] = bool(
            not crashed
            and math.isfinite(final)
            and final <= ok["max_final_err_m"]
            and m["max_tilt_deg"] <= ok["max_tilt_deg"]
        )
        if task["save_runs"]:
            from uav_mj.outputs import write_run

            with tempfile.TemporaryDirectory() as tmp:
                write_run(res, tmp)
                files = {p.name: p.read_bytes() for p in Path(tmp).iterdir() if p.is_file()}
    except Exception as exc:  # a flight's bug must not stop the campaign: it becomes a row
        row["status"] = "error"
        row["crashed"] = None
        row["success"] = None
        row["error"] = f"{type(exc).__name__}: {exc}"
        files["error.txt"] = traceback.format_exc().encode()
    row["wall_s"] = time.perf_counter() - t_wall
    row["host"] = f"{socket.gethostname()}:{os.getpid()}"
    return {"row": row, "files": files}


def _error_result(task: dict[str, Any], message: str) -> dict[str, Any]:
    row: dict[str, Any] = dict.fromkeys(task["columns"])
    row.update(task["params"])
    row.update(flight_id=task["flight_id"], index=task["index"], status="error", error=message)
    return {"row": row, "files": {"error.txt": message.encode()}}
