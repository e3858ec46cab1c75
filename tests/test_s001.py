"""Seed 001 in MuJoCo: the EKF fault-observer bank, classification and reconfiguration on the
tilted hex (``scenarios/s001_*.toml``), the diagnosis metrics, and the two scripts.

Every hex flight here is ``scenarios/s001_flight.toml`` (2 m hover, 3.2–4.0 m/s wind, Pixhawk-class
IMU noise, bank at 1 kHz with R set from the sensors, backstepping SMC with reconfiguration) with
its faults replaced through ``--set`` overrides, and short: faults at 0.3–0.6 s, 1–1.6 s flights.
The bounds below are the ones ``docs/seed001.md`` states; the measured values are in comments.
"""

from __future__ import annotations

import importlib.util
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from uav_mj.faults import FaultSpec
from uav_mj.metrics import compute_metrics, diagnosis_metrics
from uav_mj.profiles import Ramp, Step
from uav_mj.scenario import load_scenario
from uav_mj.simulation import Simulation

pytestmark = pytest.mark.integration

REPO = Path(__file__).resolve().parent.parent
FLIGHT = REPO / "scenarios" / "s001_flight.toml"
ROTORS = [f"rotor{i}" for i in range(1, 7)]
#: Detection bound for a 30 % step loss (bank at 1 kHz, S = 1.04): 0.096–0.098 s measured.
DETECT_LOSS_S = 0.15
#: Detection bound for a failure: 0.120–0.123 s measured.
DETECT_FAIL_S = 0.2
#: |β̂ − β| after convergence (the metric's last third of the fault): ≤ 0.003 measured.
BETA_TOL = 0.05
#: |φ|, |θ| after a failure (yaw given up, yaw-rate damping on): 4.7–8.7° measured.
FAIL_ATT_DEG = 12.0


def _script(name: str):
    """``scripts/<name>.py`` as a module (scripts/ is not a package)."""
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, REPO / "scripts" / f"{name}.py")
        mod = importlib.util.module_from_spec(spec)
        sys.modules[name] = mod  # its dataclasses look their module up
        spec.loader.exec_module(mod)
    return sys.modules[name]


def fly(overrides, path: Path = FLIGHT):
    sim = Simulation(load_scenario(path, list(overrides)))
    res = sim.run()
    assert not res.diverged, res.divergence
    return sim, res, compute_metrics(res)


def _faults(text: str) -> str:
    return f"faults=[{text}]"


# ----------------------------------------------------------------------------- metrics (no MuJoCo)


def _trace(n=1000, nu=3, dt=0.001):
    t = np.arange(n) * dt
    return {
        "t": t,
        "fault_gain": np.ones((n, nu)),
        "fault_bias": np.zeros((n, nu)),
        "est_gain": np.ones((n, nu)),
        "fault_class": np.zeros((n, nu), dtype=np.int8),
    }


@pytest.mark.unit
def test_diagnosis_metrics_definitions():
    """Detection, isolation, classes, β̂ error and false alarms on a hand-made trace."""
    tr = _trace()
    t = tr["t"]
    names = ["rotor1", "rotor2", "rotor3"]
    # truth: rotor 2 −30 % from 0.2 s; rotor 3 ramps to −20 % from 0.5 s over 0.2 s
    tr["fault_gain"][t >= 0.2, 1] = 0.7
    ramp = np.clip((t - 0.5) / 0.2, 0, 1) * 0.2
    tr["fault_gain"][:, 2] = 1.0 - ramp
    # bank: rotor 2 flagged from 0.3 s with ĝ = 0.69; rotor 3 flagged from 0.65 s tracking it;
    # a false alarm on rotor 1 between 0.05 and 0.1 s (before any fault)
    tr["fault_class"][t >= 0.3, 1] = 1
    tr["est_gain"][t >= 0.3, 1] = 0.69
    tr["fault_class"][t >= 0.65, 2] = 1
    tr["est_gain"][t >= 0.65, 2] = 1.0 - ramp[t >= 0.65]
    fa = (t >= 0.05) & (t < 0.1)
    tr["fault_class"][fa, 0] = 1
    faults = (FaultSpec("rotor2", "loss", Step(t0=0.2, value=0.3)),
              FaultSpec("rotor3", "loss", Ramp(t0=0.5, duration=0.2, value=0.2)))
    flight, items = diagnosis_metrics(tr, faults, names)
    assert flight["false_alarm_count"] == 1
    assert flight["false_alarm_time_s"] == pytest.approx(0.05, abs=1.5e-3)
    assert flight["false_alarm_actuators"] == ["rotor1"]
    f2, f3 = items
    assert f2["detection_time_s"] == pytest.approx(0.1, abs=1.5e-3)
    assert f2["isolation_correct"] and f2["isolated_actuator"] == "rotor2"
    assert (f2["diagnosed_class"], f2["true_class"]) == ("gain fault", "gain fault")
    assert f2["beta_error"] == pytest.approx(0.01, abs=1e-9)  # |0.31 − 0.30|
    assert f3["detection_time_s"] == pytest.approx(0.15, abs=1.5e-3)
    assert f3["isolation_correct"] and f3["beta_error"] == pytest.approx(0.0, abs=1e-12)
    # a false alarm inside a fault's window spoils its isolation
    tr["fault_class"][(t >= 0.4) & (t < 0.45), 0] = 2
    flight, items = diagnosis_metrics(tr, faults, names)
    assert flight["false_alarm_count"] == 2 and not items[0]["isolation_correct"]
    assert items[1]["isolation_correct"]  # rotor 3's window starts at 0.5 s
    # never flagged: NaN detection, β̂ error = the true β, nothing isolated
    tr2 = _trace()
    tr2["fault_gain"][tr2["t"] >= 0.2, 1] = 0.7
    _, (f,) = diagnosis_metrics(tr2, faults[:1], names)
    assert math.isnan(f["detection_time_s"]) and not f["isolation_correct"]
    assert f["isolated_actuator"] == "none" and f["beta_error"] == pytest.approx(0.3)
    # without a bank (fault_class −1) there is nothing to score
    tr2["fault_class"][:] = -1
    assert diagnosis_metrics(tr2, faults[:1], names) is None


