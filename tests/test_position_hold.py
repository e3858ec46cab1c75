"""Holding position through an undiagnosed rotor loss (the position disturbance observer).

The cases, faults and measurements are those of ``scripts/position_hold.py`` (imported, not
copied): tilted hex with rotors 1 and 2 each −25 % 50 ms apart, Pixhawk quad with rotor 1
−20 %, ``knowledge = "none"``, the project's sensor noise, compiled callback.
"""

from __future__ import annotations

import importlib
import math
import runpy
from pathlib import Path

import numpy as np
import pytest

from uav_mj.errors import ConfigError
from uav_mj.simulation import Simulation
from uav_mj.types import Measurement, ReferenceSample

pytestmark = pytest.mark.integration

_HOLD = runpy.run_path(str(Path(__file__).resolve().parent.parent / "scripts" /
                           "position_hold.py"))
CASES = [c for c in _HOLD["CASES"] if c.dob is not None]
fly, scenario, HOLD = _HOLD["fly"], _HOLD["scenario"], _HOLD["HOLD"]


@pytest.mark.parametrize("case", CASES, ids=lambda c: f"{c.controller}-{c.airframe}")
def test_dob_returns_the_position_within_3_s_and_the_law_alone_does_not(case):
    """With the DOB on, the error 3 s after the fault (the largest over the next 0.5 s) is below
    2 cm; with it off (the shipped law) the same flight leaves at least 1.5 cm and 3× the error
    with it on, so the test fails if the term did nothing (measured, docs/seed002.md "Holding
    position": 1.8–45 cm off, 0.13–1.4 cm on; FTSMC on the quad is the one case that already
    holds 2 cm off, at 1.84 cm)."""
    on = fly(case, True)
    off = fly(case, False)
    assert not on.diverged and not off.diverged
    assert on.at_3s < HOLD, on
    assert off.at_3s > 0.015 and off.at_3s > 3.0 * on.at_3s, (off, on)


def _short(case, **gains):
    return Simulation(scenario(case, False, 1.3, extra=gains)).run().trace


@pytest.mark.parametrize("case", [c for c in CASES if c.airframe == "tilted_hex"],
                         ids=lambda c: c.controller)
def test_dob_off_flies_the_law_as_shipped(case):
    """Off (bandwidth 0), the DOB's other setting changes no bit of a faulted flight: the law's
    arithmetic is the committed one (``scripts/golden.py check`` compares the seed scenarios
    with the committed traces; this checks the switch itself)."""
    a = _short(case)
    b = _short(case, disturbance_observer=0.0, dob_limit=0.5)
    for k in ("pos_w", "actuator_force", "ctrl_telemetry"):
        assert np.asarray(a[k]).tobytes() == np.asarray(b[k]).tobytes(), k


def _controller(case):
    return Simulation(scenario(case, True, 0.1, backend="python")).controller


def _dob_state(ctrl) -> np.ndarray:
    """The DOB's state z (d̂ = z + L v), read where the controller's law module keeps it."""
    o = importlib.import_module(type(ctrl).kernel).S_DOB
    return ctrl._S[o:o + 3]


@pytest.mark.parametrize("case", [c for c in CASES if c.airframe == "pixhawk_quad"],
                         ids=lambda c: c.controller)
def test_dob_estimate_stays_clamped_when_the_vehicle_cannot_follow(case):
    """Anti-windup. A vehicle that does not move although the law asks it to (sitting 0.3 m
    below its reference: the commanded climb never shows in the velocity) makes the DOB
    integrate the law's demand; the clamp holds the estimate at ``dob_limit``. A reference
    30 m away saturates the tilt on every step: the DOB state is frozen (stays exactly 0)."""
    ctrl = _controller(case)
    lim = ctrl.g.dob_limit
    L = ctrl.g.disturbance_observer
    meas, ref = Measurement(), ReferenceSample()
    meas.pos_w[:] = (0.0, 0.0, 1.7)
    ref.pos_w[:] = (0.0, 0.0, 2.0)
    for k in range(5000):
        ctrl.compute(k * 1e-3, meas, ref, None)
        z = _dob_state(ctrl)
        assert np.all(np.abs(z + L * meas.vel_w) <= lim + 1e-12)
    assert abs(_dob_state(ctrl)[2]) == pytest.approx(lim)  # the clamp, not the dynamics, held it
    ctrl.reset()
    ref.pos_w[:] = (30.0, 0.0, 1.7)
    meas.vel_w[:] = (1.0, 0.0, 0.0)
    for k in range(2000):
        ctrl.compute(k * 1e-3, meas, ref, None)
        assert math.isfinite(float(ctrl.desired_rpy[1]))
    assert np.all(_dob_state(ctrl) == 0.0)


@pytest.mark.parametrize("controller", sorted({c.controller for c in CASES}))
@pytest.mark.parametrize("gains, key", [({"disturbance_observer": -1.0}, "disturbance_observer"),
                                        ({"disturbance_observer": 1500.0}, "disturbance_observer"),
                                        ({"dob_limit": 0.0}, "dob_limit")])
def test_bad_dob_gains_are_config_errors_naming_the_key(controller, gains, key):
    """A negative bandwidth, one the 1 kHz forward-Euler step cannot run (L dt ≥ 1), or a clamp
    ≤ 0 is refused when the scenario is built or the controller constructed, naming the key."""
    case = next(c for c in CASES if c.controller == controller)
    with pytest.raises(ConfigError, match=rf"controller\.gains\.{key}"):
        Simulation(scenario(case, False, 0.1, extra=gains))
