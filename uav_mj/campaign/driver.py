"""Running a campaign: check the output folder, write the plan, fly what is left, table, report.

:func:`run_campaign` is the one driver: it plans (:mod:`uav_mj.campaign.plan`), hands the
flights to an executor (:mod:`uav_mj.campaign.executors`), writes every result to the journal
as it arrives (:mod:`uav_mj.campaign.journal`), and ends with the table and the report.
``--resume`` continues a folder whose plan is the same campaign.
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from uav_mj.campaign.executors import _run_pool, _run_ray, _run_serial, _Stop
from uav_mj.campaign.flight import flight_task
from uav_mj.campaign.journal import (
    JOURNAL,
    MANIFEST,
    TABLE,
    _atomic_path,
    _atomic_write,
    _Journal,
    _jsonable,
    read_journal,
    write_table,
)
from uav_mj.campaign.plan import load_campaign
from uav_mj.campaign.report import write_report
from uav_mj.campaign.schema import Campaign
from uav_mj.errors import ConfigError


@dataclass(frozen=True)
class CampaignResult:
    """What :func:`run_campaign` did."""

    out: Path
    total: int
    skipped: int
    ran: tuple[str, ...]
    ok: int
    crashed: int
    errors: int
    interrupted: bool
    wall_s: float
    #: Flights per minute over the flights flown this time (from the first submission).
    flights_per_min: float


def default_jobs() -> int:
    """CPUs this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - macOS, Windows
        return os.cpu_count() or 1


def _rows_of_record(out: Path) -> dict[str, dict[str, Any]]:
    """The finished rows: from the journal, or from ``results.parquet`` when that is newer.

    The parquet file is newer than the journal after every consolidation (same rows) and after
    a user deleted rows from it to fly them again; then the journal is rewritten to match, so
    that the rows deleted from the table stay deleted.
    """
    import pyarrow.parquet as pq

    rows = read_journal(out)
    table, journal = out / TABLE, out / JOURNAL
    if table.exists() and (
        not journal.exists() or table.stat().st_mtime_ns > journal.stat().st_mtime_ns
    ):
        kept = {r["flight_id"]: r for r in pq.read_table(table).to_pylist()}
        if set(kept) != set(rows):
            ordered = sorted(kept.values(), key=lambda r: r["index"])
            text = "".join(json.dumps(r, default=_jsonable) + "\n" for r in ordered)
            _atomic_write(journal, text)
            rows = kept
    return rows


def _prepare_out(c: Campaign, out: Path, resume: bool) -> set[str]:
    """Check the output folder against the campaign; returns the ids already done."""
    man_path = out / MANIFEST
    done_rows = _rows_of_record(out) if resume else read_journal(out)
    ids = [f.flight_id for f in c.flights]
    if done_rows and not resume:
        raise ConfigError(
            f"{out} already holds results of {len(done_rows)} flights: pass --resume to continue "
            "that campaign, or choose a new --out",
            key="--out",
        )
    if resume and man_path.exists():
        old = json.loads(man_path.read_text())
        if old.get("flights") != ids:
            changed = len(set(old.get("flights", [])) ^ set(ids))
            raise ConfigError(
                f"the campaign changed since {out} was started ({changed} flight ids differ): "
                "--resume continues the same campaign only; choose a new --out",
                source=c.source,
            )
    return {k for k, r in done_rows.items() if r.get("status") in ("ok", "crashed") and k in ids}


