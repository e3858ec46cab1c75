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
blocks in a fixed order (:meth:`SensorSuite.draw_block`), so the same seed gives the same noise
bit for bit.

Written once: :func:`read_into` is the sensor model, a numba function over the packed parameters
(:meth:`SensorSuite.pack`) and a row of the noise table; :meth:`SensorSuite.read` (the Python
callback) and the compiled callback (:mod:`uav_mj.fastpath`) both call it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import mujoco
import numpy as np
from numba import njit

from uav_mj.config import rng
from uav_mj.control.layout import M_EULER, M_QUAT, MEAS_N, MEAS_SLICES
from uav_mj.errors import ConfigError
from uav_mj.rotations import rpy_of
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

#: Columns of one noise row: the 12 vector values (gyro, accelerometer, position, velocity),
#: then 3 for the attitude's small rotation.
NOISE_COLS = 15

# layout of the packed parameters P (float64) read by :func:`read_into`
(S_BIAS12, S_STD_ATT, S_BIAS_ATT, S_EVERY12, S_IDX12, S_QADR, S_NOISY, S_UNIFORM, S_EVERY_ATT,
 S_ATT_ROT) = 0, 12, 15, 18, 30, 42, 43, 44, 45, 46
SENP_N = 47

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


@njit(cache=True)
def read_into(P, sd, noise, scaled, row, step, buf):
    """Sample the sensors due at physics step ``step`` into ``buf`` (layout ``MEAS_SLICES``).

    The noise model, per sensor: the vector sensors read ``y = x + b + σ ∘ n`` (additive white
    Gaussian noise, σ per axis, and a constant bias b); the attitude is the true quaternion
    right-multiplied by the small rotation ``exp(½ δ)``, ``δ = b + σ ∘ n`` in body axes
    (rad), then converted to ZYX Euler angles. Each sensor is sample-and-hold at its own rate:
    a value is written only at the steps that are a multiple of its divider.

    ``sd`` is ``data.sensordata``; ``noise`` (``NOISE_COLS`` per row) and ``scaled`` (the first
    12 columns times σ, 12 per row) are flat tables of standard normal draws, of which row
    ``row`` is this read's (unread when ``P[S_NOISY]`` is 0).
    """
    noisy = P[S_NOISY] != 0.0
    uniform = P[S_UNIFORM] != 0.0
    for c in range(12):
        v = sd[int(P[S_IDX12 + c])] + P[S_BIAS12 + c]
        if noisy:
            v += scaled[12 * row + c]
        if uniform or step % int(P[S_EVERY12 + c]) == 0:
            buf[c] = v
    if step % int(P[S_EVERY_ATT]) != 0:
        return
    a = int(P[S_QADR])
    w = sd[a]
    x = sd[a + 1]
    y = sd[a + 2]
    z = sd[a + 3]
    if P[S_ATT_ROT] != 0.0:
        if noisy:
            o = NOISE_COLS * row + 12
            dx = P[S_BIAS_ATT] + P[S_STD_ATT] * noise[o]
            dy = P[S_BIAS_ATT + 1] + P[S_STD_ATT + 1] * noise[o + 1]
            dz = P[S_BIAS_ATT + 2] + P[S_STD_ATT + 2] * noise[o + 2]
        else:
            dx = P[S_BIAS_ATT] + 0.0
            dy = P[S_BIAS_ATT + 1] + 0.0
            dz = P[S_BIAS_ATT + 2] + 0.0
        ang = math.sqrt(dx * dx + dy * dy + dz * dz)
        if ang > 0.0:
            # right-multiply by exp(½ δ) = (cos ½|δ|, sin ½|δ| δ/|δ|): a rotation in body axes
            c_ = math.cos(ang / 2)
            si = math.sin(ang / 2) / ang
            ew = c_
            ex = dx * si
            ey = dy * si
            ez = dz * si
            w, x, y, z = (
                w * ew - x * ex - y * ey - z * ez,
                w * ex + x * ew + y * ez - z * ey,
                w * ey - x * ez + y * ew + z * ex,
                w * ez + x * ey - y * ex + z * ew,
            )
    buf[M_QUAT] = w
    buf[M_QUAT + 1] = x
    buf[M_QUAT + 2] = y
    buf[M_QUAT + 3] = z
    buf[M_EULER], buf[M_EULER + 1], buf[M_EULER + 2] = rpy_of(w, x, y, z)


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
        self._std12 = np.array([v for k in self._vec for v in self._std[k]], dtype=float)
        self.params = self.pack()
        self._noise = np.empty(0)
        self._scaled = np.empty(0)
        self._k = 0

    def pack(self) -> np.ndarray:
        """The parameter vector :func:`read_into` reads (layout ``S_*``)."""
        vec = self._vec
        P = np.zeros(SENP_N)
        P[S_BIAS12:S_BIAS12 + 12] = [v for k in vec for v in self._bias[k]]
        P[S_STD_ATT:S_STD_ATT + 3] = self._std["attitude"]
        P[S_BIAS_ATT:S_BIAS_ATT + 3] = self._bias["attitude"]
        every = [self._every[k] for k in vec for _ in range(3)]
        P[S_EVERY12:S_EVERY12 + 12] = every
        P[S_IDX12:S_IDX12 + 12] = [self._adr[k] + i for k in vec for i in range(3)]
        P[S_QADR] = self._adr["attitude"]
        P[S_NOISY] = self.noisy
        P[S_UNIFORM] = all(e == 1 for e in every)
        P[S_EVERY_ATT] = self._every["attitude"]
        # the attitude's small rotation is applied when it can differ from the identity
        P[S_ATT_ROT] = self.noisy or any(self._bias["attitude"])
        return P

    def draw_block(self) -> tuple[np.ndarray, np.ndarray]:
        """The next ``BLOCK`` rows of noise from the generator: standard normal draws
        (``BLOCK × NOISE_COLS``) and their first 12 columns times σ (``BLOCK × 12``). Both
        callbacks draw in these blocks, in this order, so they read the same numbers."""
        n = self._rng.standard_normal((self.BLOCK, NOISE_COLS))
        # scaled once per block: the same products the per-read form would compute
        return n, self._std12 * n[:, :12]

    @property
    def buffer(self) -> np.ndarray:
        """The held values, layout ``MEAS_LAYOUT`` (what the recorder copies in one go)."""
        return self._buf

    def reset(self) -> None:
        self._rng.bit_generator.state = self._seed_state
        self._noise = np.empty(0)
        self._scaled = np.empty(0)
        self._k = 0
        self._buf[:] = 0.0
        self._buf[M_QUAT] = 1.0

    def read(self, t: float, step: int) -> Measurement:
        """Sample the sensors due at physics step ``step`` (:func:`read_into`) and return the
        measurement."""
        row = 0
        if self.noisy:
            if self._k >= len(self._noise) // NOISE_COLS:
                n, sc = self.draw_block()
                self._noise, self._scaled = n.ravel(), sc.ravel()
                self._k = 0
            row = self._k
            self._k += 1
        read_into(self.params, self.data.sensordata, self._noise, self._scaled, row, step,
                  self._buf)
        self.meas.t = t
        return self.meas
