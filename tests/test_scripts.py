"""The benchmark and README scripts run end to end (short durations)."""

from __future__ import annotations

import re
import runpy

import pytest

pytestmark = pytest.mark.integration


def _main(repo, name):
    return runpy.run_path(str(repo / "scripts" / f"{name}.py"))["main"]


def test_bench_prints_a_ratio_for_every_flight(repo, capsys):
    assert _main(repo, "bench")(["--quick", "--duration", "0.2", "--only", "flights"]) == 0
    out = capsys.readouterr().out
    rows = [ln for ln in out.splitlines() if ln.startswith("| ") and "×" in ln]
    assert len(rows) >= 7  # three PID hovers + the four paper scenarios
    for ln in rows:
        # a well-formed row: a positive, finite ratio and real-time factor. Whether the ratio
        # exceeds 1 is a timing fact of a quiet machine, for the benchmark to report, not for a
        # test (a loaded CI machine times MuJoCo's own step slower in one run than the other)
        ratio, rtf = (float(x) for x in re.findall(r"\| ([\d.]+)×(?= \|)", ln)[:2])
        assert 0.0 < ratio < 1e3 and rtf > 0.0, ln


def test_inloop_attribution_runs(repo, capsys):
    assert _main(repo, "bench_inloop")(["--duration", "0.3", "--repeats", "1"]) == 0
    assert "+ controller" in capsys.readouterr().out


@pytest.mark.render
def test_readme_frame_is_written(repo, tmp_path):
    out = tmp_path / "frame.png"
    assert _main(repo, "readme_frame")(["--out", str(out), "--at", "0.5"]) == 0
    assert out.stat().st_size > 10_000
