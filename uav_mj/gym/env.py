"""A Gymnasium environment over one scenario's flight (README "Gymnasium").

The environment is not a second simulator: it builds a :class:`~uav_mj.simulation.Simulation`
from a scenario, replaces the scenario's controller by a *command* controller whose output the
environment sets before each step, and flies the physics steps of one action with
:meth:`Simulation.advance` on the Python callback. So the fault layer, the disturbances and wind,
the sensors (with their noise), the observer bank and the reference act exactly as in a
scripted flight, and the trace of the episode is recorded as usual (``env.unwrapped.sim``).

Action (``action=``):

``"rotors"``
    One value per actuator in [-1, 1]: −1 is the actuator's lower limit (``ctrl_min``, 0 N for a
    rotor), +1 its upper limit (``ctrl_max``), linearly between. On the wrench airframe the
    actuators are the four body channels.
``"wrench"``
    The body wrench ``[Fz, τx, τy, τz]`` in [-1, 1] per channel, −1/+1 being the least/most
    that channel reaches with every actuator within its limits (``B4`` over the actuator box);
    the simulation's allocator turns it into actuator commands, as for a wrench controller.

Values outside [-1, 1] are clipped. The fault layer acts on the commands inside the physics
(a loss ρ scales the rotor's force by 1 − ρ whatever the policy asks).

Observation: the controller's view, the measurement of :data:`uav_mj.control.layout.MEAS_FIELDS`
(noisy sensors, in that order) at the last control tick of the action, with position, velocity
and yaw relative to the reference (``pos_w − ref``, ``vel_w − ref``, yaw error wrapped to
[−π, π)); with ``observe_diagnosis=True`` (the scenario's ``[observer] enabled = true``) the
observer bank's estimated effectiveness and class per actuator follow. ``env.unwrapped.obs_names``
names every entry. The fault truth is only in ``info``.

Reward, from the truth: ``alive − w_pos ‖p − p_ref‖ − w_att · tilt − w_action · mean(a²)``
(tilt: angle of the body z axis from the vertical, rad). Termination: the vehicle touches the
floor (CoM below ``floor_z + rest height + ground_margin_m``), leaves ``max_pos_error_m`` of
the reference, tilts beyond ``max_tilt_deg``, or the state diverges. Truncation: the scenario's
``sim.duration_s`` is flown.

Scenario per episode: ``reset(seed=s, options={"overrides": ["wind.gust_std=0.5", ...],
"faults": [{"actuator": "rotor1", "type": "loss", "profile": {...}}, ...]})``; overrides are
the CLI's ``--set key=value`` strings, ``faults`` (scenario-file tables) replace the schedule.
Each episode draws its sensor/wind seed (``sim.seed``) from the environment's generator
(``reset(seed=...)`` reseeds it, as Gymnasium specifies); an override of ``sim.seed`` wins. A
reset whose scenario differs from the previous episode's rebuilds the simulation (≈ 30 ms: the
MuJoCo model is compiled again); the same scenario is only reset.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, Literal

import gymnasium
import numpy as np
from gymnasium import spaces

from uav_mj.allocation import PseudoInverseAllocator
from uav_mj.config import read_toml
from uav_mj.control.controller import ControllerContext
from uav_mj.control.layout import MEAS_FIELDS, MEAS_SLICES
from uav_mj.errors import ConfigError, DivergenceError
from uav_mj.scenario import (
    Scenario,
    parse_override,
    scenario_from_dict,
    scenario_to_dict,
    set_dotted,
)
from uav_mj.simulation import Simulation
from uav_mj.types import Diagnosis, Measurement, ReferenceSample

ActionKind = Literal["rotors", "wrench"]
_OPTION_KEYS = ("overrides", "faults")


@dataclass(frozen=True)
class _NoGains:
    """The command controller has no gains."""


class _Command:
    """A controller whose command the environment sets; it keeps what it was shown.

    It sees what any controller sees (``meas``, ``ref``, ``diag``) and nothing else; the
    environment turns that into the observation.
    """

    name: ClassVar[str] = "gym"
    output: ClassVar[str] = "actuators"
    Gains = _NoGains
    telemetry_names: tuple[str, ...] = ()

    def __init__(self, ctx: ControllerContext, gains: _NoGains):
        n = 4 if self.output == "wrench" else ctx.params.nu
        self.command = np.zeros(n)
        self.telemetry = np.zeros(0)
        self.desired_rpy = np.zeros(3)
        self.meas: Measurement | None = None
        self.ref: ReferenceSample | None = None

    def reset(self) -> None:
        self.meas = None
        self.ref = None

    def compute(
        self, t: float, meas: Measurement, ref: ReferenceSample, diag: Diagnosis | None
    ) -> np.ndarray:
        # the simulation updates these objects in place every tick: the latest tick is read
        self.meas, self.ref = meas, ref
        return self.command


class RotorCommand(_Command):
    """Command controller of ``action="rotors"``: actuator commands."""

    output: ClassVar[str] = "actuators"


class WrenchCommand(_Command):
    """Command controller of ``action="wrench"``: a body wrench for the allocator."""

    output: ClassVar[str] = "wrench"


_COMMAND = {"rotors": RotorCommand, "wrench": WrenchCommand}


@dataclass(frozen=True)
class RewardWeights:
    """Weights of the reward terms (see the module docstring)."""

    alive: float = 1.0
    pos: float = 1.0
    att: float = 0.2
    action: float = 0.05


@dataclass(frozen=True)
class Termination:
    """When an episode ends before the scenario's duration."""

    ground_margin_m: float = 0.01
    max_pos_error_m: float = 5.0
    max_tilt_deg: float = 90.0


