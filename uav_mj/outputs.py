"""Writing a run folder (the output contract documented in the README)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from uav_mj.metrics import compute_metrics
from uav_mj.scenario import dump_scenario
from uav_mj.simulation import FlightResult
from uav_mj.trace import save_trace


def _json_safe(x: Any) -> Any:
    if isinstance(x, float) and not math.isfinite(x):
        return None if math.isnan(x) else ("inf" if x > 0 else "-inf")
    if isinstance(x, dict):
        return {k: _json_safe(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_json_safe(v) for v in x]
    return x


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
    (out / "metrics.json").write_text(json.dumps(_json_safe(metrics), indent=2) + "\n")
    return metrics
