"""The contracts between the core and the laws: array layouts and the compiled-law base class."""

from uav_mj.control.kernel import KernelController, KernelMismatchError, kernel_module

__all__ = ["KernelController", "KernelMismatchError", "kernel_module"]
