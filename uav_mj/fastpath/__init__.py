"""The compiled flight path: the whole control callback in machine code.

:class:`uav_mj.simulation.Simulation` flies a scenario through a Python control callback: every
component is a readable Python object, and a researcher's own controller plugs in as one Python
file. That path costs 40–100 µs per physics step, ten to twenty times MuJoCo's own step. This
package runs the *same* callback as a numba ``cfunc`` installed with ``mujoco.set_mjcb_control``,
so MuJoCo calls machine code directly and no Python runs between physics steps:

1. fault layer (the scenario's fault schedule → ``actuator_gainprm``/``biasprm``),
2. environment (disturbance profiles, Gauss–Markov gusts, drag → ``xfrc_applied``),
3. at ticks: sensors (noise drawn in advance from the *same* generator, block by block, so the
   numbers are the Python path's numbers) → observer bank kernel → reference → controller
   kernel → allocator → ``data.ctrl``,
4. the recorder, writing straight into the :class:`~uav_mj.trace.Trace` arrays.

Every component is written once, as a numba function over plain float arrays in the
component's own module, which its Python method calls too: :func:`uav_mj.faults.apply_rows`,
:func:`uav_mj.environment.apply_into` (with :func:`~uav_mj.environment.gust_step` and
:func:`~uav_mj.environment.disturbance_into`), :func:`uav_mj.sensors.read_into`,
:func:`uav_mj.references.sample_into`, :func:`uav_mj.allocation.allocate_into` (with
:func:`~uav_mj.allocation.set_effectiveness_into`, :func:`~uav_mj.allocation.wrench_into`),
:func:`uav_mj.trace.record_into` and :func:`uav_mj.divergence.check_state`; each component's
object owns the arrays (``params``/``pack()``, ``rows``, ``state``, ``table``) that the slot
points at. This package holds only the orchestration: which runs when, the pre-drawn noise
tables, the counters; ``tests/test_fastpath.py`` flies scenarios both ways and compares the
traces bit for bit. Controllers and observers opt in with a ``kernel`` class attribute naming
a module with ``pack`` and ``step`` (contract: :mod:`uav_mj.control.layout`); anything
without one flies the Python path (``sim.backend = "auto"``, the default, picks).

Python still runs between *chunks* of physics steps (``mj_step(m, d, n)``): it refills the noise
tables, checks MuJoCo's instability warnings, drives the progress bar and the video renderer.

One job per module, data flowing one way (``a ← b``: b imports a)::

    slot ← stages ← codegen ← flight

* :mod:`~uav_mj.fastpath.slot`: the ABI, an int64 table of (address, length) pairs, filled
  before each flight, through which the callback reaches every array; its index constants
* :mod:`~uav_mj.fastpath.stages`: the callback's stages (thin adapters over the components'
  numba functions)
* :mod:`~uav_mj.fastpath.codegen`: the generated callback module per kernel pair, named by a
  hash of the sources it links so numba caches it across processes; which kernels can fly
* :mod:`~uav_mj.fastpath.flight`: :class:`CompiledFlight`, the flight driver
"""


from __future__ import annotations

from uav_mj.fastpath.codegen import KernelImportError, callback_cache_dir, unavailable_reason
from uav_mj.fastpath.flight import CompiledFlight, warm

__all__ = ["CompiledFlight", "KernelImportError", "callback_cache_dir", "unavailable_reason",
           "warm"]
