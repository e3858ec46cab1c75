"""Plain data passed between the simulation, controllers and observers.

Names carry frame and unit: ``_w`` world (z up), ``_b`` body (x forward, z up),
``quat_wxyz`` is MuJoCo's scalar-first quaternion, angles in radians.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(slots=True)
class Measurement:
    """What the sensors report at one control step (noise, bias and sample-and-hold applied).

    The simulation updates one instance in place every control step: a controller that wants to
    keep a value must copy it.

    Attributes
    ----------
    t : float
        Time stamp, s.
    pos_w, vel_w : ndarray (3,)
        Motion-capture position (m) and velocity (m/s) of the IMU site, world frame.
    quat_wxyz : ndarray (4,)
        Attitude estimate, body to world, scalar first.
    euler_rpy : ndarray (3,)
        The same attitude as ZYX Euler angles (roll φ, pitch θ, yaw ψ), rad.
    omega_b : ndarray (3,)
        Gyro: body angular rate (p, q, r), rad/s.
    acc_b : ndarray (3,)
        Accelerometer: specific force in body axes, m/s² (reads +g on z at rest).
    """

    t: float = 0.0
    pos_w: np.ndarray = field(default_factory=lambda: np.zeros(3))
    vel_w: np.ndarray = field(default_factory=lambda: np.zeros(3))
    quat_wxyz: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0, 0.0]))
    euler_rpy: np.ndarray = field(default_factory=lambda: np.zeros(3))
    omega_b: np.ndarray = field(default_factory=lambda: np.zeros(3))
    acc_b: np.ndarray = field(default_factory=lambda: np.zeros(3))


@dataclass(slots=True)
class ReferenceSample:
    """Reference at one instant, with analytic derivatives.

    ``pos_w``, ``vel_w``, ``acc_w`` (3,), world, m, m/s, m/s²; ``yaw``, ``yaw_rate``,
    ``yaw_acc`` in rad, rad/s, rad/s².
    """

    pos_w: np.ndarray = field(default_factory=lambda: np.zeros(3))
    vel_w: np.ndarray = field(default_factory=lambda: np.zeros(3))
    acc_w: np.ndarray = field(default_factory=lambda: np.zeros(3))
    yaw: float = 0.0
    yaw_rate: float = 0.0
    yaw_acc: float = 0.0


#: Names of the diagnosis classes, indexed by ``Diagnosis.fault_class``, declared once: the
#: metrics, the report, the Rerun log and the observers' event texts all read this tuple.
#: The seed 001 bank uses 0–2; the joint diagnoser (controllers/observers/joint.py) all five.
CLASS_NAMES = ("healthy", "gain fault", "failure", "bias", "not isolated")
#: ``fault_class`` codes (indices into :data:`CLASS_NAMES`).
HEALTHY, GAIN_FAULT, FAILURE, BIAS, NOT_ISOLATED = range(len(CLASS_NAMES))


@dataclass(slots=True)
class Diagnosis:
    """Output of a fault-observer bank, per actuator.

    ``est_gain`` (nu,) is the estimated effectiveness 1 − β̂ (1 healthy, 0 failed);
    ``fault_class`` (nu,) indexes :data:`CLASS_NAMES` (0 healthy, 1 gain fault, 2 failure,
    3 bias, 4 fault detected but not isolated: the residual is significant and no hypothesis
    explains it, the actuator named is the likeliest); ``isolated`` is the index of the
    actuator the bank blames (−1: none); ``est_bias`` (nu,) the estimated additive thrust bias
    f̂ (N), or None for an observer that does not estimate one (the seed 001 bank);
    ``est_accel`` (3,) the external acceleration (force / mass, world axes, m/s²) the observer
    attributes to the environment rather than to an actuator, or None (the seed 001 bank).
    """

    est_gain: np.ndarray
    fault_class: np.ndarray
    isolated: int = -1
    est_bias: np.ndarray | None = None
    est_accel: np.ndarray | None = None


@dataclass(frozen=True)
class FaultBounds:
    """Known bounds of seed 000 Assumption 2, per channel ``[z, roll, pitch, yaw]``.

    ``F`` bounds the actuator bias |f_j| (N or N·m), ``D`` the disturbance |d_j| (m/s², rad/s²).
    """

    F: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    D: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
