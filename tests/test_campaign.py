"""Fault campaigns: expansion and validation, the process pool, resume, crashes, Ray, the report.

Every campaign here is a small file written into tmp_path, on the shipped quad base
(campaigns/bases/quad_base.toml) shortened to 1.5 s flights with the PID, so the whole module
runs in well under a minute on two cores.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from uav_mj.campaign import (
    NONDETERMINISTIC_COLUMNS,
    load_campaign,
    read_journal,
    run_campaign,
    throughput,
    write_table,
)
from uav_mj.campaign import flight as campaign_flight
from uav_mj.campaign import journal as campaign_journal
from uav_mj.campaign.report import wilson, write_report
from uav_mj.errors import ConfigError

REPO = Path(__file__).resolve().parent.parent
BASE = REPO / "campaigns" / "bases" / "quad_base.toml"

HEAD = f"""
[campaign]
name = "t"
base = "{BASE}"
seed = 3

[set]
"sim.duration_s" = 1.5
"""

SIX = (
    HEAD
    + """
[fault]
type = "loss"
onset_s = 0.7

[axes]
"fault.actuator" = ["rotor1", "rotor2", "rotor3"]
"fault.severity" = [0.2, 0.4]
"sim.seed" = { random = "integers", low = 0, high = 99999, per_flight = true }
"""
)


def write(tmp: Path, text: str, name: str = "c.toml") -> Path:
    p = tmp / name
    p.write_text(textwrap.dedent(text))
    return p


def table(out: Path) -> list[dict]:
    return pq.read_table(out / "results.parquet").to_pylist()


def comparable(rows: list[dict]) -> list[dict]:
    """Rows without the columns that depend on the machine (wall time, host); NaN == NaN."""

    def same(v):
        return "NaN" if isinstance(v, float) and math.isnan(v) else v

    return [{k: same(v) for k, v in r.items() if k not in NONDETERMINISTIC_COLUMNS} for r in rows]


@pytest.fixture(scope="module")
def six(tmp_path_factory) -> tuple[Path, Path]:
    """The 6-flight campaign, flown once on a 2-worker pool (campaign file, output folder)."""
    tmp = tmp_path_factory.mktemp("six")
    path = write(tmp, SIX)
    out = tmp / "out"
    r = run_campaign(path, out, jobs=2, quiet=True)
    assert (r.total, r.ok, r.crashed, r.errors) == (6, 6, 0, 0)
    return path, out


# --- running ----------------------------------------------------------------------------------


@pytest.mark.integration
def test_six_flights_six_rows_and_a_report(six):
    path, out = six
    rows = table(out)
    assert len(rows) == 6
    assert [r["index"] for r in rows] == list(range(6))
    c = load_campaign(path)
    assert [r["flight_id"] for r in rows] == [f.flight_id for f in c.flights]
    for col in (
        "fault.actuator",
        "fault.severity",
        "sim.seed",
        "rmse_before_m",
        "rmse_after_m",
        "max_tilt_deg",
        "recovery_time_s",
        "crashed",
        "detection_time_s",
        "isolation_correct",
        "false_alarm_count",
        "beta_error",
        "wall_s",
    ):
        assert col in rows[0], col
    r0 = rows[0]
    assert (r0["fault.actuator"], r0["fault.severity"]) == ("rotor1", 0.2)
    assert r0["fault_type"] == "loss" and r0["fault_onset_s"] == 0.7 and r0["severity"] == 0.2
    assert all(r["status"] == "ok" and r["crashed"] is False for r in rows)
    # a 40 % loss hurts more than a 20 % one on the same rotor (same PID)
    by = {(r["fault.actuator"], r["fault.severity"]): r for r in rows}
    for rotor in ("rotor1", "rotor2", "rotor3"):
        assert by[rotor, 0.4]["rmse_after_m"] > by[rotor, 0.2]["rmse_after_m"]
        assert by[rotor, 0.2]["rmse_before_m"] < 0.01  # hovering within a cm before the fault
    # no observer bank: its columns are empty, not missing
    assert all(r["detection_time_s"] is None and r["beta_error"] is None for r in rows)
    assert len({r["seed"] for r in rows}) == 6  # a noise seed per flight
    # every flight is an ordinary scenario file, written whether or not runs are saved
    for r in rows:
        folder = out / "flights" / r["flight_id"]
        assert (folder / "scenario.toml").exists()
        assert not (folder / "trace.npz").exists()
    report = (out / "report.md").read_text()
    assert "## Ranking" in report and "`pid`" in report
    assert (out / "success_vs_severity.png").exists() and (out / "rmse_box.png").exists()
    # the observer plots are skipped with a note
    assert "Skipped: no detection times" in report and "Skipped: no isolation" in report
    assert not (out / "detection_time.png").exists()


@pytest.mark.integration
def test_saved_flight_replays_identically(six):
    """flights/<id>/scenario.toml flown alone gives the row's numbers exactly (determinism)."""
    from uav_mj.metrics import compute_metrics
    from uav_mj.scenario import load_scenario
    from uav_mj.simulation import Simulation

    _, out = six
    row = table(out)[3]
    sc = load_scenario(out / "flights" / row["flight_id"] / "scenario.toml")
    m = compute_metrics(Simulation(sc).run())
    assert m["rmse_pos_m"] == row["rmse_pos_m"]
    assert m["max_tilt_deg"] == row["max_tilt_deg"]
    assert m["faults"][0]["rmse_after_m"] == row["rmse_after_m"]


