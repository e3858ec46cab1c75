"""The Gymnasium environment (uav_mj.gym): API conformance, determinism, faults through
``reset(options=...)``, a shipped controller as a policy, vector environments."""

from __future__ import annotations

import re
import runpy
import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import uav_mj.gym
from uav_mj.errors import ConfigError
from uav_mj.gym import ENV_IDS, GENERIC_ID, ControllerPolicy
from uav_mj.paths import SCENARIOS_DIR
from uav_mj.scenario import load_scenario
from uav_mj.simulation import fly

pytestmark = pytest.mark.integration

# check_env's only remarks on these envs: the observation is unbounded (sensor values are)
_UNBOUNDED = ("minimum value is -infinity", "maximum value is infinity")


def _rollout(env, actions, seed, options=None):
    obs, info = env.reset(seed=seed, options=options)
    out = [(obs, 0.0, info)]
    for a in actions:
        obs, r, term, trunc, info = env.step(a)
        out.append((obs, r, info))
        if term or trunc:
            break
    return out


@pytest.mark.parametrize("env_id", [e.id for e in ENV_IDS] + [GENERIC_ID])
def test_check_env_passes_for_every_registered_id(env_id):
    # the generic id flies the scenario it is given: the seed 002 FTSMC step here
    kw = {"scenario": SCENARIOS_DIR / "s002_step.toml"} if env_id == GENERIC_ID else {}
    env = gymnasium.make(env_id, overrides=["sim.duration_s=0.5"], **kw)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    other = [str(w.message) for w in caught if not any(s in str(w.message) for s in _UNBOUNDED)]
    assert not other, other
    n = env.unwrapped.sim.params.nu
    assert env.action_space.shape == (n,)
    assert env.observation_space.shape == (19,)  # MEAS_FIELDS: 3+3+3+3+4+3
    env.close()


def test_same_seed_same_episode_bit_for_bit_and_another_seed_differs():
    env_a = gymnasium.make("uav_mj/QuadTrack-v0")
    env_b = gymnasium.make("uav_mj/QuadTrack-v0")
    env_a.action_space.seed(3)
    actions = [0.3 * env_a.action_space.sample() - 0.2 for _ in range(40)]
    a = _rollout(env_a, actions, seed=11)
    b = _rollout(env_b, actions, seed=11)
    assert len(a) == len(b) == 41
    for (oa, ra, ia), (ob, rb, ib) in zip(a, b, strict=True):
        assert np.array_equal(oa, ob) and ra == rb
        assert np.array_equal(ia["pos_w"], ib["pos_w"])
    # the sensor noise is the seed's: another seed, other observations from the first one on
    c = _rollout(env_b, actions[:5], seed=12)
    assert not np.array_equal(a[0][0], c[0][0])
    assert a[0][2]["seed"] != c[0][2]["seed"]


def test_a_fault_in_options_scales_the_rotor_force_by_one_minus_rho():
    """Same seed and actions, with and without a 30 % loss of rotor2 from t = 0: rotor2's
    force (MuJoCo's actuator_force) is 0.7 times the nominal episode's, the others are equal
    (the motor state follows the command, not the flight)."""
    rho = 0.3
    env = gymnasium.make("uav_mj/QuadHover-v0")
    e = env.unwrapped
    hover = e.normalise(e.sim.params.hover_ctrl)
    actions = [hover] * 20
    fault = {"actuator": "rotor2", "type": "loss",
             "profile": {"kind": "step", "t0": 0.0, "value": rho}}
    clean = _rollout(env, actions, seed=5)
    faulty = _rollout(env, actions, seed=5, options={"faults": [fault]})
    f0, f1 = clean[-1][2]["actuator_force"], faulty[-1][2]["actuator_force"]
    assert f0[1] > 1.0  # N: the rotor is lifting
    np.testing.assert_allclose(f1[1], (1.0 - rho) * f0[1], rtol=1e-12, atol=0.0)
    assert np.array_equal(np.delete(f1, 1), np.delete(f0, 1))
    assert faulty[-1][2]["fault_gain"][1] == pytest.approx(1.0 - rho)
    assert clean[-1][2]["fault_gain"][1] == 1.0
    # the next reset without options flies the scenario's own (empty) schedule again
    again = _rollout(env, actions, seed=5)
    assert np.array_equal(again[-1][2]["actuator_force"], f0)


