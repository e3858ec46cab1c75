"""Sensor models: MuJoCo's ideal sensors plus noise, bias and sample rate, from one generator.

Five sensors, read from the model by name (see the models' READMEs):

==============  ================  =====  ===========================================
scenario key    MJCF sensor       dim    noise model
==============  ================  =====  ===========================================
``gyro``        ``body_gyro``     3      additive white noise + constant bias, rad/s
``accelerometer`` ``body_linacc`` 3      additive white noise + constant bias, m/s²
``attitude``    ``body_quat``     4      small random rotation, std in rad per axis
``position``    ``mocap_pos``     3      additive white noise + bias, m
``velocity``    ``mocap_vel``     3      additive white noise + bias, m/s
==============  ================  =====  ===========================================

Each sensor samples at its own rate (sample and hold between samples); the rate must divide the
physics rate. MuJoCo computes acceleration sensors after the control callback, so inside the
callback the accelerometer holds the previous physics step's value: a one-step (1 ms) delay,
which we keep as a realistic transport delay.

Noise comes from one ``numpy.random.Generator`` seeded by the scenario seed, drawn in fixed
blocks in a fixed order, so the same seed gives the same noise bit for bit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import mujoco
import numpy as np

from uav_mj.config import rng
from uav_mj.control.layout import M_QUAT, MEAS_N, MEAS_SLICES
from uav_mj.errors import ConfigError
from uav_mj.rotations import quat_to_rpy
from uav_mj.types import Measurement

#: Slices of :attr:`SensorSuite.buffer` → the trace's ``meas_*`` arrays (the order of
#: :data:`uav_mj.control.layout.MEAS_FIELDS`).
MEAS_LAYOUT = {f"meas_{name}": sl for name, sl in MEAS_SLICES.items()}

#: The realistic sensor set of the shipped scenarios (README "Scenario format"): a Pixhawk
#: MPU-6000-class IMU and indoor motion capture at 100 Hz, as a ``[sensors]`` table.
PIXHAWK_MOCAP_NOISE = {
    "gyro": {"noise_std": 0.003},
    "accelerometer": {"noise_std": 0.03},
    "attitude": {"noise_std": 0.002},
    "position": {"noise_std": 0.001, "rate_hz": 100.0},
    "velocity": {"noise_std": 0.005, "rate_hz": 100.0},
}

SENSOR_NAMES = {
    "gyro": "body_gyro",
    "accelerometer": "body_linacc",
    "attitude": "body_quat",
    "position": "mocap_pos",
    "velocity": "mocap_vel",
}


@dataclass(frozen=True)
class SensorSpec:
    """Noise of one sensor. ``noise_std`` per axis (or one value for all), ``bias`` per axis."""

    noise_std: float | tuple[float, float, float] = field(default=0.0, metadata=rng(ge=0))
    bias: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rate_hz: float | None = field(default=None, metadata=rng(gt=0, doc="None: every step"))

    def std3(self) -> tuple[float, float, float]:
        s = self.noise_std
        return (s, s, s) if isinstance(s, float) else tuple(s)  # type: ignore[return-value]


@dataclass(frozen=True)
class SensorsSpec:
    gyro: SensorSpec = SensorSpec()
    accelerometer: SensorSpec = SensorSpec()
    attitude: SensorSpec = SensorSpec()
    position: SensorSpec = SensorSpec()
    velocity: SensorSpec = SensorSpec()


class SensorSuite:
    """Turns ``data.sensordata`` into a noisy :class:`Measurement` (updated in place)."""

    BLOCK = 2048

    def __init__(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        spec: SensorsSpec,
        rng_noise: np.random.Generator,
    ):
        self.data = data
        self.spec = spec
        self._rng = rng_noise
        self._seed_state = rng_noise.bit_generator.state
        self._adr = {}
        for key, name in SENSOR_NAMES.items():
            i = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, name)
            if i < 0:
                raise ConfigError(f"the model has no sensor {name!r} (needed for {key})")
            self._adr[key] = int(model.sensor_adr[i])
        dt = float(model.opt.timestep)
        self._every = {}
        for key in SENSOR_NAMES:
            s: SensorSpec = getattr(spec, key)
            if s.rate_hz is None:
                self._every[key] = 1
                continue
            n = 1.0 / (s.rate_hz * dt)
            if abs(n - round(n)) > 1e-9 or round(n) < 1:
                raise ConfigError(
                    f"rate {s.rate_hz} Hz is not the physics rate {1 / dt:g} Hz divided by an "
                    "integer",
                    key=f"sensors.{key}.rate_hz",
                )
            self._every[key] = round(n)
        self._std = {k: getattr(spec, k).std3() for k in SENSOR_NAMES}
        self._bias = {k: tuple(getattr(spec, k).bias) for k in SENSOR_NAMES}
        self.noisy = any(any(v) for v in self._std.values())
        # One buffer holds every held (sampled) value; the Measurement's arrays are views of
        # it, so a read writes each number once and the controller reads it in place.
        # Layout: MEAS_FIELDS (gyro, accelerometer, position, velocity, quat, euler); the read
        # below relies on the four vector sensors coming first, in that order. Noise rows have
        # 15 columns: the 12 vector values, then 3 for attitude.
        self._vec = ("gyro", "accelerometer", "position", "velocity")
        self._buf = np.zeros(MEAS_N)
        self._buf[M_QUAT] = 1.0
        b = self._buf
        self.meas = Measurement(**{name: b[sl] for name, sl in MEAS_SLICES.items()})
        self._idx = np.array([self._adr[k] + i for k in self._vec for i in range(3)])
        self._qadr = self._adr["attitude"]
        self._bias12 = np.array([v for k in self._vec for v in self._bias[k]], dtype=float)
        self._std12 = np.array([v for k in self._vec for v in self._std[k]], dtype=float)
        self._tmp = np.zeros(12)
        every = [self._every[k] for k in self._vec for _ in range(3)]
        self._uniform = len(set(every)) == 1 and every[0] == 1
        # due masks over one period of all the sensor rates (sample and hold)
        period = int(np.lcm.reduce([*every, self._every["attitude"]]))
        self._period = period
        self._masks = [np.array([k % e == 0 for e in every]) for k in range(period)]
        self._noise = np.empty((0, 15))
        self._noise_list: list[list[float]] = []
        self._k = 0

    @property
    def buffer(self) -> np.ndarray:
        """The held values, layout ``MEAS_LAYOUT`` (what the recorder copies in one go)."""
        return self._buf

    def reset(self) -> None:
        self._rng.bit_generator.state = self._seed_state
        self._noise = np.empty((0, 15))
        self._noise_list = []
        self._k = 0
        self._buf[:] = 0.0
        self._buf[12] = 1.0

    def read(self, t: float, step: int) -> Measurement:
        """Sample the sensors due at physics step ``step`` and return the measurement."""
        sd = self.data.sensordata
        n = None
        if self.noisy:
            if self._k >= len(self._noise):
                self._noise = self._rng.standard_normal((self.BLOCK, 15))
                self._noise_list = self._noise.tolist()
                # scaled once per block: the same products the per-read form would compute
                self._scaled = self._std12 * self._noise[:, :12]
                self._k = 0
            row = self._k
            n = self._noise_list[row]
            self._k += 1
        tmp = self._tmp
        np.take(sd, self._idx, out=tmp)
        tmp += self._bias12
        if n is not None:
            tmp += self._scaled[row]
        buf = self._buf
        if self._uniform:
            buf[0:12] = tmp
        else:
            np.copyto(buf[0:12], tmp, where=self._masks[step % self._period])
        if step % self._every["attitude"] == 0:
            a = self._qadr
            w, x, y, z = sd[a : a + 4].tolist()
            s = self._std["attitude"]
            b = self._bias["attitude"]
            if n is not None or any(b):
                # right-multiply by the small rotation exp(½ δ), δ = bias + noise (body axes)
                dx = b[0] + (s[0] * n[12] if n is not None else 0.0)
                dy = b[1] + (s[1] * n[13] if n is not None else 0.0)
                dz = b[2] + (s[2] * n[14] if n is not None else 0.0)
                ang = math.sqrt(dx * dx + dy * dy + dz * dz)
                if ang > 0.0:
                    c, si = math.cos(ang / 2), math.sin(ang / 2) / ang
                    ew, ex, ey, ez = c, dx * si, dy * si, dz * si
                    w, x, y, z = (
                        w * ew - x * ex - y * ey - z * ez,
                        w * ex + x * ew + y * ez - z * ey,
                        w * ey - x * ez + y * ew + z * ex,
                        w * ez + x * ey - y * ex + z * ew,
                    )
            buf[M_QUAT:MEAS_N] = (w, x, y, z, *quat_to_rpy((w, x, y, z)))
        self.meas.t = t
        return self.meas