def wrench_bounds(B4: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, ...]:
    """Per channel of ``B4 u``, the least and most it reaches with ``lo ≤ u ≤ hi``."""
    a, b = B4 * lo, B4 * hi
    return np.minimum(a, b).sum(axis=1), np.maximum(a, b).sum(axis=1)


def _wrap(a: float) -> float:
    return a - 2.0 * math.pi * math.floor((a + math.pi) / (2.0 * math.pi))


def _tilt(quat_wxyz: np.ndarray) -> float:
    """Angle of the body z axis from the world vertical, rad."""
    x, y = quat_wxyz[1], quat_wxyz[2]
    cz = 1.0 - 2.0 * (x * x + y * y)  # R[2, 2]
    return math.acos(max(-1.0, min(1.0, cz)))


def _base_dict(scenario: str | Path | Scenario) -> tuple[dict[str, Any], str]:
    if isinstance(scenario, Scenario):
        return scenario_to_dict(scenario), scenario.source or f"<scenario {scenario.name}>"
    return read_toml(scenario, what="scenario file"), str(Path(scenario))


class MultirotorEnv(gymnasium.Env):
    """One scenario's flight as a Gymnasium environment (see the module docstring).

    Parameters
    ----------
    scenario : str, Path or Scenario
        A scenario file or a :class:`~uav_mj.scenario.Scenario` (``load_scenario``).
    overrides : sequence of str
        ``key=value`` overrides of the scenario (the CLI's ``--set``), for every episode.
    base_overrides : sequence of str
        The overrides a registered id makes of its scenario (applied before ``overrides``, so
        ``make(id, overrides=[...])`` adds to the task instead of replacing it).
    action : "rotors" or "wrench"
        The action space (module docstring).
    frame_skip : int
        Physics steps per action (default 10: 100 Hz actions at the 1 kHz physics step).
    observe_diagnosis : bool
        Append the observer bank's diagnosis to the observation (needs an enabled observer).
    reward : RewardWeights
        Weights of the reward terms.
    termination : Termination
        Crash, out-of-bounds and flip limits.
    render_mode : "rgb_array" or None
        ``render()`` returns the project's video frame (:class:`uav_mj.render.FlightRenderer`).
    width, height, camera
        Frame size and camera of ``render()``.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(
        self,
        scenario: str | Path | Scenario | None = None,
        *,
        overrides: list[str] | tuple[str, ...] = (),
        base_overrides: list[str] | tuple[str, ...] = (),
        action: ActionKind = "rotors",
        frame_skip: int = 10,
        observe_diagnosis: bool = False,
        reward: RewardWeights = RewardWeights(),
        termination: Termination = Termination(),
        render_mode: str | None = None,
        width: int = 320,
        height: int = 240,
        camera: str = "chase",
    ):
        if scenario is None:
            raise ConfigError("give the scenario to fly: make(..., scenario='file.toml' or a "
                              "Scenario)", key="scenario")
        if action not in _COMMAND:
            raise ConfigError(f"action must be 'rotors' or 'wrench', got {action!r}", key="action")
        if not isinstance(frame_skip, int) or frame_skip < 1:
            raise ConfigError(f"frame_skip must be an integer >= 1, got {frame_skip!r}",
                              key="frame_skip")
        if render_mode not in (None, "rgb_array"):
            raise ConfigError(f"render_mode must be 'rgb_array' or None, got {render_mode!r}",
                              key="render_mode")
        self._base, self._source = _base_dict(scenario)
        self._overrides = tuple(base_overrides) + tuple(overrides)
        self.action_kind: ActionKind = action
        self.frame_skip = frame_skip
        self.observe_diagnosis = observe_diagnosis
        self.reward_weights = reward
        self.termination = termination
        self.render_mode = render_mode
        self._render_args = {"width": width, "height": height, "camera": camera}
        self._renderer: Any = None
        self.sim: Simulation | None = None
        #: the scenario as written (its own controller: what ControllerPolicy flies)
        self.scenario = self._scenario(self._overrides, None, command=False)
        self._build(self._scenario(self._overrides, None))
        sim = self.sim
        assert sim is not None
        p = sim.params
        if observe_diagnosis and sim.observer is None:
            raise ConfigError("observe_diagnosis needs an observer bank: set [observer] "
                              "enabled = true", source=self._source, key="observer.enabled")
        self._lo, self._hi = p.ctrl_min.astype(float), p.ctrl_max.astype(float)
        if action == "wrench":
            self._lo, self._hi = wrench_bounds(p.B4, p.ctrl_min, p.ctrl_max)
        n_act = len(self._lo)
        self.action_space = spaces.Box(-1.0, 1.0, (n_act,), dtype=np.float64)
        names = []
        for fname, size, _ in MEAS_FIELDS:
            label = {"pos_w": "pos_err_w", "vel_w": "vel_err_w"}.get(fname, fname)
            names += [f"{label}[{i}]" for i in range(size)]
        k = names.index("euler_rpy[2]")
        names[k] = "yaw_err"
        if observe_diagnosis:
            names += [f"est_gain[{a}]" for a in p.actuator_names]
            names += [f"fault_class[{a}]" for a in p.actuator_names]
        #: what each observation entry is
        self.obs_names: tuple[str, ...] = tuple(names)
        self.observation_space = spaces.Box(-np.inf, np.inf, (len(names),), dtype=np.float64)
        self.metadata = {**self.metadata,
                         "render_fps": round(1.0 / (frame_skip * sim.sc.sim.dt_physics))}

    # ------------------------------------------------------------------------------------
    def _scenario(
        self, overrides: tuple[str, ...], faults: list | None, *, seed: int | None = None,
        command: bool = True,
    ) -> Scenario:
        data = copy.deepcopy(self._base)
        src = self._source
        if seed is not None:
            set_dotted(data, "sim.seed", seed, source=src, origin="reset(seed)")
        for text in overrides:
            key, value = parse_override(text)
            set_dotted(data, key, value, source=src, origin=f"override {text!r}")
        if faults is not None:
            if not isinstance(faults, list | tuple):
                raise ConfigError(f"options['faults'] must be a list of fault tables, got "
                                  f"{faults!r}", source=src, key="faults")
            data["faults"] = [dict(f) if isinstance(f, dict) else f for f in faults]
        if command:
            # the physics and everything else as the file says; the controller is the env's
            data["sim"] = {**data.get("sim", {}), "backend": "python"}
            ctrl = dict(data.get("controller", {}))
            cls = _COMMAND[self.action_kind]
            ctrl["name"] = f"{cls.__module__}:{cls.__name__}"
            ctrl["gains"] = {}
            if ctrl.get("knowledge") == "oracle":
                ctrl["knowledge"] = "none"  # the env's command needs no truth
            data["controller"] = ctrl
        return scenario_from_dict(data, source=src)

    def _build(self, sc: Scenario) -> None:
        if self.sim is not None and self.sim.sc == sc:
            return
        self.sim = Simulation(sc)
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        self._ref = ReferenceSample()

    # ------------------------------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = sorted(set(options) - set(_OPTION_KEYS))
        if unknown:
            raise ConfigError(f"unknown reset option {unknown[0]!r}; expected one of "
                              f"{', '.join(_OPTION_KEYS)}", key="options")
        extra = options.get("overrides", ())
        if isinstance(extra, str):
            extra = (extra,)
        episode_seed = int(self.np_random.integers(0, 2**31 - 1))
        sc = self._scenario(self._overrides + tuple(extra), options.get("faults"),
                            seed=episode_seed)
        self._build(sc)
        sim = self.sim
        assert sim is not None
        sim.reset()
        self._cmd = sim.controller
        self._set_command(np.zeros(self.action_space.shape))
        self._steps = 0
        # the first observation: the sensors at t = 0 (the first tick reads them again)
        meas = sim.sensors.read(0.0, 0)
        sim.reference.sample(0.0, self._ref)
        self._cmd.meas, self._cmd.ref = meas, self._ref
        self._diverged: str | None = None
        return self._obs(), self._info()

    def normalise(self, command: np.ndarray) -> np.ndarray:
        """Physical command (actuator units, or wrench) → action in [-1, 1]."""
        span = np.where(self._hi > self._lo, self._hi - self._lo, 1.0)
        return np.clip(2.0 * (np.asarray(command, float) - self._lo) / span - 1.0, -1.0, 1.0)

    def command(self, action: np.ndarray) -> np.ndarray:
        """Action in [-1, 1] → physical command (actuator units, or the wrench)."""
        a = np.clip(np.asarray(action, dtype=float), -1.0, 1.0)
        return self._lo + 0.5 * (a + 1.0) * (self._hi - self._lo)

    def _set_command(self, action: np.ndarray) -> None:
        self._action = np.clip(np.asarray(action, dtype=float).reshape(self.action_space.shape),
                               -1.0, 1.0)
        self._cmd.command[:] = self.command(self._action)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        sim = self.sim
        assert sim is not None
        self._set_command(action)
        n = min(self.frame_skip, sim.n_steps - self._steps)
        self._steps += n
        try:
            sim.advance(n)
        except DivergenceError as exc:
            self._diverged = f"{exc.reason} (t = {exc.t:.3f} s)"
        obs = self._obs()
        reward, terms = self._reward()
        terminated = self._diverged is not None or self._crashed(terms) is not None
        truncated = not terminated and self._steps >= sim.n_steps
        info = self._info()
        info["reward_terms"] = terms
        if terminated:
            info["termination"] = self._diverged or self._crashed(terms)
        return obs, reward, terminated, truncated, info

    # ------------------------------------------------------------------------------------
    def _obs(self) -> np.ndarray:
        sim = self.sim
        assert sim is not None
        meas, ref = self._cmd.meas, self._cmd.ref
        buf = sim.sensors.buffer.copy()
        buf[MEAS_SLICES["pos_w"]] -= ref.pos_w
        buf[MEAS_SLICES["vel_w"]] -= ref.vel_w
        e = MEAS_SLICES["euler_rpy"]
        buf[e.start + 2] = _wrap(meas.euler_rpy[2] - ref.yaw)
        if not self.observe_diagnosis:
            return buf
        diag = sim.diagnosis
        nu = sim.params.nu
        gain = diag.est_gain if diag is not None else np.ones(nu)
        cls = diag.fault_class if diag is not None else np.zeros(nu)
        return np.concatenate([buf, np.asarray(gain, float), np.asarray(cls, float)])

    def reference_sample(self) -> ReferenceSample:
        """A copy of the reference at the observation's tick (the policy may know it)."""
        ref = self._cmd.ref
        return ReferenceSample(ref.pos_w.copy(), ref.vel_w.copy(), ref.acc_w.copy(), ref.yaw,
                               ref.yaw_rate, ref.yaw_acc)

    def _reward(self) -> tuple[float, dict[str, float]]:
        sim = self.sim
        assert sim is not None
        d = sim.data
        w = self.reward_weights
        ref = sim.reference(float(d.time))
        pos_err = float(np.linalg.norm(d.qpos[0:3] - ref.pos_w))
        tilt = _tilt(d.qpos[3:7])
        effort = float(np.mean(self._action**2))
        terms = {"alive": w.alive, "pos": -w.pos * pos_err, "att": -w.att * tilt,
                 "action": -w.action * effort, "pos_err_m": pos_err, "tilt_rad": tilt}
        reward = terms["alive"] + terms["pos"] + terms["att"] + terms["action"]
        return float(reward), terms

    def _crashed(self, terms: dict[str, float]) -> str | None:
        sim = self.sim
        assert sim is not None
        lim = self.termination
        z = float(sim.data.qpos[2])
        if z < sim.sc.arena.floor_z + sim.rest_height + lim.ground_margin_m:
            return f"crash: touched the floor (z = {z:.3f} m)"
        if terms["pos_err_m"] > lim.max_pos_error_m:
            return f"out of bounds: {terms['pos_err_m']:.2f} m from the reference"
        if terms["tilt_rad"] > math.radians(lim.max_tilt_deg):
            return f"flipped: tilt {math.degrees(terms['tilt_rad']):.0f}°"
        return None

    def _info(self) -> dict[str, Any]:
        sim = self.sim
        assert sim is not None
        d = sim.data
        ref = self._cmd.ref
        return {
            "t": float(self._cmd.meas.t),
            # the reference at the observation's tick: [pos_w, vel_w, acc_w, yaw, yaw rate, acc]
            "reference": np.concatenate([ref.pos_w, ref.vel_w, ref.acc_w,
                                         [ref.yaw, ref.yaw_rate, ref.yaw_acc]]),
            # truth (never in the observation)
            "pos_w": d.qpos[0:3].copy(),
            "quat_wxyz": d.qpos[3:7].copy(),
            "fault_gain": sim.faults.gain.copy(),
            "fault_bias": sim.faults.bias.copy(),
            "fault_failed": sim.faults.failed.copy(),
            "actuator_force": d.actuator_force.copy(),
            "seed": sim.sc.sim.seed,
        }

    # ------------------------------------------------------------------------------------
    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        if self._renderer is None:
            from uav_mj.render import FlightRenderer

            self._renderer = FlightRenderer(self.sim, fps=self.metadata["render_fps"],
                                            **self._render_args)
        return self._renderer.render()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        super().close()