def test_a_failed_rotor_at_hover_command_ends_the_episode():
    env = gymnasium.make("uav_mj/QuadHover-v0")
    e = env.unwrapped
    hover = e.normalise(e.sim.params.hover_ctrl)
    env.reset(seed=0, options={"faults": [{"actuator": "rotor1", "type": "failure", "t0": 0.0}]})
    for _ in range(500):
        _, _, term, trunc, info = env.step(hover)
        if term or trunc:
            break
    assert term and not trunc, "a quad without one rotor cannot hold the hover"
    assert info["fault_failed"][0] == 1.0
    assert info["termination"].startswith(("flipped", "crash", "out of bounds"))
    assert info["t"] < 2.0  # well before the 5 s of the scenario


def test_the_observation_carries_the_observer_banks_diagnosis_not_the_truth():
    """The hex with the EKF bank on: rotor2 fails at 0.3 s; 1.2 s later the observation's
    diagnosis part says rotor2 failed (class 2, estimated effectiveness ≈ 0), and the other
    rotors healthy. Before the failure it says healthy, while info carries the truth."""
    env = gymnasium.make("uav_mj/HexHover-v0", observe_diagnosis=True,
                         overrides=["observer.enabled=true", "sim.duration_s=1.5"])
    names = env.unwrapped.obs_names
    gain = [names.index(f"est_gain[rotor{i}]") for i in range(1, 7)]
    cls = [names.index(f"fault_class[rotor{i}]") for i in range(1, 7)]
    policy = ControllerPolicy(env)
    obs, info = env.reset(seed=0, options={
        "faults": [{"actuator": "rotor2", "type": "failure", "t0": 0.3}]})
    policy.reset()
    assert np.array_equal(obs[gain], np.ones(6)) and np.array_equal(obs[cls], np.zeros(6))
    done = False
    while not done:
        obs, _, term, trunc, info = env.step(policy(obs, info))
        done = term or trunc
    assert trunc and not term  # the PID holds the hex on five rotors
    assert info["fault_failed"][1] == 1.0
    assert list(obs[cls]) == [0, 2, 0, 0, 0, 0]
    assert obs[gain][1] < 0.05 and np.all(np.abs(np.delete(obs[gain], 1) - 1.0) < 0.05)
    with pytest.raises(ConfigError, match="observe_diagnosis needs an observer bank"):
        gymnasium.make("uav_mj/HexHover-v0", observe_diagnosis=True)


def test_a_shipped_controller_as_policy_flies_like_the_scripted_flight():
    """The cascaded PID of the QuadTrack scenario, computing the action from the observation
    and the reference at 200 Hz, tracks the 1 m circle with the RMS position error of the
    scripted flight (PID at 1 kHz on the Python callback) within 5 %."""
    spec = next(e for e in ENV_IDS if e.id == "uav_mj/QuadTrack-v0")
    over = ["sim.duration_s=2.0"]
    env = gymnasium.make(spec.id, frame_skip=5, overrides=over)
    policy = ControllerPolicy(env)
    obs, info = env.reset(seed=0)
    policy.reset()
    errs, done = [], False
    while not done:
        obs, _, term, trunc, info = env.step(policy(obs, info))
        errs.append(info["reward_terms"]["pos_err_m"])
        done = term or trunc
    assert trunc and not term and len(errs) == 400
    rmse_env = float(np.sqrt(np.mean(np.square(errs))))
    sc = load_scenario(SCENARIOS_DIR / spec.scenario, [*spec.overrides, *over,
                                                       "sim.backend=python"])
    tr = fly(sc).trace
    err = np.linalg.norm(tr["pos_w"] - tr["ref_pos_w"], axis=1)[1:]
    rmse_fly = float(np.sqrt(np.mean(err**2)))
    assert rmse_fly > 0.05  # the circle is a real tracking task for the PID (≈ 0.1 m)
    assert rmse_env == pytest.approx(rmse_fly, rel=0.05)


def test_wrench_action_maps_minus_one_plus_one_to_the_reachable_wrench():
    env = gymnasium.make("uav_mj/QuadHover-v0", action="wrench")
    e = env.unwrapped
    p = e.sim.params
    # Fz: from all rotors at their lower limit to all at their upper limit
    assert e.command(-np.ones(4))[0] == pytest.approx(float(p.B4[0] @ p.ctrl_min))
    assert e.command(np.ones(4))[0] == pytest.approx(float(p.B4[0] @ p.ctrl_max))
    w = np.array([p.weight, 0.01, -0.02, 0.003])
    np.testing.assert_allclose(e.command(e.normalise(w)), w, rtol=1e-12)


