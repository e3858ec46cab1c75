"""Gymnasium environments of uav-mj (optional extra ``gym``: ``pip install -e ".[gym]"``).

``import uav_mj.gym`` registers the ids of :data:`ENV_IDS` with Gymnasium::

    import gymnasium
    import uav_mj.gym  # noqa: F401  (registers the ids)

    env = gymnasium.make("uav_mj/QuadHover-v0", frame_skip=10)

or, without the import, ``gymnasium.make("uav_mj.gym:uav_mj/QuadHover-v0")`` (Gymnasium
imports the module named before the colon). Gymnasium 1.x no longer reads the
``gymnasium.envs`` entry-point group, so that is the way to reach the ids without importing
this package first. Any scenario file flies the same way: ``gymnasium.make(
"uav_mj/Multirotor-v0", scenario="my.toml", overrides=[...])``. See :mod:`uav_mj.gym.env`.
"""

from __future__ import annotations

from gymnasium.envs.registration import register, registry

from uav_mj.gym.env import (
    ControllerPolicy,
    EnvId,
    MultirotorEnv,
    RewardWeights,
    Termination,
    wrench_bounds,
)
from uav_mj.paths import SCENARIOS_DIR

__all__ = [
    "ENV_IDS",
    "ControllerPolicy",
    "MultirotorEnv",
    "RewardWeights",
    "Termination",
    "register_envs",
    "wrench_bounds",
]

_ENTRY = "uav_mj.gym.env:MultirotorEnv"

#: The registered ids: a shipped scenario, and the overrides that make the task.
ENV_IDS: tuple[EnvId, ...] = (
    EnvId("uav_mj/QuadHover-v0", "quad_hover.toml",
          description="Pixhawk quad, hold 1 m (scenarios/quad_hover.toml)"),
    EnvId("uav_mj/QuadTrack-v0", "quad_hover.toml",
          ("name=quad_track", "reference.kind=helix", "reference.center_w=[-1.0, 0.0, 1.0]",
           "reference.radius=1.0", "reference.omega=1.0", "reference.climb_rate=0.0"),
          description="Pixhawk quad, 1 m circle at 1 rad/s from the hover point"),
    EnvId("uav_mj/HexHover-v0", "hex_hover.toml",
          description="tilted hex-rotor, hold 1 m (scenarios/hex_hover.toml)"),
    EnvId("uav_mj/WrenchHover-v0", "wrench_hover.toml",
          description="seed 000 wrench benchmark, hold 1 m (scenarios/wrench_hover.toml)"),
)
#: The generic id: give ``scenario=`` (a file or a Scenario) at make.
GENERIC_ID = "uav_mj/Multirotor-v0"


def register_envs() -> None:
    """Register :data:`ENV_IDS` and :data:`GENERIC_ID` (once; importing this package does)."""
    for e in ENV_IDS:
        if e.id not in registry:
            register(
                id=e.id,
                entry_point=_ENTRY,
                kwargs={"scenario": str(SCENARIOS_DIR / e.scenario),
                        "base_overrides": list(e.overrides), **e.kwargs},
            )
    if GENERIC_ID not in registry:
        register(id=GENERIC_ID, entry_point=_ENTRY)


register_envs()
