"""The bank's law as arrays (controllers/observers/ekf_bank.py): pack, unpack, events, no
allocation, and what a compiled flight leaves in ``sim.observer``.

``ekf_bank.step`` is the bank's law; ``EKFBank.step`` calls it on the bank's own arrays and the
compiled flight path on its copies (``pack``), writing them back with ``unpack``. So there is no
twin to compare: these tests check the arrays' bookkeeping and, on a real flight, facts of the
law under several gains.

Inputs come from an actual flight: ``scenarios/s001_flight.toml`` (tilted hex, wind, Pixhawk-class
IMU noise, bank at 1 kHz with R from the sensors) shortened to 0.9 s, rotor 6 losing 40 % at 0.2 s
and rotor 5 failing at 0.5 s, after which rotors 2 and 3 are commanded to zero (the observability
gate). Its recorded measurements and commands are replayed through a bank built the way
``uav_mj/simulation.py`` builds it.
"""

from __future__ import annotations

import dataclasses
import warnings
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("numba")
pytest.importorskip("mujoco")

from numba import njit

from controllers.observers import ekf_bank as cb
from controllers.observers.ekf_bank import EKFBank, EKFBankGains
from uav_mj.allocation import PseudoInverseAllocator
from uav_mj.config import parse
from uav_mj.control.registry import observer_class
from uav_mj.params import NominalParams
from uav_mj.rotations import rpy_to_quat
from uav_mj.scenario import load_scenario
from uav_mj.simulation import Simulation, _observer_noise_from_sensors
from uav_mj.types import Measurement

REPO = Path(__file__).resolve().parent.parent
FLIGHT = REPO / "scenarios" / "s001_flight.toml"
FAULTS = ('faults=[{actuator="rotor6", type="loss", profile={kind="step", t0=0.2, value=0.4}}, '
          '{actuator="rotor5", type="failure", t0=0.5}]')


@dataclasses.dataclass
class Inputs:
    """What the flight's bank received at each of its steps, and how it was built."""

    params: NominalParams
    gains: EKFBankGains
    dt: float
    t: np.ndarray  # (n,)
    meas: np.ndarray  # (n, 19), layout uav_mj/control/layout.py
    u: np.ndarray  # (n, nu): the commands applied since the previous step
    events: list
    est_gain: np.ndarray  # (n, nu), the flight's own diagnosis


def _bank(params: NominalParams, gains: EKFBankGains, dt: float) -> EKFBank:
    return observer_class("ekf_bank")(params, gains, dt)


def _measurement(row: np.ndarray) -> Measurement:
    return Measurement(omega_b=row[0:3], acc_b=row[3:6], pos_w=row[6:9], vel_w=row[9:12],
                       quat_wxyz=row[12:16], euler_rpy=row[16:19])


@pytest.fixture(scope="module")
def flight() -> Inputs:
    sc = load_scenario(FLIGHT, [FAULTS, "sim.duration_s=0.9"])
    sim = Simulation(sc)
    res = sim.run()
    assert not res.diverged, res.divergence
    assert sim.ctrl_div == sim.obs_div == 1  # one trace row per bank step
    tr, p = res.trace, sim.params
    # the bank as uav_mj/simulation.py builds it
    dt_obs = sim.obs_div * sc.sim.dt_physics
    og = parse(observer_class(sc.observer.name).Gains, sc.observer.gains, source=sc.source,
               prefix="observer.gains")
    og = _observer_noise_from_sensors(og, sc, dt_obs)
    assert og == sim.observer.gains
    # the trace contract has no measured quaternion: rebuilt from the measured Euler angles
    quat = tr.get("meas_quat_wxyz")
    if quat is None:
        quat = np.array([rpy_to_quat(*e) for e in tr["meas_euler_rpy"]])
    meas = np.hstack([tr["meas_omega_b"], tr["meas_acc_b"], tr["meas_pos_w"], tr["meas_vel_w"],
                      quat, tr["meas_euler_rpy"]])
    # row j: the bank stepped before the controller, with the command of row j − 1 (row 0: the
    # hover command Simulation.reset sets); the last row is the end sample, no bank step
    hover = PseudoInverseAllocator(p.B4, p.ctrl_min, p.ctrl_max).allocate(
        np.array([p.weight, 0.0, 0.0, 0.0]))
    u = np.vstack([hover, tr["thrust_cmd"][:-2]])
    n = len(tr["t"]) - 1
    return Inputs(params=p, gains=og, dt=dt_obs, t=tr["t"][:n].copy(),
                  meas=np.ascontiguousarray(meas[:n]), u=np.ascontiguousarray(u),
                  events=res.events, est_gain=tr["est_gain"][:n].copy())


