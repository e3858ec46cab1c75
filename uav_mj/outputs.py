"""Writing a run folder (the output contract documented in the README)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from uav_mj.metrics import compute_metrics
from uav_mj.scenario import dump_scenario
from uav_mj.simulation import FlightResult
from uav_mj.trace import save_trace


def json_safe(x: Any, *, inf_as_str: bool = True) -> Any:
    """A JSON-ready copy: NaN → null, ±inf → "inf"/"-inf" (or null), NumPy scalars → Python,
    keys → str. Used for metrics.json and every script's table.json."""
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        if math.isnan(x) or not inf_as_str:
            return None
        return "inf" if x > 0 else "-inf"
    if isinstance(x, dict):
        return {str(k): json_safe(v, inf_as_str=inf_as_str) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [json_safe(v, inf_as_str=inf_as_str) for v in x]
    return x


def cell(x: Any, nd: int = 3) -> str:
    """A markdown table cell: "—" for missing/non-finite, yes/no for booleans, ``nd`` decimals."""
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "—"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, float | int):
        return f"{x:.{nd}f}"
    return str(x)


def write_json(path: str | Path, obj: Any, *, indent: int = 1, inf_as_str: bool = False) -> None:
    """Write ``obj`` as JSON (through :func:`json_safe`), with a final newline."""
    Path(path).write_text(json.dumps(json_safe(obj, inf_as_str=inf_as_str), indent=indent) + "\n")


def write_run(
    res: FlightResult, out_dir: str | Path, extra: dict[str, Any] | None = None
) -> dict[str, Any]:
    """Write ``scenario.toml``, ``trace.npz``, ``metrics.json`` (and ``model.xml``) into out_dir."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    dump_scenario(res.scenario, out / "scenario.toml")
    save_trace(out / "trace.npz", res.trace)
    (out / "model.xml").write_text(res.model_xml)
    metrics = compute_metrics(res)
    if extra:
        metrics.update(extra)
    (out / "metrics.json").write_text(json.dumps(json_safe(metrics), indent=2) + "\n")
    return metrics
