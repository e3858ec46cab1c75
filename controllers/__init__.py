"""The laws. Importing ``uav_mj`` first points numba's cache at the sources' folder
(:mod:`uav_mj._cache`) before any law defines a cached function."""

import uav_mj  # noqa: F401
