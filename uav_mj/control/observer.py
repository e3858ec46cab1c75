"""The observer-bank interface (seed 001 §3.1 is the reference implementation).

An observer bank is constructed once per flight with the frozen nominal parameters, its gains
dataclass and its period, then stepped at its own rate with the sensors and the actuator commands
the controller sent on the previous control step::

    bank = EKFBank(params, gains, dt)
    diag = bank.step(t, meas, thrust_cmd)   # -> uav_mj.types.Diagnosis

It never reads the fault truth or the live model. ``events`` collects ``(t, text)`` diagnosis
events (a rotor declared faulty, a class change) for logs and the Rerun recording.

A compiled observer (a ``kernel`` module with ``pack`` and ``step``, as
``controllers/observers/ekf_bank.py`` and ``joint.py``) writes its diagnosis into a flat
``diag_out`` of :func:`uav_mj.control.layout.diag_n` floats: ``[est_gain (nu), fault_class (nu),
isolated, est_bias (nu), est_accel (3)]``. An observer without bias or acceleration estimates
leaves those blocks at zero (the buffer starts zeroed), so the allocator and, in ``estimated``
mode, the controller (``aux[A_EST_ACCEL]``) get zeros. After a compiled flight the module's
``diagnosis(P, diag_out)`` (the one its Python observer returns) turns the buffer into a
:class:`~uav_mj.types.Diagnosis`; without one, only est_gain, fault_class and isolated are read.

An observer may declare ``estimates``, a set of ``"bias"`` (its ``est_bias`` is the rotors'
additive bias, which the allocator removes) and ``"accel"`` (its ``est_accel``, which a
controller in ``estimated`` mode compensates): the controller's robust terms then need only bound
the estimate's error (``controller.residual_bounds``, :func:`uav_mj.simulation.controller_bounds`).
Without it, the observer is taken to estimate neither (the seed 001 bank).
"""

from __future__ import annotations

from typing import ClassVar, Protocol, runtime_checkable

import numpy as np

from uav_mj.types import Diagnosis, Measurement


@runtime_checkable
class ObserverBank(Protocol):
    name: ClassVar[str]
    events: list[tuple[float, str]]
    #: Names of extra per-step values in ``telemetry`` (e.g. residual norms), logged.
    telemetry_names: tuple[str, ...]
    telemetry: np.ndarray

    def reset(self) -> None: ...

    def step(self, t: float, meas: Measurement, thrust_cmd: np.ndarray) -> Diagnosis: ...
