"""Issue 13: what a user hands to ``fly`` / ``replay`` / ``campaign`` that is not what it seems.

Every bad path or value ends in exit status 2 and one line naming the file, the key and what
was expected; ``--out`` is refused, replaced as a whole or locked, never half-written; a flight
that blows up describes the flight that happened, on both backends; a corrupt recording is
reported as such. Flights here are short quad hovers (≤ 5.5 s of simulated time).
"""

from __future__ import annotations

import errno
import json
import math
import os
import re
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from conftest import REPO, make_scenario

from uav_mj.cli import build_parser, main
from uav_mj.errors import ConfigError
from uav_mj.metrics import compute_metrics
from uav_mj.outputs import claim_run_folder
from uav_mj.scenario import load_scenario, scenario_from_dict
from uav_mj.simulation import Simulation
from uav_mj.trace import load_trace

pytestmark = pytest.mark.integration

HOVER = str(REPO / "scenarios" / "quad_hover.toml")


def _run(capsys, *argv: str) -> tuple[int, list[str], list[str]]:
    """``main(argv)`` in this process: (exit status, stdout lines, non-empty stderr lines)."""
    rc = main(list(argv))
    cap = capsys.readouterr()
    return rc, cap.out.splitlines(), [ln for ln in cap.err.splitlines() if ln.strip()]


def _fly(capsys, out, *extra: str, scenario: str = HOVER):
    return _run(capsys, "fly", scenario, "--out", str(out), "--duration", "0.2", *extra)


def _one_error(err: list[str], *patterns: str) -> str:
    assert len(err) == 1, err
    for p in patterns:
        assert re.search(p, err[0]), (p, err[0])
    return err[0]


# ------------------------------------------------------------------------------------------
# 2. files that are not what they seem
# ------------------------------------------------------------------------------------------
def test_a_binary_scenario_file_is_one_line(tmp_path, capsys):
    p = tmp_path / "photo.toml"
    p.write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR\xff\xfe" + bytes(range(256)))
    rc, _, err = _fly(capsys, tmp_path / "run", scenario=str(p))
    assert rc == 2
    _one_error(err, re.escape(str(p)), r"not a UTF-8 text file \(byte 0x89 at offset 0\)")
    assert not (tmp_path / "run").exists()


def test_a_folder_given_as_the_scenario_is_one_line(tmp_path, capsys):
    rc, _, err = _fly(capsys, tmp_path / "run", scenario=str(tmp_path))
    assert rc == 2
    _one_error(
        err, re.escape(str(tmp_path)), r"expected a scenario file \(TOML text\), got a folder"
    )


def test_a_binary_or_folder_campaign_file_is_one_line(tmp_path, capsys):
    p = tmp_path / "c.toml"
    p.write_bytes(b"\xff\xd8\xff\xe0 not a campaign")
    for bad, why in ((p, r"not a UTF-8 text file"), (tmp_path, r"got a folder")):
        rc, _, err = _run(capsys, "campaign", str(bad), "--out", str(tmp_path / "c"), "--quiet")
        assert rc == 2
        _one_error(err, re.escape(str(bad)), r"campaign file", why)


def test_replay_of_a_file_that_is_not_a_recording_is_one_line(tmp_path, capsys):
    p = tmp_path / "trace.npz"
    p.write_bytes(b"PK\x03\x04")
    rc, _, err = _run(capsys, "replay", str(p))
    assert rc == 2
    _one_error(err, r"expected a run folder or an \.rrd file", re.escape(str(p)))


# ------------------------------------------------------------------------------------------
# 3. --out
# ------------------------------------------------------------------------------------------
def test_out_an_existing_file_is_refused_and_left_alone(tmp_path, capsys):
    f = tmp_path / "notes.txt"
    f.write_text("mine")
    rc, _, err = _fly(capsys, f, "--no-rrd")
    assert rc == 2
    _one_error(err, re.escape(str(f)), r"\[--out\] is a file")
    assert f.read_text() == "mine"


