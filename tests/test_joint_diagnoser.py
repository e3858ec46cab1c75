"""The joint diagnoser of all rotors (controllers/observers/joint.py) in short MuJoCo flights.

Each flight is a shipped hover scenario with realistic sensor noise (gyro 0.003 rad/s,
accelerometer 0.03 m/s²) and the diagnoser at 1 kHz; the compiled callback unless a test says
otherwise (both callbacks run the same law, checked bit for bit below).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from controllers.observers.joint import JointEKF, JointGains
from uav_mj.errors import ConfigError
from uav_mj.metrics import compute_metrics
from uav_mj.scenario import load_scenario
from uav_mj.simulation import Simulation
from uav_mj.types import BIAS, CLASS_NAMES, GAIN_FAULT, HEALTHY, NOT_ISOLATED

pytestmark = pytest.mark.integration

JOINT = ("observer.enabled=true", 'observer.name="joint_ekf"', "observer.rate_hz=1000.0",
         "observer.gains={}")


def fly(repo, scenario: str, duration: float, *over: str, backend: str = "compiled"):
    sc = load_scenario(repo / "scenarios" / scenario, [*JOINT, f"sim.backend={backend}", *over],
                       duration=duration)
    sim = Simulation(sc)
    res = sim.run()
    return sim, res, compute_metrics(res)


def first_flag(res, j: int, t0: float, classes: tuple[int, ...]) -> float:
    """First time at or after t0 at which actuator j is in one of ``classes`` (nan: never)."""
    t, fc = res.trace["t"], res.trace["fault_class"]
    hit = np.flatnonzero((t >= t0) & np.isin(fc[:, j], classes))
    return float(t[hit[0]] - t0) if len(hit) else math.nan


def test_class_names_declared_once():
    # the joint diagnoser's classes are the shared declaration (the bank uses the first three)
    assert CLASS_NAMES[HEALTHY] == "healthy" and CLASS_NAMES[GAIN_FAULT] == "gain fault"
    assert CLASS_NAMES[BIAS] == "bias" and CLASS_NAMES[NOT_ISOLATED] == "not isolated"


def test_hex_two_losses_50ms_apart_both_isolated(repo):
    faults = ('faults=[{actuator="rotor2", type="loss", profile={kind="step", t0=1.0, '
              'value=0.25}}, {actuator="rotor4", type="loss", profile={kind="step", t0=1.05, '
              'value=0.25}}]')
    _, res, m = fly(repo, "hex_hover.toml", 1.6, faults)
    fc = res.trace["fault_class"]
    assert list(fc[-1]) == [0, GAIN_FAULT, 0, GAIN_FAULT, 0, 0]
    assert m["false_alarm_count"] == 0 and m["missed_detection_count"] == 0
    for f, j, t0 in zip(m["faults"], (1, 3), (1.0, 1.05), strict=True):
        assert f["isolation_correct"], f
        assert f["detection_time_s"] <= 0.15
        assert first_flag(res, j, t0, (GAIN_FAULT,)) <= 0.15
        # β̂ at the end of the flight within 0.05 of the truth
        assert abs((1.0 - res.trace["est_gain"][-1, j]) - 0.25) < 0.05


def test_quad_bias_ramp_flagged_within_1s(repo):
    # +0.4 N ramped onto rotor 1 over 0.3 s at hover: more thrust than the command can give
    # through the effectiveness, so the diagnoser names it a bias (module docstring, 2.)
    faults = ('faults=[{actuator="rotor1", type="bias", profile={kind="ramp", t0=1.0, '
              'duration=0.3, value=0.4}}]')
    sim, res, m = fly(repo, "quad_hover.toml", 2.2, faults)
    dt_flag = first_flag(res, 0, 1.0, (BIAS, NOT_ISOLATED))
    assert dt_flag <= 1.0
    assert res.trace["fault_class"][-1, 0] == BIAS
    assert (res.trace["fault_class"][-1, 1:] == HEALTHY).all()
    assert m["false_alarm_count"] == 0
    assert sim.diagnosis.est_bias is not None
    assert 0.3 < sim.diagnosis.est_bias[0] < 0.5  # f̂ ≈ 0.4 N at the end of the ramp
    assert any("rotor1: bias" in text for _, text in res.events)


def test_healthy_noisy_windy_hex_no_alarm(repo):
    # s001's 3.2–4.0 m/s gusty wind and Pixhawk-class noise, no fault, 6 s
    _, res, m = fly(repo, "s001_flight.toml", 6.0, "faults=[]")
    assert not m["crashed"]
    assert m["false_alarm_count"] == 0 and res.events == []
    assert (res.trace["fault_class"] == HEALTHY).all()
    # the unseen wind drag goes into the external-force state, not into the rotors
    assert np.abs(res.trace["est_gain"][-1] - 1.0).max() < 0.1


def test_both_callbacks_same_bits(repo):
    faults = ('faults=[{actuator="rotor5", type="loss", profile={kind="step", t0=0.5, '
              'value=0.4}}]')
    out = {}
    for backend in ("python", "compiled"):
        sim, res, _ = fly(repo, "hex_hover.toml", 0.8, faults, backend=backend)
        out[backend] = (res.trace, res.events, sim.observer.kernel_S.copy(), sim.diagnosis)
    (tp, ep, sp, dp), (tc, ec, scs, dc) = out["python"], out["compiled"]
    for k in ("est_gain", "fault_class", "obs_telemetry", "thrust_cmd"):
        np.testing.assert_array_equal(tp[k], tc[k], err_msg=k)
    assert ep == ec and ep  # the fault was diagnosed, identically
    np.testing.assert_array_equal(sp, scs)
    np.testing.assert_array_equal(dp.est_bias, dc.est_bias)


def test_diagnosis_is_a_function_of_the_measurements_only(repo):
    # replay the flight's recorded sensor samples and commands into a fresh diagnoser that
    # never saw the simulation: the same diagnosis, step by step (the law reads nothing else)
    faults = ('faults=[{actuator="rotor3", type="loss", profile={kind="step", t0=0.4, '
              'value=0.3}}]')
    sim, res, _ = fly(repo, "quad_hover.toml", 0.7, faults)
    tr = res.trace
    from uav_mj.control import layout as lay

    meas = np.zeros((len(tr["t"]), lay.MEAS_N))
    for name, sl in lay.MEAS_SLICES.items():
        meas[:, sl] = tr[f"meas_{name}"]
    obs = JointEKF(sim.params, sim.observer.gains, sim.observer.dt)
    # the first bank step sees the command the flight starts from (data.ctrl after reset)
    sim.reset()
    u_prev = sim.data.ctrl.copy()
    # the last sample is the state at t = duration, recorded without a bank step
    n = len(tr["t"]) - 1
    est = np.empty_like(tr["est_gain"][:n])
    cls = np.empty_like(tr["fault_class"][:n])
    for j, t in enumerate(tr["t"][:n]):
        d = obs.step_arrays(float(t), meas[j], u_prev)
        est[j], cls[j] = d.est_gain, d.fault_class
        u_prev = tr["thrust_cmd"][j]
    np.testing.assert_array_equal(est, tr["est_gain"][:n])
    np.testing.assert_array_equal(cls, tr["fault_class"][:n])
    assert cls[-1, 2] == GAIN_FAULT


@pytest.mark.parametrize("key, value", [("q_gain", -1.0), ("attitude_tau", -0.01),
                                        ("attitude_tau", float("nan")), ("window", -0.1),
                                        ("p0_gain", 0.0), ("delta", float("nan"))])
def test_bad_gain_is_a_config_error(key, value):
    with pytest.raises(ConfigError, match=rf"observer\.gains\.{key}"):
        JointGains(**{key: value})


def test_unknown_gain_is_a_config_error():
    with pytest.raises(ConfigError, match="unknown key"):
        JointGains.from_dict({"S": 1.04})


def test_world_push_reported_as_external_acceleration(repo):
    # a 2 m/s² world-vertical push on the quad flying seed 000's helix (tilted, so a world
    # force and a common rotor bias can be told apart): est_accel carries it, the rotors end
    # healthy, and the two callbacks agree bit for bit. At the step the push looks like a
    # common rotor bias (flagged "bias" for 2.6 s with the scenario's residual_bounds = 0.5);
    # the tilt moves it into the external force, within 20 % 13 s after the step
    over = ("faults=[]", 'disturbances=[{kind="accel", axis="z", profile={kind="step", '
            't0=3.0, value=2.0}}]', "controller.knowledge=estimated")
    got = {}
    for backend in ("compiled", "python"):
        sim, res, _ = fly(repo, "s000_quad.toml", 16.0, *over, backend=backend)
        d = sim._diag
        assert d.est_accel is not None
        got[backend] = d.est_accel.copy()
        # the same estimate is in the trace (obs_telemetry dhat_*), sample by sample
        names = [str(n) for n in res.trace["obs_telemetry_names"]]
        dz = res.trace["obs_telemetry"][:, names.index("dhat_z")]
        t = res.trace["t"]
        assert dz[-1] == d.est_accel[2]
        assert abs(dz[(t > 2.0) & (t < 2.9)]).max() < 0.1  # before the push (after take-off)
        assert d.est_accel[2] == pytest.approx(2.0, rel=0.2)
        assert np.all(np.abs(d.est_accel[:2]) < 0.1)
        assert np.all(d.fault_class == HEALTHY)
    assert np.array_equal(got["compiled"], got["python"])


def _noisy_sensors(repo) -> list[str]:
    """Overrides giving a flight scenarios/s000_fault_noisy.toml's sensors."""
    import tomllib

    with (repo / "scenarios" / "s000_fault_noisy.toml").open("rb") as fh:
        tables = tomllib.load(fh)["sensors"]
    return [f"sensors.{n}.{k}={v!r}" for n, t in tables.items() for k, v in t.items()]


