"""uav-mj: a MuJoCo testbed for fault-tolerant multirotor control."""

__version__ = "0.1.0"

# before any kernel module defines a cached numba function: the cache folder follows the sources
from uav_mj._cache import configure as _configure_numba_cache

_configure_numba_cache()
