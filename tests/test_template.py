"""The one-file template flies compiled, and a researcher's copy of it flies *its own* law."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import make_scenario
from uav_mj.control.controller import Controller
from uav_mj.control.registry import controller_class
from uav_mj.errors import ConfigError
from uav_mj.simulation import Simulation

ROOT = Path(__file__).resolve().parents[1]
HOVER = {
    "sim": {"duration_s": 3.0},
    "initial": {"pos_w": [0.0, 0.0, 0.8], "rpy": [0.1, -0.1, 0.0]},
    "reference": {"kind": "hover", "pos_w": [0.0, 0.0, 1.0]},
}


def test_template_is_short_satisfies_the_protocol_and_holds_altitude_on_both_callbacks():
    assert len((ROOT / "controllers" / "template.py").read_text().splitlines()) <= 100
    cls = controller_class("template")
    finals = []
    for backend in ("compiled", "python"):
        sc = make_scenario("pixhawk_quad", controller={"name": "template"},
                           **{**HOVER, "sim": {**HOVER["sim"], "backend": backend}})
        sim = Simulation(sc)
        assert sim.backend == backend
        assert isinstance(sim.controller, Controller) and isinstance(sim.controller, cls)
        tr = sim.run().trace
        # the initial 0.1 rad tilt is levelled and the 0.2 m altitude error removed
        assert abs(tr["pos_w"][-1, 2] - 1.0) < 0.02
        assert np.abs(tr["euler_rpy"][-1, :2]).max() < 0.01
        finals.append(tr["pos_w"])
    # one law, two callbacks: the same trajectory bit for bit
    assert np.array_equal(finals[0], finals[1])


@pytest.fixture
def user_copy(tmp_path, monkeypatch):
    """controllers/template.py copied to a user's folder, its thrust law changed to zero."""
    text = (ROOT / "controllers" / "template.py").read_text()
    law = "    out[O_CMD] = fz\n"
    assert law in text
    (tmp_path / "my_law.py").write_text(text.replace(law, "    out[O_CMD] = 0.0 * fz\n"))
    monkeypatch.syspath_prepend(str(tmp_path))
    yield "my_law:TemplateController"
    sys.modules.pop("my_law", None)


@pytest.mark.parametrize("backend", ["compiled", "python"])
def test_a_copy_of_the_template_flies_its_own_changed_law(user_copy, backend):
    sc = make_scenario("pixhawk_quad", controller={"name": user_copy},
                       **{**HOVER, "sim": {"duration_s": 1.0, "backend": backend}})
    sim = Simulation(sc)
    assert sim.backend == backend
    assert type(sim.controller).__module__ == "my_law"
    res = sim.run()
    # zero thrust: the vehicle falls (the template's own law would hold 1 m)
    assert np.all(res.trace["wrench_cmd"][1:, 0] == 0.0)
    assert res.trace["pos_w"][-1, 2] < 0.8 - 0.5 * 9.81 * 0.5**2
    assert res.backend == backend


def test_a_class_that_overrides_compute_of_a_kernel_law_is_refused(tmp_path, monkeypatch):
    (tmp_path / "my_override.py").write_text(
        "import numpy as np\n"
        "from controllers.template import TemplateController\n"
        "class Mine(TemplateController):\n"
        "    def compute(self, t, meas, ref, diag):\n"
        "        return np.zeros(4)\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    try:
        sc = make_scenario("pixhawk_quad", controller={"name": "my_override:Mine"},
                           sim={"duration_s": 0.2, "backend": "compiled"})
        with pytest.raises(ConfigError, match="overrides compute"):
            Simulation(sc)
    finally:
        sys.modules.pop("my_override", None)


def test_a_python_class_naming_another_laws_kernel_flies_its_own_compute(tmp_path, monkeypatch):
    """The reported failure: a researcher's class keeps a ``kernel`` line copied from another
    controller; the compiled path must not fly that law in place of the class's compute."""
    (tmp_path / "my_pd.py").write_text(
        "import numpy as np\n"
        "from controllers.template import TemplateGains\n"
        "class MyPD:\n"
        "    name = 'my_pd'\n"
        "    output = 'wrench'\n"
        "    kernel = 'controllers.template'  # copied by mistake\n"
        "    Gains = TemplateGains\n"
        "    telemetry_names = ()\n"
        "    def __init__(self, ctx, gains):\n"
        "        self.telemetry = np.zeros(0)\n"
        "        self.desired_rpy = np.zeros(3)\n"
        "    def reset(self):\n"
        "        pass\n"
        "    def compute(self, t, meas, ref, diag):\n"
        "        return np.zeros(4)  # this law: no thrust at all\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    try:
        sc = make_scenario("pixhawk_quad", controller={"name": "my_pd:MyPD"},
                           sim={"duration_s": 0.5, "backend": "compiled"})
        with pytest.raises(ConfigError, match=r"my_pd:MyPD names the kernel"):
            Simulation(sc)
        sc = make_scenario("pixhawk_quad", controller={"name": "my_pd:MyPD"},
                           sim={"duration_s": 0.5, "backend": "auto"})
        with pytest.warns(RuntimeWarning, match="not of this class"):
            sim = Simulation(sc)
        assert sim.backend == "python"
        res = sim.run()
        assert np.all(res.trace["wrench_cmd"] == 0.0)  # its own law flew, not the template's
    finally:
        sys.modules.pop("my_pd", None)


def test_unknown_or_malformed_names_say_what_is_accepted():
    with pytest.raises(ConfigError, match=r"expected one of .*pid.*module:Class"):
        controller_class("no_such_law")
    with pytest.raises(ConfigError, match="cannot be loaded"):
        controller_class("no_such_module:Thing")
    with pytest.raises(ConfigError, match="not a class"):
        controller_class("math:pi")
