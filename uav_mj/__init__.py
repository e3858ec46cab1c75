"""uav-mj: a MuJoCo testbed for fault-tolerant multirotor control."""

__version__ = "0.1.0"
