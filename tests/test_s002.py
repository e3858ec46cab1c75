"""Seed 002 in MuJoCo: the S002 step flown by FTSMC (``scenarios/s002_step*.toml``).

What ``docs/seed002.md`` states, checked on the scenario files themselves (overrides only for
noise-free / sgn / shorter flights): settling and peak torque with sensor noise, the 30 % rotor
loss, sat against sgn chattering, the eq. 25 finite-time check, and the reproduction script.
"""

from __future__ import annotations

import importlib.util
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from controllers.smc import ftsmc_reaching_time
from uav_mj.analysis import step_metrics, total_variation_rate
from uav_mj.scenario import load_scenario
from uav_mj.simulation import Simulation
from uav_mj.trace import load_trace

pytestmark = pytest.mark.integration

REPO = Path(__file__).resolve().parent.parent
STEP = REPO / "scenarios" / "s002_step.toml"
LOSS = REPO / "scenarios" / "s002_step_loss.toml"
NOISE_FREE = ["sensors={}"]
SGN = ["controller.gains.switching=sgn"]
#: Seed 002 §4: 5 N × 0.1275 m.
LIMIT_NM = 0.6375


def _script():
    """``scripts/reproduce_s002.py`` as a module (scripts/ is not a package)."""
    if "reproduce_s002" not in sys.modules:
        spec = importlib.util.spec_from_file_location("reproduce_s002",
                                                      REPO / "scripts" / "reproduce_s002.py")
        mod = importlib.util.module_from_spec(spec)
        sys.modules["reproduce_s002"] = mod  # its dataclasses look their module up
        spec.loader.exec_module(mod)
    return sys.modules["reproduce_s002"]


_FLIGHTS: dict[tuple, object] = {}


def fly(path: Path, overrides=(), duration=None):
    """One flight per (file, overrides, duration), shared by the tests of this module."""
    key = (str(path), tuple(overrides), duration)
    if key not in _FLIGHTS:
        res = Simulation(load_scenario(path, list(overrides), duration=duration)).run()
        assert not res.diverged, res.divergence
        _FLIGHTS[key] = res
    return _FLIGHTS[key]


def _steps(tr):
    t = tr["t"]
    out = {a: step_metrics(t, tr["pos_w"][:, i], 0.0, 1.0) for i, a in enumerate("xyz")}
    out["yaw"] = step_metrics(t, tr["euler_rpy"][:, 2], 0.0, 0.3)
    return out


def test_scenario_is_the_paper_setup():
    sc = load_scenario(STEP)
    assert sc.sim.airframe == "pixhawk_quad" and sc.controller.name == "ftsmc"
    assert sc.controller.rate_hz == 1000.0 and sc.controller.gains["switching"] == "sat"
    assert sc.initial.pos_w == (0.0, 0.0, 0.0) and sc.initial.rpy == (0.0, 0.0, 0.0)
    assert sc.reference.kind == "step" and sc.reference.t0 == 0.0
    assert sc.reference.pos_w == (1.0, 1.0, 1.0) and sc.reference.yaw == 0.3
    s = sc.sensors
    assert (s.gyro.noise_std, s.accelerometer.noise_std, s.attitude.noise_std) == (
        0.003, 0.03, 0.002)
    assert (s.position.noise_std, s.position.rate_hz) == (0.001, 100.0)
    assert (s.velocity.noise_std, s.velocity.rate_hz) == (0.005, 100.0)
    loss = load_scenario(LOSS)
    assert loss.controller == sc.controller and loss.sensors == sc.sensors
    (f,) = loss.faults
    assert (f.actuator, f.type, f.profile.kind, f.t0, f.profile.value) == (
        "rotor1", "loss", "step", 3.0, 0.3)