def test_make_vec_sync_and_async_give_the_same_first_observations():
    kw = {"num_envs": 2, "overrides": ["sim.duration_s=0.2"]}
    sync = gymnasium.make_vec("uav_mj/QuadHover-v0", vectorization_mode="sync", **kw)
    asyn = gymnasium.make_vec("uav_mj/QuadHover-v0", vectorization_mode="async", **kw)
    try:
        o_s, _ = sync.reset(seed=42)
        o_a, _ = asyn.reset(seed=42)
        assert o_s.shape == (2, 19)
        assert np.array_equal(o_s, o_a)
        assert not np.array_equal(o_s[0], o_s[1])  # env i is seeded with 42 + i
        act = np.zeros((2, 4))
        s1 = sync.step(act)
        a1 = asyn.step(act)
        assert np.array_equal(s1[0], a1[0]) and np.array_equal(s1[1], a1[1])
    finally:
        sync.close()
        asyn.close()


def test_bad_options_and_overrides_are_config_errors_naming_the_key():
    env = gymnasium.make("uav_mj/QuadHover-v0")
    with pytest.raises(ConfigError, match=r"unknown reset option 'fault'"):
        env.reset(options={"fault": []})
    with pytest.raises(ConfigError, match=r"quad_hover\.toml: \[faults\[0\]\.actuator\]"):
        env.reset(options={"faults": [{"actuator": "rotor9", "type": "failure", "t0": 0.0}]})
    with pytest.raises(ConfigError, match=r"\[sim\.duration_s\]"):
        env.reset(options={"overrides": ["sim.duration_s=-1"]})
    with pytest.raises(ConfigError, match="action must be"):
        gymnasium.make("uav_mj/QuadHover-v0", action="thrust")
    with pytest.raises(ConfigError, match=r"\[scenario\] give the scenario to fly"):
        gymnasium.make(GENERIC_ID)


def test_the_generic_id_takes_a_scenario_and_the_module_prefix_imports_the_package():
    env = gymnasium.make(GENERIC_ID, scenario=str(SCENARIOS_DIR / "s002_step.toml"),
                         overrides=["sim.duration_s=0.1"])
    assert env.unwrapped.scenario.controller.name == "ftsmc"  # the file's own law
    obs, info = env.reset(seed=0)
    # the step to (1, 1, 1) is at t0 = 0; the vehicle starts at the origin: the observed
    # position is the measured one (1 mm noise) relative to the reference
    np.testing.assert_allclose(info["reference"][0:3], [1.0, 1.0, 1.0])
    i = env.unwrapped.obs_names.index("pos_err_w[0]")
    np.testing.assert_allclose(obs[i : i + 3], [-1.0, -1.0, -1.0], atol=0.01)
    assert "uav_mj/QuadHover-v0" in gymnasium.registry
    assert uav_mj.gym.MultirotorEnv is type(gymnasium.make("uav_mj.gym:uav_mj/HexHover-v0")
                                            .unwrapped)


@pytest.mark.render
def test_rgb_array_render_is_a_frame_of_the_project_renderer():
    env = gymnasium.make("uav_mj/QuadHover-v0", render_mode="rgb_array", width=96, height=64)
    env.reset(seed=0)
    env.step(env.action_space.sample())
    img = env.render()
    assert img.shape == (64, 96, 3) and img.dtype == np.uint8
    assert img.std() > 5.0  # a scene, not a blank buffer
    env.close()


def test_rollout_script_prints_returns_of_both_policies(repo, capsys):
    main = runpy.run_path(str(repo / "scripts" / "gym_rollout.py"))["main"]
    assert main(["--episodes", "1", "--duration", "0.5", "--fault", "rotor2:0.2@0.1"]) == 0
    out = capsys.readouterr().out
    ret = {k: float(v) for k, v in re.findall(r"(random|controller pid) +episode 0: return +"
                                              r"([-\d.]+)", out)}
    assert set(ret) == {"random", "controller pid"}
    # the PID holds the hover for the whole 0.5 s (50 actions, ≈ 1 per action)
    assert ret["controller pid"] > 45.0 and "truncated" in out


def test_bench_gym_section_prints_steps_per_second(repo, capsys):
    main = runpy.run_path(str(repo / "scripts" / "bench.py"))["main"]
    assert main(["--quick", "--only", "gym"]) == 0
    out = capsys.readouterr().out
    rows = [ln for ln in out.splitlines() if ln.startswith("| uav_mj/")]
    assert len(rows) == 4 and out.count("| scripted ") == 2
    for ln in rows:
        env_steps, physics_steps = (float(x) for x in ln.split("|")[3:5])
        assert physics_steps == pytest.approx(10 * env_steps, rel=0.01) and env_steps > 0