@pytest.mark.integration
def test_resume_after_deleting_two_rows_reruns_only_those(six, tmp_path):
    path, first = six
    out = tmp_path / "out"
    shutil.copytree(first, out)
    lines = (out / "results.jsonl").read_text().splitlines()
    deleted = {json.loads(lines[1])["flight_id"], json.loads(lines[4])["flight_id"]}
    kept = [ln for i, ln in enumerate(lines) if i not in (1, 4)]
    (out / "results.jsonl").write_text("\n".join(kept) + "\n")

    with pytest.raises(ConfigError, match=r"already holds results.*--resume"):
        run_campaign(path, out, jobs=2, quiet=True)
    r = run_campaign(path, out, jobs=2, quiet=True, resume=True)
    assert r.skipped == 4
    assert set(r.ran) == deleted
    journal = (out / "results.jsonl").read_text().splitlines()
    assert len(journal) == 6
    assert {json.loads(ln)["flight_id"] for ln in journal[4:]} == deleted
    rows = table(out)
    assert len(rows) == 6
    assert comparable(rows) == comparable(table(first))  # the reflown rows are identical

    r = run_campaign(path, out, jobs=2, quiet=True, resume=True)  # nothing left to do
    assert r.ran == () and r.skipped == 6

    # a different campaign cannot resume into this folder
    path.write_text(path.read_text().replace("[0.2, 0.4]", "[0.2, 0.5]"))
    with pytest.raises(ConfigError, match="campaign changed"):
        run_campaign(path, out, jobs=2, quiet=True, resume=True)
    path.write_text(path.read_text().replace("[0.2, 0.5]", "[0.2, 0.4]"))


@pytest.mark.integration
def test_resume_after_deleting_two_rows_from_the_parquet_table(six, tmp_path):
    import pyarrow as pa

    path, first = six
    out = tmp_path / "out"
    shutil.copytree(first, out)
    rows = table(out)
    deleted = {rows[0]["flight_id"], rows[5]["flight_id"]}
    t = pq.read_table(out / "results.parquet")
    keep = pa.array([r["flight_id"] not in deleted for r in rows])
    pq.write_table(t.filter(keep), out / "results.parquet")

    r = run_campaign(path, out, jobs=2, quiet=True, resume=True, report=False)
    assert set(r.ran) == deleted and r.skipped == 4
    assert comparable(table(out)) == comparable(rows)


