"""Short rollouts of a uav_mj.gym environment: a random policy, then a shipped controller as
the policy (README "Gymnasium"); prints each episode's return, length and end.

    python scripts/gym_rollout.py                         # QuadHover-v0, 2 episodes each
    python scripts/gym_rollout.py --id uav_mj/QuadTrack-v0 --fault rotor2:0.3@1.0

``--fault ACTUATOR:RHO@T0`` adds a loss of effectiveness ρ from T0 to every episode through
``reset(options={"faults": [...]})``; ``--random-fault`` draws one per episode instead (a
random actuator, ρ in [0.1, 0.5], onset in the first half of the episode), as a training loop
randomises the fault schedule.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import gymnasium
import numpy as np

import uav_mj.gym  # noqa: F401  (registers the ids)
from uav_mj.gym import ControllerPolicy


def _fault(text: str) -> dict:
    try:
        act, rest = text.split(":")
        rho, t0 = rest.split("@")
        return {"actuator": act, "type": "loss",
                "profile": {"kind": "step", "t0": float(t0), "value": float(rho)}}
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"--fault expects ACTUATOR:RHO@T0 (e.g. rotor2:0.3@1.0), got {text!r}") from None


def episode(env: gymnasium.Env, policy, seed: int, options: dict) -> tuple[float, int, str]:
    obs, info = env.reset(seed=seed, options=options)
    if hasattr(policy, "reset"):
        policy.reset()
    ret, n = 0.0, 0
    while True:
        obs, r, term, trunc, info = env.step(policy(obs, info))
        ret += r
        n += 1
        if term or trunc:
            return ret, n, info.get("termination", "truncated (scenario duration)")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--id", default="uav_mj/QuadHover-v0")
    ap.add_argument("--episodes", type=int, default=2)
    ap.add_argument("--duration", type=float, default=2.0, help="episode length, s")
    ap.add_argument("--frame-skip", type=int, default=10)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--fault", type=_fault, action="append", default=[])
    ap.add_argument("--random-fault", action="store_true",
                    help="a random loss fault per episode (instead of --fault)")
    a = ap.parse_args(argv)
    env = gymnasium.make(a.id, frame_skip=a.frame_skip, overrides=[f"sim.duration_s={a.duration}"])
    rng = np.random.default_rng(a.seed)
    names = env.unwrapped.sim.params.actuator_names

    def options() -> dict:
        if a.random_fault:
            return {"faults": [{"actuator": str(rng.choice(names)), "type": "loss", "profile": {
                "kind": "step", "t0": float(rng.uniform(0.0, a.duration / 2)),
                "value": float(rng.uniform(0.1, 0.5))}}]}
        return {"faults": a.fault} if a.fault else {}

    def random_policy(obs, info):
        return rng.uniform(-1.0, 1.0, env.action_space.shape)

    controller = ControllerPolicy(env)
    print(f"{a.id}: action {env.action_space.shape}, observation {env.observation_space.shape}, "
          f"{a.frame_skip} physics steps per action")
    for label, policy in (("random", random_policy),
                          (f"controller {controller.controller.name}", controller)):
        for k in range(a.episodes):
            opts = options()
            ret, n, end = episode(env, policy, a.seed + k, opts)
            what = "".join(f", {f['actuator']} ρ = {f['profile']['value']:.2f} from "
                           f"{f['profile']['t0']:.2f} s" for f in opts.get("faults", []))
            print(f"  {label:18s} episode {k}: return {ret:8.2f} over {n:4d} steps "
                  f"({end}{what})")
    env.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
