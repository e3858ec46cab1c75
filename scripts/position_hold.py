"""Holding position through an undiagnosed rotor loss: the position disturbance observer.

Every shipped cascade flies a hover, a survivable loss hits (tilted hex: rotors 1 and 2 each lose
25 %, 50 ms apart; Pixhawk quad: rotor 1 loses 20 %), with ``knowledge = "none"`` and no
observer bank: nothing tells the controller or the allocator. Each case is flown twice, with the
position disturbance observer off (the law as shipped) and on (``disturbance_observer`` > 0;
``controllers/smc.py``, "position DOB"), on the compiled callback with the project's usual
sensor noise::

    python scripts/position_hold.py            # the table of docs/seed00N.md
    python scripts/position_hold.py --only pid ftsmc
    python scripts/position_hold.py --only ftsmc --set disturbance_observer=4   # a sweep point

Columns: the error ‖p − p_ref‖ 3 s after the (first) fault with the DOB off ("off") and on
("on"), the largest over the following 0.5 s (so one lucky sample does not count); the peak error
after the fault with it on; the settling time with it on (from the fault to the last sample at
or above 2 cm). NFTSMC (its ESO) and RBF-SMC (its adaptive network) already estimate the
disturbance; they are flown once, as shipped, for comparison. ``tests/test_position_hold.py``
imports :data:`CASES` and :func:`fly` from here.
"""

from __future__ import annotations

import argparse
import json
import sys
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
T_FAULT = 1.0  # s, first fault
HOLD = 0.02  # m, the position error to return below
AFTER = 3.0  # s after the fault


def _gains(scenario: str) -> dict[str, Any]:
    """The ``[controller.gains]`` of a shipped scenario (one source for the tuned sets)."""
    with open(ROOT / "scenarios" / scenario, "rb") as f:
        return dict(tomllib.load(f)["controller"].get("gains", {}))


#: FTSMC: the set tuned in MuJoCo for the S002 step (docs/seed002.md).
FTSMC_GAINS = _gains("s002_step.toml")
#: RGFTSMC: seed 000 Table 2 with the rotor-airframe attitude gains (controllers/README.md).
RGFTSMC_GAINS = _gains("s000_quad.toml")

FAULTS = {
    "tilted_hex": [
        {"actuator": "rotor1", "type": "loss",
         "profile": {"kind": "step", "t0": T_FAULT, "value": 0.25}},
        {"actuator": "rotor2", "type": "loss",
         "profile": {"kind": "step", "t0": T_FAULT + 0.05, "value": 0.25}},
    ],
    "pixhawk_quad": [
        {"actuator": "rotor1", "type": "loss",
         "profile": {"kind": "step", "t0": T_FAULT, "value": 0.20}},
    ],
}
FAULT_TEXT = {"tilted_hex": "rotors 1, 2 −25 %", "pixhawk_quad": "rotor 1 −20 %"}

SENSORS = {
    "gyro": {"noise_std": 0.003},
    "accelerometer": {"noise_std": 0.03},
    "attitude": {"noise_std": 0.002},
    "position": {"noise_std": 0.001, "rate_hz": 100.0},
    "velocity": {"noise_std": 0.005, "rate_hz": 100.0},
}


@dataclass(frozen=True)
class Case:
    """One controller on one airframe: its gains, and what switches the DOB on (``None``: the
    controller has its own disturbance estimate and no DOB option)."""

    controller: str
    airframe: str
    gains: dict[str, Any] = field(default_factory=dict)
    dob: dict[str, Any] | None = None


#: The DOB bandwidths: the largest of 2, 3, 4, 6 rad/s that settled on both airframes without
#: oscillating (docs). The backstepping SMC's own ``ki_pos`` integrator is switched off with
#: the DOB: two integrators on one loop leave a slow, 1–2 cm tail for seconds.
CASES: tuple[Case, ...] = tuple(
    case
    for af in ("tilted_hex", "pixhawk_quad")
    for case in (
        Case("pid", af, {}, {"disturbance_observer": 4.0}),
        Case("backstepping_smc", af, {}, {"disturbance_observer": 4.0, "ki_pos": [0.0] * 3}),
        Case("ftsmc", af, FTSMC_GAINS, {"disturbance_observer": 2.0}),
        Case("rgftsmc", af, RGFTSMC_GAINS, {"disturbance_observer": 2.0}),
        Case("nftsmc", af),
        Case("rbf_smc", af),
    )
)