class ControllerPolicy:
    """A shipped (or any registered) controller flown as a policy through the environment.

    It builds the controller named in the environment's scenario (or ``name``/``gains``) with
    the nominal parameters and the action period, and computes the action from the observation
    and the reference only: the measurement is the observation plus the reference it is
    relative to. Wrench laws on ``action="rotors"`` are allocated with the nominal
    (fault-unaware) pseudo-inverse, as a scripted flight with ``knowledge = "none"`` does.
    """

    def __init__(self, env: gymnasium.Env, name: str | None = None,
                 gains: dict[str, Any] | None = None):
        from uav_mj.config import parse
        from uav_mj.control.registry import controller_class
        from uav_mj.types import FaultBounds

        e: MultirotorEnv = env.unwrapped  # type: ignore[assignment]
        self.env = e
        spec = e.scenario.controller
        if spec.knowledge == "oracle":
            raise ConfigError("a policy sees only the observation: knowledge = 'oracle' is not "
                              "possible", source=e._source, key="controller.knowledge")
        sim = e.sim
        assert sim is not None
        cls = controller_class(name or spec.name)
        g = parse(cls.Gains, gains if gains is not None else (spec.gains if name is None else {}),
                  source=e._source, prefix="controller.gains")
        p = sim.params
        ctx = ControllerContext(params=p, dt=e.frame_skip * sim.sc.sim.dt_physics,
                                knowledge=spec.knowledge if spec.knowledge != "estimated"
                                else "none",
                                bounds=FaultBounds(F=spec.bounds_F, D=spec.bounds_D))
        self.controller = cls(ctx, g)
        self.allocator = PseudoInverseAllocator(p.B4, p.ctrl_min, p.ctrl_max)
        self.B4 = p.B4
        self._meas = Measurement()

    def reset(self) -> None:
        self.controller.reset()
        self.allocator.reset()

    def __call__(self, obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        r = info["reference"]
        ref = ReferenceSample(r[0:3].copy(), r[3:6].copy(), r[6:9].copy(), float(r[9]),
                              float(r[10]), float(r[11]))
        m = self._meas
        for fname, _, _ in MEAS_FIELDS:
            setattr(m, fname, np.array(obs[MEAS_SLICES[fname]], dtype=float))
        m.pos_w = m.pos_w + ref.pos_w
        m.vel_w = m.vel_w + ref.vel_w
        m.euler_rpy[2] = _wrap(m.euler_rpy[2] + ref.yaw)
        m.t = float(info["t"])
        out = self.controller.compute(m.t, m, ref, None)
        e = self.env
        if self.controller.output == "wrench":
            cmd = out if e.action_kind == "wrench" else self.allocator.allocate(np.asarray(out))
        else:
            cmd = self.B4 @ out if e.action_kind == "wrench" else out
        return e.normalise(cmd)


@dataclass(frozen=True)
class EnvId:
    """One registered environment: its id, the shipped scenario and the overrides it adds."""

    id: str
    scenario: str
    overrides: tuple[str, ...] = ()
    description: str = ""
    kwargs: dict[str, Any] = field(default_factory=dict)