# ------------------------------------------------------------------------------------------------
# Helpers
# ------------------------------------------------------------------------------------------------


def _state(P: np.ndarray, S: np.ndarray) -> np.ndarray:
    """The law's state in S: everything but the scratch, the event records and their counters
    (a bank moves its records into ``events`` after every step)."""
    st = np.concatenate([S[:cb.S_SCRATCH], S[int(P[cb.P_S_BUF]):]])
    st[[cb.S_EV_N, cb.S_EV_LOST]] = 0.0
    return st


def _replay(inp: Inputs, gains: EKFBankGains, n: int | None = None) -> dict:
    """Step a bank through the flight's inputs, recording what the tests look at."""
    bank = _bank(inp.params, gains, inp.dt)
    seen = {"gate_closed": False, "started_at": None, "isolated": set(), "classes": set()}
    n = len(inp.t) if n is None else n
    for k in range(n):
        t = float(inp.t[k])
        dg = bank.step(t, _measurement(inp.meas[k]), inp.u[k])
        seen["gate_closed"] |= bool(np.isposinf(bank._excited_since).any())
        if seen["started_at"] is None and bank.started:
            seen["started_at"] = t
        seen["isolated"].add(dg.isolated)
        seen["classes"].update(int(c) for c in dg.fault_class)
    return {"bank": bank, "P": bank.kernel_P, "seen": seen}


def _kernel_steps(inp: Inputs, P: np.ndarray, S: np.ndarray, k0: int, k1: int,
                  diag_out: np.ndarray, tel_out: np.ndarray) -> None:
    for k in range(k0, k1):
        cb.step(P, S, float(inp.t[k]), inp.meas[k], inp.u[k], diag_out, tel_out)


# ------------------------------------------------------------------------------------------------
# The law on the flight
# ------------------------------------------------------------------------------------------------


def test_replay_reproduces_the_flight(flight):
    """The inputs are what the flight's bank saw: replayed, it gives the flight's diagnosis."""
    bank = _bank(flight.params, flight.gains, flight.dt)
    est = np.array([bank.step(float(t), _measurement(r), u).est_gain
                    for t, r, u in zip(flight.t, flight.meas, flight.u, strict=True)])
    # the quaternion is rebuilt from Euler angles (1e-15): equal to round-off, same events
    np.testing.assert_allclose(est, flight.est_gain, atol=1e-9)
    assert bank.events == flight.events
    assert [e[1].split(",")[0] for e in bank.events] == ["rotor6: gain fault", "rotor5: failure"]


def test_flight_gains_every_phase(flight):
    """The simulation's own gains: t_start, both fault classes, re-basing, the gate."""
    out = _replay(flight, flight.gains)
    seen, bank = out["seen"], out["bank"]
    assert seen["started_at"] == pytest.approx(flight.gains.t_start, abs=1.5 * flight.dt)
    assert seen["classes"] == {0, 1, 2} and seen["isolated"] >= {-1, 4, 5}
    assert seen["gate_closed"]  # rotors 2 and 3 switched off after the failure
    assert len(bank.events) == 2
    assert out["P"][cb.P_USE_DRAG] == 1.0 and out["P"][cb.P_USE_GATE] == 1.0
    # the others assume the faulty rotors at their trusted estimates (re-basing)
    assert np.array_equal(bank.base[[4, 5]], bank.trusted[[4, 5]])
    assert np.all(bank.base[:4] == 1.0)


@pytest.mark.parametrize("S", [1.0, 1.04, 1.08])
def test_fading_factor(flight, S):
    """Seed 001's three S, with the flight's gains."""
    out = _replay(flight, dataclasses.replace(flight.gains, S=S))
    # without fading (S = 1) the estimates move too slowly for a class change in 0.9 s
    assert bool(out["bank"].events) == (S > 1.0)


@pytest.mark.parametrize("name", ["s001_observer_S100", "s001_observer_S104",
                                  "s001_observer_S108"])
def test_observer_scenarios_gains(flight, name):
    """The estimation-only scenarios' gains (g0 = 0, t_start = 0.06 s, no class change)."""
    sc = load_scenario(REPO / "scenarios" / f"{name}.toml")
    og = parse(observer_class(sc.observer.name).Gains, sc.observer.gains, source=sc.source,
               prefix="observer.gains")
    og = _observer_noise_from_sensors(og, sc, flight.dt)
    assert og.t_start == 0.06 and og.g0 == 0.0
    out = _replay(flight, og)
    assert out["seen"]["started_at"] == pytest.approx(0.06, abs=1.5 * flight.dt)
    assert out["bank"].events == []


