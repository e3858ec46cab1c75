"""Shared fixtures. Tests never need a display: MuJoCo renders through EGL."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

from pathlib import Path

import pytest

from uav_mj.scenario import scenario_from_dict

REPO = Path(__file__).resolve().parent.parent


def make_scenario(airframe: str = "pixhawk_quad", **tables):
    """A scenario from Python tables (same validation as a file)."""
    data = {"sim": {"airframe": airframe, "duration_s": 2.0}}
    for k, v in tables.items():
        if isinstance(v, dict) and isinstance(data.get(k), dict):
            data[k] = {**data[k], **v}
        else:
            data[k] = v
    return scenario_from_dict(data, source="<test>")


@pytest.fixture
def repo() -> Path:
    return REPO
