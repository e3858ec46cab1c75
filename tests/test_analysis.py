"""Figures of merit on signals whose answer is known in closed form."""

from __future__ import annotations

import math

import numpy as np
import pytest

from uav_mj.analysis import convergence_time, rmse, step_metrics, total_variation_rate


def test_first_order_step_has_the_textbook_rise_and_settling_times():
    tau = 0.5
    t = np.linspace(0, 10, 100001)
    y = 1 - np.exp(-t / tau)
    m = step_metrics(t, y, 0.0, 1.0)
    assert m.rise_s == pytest.approx(tau * math.log(9), abs=2e-4)  # 10 %→90 %: τ ln 9
    assert m.settling_s == pytest.approx(tau * math.log(50), abs=2e-4)  # 2 % band: τ ln 50
    assert m.overshoot_pct == 0.0


def test_second_order_overshoot_matches_the_damping_formula():
    zeta, wn = 0.3, 4.0
    t = np.linspace(0, 15, 150001)
    wd = wn * math.sqrt(1 - zeta**2)
    y = 1 - np.exp(-zeta * wn * t) * (
        np.cos(wd * t) + zeta / math.sqrt(1 - zeta**2) * np.sin(wd * t)
    )
    m = step_metrics(t, y, 0.0, 1.0)
    expected = 100 * math.exp(-zeta * math.pi / math.sqrt(1 - zeta**2))
    assert m.overshoot_pct == pytest.approx(expected, rel=1e-4)


def test_negative_steps_and_never_settling():
    t = np.linspace(0, 5, 501)
    m = step_metrics(t, 1 - 2 * (1 - np.exp(-t)), 1.0, -1.0)
    assert m.rise_s == pytest.approx(math.log(9), abs=0.02)
    assert math.isnan(step_metrics(t, np.sin(t), 0.0, 1.0).settling_s)
    assert math.isnan(convergence_time(t, np.ones_like(t), 0.5))
    assert convergence_time(t, np.exp(-t), 0.1) == pytest.approx(math.log(10), abs=0.01)


def test_total_variation_and_rmse():
    t = np.linspace(0, 2, 5)
    u = np.array([[0.0], [1.0], [0.0], [1.0], [0.0]])
    assert total_variation_rate(u, t)[0] == pytest.approx(2.0)
    assert rmse(np.array([[3.0, 4.0], [3.0, 4.0]])) == pytest.approx(5.0)