def _s000_rmse(repo, mode: str, *over: str) -> tuple[float, np.ndarray]:
    """RMSE of the position error after seed 000's fault (12 s), and the thrust commands."""
    sc = load_scenario(repo / "scenarios" / "s000_quad.toml",
                       [f"controller.knowledge={mode}", *(JOINT if mode == "estimated" else ()),
                        *over])
    res = Simulation(sc).run()
    t = res.trace["t"]
    e = np.linalg.norm(res.trace["pos_w"] - res.trace["ref_pos_w"], axis=1)[t >= 12.0]
    return float(np.sqrt(np.mean(e ** 2))), res.trace["wrench_cmd"][t >= 12.0, 0]


@pytest.mark.parametrize("noisy", [False, True], ids=["as_written", "sensor_noise"])
def test_estimated_mode_closes_most_of_the_oracle_gap_on_seed_000(repo, noisy):
    # seed 000's all-channel fault set as written (every rotor −36 %, thrust and torque biases,
    # the paper's disturbances d1 … d4), noise-free and with s000_fault_noisy.toml's sensors:
    # RGFTSMC with the joint diagnoser's ĝ, f̂ and external acceleration, its robust terms
    # bounding the estimate's error (residual_bounds = 0.3), recovers ≥ 80 % of the oracle's
    # improvement over the bounds alone
    noise = _noisy_sensors(repo) if noisy else []
    rmse = {mode: _s000_rmse(repo, mode, *noise)[0]
            for mode in ("oracle", "bounds", "estimated")}
    share = (rmse["bounds"] - rmse["estimated"]) / (rmse["bounds"] - rmse["oracle"])
    assert share >= 0.8, rmse
    if noisy:
        # the full Assumption 2 bound on top of the estimate: its switching term chatters with
        # the velocity noise, the thrust command spreads over ±2 N, the rotors saturate and the
        # horizontal tracking doubles (the share falls below half)
        full, thrust = _s000_rmse(repo, "estimated", *noise, "controller.residual_bounds=1.0")
        assert (rmse["bounds"] - full) / (rmse["bounds"] - rmse["oracle"]) < 0.5, (full, rmse)
        assert thrust.std() > 1.0