def test_step_settles_with_noise_and_peak_torque_like_the_paper():
    """docs/seed002.md: with noise, x, y, z settle (2 %) within 1.6 s with < 1 % overshoot,
    ψ within 1.2 s with < 10 % overshoot; peak roll/pitch torque ≈ the paper's 0.3 N·m
    (0.25–0.35), below the 0.6375 N·m limit; the yaw torque stays off its 0.0994 N·m limit."""
    res = fly(STEP)
    tr = res.trace
    m = _steps(tr)
    for a in "xyz":
        assert m[a].settling_s <= 1.6, (a, m[a])
        assert m[a].overshoot_pct < 1.0, (a, m[a])
        assert m[a].steady_state_error < 1e-3, (a, m[a])  # 1 mm (mocap noise is 1 mm)
    assert m["yaw"].settling_s <= 1.2 and m["yaw"].overshoot_pct < 10.0, m["yaw"]
    peak = np.abs(tr["wrench_cmd"][:, 1:4]).max(axis=0)
    assert peak[:2].max() < LIMIT_NM
    assert 0.25 < peak[:2].max() < 0.35, peak
    assert peak[2] < 0.09, peak  # 0.0994 N·m is the yaw limit of this quad
    # the actuators really delivered it: no rotor pinned at 0 or 5 N for long
    u = tr["thrust_cmd"]
    assert ((u <= 1e-9) | (u >= 5.0 - 1e-9)).mean() < 0.01


def test_30_percent_loss_of_rotor1_leaves_a_stated_offset():
    """docs/seed002.md: after the 30 % loss of rotor 1 at 3 s the quad stays up and settles
    within 1 s on a steady offset — x ≈ +21 mm, z ≈ −28 mm, y ≈ +6 mm, ψ ≈ −16 mrad (FTSMC with
    a boundary layer has no integral action) — so x and z leave the 2 % band for good; the
    pitch loop holds θ − θd ≈ 80 mrad to produce the torque the weak rotor no longer gives."""
    res = fly(LOSS)
    tr = res.trace
    t = tr["t"]
    e = tr["pos_w"] - tr["ref_pos_w"]
    before = (t > 2.0) & (t < 3.0)
    assert np.abs(e[before]).max() < 0.01  # settled before the fault, as the nominal flight
    after = t >= 3.0
    tail = t >= t[-1] - 1.0
    assert np.linalg.norm(e[after], axis=1).max() < 0.05
    off = e[tail].mean(axis=0)
    assert 0.015 < off[0] < 0.03, off
    assert 0.0 < off[1] < 0.012, off
    assert -0.04 < off[2] < -0.02, off
    yaw_off = (tr["euler_rpy"][tail, 2] - 0.3).mean()
    assert -0.025 < yaw_off < -0.008, yaw_off
    # on the offset within 1 s of the fault (±5 mm), and it stays there
    for i in range(3):
        bad = np.flatnonzero(after & (np.abs(e[:, i] - off[i]) > 0.005))
        assert len(bad) and t[bad[-1]] - 3.0 < 1.0, (i, t[bad[-1]] if len(bad) else None)
    m = _steps(tr)
    assert math.isnan(m["x"].settling_s) and math.isnan(m["z"].settling_s)  # no silent success
    dth = (tr["euler_rpy"][tail, 1] - tr["desired_rpy"][tail, 1]).mean()
    assert 0.05 < dth < 0.1, dth
    # the law raises rotor 1's command until its 70 % thrust matches the others'
    u = tr["thrust_cmd"][tail].mean(axis=0)
    assert u[0] * 0.7 == pytest.approx(u[1:].mean(), rel=0.03), u
    assert np.abs(tr["wrench_cmd"][:, 1:3]).max() < LIMIT_NM


