"""Template: copy this file to write your own controller; it flies compiled as it is.

    cp controllers/template.py my_law.py      # anywhere on sys.path, or in your own package
    # scenario: [controller] name = "my_law:TemplateController"   [controller.gains] kp_z = 3.0
    # or register a name: [project.entry-points."uav_mj.controllers"] my_law = "my_law:..."

The law is written once, in ``step``: ``compute`` (the Python callback) and MuJoCo's compiled
callback both run it. ``step`` reads the arrays of :mod:`uav_mj.control.layout`: ``meas``
(noisy sensors), ``ref`` (reference and its derivatives), ``aux`` (time; the diagnosis and, in
``oracle`` mode only, the fault truth), ``P`` (what ``pack`` made: gains, nominal parameters)
and ``S`` (your state, kept between steps). It writes ``out``: the command
(``output = "wrench"``: [Fz, τx, τy, τz], N and N·m in body axes; ``"actuators"``: one per
actuator), the desired attitude and the telemetry. ``NUMBA_DISABLE_JIT=1`` runs it as Python,
for a debugger. A plain class with its own ``compute`` and no ``kernel`` flies too (in Python).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from uav_mj.config import rng
from uav_mj.control import KernelController
from uav_mj.control.layout import (
    M_EULER,
    M_OMEGA,
    M_POS,
    M_VEL,
    O_CMD,
    O_RPY,
    O_TEL,
    R_POS,
    R_YAW,
)


@dataclass(frozen=True)
class TemplateGains:
    """Every gain with its unit; ``rng`` gives the valid range the scenario is checked against."""

    kp_z: float = field(default=6.0, metadata=rng(ge=0, doc="1/s²"))
    kd_z: float = field(default=4.0, metadata=rng(ge=0, doc="1/s"))
    kp_att: float = field(default=60.0, metadata=rng(ge=0, doc="1/s²"))
    kd_att: float = field(default=12.0, metadata=rng(ge=0, doc="1/s"))


class TemplateController(KernelController):
    """Altitude PD + attitude PD that holds level: the smallest controller that flies."""

    name = "template"
    output = "wrench"
    kernel = __name__  # this module's pack/step are the law
    Gains = TemplateGains
    telemetry_names = ("e_z",)


def pack(ctrl: TemplateController) -> tuple[np.ndarray, np.ndarray]:
    """P: 0 kp_z, 1 kd_z, 2 kp_att, 3 kd_att, 4 m, 5 g, 6–8 Ixx, Iyy, Izz. S: none."""
    g, p = ctrl.g, ctrl.ctx.params
    P = np.array([g.kp_z, g.kd_z, g.kp_att, g.kd_att, p.mass, p.gravity, *np.diag(p.inertia)])
    return P, np.zeros(1)


@njit(cache=True)
def step(P, S, meas, ref, aux, out):
    kp_z, kd_z, kp_att, kd_att = P[0], P[1], P[2], P[3]
    e_z = ref[R_POS + 2] - meas[M_POS + 2]
    roll, pitch, yaw = meas[M_EULER], meas[M_EULER + 1], meas[M_EULER + 2]
    p, q, r = meas[M_OMEGA], meas[M_OMEGA + 1], meas[M_OMEGA + 2]
    fz = P[4] * (P[5] + kp_z * e_z - kd_z * meas[M_VEL + 2])
    fz /= max(math.cos(roll) * math.cos(pitch), 0.5)  # keep the vertical thrust when tilted
    e_yaw = math.atan2(math.sin(ref[R_YAW] - yaw), math.cos(ref[R_YAW] - yaw))
    out[O_CMD] = fz
    out[O_CMD + 1] = P[6] * (-kp_att * roll - kd_att * p)
    out[O_CMD + 2] = P[7] * (-kp_att * pitch - kd_att * q)
    out[O_CMD + 3] = P[8] * (0.25 * kp_att * e_yaw - 0.5 * kd_att * r)
    out[O_RPY + 2] = ref[R_YAW]
    out[O_TEL] = e_z