def _write_plan(c: Campaign, out: Path) -> None:
    from uav_mj.scenario import dump_scenario

    out.mkdir(parents=True, exist_ok=True)
    # every file whole or absent after a crash (a half campaign.json would stop --resume; a half
    # scenario.toml would never be rewritten, as existing ones are kept)
    _atomic_write(out / "campaign.toml", c.text)
    manifest = {
        "name": c.name,
        "description": c.description,
        "source": c.source,
        "base": str(c.base),
        "seed": c.seed,
        "axis_columns": list(c.axis_columns),
        "columns": list(c.columns),
        "success": dataclasses.asdict(c.success),
        "flights": [f.flight_id for f in c.flights],
    }
    _atomic_write(out / MANIFEST, json.dumps(manifest, indent=1) + "\n")
    for fl in c.flights:
        d = out / "flights" / fl.flight_id
        if not (d / "scenario.toml").exists():
            d.mkdir(parents=True, exist_ok=True)
            with _atomic_path(d / "scenario.toml", durable=False) as tmp:
                dump_scenario(fl.scenario, tmp)


def run_campaign(
    campaign: str | Path | Campaign,
    out: str | Path,
    *,
    jobs: int | None = None,
    executor: Literal["process", "ray", "serial"] = "process",
    address: str | None = None,
    resume: bool = False,
    save_runs: bool = False,
    quiet: bool = False,
    report: bool = True,
    max_flights: int | None = None,
) -> CampaignResult:
    """Validate every flight, then fly those not done yet; write the table (and the report).

    ``executor``: ``"process"`` (local pool of ``jobs`` workers, default the CPU count),
    ``"ray"`` (Ray tasks; a local Ray of ``jobs`` CPUs, or the cluster at ``address``) or
    ``"serial"`` (in this process: debugging). Ctrl-C records the flights in progress, writes
    the partial table and re-raises :class:`KeyboardInterrupt`. A second driver on the same
    ``out`` while this one runs is refused (a :class:`ConfigError`): two journals never mix.
    """
    from uav_mj.outputs import folder_lock

    with folder_lock(out):
        return _run_campaign(
            campaign,
            out,
            jobs=jobs,
            executor=executor,
            address=address,
            resume=resume,
            save_runs=save_runs,
            quiet=quiet,
            report=report,
            max_flights=max_flights,
        )


def _run_campaign(
    campaign: str | Path | Campaign,
    out: str | Path,
    *,
    jobs: int | None,
    executor: Literal["process", "ray", "serial"],
    address: str | None,
    resume: bool,
    save_runs: bool,
    quiet: bool,
    report: bool,
    max_flights: int | None,
) -> CampaignResult:
    c = (
        campaign
        if isinstance(campaign, Campaign)
        else load_campaign(campaign, max_flights=max_flights)
    )
    out = Path(out)
    if executor not in ("process", "ray", "serial"):
        raise ConfigError(
            f"unknown executor {executor!r}; expected process or ray", key="--executor"
        )
    if executor == "ray":
        try:
            import ray  # noqa: F401
        except ImportError:
            raise ConfigError(
                "--executor ray needs Ray: pip install 'uav-mj[ray]'", key="--executor"
            ) from None
    done = _prepare_out(c, out, resume)
    _write_plan(c, out)
    jobs = jobs or default_jobs()
    todo = [f for f in c.flights if f.flight_id not in done]
    tasks = [flight_task(c, f, out, save_runs) for f in todo]
    jobs = max(1, min(jobs, len(tasks))) if tasks else jobs
    counts = {"ok": 0, "crashed": 0, "error": 0}
    ran: list[str] = []
    bar = None
    if not quiet:
        from tqdm import tqdm

        print(
            f"campaign {c.name}: {len(c.flights)} flights, {len(done)} already done, "
            f"{len(tasks)} to fly "
            + (
                f"on the Ray cluster at {address}"
                if executor == "ray" and address
                else f"on {jobs} {'Ray CPUs' if executor == 'ray' else 'workers'}"
            ),
            file=sys.stderr,
        )
        bar = tqdm(total=len(tasks), unit="flight", dynamic_ncols=True, file=sys.stderr)
    journal = _Journal(out)

    def on_result(result: dict[str, Any]) -> None:
        row = result["row"]
        journal.write(result)
        counts[row["status"]] += 1
        ran.append(row["flight_id"])
        if bar is not None:
            bar.set_postfix_str(
                f"crashed {counts['crashed']}, errors {counts['error']}", refresh=False
            )
            bar.update(1)
        if row["status"] == "error" and not quiet:
            print(f"\nflight {row['flight_id']}: {row['error']}", file=sys.stderr)

    t0 = time.perf_counter()
    started: list[float] = []

    def on_start() -> None:
        # the workers are up: flights/min and the ETA count from here, not from their start-up
        if not started:
            started.append(time.perf_counter())
            if bar is not None:
                bar.reset(total=len(tasks))

    stop = _Stop()
    interrupted = False
    try:
        with stop:
            if not tasks:
                pass
            elif executor == "process":
                _run_pool(tasks, on_result, on_start, jobs, stop)
            elif executor == "ray":
                _run_ray(tasks, on_result, on_start, jobs, stop, address)
            else:
                _run_serial(tasks, on_result, on_start, jobs, stop)
    except KeyboardInterrupt:  # a third Ctrl-C, or one outside the main thread
        interrupted = True
    finally:
        journal.close()
        if bar is not None:
            bar.close()
        t_end = time.perf_counter()
        write_table(out, c.columns)
    interrupted = interrupted or stop.requests > 0
    wall = t_end - t0
    flown = t_end - (started[0] if started else t0)
    res = CampaignResult(
        out=out,
        total=len(c.flights),
        skipped=len(done),
        ran=tuple(ran),
        ok=counts["ok"],
        crashed=counts["crashed"],
        errors=counts["error"],
        interrupted=interrupted,
        wall_s=wall,
        flights_per_min=60.0 * len(ran) / flown if ran and flown > 0 else float("nan"),
    )
    if report:
        try:
            write_report(out)
        except Exception as exc:  # the table is what matters; a report bug must not hide it
            print(f"uav-mj: report failed: {type(exc).__name__}: {exc}", file=sys.stderr)
    if interrupted:
        raise KeyboardInterrupt(res)
    return res