@pytest.mark.parametrize("extra", [
    {"model_drag": False},
    {"min_excitation": 0.0},
    # a window longer than 128 samples: the exact re-sum takes numpy's pairwise recursion
    {"window": 0.15, "q_thrust_rel": 0.05, "q_gain": 1e-7},
    {"t_start": 0.0, "confirm_time": 0.0, "hysteresis": 0.0},
], ids=["no_drag", "no_gate", "long_window_q_thrust", "t_start_0_no_confirm"])
def test_variants(flight, extra):
    out = _replay(flight, dataclasses.replace(flight.gains, **extra))
    P = out["P"]
    if "model_drag" in extra:
        assert P[cb.P_USE_DRAG] == 0.0
    if "min_excitation" in extra:
        assert P[cb.P_USE_GATE] == 0.0 and not out["seen"]["gate_closed"]
    if "window" in extra:
        assert P[cb.P_N_WINDOW] > 128 and P[cb.P_Q2] > 0
    assert out["bank"].events


# ------------------------------------------------------------------------------------------------
# Reset, events buffer, allocation
# ------------------------------------------------------------------------------------------------


def test_reset_semantics(flight):
    """pack() of a flown-then-reset bank = a fresh bank; S0 restarts the compiled flight."""
    fresh = _bank(flight.params, flight.gains, flight.dt)
    P0, S0 = cb.pack(fresh)
    assert np.array_equal(fresh.kernel_S, S0)
    bank = _replay(flight, flight.gains, n=700)["bank"]
    assert bank.events
    P1, S1 = cb.pack(bank)  # whatever state the bank is in
    assert np.array_equal(P1, P0) and np.array_equal(S1, S0)
    bank.reset()
    assert np.array_equal(bank.kernel_S, S0) and bank.events == []
    assert np.array_equal(bank.telemetry, fresh.telemetry)
    assert np.array_equal(bank.est_gain, fresh.est_gain)
    # compiled: run, restart from S0, run again: identical, and the bank's events
    nu = bank.nu
    runs = []
    S = S0.copy()
    for _ in range(2):
        S[:] = S0
        d, tl = np.zeros(2 * nu + 1), np.zeros(3 * nu)
        rec = []
        for k in range(700):
            cb.step(P0, S, float(flight.t[k]), flight.meas[k], flight.u[k], d, tl)
            rec.append(np.concatenate([d, tl]))
        runs.append((np.array(rec), _state(P0, S), cb.events_from_state(P0, S)))
    assert np.array_equal(runs[0][0], runs[1][0]) and np.array_equal(runs[0][1], runs[1][1])
    assert runs[0][2] == runs[1][2] == _replay(flight, flight.gains, n=700)["bank"].events


def test_event_buffer_overflow_is_counted(flight):
    bank = _replay(flight, flight.gains)["bank"]
    P, S = cb.pack(bank, event_capacity=1)
    d, tl = np.zeros(2 * bank.nu + 1), np.zeros(3 * bank.nu)
    _kernel_steps(flight, P, S, 0, len(flight.t), d, tl)
    assert len(bank.events) == 2 and S[cb.S_EV_N] == 1 and S[cb.S_EV_LOST] == 1
    with pytest.warns(UserWarning, match="1 class change"):
        assert cb.events_from_state(P, S) == bank.events[:1]
    P0, S0 = cb.pack(bank, event_capacity=0)
    _kernel_steps(flight, P0, S0, 0, len(flight.t), d, tl)
    assert S0[cb.S_EV_N] == 0 and S0[cb.S_EV_LOST] == 2
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert cb.events_from_state(P0, S0) == []
    assert cb.diagnosis(P0, d).isolated == bank.isolated


@njit
def _drive(P, S, t, meas, u, diag_out, tel_out, n):
    for k in range(n):
        cb.step(P, S, t[k], meas[k], u[k], diag_out, tel_out)


