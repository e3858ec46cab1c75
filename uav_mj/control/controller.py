"""The controller interface: what a researcher implements to fly their own law.

A controller is a class with a gains dataclass, constructed once per flight with a
:class:`ControllerContext` (the frozen nominal parameters, its time step, and the fault knowledge
the scenario grants it), then called at its own rate::

    class MyGains:            # a frozen dataclass; scenario [controller.gains] fills it
        kp: float = 4.0

    class MyController:
        name = "mine"
        output = "wrench"     # [Fz, τx, τy, τz] body, sent through the simulation's allocator
        Gains = MyGains

        def __init__(self, ctx: ControllerContext, gains: MyGains): ...
        def reset(self) -> None: ...
        def compute(self, t, meas, ref, diag) -> np.ndarray: ...

named in a scenario as ``"module:Class"`` or registered under a name through the entry-point
group ``uav_mj.controllers`` (:mod:`uav_mj.control.registry`). Such a class flies on the Python
callback; a law written once as the compiled ``step`` of a
:class:`~uav_mj.control.kernel.KernelController` flies on both (``controllers/template.py``,
``controllers/README.md``).

A controller sees only ``meas`` (sensors, with noise), ``ref`` (the reference), ``diag`` (the
observer bank's estimates, when a bank runs) and its context. It never holds the live model and
never reads the fault truth, except through ``ctx.oracle`` when the scenario's
``knowledge = "oracle"`` explicitly grants it (seed 000 assumes ρ known).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar, Literal, Protocol, runtime_checkable

import numpy as np

from uav_mj.params import NominalParams
from uav_mj.types import Diagnosis, FaultBounds, Measurement, ReferenceSample

__all__ = [
    "Controller",
    "ControllerContext",
    "Diagnosis",
    "FaultBounds",
    "FaultOracle",
    "Measurement",
    "ReferenceSample",
]

Knowledge = Literal["none", "oracle", "bounds", "estimated"]

#: ``oracle(t) -> (gain (nu,), bias (nu,), disturbance (4,))``: the true actuator effectiveness
#: 1 − ρ, bias f and channel disturbance [d_z, d_φ, d_θ, d_ψ] (accelerations) at time t.
FaultOracle = Callable[[float], tuple[np.ndarray, np.ndarray, np.ndarray]]


@dataclass(frozen=True)
class ControllerContext:
    """What a controller is given at construction.

    Attributes
    ----------
    params : NominalParams
        Frozen nominal parameters of the airframe (mass, inertia, allocation, limits).
    dt : float
        Control period, s (an integer multiple of the physics step).
    knowledge : str
        Fault knowledge granted by the scenario: ``none``, ``oracle`` (truth of ρ, f, d via
        ``oracle``, as seed 000 assumes), ``bounds`` (only ``bounds.F``, ``bounds.D``; ρ taken as
        0) or ``estimated`` (ρ̂ from the observer bank through ``diag``).
    bounds : FaultBounds
        Known bias/disturbance bounds (seed 000 Assumption 2); with ``knowledge =
        "estimated"``, the bounds on what the diagnosis leaves unknown
        (:func:`uav_mj.simulation.controller_bounds`).
    oracle : FaultOracle or None
        Only set when ``knowledge == "oracle"``.
    """

    params: NominalParams
    dt: float
    knowledge: Knowledge = "none"
    bounds: FaultBounds = FaultBounds()
    oracle: FaultOracle | None = None


@runtime_checkable
class Controller(Protocol):
    """Protocol every controller satisfies (structural: no base class needed)."""

    name: ClassVar[str]
    #: ``"wrench"``: compute returns [Fz, τx, τy, τz] (N, N·m, body axes) for the simulation's
    #: allocator; ``"actuators"``: compute returns the actuator commands (nu,) itself.
    output: ClassVar[str]
    #: Names of the values in ``telemetry`` (e.g. sliding variables), logged every control step.
    telemetry_names: tuple[str, ...]
    telemetry: np.ndarray
    #: Desired attitude (roll, pitch, yaw), rad, of the last compute (logged).
    desired_rpy: np.ndarray

    def reset(self) -> None: ...

    def compute(
        self,
        t: float,
        meas: Measurement,
        ref: ReferenceSample,
        diag: Diagnosis | None,
    ) -> np.ndarray: ...
