"""Compiled kernel of :mod:`controllers.template`: the example to copy for your own kernel.

A Python controller flies the compiled path (``uav_mj/fastpath.py``) when its class names a
kernel module (``kernel = "controllers.compiled.template"``) that provides

* ``pack(ctrl) -> (P, S0)``: everything ``compute`` reads, as two float64 arrays: ``P`` the
  constants, ``S0`` the state after ``reset()`` (this controller keeps none),
* ``step(P, S, meas, ref, aux, out)``: ``compute``, in numba's nopython mode, writing the wrench
  (or actuator commands), the desired attitude and the telemetry into ``out``.

Array layouts: :mod:`controllers.compiled.layout`. Write the arithmetic in the same order as
the Python ``compute`` and the two agree bit for bit (``tests/test_fastpath.py``).

P layout: 0 kp_z, 1 kd_z, 2 kp_att, 3 kd_att, 4 m, 5 g, 6–8 Ixx, Iyy, Izz.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit

from controllers.compiled.layout import (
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


def pack(ctrl: Any) -> tuple[np.ndarray, np.ndarray]:
    g = ctrl.g
    P = np.array([g.kp_z, g.kd_z, g.kp_att, g.kd_att, ctrl.m, ctrl.grav, *ctrl.I], dtype=float)
    return P, np.zeros(1)


@njit(cache=True)
def step(P, S, meas, ref, aux, out):
    kp_z, kd_z, kp_att, kd_att = P[0], P[1], P[2], P[3]
    e_z = ref[R_POS + 2] - meas[M_POS + 2]
    roll, pitch, yaw = meas[M_EULER], meas[M_EULER + 1], meas[M_EULER + 2]
    p, q, r = meas[M_OMEGA], meas[M_OMEGA + 1], meas[M_OMEGA + 2]
    fz = P[4] * (P[5] + kp_z * e_z - kd_z * meas[M_VEL + 2])
    fz /= max(math.cos(roll) * math.cos(pitch), 0.5)
    e_yaw = math.atan2(math.sin(ref[R_YAW] - yaw), math.cos(ref[R_YAW] - yaw))
    out[O_CMD] = fz
    out[O_CMD + 1] = P[6] * (-kp_att * roll - kd_att * p)
    out[O_CMD + 2] = P[7] * (-kp_att * pitch - kd_att * q)
    out[O_CMD + 3] = P[8] * (0.25 * kp_att * e_yaw - 0.5 * kd_att * r)
    out[O_RPY + 2] = ref[R_YAW]
    out[O_TEL] = e_z