def test_step_does_not_allocate(flight):
    """No NRT allocation per step (numba's allocation counters, around a compiled loop)."""
    try:
        from numba.core.runtime import _nrt_python, rtsys
        _nrt_python.memsys_enable_stats()
    except (ImportError, AttributeError):  # pragma: no cover - numba internals moved
        pytest.skip("numba's allocation statistics are not available")
    bank = _bank(flight.params, dataclasses.replace(flight.gains, window=0.15), flight.dt)
    P, S = cb.pack(bank)
    d, tl = np.zeros(2 * bank.nu + 1), np.zeros(3 * bank.nu)
    args = (P, S, flight.t, flight.meas, flight.u, d, tl)
    _drive(*args, 0)
    try:
        a0 = rtsys.get_allocation_stats()
        _drive(*args, 0)  # the cost of passing the arrays in (one meminfo each)
        a1 = rtsys.get_allocation_stats()
        _drive(*args, len(flight.t))  # t_start, the filter, the gate, transitions, events
        a2 = rtsys.get_allocation_stats()
    finally:
        _nrt_python.memsys_disable_stats()
    assert S[cb.S_EV_N] == 2 and P[cb.P_N_WINDOW] > 128
    assert (a2.alloc - a1.alloc) == (a1.alloc - a0.alloc)
    assert (a2.mi_alloc - a1.mi_alloc) == (a1.mi_alloc - a0.mi_alloc)


def test_pack_rejects_and_layout_is_consistent(flight):
    bank = _bank(flight.params, flight.gains, flight.dt)
    P, S = cb.pack(bank)
    assert P.shape == (cb.P_N,) and S.shape == (int(P[cb.P_S_LEN]),)
    assert int(P[cb.P_S_BUF]) == cb.S_EV + cb.EV_REC * cb.EVENT_CAPACITY
    assert len(S) - int(P[cb.P_S_BUF]) == bank.nu * bank.n_window
    with pytest.raises(ValueError, match="event_capacity"):
        cb.pack(bank, event_capacity=-1)
    with pytest.raises(ValueError, match="rotors"):
        cb.events_from_state(P, S, type("B", (), {"nu": 4})())


# ------------------------------------------------------------------------------------------------
# unpack: a compiled flight's state into the bank (what CompiledFlight.sync does)
# ------------------------------------------------------------------------------------------------

#: steps continued after unpacking (fewer where the flight ends sooner)
K_MORE = 200


@pytest.fixture(scope="module")
def checkpoints(flight) -> dict[str, int]:
    """Steps after which to unpack, chosen where the state is in each of its phases."""
    bank = _bank(flight.params, flight.gains, flight.dt)
    P, S = cb.pack(bank)
    d, tl = np.zeros(2 * bank.nu + 1), np.zeros(3 * bank.nu)
    first: dict[str, int] = {}
    for k in range(len(flight.t)):
        _kernel_steps(flight, P, S, k, k + 1, d, tl)
        for name, now in (("started", S[cb.S_STARTED] != 0), ("pending", S[cb.S_N_PENDING] > 0),
                          ("first_event", S[cb.S_EV_N] > 0)):
            if now and name not in first:
                first[name] = k + 1
    assert first.keys() == {"started", "pending", "first_event"}
    assert first["started"] < first["pending"] < first["first_event"]
    return {"reset": 0, "before_t_start": 3, **first, "late": len(flight.t) - K_MORE}


@pytest.mark.parametrize("into", ["fresh", "flown"])
@pytest.mark.parametrize("at", ["reset", "before_t_start", "started", "pending", "first_event",
                                "late"])