def test_robust_bounds_shrink_only_for_what_the_observer_estimates(repo):
    # controller.residual_bounds scales bounds_F when the observer estimates the rotor biases,
    # bounds_D on z when it estimates the external acceleration; never the torque disturbances,
    # never for the seed 001 bank (it estimates neither), never outside estimated mode
    from uav_mj.simulation import build_laws

    path = repo / "scenarios" / "s000_quad.toml"
    bf, bd = (1.25, 0.000184, 0.00384, 0.00312), (5.0, 0.5, 2.0, 1.5)

    def bounds(*over: str):
        sc = load_scenario(path, ["controller.residual_bounds=0.25", *over])
        sim = Simulation(sc)
        return sim.controller.ctx.bounds, build_laws(sc, sim.params).controller.ctx.bounds

    def check(flights, want_f, want_d):
        for got in flights:  # the flight's controller, and build_laws' alone
            got_f, got_d = got.F, got.D
            assert got_f == pytest.approx(want_f) and got_d == pytest.approx(want_d)

    scaled = [0.25 * v for v in bf]
    check(bounds("controller.knowledge=estimated", *JOINT), scaled, (1.25, *bd[1:]))
    check(bounds("controller.knowledge=estimated", *JOINT, "observer.gains.report_accel=false"),
          scaled, bd)
    # the seed 001 bank
    check(bounds("controller.knowledge=estimated", "observer.enabled=true",
                 "observer.rate_hz=1000.0"), bf, bd)
    check(bounds("controller.knowledge=bounds", *JOINT), bf, bd)


