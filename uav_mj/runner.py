"""Fly a scenario into a run folder (trace, metrics, and the optional video / Rerun outputs)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from uav_mj.outputs import write_run
from uav_mj.scenario import Scenario
from uav_mj.simulation import Simulation


def fly_to_folder(sc: Scenario, out: Path, *, progress: bool = False) -> dict[str, Any]:
    """Fly ``sc`` once and write its run folder; returns the metrics.

    The trace, metrics and resolved scenario are written even when the flight diverged.
    """
    sim = Simulation(sc)
    res = sim.run(progress=progress)
    return write_run(res, out)
