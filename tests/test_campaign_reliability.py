"""Campaign crash safety: a journal torn at any byte, atomic table and plan files, and pool
workers that exit when their driver is killed (issue 13, classes 1 and 7).

The flights are the 1.5 s PID flights of ``tests/test_campaign.py`` (about 0.03 s of wall time
each once the kernels are compiled): what these tests pay for is process start-up, so the
resume cases fly serially in this process and only the CLI case and the SIGKILL case start pools.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from uav_mj.campaign import JOURNAL, TABLE, load_campaign, read_journal, run_campaign, write_table
from uav_mj.campaign import driver as campaign_driver
from uav_mj.campaign import journal as campaign_journal

REPO = Path(__file__).resolve().parent.parent
BASE = REPO / "campaigns" / "bases" / "quad_base.toml"

FOUR = f"""
[campaign]
name = "crash"
base = "{BASE}"
seed = 3

[set]
"sim.duration_s" = 1.5

[axes]
"sim.seed" = [11, 12, 13, 14]
"""

TORN = JOURNAL + ".torn"


def write(tmp: Path, text: str, name: str = "c.toml") -> Path:
    p = tmp / name
    p.write_text(textwrap.dedent(text))
    return p


def table_ids(out: Path) -> list[str]:
    return [r["flight_id"] for r in pq.read_table(out / TABLE).to_pylist()]


def journal_ids(out: Path) -> list[str]:
    """Flight ids of the journal's lines, asserting that every line is a complete JSON row."""
    data = (out / JOURNAL).read_bytes()
    assert data == b"" or data.endswith(b"\n"), "the journal must end on a clean line"
    return [json.loads(line)["flight_id"] for line in data.splitlines() if line.strip()]


@pytest.fixture(scope="module")
def four(tmp_path_factory) -> tuple[Path, Path, list[str]]:
    """The 4-flight campaign flown once (campaign file, output folder, planned flight ids)."""
    tmp = tmp_path_factory.mktemp("four")
    path = write(tmp, FOUR)
    out = tmp / "out"
    r = run_campaign(path, out, executor="serial", quiet=True, report=False)
    assert (r.total, r.ok) == (4, 4)
    return path, out, [f.flight_id for f in load_campaign(path).flights]


def crashed_copy(four, tmp_path: Path) -> tuple[Path, Path, list[str], bytes]:
    """A copy of the flown folder as a crash leaves it: no table (it is written at the end)."""
    path, first, ids = four
    out = tmp_path / "out"
    shutil.copytree(first, out)
    (out / TABLE).unlink()
    return path, out, ids, (out / JOURNAL).read_bytes()


# --- a torn journal ---------------------------------------------------------------------------


@pytest.mark.integration
def test_cli_resume_after_a_torn_journal_flies_each_lost_flight_once(four, tmp_path, capsys):
    """The reported failure: the driver was killed while writing row 3 of 4. ``--resume`` must
    fly rows 3 and 4 once each, rebuild the table, keep the cut bytes, and stay resumable."""
    from uav_mj.cli import main

    path, out, ids, data = crashed_copy(four, tmp_path)
    lines = data.splitlines(keepends=True)
    cut = len(b"".join(lines[:2])) + len(lines[2]) // 2
    (out / JOURNAL).write_bytes(data[:cut])

    rc = main(["campaign", str(path), "--out", str(out), "--jobs", "2", "--resume", "--quiet"])
    assert rc == 0, capsys.readouterr().err
    assert "line 3" in capsys.readouterr().err  # the torn line is named, once, not fatal
    assert sorted(journal_ids(out)) == sorted(ids)  # every flight exactly once
    assert table_ids(out) == ids
    assert (out / TORN).read_bytes() == data[len(b"".join(lines[:2])) : cut] + b"\n"

    assert main(["report", str(out)]) == 0
    assert "flights: 4 of 4 in the table" in (out / "report.md").read_text()
    before = (out / JOURNAL).read_bytes()
    r = run_campaign(path, out, jobs=2, quiet=True, resume=True, report=False)
    assert (r.ran, r.skipped) == ((), 4)  # a second resume is a no-op
    assert (out / JOURNAL).read_bytes() == before