def throughput(
    campaign_path: str | Path,
    jobs: int,
    *,
    max_flights: int | None = None,
    executor: Literal["process", "ray"] = "process",
) -> float:
    """Flights per minute of ``campaign_path`` on ``jobs`` workers (``scripts/bench.py``).

    Flies the campaign (or its first ``max_flights``) into a temporary folder, without report;
    the clock starts when the workers are up (their start-up, about a second, is not counted).
    """
    with tempfile.TemporaryDirectory(prefix="uav_mj_bench_") as tmp:
        r = run_campaign(
            campaign_path,
            Path(tmp) / "c",
            jobs=jobs,
            executor=executor,
            quiet=True,
            report=False,
            max_flights=max_flights,
        )
    return r.flights_per_min


def main_campaign(args: Any) -> int:
    """``uav-mj campaign``: 0 done, 1 some flights raised an error, 130 interrupted."""
    try:
        r = run_campaign(
            args.campaign,
            args.out,
            jobs=args.jobs,
            executor=args.executor,
            address=args.address,
            resume=args.resume,
            save_runs=args.save_runs,
            quiet=args.quiet,
            max_flights=getattr(args, "max_flights", None),
        )
    except KeyboardInterrupt as exc:
        r = exc.args[0] if exc.args and isinstance(exc.args[0], CampaignResult) else None
        if r is not None:
            print(
                f"interrupted: {r.skipped + len(r.ran)} of {r.total} flights in "
                f"{Path(r.out) / TABLE}; continue with --resume",
                file=sys.stderr,
            )
        return 130
    if not args.quiet:
        print(
            f"{r.total} flights ({r.skipped} from before): {r.ok} ok, {r.crashed} crashed, "
            f"{r.errors} errors; {r.flights_per_min:.1f} flights/min\n"
            f"  table  {r.out / TABLE}\n  report {r.out / 'report.md'}"
        )
    return 1 if r.errors else 0
