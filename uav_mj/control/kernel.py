"""A controller whose law is written once, as the compiled function both callbacks run.

A :class:`KernelController` lives in one module that defines

``pack(ctrl) -> (P, S0)``
    the law's constants ``P`` and its state after ``reset()`` ``S0`` (float64, 1-D), from the
    constructed controller (its gains and the frozen nominal parameters);
``step(P, S, meas, ref, aux, out)``
    the law, ``@njit(cache=True)``, over the arrays of :mod:`uav_mj.control.layout`: reads
    ``meas``/``ref``/``aux``, updates ``S`` in place, writes the command, the desired attitude
    and the telemetry into ``out``;
``unpack(ctrl, S, out)`` (optional)
    writes a kernel state back into the object's attributes, for inspection after a flight.

and a class, subclass of :class:`KernelController`, with ``kernel = __name__``. Its
:meth:`~KernelController.compute` packs the Python inputs into the layout and calls ``step``:
the Python callback and the compiled callback (:mod:`uav_mj.fastpath`) run the same machine
code, so there is no second copy of the law to keep equal. For a debugger, run with
``NUMBA_DISABLE_JIT=1``: ``step`` is then plain Python, line by line.

A plain Python class with its own ``compute`` (no ``kernel``) stays first class: it flies on the
Python callback. :func:`kernel_module` decides what the compiled callback may run and refuses a
kernel that is not the law the class computes.
"""

from __future__ import annotations

import importlib
from types import ModuleType
from typing import Any, ClassVar

import numpy as np

from uav_mj.control import layout as lay
from uav_mj.types import Diagnosis, Measurement, ReferenceSample

__all__ = ["KernelController", "KernelMismatchError", "kernel_module"]


class KernelMismatchError(TypeError):
    """A class names a kernel that is not the law its ``compute`` runs."""


