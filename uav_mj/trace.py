"""The flight trace: arrays sampled at the control rate (the ``trace.npz`` contract).

Every array is a fresh NumPy buffer owned by the trace (never a view of ``MjData``).

Written once: one sample is recorded by :func:`record_into`, a numba function that writes the
trace's arrays through :attr:`Trace.table` (their addresses, fixed for the trace's life);
``Simulation._record`` (the Python callback) and the compiled callback (:mod:`uav_mj.fastpath`)
both call it with the flight's current values.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numba import carray, njit

from uav_mj._native import ptr_f64, ptr_i8
from uav_mj.control.layout import MEAS_FIELDS, MEAS_N, R_POS, R_VEL, R_YAW
from uav_mj.rotations import quat_to_rpy_array

#: The arrays :func:`record_into` writes, in the order of :attr:`Trace.table` (float64, except
#: ``fault_class``: int8, last); the table ends with the number of rows.
TABLE_FIELDS = ("t", "pos_w", "quat_wxyz", "_qvel", "_meas", "ref_pos_w", "ref_vel_w",
                "ref_yaw", "desired_rpy", "wrench_cmd", "thrust_cmd", "fault_gain", "fault_bias",
                "wind_w", "ctrl_telemetry", "est_gain", "obs_telemetry", "actuator_force",
                "fault_class")
(T_T, T_POS, T_QUAT, T_QVEL, T_MEAS, T_REFPOS, T_REFVEL, T_REFYAW, T_RPY, T_WRENCH, T_THRUST,
 T_FGAIN, T_FBIAS, T_WIND, T_CTEL, T_EST, T_OTEL, T_AFORCE, T_CLASS) = range(len(TABLE_FIELDS))


@njit(cache=True, inline="always")
def column(T, i):
    """The float64 trace array ``TABLE_FIELDS[i]``, flat, from the address table ``T``."""
    return carray(ptr_f64(T[2 * i]), (T[2 * i + 1],))


@njit(cache=True, inline="always")
def _copy(dst, j, src, n_max):
    """Row ``j`` of ``dst`` (``n_max`` rows, flat) from ``src``; False (nothing written) when
    ``src`` is not one row long."""
    n = src.size
    if n * n_max != dst.size:
        return False
    for c in range(n):
        dst[n * j + c] = src[c]
    return True


@njit(cache=True)
def record_into(T, j, t, qpos, qvel, meas, ref, rpy, wrench, ctrl, gain, bias, wind, tel,
                est, fclass, otel, rec_faults, rec_wind, has_diag):
    """Write sample ``j`` of the trace whose address table is ``T``; returns −1, or the index
    in :data:`TABLE_FIELDS` of a value whose length does not fit its array (not written).

    The truth (``t``, ``qpos[0:7]``, the free joint's ``qvel[0:6]``), the held measurement
    ``meas`` (:data:`~uav_mj.control.layout.MEAS_SLICES`), the reference ``ref``
    (``R_*`` layout), the desired attitude ``rpy``, the commanded wrench and ``ctrl`` (nu).
    Series that can be constant are written only when they can change: the fault truth
    ``gain``/``bias`` with ``rec_faults``, the wind with ``rec_wind``; ``tel`` and ``otel``
    (controller, observer telemetry) when not empty; the diagnosis ``est``/``fclass`` (nu)
    once one exists (``has_diag``).
    """
    n_max = T[2 * len(TABLE_FIELDS)]
    column(T, T_T)[j] = t
    tp = column(T, T_POS)
    for c in range(3):
        tp[3 * j + c] = qpos[c]
    tq = column(T, T_QUAT)
    for c in range(4):
        tq[4 * j + c] = qpos[3 + c]
    tv = column(T, T_QVEL)
    for c in range(6):
        tv[6 * j + c] = qvel[c]
    bad = -1
    if not _copy(column(T, T_MEAS), j, meas, n_max):
        bad = T_MEAS
    trp = column(T, T_REFPOS)
    trv = column(T, T_REFVEL)
    for c in range(3):
        trp[3 * j + c] = ref[R_POS + c]
        trv[3 * j + c] = ref[R_VEL + c]
    column(T, T_REFYAW)[j] = ref[R_YAW]
    if not _copy(column(T, T_RPY), j, rpy, n_max):
        bad = T_RPY
    if not _copy(column(T, T_WRENCH), j, wrench, n_max):
        bad = T_WRENCH
    if not _copy(column(T, T_THRUST), j, ctrl, n_max):
        bad = T_THRUST
    if rec_faults:
        if not _copy(column(T, T_FGAIN), j, gain, n_max):
            bad = T_FGAIN
        if not _copy(column(T, T_FBIAS), j, bias, n_max):
            bad = T_FBIAS
    if rec_wind and not _copy(column(T, T_WIND), j, wind, n_max):
        bad = T_WIND
    if tel.size and not _copy(column(T, T_CTEL), j, tel, n_max):
        bad = T_CTEL
    if has_diag:
        if not _copy(column(T, T_EST), j, est, n_max):
            bad = T_EST
        tc = carray(ptr_i8(T[2 * T_CLASS]), (T[2 * T_CLASS + 1],))
        n = fclass.size
        if n * n_max != tc.size:
            bad = T_CLASS
        else:
            for c in range(n):
                tc[n * j + c] = np.int8(fclass[c])
        if otel.size and not _copy(column(T, T_OTEL), j, otel, n_max):
            bad = T_OTEL
    return bad


#: name → (shape per sample as a function of nu, description). The README documents these.
def schema(nu: int, n_tel: int, n_obs_tel: int) -> dict[str, tuple[tuple[int, ...], str]]:
    return {
        "t": ((), "time, s"),
        "pos_w": ((3,), "true position of the CoM, world, m"),
        "vel_w": ((3,), "true velocity, world, m/s"),
        "quat_wxyz": ((4,), "true attitude, body→world, scalar first"),
        "euler_rpy": ((3,), "true ZYX Euler angles (roll, pitch, yaw), rad"),
        "omega_b": ((3,), "true body angular rate, rad/s"),
        "ref_pos_w": ((3,), "reference position, world, m"),
        "ref_vel_w": ((3,), "reference velocity, world, m/s"),
        "ref_yaw": ((), "reference yaw, rad"),
        "desired_rpy": ((3,), "attitude the controller asked for, rad"),
        "wrench_cmd": ((4,), "[Fz, τx, τy, τz] commanded (N, N·m, body)"),
        "thrust_cmd": ((nu,), "ctrl sent to each actuator (N or N·m)"),
        "actuator_force": ((nu,), "force MuJoCo applied (after lag and fault)"),
        "fault_gain": ((nu,), "truth: effectiveness 1 − ρ"),
        "fault_bias": ((nu,), "truth: actuator bias f (N or N·m)"),
        "wind_w": ((3,), "truth: wind velocity, world, m/s"),
        **{f"meas_{name}": ((n, ), f"measured {what}") for name, n, what in MEAS_FIELDS},
        "ctrl_telemetry": ((n_tel,), "controller telemetry (names in ctrl_telemetry_names)"),
        "est_gain": ((nu,), "observer bank: estimated effectiveness 1 − β̂ (NaN: no bank)"),
        "fault_class": ((nu,), "observer bank: index into uav_mj.types.CLASS_NAMES (−1: no bank)"),
        "obs_telemetry": ((n_obs_tel,), "observer telemetry (names in obs_telemetry_names)"),
    }


class Trace:
    """Preallocated recording buffers; ``n`` samples filled so far."""

    def __init__(self, n_max: int, nu: int, n_tel: int = 0, n_obs_tel: int = 0):
        self.n = 0
        #: samples the arrays hold
        self.n_max = n_max
        self.arrays: dict[str, np.ndarray] = {}
        for name, (shape, _) in schema(nu, n_tel, n_obs_tel).items():
            dtype = np.int8 if name == "fault_class" else float
            self.arrays[name] = np.zeros((n_max, *shape), dtype=dtype)
        # packed per-step blocks (one copy each), unpacked by finalize
        self.arrays["_qvel"] = np.zeros((n_max, 6))
        self.arrays["_meas"] = np.zeros((n_max, MEAS_N))
        self.arrays["est_gain"][:] = np.nan
        self.arrays["fault_class"][:] = -1
        self.names: dict[str, list[str]] = {}
        #: (address, length) of each array of :data:`TABLE_FIELDS`, what :func:`record_into`
        #: writes through; the arrays are the trace's own and never replaced, so it stays valid
        self.table = np.zeros(2 * len(TABLE_FIELDS) + 1, dtype=np.int64)
        self.table[-1] = n_max  # the row count, after the pairs
        for i, name in enumerate(TABLE_FIELDS):
            a = self.arrays[name]
            assert a.flags.c_contiguous and a.dtype == (np.int8 if i == T_CLASS else np.float64)
            self.table[2 * i], self.table[2 * i + 1] = a.ctypes.data, a.size

    def constant(self, name: str, value: float | np.ndarray) -> None:
        """Prefill a series the recorder only writes when it can change."""
        self.arrays[name][:] = value

    def __getitem__(self, name: str) -> np.ndarray:
        return self.arrays[name][: self.n]

    def finalize(self) -> dict[str, np.ndarray]:
        """Arrays truncated to the samples actually recorded (copies)."""
        from uav_mj.sensors import MEAS_LAYOUT

        out = {k: v[: self.n].copy() for k, v in self.arrays.items() if not k.startswith("_")}
        qvel = self.arrays["_qvel"][: self.n]
        out["vel_w"], out["omega_b"] = qvel[:, :3].copy(), qvel[:, 3:].copy()
        meas = self.arrays["_meas"][: self.n]
        for name, sl in MEAS_LAYOUT.items():
            if name in out:
                out[name] = meas[:, sl].copy()
        # derived from the logged quaternion once, not in the physics loop
        out["euler_rpy"] = quat_to_rpy_array(out["quat_wxyz"]) if self.n else out["euler_rpy"]
        for k, names in self.names.items():
            out[k] = np.array(names, dtype=str)
        return out


def save_trace(path: str | Path, arrays: dict[str, np.ndarray]) -> None:
    """Write ``trace.npz`` (``numpy.load`` reads it like any ``.npz``).

    Each array is deflated (level 1) only when a sample of it compresses to less than half:
    the constant and piecewise-constant series shrink to almost nothing, while noisy floats,
    which deflate barely compresses (17 → 11 MB for a 20 s flight, in 0.47 s with
    ``savez_compressed``), are stored as they are: 0.08 s and 13 MB for the same flight.
    """
    import zipfile
    import zlib

    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED, compresslevel=1) as zf:
        for name, value in arrays.items():
            a = np.asanyarray(value)
            head = a.tobytes()[: 1 << 16]
            small = len(zlib.compress(head, 1)) < 0.5 * max(len(head), 1)
            if small:
                target = zf.open(name + ".npy", "w", force_zip64=True)
            else:
                info = zipfile.ZipInfo(name + ".npy", date_time=(1980, 1, 1, 0, 0, 0))
                info.compress_type = zipfile.ZIP_STORED
                target = zf.open(info, "w", force_zip64=True)
            with target as f:
                np.lib.format.write_array(f, a, allow_pickle=False)


def load_trace(path: str | Path) -> dict[str, np.ndarray]:
    with np.load(path) as z:
        return {k: z[k] for k in z.files}
