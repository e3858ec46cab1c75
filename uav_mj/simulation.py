"""One flight: scenario → MuJoCo model → control callback → trace and metrics.

Data flows one way. Every physics step MuJoCo calls :meth:`Simulation._callback` (installed with
``mujoco.set_mjcb_control`` for this flight only, and removed afterwards even when the flight
raises), which runs, in order:

1. the fault layer (writes actuator gain/bias on its schedule: the only writer),
2. the environment (disturbances, wind, drag → ``xfrc_applied``),
3. at sensor/observer/controller ticks: sensors (noise from the seeded generator) → observer
   bank → controller (measurement + reference + diagnosis) → allocator → ``data.ctrl``,
4. the recorder (truth, reference, measurements, estimates, commands, fault truth).

That is the *Python* callback. Each component is one numba function in its own module (the
fault layer, environment, sensors, reference, allocator, recorder :func:`uav_mj.trace.record_into`
and the divergence checks :mod:`uav_mj.divergence`), which this callback calls through the
component's object. ``sim.backend`` (default ``"auto"``) flies the same steps as machine code,
calling the same functions, when the controller and observer have kernels
(:mod:`uav_mj.fastpath`); the trace is the same, bit for bit (``tests/test_fastpath.py``),
≈ 10× sooner. After a compiled flight the
Python objects are brought up to date (trace, fault truth, diagnosis, and the controller's and
observer's state through their kernels' ``unpack``), so ``sim`` reads as after a Python flight.

Rates are integer multiples of the physics step; anything else is a :class:`ConfigError`.

Divergence: at every control and observer tick, before anything reads the state, the state is
checked (MuJoCo instability warnings, a non-finite or runaway velocity), as the compiled
callback does; a non-finite command is checked before it reaches MuJoCo. A failed check raises
:class:`DivergenceError` at the time of that tick; the flight stops there and keeps every sample
recorded before it, and always the first one (a bad initial state, or a non-finite command at
the first tick, still records the state the flight started from). MuJoCo's automatic reset on
a bad state is disabled for the flight: it would set the time back to 0 and the vehicle to the
origin, and the trace would go on with a flight that did not happen.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np

from uav_mj.allocation import PseudoInverseAllocator
from uav_mj.config import located, parse, to_dict
from uav_mj.control.controller import ControllerContext
from uav_mj.control.registry import controller_class, observer_class
from uav_mj.divergence import (
    BAD_WARNING_IDS,
    COMMAND,
    VEL_LIMIT,
    check_state,
    command_finite,
    describe,
)
from uav_mj.environment import Environment
from uav_mj.errors import ConfigError, DivergenceError
from uav_mj.faults import FaultLayer
from uav_mj.params import NominalParams, find_vehicle_body
from uav_mj.references import Reference
from uav_mj.rotations import rpy_to_quat
from uav_mj.scenario import Scenario
from uav_mj.scene import build_scene
from uav_mj.sensors import SensorSuite
from uav_mj.trace import TABLE_FIELDS, Trace, record_into
from uav_mj.types import Diagnosis, FaultBounds, ReferenceSample

_EMPTY = np.zeros(0)
_EMPTY_INT = np.zeros(0, dtype=np.int64)


@dataclass
class FlightResult:
    """What a flight produced."""

    scenario: Scenario
    trace: dict[str, np.ndarray]
    params: NominalParams
    #: Wall time of the stepping loop (with the renderer's work when a video is recorded); on
    #: the compiled path without the one-off preparation of its kernels (``scripts/bench.py``
    #: reports that separately as the first flight from scratch).
    wall_s: float
    physics_steps: int
    #: "python" or "compiled": the control callback that flew
    backend: str = "python"
    diverged: bool = False
    divergence: str | None = None
    events: list[tuple[float, str]] = field(default_factory=list)
    model_xml: str = ""
    #: Height of the CoM above the lowest collision point when level (m): resting on the floor.
    rest_height_m: float = 0.0
    #: The observer bank's gains as flown (R filled in from the sensors); None without a bank.
    observer_gains: dict[str, Any] | None = None


def _divider(rate_hz: float, dt: float, key: str, source: str | None) -> int:
    n = 1.0 / (rate_hz * dt)
    if abs(n - round(n)) > 1e-9 or round(n) < 1:
        raise ConfigError(
            f"rate {rate_hz:g} Hz must be the physics rate {1 / dt:g} Hz divided by an integer "
            f"(e.g. {1 / dt:g}, {0.5 / dt:g}, {0.25 / dt:g} Hz)",
            source=source,
            key=key,
        )
    return round(n)


def _observer_noise_from_sensors(gains: Any, sc: Scenario, dt_obs: float) -> Any:
    """Fill an observer's unset measurement noise (R) from the scenario's sensor model.

    Observers whose gains offer ``with_sensor_noise`` (the EKF bank) get the gyro and
    accelerometer σ per axis and the sample-and-hold factor (bank samples per sensor sample);
    values the scenario sets explicitly are kept. The bank's window test is absolute, so an R
    that does not match the sensors makes it blind (controllers/observers/README.md).
    """
    fill = getattr(gains, "with_sensor_noise", None)
    if fill is None:
        return gains

    def hold(rate_hz: float | None) -> float:
        return 1.0 if not rate_hz else max(1.0, 1.0 / (rate_hz * dt_obs))

    gy, ac = sc.sensors.gyro, sc.sensors.accelerometer
    return fill(gy.std3(), ac.std3(), gyro_hold=hold(gy.rate_hz), acc_hold=hold(ac.rate_hz))


@dataclass
class Laws:
    """A flight's controller and observer, built from its scenario (:func:`build_laws`)."""

    controller: Any
    ctrl_div: int  #: physics steps per control step
    observer: Any | None = None
    obs_div: int = 0  #: physics steps per observer step (0: no observer)
    #: the observer's gains as flown (R filled in from the sensors)
    observer_gains: dict[str, Any] | None = None