class KernelController:
    """Base of a controller whose law is its module's compiled ``step``.

    Subclasses set ``name``, ``output`` (``"wrench"``: ``[Fz, τx, τy, τz]``, or
    ``"actuators"``: one command per actuator), ``Gains``, ``telemetry_names`` and
    ``kernel = __name__``, and build in ``__init__`` whatever ``pack`` reads. They do not
    override :meth:`compute` (a class that does is refused by the compiled path: its law would
    no longer be the kernel's).
    """

    name: ClassVar[str]
    output: ClassVar[str] = "wrench"
    kernel: ClassVar[str]
    telemetry_names: ClassVar[tuple[str, ...]] = ()

    def __init__(self, ctx: Any, gains: Any):
        self.ctx = ctx
        self.g = gains
        self.telemetry = np.zeros(len(self.telemetry_names))
        self.desired_rpy = np.zeros(3)

    # -- what the module provides, found from the class (not from the instance's module) ----
    @classmethod
    def law(cls) -> ModuleType:
        """The module whose ``pack``/``step``/``unpack`` is this class's law."""
        return importlib.import_module(cls.kernel)

    def _bind(self) -> None:
        mod = self.law()
        self._step = mod.step
        self._P, S0 = mod.pack(self)
        self._P = np.ascontiguousarray(self._P, dtype=np.float64)
        self._S0 = np.ascontiguousarray(S0, dtype=np.float64)
        self._S = self._S0.copy()
        self._meas = np.zeros(lay.MEAS_N)
        self._ref = np.zeros(lay.REF_N)
        self._aux = np.zeros(lay.AUX_N)
        self._out = np.zeros(lay.OUT_N)
        self._n_out = 4 if self.output == "wrench" else self.ctx.params.nu

    def reset(self) -> None:
        """Back to the state right after construction (the kernel's ``S0``)."""
        if not hasattr(self, "_step"):
            self._bind()
        self._S[:] = self._S0
        self._out[:] = 0.0
        self._aux[:] = 0.0
        self.telemetry[:] = 0.0
        self.desired_rpy[:] = 0.0
        self.sync()

    def sync(self) -> None:
        """Write the kernel's state into the object's attributes (the module's ``unpack``)."""
        unpack = getattr(self.law(), "unpack", None)
        if unpack is not None and hasattr(self, "_S"):
            unpack(self, self._S, self._out)

    def adopt(self, S: np.ndarray, out: np.ndarray | None = None) -> None:
        """Make a kernel state flown elsewhere (the compiled callback's ``S`` and ``out``) this
        object's own, for a module's ``unpack``: what reads the state is then current, and
        :meth:`compute` continues that flight."""
        if not hasattr(self, "_step"):
            self._bind()
        if S is not self._S:
            self._S[:] = S
        if out is not None:
            if out is not self._out:
                self._out[:] = out
            self.desired_rpy[:] = out[lay.O_RPY:lay.O_RPY + 3]
            n_tel = len(self.telemetry)
            if n_tel:
                self.telemetry[:] = out[lay.O_TEL:lay.O_TEL + n_tel]

    def compute(
        self, t: float, meas: Measurement, ref: ReferenceSample, diag: Diagnosis | None
    ) -> np.ndarray:
        """One step of the law: the inputs in the layout of :mod:`uav_mj.control.layout`, then
        the module's compiled ``step``, then its outputs back as arrays."""
        if not hasattr(self, "_step"):
            self._bind()
        m = self._meas
        for name, sl in lay.MEAS_SLICES.items():
            m[sl] = getattr(meas, name)
        r = self._ref
        r[lay.R_POS:lay.R_POS + 3] = ref.pos_w
        r[lay.R_VEL:lay.R_VEL + 3] = ref.vel_w
        r[lay.R_ACC:lay.R_ACC + 3] = ref.acc_w
        r[lay.R_YAW], r[lay.R_YAW_RATE], r[lay.R_YAW_ACC] = ref.yaw, ref.yaw_rate, ref.yaw_acc
        a = self._aux
        a[lay.A_T] = t
        if self.ctx.knowledge == "oracle":
            gain, bias, dist = self.ctx.oracle(t)
            nu = len(gain)
            a[lay.A_OR_GAIN:lay.A_OR_GAIN + nu] = gain
            a[lay.A_OR_BIAS:lay.A_OR_BIAS + nu] = bias
            a[lay.A_OR_DIST:lay.A_OR_DIST + 4] = dist
        if diag is not None:
            nu = len(diag.est_gain)
            a[lay.A_DIAG] = 1.0
            a[lay.A_EST_GAIN:lay.A_EST_GAIN + nu] = diag.est_gain
            a[lay.A_CLASS:lay.A_CLASS + nu] = diag.fault_class
            a[lay.A_ISOLATED] = diag.isolated
            ea = diag.est_accel
            a[lay.A_EST_ACCEL:lay.A_EST_ACCEL + 3] = 0.0 if ea is None else ea
        else:
            a[lay.A_DIAG] = 0.0
        o = self._out
        self._step(self._P, self._S, m, r, a, o)
        self.desired_rpy[:] = o[lay.O_RPY:lay.O_RPY + 3]
        n_tel = len(self.telemetry)
        if n_tel:
            self.telemetry[:] = o[lay.O_TEL:lay.O_TEL + n_tel]
        return o[lay.O_CMD:lay.O_CMD + self._n_out]


def kernel_module(obj: Any) -> ModuleType | None:
    """The module whose compiled ``step`` may fly ``obj`` on the compiled callback (None: the
    object has no kernel and flies its ``compute`` on the Python callback).

    Raises :class:`KernelMismatchError` when the kernel is not the law ``compute`` runs: a
    :class:`KernelController` subclass that overrides ``compute``, or a class with its own
    ``compute`` that names a kernel which does not declare (``MIRRORS = "module:Class"``) that it
    mirrors exactly this class. Raises ``ImportError`` (and whatever the module raises) when
    the kernel does not import.
    """
    cls = type(obj)
    path = getattr(cls, "kernel", None)
    if not path:
        return None
    where = f"{cls.__module__}:{cls.__qualname__}"
    if isinstance(obj, KernelController):
        if cls.compute is not KernelController.compute:
            raise KernelMismatchError(
                f"{where} overrides compute() but names the kernel {path!r}: the compiled "
                "callback would fly the kernel's law, not yours; drop the override (write the "
                "law in the kernel's step) or remove the kernel line to fly compute() in Python")
        return importlib.import_module(path)
    mod = importlib.import_module(path)
    mirrors = getattr(mod, "MIRRORS", None)
    if mirrors != where:
        raise KernelMismatchError(
            f"{where} names the kernel {path!r}, which is the law of {mirrors or 'another class'}"
            ", not of this class: the compiled callback would fly that law instead of your "
            "compute(); remove the kernel line to fly compute() in Python, or write the law once "
            "as a KernelController (controllers/template.py)")
    return mod