@pytest.mark.integration
def test_diverging_and_crashing_flights_are_rows_and_the_campaign_goes_on(tmp_path):
    from uav_mj.cli import main

    path = write(
        tmp_path,
        HEAD
        + """
        [axes]
        # flight 0 flies; flight 1 spins at 1e5 rad/s (numerical blow-up); flight 2 has absurd
        # attitude and rate gains and flips over
        "initial.omega_b" = { values = [[0, 0, 0], [1e5, 0, 0], [0, 0, 0]], zip = "g" }
        "controller.gains.kp_att" = { values = [[8, 8, 4], [8, 8, 4], [1e4, 1e4, 1e4]], zip = "g" }
        "controller.gains.kp_rate" = { zip = "g", values = [
            [30, 30, 15], [30, 30, 15], [1e6, 1e6, 1e6]] }
        "controller.gains.max_rate" = { values = [6.0, 6.0, 1e6], zip = "g" }
        """,
    )
    out = tmp_path / "out"
    assert main(["campaign", str(path), "--out", str(out), "--jobs", "2", "--quiet"]) == 0
    rows = table(out)
    assert [r["status"] for r in rows] == ["ok", "crashed", "crashed"]
    assert rows[0]["crashed"] is False and rows[0]["success"] is True
    assert rows[1]["crashed"] is True and rows[1]["diverged"] is True
    assert rows[1]["crash_reason"].startswith("diverged: velocity beyond")
    assert rows[1]["success"] is False
    assert rows[2]["crashed"] is True and rows[2]["diverged"] is False
    assert rows[2]["crash_reason"].startswith("flipped: tilt")
    report = (out / "report.md").read_text()
    assert "2 flights crashed" in report and "diverged: velocity beyond" in report
    assert main(["report", str(out)]) == 0


@pytest.mark.integration
def test_exception_inside_a_flight_is_an_error_row_and_resume_retries_it(tmp_path, monkeypatch):
    from uav_mj import simulation

    path = write(tmp_path, HEAD + '[axes]\n"sim.seed" = [1, 2, 3]\n')
    out = tmp_path / "out"
    real_run = simulation.Simulation.run

    def flaky(self, **kw):
        if self.sc.sim.seed == 2:
            raise RuntimeError("controller bug")
        return real_run(self, **kw)

    monkeypatch.setattr(simulation.Simulation, "run", flaky)
    r = run_campaign(path, out, executor="serial", quiet=True, report=False)
    assert (r.ok, r.errors) == (2, 1)
    rows = table(out)
    assert [r["status"] for r in rows] == ["ok", "error", "ok"]
    assert rows[1]["error"] == "RuntimeError: controller bug" and rows[1]["crashed"] is None
    assert "controller bug" in (out / "flights" / rows[1]["flight_id"] / "error.txt").read_text()

    monkeypatch.setattr(simulation.Simulation, "run", real_run)
    r = run_campaign(path, out, executor="serial", quiet=True, resume=True)
    assert r.ran == (rows[1]["flight_id"],)  # only the failed flight is flown again
    assert [r["status"] for r in table(out)] == ["ok", "ok", "ok"]


@pytest.mark.integration
def test_ctrl_c_leaves_a_valid_partial_table(tmp_path, monkeypatch):
    """Ctrl-C (SIGINT to the driver) after two rows: the flights in progress are recorded,
    no result is lost, the table and report are written, and --resume flies the rest."""
    path = write(tmp_path, HEAD + '[axes]\n"sim.seed" = [1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12]\n')
    out = tmp_path / "out"
    real_write = campaign_journal._Journal.write
    written = []

    def write_then_interrupt(self, result):
        real_write(self, result)
        written.append(result["row"]["flight_id"])
        if len(written) == 2:
            os.kill(os.getpid(), signal.SIGINT)

    monkeypatch.setattr(campaign_journal._Journal, "write", write_then_interrupt)
    with pytest.raises(KeyboardInterrupt) as info:
        run_campaign(path, out, jobs=2, quiet=True)
    r = info.value.args[0]
    rows = table(out)
    assert r.interrupted and len(rows) == len(written) == len(r.ran)
    assert 2 <= len(rows) <= 2 + 2 * 2  # the two rows + at most the window in progress
    assert all(row["status"] == "ok" for row in rows)
    assert "partial" in (out / "report.md").read_text()

    monkeypatch.setattr(campaign_journal._Journal, "write", real_write)
    r = run_campaign(path, out, jobs=2, quiet=True, resume=True, report=False)
    assert len(r.ran) == 12 - len(rows) and len(table(out)) == 12
    assert len(read_journal(out)) == 12


