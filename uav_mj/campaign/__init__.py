"""Fault campaigns: many faulty flights of one base scenario, swept, flown in parallel, tabled.

A campaign file (TOML, documented in ``docs/campaigns.md``) names a base scenario and the axes to
sweep. :func:`load_campaign` expands it into a list of :class:`Flight`\\ s, each an ordinary,
fully resolved :class:`~uav_mj.scenario.Scenario`, and validates every one of them *before* any
flight starts: an unknown axis, a value out of range, an unknown controller or actuator is a
:class:`~uav_mj.errors.ConfigError` naming the campaign file and the axis (or ``[set]`` key,
variant, ``[fault]`` key) it came from.

:func:`run_campaign` flies them with one flight function, :func:`run_flight`, a pure function of a
plain-dict task, so the local process pool and Ray tasks produce the same rows for the same
campaign. Results are journalled as they come in and tabled at the end; every other file is
written beside its name and renamed over it (never half a file), and pool workers exit when the
driver dies.

One job per module, data flowing one way (``a ← b``: b imports a)::

    schema ← axes ← plan ← driver → executors → flight → schema
                           driver → journal ← report ← driver

* :mod:`~uav_mj.campaign.schema`: the campaign file's tables, the columns, Flight and Campaign
* :mod:`~uav_mj.campaign.axes`: one ``[axes]`` entry parsed, checked and drawn
* :mod:`~uav_mj.campaign.plan`: the planner, the pre-flight checks, :func:`load_campaign`
* :mod:`~uav_mj.campaign.flight`: the task dict and :func:`run_flight`, its result row
* :mod:`~uav_mj.campaign.journal`: the journal, the table, atomic file writes, the file names
* :mod:`~uav_mj.campaign.executors`: serial, process pool, Ray; worker start-up and watchdog
* :mod:`~uav_mj.campaign.driver`: :func:`run_campaign`, resume, the plan files, the CLI entry
* :mod:`~uav_mj.campaign.report`: ``report.md`` and its figures (``uav-mj report``)

Output folder::

    OUT/campaign.toml         copy of the campaign file
    OUT/campaign.json         manifest: name, base, flight ids, columns (resume checks it)
    OUT/results.jsonl         journal, one row per finished flight (latest line per id wins)
    OUT/results.jsonl.torn    bytes cut out of the journal after a crash (only then)
    OUT/results.parquet       the table, one row per flight, ordered by flight index
    OUT/flights/<id>/scenario.toml   every flight, written before the first one starts
    OUT/flights/<id>/...      trace.npz, metrics.json, model.xml with --save-runs; error.txt
    OUT/report.md, OUT/*.png  see :mod:`~uav_mj.campaign.report`

The names below are imported on first use, not here, so that pool workers (which import
:mod:`~uav_mj.campaign.executors` by path) and the report (which reads the results through
:mod:`~uav_mj.campaign.journal` alone) load only what they use.
"""

from __future__ import annotations

import importlib
from typing import Any

#: The public names, by the module of this package that defines each.
_EXPORTS = {
    "schema": (
        "DESCRIPTOR_COLUMNS",
        "FAULT_KEYS",
        "ID_COLUMNS",
        "METRIC_COLUMNS",
        "NONDETERMINISTIC_COLUMNS",
        "TIMING_COLUMNS",
        "WIND_KEYS",
        "AxisSpec",
        "Campaign",
        "CampaignHead",
        "FaultTemplate",
        "Flight",
        "ReportSpec",
        "SuccessSpec",
    ),
    "plan": ("load_campaign",),
    "flight": ("flight_task", "run_flight"),
    "journal": (
        "JOURNAL",
        "MANIFEST",
        "TABLE",
        "TORN",
        "read_journal",
        "read_table",
        "write_table",
    ),
    "driver": ("CampaignResult", "default_jobs", "main_campaign", "run_campaign", "throughput"),
}
_HOME = {name: module for module, names in _EXPORTS.items() for name in names}

__all__ = sorted(_HOME)


def __getattr__(name: str) -> Any:
    home = _HOME.get(name)
    if home is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{home}"), name)
    globals()[name] = value  # the next look-up does not come here
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_HOME})
