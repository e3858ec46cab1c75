"""Seed 000 (Zhang, Wu, Zheng, CTA 2023) reproduced in MuJoCo: S000-fault on the wrench benchmark
and, scaled, on the Pixhawk quad (``docs/seed000.md``).

Flights are shortened where the claim allows it (the faults stay at the paper's t = 12 s; a
flight ends 4 s after them). Every bound below is stated with the reason it is what it is.
"""

from __future__ import annotations

import json
import math
import tomllib

import numpy as np
import pytest

from scripts.reproduce_s000 import FT_EPS, finite_time_rows
from scripts.reproduce_s000 import main as reproduce_main
from uav_mj.analysis import total_variation_rate
from uav_mj.faults import FaultLayer
from uav_mj.metrics import compute_metrics
from uav_mj.scenario import load_scenario
from uav_mj.sensors import SensorsSpec
from uav_mj.simulation import Simulation
from uav_mj.trace import load_trace

pytestmark = pytest.mark.integration

T_F = 12.0
NO_FAULTS = ["faults=[]", "disturbances=[]"]
SAT = ['controller.gains.switching="sat"', 'controller.gains.switching_pos="theta"']


def other(name: str) -> list[str]:
    return [f'controller.name="{name}"', "controller.gains={}", 'controller.knowledge="none"']


def fly(repo, name: str, overrides=(), duration: float = T_F + 4.0):
    sc = load_scenario(repo / "scenarios" / f"{name}.toml", list(overrides), duration=duration)
    res = Simulation(sc).run()
    assert not res.diverged, res.divergence
    return res


def err_norm(tr) -> np.ndarray:
    return np.linalg.norm(tr["pos_w"] - tr["ref_pos_w"], axis=1)


# ------------------------------------------------------------------------------ scenario files


def test_s000_fault_is_the_papers_scenario(repo):
    """SPEC §6 S000-fault, key by key (the scenario file is the reproduction's contract)."""
    sc = load_scenario(repo / "scenarios" / "s000_fault.toml")
    assert sc.sim.airframe == "wrench_quad" and sc.initial.pos_w == (0.0, 0.0, 0.0)
    assert sc.reference.kind == "helix" and sc.reference.yaw == pytest.approx(math.pi / 3)
    assert sc.controller.name == "rgftsmc" and sc.controller.knowledge == "oracle"
    sim = Simulation(sc)
    ref = sim.reference(2.0)
    assert ref.pos_w == pytest.approx([math.cos(2.0), math.sin(2.0) + 2.0, 7.0])
    layer = FaultLayer(sim.model, sc.faults)
    for t in (11.999, 12.0, 13.7):
        layer.apply(t)
        on = t >= T_F
        assert layer.gain == pytest.approx([0.52, 0.64, 0.64, 0.64] if on else [1.0] * 4)
        bias = [4.0, 0.1 * math.sin(0.1 * math.pi * t), 2.0, 3.0 * math.sin(0.3 * math.pi * t)]
        assert layer.bias == pytest.approx(bias if on else [0.0] * 4, abs=1e-12)
        dist = [5.0, 0.5, 2.0 * math.sin(0.5 * math.pi * t), 1.5]
        assert sim.env.disturbance(t) == pytest.approx(dist if on else [0.0] * 4, abs=1e-12)
    assert sc.controller.bounds_F == (4.0, 0.1, 2.0, 3.0)
    assert sc.controller.bounds_D == (5.0, 0.5, 2.0, 1.5)
    g = sc.controller.gains  # Table 2
    assert (g["delta_pos"], g["sigma_pos"], g["k_pos"], g["eta_pos"]) == (1.0, 1.0, 5.0, 0.1)
    assert (g["delta_att"], g["sigma_att"], g["k_att"], g["eta_att"]) == (15.0, 13.0, 60.0, 0.1)
    assert (g["m_pos"], g["n_pos"], g["m_att"], g["n_att"], g["tau"]) == (15, 13, 15, 13, 0.015)
    assert g["switching"] == "theta"
    assert sc.sensors == SensorsSpec()  # noise-free, as the paper (noisy: s000_fault_noisy)


