"""Scenario files: every bad input names the file, the key and what was expected."""

from __future__ import annotations

import textwrap

import pytest

from uav_mj.errors import ConfigError
from uav_mj.scenario import dump_scenario, load_scenario, parse_override
from uav_mj.simulation import Simulation

BASE = """
name = "t"
[sim]
airframe = "pixhawk_quad"
duration_s = 1.0
"""


def _write(tmp_path, extra="", base=BASE):
    p = tmp_path / "s.toml"
    p.write_text(textwrap.dedent(base) + textwrap.dedent(extra))
    return p


@pytest.mark.parametrize(
    ("extra", "pattern"),
    [
        ("[sim2]\nx = 1\n", r"s\.toml: \[sim2\] unknown top-level key 'sim2'"),
        ("[controller]\nrate = 5\n", r"\[controller\.rate\] unknown key 'rate'; expected one of"),
        (
            "[controller]\nrate_hz = 'fast'\n",
            r"\[controller\.rate_hz\] expected a number, got 'fast'",
        ),
        ("[controller]\nrate_hz = -1.0\n", r"\[controller\.rate_hz\] expected a value > 0, got -1"),
        ("[controller]\nname = 'lqr'\n", r"unknown controller 'lqr'; expected one of .*pid"),
        ("[controller.gains]\nkp = 1.0\n", r"\[controller\.gains\.kp\] unknown key 'kp'"),
        ("[controller.gains]\nkp_pos = [1.0, 2.0]\n", r"controller\.gains\.kp_pos.*3"),
        ("[controller]\nknowledge = 'psychic'\n", r"expected one of 'none', 'oracle'"),
        ("[reference]\nkind = 'loop'\n", r"\[reference\.kind\] expected one of 'hover'"),
        ("[reference]\nkind = 'waypoints'\n", r"reference\.points.*at least one"),
        ("[initial]\npos_w = [0, 0]\n", r"\[initial\.pos_w\] expected an array of 3"),
        (
            "[[faults]]\nactuator = 'rotor1'\ntype = 'melt'\nprofile = 0.1\n",
            r"\[faults\[0\]\.type\] expected one of 'loss', 'bias', 'failure'",
        ),
        ("[[faults]]\nactuator = 'rotor1'\ntype = 'loss'\n", r"faults\[0\]\.profile\] missing"),
        (
            "[[faults]]\nactuator = 'rotor1'\ntype = 'loss'\nprofile = {kind = 'spike'}\n",
            r"faults\[0\]\.profile\.kind\] unknown profile kind 'spike'",
        ),
        (
            "[[faults]]\nactuator = 'rotor1'\ntype = 'loss'\n"
            "profile = {kind = 'ramp', duration = 0}\n",
            r"faults\[0\]\.profile\.duration\] expected a value > 0",
        ),
        (
            "[[faults]]\nactuator = 'rotor1'\ntype = 'failure'\n",
            r"faults\[0\]\.t0\] a failure needs t0",
        ),
        (
            "[[faults]]\nactuator = 'rotor1'\ntype = 'loss'\n"
            "profile = {kind = 'step', value = 0.2, "
            "when = 3}\n",
            r"faults\[0\]\.profile\.when\] unknown key 'when'",
        ),
        (
            "[[disturbances]]\nkind = 'force'\naxis = 'w'\nprofile = 1.0\n",
            r"disturbances\[0\]\.axis\] expected one of 'x', 'y', 'z'",
        ),
        ("[sensors.gyro]\nnoise_std = -0.1\n", r"sensors\.gyro\.noise_std\] expected a value ≥ 0"),
        ("[sensors.magnetometer]\nnoise_std = 0.1\n", r"unknown key 'magnetometer'"),
        ("[controller]\nknowledge = 'estimated'\n", r"needs an observer bank"),
    ],
)
def test_bad_scenario_is_a_clear_error(tmp_path, extra, pattern):
    with pytest.raises(ConfigError, match=pattern):
        load_scenario(_write(tmp_path, extra))


def test_unknown_airframe_and_missing_sim(tmp_path):
    with pytest.raises(
        ConfigError, match=r"\[sim\.airframe\] unknown airframe 'octo'.*pixhawk_quad"
    ):
        load_scenario(_write(tmp_path, base="[sim]\nairframe = 'octo'\n"))
    with pytest.raises(ConfigError, match=r"missing required table \[sim\]"):
        load_scenario(_write(tmp_path, base="name = 'x'\n"))
    with pytest.raises(ConfigError, match=r"scenario file not found"):
        load_scenario(tmp_path / "nope.toml")
    with pytest.raises(ConfigError, match=r"s\.toml: not valid TOML"):
        load_scenario(_write(tmp_path, base="[sim\n"))


def test_rates_must_divide_the_physics_rate(tmp_path):
    sc = load_scenario(_write(tmp_path, "[controller]\nrate_hz = 300.0\n"))
    with pytest.raises(ConfigError, match=r"\[controller\.rate_hz\] rate 300 Hz must be"):
        Simulation(sc)


def test_unknown_fault_actuator_names_the_file(tmp_path):
    sc = load_scenario(
        _write(tmp_path, "[[faults]]\nactuator = 'rotor9'\ntype = 'failure'\nt0 = 1.0\n")
    )
    with pytest.raises(ConfigError, match=r"s\.toml: \[faults\[0\]\.actuator\] unknown actuator"):
        Simulation(sc)


def test_overrides_and_round_trip(tmp_path):
    p = _write(
        tmp_path,
        """
        [[faults]]
        actuator = "rotor3"
        type = "loss"
        profile = {kind = "ramp", t0 = 0.2, duration = 0.5, value = 0.3}
        [[faults]]
        actuator = "rotor1"
        type = "failure"
        t0 = 0.7
        [[disturbances]]
        kind = "accel"
        axis = "z"
        profile = {kind = "sine", amplitude = 2.0, frequency_hz = 0.25}
        """,
    )
    sc = load_scenario(
        p, ["controller.gains.kp_att=[9.0, 9.0, 5.0]", "faults.0.profile.value=0.4"], seed=7
    )
    assert sc.controller.gains["kp_att"] == [9.0, 9.0, 5.0]
    assert sc.controller.gains["kp_pos"] == [4.0, 4.0, 6.0]  # default filled in
    assert sc.faults[0].profile.value == 0.4 and sc.sim.seed == 7
    out = tmp_path / "resolved.toml"
    dump_scenario(sc, out)
    again = load_scenario(out)
    assert again == sc


def test_parse_override():
    assert parse_override("a.b=3") == ("a.b", 3)
    assert parse_override("a=[1, 2]") == ("a", [1, 2])
    assert parse_override("a=hover") == ("a", "hover")
    assert parse_override("a=[1,\n 2]") == ("a", [1, 2])  # one value over two lines
    with pytest.raises(ConfigError, match="key=value"):
        parse_override("novalue")
    # a line break must not smuggle in (and silently drop) more keys
    with pytest.raises(ConfigError, match=r"expected one TOML value; the text also defines b"):
        parse_override("a=1\nb=5")
    with pytest.raises(ConfigError, match=r"expected one TOML value, got several lines"):
        parse_override("a=hover\nb=5")