def test_sat_chatters_less_than_sgn_on_the_same_flight():
    """Same scenario, seed and noise; only w(s) changes. Total variation of the torque commands
    per second over the 6 s flight: sat (eq. 29) ≥ 1.6× lower than sgn (eq. 19) with sensor
    noise (measured ≈ 2×: the noise feeds both), ≥ 10× lower noise-free (measured ≈ 27×)."""
    for over, ratio in (([], 1.6), (NOISE_FREE, 10.0)):
        tv = {}
        for name, sw in (("sat", []), ("sgn", SGN)):
            tr = fly(STEP, [*sw, *over]).trace
            tv[name] = total_variation_rate(tr["wrench_cmd"][:, 1:4], tr["t"])
        assert tv["sgn"].sum() > ratio * tv["sat"].sum(), (over, tv)
        assert np.all(tv["sgn"] > tv["sat"]), (over, tv)


def test_finite_time_reaching_within_eq25_bound():
    """Seed 002 eq. 25 on each attitude channel, noise-free (docs/seed002.md, "Finite-time").

    s0 = s at t = 0: yaw from the ψd = 0.3 rad step (constant reference afterwards), roll and
    pitch from the initial state of their own surfaces (φd(0), θd(0) = the position loop's first
    tilt command). Measured: the first time |s| ≤ δ (sat) or s changes sign (sgn). It must not
    exceed the eq. 25 bound from s0, and the check must not be vacuous (|s0| > δ).

    The premise |Δ| ≤ D of eqs. 21–25 does NOT hold during the reaching phase (the 30 ms motor
    lag alone gives |Δ| up to 90–130 rad/s² against D = 40 while the rotors spin up); asserted
    here so that the doc's statement stays true. From the time the premise does hold to the end
    (t_premise), eq. 24 makes the boundary layer invariant: |s| ≤ δ from then on.
    """
    mod = _script()
    for sw in ([], SGN):
        res = fly(STEP, [*NOISE_FREE, *sw], duration=2.0)
        tr, g = res.trace, res.scenario.controller.gains
        rows = mod.reaching_rows(tr, g, res.params.B4, np.diag(res.params.inertia))
        names = [str(n) for n in tr["ctrl_telemetry_names"]]
        for j, row in enumerate(rows):
            ch = row["channel"]
            s = tr["ctrl_telemetry"][:, names.index(f"s_{ch}")]
            k1, k2, D = (np.broadcast_to(g[n], 3)[j] for n in ("k1_att", "k2_att", "D_att"))
            delta = np.broadcast_to(g["delta_att"], 3)[j]
            bound = ftsmc_reaching_time(s[0], k1, k2, g["r_att"])
            if g["switching"] == "sat":
                hit = np.flatnonzero(np.abs(s) <= delta)
                assert abs(s[0]) > delta, (ch, s[0])  # not vacuous: starts outside the layer
            else:
                hit = np.flatnonzero(np.sign(s) != np.sign(s[0]))
            t_meas = tr["t"][hit[0]]
            assert t_meas == pytest.approx(row["t_meas"]) and bound == pytest.approx(
                row["t_bound"])
            assert 0.0 < t_meas <= bound, (g["switching"], ch, t_meas, bound)
            assert row["max_delta_lag"] > D, row  # the premise fails: motor lag (documented)
            if g["switching"] == "sat":
                assert row["t_premise"] < 1.5, row
                # invariance of the layer once |Δ| ≤ D; one 1 ms step of slack (|ṡ| δt)
                assert row["max_s_premise"] <= delta * 1.01, row


def _rows(md: str, heading: str) -> list[list[str]]:
    part = md.split(f"### {heading}")[1].split("###")[0]
    out = []
    for line in part.splitlines():
        if line.startswith("| ") and not line.startswith("| case") and not line.startswith(
                "| axis"):
            out.append([c.strip() for c in line.strip().strip("|").split("|")])
    return out


def _num(cell: str) -> float:
    return math.nan if cell == "—" else float(cell)


def _close(cell: str, value: float, decimals: int) -> bool:
    x = _num(cell)
    if math.isnan(x) or not math.isfinite(value):
        return math.isnan(x) and not math.isfinite(value)
    return abs(x - value) <= 0.5 * 10**-decimals + 1e-9