def _cuts(data: bytes) -> dict[str, int]:
    first = data.index(b"\n")
    third = len(b"".join(data.splitlines(keepends=True)[:2]))
    return {
        "empty": 0,
        "inside-first-line": 7,
        "first-line-less-its-last-brace": first - 1,
        "first-line-without-newline": first,
        "right-after-first-newline": first + 1,
        "inside-third-line": third + 100,
        "last-newline-missing": len(data) - 1,
        "whole-journal": len(data),
    }


@pytest.mark.integration
@pytest.mark.parametrize("where", list(_cuts(b"x\n" * 4)))
def test_resume_recovers_from_a_journal_cut_at_any_byte(four, tmp_path, where):
    path, out, ids, data = crashed_copy(four, tmp_path)
    cut = _cuts(data)[where]
    kept = data[:cut]
    (out / JOURNAL).write_bytes(kept)
    # complete rows in what is left: each line of a JSON object parses only when whole
    complete = []
    for line in kept.split(b"\n"):
        with contextlib.suppress(ValueError):
            complete.append(json.loads(line)["flight_id"])

    r = run_campaign(path, out, executor="serial", quiet=True, resume=True, report=False)
    assert r.skipped == len(complete)
    assert sorted(r.ran) == sorted(set(ids) - set(complete))
    assert sorted(journal_ids(out)) == sorted(ids)
    assert table_ids(out) == ids
    torn = kept[kept.rfind(b"\n") + 1 :] if not kept.endswith(b"\n") else b""
    if torn and not torn.endswith(b"}"):
        assert (out / TORN).read_bytes() == torn + b"\n"  # cut, and kept aside
    else:
        assert not (out / TORN).exists()  # nothing was cut
    r = run_campaign(path, out, executor="serial", quiet=True, resume=True, report=False)
    assert (r.ran, r.skipped) == ((), 4)


@pytest.mark.integration
def test_corrupt_interior_line_is_reported_and_its_flight_flown_again(four, tmp_path, capsys):
    from uav_mj.campaign.report import write_report

    path, out, ids, data = crashed_copy(four, tmp_path)
    lines = data.splitlines(keepends=True)
    lines[1] = b'{"flight_id": "0001-garbage", "ind\x00\x00\n'
    (out / JOURNAL).write_bytes(b"".join(lines))

    assert set(read_journal(out)) == {ids[0], ids[2], ids[3]}
    err = capsys.readouterr().err
    assert f"{out / JOURNAL}: line 2" in err
    write_report(out)  # the report reads past it too
    r = run_campaign(path, out, executor="serial", quiet=True, resume=True, report=False)
    assert r.ran == (ids[1],)
    assert sorted(journal_ids(out)) == sorted(ids)  # the bad line moved out of the journal
    assert (out / TORN).read_bytes() == lines[1]
    assert table_ids(out) == ids


