"""Sensor models: statistics, bias, sample rate, seeding."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from uav_mj.errors import ConfigError
from uav_mj.paths import airframe_xml
from uav_mj.sensors import SensorSpec, SensorsSpec, SensorSuite


def _suite(spec, seed=0, name="pixhawk_quad"):
    model = mujoco.MjModel.from_xml_path(str(airframe_xml(name)))
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("hover").id)
    mujoco.mj_forward(model, data)
    return SensorSuite(model, data, spec, np.random.Generator(np.random.PCG64(seed))), data


def _collect(suite, n, field):
    return np.array([getattr(suite.read(k * 1e-3, k), field).copy() for k in range(n)])


def test_accelerometer_at_rest_reads_plus_g_and_noise_has_the_stated_std():
    spec = SensorsSpec(accelerometer=SensorSpec(noise_std=0.05, bias=(0.1, 0.0, -0.2)))
    suite, _ = _suite(spec)
    a = _collect(suite, 20000, "acc_b")
    # hover keyframe: specific force +g on body z; bias shifts the mean exactly
    np.testing.assert_allclose(a.mean(axis=0), [0.1, 0.0, 9.81 - 0.2], atol=4 * 0.05 / np.sqrt(2e4))
    # sample std of 20 000 normal draws: relative standard error 0.5 %, allow 3 %
    np.testing.assert_allclose(a.std(axis=0), 0.05, rtol=0.03)


def test_noise_free_sensors_equal_mujoco_exactly():
    suite, data = _suite(SensorsSpec())
    m = suite.read(0.0, 0)
    adr = suite._adr
    np.testing.assert_array_equal(m.omega_b, data.sensordata[adr["gyro"] : adr["gyro"] + 3])
    np.testing.assert_array_equal(m.pos_w, data.sensordata[adr["position"] : adr["position"] + 3])


def test_sample_and_hold_at_the_sensor_rate():
    spec = SensorsSpec(position=SensorSpec(noise_std=0.01, rate_hz=100.0))
    suite, _ = _suite(spec)
    p = _collect(suite, 50, "pos_w")
    # a new sample every 10 physics steps, held in between
    changes = np.flatnonzero(np.any(np.diff(p, axis=0) != 0, axis=1)) + 1
    assert changes.tolist() == [10, 20, 30, 40]


def test_rate_that_does_not_divide_the_physics_rate_is_an_error():
    with pytest.raises(ConfigError, match=r"sensors.gyro.rate_hz.*divided by an integer"):
        _suite(SensorsSpec(gyro=SensorSpec(rate_hz=300.0)))


def test_same_seed_same_noise_different_seed_different_noise():
    spec = SensorsSpec(gyro=SensorSpec(noise_std=0.01))
    a = _collect(_suite(spec, seed=1)[0], 100, "omega_b")
    b = _collect(_suite(spec, seed=1)[0], 100, "omega_b")
    c = _collect(_suite(spec, seed=2)[0], 100, "omega_b")
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_attitude_noise_is_a_small_rotation_with_unit_norm():
    spec = SensorsSpec(attitude=SensorSpec(noise_std=0.01))
    suite, _ = _suite(spec)
    q = _collect(suite, 2000, "quat_wxyz")
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-12)
    # the rotation angle per axis ≈ 2 × vector part: std ≈ 0.01 rad
    np.testing.assert_allclose((2 * q[:, 1:]).std(axis=0), 0.01, rtol=0.1)


def test_attitude_bias_is_the_body_rotation_it_names():
    # level hover keyframe, bias 0.02 rad about body x: the quaternion is exp(½ δ) = (cos 0.01,
    # sin 0.01, 0, 0) and the Euler reading is roll 0.02 exactly (to round-off)
    suite, data = _suite(SensorsSpec(attitude=SensorSpec(bias=(0.02, 0.0, 0.0))))
    q0 = data.sensordata[suite._adr["attitude"]:suite._adr["attitude"] + 4].copy()
    m = suite.read(0.0, 0)
    w, x, y, z = q0
    c, s = np.cos(0.01), np.sin(0.01)
    np.testing.assert_allclose(m.quat_wxyz, [w * c - x * s, w * s + x * c, y * c + z * s,
                                             z * c - y * s], atol=1e-15)
    assert abs(q0[1]) < 1e-12 and abs(q0[2]) < 1e-12  # the keyframe is level
    assert m.euler_rpy[0] == pytest.approx(0.02, abs=1e-12)