def build_laws(
    sc: Scenario,
    params: NominalParams,
    oracle: Callable[[float], tuple[np.ndarray, np.ndarray, np.ndarray]] | None = None,
) -> Laws:
    """The controller and observer of ``sc`` on ``params``: the one builder of both.

    :class:`Simulation` flies what it returns; campaigns call it before their first flight, so
    a controller that rejects an airframe, a knowledge mode or a gain set fails there once, by
    the same rules (rates, gains, sensor-derived observer noise) as in the flight. ``oracle``
    (the fault truth, ``knowledge = "oracle"`` only) is the simulation's; a check passes a
    stand-in.
    """
    src = sc.source
    dt = sc.sim.dt_physics
    ctrl_div = _divider(sc.controller.rate_hz, dt, "controller.rate_hz", src)
    cls = controller_class(sc.controller.name)
    gains = parse(cls.Gains, sc.controller.gains, source=src, prefix="controller.gains")
    knowledge = sc.controller.knowledge
    laws = Laws(controller=None, ctrl_div=ctrl_div)  # the controller last: it gets the bounds
    if sc.observer.enabled:
        if params.kind != "rotor":
            raise ConfigError(
                f"the observer bank needs a rotor airframe; {params.airframe!r} has channel "
                "actuators",
                source=src,
                key="observer.enabled",
            )
        laws.obs_div = _divider(sc.observer.rate_hz, dt, "observer.rate_hz", src)
        ocls = observer_class(sc.observer.name)
        og = parse(ocls.Gains, sc.observer.gains, source=src, prefix="observer.gains")
        og = _observer_noise_from_sensors(og, sc, laws.obs_div * dt)
        laws.observer_gains = to_dict(og)
        laws.observer = ocls(params, og, laws.obs_div * dt)
    ctx = ControllerContext(
        params=params,
        dt=ctrl_div * dt,
        knowledge=knowledge,
        bounds=controller_bounds(sc, laws.observer),
        oracle=oracle if knowledge == "oracle" else None,
    )
    laws.controller = cls(ctx, gains)
    return laws