@pytest.mark.integration
def test_a_journal_broken_by_the_old_append_is_recovered(four, tmp_path):
    """The old driver appended the next row onto a torn fragment: one line holding a half row
    and a whole row. The whole row is kept; only the torn one is flown again."""
    path, out, ids, data = crashed_copy(four, tmp_path)
    lines = data.splitlines(keepends=True)
    glued = lines[2][: len(lines[2]) // 2] + lines[3]
    (out / JOURNAL).write_bytes(b"".join([lines[0], lines[1], glued]))

    assert set(read_journal(out)) == {ids[0], ids[1], ids[3]}
    r = run_campaign(path, out, executor="serial", quiet=True, resume=True, report=False)
    assert r.ran == (ids[2],)
    assert sorted(journal_ids(out)) == sorted(ids)
    assert table_ids(out) == ids


def test_a_failed_journal_write_leaves_no_half_line(tmp_path, monkeypatch):
    """A write that fails part-way (disk full) is undone, so the next row starts a clean line."""
    row = {"flight_id": "0000-a", "index": 0, "status": "ok"}
    j = campaign_journal._Journal(tmp_path)
    j.write({"row": row, "files": {}})
    real_write = os.write

    def half_then_fail(fd: int, data: bytes) -> int:
        real_write(fd, bytes(data)[: len(data) // 2])
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(campaign_journal.os, "write", half_then_fail)
    with pytest.raises(OSError, match="No space"):
        j.write({"row": {**row, "flight_id": "0001-b", "index": 1}, "files": {}})
    monkeypatch.setattr(campaign_journal.os, "write", real_write)
    j.write({"row": {**row, "flight_id": "0002-c", "index": 2}, "files": {}})
    j.close()
    assert journal_ids(tmp_path) == ["0000-a", "0002-c"]


# --- atomic table and plan --------------------------------------------------------------------


def test_a_failed_table_write_keeps_the_old_table(tmp_path, monkeypatch):
    (tmp_path / JOURNAL).write_text(
        '{"flight_id": "0000-a", "index": 0, "status": "ok"}\n'
        '{"flight_id": "0001-b", "index": 1, "status": "ok"}\n'
    )
    assert write_table(tmp_path) == 2
    real = pq.write_table

    def crash_half_way(table, where, **kw):
        real(table, where, **kw)
        with open(where, "r+b") as f:  # a crash after part of the file reached the disk
            f.truncate(100)
        raise KeyboardInterrupt

    monkeypatch.setattr(pq, "write_table", crash_half_way)
    with open(tmp_path / JOURNAL, "a") as f:
        f.write('{"flight_id": "0002-c", "index": 2, "status": "ok"}\n')
    with pytest.raises(KeyboardInterrupt):
        write_table(tmp_path)
    assert [r["flight_id"] for r in pq.read_table(tmp_path / TABLE).to_pylist()] == [
        "0000-a",
        "0001-b",
    ]
    assert sorted(p.name for p in tmp_path.iterdir()) == [JOURNAL, TABLE]  # no temp left


def test_plan_files_are_put_in_place_by_rename(tmp_path, monkeypatch):
    """Every plan file appears whole or not at all: written elsewhere, then os.replace'd."""
    c = load_campaign(write(tmp_path, FOUR), validate=False)
    out = tmp_path / "out"
    replaced: list[str] = []
    real = os.replace

    def spy(src, dst):
        replaced.append(os.path.relpath(dst, out))
        real(src, dst)

    monkeypatch.setattr(campaign_journal.os, "replace", spy)
    campaign_driver._write_plan(c, out)
    want = {"campaign.toml", "campaign.json"}
    want |= {os.path.join("flights", f.flight_id, "scenario.toml") for f in c.flights}
    assert want <= set(replaced)
    assert json.loads((out / "campaign.json").read_text())["flights"] == [
        f.flight_id for f in c.flights
    ]


# --- a killed driver --------------------------------------------------------------------------


def _stat(pid: int) -> tuple[int, str, int] | None:
    """(parent pid, state, start time) of a live process, None if it is gone."""
    try:
        s = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    rest = s[s.rindex(")") + 2 :].split()
    return int(rest[1]), rest[0], int(rest[19])


def _children(pid: int) -> dict[int, int]:
    """Children of ``pid`` → their start times (a pid reused later is not the same process)."""
    kids = {}
    for d in os.listdir("/proc"):
        if d.isdigit() and (st := _stat(int(d))) is not None and st[0] == pid:
            kids[int(d)] = st[2]
    return kids


def _alive(kids: dict[int, int]) -> list[int]:
    out = []
    for pid, start in kids.items():
        st = _stat(pid)
        if st is not None and st[2] == start and st[1] not in ("Z", "X"):
            out.append(pid)
    return out


@pytest.mark.integration
@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc (Linux)")
def test_workers_and_resource_tracker_exit_when_the_driver_is_killed(tmp_path):
    text = FOUR.replace("[11, 12, 13, 14]", '{ random = "integers", low = 0, high = 9999, n = 60 }')
    path = write(tmp_path, text)
    out = tmp_path / "out"
    env = {**os.environ, "MUJOCO_GL": "egl"}
    cmd = ["campaign", str(path), "--out", str(out), "--jobs", "2", "--quiet"]
    driver = subprocess.Popen(
        [sys.executable, "-m", "uav_mj.cli", *cmd],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    kids: dict[int, int] = {}
    try:
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline and driver.poll() is None:
            kids |= _children(driver.pid)
            j = out / JOURNAL
            if j.exists() and j.read_bytes().count(b"\n") >= 1:
                break  # flights are coming in: the pool is up and busy
            time.sleep(0.05)
        kids |= _children(driver.pid)
        assert driver.poll() is None, "the campaign ended before it could be killed"
        assert len(kids) >= 3, kids  # two workers and multiprocessing's resource tracker
        driver.send_signal(signal.SIGKILL)
        driver.wait()
        t0 = time.monotonic()
        while _alive(kids) and time.monotonic() - t0 < 10:
            time.sleep(0.1)
        left = _alive(kids)
        assert not left, f"{len(left)} of the driver's {len(kids)} children outlived it"
        # a later --resume starts from what the killed driver recorded
        assert len(read_journal(out)) >= 1
    finally:
        if driver.poll() is None:
            driver.kill()
            driver.wait()
        for pid in _alive(kids):
            os.kill(pid, signal.SIGKILL)


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc (Linux)")
def test_parent_watchdog_alone_ends_an_orphan(tmp_path):
    """The portable fallback (no prctl): a process whose parent dies exits within a second."""
    ready = str(tmp_path / "ready")
    code = textwrap.dedent(
        f"""
        import os, subprocess, sys, time
        child = subprocess.Popen([sys.executable, "-c", '''
        import os, time
        from uav_mj.campaign.executors import _exit_with_parent
        _exit_with_parent(os.getppid(), use_prctl=False, poll_s=0.1)
        open({ready!r}, "w").close()
        time.sleep(60)
        '''])
        print(child.pid, flush=True)
        time.sleep(60)
        """
    )
    parent = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    grandchild = int(parent.stdout.readline())
    start = _stat(grandchild)[2]
    try:
        t0 = time.monotonic()
        while not (tmp_path / "ready").exists() and time.monotonic() - t0 < 30:
            assert _alive({grandchild: start}), "the watched process failed to start"
            time.sleep(0.05)
        assert (tmp_path / "ready").exists()
        parent.kill()
        parent.wait()
        t0 = time.monotonic()
        while _alive({grandchild: start}) and time.monotonic() - t0 < 5:
            time.sleep(0.05)
        assert not _alive({grandchild: start})
        assert time.monotonic() - t0 < 2
    finally:
        if _alive({grandchild: start}):
            os.kill(grandchild, signal.SIGKILL)


def test_a_second_driver_on_the_same_folder_is_refused_while_the_first_runs(four, tmp_path):
    from uav_mj.errors import ConfigError
    from uav_mj.outputs import folder_lock

    path, _, _ = four
    out = tmp_path / "out"
    with folder_lock(out), pytest.raises(ConfigError, match="another uav-mj process"):
        run_campaign(path, out, executor="serial", quiet=True, report=False)
    assert not (out / JOURNAL).exists()  # the refused driver wrote nothing
    r = run_campaign(path, out, executor="serial", quiet=True, report=False)  # lock released
    assert r.ok == 4


def test_a_binary_base_scenario_is_one_line_naming_it(tmp_path, capsys):
    from uav_mj.cli import main

    base = tmp_path / "base.toml"
    base.write_bytes(b"\x00\xff\xfe binary \x89PNG")
    camp = write(tmp_path, f'[campaign]\nname = "b"\nbase = "{base}"\n')
    assert main(["campaign", str(camp), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "base.toml" in err[0] and "Traceback" not in err[0]