def scenario(case: Case, dob: bool, duration: float, backend: str = "compiled",
             extra: dict[str, Any] | None = None):
    """The hover-and-fault scenario of ``case`` (the DOB on if ``dob``; ``extra`` gains last)."""
    from uav_mj.scenario import scenario_from_dict

    gains = {**case.gains, **(case.dob if dob and case.dob else {}), **(extra or {})}
    return scenario_from_dict({
        "name": f"hold_{case.controller}_{case.airframe}",
        "sim": {"airframe": case.airframe, "duration_s": duration, "seed": 1,
                "backend": backend},
        "initial": {"pos_w": [0.0, 0.0, 2.0], "motors": "hover"},
        "reference": {"kind": "hover", "pos_w": [0.0, 0.0, 2.0]},
        "controller": {"name": case.controller, "rate_hz": 1000.0, "knowledge": "none",
                       "gains": gains},
        "faults": FAULTS[case.airframe],
        "sensors": SENSORS,
    }, source="scripts/position_hold.py")


@dataclass(frozen=True)
class Hold:
    """What one flight gives: errors in m, times in s."""

    at_3s: float  # max ‖e‖ over [t_f + 3, t_f + 3.5]
    peak: float  # max ‖e‖ after the fault
    settle: float  # from the fault to the last sample with ‖e‖ ≥ HOLD (inf: still above)
    end: float  # max ‖e‖ over the last 0.5 s of the flight
    diverged: bool


def fly(case: Case, dob: bool, duration: float = T_FAULT + AFTER + 0.5,
        backend: str = "compiled") -> Hold:
    """Fly ``case`` and measure the hold."""
    from uav_mj.simulation import Simulation

    res = Simulation(scenario(case, dob, duration, backend)).run()
    t = np.asarray(res.trace["t"])
    e = np.linalg.norm(np.asarray(res.trace["pos_w"]) - np.asarray(res.trace["ref_pos_w"]),
                       axis=1)
    after = t >= T_FAULT
    window = (t >= T_FAULT + AFTER) & (t <= T_FAULT + AFTER + 0.5)
    above = np.nonzero(after & (e >= HOLD))[0]
    if not len(above):
        settle = 0.0
    elif above[-1] == len(t) - 1:
        settle = float("inf")
    else:
        settle = float(t[above[-1] + 1] - T_FAULT)
    end = float(e[t >= t[-1] - 0.5].max())
    return Hold(float(e[window].max()), float(e[after].max()), settle, end, bool(res.diverged))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--only", nargs="*", default=[], help="controller names (default: all)")
    ap.add_argument("--duration", type=float, default=T_FAULT + 6.0,
                    help="flight length, s (default: 6 s after the fault)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a gain for the flights with the DOB on (VALUE in JSON), e.g. "
                         "disturbance_observer=3 or ki_pos=[0.3,0.3,1]")
    a = ap.parse_args(argv)
    if a.duration < T_FAULT + AFTER + 0.5:
        print(f"--duration must be ≥ {T_FAULT + AFTER + 0.5:g} s", file=sys.stderr)
        return 2
    extra: dict[str, Any] = {}
    for item in a.set:
        key, sep, value = item.partition("=")
        try:
            if not sep or not key:
                raise ValueError(item)
            extra[key.strip()] = json.loads(value)
        except ValueError:
            print(f"--set {item!r}: expected KEY=VALUE with a JSON value", file=sys.stderr)
            return 2
    tail = f"+{a.duration - T_FAULT:g} s"
    print("| controller | airframe | fault (knowledge none) | DOB | error +3 s, off | "
          f"error +3 s, on | peak, on | settling to 2 cm, on | error {tail}, off / on |")
    print("|---|---|---|---|---|---|---|---|---|")
    for case in CASES:
        if a.only and case.controller not in a.only:
            continue
        off = fly(case, False, a.duration)
        if case.dob:
            case = Case(case.controller, case.airframe, case.gains, {**case.dob, **extra})
        on = fly(case, True, a.duration) if case.dob else None
        cm = lambda h: f"{100 * h.at_3s:.2f} cm" + (" (diverged)" if h.diverged else "")  # noqa: E731
        st = lambda h: "> flight" if h.settle == float("inf") else f"{h.settle:.2f} s"  # noqa: E731
        dob = (", ".join(f"{k} = {v:g}" if not isinstance(v, list)
                         else f"{k} = [{', '.join(f'{x:g}' for x in v)}]"
                         for k, v in case.dob.items()) if case.dob else "built in")
        if on is None:
            print(f"| {case.controller} | {case.airframe} | {FAULT_TEXT[case.airframe]} | "
                  f"{dob} | {cm(off)} | — | {100 * off.peak:.1f} cm (as shipped) | "
                  f"{st(off)} (as shipped) | {100 * off.end:.2f} cm / — |")
        else:
            print(f"| {case.controller} | {case.airframe} | {FAULT_TEXT[case.airframe]} | "
                  f"{dob} | {cm(off)} | {cm(on)} | {100 * on.peak:.1f} cm | {st(on)} | "
                  f"{100 * off.end:.2f} / {100 * on.end:.2f} cm |")
        sys.stdout.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())
