"""Compiled (numba) twins of the controllers, for the fast flight path (uav_mj/fastpath.py)."""