# ----------------------------------------------------------------------------- no fault


def test_no_fault_no_alarm_for_20_s_with_sensor_noise_and_wind():
    """20 s hover, IMU noise, 3.2–4.0 m/s gusty wind: no alarm on any rotor (false-alarm rate 0).

    Margin: the window statistic (window mean of νᵀS⁻¹ν, ≈ 6 for a consistent filter) peaks at
    ≈ 8.7 against the test's δ² = 10.24 (15 % margin; 5.97 without wind), and no trusted
    estimate leaves ±0.02 (the class threshold is 0.15 + 0.03).
    """
    sim, res, m = fly([_faults(""), "sim.duration_s=20.0"])
    tr = res.trace
    assert m["false_alarm_count"] == 0 and m["false_alarm_time_s"] == 0.0
    assert res.events == [] and (tr["fault_class"][1:] == 0).all()
    names = [str(n) for n in tr["obs_telemetry_names"]]
    nis = tr["obs_telemetry"][:, [names.index(f"nis_mean_{k}") for k in range(1, 7)]]
    delta2 = sim.observer.gains.delta ** 2
    peak = float(nis[tr["t"] > 0.1].max())
    print(f"no fault, 20 s: window statistic peak {peak:.2f} vs δ² = {delta2:.2f}")
    assert peak < 0.95 * delta2
    assert np.abs(tr["est_gain"][1:] - 1.0).max() < 0.02
    # R came from the sensor model: σ_gyro², σ_acc²
    assert m["observer_r_omega"] == pytest.approx([0.003**2] * 3)
    assert m["observer_r_acc"] == pytest.approx([0.03**2] * 3)


# ----------------------------------------------------------------------------- gain faults


@pytest.mark.parametrize("i", range(6), ids=ROTORS)
def test_thirty_percent_step_loss_isolated(i):
    """A 30 % loss of each rotor at a seeded random time in [0.3, 0.6] s: that rotor and only it
    is flagged (gain-fault class) within DETECT_LOSS_S, and β̂ is within ±BETA_TOL of 0.3."""
    t0 = round(0.3 + 0.3 * float(np.random.default_rng(100 + i).random()), 3)
    rotor = ROTORS[i]
    sim, res, m = fly([_faults(f'{{actuator="{rotor}", type="loss", '
                               f'profile={{kind="step", t0={t0}, value=0.3}}}}'),
                       f"sim.duration_s={t0 + 1.0}"])
    f = m["faults"][0]
    assert f["isolation_correct"] and f["isolated_actuator"] == rotor
    assert m["false_alarm_count"] == 0
    assert f["detection_time_s"] < DETECT_LOSS_S, f["detection_time_s"]
    assert f["diagnosed_class"] == "gain fault"
    assert f["beta_error"] < BETA_TOL
    assert abs((1.0 - res.trace["est_gain"][-1, i]) - 0.3) < BETA_TOL
    assert sim.controller.alloc.mode == "gain_fault"


# ----------------------------------------------------------------------------- failures


@pytest.mark.parametrize("i", range(6), ids=ROTORS)
def test_failure_classified_yaw_given_up_roll_pitch_held(i):
    """Each rotor fails at 0.3 s: failure class, rotor removed and yaw given up (eqs. 25–27),
    |φ|, |θ| < FAIL_ATT_DEG and less than 0.3 m of altitude lost over the next 1.2 s."""
    rotor = ROTORS[i]
    sim, res, m = fly([_faults(f'{{actuator="{rotor}", type="failure", t0=0.3}}'),
                       "sim.duration_s=1.5"])
    f = m["faults"][0]
    assert f["diagnosed_class"] == "failure" and f["isolation_correct"]
    assert f["detection_time_s"] < DETECT_FAIL_S
    assert m["false_alarm_count"] == 0
    al = sim.controller.alloc
    assert al.mode == "yaw_dropped" and al.failed == [i]
    assert sim.controller.events[0][1] == f"{rotor} removed (failure); yaw dropped"
    tr = res.trace
    after = tr["t"] >= 0.3
    att = np.degrees(np.abs(tr["euler_rpy"][after, :2]))
    assert att.max() < FAIL_ATT_DEG, att.max(axis=0)
    assert tr["pos_w"][:, 2].min() > 2.0 - 0.3
    assert not m["crashed"]


