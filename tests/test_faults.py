"""Fault layer exactness (SPEC §3.3): the applied force is exactly what the schedule says."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from uav_mj.errors import ConfigError
from uav_mj.faults import FaultLayer, FaultSpec, failure
from uav_mj.paths import airframe_xml
from uav_mj.profiles import Ramp, Sine, Step


def _setup(name="pixhawk_quad"):
    model = mujoco.MjModel.from_xml_path(str(airframe_xml(name)))
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("hover").id)
    return model, data


def _force(model, data, layer, t):
    layer.apply(t)
    mujoco.mj_forward(model, data)
    return data.actuator_force.copy()


def test_loss_scales_force_by_exactly_one_minus_rho():
    model, data = _setup()
    nominal = _force(model, data, FaultLayer(model, []), 0.0)
    layer = FaultLayer(model, [FaultSpec("rotor3", "loss", Step(t0=1.0, value=0.3))])
    before = _force(model, data, layer, 0.999)
    after = _force(model, data, layer, 1.0)
    np.testing.assert_array_equal(before, nominal)
    expected = nominal.copy()
    expected[2] = nominal[2] * (1.0 - 0.3)
    assert after[2] == expected[2]  # exact: one multiplication, no tolerance
    np.testing.assert_array_equal(np.delete(after, 2), np.delete(nominal, 2))
    assert layer.gain[2] == pytest.approx(0.7, abs=0) and layer.bias[2] == 0.0


def test_bias_adds_exactly_f_and_failure_gives_zero():
    model, data = _setup()
    nominal = _force(model, data, FaultLayer(model, []), 0.0)
    layer = FaultLayer(
        model,
        [FaultSpec("rotor1", "bias", Step(t0=0.5, value=0.25)), failure("rotor2", 0.5)],
    )
    f = _force(model, data, layer, 0.6)
    assert f[0] == nominal[0] + 0.25
    assert f[1] == 0.0
    np.testing.assert_array_equal(f[2:], nominal[2:])


def test_ramp_and_sine_hit_their_values_at_the_right_times():
    model, data = _setup()
    nominal = _force(model, data, FaultLayer(model, []), 0.0)
    layer = (
        FaultLayer(
            model,
            [
                FaultSpec("rotor6", "loss", Ramp(t0=0.25, duration=0.5, value=0.32)),
                FaultSpec("rotor1", "bias", Sine(t0=1.0, amplitude=3.0, frequency_hz=0.15)),
            ],
        )
        if model.nu == 6
        else None
    )
    if layer is None:
        model, data = _setup("tilted_hex")
        nominal = _force(model, data, FaultLayer(model, []), 0.0)
        layer = FaultLayer(
            model,
            [
                FaultSpec("rotor6", "loss", Ramp(t0=0.25, duration=0.5, value=0.32)),
                FaultSpec("rotor1", "bias", Sine(t0=1.0, amplitude=3.0, frequency_hz=0.15)),
            ],
        )
    for t, rho in ((0.2, 0.0), (0.25, 0.0), (0.5, 0.16), (0.75, 0.32), (3.0, 0.32)):
        f = _force(model, data, layer, t)
        assert f[5] == pytest.approx(nominal[5] * (1 - rho), rel=1e-14), t
    f = _force(model, data, layer, 0.99)
    assert f[0] == nominal[0]
    t = 2.0
    f = _force(model, data, layer, t)
    assert f[0] == pytest.approx(nominal[0] + 3.0 * np.sin(2 * np.pi * 0.15 * t), rel=1e-14)


def test_losses_multiply_and_biases_add_on_one_actuator():
    model, data = _setup()
    nominal = _force(model, data, FaultLayer(model, []), 0.0)
    layer = FaultLayer(
        model,
        [
            FaultSpec("rotor4", "loss", Step(t0=0.0, value=0.5)),
            FaultSpec("rotor4", "loss", Step(t0=0.0, value=0.2)),
            FaultSpec("rotor4", "bias", Step(t0=0.0, value=0.1)),
            FaultSpec("rotor4", "bias", Step(t0=0.0, value=-0.3)),
        ],
    )
    f = _force(model, data, layer, 1.0)
    assert f[3] == pytest.approx(nominal[3] * 0.5 * 0.8 - 0.2, rel=1e-14)


def test_reset_restores_the_model_bit_for_bit():
    model, _ = _setup()
    gain0, bias0 = model.actuator_gainprm.copy(), model.actuator_biasprm.copy()
    layer = FaultLayer(
        model,
        [
            FaultSpec("rotor2", "loss", Step(value=0.9)),
            FaultSpec("rotor3", "bias", Step(value=1.7)),
            failure("rotor4", 0.0),
        ],
    )
    layer.apply(5.0)
    assert not np.array_equal(model.actuator_gainprm, gain0)
    layer.reset()
    np.testing.assert_array_equal(model.actuator_gainprm, gain0)
    np.testing.assert_array_equal(model.actuator_biasprm, bias0)
    assert layer.gain.tolist() == [1.0] * 4 and not layer.failed.any()


def test_fault_on_a_channel_actuator_of_the_wrench_benchmark():
    model, data = _setup("wrench_quad")
    nominal = _force(model, data, FaultLayer(model, []), 0.0)
    layer = FaultLayer(
        model,
        [
            FaultSpec("thrust", "loss", Step(t0=12, value=0.48)),
            FaultSpec("thrust", "bias", Step(t0=12, value=4.0)),
        ],
    )
    f = _force(model, data, layer, 12.0)
    assert f[0] == pytest.approx(nominal[0] * 0.52 + 4.0, rel=1e-14)


def test_unknown_actuator_is_a_clear_error():
    model, _ = _setup()
    with pytest.raises(ConfigError, match=r"faults\[0\].*unknown actuator 'rotor7'.*rotor1"):
        FaultLayer(model, [FaultSpec("rotor7", "loss", Step(value=0.1))])


def test_loss_outside_unit_interval_is_rejected():
    model, _ = _setup()
    with pytest.raises(ConfigError, match=r"must stay in \[0, 1\]"):
        FaultLayer(model, [FaultSpec("rotor1", "loss", Step(value=1.5))])