def test_noisy_variant_differs_only_in_sensors(repo):
    a = tomllib.loads((repo / "scenarios" / "s000_fault.toml").read_text())
    b = tomllib.loads((repo / "scenarios" / "s000_fault_noisy.toml").read_text())
    for d in (a, b):
        for k in ("name", "description", "sensors"):
            d.pop(k, None)
    assert a == b


def test_quad_faults_are_the_channel_faults_scaled(repo):
    """s000_quad's rotor faults, through the quad's allocation matrix B4, give seed 000's channel
    faults scaled to the quad: every channel at 1 − 0.36 (a rotor loss scales thrust and torque
    together, so ρ1 = 0.36, not 0.48), bias accelerations kept: f1/m (2 m/s²) and f_j/I_j."""
    sc = load_scenario(repo / "scenarios" / "s000_quad.toml")
    sim = Simulation(sc)
    P = sim.params
    layer = FaultLayer(sim.model, sc.faults)
    m_w, I_w = 2.0, np.array([1.25, 1.25, 2.5])
    I_q = np.diag(P.inertia)
    for t in (12.0, 13.3, 17.9):
        layer.apply(t)
        assert layer.gain == pytest.approx([0.64] * 4)
        fb = np.asarray(P.B4) @ layer.bias
        f_w = np.array([4.0, 0.1 * math.sin(0.1 * math.pi * t), 2.0,
                        3.0 * math.sin(0.3 * math.pi * t)])
        assert fb[0] / P.mass == pytest.approx(f_w[0] / m_w, rel=1e-9)
        assert fb[1:] / I_q == pytest.approx(f_w[1:] / I_w, rel=2e-4, abs=1e-9)
    layer.apply(11.9)
    assert not layer.bias.any() and (layer.gain == 1.0).all()


# ------------------------------------------------------------------------------ S000 flights


def test_rgftsmc_theta_oracle_through_the_faults_and_chatters_less_than_sgn(repo):
    """S000-fault, RGFTSMC-Θ with the fault truth (as the paper assumes).

    Bound: |e| ≤ 5 mm from the onset to the end, ≤ 2 mm in the last 2 s. Why: the oracle
    divides out ρ and removes f1, d1 exactly (eq. 36), so what is left is the attitude loop's
    residual (φ̇d = θ̇d = 0 in the law, ≈ 4 mrad) seen through the position loop, ≈ 1 mm before
    the fault, plus the transient of the φd, θd jump at 12 s (d1 halves the needed thrust, so
    the same horizontal acceleration needs twice the tilt): measured 2.9 mm peak, 1.0 mm at the
    end. Chattering: the sgn variant (eq. 11 as printed) switches its D + F/I + η terms at the
    control rate; Θ's total variation of the torque commands is < 5 % of sgn's (measured < 1 %).
    """
    th = fly(repo, "s000_fault")
    sg = fly(repo, "s000_fault", ['controller.gains.switching="sgn"'])
    t, e = th.trace["t"], err_norm(th.trace)
    after = t >= T_F
    assert e[after].max() < 5e-3, e[after].max()
    assert e[t >= t[-1] - 2.0].max() < 2e-3
    assert e[(t >= 8.0) & (t < T_F)].max() < 2e-3  # tracking before the fault
    assert compute_metrics(th)["knowledge"] == "oracle"  # the metrics say which mode ran
    for sl in (slice(None), after):
        tv_th = total_variation_rate(th.trace["wrench_cmd"][sl, 1:], t[sl]).sum()
        tv_sg = total_variation_rate(sg.trace["wrench_cmd"][sl, 1:], sg.trace["t"][sl]).sum()
        assert tv_th < 0.05 * tv_sg, (tv_th, tv_sg)


def test_bounds_mode_stays_stable_through_the_faults(repo):
    """knowledge = "bounds": only F, D (Assumption 2), ρ taken as 0 — what a vehicle has before
    diagnosis. It stays stable; the loss ρ1 = 0.48 and the bias are countered only by
    (D1 + F1/m) Θ(s_z) and the reaching law, and Θ < 1 needs |s| ≫ τ to produce its full gain,
    so a residual remains: measured ≈ 9 mm, constant (not growing). Bound: < 2 cm from the
    onset, and the last second no worse than the second after the transient."""
    res = fly(repo, "s000_fault", ['controller.knowledge="bounds"'])
    t, e = res.trace["t"], err_norm(res.trace)
    assert compute_metrics(res)["knowledge"] == "bounds"
    assert e[t >= T_F].max() < 0.02
    assert e[t >= t[-1] - 1.0].max() <= 1.05 * e[(t >= T_F + 2) & (t < T_F + 3)].max()
    assert (res.trace["ctrl_telemetry"][:, 6:10] == 0).all()  # ρ never read


