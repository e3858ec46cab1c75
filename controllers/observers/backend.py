"""Lazy access to the compiled kernels of :mod:`controllers.observers._kernel`.

Importing numba costs ≈ 0.3 s; only a process that builds a bank with a numba backend pays it.
"""

from __future__ import annotations

from types import ModuleType

_kernel: ModuleType | None = None


def numba_kernel() -> ModuleType | None:
    """The compiled kernels' module, or None where numba is not importable."""
    global _kernel
    if _kernel is None:
        from controllers.observers import _kernel as kernel

        if not kernel.available():
            return None
        _kernel = kernel
    return _kernel
