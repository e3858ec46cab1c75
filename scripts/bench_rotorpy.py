"""RotorPy's SE(3) hover on this machine, for ``scripts/bench.py --rotorpy``.

RotorPy (Folk et al.) is a pure-Python multirotor simulator: its ``Environment`` integrates the
vehicle with ``scipy.integrate.solve_ivp`` every step and runs its ``SE3Control`` in Python.
Install it with ``pip install rotorpy`` (not a dependency of uav-mj).
"""

from __future__ import annotations

import time


def rotorpy_hover_rtf(t_final: float = 2.0, sim_rate: int = 1000) -> float:
    """Real-time factor of RotorPy's Crazyflie SE(3) hover at ``sim_rate`` Hz."""
    from rotorpy.controllers.quadrotor_control import SE3Control
    from rotorpy.environments import Environment
    from rotorpy.trajectories.hover_traj import HoverTraj
    from rotorpy.vehicles.crazyflie_params import quad_params
    from rotorpy.vehicles.multirotor import Multirotor

    env = Environment(
        vehicle=Multirotor(quad_params),
        controller=SE3Control(quad_params),
        trajectory=HoverTraj(),
        sim_rate=sim_rate,
    )
    t = time.perf_counter()
    env.run(t_final=t_final, plot=False, animate_bool=False, verbose=False)
    return t_final / (time.perf_counter() - t)


if __name__ == "__main__":
    print(f"RotorPy SE3 hover 1 kHz: {rotorpy_hover_rtf():.2f}× real time")
    print(f"RotorPy SE3 hover 100 Hz: {rotorpy_hover_rtf(sim_rate=100):.2f}× real time")