def test_reproduce_script_quick(tmp_path):
    """``main(["--quick", "--out", tmp])`` writes Figs. 6–8 (and the extra figures) as PNG and
    table.md, whose numbers equal those recomputed here from each case's trace.npz."""
    mod = _script()
    out = tmp_path / "s002"
    assert mod.main(["--quick", "--out", str(out)]) == 0
    for name in ("fig6_position", "fig7_attitude", "fig8_torque", "fig_chattering",
                 "fig_reaching", "fig_loss"):
        p = out / f"{name}.png"
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 10_000, p
    md = (out / "table.md").read_text()
    data = json.loads((out / "table.json").read_text())
    labels = {c.label: c.key for c in mod.CASES}

    traces = {}
    for key in labels.values():
        traces[key] = load_trace(out / "runs" / key / "trace.npz")
        assert traces[key]["t"][-1] == pytest.approx(mod.QUICK_S)

    step = _rows(md, "Step response")
    assert len(step) == 4 * len(labels)
    for label, ax, rise, settle, over, sse in step:
        tr = traces[labels[label]]
        t = tr["t"]
        if ax == "ψ":
            y, target = tr["euler_rpy"][:, 2], 0.3
        else:
            y, target = tr["pos_w"][:, "xyz".index(ax)], 1.0
        m = step_metrics(t, y, float(y[0]), target)
        assert _close(rise, m.rise_s, 2) and _close(settle, m.settling_s, 2), (label, ax)
        assert _close(over, m.overshoot_pct, 1), (label, ax)
        assert _close(sse, m.steady_state_error * 1e3, 2), (label, ax)

    torque = _rows(md, "Actuator torques and chattering")
    assert len(torque) == len(labels)
    for label, *cells in torque:
        tr = traces[labels[label]]
        tau = tr["wrench_cmd"][:, 1:4]
        peak = np.abs(tau).max(axis=0)
        tv = total_variation_rate(tau, tr["t"])
        for i in range(3):
            assert _close(cells[i], peak[i], 3) and _close(cells[5 + i], tv[i], 2), label
        assert _close(cells[3], peak.max() / 0.3, 2) and _close(cells[4], peak.max() / LIMIT_NM,
                                                                2)
        assert peak[:2].max() < LIMIT_NM

    reach = _rows(md, "Finite-time check (attitude channels, noise-free)")
    assert len(reach) == 6
    for label, ch, e0, s0, target, t_meas, t_25, *_ in reach:
        key = labels[label]
        tr = traces[key]
        g = data[key]["gains"]
        j = ("roll", "pitch", "yaw").index(ch)
        s = tr["ctrl_telemetry"][:, [str(n) for n in tr["ctrl_telemetry_names"]].index(
            f"s_{ch}")]
        k1, k2 = (np.broadcast_to(g[n], 3)[j] for n in ("k1_att", "k2_att"))
        ref0 = tr["ref_yaw"][0] if ch == "yaw" else tr["desired_rpy"][0, j]
        assert _close(e0, tr["euler_rpy"][0, j] - ref0, 3)
        assert _close(s0, s[0], 3)
        bound = ftsmc_reaching_time(s[0], k1, k2, g["r_att"])
        assert _close(t_25, bound, 3)
        hit = (np.flatnonzero(np.abs(s) <= float(target)) if g["switching"] == "sat"
               else np.flatnonzero(np.sign(s) != np.sign(s[0])))
        assert _close(t_meas, tr["t"][hit[0]], 3)
        assert _num(t_meas) <= _num(t_25)

    loss = _rows(md, "30 % loss of rotor 1")
    tr = traces["sat-noise-loss"]
    tail = tr["t"] >= tr["t"][-1] - 1.0
    e = np.column_stack([tr["pos_w"] - tr["ref_pos_w"], tr["euler_rpy"][:, 2] - 0.3])
    for i, (ax, _mx, off, _t) in enumerate(loss):
        assert ax == mod.AXES[i]
        assert _close(off, e[tail, i].mean() * 1e3, 1), ax
