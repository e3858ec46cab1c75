"""The slot: the int64 table of (address, length) pairs through which the compiled callback
reaches every array of a flight, its index constants, and the configuration/counter layouts.

Every array it points at is owned by :class:`~uav_mj.fastpath.flight.CompiledFlight` or by the
Simulation's components and lives as long as the flight. The generated callbacks find the table
through an external symbol each process defines (:data:`uav_mj._native.SLOT_SYMBOL`).
"""

from __future__ import annotations

import llvmlite.binding as _llvm
import numpy as np
from numba import carray, njit

from uav_mj._native import (
    SLOT_SYMBOL,
    address,
    ptr_f64,
    ptr_i64,
)
from uav_mj.sensors import SensorSuite

# ------------------------------------------------------------------------------------------
# Slot: float64 arrays, by index (address at 2 i, length at 2 i + 1)
# ------------------------------------------------------------------------------------------
SD, CTRL, QPOS, QVEL, XFRC, XMAT, GAINPRM, BIASPRM, AFORCE, TIME = range(10)
FROWS, FGAIN, FBIAS, FFAILED, FNOM = range(10, 15)
DROWS, ENVP, ENVS, GUSTN, WIND, DISTF, DISTT = range(15, 22)
SENP, NOISE, SCALED, MEAS = range(22, 26)
REFP, REFPTS, REF = range(26, 29)
ALLOC, CP, CS, AUX, OUT = range(29, 34)
OP, OS, DIAG, OTEL, U, FST = range(34, 40)
N_F64 = 40
# other element types: (address, length) pairs after the float64 ones
CFG = N_F64  # int64 configuration, constant for the flight
IST = N_F64 + 1  # int64 mutable counters
TTAB = N_F64 + 2  # int64 the trace's address table (uav_mj.trace.Trace.table)
WARN = N_F64 + 3  # int32 mjData.warning[].number (stride 2 int32)
SLOT_N = 2 * (N_F64 + 4)

# CFG entries
(C_NU, C_CTRL_DIV, C_OBS_DIV, C_NF, C_KNOW, C_ROTOR, C_WRENCH, C_NOISY, C_REC_FAULTS,
 C_REC_WIND, C_NTEL, C_NOTEL, C_NMAX, C_GUSTS, C_ENV_ACTIVE, C_NOISE_CAP, C_GUST_CAP, C_NWARN,
 C_WARN0) = range(19)
CFG_N = C_WARN0 + 8
# IST entries
I_K, I_J, I_FLAG, I_NROW, I_GROW, I_HAS_DIAG, I_AFP, I_NREADS, I_NGUST = range(9)
IST_N = 9
# FST (float state) entries
F_FLAG_T, F_VEL_LIMIT = range(2)
FST_N = 2

# knowledge codes
KNOW = {"none": 0, "oracle": 1, "bounds": 2, "estimated": 3}



NOISE_BLOCK = SensorSuite.BLOCK


# ------------------------------------------------------------------------------------------
# Kernel building blocks
# ------------------------------------------------------------------------------------------
@njit(cache=True, inline="always")
def _f(s, i):
    return carray(ptr_f64(s[2 * i]), (s[2 * i + 1],))


@njit(cache=True, inline="always")
def _i(s, i):
    return carray(ptr_i64(s[2 * i]), (s[2 * i + 1],))




_SLOT = np.zeros(SLOT_N, dtype=np.int64)
_SLOT_ADDR = address(_SLOT)

# the cached callbacks find the slot table through this symbol (uav_mj._native)
_llvm.add_symbol(SLOT_SYMBOL, _SLOT_ADDR)