def test_torn_last_journal_line_is_ignored(tmp_path):
    (tmp_path / "results.jsonl").write_text(
        '{"flight_id": "0000-a", "index": 0, "status": "ok"}\n{"flight_id": "0001-b", "ind'
    )
    assert list(read_journal(tmp_path)) == ["0000-a"]
    assert write_table(tmp_path) == 1


# --- the campaign file ------------------------------------------------------------------------


def test_expansion_zip_variants_and_convenience_axes(tmp_path):
    path = write(
        tmp_path,
        HEAD
        + """
        [fault]
        actuator = "rotor2"
        onset_s = 0.5
        ramp_s = 0.4

        [axes]
        "fault.type" = { values = ["loss", "bias", "failure", "none"], zip = "f" }
        "fault.severity" = { values = [0.3, 0.5, 1.0, 0.0], zip = "f" }
        "fault.profile" = { values = ["ramp", "step", "step", "step"], zip = "f" }
        "wind.speed" = [0.0, 2.0]
        "wind.direction_deg" = [90.0]

        [[variants]]
        label = "soft"
        "controller.gains.kp_att" = [4.0, 4.0, 2.0]

        [[variants]]
        label = "stiff"
        controller.gains.kp_att = [12.0, 12.0, 6.0]
        """,
    )
    c = load_campaign(path)
    assert len(c.flights) == 4 * 2 * 2
    f = c.flights
    # variants vary fastest, then the axes right to left (file order, last fastest)
    assert [x.params["variant"] for x in f[:4]] == ["soft", "stiff", "soft", "stiff"]
    assert list(f[0].scenario.controller.gains["kp_att"]) == [4.0, 4.0, 2.0]
    assert list(f[1].scenario.controller.gains["kp_att"]) == [12.0, 12.0, 6.0]
    ramp = f[0].scenario.faults[0]
    assert (ramp.type, ramp.profile.kind, ramp.profile.duration, ramp.profile.value) == (
        "loss",
        "ramp",
        0.4,
        0.3,
    )
    assert f[0].scenario.wind.mean_w == (0.0, 0.0, 0.0)
    assert f[2].scenario.wind.mean_w[1] == pytest.approx(2.0)  # 2 m/s towards +y
    bias, fail, none = f[4].scenario.faults[0], f[8].scenario.faults[0], f[12].scenario.faults
    assert (bias.type, bias.profile.kind, bias.profile.value) == ("bias", "step", 0.5)
    assert (fail.type, fail.t0, f[8].params["severity"]) == ("failure", 0.5, 1.0)
    assert none == () and f[12].params["fault_type"] == "none"
    assert c.axis_columns == (
        "fault.type",
        "fault.severity",
        "fault.profile",
        "wind.speed",
        "wind.direction_deg",
        "controller.gains.kp_att",
    )
    # ids: index + hash of the scenario; the same file gives the same ids
    assert [x.flight_id for x in load_campaign(path).flights] == [x.flight_id for x in f]
    assert f[0].flight_id.startswith("0000-") and f[0].flight_id[5:] != f[1].flight_id[5:]


def test_random_draws_are_reproducible_and_per_axis(tmp_path):
    text = (
        HEAD
        + """
        [fault]
        actuator = "rotor1"
        [axes]
        "fault.onset_s" = { random = "uniform", low = 0.2, high = 1.2, n = 3, decimals = 3 }
        "sim.seed" = { random = "integers", low = 0, high = 1000, per_flight = true }
        """
    )
    c1 = load_campaign(write(tmp_path, text, "a.toml"))
    c2 = load_campaign(write(tmp_path, text, "b.toml"))
    onsets = [f.params["fault.onset_s"] for f in c1.flights]
    assert onsets == [f.params["fault.onset_s"] for f in c2.flights]
    assert all(0.2 <= x <= 1.2 and round(x, 3) == x for x in onsets)
    assert len(set(onsets)) == 3
    seeds = [f.scenario.sim.seed for f in c1.flights]
    assert len(set(seeds)) == 3 and all(0 <= s <= 1000 for s in seeds)
    other = load_campaign(write(tmp_path, text.replace("seed = 3", "seed = 4"), "c.toml"))
    assert [f.params["fault.onset_s"] for f in other.flights] != onsets
    # one random stream per axis: adding an axis does not move the others' draws
    more = (
        text
        + '"controller.gains.max_tilt_deg" = { random = "uniform", low = 20, high = 30, n = 1 }\n'
    )
    c3 = load_campaign(write(tmp_path, more, "d.toml"))
    assert [f.params["fault.onset_s"] for f in c3.flights] == onsets