def controller_bounds(sc: Scenario, observer: object | None) -> FaultBounds:
    """The Assumption 2 bounds the controller's robust terms use.

    ``bounds_F`` / ``bounds_D`` as written, except with ``knowledge = "estimated"``: there the
    diagnosis compensates what its observer estimates (``observer.estimates``, empty when
    absent: the seed 001 bank), so the robust term need only bound the estimate's error, as in
    disturbance-observer-based sliding-mode control (Chen, Yang, Guo, Li, "Disturbance-observer-
    based control and related methods — an overview", IEEE Trans. Industrial Electronics 63(2),
    2016): F × ``residual_bounds`` when it estimates the rotor biases ("bias"), D on z ×
    ``residual_bounds`` when it estimates the external acceleration ("accel"). Nothing estimates
    the torque disturbances, so D on roll, pitch and yaw stays.
    """
    c = sc.controller
    F, D = tuple(c.bounds_F), tuple(c.bounds_D)
    if c.knowledge == "estimated" and observer is not None:
        est = frozenset(getattr(observer, "estimates", ()))
        r = c.residual_bounds
        if "bias" in est:
            F = tuple(r * v for v in F)
        if "accel" in est:
            D = (r * D[0], *D[1:])
    return FaultBounds(F=F, D=D)


def _rest_height(model: mujoco.MjModel, body: int) -> float:
    """CoM height above the lowest point of the vehicle's collision geoms, level (m)."""
    d = mujoco.MjData(model)
    mujoco.mj_forward(model, d)
    lows = []
    for g in range(model.ngeom):
        if model.geom_bodyid[g] != body or not (model.geom_contype[g] or model.geom_conaffinity[g]):
            continue
        R = d.geom_xmat[g].reshape(3, 3)
        c, h = model.geom_aabb[g, :3], model.geom_aabb[g, 3:]
        lows.append(d.geom_xpos[g, 2] + R[2] @ c - np.abs(R[2]) @ h)
    return float(d.xipos[body, 2] - min(lows)) if lows else 0.0


def _seed_streams(seed: int) -> tuple[np.random.Generator, ...]:
    """Independent generators (sensors, wind, controller) from one seed."""
    return tuple(
        np.random.Generator(np.random.PCG64(s)) for s in np.random.SeedSequence(seed).spawn(3)
    )


