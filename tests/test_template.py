"""The one-file template controller really flies (so a researcher starts from working code)."""

from __future__ import annotations

import numpy as np

from controllers.base import Controller
from controllers.registry import controller_class
from tests.conftest import make_scenario
from uav_mj.simulation import Simulation


def test_template_satisfies_the_protocol_and_holds_altitude():
    cls = controller_class("template")
    sc = make_scenario(
        "pixhawk_quad",
        sim={"duration_s": 3.0},
        initial={"pos_w": [0.0, 0.0, 0.8], "rpy": [0.1, -0.1, 0.0]},
        reference={"kind": "hover", "pos_w": [0.0, 0.0, 1.0]},
        controller={"name": "template"},
    )
    sim = Simulation(sc)
    assert isinstance(sim.controller, Controller) and isinstance(sim.controller, cls)
    tr = sim.run().trace
    # the initial 0.1 rad tilt is levelled and the 0.2 m altitude error removed
    assert abs(tr["pos_w"][-1, 2] - 1.0) < 0.02
    assert np.abs(tr["euler_rpy"][-1, :2]).max() < 0.01