def test_out_under_a_file_is_refused(tmp_path, capsys):
    f = tmp_path / "notes.txt"
    f.write_text("mine")
    rc, _, err = _fly(capsys, f / "run", "--no-rrd")
    assert rc == 2
    _one_error(err, r"\[--out\] cannot create the run folder: .*notes\.txt is a file")


def test_out_on_a_read_only_file_system_is_refused(tmp_path, capsys, monkeypatch):
    def read_only(path, *a, **k):
        raise OSError(errno.EROFS, os.strerror(errno.EROFS), str(path))

    # every way the run folder is made: parent folders, the lock file, the staging folder
    monkeypatch.setattr(os, "mkdir", read_only)
    monkeypatch.setattr(os, "open", read_only)
    for out in (tmp_path / "run", tmp_path / "new" / "run"):
        rc, _, err = _fly(capsys, out, "--no-rrd")
        assert rc == 2
        _one_error(err, r"\[--out\]", os.strerror(errno.EROFS))
    monkeypatch.undo()
    assert os.listdir(tmp_path) == []


def test_a_non_empty_out_needs_force_which_replaces_it_as_a_whole(tmp_path, capsys):
    out = tmp_path / "run"
    assert _fly(capsys, out)[0] == 0  # with flight.rrd
    before = sorted(os.listdir(out))
    assert "flight.rrd" in before
    old_trace = (out / "trace.npz").read_bytes()

    rc, _, err = _fly(capsys, out, "--no-rrd", "--seed", "5")
    assert rc == 2
    _one_error(err, re.escape(str(out)), r"is not empty .*--force")
    assert sorted(os.listdir(out)) == before and (out / "trace.npz").read_bytes() == old_trace

    rc, stdout, err = _fly(capsys, out, "--no-rrd", "--seed", "5", "--force")
    assert rc == 0, err
    after = sorted(os.listdir(out))
    assert "flight.rrd" not in after  # the earlier flight's recording went with it
    assert after == sorted(["trace.npz", "metrics.json", "scenario.toml", "model.xml"])
    wrote = sorted(ln.split("/")[-1] for ln in stdout if ln.strip().startswith("wrote "))
    assert wrote == after  # the "wrote" list names this flight's files, all of them
    assert json.loads((out / "metrics.json").read_text())["seed"] == 5
    # no lock, staging or set-aside folder is left beside it
    assert sorted(os.listdir(tmp_path)) == ["run"]


def test_force_replaces_a_run_folder_only(tmp_path, capsys):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "thesis.tex").write_text("years of work")
    rc, _, err = _fly(capsys, out, "--no-rrd", "--force")
    assert rc == 2
    _one_error(err, r"--force replaces a run folder.*thesis\.tex")
    assert (out / "thesis.tex").read_text() == "years of work"


def test_a_second_writer_of_the_same_out_fails_at_once(tmp_path, capsys):
    out = tmp_path / "run"
    # the first writer is another process, holding the folder (as a flight in progress does)
    holder = subprocess.Popen(
        [sys.executable, "-c", textwrap.dedent(f"""
            import sys
            from uav_mj.outputs import claim_run_folder
            with claim_run_folder({str(out)!r}):
                print("held", flush=True)
                sys.stdin.read()
            """)],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, cwd=REPO,
    )
    try:
        assert holder.stdout.readline().strip() == "held"
        rc, _, err = _fly(capsys, out, "--no-rrd", "--force")
        assert rc == 2
        _one_error(err, re.escape(str(out)), r"another uav-mj process is writing this run folder")
    finally:
        holder.communicate("", timeout=60)
    assert holder.returncode == 0
    assert not out.exists()  # the holder published nothing: nothing half-written is left
    # and once it is gone the folder is free
    assert _fly(capsys, out, "--no-rrd")[0] == 0