def test_rgftsmc_theta_oracle_on_the_quad_through_the_scaled_faults(repo):
    """S000-quad: every rotor at 64 %, rotor biases with seed 000's bias accelerations,
    the paper's disturbances; RGFTSMC-Θ (attitude gains 8 / 6 / 15), oracle: the allocator uses
    the true rotor gains and biases. Bound: peak |e| after the onset < 2.5 cm (measured 13 mm:
    the 30 ms motor lag, which no law here models, delays the response to the step), < 1 cm in
    the last 2 s (measured ≈ 3 mm). If the controller also removed the thrust bias (the
    allocator already does), z would sit 0.17 m off."""
    res = fly(repo, "s000_quad")
    t, e = res.trace["t"], err_norm(res.trace)
    assert e[t >= T_F].max() < 0.025, e[t >= T_F].max()
    assert e[t >= t[-1] - 2.0].max() < 0.01
    assert (res.trace["thrust_cmd"] <= 5.0).all()


CONTROLLERS = {
    # name: (overrides, bound on |e| from t = 6 s, m)
    "rgftsmc_theta": ([], 0.005),
    "rgftsmc_sat": (SAT, 0.005),
    "rbf_smc": (other("rbf_smc"), 0.02),
    "nftsmc": (other("nftsmc"), 0.02),
    "tsmc": (other("ftsmc"), 0.02),
    "pid": (other("pid"), 0.05),
}


@pytest.mark.parametrize("scenario", ["s000_fault", "s000_quad"])
def test_every_comparison_controller_flies_the_fault_free_helix(repo, scenario):
    """From the origin (errors 1, 2, 5 m and π/3), fault-free, every controller of the
    comparison tracks the helix from t = 6 s within: RGFTSMC 5 mm (measured ≤ 1 mm wrench,
    3 mm quad), the other SMCs 2 cm (RBF-SMC ≈ 1 cm: its boundary layer φ = 0.2 m/s; NFTSMC
    ≈ 1.6 cm: the ESO lags the helix's rotating acceleration; TSMC 4 mm), PID 5 cm (≈ 4.5 cm:
    no acceleration feed-forward through the attitude loop)."""
    for key, (ov, bound) in CONTROLLERS.items():
        res = fly(repo, scenario, NO_FAULTS + ov, duration=8.0)
        t, e = res.trace["t"], err_norm(res.trace)
        assert e[t >= 6.0].max() < bound, (key, e[t >= 6.0].max())


# ------------------------------------------------------------------------------ finite time


def test_finite_time_bound_per_channel_with_eq12_reference_derivatives(repo):
    """Lemma 1 (eq. 14) with eq. 11's reaching, per channel, fault-free, from x0 = the state when
    no command is limited any more (``scripts/reproduce_s000.finite_time_rows`` says why that
    is the initial state in this cascade). With the desired-attitude derivatives of eq. 12
    (filtered), every channel reaches |e| ≤ 1 mm / 1 mrad within t_r + t_s.

    And as the paper states it, from t = 0 with no actuator limits: the position channels still
    converge within eq. 11 + eq. 14 (the bound is loose: 6–7 s against 3–4 s), the attitude
    channels do not (≈ 0.9 s against ≈ 0.5 s) — the ±100 N·m clip of the first 0.5–0.9 s, which
    the paper's unconstrained analysis does not have.
    """
    res = fly(repo, "s000_fault", [*NO_FAULTS, 'controller.gains.attitude_derivative="filtered"'],
              duration=8.0)
    rows = finite_time_rows(res)
    assert [r["eps"] for r in rows] == list(FT_EPS)
    for r in rows:
        assert 0.5 < r["t0"] < 1.5
        assert r["holds"] and r["t_meas"] <= r["bound"], r
        assert r["residual"] < r["eps"]
    for r in rows[:3]:
        assert r["t_meas0"] < r["t_paper"], r
    for r in rows[3:5]:  # roll, pitch: saturated at first
        assert r["t_meas0"] > r["t_paper"], r