BAD = {
    "unknown top-level key": ("[axis]\nx = 1\n", r"\[axis\] unknown key 'axis'"),
    "unknown axis": (
        '[axes]\n"controller.gainz.kp" = [1, 2]\n',
        r'\[axes\."controller\.gainz\.kp"\] unknown scenario key',
    ),
    "unknown gain": (
        '[axes]\n"controller.gains.kp_ratez" = [1, 2]\n',
        r"\[axes\.\"controller\.gains\.kp_ratez\"\] flight 0 .*unknown key 'kp_ratez'",
    ),
    "bad range": (
        '[fault]\nactuator = "rotor1"\nonset_s = 0.5\n'
        '[axes]\n"fault.severity" = { random = "uniform", low = 0.6, high = 0.1, n = 3 }\n',
        r"bad range: low = 0.6 must be < high = 0.1",
    ),
    "severity out of range": (
        '[fault]\nactuator = "rotor1"\nonset_s = 0.5\n[axes]\n"fault.severity" = [0.2, 1.5]\n',
        r'\[axes\."fault\.severity"\] flight 1 .*ρ in \[0, 1\], got 1.5',
    ),
    "negative gain": (
        '[axes]\n"controller.gains.kp_rate" = [[1, 1, 1], [-1, 1, 1]]\n',
        r"flight 1 .*expected a value ≥ 0, got -1.0",
    ),
    "unknown actuator": (
        '[fault]\nonset_s = 0.5\n[axes]\n"fault.actuator" = ["rotor1", "rotor9"]\n',
        r"unknown actuator 'rotor9'; this airframe has rotor1, rotor2, rotor3, rotor4",
    ),
    "unknown controller": (
        '[axes]\n"controller.name" = ["pid", "nosuch"]\n',
        r'\[axes\."controller\.name"\] flight 1 .*unknown controller \'nosuch\'',
    ),
    "fault after the flight": (
        '[axes]\n"fault.actuator" = ["rotor1"]\n',
        r"\[fault\.onset_s\] .*starts at 5 s, after the flight ends",
    ),
    "zip lengths": (
        '[axes]\n"sim.seed" = { values = [1], zip = "a" }\n'
        '"controller.rate_hz" = { values = [1000, 500], zip = "a" }\n',
        r"zipped axes need the same number of values",
    ),
    "scalar axis": ('[axes]\n"sim.seed" = 3\n', r"belongs in \[set\]"),
    "random without n": (
        '[axes]\n"sim.seed" = { random = "integers", low = 0, high = 9 }\n',
        r"needs n = <draws>.*or per_flight",
    ),
    "unknown fault key": ('[axes]\n"fault.severty" = [0.1]\n', r"unknown fault key"),
    "rate not a divisor": (
        '[axes]\n"controller.rate_hz" = [1000, 300]\n',
        r"flight 1 .*must be the physics rate 1000 Hz divided by an integer",
    ),
    "swept and set": ('[axes]\n"sim.duration_s" = [1, 2]\n', r"both swept and set"),
}


@pytest.mark.parametrize("case", list(BAD), ids=list(BAD))
def test_campaign_validation_errors_come_before_any_flight(tmp_path, case):
    body, pattern = BAD[case]
    path = write(tmp_path, HEAD + body)
    out = tmp_path / "out"
    with pytest.raises(ConfigError, match=pattern) as info:
        run_campaign(path, out, jobs=1, quiet=True)
    assert str(path) in str(info.value)  # names the file
    assert not out.exists()  # nothing flown, nothing written


def test_missing_base_and_campaign_table(tmp_path):
    with pytest.raises(ConfigError, match=r"\[campaign.base\] base scenario not found"):
        load_campaign(write(tmp_path, '[campaign]\nbase = "nope.toml"\n'))
    with pytest.raises(ConfigError, match=r"\[campaign\] missing required key"):
        load_campaign(write(tmp_path, '[axes]\n"sim.seed" = [1]\n'))