def test_the_lock_also_holds_within_one_process(tmp_path, capsys):
    out = tmp_path / "run"
    with claim_run_folder(out) as run:
        rc, _, err = _fly(capsys, out, "--no-rrd")
        assert rc == 2 and "another uav-mj process" in err[0]
        (run.path / "trace.npz").write_bytes(b"x")  # written, never published
    assert not out.exists() and os.listdir(tmp_path) == []


def test_out_the_current_empty_folder_and_leftovers_of_a_killed_writer(tmp_path, capsys,
                                                                       monkeypatch):
    here = tmp_path / "here"
    here.mkdir()
    leftover = tmp_path / ".here.0123abcd.partial"  # what a writer killed mid-flight leaves
    leftover.mkdir()
    (leftover / "trace.npz").write_bytes(b"half")
    monkeypatch.chdir(here)
    assert _fly(capsys, ".", "--no-rrd")[0] == 0
    assert os.getcwd() == str(here) and (here / "trace.npz").is_file()  # still a live folder
    assert sorted(os.listdir(tmp_path)) == ["here"]
    rc, _, err = _fly(capsys, ".", "--no-rrd", "--force")
    assert rc == 2
    _one_error(err, r"--force would replace the folder this command runs in")


@pytest.mark.parametrize(
    ("setting", "pattern"),
    [
        # rejected when the flight is built (Simulation), after --out was claimed
        ("sensors.position.rate_hz=333.0", r"\[sensors\.position\.rate_hz\] rate 333"),
        ("controller.rate_hz=333.0", r"\[controller\.rate_hz\] rate 333"),
    ],
)
def test_a_late_rejection_names_the_file_and_leaves_no_folder(tmp_path, capsys, setting, pattern):
    out = tmp_path / "new" / "run"
    rc, _, err = _fly(capsys, out, "--no-rrd", "--set", setting)
    assert rc == 2
    _one_error(err, r"^uav-mj: error: " + re.escape(HOVER) + ": ", pattern)
    assert os.listdir(tmp_path) == []  # neither run/ nor the new/ made for it


# ------------------------------------------------------------------------------------------
# 4. non-finite and out-of-range values
# ------------------------------------------------------------------------------------------
def test_a_nan_fault_value_is_refused(tmp_path, capsys):
    fault = "faults=[{actuator='rotor3', type='loss', profile={kind='step', t0=0.1, value=nan}}]"
    rc, _, err = _fly(capsys, tmp_path / "run", "--no-rrd", "--set", fault)
    assert rc == 2
    _one_error(err, re.escape(HOVER), r"\[faults\[0\]\.profile\.value\] expected a finite number")
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize(
    ("table", "key"),
    [
        # keys without a range: a NaN or inf used to pass
        ({"initial": {"vel_w": [0.0, math.nan, 0.0]}}, r"initial\.vel_w\[1\]"),
        ({"reference": {"pos_w": [0.0, 0.0, math.inf]}}, r"reference\.pos_w\[2\]"),
        ({"wind": {"mean_w": [-math.inf, 0.0, 0.0]}}, r"wind\.mean_w\[0\]"),
        (
            {"disturbances": [{"kind": "force", "axis": "x", "profile": math.nan}]},
            r"disturbances\[0\]\.profile",
        ),
        (
            {"disturbances": [{"kind": "torque", "axis": "y",
                               "profile": {"kind": "sine", "amplitude": math.nan}}]},
            r"disturbances\[0\]\.profile\.amplitude",
        ),
        # an integer beyond the float range: was an OverflowError traceback
        ({"sim": {"airframe": "pixhawk_quad", "duration_s": 10**400}}, r"sim\.duration_s"),
    ],
)
def test_every_float_is_finite(table, key):
    data = {"sim": {"airframe": "pixhawk_quad", "duration_s": 1.0}, **table}
    with pytest.raises(ConfigError, match=key + r"\] expected a finite number"):
        scenario_from_dict(data, source="s.toml")


