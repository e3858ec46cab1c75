"""The command line: outputs contract, exit codes, one-line errors."""

from __future__ import annotations

import json
import re
import subprocess
import sys
import tomllib

import numpy as np
import pytest

from uav_mj.cli import main
from uav_mj.trace import load_trace

pytestmark = pytest.mark.integration


def _fly_hover(repo, out, *extra: str) -> int:
    """``uav-mj fly scenarios/quad_hover.toml --out OUT --quiet --no-rrd EXTRA...``."""
    scenario = str(repo / "scenarios/quad_hover.toml")
    return main(["fly", scenario, "--out", str(out), "--quiet", "--no-rrd", *extra])


def test_fly_writes_the_output_contract(tmp_path, repo, capsys):
    out = tmp_path / "run"
    rc = _fly_hover(
        repo, out, "--duration", "0.5", "--set", "controller.gains.kp_att=[7.0, 7.0, 4.0]"
    )
    assert rc == 0
    tr = load_trace(out / "trace.npz")
    n = len(tr["t"])
    assert n == 501
    nu = 4
    for name, shape in {
        "pos_w": (n, 3),
        "vel_w": (n, 3),
        "quat_wxyz": (n, 4),
        "euler_rpy": (n, 3),
        "omega_b": (n, 3),
        "ref_pos_w": (n, 3),
        "ref_yaw": (n,),
        "thrust_cmd": (n, nu),
        "actuator_force": (n, nu),
        "fault_gain": (n, nu),
        "fault_bias": (n, nu),
    }.items():
        assert tr[name].shape == shape, name
    m = json.loads((out / "metrics.json").read_text())
    for key in (
        "duration_s",
        "physics_steps",
        "wall_s",
        "real_time_factor",
        "rmse_pos_m",
        "max_pos_err_m",
        "final_pos_err_m",
        "max_tilt_deg",
        "diverged",
        "faults",
    ):
        assert key in m, key
    assert m["physics_steps"] == 500 and m["diverged"] is False
    resolved = tomllib.loads((out / "scenario.toml").read_text())
    assert resolved["controller"]["gains"]["kp_att"] == [7.0, 7.0, 4.0]  # the override
    assert resolved["controller"]["gains"]["kp_pos"] == [4.0, 4.0, 6.0]  # a default filled in
    # the resolved scenario flies the identical trajectory
    out2 = tmp_path / "again"
    assert main(["fly", str(out / "scenario.toml"), "--out", str(out2), "--quiet", "--no-rrd"]) == 0
    tr2 = load_trace(out2 / "trace.npz")
    np.testing.assert_array_equal(tr["pos_w"], tr2["pos_w"])


def test_fly_with_faults_reports_them_in_metrics(tmp_path, repo):
    out = tmp_path / "run"
    fault = "faults=[{actuator='rotor3', type='loss', profile={kind='step', t0=0.5, value=0.3}}]"
    rc = _fly_hover(repo, out, "--duration", "1.0", "--set", fault)
    assert rc == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["faults"][0]["actuator"] == "rotor3" and m["faults"][0]["onset_s"] == 0.5


@pytest.mark.parametrize(
    ("argv", "pattern"),
    [
        (["fly", "nope.toml"], "scenario file not found: nope.toml"),
        (["fly", "{q}", "--set", "sim.airframe='octo'"], r"unknown airframe 'octo'"),
        (["fly", "{q}", "--set", "controller.rate_hz=333.0"], r"controller.rate_hz"),
        (["fly", "{q}", "--set", "novalue"], r"--set expects key=value"),
        (["fly", "{q}", "--duration", "-1"], r"--duration must be > 0"),
        (["fly", "{q}", "--seed", "x"], r"--seed expects a int"),
        (["frobnicate"], r"invalid choice"),
    ],
)
def test_bad_input_exits_nonzero_with_one_line(argv, pattern, repo, tmp_path):
    argv = [a.replace("{q}", str(repo / "scenarios/quad_hover.toml")) for a in argv]
    argv += ["--out", str(tmp_path / "x")] if argv[0] == "fly" else []
    proc = subprocess.run(
        [sys.executable, "-m", "uav_mj.cli", *argv], capture_output=True, text=True, cwd=tmp_path
    )
    assert proc.returncode == 2, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, proc.stderr
    assert re.search(pattern, lines[0]), lines[0]


def test_diverged_flight_exits_3_and_still_writes(tmp_path, repo):
    out = tmp_path / "run"
    kick = "disturbances=[{kind='torque', axis='x', profile={kind='step', t0=0.2, value=1e6}}]"
    rc = _fly_hover(repo, out, "--set", kick)
    assert rc == 3
    m = json.loads((out / "metrics.json").read_text())
    assert m["diverged"] is True and "t = 0.2" in m["divergence"]
    assert len(load_trace(out / "trace.npz")["t"]) >= 200


def test_list_names_airframes_and_controllers(capsys):
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    assert "pixhawk_quad" in out and "tilted_hex" in out and "pid" in out