class Simulation:
    """Builds everything a scenario asks for; :meth:`run` flies it once."""

    def __init__(self, scenario: Scenario):
        try:
            self._build(scenario)
        except ConfigError as exc:
            # the components (sensors, registry, renderer) check their own tables and do not
            # know the file: every message of a flight names it
            raise located(exc, scenario.source) from exc

    def _build(self, scenario: Scenario) -> None:
        sc = scenario
        self.sc = sc
        src = sc.source
        dt = sc.sim.dt_physics
        self.reference = Reference(sc.reference)
        ts = np.linspace(0.0, sc.sim.duration_s, 400)
        ref_pts = np.array([self.reference(t).pos_w for t in ts])
        self.model, self.model_xml = build_scene(
            sc.sim.airframe,
            sc.arena,
            reference_points=ref_pts,
            wind_w=sc.wind.mean_w,
            timestep=dt,
            integrator=sc.sim.integrator,
        )
        m = self.model
        # a bad state must stop the flight where it happened (see the module docstring), not
        # restart it from the origin at t = 0; model.xml on disk keeps MuJoCo's default
        m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_AUTORESET
        self.data = mujoco.MjData(m)
        self.body = find_vehicle_body(m)
        self.params = NominalParams.from_model(m, sc.sim.airframe)
        self.rest_height = _rest_height(m, self.body)
        p = self.params
        rng_sensors, rng_wind, self.rng_ctrl = _seed_streams(sc.sim.seed)

        self.faults = FaultLayer(m, sc.faults)
        self.env = Environment(
            m,
            self.data,
            self.body,
            sc.disturbances,
            sc.wind,
            p.drag_linear,
            p.drag_quadratic,
            p.drag_angular,
            p.mass,
            p.inertia_diag,
            rng_wind,
        )
        self.sensors = SensorSuite(m, self.data, sc.sensors, rng_sensors)

        laws = build_laws(sc, p, oracle=self._oracle)
        self.ctrl_div, self.controller = laws.ctrl_div, laws.controller
        self.obs_div, self.observer = laws.obs_div, laws.observer
        self.observer_gains = laws.observer_gains

        self.allocator = PseudoInverseAllocator(p.B4, p.ctrl_min, p.ctrl_max)
        self.n_steps = round(sc.sim.duration_s / dt)
        n_samples = self.n_steps // self.ctrl_div + 1
        self.trace = Trace(
            n_samples,
            p.nu,
            len(getattr(self.controller, "telemetry_names", ())),
            len(getattr(self.observer, "telemetry_names", ())) if self.observer else 0,
        )
        self.trace.names["ctrl_telemetry_names"] = list(
            getattr(self.controller, "telemetry_names", ())
        )
        if self.observer is not None:
            self.trace.names["obs_telemetry_names"] = list(self.observer.telemetry_names)
        self.trace.names["actuator_names"] = list(p.actuator_names)
        # what the recorder copies each control step (constant series are filled once)
        self._rec_faults = bool(sc.faults)
        self._rec_wind = self.env.has_wind
        self._rec_tel = len(getattr(self.controller, "telemetry_names", ())) > 0
        self._rec_obs_tel = self.observer is not None and len(self.observer.telemetry_names) > 0
        self.trace.constant("fault_gain", 1.0)
        self.trace.constant("wind_w", np.asarray(sc.wind.mean_w, dtype=float))
        self._ref = ReferenceSample()
        self._diag: Diagnosis | None = None
        self._u = np.zeros(p.nu)
        self._wrench = np.zeros(4)
        self._step = 0
        self._j = 0
        self._fast: Any = None
        self.backend = "python"  #: the control callback this flight runs: python or compiled
        if sc.sim.backend == "python":
            return  # the compiled path is not even imported
        from uav_mj import fastpath

        try:
            why_not = fastpath.unavailable_reason(self)
        except fastpath.KernelImportError as exc:
            if sc.sim.backend == "compiled":
                raise ConfigError(str(exc), source=src, key="sim.backend") from exc
            # "auto": fly, in Python, and say why the compiled path was not taken
            warnings.warn(f"{exc}; flying the Python callback", RuntimeWarning, stacklevel=2)
            why_not = str(exc)
        if sc.sim.backend == "compiled" and why_not is not None:
            raise ConfigError(
                f"sim.backend = 'compiled' is not possible: {why_not}", source=src,
                key="sim.backend",
            )
        if why_not is None:
            self.backend = "compiled"

    @property
    def diagnosis(self) -> Diagnosis | None:
        """The observer bank's latest diagnosis (None without a bank); read-only use."""
        return self._diag

    # ------------------------------------------------------------------------------------
    def _oracle(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Fault truth, handed to controllers only when the scenario says knowledge = oracle."""
        return self.faults.gain.copy(), self.faults.bias.copy(), self.env.disturbance(t)

    def reset(self) -> None:
        """Nominal model, initial state, all components reset (same seed ⇒ same flight)."""
        m, d, sc = self.model, self.data, self.sc
        self.faults.reset()
        mujoco.mj_resetData(m, d)
        ini = sc.initial
        d.qpos[0:3] = ini.pos_w
        d.qpos[3:7] = rpy_to_quat(*ini.rpy)
        d.qvel[0:3] = ini.vel_w
        d.qvel[3:6] = ini.omega_b
        # nominal before the hover command is allocated: a previous flight may have left it
        # rebuilt for a fault (the compiled callback works on the allocator's own state)
        self.allocator.reset()
        if ini.motors == "hover":
            hover = self.allocator.allocate(np.array([self.params.weight, 0.0, 0.0, 0.0]))
            if m.na:
                d.act[:] = hover[: m.na]
            d.ctrl[:] = hover
        self.env.reset()
        self.sensors.reset()
        self.controller.reset()
        if self.observer is not None:
            self.observer.reset()
        self._diag = None
        self._u[:] = d.ctrl
        self._step = 0
        self._j = 0
        self.trace.n = 0
        # views into MjData for the per-tick state check (MjData's buffers never move)
        self._warn_n = d.warning.number
        self._qvel = d.qvel
        mujoco.mj_forward(m, d)

    # ------------------------------------------------------------------------------------
    def _callback(self, m: mujoco.MjModel, d: mujoco.MjData) -> None:
        k = self._step
        self._step = k + 1
        t = d.time
        self.faults.apply(t)
        self.env.apply(t)
        ctrl_tick = k % self.ctrl_div == 0
        obs_tick = self.observer is not None and k % self.obs_div == 0
        if not (ctrl_tick or obs_tick):
            return
        # the state check of every tick, where the compiled callback does it (fastpath.pre),
        # with the same function: both backends stop at the same tick and keep the same samples
        code = check_state(self._warn_n, 1, BAD_WARNING_IDS, self._qvel, VEL_LIMIT)
        if code:
            if self._j == 0:
                self._check_first(t, d, k)
            raise DivergenceError(describe(code), t)
        meas = self.sensors.read(t, k)
        if obs_tick:
            self._diag = self.observer.step(t, meas, self._u)
        if not ctrl_tick:
            return
        ref = self._ref
        self.reference.sample(t, ref)
        c = self.controller
        out = c.compute(t, meas, ref, self._diag)
        if c.output == "wrench":
            know = self.sc.controller.knowledge
            if self.params.kind == "rotor":
                # fault-aware allocation: the knowledge the scenario grants, and nothing more
                if know == "oracle":
                    self.allocator.set_effectiveness(self.faults.gain, self.faults.bias)
                elif know == "estimated" and self._diag is not None:
                    self.allocator.set_effectiveness(self._diag.est_gain, self._diag.est_bias)
            u = self.allocator.allocate(out, out=self._u)
            wrench = out
        else:
            u = self._u
            u[:] = out
            wrench = self.allocator.wrench(u, self._wrench)  # B u, as the compiled callback
        if not command_finite(u, u.size):
            if self._j == 0:  # the trace keeps the state the flight started from
                self._record(t, d, ref, meas, wrench)
            raise DivergenceError(describe(COMMAND, c.name, u), t)
        d.ctrl[:] = u
        self._record(t, d, ref, meas, wrench)

    def _record(
        self, t: float, d: mujoco.MjData, ref: ReferenceSample, meas: Any, wrench: Any
    ) -> None:
        """One trace sample (:func:`uav_mj.trace.record_into`, as the compiled callback).

        ``ref`` and ``meas`` are the samples just taken; the recorder reads them where they
        are held, ``reference.buffer`` and ``sensors.buffer``.
        """
        j = self._j
        tr = self.trace
        if j >= tr.n_max:
            return
        self._j = j + 1
        tr.n = j + 1
        c, dg = self.controller, self._diag
        has_diag = dg is not None
        bad = record_into(
            tr.table, j, t, d.qpos, d.qvel, self.sensors.buffer, self.reference.buffer,
            np.asarray(c.desired_rpy, dtype=float), np.asarray(wrench, dtype=float), d.ctrl,
            self.faults.gain, self.faults.bias, self.env.wind_w,
            np.asarray(c.telemetry, dtype=float) if self._rec_tel else _EMPTY,
            np.asarray(dg.est_gain, dtype=float) if has_diag else _EMPTY,
            np.asarray(dg.fault_class, dtype=np.int64) if has_diag else _EMPTY_INT,
            np.asarray(self.observer.telemetry, dtype=float)
            if has_diag and self._rec_obs_tel else _EMPTY,
            self._rec_faults, self._rec_wind, has_diag,
        )
        if bad >= 0:
            name = TABLE_FIELDS[bad]
            raise ValueError(f"trace {name!r}: a sample of {tr.arrays[name].shape[1:]} expected")

    def _check_first(self, t: float, d: mujoco.MjData, k: int) -> None:
        """A failed state check at the first tick (an initial state beyond the limits): record
        that state, without control (as fastpath.pre does), so that the trace shows what the
        flight started from."""
        meas = self.sensors.read(t, k)
        self.reference.sample(t, self._ref)
        self._record(t, d, self._ref, meas, np.zeros(4))

    # ------------------------------------------------------------------------------------
    def _check(self, d: mujoco.MjData) -> None:
        """The state check (:func:`uav_mj.divergence.check_state`); raises on a finding."""
        code = check_state(d.warning.number, 1, BAD_WARNING_IDS, d.qvel, VEL_LIMIT)
        if code:
            raise DivergenceError(describe(code), d.time)

    def advance(self, n: int) -> int:
        """Fly ``n`` more physics steps on the Python callback, from where the flight is.

        For code that steps a flight itself between :meth:`reset` and the end (the Gymnasium
        environment, :mod:`uav_mj.gym`): the steps of :meth:`run`'s loop, without the final
        sample. Returns the steps flown; a failed state check raises :class:`DivergenceError`.
        """
        if mujoco.get_mjcb_control() is not None:
            raise RuntimeError("another MuJoCo control callback is installed; one flight at a time")
        m, d, div, A = self.model, self.data, self.ctrl_div, self.trace.arrays
        k0 = self._step
        mujoco.set_mjcb_control(self._callback)
        try:
            while self._step < k0 + n:
                j = self._j
                # chunks end on control periods, as in run: each sample's actuator force is
                # the one at the end of its period
                mujoco.mj_step(m, d, min(div - self._step % div, k0 + n - self._step))
                if j < self._j:
                    A["actuator_force"][j] = d.actuator_force
        finally:
            mujoco.set_mjcb_control(None)
        return self._step - k0

    def run(
        self,
        *,
        progress: bool = False,
        on_sample: Callable[[Simulation, int], None] | None = None,
        sample_every: int = 0,
    ) -> FlightResult:
        """Fly the scenario once from :meth:`reset`.

        ``on_sample(sim, step)`` is called every ``sample_every`` physics steps (the video
        renderer); it must not write to the model or data.
        """
        self.reset()
        m, d = self.model, self.data
        n, div = self.n_steps, self.ctrl_div
        A = self.trace.arrays
        diverged, reason = False, None
        bar = None
        if progress and self.sc.sim.duration_s > 1.0:
            from tqdm import tqdm

            bar = tqdm(
                total=round(self.sc.sim.duration_s, 3),
                unit="s sim",
                leave=False,
                bar_format="{l_bar}{bar}| {n:.1f}/{total:.1f} s sim [{elapsed}<{remaining}]",
            )
        previous = mujoco.get_mjcb_control()
        if previous is not None:
            raise RuntimeError("another MuJoCo control callback is installed; one flight at a time")
        t_wall = time.perf_counter()
        if self.backend == "compiled":
            return self._run_compiled(bar, on_sample, sample_every, t_wall)
        mujoco.set_mjcb_control(self._callback)
        steps = 0
        try:
            if on_sample is not None and sample_every:
                on_sample(self, 0)
            while steps < n:
                chunk = min(div, n - steps)
                j = self._j
                mujoco.mj_step(m, d, chunk)
                steps += chunk
                if j < self._j:
                    A["actuator_force"][j] = d.actuator_force
                if on_sample is not None and sample_every and steps % sample_every == 0:
                    on_sample(self, steps)
                if bar is not None and (steps // div) % 100 == 0:
                    bar.n = round(d.time, 3)
                    bar.refresh()
            self._check(d)  # the steps after the last tick
            # one last sample at t = duration so the trace covers the whole flight
            if self._j < len(A["t"]):
                self.faults.apply(d.time)
                self._callback_final(d)
        except DivergenceError as exc:
            diverged, reason = True, f"{exc.reason} (t = {exc.t:.3f} s)"
            if steps < n:
                # raised in the callback of step k (= self._step - 1): k steps were flown, not
                # the whole chunk (the compiled path counts the same way)
                steps = self._step - 1
        finally:
            mujoco.set_mjcb_control(None)
            if bar is not None:
                bar.close()
        wall = time.perf_counter() - t_wall
        sync = getattr(self.controller, "sync", None)
        if sync is not None:  # a kernel law: its state into attributes, as after a compiled flight
            sync()
        events = list(getattr(self.observer, "events", [])) if self.observer else []
        return self._result(wall, steps, diverged, reason, events)

    def result_stub(self) -> FlightResult:
        """The result of this flight before it flies: no samples, but the trace's fields and
        names, the parameters, the model and the observer's gains, what a recording's layout
        is made of (:class:`uav_mj.rerun_log.Recording`, opened while the flight runs)."""
        return self._result(0.0, 0, False, None, [])

    def _result(
        self, wall: float, steps: int, diverged: bool, reason: str | None, events: list
    ) -> FlightResult:
        return FlightResult(
            backend=self.backend,
            scenario=self.sc,
            trace=self.trace.finalize(),
            params=self.params,
            wall_s=wall,
            physics_steps=steps,
            diverged=diverged,
            divergence=reason,
            events=events,
            model_xml=self.model_xml,
            observer_gains=self.observer_gains,
            rest_height_m=self.rest_height,
        )

    def _run_compiled(
        self,
        bar: Any,
        on_sample: Callable[[Simulation, int], None] | None,
        sample_every: int,
        t_wall: float,
    ) -> FlightResult:
        """:meth:`run` through the compiled callback (:mod:`uav_mj.fastpath`)."""
        from uav_mj.fastpath import CompiledFlight

        if self._fast is None:
            self._fast = CompiledFlight(self)
        fast = self._fast
        fast.reset()
        # the trace's wall time (and the progress bar's clock) start after the one-off kernel
        # preparation above
        t_wall = time.perf_counter()
        if bar is not None:
            bar.reset(total=bar.total)
        # the hook interval: the video's frames, else the progress bar's 100 control periods
        every = sample_every if (on_sample is not None and sample_every) else 0
        if bar is not None and not every:
            every = 100 * self.ctrl_div

        def on_chunk(steps: int) -> None:
            if on_sample is not None and every and sample_every and steps % sample_every == 0:
                on_sample(self, steps)
            if bar is not None:
                bar.n = round(self.data.time, 3)
                bar.refresh()

        if on_sample is not None and sample_every:
            on_sample(self, 0)
        try:
            steps, div_info = fast.run(self.n_steps, on_chunk if every else None, every)
        finally:
            if bar is not None:
                bar.close()
        wall = time.perf_counter() - t_wall
        diverged, reason = False, None
        if div_info is not None:
            diverged, reason = True, f"{div_info[0]} (t = {div_info[1]:.3f} s)"
        events = list(getattr(fast, "events", [])) if self.observer else []
        return self._result(wall, steps, diverged, reason, events)

    def _callback_final(self, d: mujoco.MjData) -> None:
        """Record the state at the end time (no control applied after it)."""
        meas = self.sensors.read(d.time, self._step)
        ref = self._ref
        self.reference.sample(d.time, ref)
        wrench = self.trace.arrays["wrench_cmd"][max(self._j - 1, 0)].copy()
        self._record(d.time, d, ref, meas, wrench)
        self.trace.arrays["actuator_force"][self._j - 1] = d.actuator_force


def fly(scenario: Scenario, **kw: Any) -> FlightResult:
    """Build and fly a scenario once."""
    return Simulation(scenario).run(**kw)