def test_shipped_campaigns_plan():
    quad = load_campaign(REPO / "campaigns" / "quad_loss_sweep.toml", validate=False)
    hexa = load_campaign(REPO / "campaigns" / "hex_failure_sweep.toml", validate=False)
    assert len(quad.flights) == 4 * 6 * 3 * 5
    assert len(hexa.flights) == 6 * 3 * 3 * 3
    assert {f.params["variant"] for f in quad.flights} == {
        "rgftsmc/oracle",
        "rgftsmc/bounds",
        "rgftsmc/estimated",
        "ftsmc",
        "pid",
    }
    assert {f.params["severity"] for f in hexa.flights} == {0.3, 0.6, 1.0}
    assert len(load_campaign(REPO / "campaigns" / "bench_small.toml").flights) == 64
    # the shipped files either validate fully or name the controller that is not there yet
    for c in ("quad_loss_sweep.toml", "hex_failure_sweep.toml"):
        try:
            load_campaign(REPO / "campaigns" / c)
        except ConfigError as exc:
            assert "controller.name" in str(exc) and "cannot be loaded" in str(exc)


# --- report -----------------------------------------------------------------------------------


def test_report_with_observer_columns(tmp_path):
    """Detection-time and isolation plots, from rows as an observer bank would fill them."""
    rows = []
    for i in range(24):
        actuator = f"rotor{i % 4 + 1}"
        right = i % 5 != 0
        rows.append(
            {
                "flight_id": f"{i:04d}-x",
                "index": i,
                "status": "crashed" if i == 7 else "ok",
                "crashed": i == 7,
                "crash_reason": "flipped: tilt 120° > 90°" if i == 7 else None,
                "success": i != 7,
                "variant": "a" if i % 2 else "b",
                "controller": "pid",
                "observer": "ekf_bank",
                "fault_actuator": actuator,
                "fault_type": "loss" if i % 3 else "failure",
                "fault_profile": "step",
                "severity": 1.0 if i % 3 == 0 else 0.2 * (1 + i % 3),
                "rmse_before_m": 0.01,
                "rmse_after_m": 0.05 + 0.01 * i,
                "rmse_pos_m": 0.04,
                "max_tilt_deg": 5.0,
                "recovery_time_s": float("nan") if i % 4 == 0 else 1.0,
                "detection_time_s": 0.1 + 0.01 * i,
                "isolation_correct": right,
                "isolated_actuator": actuator if right else "none",
                "diagnosed_class": "failure" if i % 3 == 0 else "gain fault",
                "false_alarm_count": i % 2,
                "beta_error": 0.02,
            }
        )
    (tmp_path / "results.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    path = write_report(tmp_path)
    md = path.read_text()
    for png in ("success_vs_severity", "rmse_box", "detection_time", "isolation_confusion"):
        assert (tmp_path / f"{png}.png").exists(), png
        assert f"({png}.png)" in md
    assert "| rotor1 |" in md and "Skipped" not in md
    # the ranking reads the table: variant a has 11 of 12 successes (flight 7 crashed)
    a = next(line for line in md.splitlines() if line.startswith("| 2 | `a`"))
    assert "| 12 | 92 % (" in a


def test_isolation_read_from_the_trace():
    """Without an isolation metric, the end of the trace says what the bank blamed."""
    import numpy as np

    names = ["rotor1", "rotor2", "rotor3", "rotor4"]
    no_bank = {"fault_class": np.full((5, 4), -1), "est_gain": np.full((5, 4), np.nan)}
    assert campaign_flight._trace_isolation(no_bank, names, 2) == (None, None)
    fc = np.zeros((5, 4), dtype=np.int8)
    fc[-1] = [0, 1, 2, 0]
    est = np.ones((5, 4))
    est[-1] = [1.0, 0.6, 0.0, 1.0]
    assert campaign_flight._trace_isolation({"fault_class": fc, "est_gain": est}, names, 2) == (
        "rotor3",
        "failure",
    )
    fc[-1] = 0
    assert campaign_flight._trace_isolation({"fault_class": fc, "est_gain": est}, names, 2) == (
        "none",
        "healthy",
    )


def test_the_report_reads_the_results_through_the_journal_alone():
    """Data flow one way: the journal imports nothing of the report, and the report imports the
    journal alone (never the driver, which imports the report)."""
    code = textwrap.dedent(
        """
        import sys
        import uav_mj.campaign.journal
        assert "uav_mj.campaign.report" not in sys.modules
        import uav_mj.campaign.report
        loaded = {m for m in sys.modules if m.startswith("uav_mj.campaign")}
        assert loaded == {"uav_mj.campaign", "uav_mj.campaign.journal",
                          "uav_mj.campaign.report"}, loaded
        """
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd=REPO)


def test_wilson_interval():
    lo, hi = wilson(0, 10)
    assert lo == 0.0 and 0.25 < hi < 0.35
    lo, hi = wilson(10, 10)
    assert hi == 1.0 and 0.65 < lo < 0.75
    assert all(math.isnan(x) for x in wilson(0, 0))


# --- executors --------------------------------------------------------------------------------


@pytest.mark.integration
def test_throughput_counts_flights_per_minute(tmp_path):
    path = write(tmp_path, SIX)
    fpm = throughput(path, 1, max_flights=2)
    assert 1.0 < fpm < 1e5


@pytest.mark.ray
@pytest.mark.integration
def test_ray_gives_the_same_table_as_the_pool(six, tmp_path):
    pytest.importorskip("ray")
    path, pool_out = six
    out = tmp_path / "ray"
    r = run_campaign(path, out, jobs=2, executor="ray", quiet=True, report=False)
    assert (r.ok, r.errors) == (6, 0)
    assert comparable(table(out)) == comparable(table(pool_out))


def test_report_diagnosis_per_severity(tmp_path):
    """The per-severity diagnosis table counts what the rows say: isolation, missed, not
    isolated, wrong isolations, false alarms per flight-hour (healthy flights' rate), latest
    detection median / max (a missed fault shown as such, a healthy flight as no fault)."""

    def row(i, sev, *, det, iso=True, missed=0, not_iso=0, wrong=0, fa=0, status="ok"):
        return {
            "flight_id": f"{i:04d}-x", "index": i, "status": status,
            "crashed": status == "crashed", "success": status == "ok", "variant": "joint",
            "controller": "pid", "observer": "joint_ekf", "fault_actuator": "rotor1",
            "fault_type": "loss", "fault_profile": "step", "severity": sev,
            "duration_s": 1800.0, "rmse_after_m": 0.01, "rmse_pos_m": 0.01,
            "max_tilt_deg": 1.0, "final_pos_err_m": 0.01 * (i + 1),
            "detection_time_s": det, "detection_time_max_s": det,
            "isolation_correct": iso, "faults_all_isolated": iso and det is not None,
            "beta_error": 0.01, "beta_error_max": 0.01 if det is not None else None,
            "missed_detection_count": missed, "not_isolated_count": not_iso,
            "wrong_isolation_count": wrong, "false_alarm_count": fa,
        }

    rows = [
        row(0, 0.0, det=None, iso=False, fa=1),  # healthy, one false alarm in 0.5 h
        row(1, 0.0, det=None, iso=False),
        row(2, 0.2, det=0.05),
        row(3, 0.2, det=0.15, iso=False, wrong=1),
        row(4, 0.2, det=2.0),
        row(5, 0.1, det=None, iso=False, missed=2),
    ]
    (tmp_path / "results.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    md = write_report(tmp_path).read_text()
    sec = md.split("## Diagnosis per severity", 1)[1].split("\n## ", 1)[0]
    lines = {ln.split(" | ")[0].strip("| "): ln.split(" | ") for ln in sec.splitlines()
             if ln.startswith("| loss")}
    # columns: case, flights, all isolated, flagged ≤ 1 s, detection, β̂, missed, not isolated,
    # wrong, false alarms, per flight-hour, final error, crashed
    h = lines["loss 0.00"]
    assert h[1:4] == ["2", "0/2", "0/2"] and h[4] == "—" and h[9:11] == ["1", "1.0"]
    s2 = lines["loss 0.20"]
    assert s2[1:4] == ["3", "2/3", "2/3"] and s2[4] == "0.150 / 2.000" and s2[8] == "1"
    s1 = lines["loss 0.10"]
    assert s1[4] == "missed" and s1[6] == "2"