def test_unpack_then_continue_in_python(flight, checkpoints, at, into):
    """(a) After N steps on the compiled path's own arrays, ``unpack`` makes the bank read as
    that state (state, events, diagnosis, telemetry) and as a bank that made the N steps itself.
    (b) ``bank.step`` then continues as the arrays do, bit for bit.

    ``into``: a freshly built bank; one that flew the whole flight first (everything must be
    overwritten, also back to the reset state).
    """
    n = checkpoints[at]
    ref = _replay(flight, flight.gains, n=n)["bank"]  # the bank that makes the N steps itself
    P, S = cb.pack(ref)
    nu = ref.nu
    d, tl = np.zeros(2 * nu + 1), np.zeros(3 * nu)
    _kernel_steps(flight, P, S, 0, n, d, tl)
    bank = _bank(flight.params, flight.gains, flight.dt)
    if into == "flown":
        for k in range(len(flight.t)):
            bank.step(float(flight.t[k]), _measurement(flight.meas[k]), flight.u[k])
        assert len(bank.events) == 2
    events_list = bank.events
    cb.unpack(bank, P, S)
    assert bank.events is events_list  # updated in place, as a flight appends to it

    # (a) the kernel's state, exactly
    assert np.array_equal(_state(P, bank.kernel_S), _state(P, S))
    assert np.array_equal(_state(P, bank.kernel_S), _state(P, ref.kernel_S))
    assert bank.events == cb.events_from_state(P, S) == ref.events
    if n > 0:  # diag_out/tel_out are written by the steps
        assert np.array_equal(bank.est_gain, d[:nu]) and bank.isolated == d[2 * nu]
        assert np.array_equal(bank.fault_class, d[nu:2 * nu])
        assert np.array_equal(bank.telemetry, tl)
    assert np.array_equal(bank.est_gain, ref.est_gain)
    assert np.array_equal(bank.telemetry, ref.telemetry)
    if at == "first_event":
        assert len(bank.events) == 1 and (bank.P[:, 6, 6] == flight.gains.p0_gain).sum() == nu - 1
    if at == "late":
        assert len(bank.events) == 2 and np.isposinf(bank._excited_since).any()
        assert (bank.fault_class > 0).sum() == 2

    # (b) continuing: the bank's step and the arrays' step agree at every step
    n_end = min(n + K_MORE, len(flight.t))
    for k in range(n, n_end):
        t, row = float(flight.t[k]), flight.meas[k]
        dg = bank.step(t, _measurement(row), flight.u[k])
        cb.step(P, S, t, row, flight.u[k], d, tl)
        assert np.array_equal(_state(P, bank.kernel_S), _state(P, S)), k
        assert np.array_equal(bank.telemetry, tl) and np.array_equal(dg.est_gain, d[:nu]), k
        assert np.array_equal(dg.fault_class, d[nu:2 * nu]) and dg.isolated == d[2 * nu], k
        assert bank.events == cb.events_from_state(P, S), k
    if n_end == len(flight.t):
        assert bank.events == flight.events


def test_unpack_rejects_another_layout(flight):
    bank = _bank(flight.params, flight.gains, flight.dt)
    P, S = cb.pack(bank)
    other = _bank(flight.params, dataclasses.replace(flight.gains, window=0.08), flight.dt)
    with pytest.raises(ValueError, match="window"):
        cb.unpack(other, P, S)
    with pytest.raises(ValueError, match="entries"):
        cb.unpack(bank, P, S[:-1])
    P4 = P.copy()
    P4[cb.P_NU] = 4
    with pytest.raises(ValueError, match="rotors"):
        cb.unpack(bank, P4, S)
    Pd = P.copy()
    Pd[cb.P_SQS] += 1e-3
    with pytest.raises(ValueError, match="configuration"):
        cb.unpack(bank, Pd, S)
    assert np.array_equal(bank.kernel_S, S)  # a rejected unpack leaves the bank as it was
    assert np.array_equal(other.kernel_S, cb.pack(other)[1])


def test_a_compiled_flight_leaves_sim_observer_as_a_python_flight_does():
    """``CompiledFlight.sync`` unpacks the bank: after (and during) a compiled flight,
    ``sim.observer`` is the Python flight's, bit for bit (seed 001's flight, template
    controller, a rotor-6 gain fault at 2 s: the trace itself is identical, test_fastpath)."""
    sims, results, samples = {}, {}, {}
    for backend in ("python", "compiled"):
        sim = Simulation(load_scenario(FLIGHT, [
            "sim.duration_s=2.6", 'controller.name="template"', "controller.gains={}",
            f'sim.backend="{backend}"']))
        assert sim.backend == backend
        P = sim.observer.kernel_P
        seen = []

        def hook(s: Simulation, step: int, P: np.ndarray = P, seen: list = seen) -> None:
            seen.append((step, _state(P, s.observer.kernel_S), list(s.observer.events)))

        results[backend] = sim.run(on_sample=hook, sample_every=500)
        sims[backend], samples[backend] = sim, seen
    a, b = sims["python"].observer, sims["compiled"].observer
    assert results["python"].events and results["compiled"].events == results["python"].events
    assert a.events == b.events == results["python"].events
    assert np.array_equal(a.est_gain, b.est_gain) and (b.fault_class > 0).any()
    assert np.array_equal(a.fault_class, b.fault_class)
    assert np.array_equal(_state(P, a.kernel_S), _state(P, b.kernel_S))
    assert np.array_equal(a.telemetry, b.telemetry)
    # mid-flight too: sync() unpacks before the video hook looks
    sa, sb = samples["python"], samples["compiled"]
    assert [s[0] for s in sa] == [s[0] for s in sb] and len(sa) > 3
    for (step, xa, ea), (_, xb, eb) in zip(sa, sb, strict=True):
        assert np.array_equal(xa, xb) and ea == eb, step