# ----------------------------------------------------------------------------- fading memory


def test_larger_S_converges_faster_but_noisier():
    """Seed 001 Fig. 5 in MuJoCo: from k̂ = 0 at 0.06 s, S = 1.0 > 1.04 > 1.08 in convergence
    time (0.52 / 0.083 / 0.052 s after the start measured; paper, on its axis: > 0.2, ≈ 0.14,
    ≈ 0.11 s, i.e. 0.08 and 0.05 s after its start), and the estimate noise grows with S."""
    rs = _script("reproduce_s001")
    rows = {}
    for s in (100, 104, 108):
        case = rs.Case(f"S{s}", "", f"s001_observer_S{s}.toml")
        rows[s] = rs.convergence_row(rs.fly_case(case))
    conv = {s: r["conv_mean_after_start_s"] for s, r in rows.items()}
    noise = {s: r["noise_rms_mean"] for s, r in rows.items()}
    print("convergence after start:", conv, "noise:", noise)
    assert conv[100] > 0.2 > conv[104] > conv[108] > 0.02
    assert 0.05 < conv[104] < 0.12 and 0.03 < conv[108] < 0.08
    assert noise[100] < noise[104] < noise[108]
    assert all(abs(r["final_mean"] - 1.0) < 0.05 for r in rows.values())


# ----------------------------------------------------------------------------- scripts


def test_reproduce_s001_quick(tmp_path):
    rs = _script("reproduce_s001")
    assert rs.main(["--quick", "--out", str(tmp_path), "--no-runs"]) == 0
    for png in ("fig5_fading_memory", "fig6_all_observers", "fig7_two_faults",
                "fig9_gain_fault", "fig10_failure", "fig_flight"):
        assert (tmp_path / f"{png}.png").stat().st_size > 10_000, png
    md = (tmp_path / "table.md").read_text()
    assert "## Fig. 5" in md and "## Fig. 7" in md and "| s001_flight (both faults) |" in md
    s = json.loads((tmp_path / "table.json").read_text())
    # Fig. 6: all six converge at about the paper's 0.10 s
    assert all(0.05 < c < 0.12 for c in s["fig6"]["conv_after_start_s"])
    # Fig. 7: both isolated, no alarm on the other four, estimates within 0.01
    f7 = s["fig7"]
    assert [f["actuator"] for f in f7["faults"]] == ["rotor3", "rotor6"]
    assert all(f["isolation_correct"] and f["beta_error"] < 0.01 for f in f7["faults"])
    assert f7["false_alarm_count"] == 0 and f7["healthy_trusted_max_dev"] < 0.05
    # the flight: both faults diagnosed, nothing else flagged, no crash
    flight = s["flights"]["flight"]
    assert [(f["actuator"], f["diagnosed_class"]) for f in flight] == [
        ("rotor6", "gain fault"), ("rotor5", "failure")]
    assert all(f["detection_time_s"] < 0.2 for f in flight)
    assert s["flight_summary"]["flight"]["false_alarm_count"] == 0
    assert not s["flight_summary"]["flight"]["crashed"]
    # Fig. 10 (failure alone): roll jump and recovery of the paper's order (12°, 0.5 s)
    (f10,) = s["flights"]["fig10"]
    assert 4.0 < f10["roll_jump_deg"] < 15.0 and f10["recovery_s"] < 1.0


def test_close_the_loop_hex_pid_falls_reconfigured_holds(tmp_path):
    """Rotor 5 fails at 1 s: the PID (nominal allocation) loses 1.6 m and hits the floor while
    spinning; the reconfigured backstepping SMC (bank + yaw-rate damping) keeps |φ|, |θ| < 12°.

    The hex's CoM rests 0.32 m above the floor on its skids; ``fell`` and the metrics'
    ``crashed`` flag both compare with that resting height (read from the model's collision
    geometry), so the PID's fall is a crash.
    """
    cl = _script("close_the_loop")
    assert cl.main(["--quick", "--sets", "--out", str(tmp_path), "--jobs", "1"]) == 0
    s = json.loads((tmp_path / "closed_loop.json").read_text())
    rows = {r["case"]: r for r in s["hex"]}
    pid, rec = rows["pid"], rows["bsmc_damped"]
    assert pid["rest_height_m"] == pytest.approx(0.32, abs=0.01)
    assert pid["fell"] and pid["crashed"] and pid["altitude_loss_m"] > 1.2
    assert abs(pid["yaw_rate_final"]) > 5.0  # spinning, no yaw authority left
    assert not rec["crashed"] and not rec["fell"]
    assert rec["altitude_loss_m"] < 0.3 and rec["max_tilt_deg"] < 12.0
    assert max(abs(v) for v in rec["roll_range_deg"] + rec["pitch_range_deg"]) < 12.0
    assert (tmp_path / "hex_failure.png").exists() and "(b) Tilted hex" in (
        tmp_path / "closed_loop.md").read_text()