def test_inf_where_a_key_documents_it():
    # a profile's end time t1 defaults to inf ("never"); written out, it must load again
    sc = make_scenario(
        faults=[{"actuator": "rotor1", "type": "loss",
                 "profile": {"kind": "step", "t0": 0.5, "value": 0.2, "t1": math.inf}}]
    )
    assert sc.faults[0].profile.t1 == math.inf
    with pytest.raises(ConfigError, match=r"t1\] expected a finite number or inf, got nan"):
        make_scenario(faults=[{"actuator": "rotor1", "type": "loss",
                               "profile": {"kind": "step", "value": 0.2, "t1": math.nan}}])


@pytest.mark.parametrize("flag", [["--seed", "1"], ["--duration", "0.5"], ["--set", "sim.seed=1"]])
def test_a_scalar_sim_with_seed_or_duration_is_one_line(tmp_path, capsys, flag):
    p = tmp_path / "s.toml"
    p.write_text('name = "x"\nsim = 5\n')
    rc, _, err = _run(capsys, "fly", str(p), "--out", str(tmp_path / "run"), *flag)
    assert rc == 2
    _one_error(err, re.escape(str(p)) + r": \[sim\] expected a table, got 5")


# ------------------------------------------------------------------------------------------
# 5. metrics describe what happened
# ------------------------------------------------------------------------------------------
def test_a_fault_after_the_end_of_the_flight_is_refused(tmp_path, capsys):
    fault = "faults=[{actuator='rotor3', type='loss', profile={kind='step', t0=2.0, value=0.3}}]"
    rc, _, err = _fly(capsys, tmp_path / "run", "--no-rrd", "--set", fault)
    assert rc == 2
    # the campaigns' message for the same mistake
    _one_error(err, r"\[faults\[0\]\.profile\.t0\] the fault starts at 2 s, after the flight "
                    r"ends \(sim\.duration_s = 0\.2 s\)")
    assert not (tmp_path / "run").exists()


def test_no_recovery_figures_for_a_fault_the_flight_never_reached():
    # the flight blows up at 0.3 s; the fault would start at 0.5 s
    sc = make_scenario(
        sim={"duration_s": 1.0, "backend": "python"},
        disturbances=[{"kind": "torque", "axis": "x",
                       "profile": {"kind": "step", "t0": 0.3, "value": 1e6}}],
        faults=[{"actuator": "rotor1", "type": "loss",
                 "profile": {"kind": "step", "t0": 0.5, "value": 0.3}}],
    )
    res = Simulation(sc).run()
    assert res.diverged and res.trace["t"][-1] < 0.5
    (f,) = compute_metrics(res)["faults"]
    for k in ("recovery_time_s", "rmse_after_m", "max_err_after_m"):
        assert math.isnan(f[k]), k  # was recovery_time_s = 0.0: a recovery from nothing
    assert f["occurred"] is False