def test_finite_time_without_reference_derivatives_fails_only_for_roll_and_pitch(repo):
    """The scenarios' choice θ̇d = θ̈d = 0 (noise robustness, controllers/README.md) drops the
    moving reference's derivatives from eq. 12, so the roll/pitch loops are no longer the
    designed ṡ = −ks − ηΘ(s): they settle to a residual of a few mrad (measured 3–4 mrad) and
    never reach 1 mrad — pinned here, explained in docs/seed000.md. Position and yaw (constant
    ψd) still meet the bound."""
    res = fly(repo, "s000_fault", [*NO_FAULTS, 'controller.gains.attitude_derivative="zero"'],
              duration=8.0)
    rows = {r["channel"]: r for r in finite_time_rows(res)}
    for ch in ("x", "y", "z", "yaw"):
        assert rows[ch]["holds"], rows[ch]
    for ch in ("roll", "pitch"):
        r = rows[ch]
        assert not r["holds"] and math.isnan(r["t_meas"])
        assert 1e-3 < r["residual"] < 1e-2, r


# ------------------------------------------------------------------------------ the script


def _row_line(md: str, label: str) -> str:
    lines = [ln for ln in md.splitlines() if ln.startswith(f"| {label} |")]
    assert len(lines) == 1, (label, lines)
    return lines[0]


def test_reproduce_script_quick(tmp_path):
    out = tmp_path / "s000"
    only = ["rgftsmc_theta", "rgftsmc_sgn", "tsmc", "rgftsmc_theta_bounds",
            "rgftsmc_theta_estimated", "ft_zero"]
    args = ["--quick", "--out", str(out), "--jobs", "1"]
    for k in only:
        args += ["--only", k]
    assert reproduce_main(args) == 0
    summary = json.loads((out / "table.json").read_text())
    assert set(summary) == {"s000_fault", "s000_quad"}
    for scen, s in summary.items():
        md = (out / scen / "table.md").read_text()
        assert md in (out / "table.md").read_text()
        for fig in ("fig3_position", "fig4_trajectory_3d", "fig5_attitude",
                    "fig6_attitude_error", "fig7_position_error", "fig_chattering",
                    "fig_modes"):
            p = out / scen / f"{fig}.png"
            assert p.stat().st_size > 10_000, p
        assert "rgftsmc_theta_estimated" in s["skipped"]  # the hook: no observer bank yet
        assert "not run" in _row_line(md, "RGFTSMC-Θ, estimated")
        for key, run in s["runs"].items():
            if run["group"] == "finite_time":
                assert len(run["finite_time"]) == 6
                continue
            row = run["row"]
            tr = load_trace(f"{run['folder']}/trace.npz")
            meta = json.loads((out / "runs" / scen / key / "metrics.json").read_text())
            assert meta["knowledge"] == row["knowledge"]
            # recompute from the trace with plain numpy, not with the script's function
            t = tr["t"]
            e = tr["pos_w"] - tr["ref_pos_w"]
            post = t >= 4.0
            rmse_after = math.sqrt(np.mean(np.sum(e[post] ** 2, axis=1)))
            peak_after = np.linalg.norm(e[post], axis=1).max()
            tv = np.abs(np.diff(tr["wrench_cmd"][:, 1:], axis=0)).sum() / (t[-1] - t[0])
            assert row["rmse_after"] == pytest.approx(rmse_after, rel=1e-12)
            assert row["peak_after"] == pytest.approx(peak_after, rel=1e-12)
            assert row["tv_tau"] == pytest.approx(tv, rel=1e-9)
            assert row["t_fault"] == 4.0 and row["duration"] == pytest.approx(6.0)
            line = _row_line(md, run["label"])
            cells = [c.strip() for c in line.strip("|").split("|")]
            assert cells[1] == row["knowledge"]
            assert cells[5] == f"{rmse_after * 1e3:.2f}"
            assert cells[6] == f"{peak_after * 1e3:.1f}"
            assert cells[10] == f"{tv:.1f}"
            assert cells[14] == "no"
