"""Template: copy this file to add your own controller (then add one line to registry.py).

    cp controllers/template.py controllers/my_law.py
    # registry.py: CONTROLLERS["my_law"] = "controllers.my_law:MyController"
    # scenario:    [controller] name = "my_law"   [controller.gains] kp = 3.0

What you get and what you may use:

* ``ctx.params`` — frozen :class:`~uav_mj.params.NominalParams` (mass, inertia, allocation
  ``B4``, actuator limits, drag): the nominal vehicle, never the live model.
* ``ctx.dt`` — your period (``controller.rate_hz``), ``ctx.knowledge`` and, only in
  ``oracle`` mode, ``ctx.oracle(t)`` (fault truth, for idealised studies).
* ``compute(t, meas, ref, diag)`` — ``meas`` are the noisy sensors (``pos_w``, ``vel_w``,
  ``quat_wxyz``, ``euler_rpy``, ``omega_b``, ``acc_b``), ``ref`` the reference with analytic
  derivatives, ``diag`` the observer bank's diagnosis (or ``None``). ``meas`` is reused every
  step: copy what you keep.

Return ``[Fz, τx, τy, τz]`` (N, N·m, body axes) with ``output = "wrench"`` and the simulation
allocates it to the actuators, or the actuator commands yourself with ``output = "actuators"``.
Per-step code in Python floats (``.tolist()``, ``math``) is several times faster than NumPy on
3-vectors.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from controllers.base import ControllerContext
from uav_mj.config import rng
from uav_mj.types import Diagnosis, Measurement, ReferenceSample


@dataclass(frozen=True)
class TemplateGains:
    """Every gain with its unit; ``rng`` gives the valid range the scenario is checked against."""

    kp_z: float = field(default=6.0, metadata=rng(ge=0, doc="1/s²"))
    kd_z: float = field(default=4.0, metadata=rng(ge=0, doc="1/s"))
    kp_att: float = field(default=60.0, metadata=rng(ge=0, doc="1/s²"))
    kd_att: float = field(default=12.0, metadata=rng(ge=0, doc="1/s"))


class TemplateController:
    """Altitude PD + attitude PD that holds level: the smallest controller that flies."""

    name = "template"
    output = "wrench"
    #: compiled twin for the fast path (optional: without it the flight runs in Python)
    kernel = "controllers.compiled.template"
    Gains = TemplateGains
    telemetry_names = ("e_z",)

    def __init__(self, ctx: ControllerContext, gains: TemplateGains):
        self.g = gains
        self.m = ctx.params.mass
        self.grav = ctx.params.gravity
        self.I = np.diag(ctx.params.inertia).tolist()
        self.telemetry = np.zeros(1)
        self.desired_rpy = np.zeros(3)
        self._w = np.zeros(4)

    def reset(self) -> None:
        self.telemetry[:] = 0.0

    def compute(
        self, t: float, meas: Measurement, ref: ReferenceSample, diag: Diagnosis | None
    ) -> np.ndarray:
        g = self.g
        e_z = ref.pos_w[2] - meas.pos_w[2]
        roll, pitch, yaw = meas.euler_rpy.tolist()
        p, q, r = meas.omega_b.tolist()
        fz = self.m * (self.grav + g.kp_z * e_z - g.kd_z * meas.vel_w[2])
        fz /= max(math.cos(roll) * math.cos(pitch), 0.5)
        e_yaw = math.atan2(math.sin(ref.yaw - yaw), math.cos(ref.yaw - yaw))
        w = self._w
        w[0] = fz
        w[1] = self.I[0] * (-g.kp_att * roll - g.kd_att * p)
        w[2] = self.I[1] * (-g.kp_att * pitch - g.kd_att * q)
        w[3] = self.I[2] * (0.25 * g.kp_att * e_yaw - 0.5 * g.kd_att * r)
        self.desired_rpy[2] = ref.yaw
        self.telemetry[0] = e_z
        return w