@pytest.mark.parametrize("backend", ["python", "compiled"])
def test_a_blow_up_at_5_s_is_reported_as_it_happened(tmp_path, capsys, backend):
    # a 1e9 N·m torque on the 2.3e-3 kg·m² quad from t = 5 s: MuJoCo's BADQACC at once
    kick = "disturbances=[{kind='torque', axis='x', profile={kind='step', t0=5.0, value=1e9}}]"
    out = tmp_path / "run"
    extra = ["--no-rrd"] if backend == "compiled" else []  # the recording: once is enough
    rc, _, err = _run(capsys, "fly", HOVER, "--out", str(out), "--duration", "5.5", "--quiet",
                      "--set", kick, "--set", f"sim.backend={backend!r}", *extra)
    assert rc == 3
    msg = [ln for ln in err if ln.startswith("uav-mj: flight diverged")]
    assert len(msg) == 1, err
    t_div = float(re.search(r"t = ([0-9.]+) s", msg[0])[1])
    assert 5.0 <= t_div <= 5.01, msg[0]
    tr = load_trace(out / "trace.npz")
    t = tr["t"]
    assert np.all(np.diff(t) > 0)  # no restart from 0 after MuJoCo found the bad state
    assert 4.99 <= t[-1] < t_div and len(t) >= 5000
    assert np.isfinite(tr["pos_w"]).all() and np.isfinite(tr["vel_w"]).all()
    m = json.loads((out / "metrics.json").read_text())
    assert m["backend"] == backend and m["diverged"] is True
    assert m["duration_s"] == pytest.approx(t[-1]) and 4.99 <= m["duration_s"] <= 5.01
    assert 4990 <= m["physics_steps"] <= 5010
    assert (out / "scenario.toml").exists() and (out / "model.xml").exists()
    assert (out / "flight.rrd").exists() == (backend == "python")


@pytest.mark.parametrize("backend", ["python", "compiled"])
def test_a_blow_up_in_the_first_steps_keeps_the_first_sample(backend):
    sc = make_scenario(
        sim={"duration_s": 0.5, "backend": backend},
        disturbances=[{"kind": "torque", "axis": "x",
                       "profile": {"kind": "step", "t0": 0.0, "value": 1e9}}],
    )
    res = Simulation(sc).run()
    assert res.backend == backend and res.diverged
    assert "t = 0.001 s" in res.divergence
    assert list(res.trace["t"]) == [0.0]
    assert compute_metrics(res)["duration_s"] == 0.0


@pytest.mark.parametrize("backend", ["python", "compiled"])
def test_a_bad_initial_state_keeps_the_first_sample(backend):
    sc = make_scenario(sim={"duration_s": 0.5, "backend": backend},
                       initial={"pos_w": [0.0, 0.0, 1.0], "omega_b": [1e5, 0.0, 0.0]})
    res = Simulation(sc).run()
    assert res.backend == backend and res.diverged
    assert res.divergence == "velocity beyond 10000 (numerical blow-up) (t = 0.000 s)"
    assert list(res.trace["t"]) == [0.0] and res.physics_steps == 0
    assert res.trace["omega_b"][0, 0] == 1e5 and res.trace["pos_w"][0, 2] == 1.0


def test_a_non_finite_first_command_keeps_the_first_sample():
    sim = Simulation(make_scenario(sim={"duration_s": 0.5, "backend": "python"}))
    sim.controller.compute = lambda *a: np.full(4, np.nan)
    res = sim.run()
    assert res.diverged and "non-finite command" in res.divergence and "t = 0.000" in res.divergence
    assert len(res.trace["t"]) == 1 and res.physics_steps == 0


# ------------------------------------------------------------------------------------------
# 6. corrupt recordings
# ------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    out = tmp_path_factory.mktemp("rec") / "run"
    assert main(["fly", HOVER, "--out", str(out), "--duration", "0.2", "--quiet"]) == 0
    return (out / "flight.rrd").read_bytes()


