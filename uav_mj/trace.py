"""The flight trace: arrays sampled at the control rate (the ``trace.npz`` contract).

Every array is a fresh NumPy buffer owned by the trace (never a view of ``MjData``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from uav_mj.control.layout import MEAS_FIELDS, MEAS_N
from uav_mj.rotations import quat_to_rpy_array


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
        "fault_class": ((nu,), "observer bank: 0 healthy, 1 gain fault, 2 failure (−1: no bank)"),
        "obs_telemetry": ((n_obs_tel,), "observer telemetry (names in obs_telemetry_names)"),
    }


class Trace:
    """Preallocated recording buffers; ``n`` samples filled so far."""

    def __init__(self, n_max: int, nu: int, n_tel: int = 0, n_obs_tel: int = 0):
        self.n = 0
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