def test_report_force_and_report_accel_exclusive():
    with pytest.raises(ConfigError, match="report_accel"):
        JointGains(report_force=True)
    JointGains(report_force=True, report_accel=False)


def test_attitude_noise_does_not_move_the_force_into_the_rotors(repo):
    # replay seed 000's helix flight (the 5 m/s² push, all four rotors degraded) with 3 mrad of
    # white attitude noise added: with the diagnoser's own attitude (gyro + measurement, τ =
    # 0.05 s) the push estimate stays put; using the measured attitude as is, the noise pulls
    # it into the rotors' common bias (errors in the rotation of the force into body axes)
    from dataclasses import replace

    from uav_mj.control import layout as lay

    # the measurements of a flight with the full robust bounds: its livelier thrust separates
    # the push from the rotors' biases sooner (d̂₁ 4.8 at 14–16 s; 4.5 with residual_bounds 0.5)
    sim, res, _ = fly(repo, "s000_quad.toml", 16.0, "controller.knowledge=estimated",
                      "controller.residual_bounds=1.0")
    tr = res.trace
    n = len(tr["t"]) - 1
    meas = np.zeros((n, lay.MEAS_N))
    for name, sl in lay.MEAS_SLICES.items():
        meas[:, sl] = tr[f"meas_{name}"][:n]
    rng = np.random.default_rng(3)
    w = rng.normal(size=(n, 3)) * 0.003
    th = np.linalg.norm(w, axis=1)
    a, (x, y, z) = np.cos(th / 2), (np.sin(th / 2) / th * w.T)
    q0 = meas[:, lay.M_QUAT:lay.M_QUAT + 4].T.copy()
    noisy = meas.copy()
    qw, qx, qy, qz = q0
    noisy[:, lay.M_QUAT:lay.M_QUAT + 4] = np.stack([  # q ⊗ δq
        qw * a - qx * x - qy * y - qz * z, qw * x + qx * a + qy * z - qz * y,
        qw * y - qx * z + qy * a + qz * x, qw * z + qx * y - qy * x + qz * a], 1)

    def push(m, gains):
        obs = JointEKF(sim.params, gains, sim.observer.dt)
        sim.reset()
        u, d = sim.data.ctrl.copy(), []
        for j, t in enumerate(tr["t"][:n]):
            d.append(obs.step_arrays(float(t), m[j], u).est_accel[2])
            u = tr["thrust_cmd"][j]
        return float(np.mean(np.asarray(d)[tr["t"][:n] > 14.0]))

    g = sim.observer.gains
    clean = push(meas, g)
    assert clean == pytest.approx(5.0, rel=0.1)
    assert push(noisy, g) == pytest.approx(clean, rel=0.02)
    assert push(noisy, replace(g, attitude_tau=0.0)) < 0.85 * clean