@pytest.mark.parametrize(
    ("damage", "why"),
    [
        ("empty", r"empty or cut off"),
        ("random", r"not a Rerun recording"),
        ("half", r"incomplete \(truncated"),
        ("tail", r"incomplete \(truncated"),
    ],
)
def test_replay_refuses_a_corrupt_recording(tmp_path, capsys, recording, damage, why):
    data = {
        "empty": b"",
        "random": np.random.default_rng(0).bytes(4096),
        "half": recording[: len(recording) // 2],
        "tail": recording[:-10],
    }[damage]
    run = tmp_path / "run"
    run.mkdir()
    (run / "flight.rrd").write_bytes(data)
    rc, out, err = _run(capsys, "replay", str(run))
    assert rc == 2
    _one_error(err, re.escape(str(run / "flight.rrd")), r"not a valid Rerun recording", why)
    assert not any("rerun " in ln for ln in out)  # no suggestion to open it


# ------------------------------------------------------------------------------------------
# 8. smaller
# ------------------------------------------------------------------------------------------
def test_an_unknown_controller_names_the_file_and_the_key(tmp_path, capsys):
    rc, _, err = _fly(capsys, tmp_path / "run", "--set", "controller.name='nosuch'")
    assert rc == 2
    _one_error(err, "^uav-mj: error: " + re.escape(HOVER) + r": \[controller\.name\] unknown "
                    r"controller 'nosuch'")


@pytest.mark.render
def test_an_unknown_camera_names_the_file_and_leaves_no_folder(tmp_path, capsys):
    out = tmp_path / "run"
    rc, _, err = _fly(capsys, out, "--no-rrd", "--video", "--camera", "nosuch")
    assert rc == 2
    _one_error(err, "^uav-mj: error: " + re.escape(HOVER) + r": \[output\.camera\] unknown camera")
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize(
    "text", ["sim.seed=1\nsim2=5", "sim.seed=1\n[sim2]\nx=5", "controller.name=pid\nsim2=5"]
)
def test_a_set_value_must_be_one_toml_value(tmp_path, capsys, text):
    rc, _, err = _fly(capsys, tmp_path / "run", "--set", text)
    assert rc == 2
    _one_error(err, r"\[--set\] --set .*expected one TOML value")
    assert not (tmp_path / "run").exists()


def test_a_multi_line_array_is_one_value(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text('[sim]\nairframe = "pixhawk_quad"\n')
    sc = load_scenario(p, ["controller.gains.kp_att=[\n 9.0,\n 9.0,\n 5.0,\n]"])
    assert sc.controller.gains["kp_att"] == [9.0, 9.0, 5.0]


def test_seed_zero_is_valid_and_the_message_says_so(capsys):
    p = build_parser()
    assert p.parse_args(["fly", HOVER, "--seed", "0"]).seed == 0
    with pytest.raises(SystemExit) as exc:
        p.parse_args(["fly", HOVER, "--seed", "-1"])
    assert exc.value.code == 2
    _one_error(capsys.readouterr().err.splitlines(), r"--seed must be >= 0, got '-1'")
    for flag in ("--duration", "--fps"):
        with pytest.raises(SystemExit):
            p.parse_args(["fly", HOVER, flag, "nan"])
        _one_error(capsys.readouterr().err.splitlines(), rf"{flag} must be > 0, got 'nan'")


NAN = float("nan")


@pytest.mark.parametrize("cls, key, value", [
    ("controllers.backstepping:BacksteppingSMCGains", "kp_pos", (2.0, NAN, 4.0)),
    ("controllers.backstepping:BacksteppingSMCGains", "deriv_tau", NAN),
    ("controllers.backstepping:BacksteppingSMCGains", "deriv_tau", -0.1),
    ("controllers.observers.ekf_bank:EKFBankGains", "q_omega", (NAN, 1e-4, 1e-4)),
    ("controllers.observers.ekf_bank:EKFBankGains", "window", NAN),
    ("controllers.observers.ekf_bank:EKFBankGains", "r_acc", (0.1, NAN, 0.1)),
    ("controllers.observers.ekf_bank:EKFBankGains", "delta", NAN),
    ("controllers.observers.joint:JointGains", "r_omega", (1e-4, NAN, 1e-4)),
])
def test_gains_built_in_python_refuse_nan_and_negatives(cls, key, value):
    """Scenario files cannot carry a NaN (the config reader refuses it); gains built directly in
    Python pass only their own checks, where ``v < 0`` would let a NaN through."""
    import importlib

    mod, name = cls.split(":")
    gains = getattr(importlib.import_module(mod), name)
    with pytest.raises(ConfigError, match=key.split("_")[0]):
        gains(**{key: value})
