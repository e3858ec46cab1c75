"""The array layouts of the controller contract: what a compiled law reads and writes.

A compiled law (:class:`uav_mj.control.KernelController`) is one ``@njit`` function
``step(P, S, meas, ref, aux, out)`` over float64 1-D arrays. The Python callback calls it
through the class's ``compute``; the compiled callback (:mod:`uav_mj.fastpath`) calls the same
machine code from MuJoCo's ``mjcb_control``. These offsets are the only contract between a law
and the two callbacks: ``meas`` is the sensor buffer (:data:`uav_mj.sensors.MEAS_LAYOUT`),
``ref`` a :class:`~uav_mj.types.ReferenceSample`, ``aux`` the time and the fault knowledge the
scenario grants, ``out`` the command, desired attitude and telemetry.
"""

from __future__ import annotations

#: Largest actuator count a kernel must handle (the hex has 6).
NU_MAX = 8

# --- meas: the sensor buffer
#: The measurement, declared once: (``Measurement`` field, size, what it is). The offsets
#: below, the sensor buffer and its ``Measurement`` views (:mod:`uav_mj.sensors`), the trace's
#: ``meas_*`` arrays (:mod:`uav_mj.trace`) and every law's reads follow this order.
MEAS_FIELDS: tuple[tuple[str, int, str], ...] = (
    ("omega_b", 3, "gyro: body angular rate, rad/s"),
    ("acc_b", 3, "accelerometer: specific force, body, m/s²"),
    ("pos_w", 3, "position (motion capture), world, m"),
    ("vel_w", 3, "velocity (motion capture), world, m/s"),
    ("quat_wxyz", 4, "attitude estimate, body→world, scalar first"),
    ("euler_rpy", 3, "attitude estimate as ZYX Euler angles (roll, pitch, yaw), rad"),
)
_o = [0]
for _name, _n, _ in MEAS_FIELDS:
    _o.append(_o[-1] + _n)
#: field → slice of the sensor buffer
MEAS_SLICES: dict[str, slice] = {
    f[0]: slice(a, b) for f, a, b in zip(MEAS_FIELDS, _o, _o[1:], strict=False)
}
# the offsets the laws read (numba freezes module-level ints at compile time)
M_OMEGA = MEAS_SLICES["omega_b"].start
M_ACC = MEAS_SLICES["acc_b"].start
M_POS = MEAS_SLICES["pos_w"].start
M_VEL = MEAS_SLICES["vel_w"].start
M_QUAT = MEAS_SLICES["quat_wxyz"].start
M_EULER = MEAS_SLICES["euler_rpy"].start
MEAS_N = _o[-1]
del _o, _name, _n

# --- ref (12): a ReferenceSample
R_POS = 0  # (3)
R_VEL = 3  # (3)
R_ACC = 6  # (3)
R_YAW = 9
R_YAW_RATE = 10
R_YAW_ACC = 11
REF_N = 12

# --- aux: time, and what the scenario's knowledge grants
A_T = 0  # compute time t, s
A_DIAG = 1  # 1.0 when a Diagnosis exists (an observer bank runs and has stepped), else 0.0
A_OR_GAIN = 2  # oracle: true effectiveness 1 − ρ per actuator (NU_MAX); knowledge="oracle" only
A_OR_BIAS = A_OR_GAIN + NU_MAX  # oracle: true actuator bias f (NU_MAX)
A_OR_DIST = A_OR_BIAS + NU_MAX  # oracle: channel disturbance [d_z, d_φ, d_θ, d_ψ] (4)
A_EST_GAIN = A_OR_DIST + 4  # Diagnosis.est_gain (NU_MAX)
A_CLASS = A_EST_GAIN + NU_MAX  # Diagnosis.fault_class as floats 0/1/2 (NU_MAX)
A_ISOLATED = A_CLASS + NU_MAX  # Diagnosis.isolated (−1: none)
A_EST_ACCEL = A_ISOLATED + 1  # Diagnosis.est_accel: external acceleration, world, m/s² (3)
AUX_N = A_EST_ACCEL + 3

# --- diag: what an observer kernel writes, offsets in units of nu:
#     [est_gain (nu), fault_class (nu), isolated (1), est_bias (nu), est_accel (3)]
#     (an observer without bias or acceleration estimates leaves those blocks at zero)


def diag_n(nu: int) -> int:
    """Length of an observer kernel's diagnosis output for ``nu`` actuators."""
    return 3 * nu + 4

# --- out: what compute returns, plus what the recorder logs
O_CMD = 0  # output "wrench": [Fz, τx, τy, τz]; output "actuators": nu commands (NU_MAX)
O_RPY = O_CMD + NU_MAX  # desired_rpy (3)
O_TEL = O_RPY + 3  # telemetry, in telemetry_names order (TEL_MAX)
TEL_MAX = 32
OUT_N = O_TEL + TEL_MAX
