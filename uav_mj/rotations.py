"""The one place where attitude representations are converted.

MuJoCo quaternions are scalar first (w, x, y, z); scipy's are scalar last. Euler angles are
ZYX (yaw ψ, pitch θ, roll φ) as in seed 002 eq. 1, returned in the order (φ, θ, ψ).
Written with ``math`` on floats because they run every control step; :func:`rpy_of` is the one
Euler formula, compiled, that the sensors (both control callbacks) and the helpers below call.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, inline="always")
def rpy_of(w: float, x: float, y: float, z: float) -> tuple[float, float, float]:
    """ZYX Euler angles (roll, pitch, yaw), rad, of the unit quaternion (w, x, y, z)."""
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    s = 2.0 * (w * y - z * x)
    pitch = math.asin(1.0 if s > 1.0 else (-1.0 if s < -1.0 else s))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


def quat_to_rpy(q: np.ndarray) -> tuple[float, float, float]:
    """ZYX Euler angles (roll, pitch, yaw), rad, of a unit quaternion (w, x, y, z)."""
    w, x, y, z = q.tolist() if isinstance(q, np.ndarray) else q
    return rpy_of(float(w), float(x), float(y), float(z))


@njit(cache=True)
def _rpy_rows(q: np.ndarray, out: np.ndarray) -> None:
    for i in range(q.shape[0]):
        out[i, 0], out[i, 1], out[i, 2] = rpy_of(q[i, 0], q[i, 1], q[i, 2], q[i, 3])


def quat_to_rpy_array(q: np.ndarray) -> np.ndarray:
    """:func:`quat_to_rpy` of (N, 4) quaternions → (N, 3) angles."""
    q = np.ascontiguousarray(q, dtype=float).reshape(-1, 4)
    out = np.empty((q.shape[0], 3))
    _rpy_rows(q, out)
    return out


def rpy_to_quat(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of ZYX Euler angles."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return np.array(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]
    )


def rpy_to_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Body-to-world rotation of seed 002 eq. 1."""
    cf, sf = math.cos(roll), math.sin(roll)
    ct, st = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array(
        [
            [ct * cy, sf * st * cy - cf * sy, cf * st * cy + sf * sy],
            [ct * sy, sf * st * sy + cf * cy, cf * st * sy - sf * cy],
            [-st, sf * ct, cf * ct],
        ]
    )


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Body-to-world rotation matrix of a unit quaternion (w, x, y, z)."""
    w, x, y, z = (float(v) for v in q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def wrap_angle(a: float) -> float:
    """Angle wrapped to (−π, π]."""
    return math.atan2(math.sin(a), math.cos(a))


def quat_wxyz_to_xyzw(q: np.ndarray) -> np.ndarray:
    """MuJoCo (scalar first) to scipy / Rerun (scalar last)."""
    q = np.asarray(q)
    return np.concatenate([q[..., 1:], q[..., :1]], axis=-1)
