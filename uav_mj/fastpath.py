"""The compiled flight path: the whole control callback in machine code.

:class:`uav_mj.simulation.Simulation` flies a scenario through a Python control callback: every
component is a readable Python object, and a researcher's own controller plugs in as one Python
file. That path costs 40–100 µs per physics step, ten to twenty times MuJoCo's own step. This
module runs the *same* callback as a numba ``cfunc`` installed with ``mujoco.set_mjcb_control``,
so MuJoCo calls machine code directly and no Python runs between physics steps:

1. fault layer (the scenario's fault schedule → ``actuator_gainprm``/``biasprm``),
2. environment (disturbance profiles, Gauss–Markov gusts, drag → ``xfrc_applied``),
3. at ticks: sensors (noise drawn in advance from the *same* generator, block by block, so the
   numbers are the Python path's numbers) → observer bank kernel → reference → controller
   kernel → allocator → ``data.ctrl``,
4. the recorder, writing straight into the :class:`~uav_mj.trace.Trace` arrays.

Each step mirrors the Python component's arithmetic in the same order; the Python objects stay
the reference implementation and ``tests/test_fastpath.py`` flies scenarios both ways and
compares the traces. Controllers and observers opt in with a ``kernel`` class attribute naming
a module with ``pack`` and ``step`` (contract: :mod:`uav_mj.control.layout`); anything
without one flies the Python path (``sim.backend = "auto"``, the default, picks).

Python still runs between *chunks* of physics steps (``mj_step(m, d, n)``): it refills the noise
tables, checks MuJoCo's instability warnings, drives the progress bar and the video renderer.

The kernel finds its arrays through the *slot*: an int64 table of (address, length) pairs,
filled before each flight. Every array it points at is owned by this module's
:class:`CompiledFlight` or by the Simulation, and lives as long as the flight. The callback of
each controller/observer kernel pair is a generated module in :func:`callback_cache_dir`,
named by a hash of the sources it links, so numba caches it across processes; it reaches the
slot through an external symbol each process defines (:func:`_cached_callback`).
"""

from __future__ import annotations

import ctypes
import math
import os
import sys
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import llvmlite.binding as _llvm
import mujoco
import numpy as np
from numba import carray, cfunc, njit, types

from uav_mj._native import (
    SLOT_SYMBOL,
    address,
    layout_problem,
    ptr_f64,
    ptr_i8,
    ptr_i32,
    ptr_i64,
    time_address,
)
from uav_mj.control import layout as lay
from uav_mj.control.kernel import KernelMismatchError, kernel_module
from uav_mj.divergence import BAD_WARNINGS, VEL_LIMIT
from uav_mj.errors import ConfigError
from uav_mj.faults import apply_rows
from uav_mj.profiles import ROW_N, value_at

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
(T_T, T_POS, T_QUAT, T_QVEL, T_MEAS, T_REFPOS, T_REFVEL, T_REFYAW, T_RPY, T_WRENCH, T_THRUST,
 T_FGAIN, T_FBIAS, T_WIND, T_CTEL, T_EST, T_OTEL, T_AFORCE) = range(40, 58)
N_F64 = 58
# other element types: (address, length) pairs after the float64 ones
CFG = N_F64  # int64 configuration, constant for the flight
IST = N_F64 + 1  # int64 mutable counters
T_CLASS = N_F64 + 2  # int8 trace fault_class
WARN = N_F64 + 3  # int32 mjData.warning[].number (stride 2 int32)
SLOT_N = 2 * (N_F64 + 4)

# CFG entries
(C_NU, C_CTRL_DIV, C_OBS_DIV, C_NF, C_ND, C_KNOW, C_ROTOR, C_WRENCH, C_NOISY, C_UNIFORM,
 C_EVERY_ATT, C_ATT_ROT, C_REC_FAULTS, C_REC_WIND, C_NTEL, C_NOTEL, C_NMAX, C_HAS_DRAG, C_GUSTS,
 C_VERT, C_ENV_ACTIVE, C_REF_KIND, C_NPTS, C_NOISE_CAP, C_GUST_CAP, C_NWARN, C_WARN0) = range(27)
CFG_N = C_WARN0 + 8
# IST entries
I_K, I_J, I_FLAG, I_NROW, I_GROW, I_HAS_DIAG, I_AFP, I_NREADS, I_NGUST = range(9)
IST_N = 9
# FST (float state) entries
F_FLAG_T, F_VEL_LIMIT = range(2)
FST_N = 2

# knowledge codes
KNOW = {"none": 0, "oracle": 1, "bounds": 2, "estimated": 3}
# divergence codes → messages (the Python path's wording)
FLAG_COMMAND, FLAG_WARNING, FLAG_NAN_VEL, FLAG_VEL_LIMIT = 1, 2, 3, 4

DIST_KIND = {"force": 0, "accel": 1, "torque": 2, "ang_accel": 3}
REF_KIND = {"hover": 0, "step": 1, "helix": 2, "waypoints": 3}

# ENVP layout
E_MASS, E_I, E_DL, E_DQ, E_DA, E_A, E_B, E_MEAN = 0, 1, 4, 7, 10, 13, 14, 15
ENVP_N = 18
# SENP layout
S_BIAS12, S_STD_ATT, S_BIAS_ATT, S_EVERY12, S_IDX12, S_QADR = 0, 12, 15, 18, 30, 42
SENP_N = 43
# REFP layout
(RP_POS, RP_YAW, RP_START, RP_START_YAW, RP_T0, RP_CENTER, RP_RADIUS, RP_OMEGA, RP_CLIMB,
 RP_SEG, RP_TWO) = 0, 3, 4, 7, 8, 9, 12, 13, 14, 15, 16
REFP_N = 17

NOISE_BLOCK = 2048  # = SensorSuite.BLOCK
GUST_BLOCK = 4096  # = Environment's gust block


# ------------------------------------------------------------------------------------------
# Kernel building blocks
# ------------------------------------------------------------------------------------------
@njit(cache=True, inline="always")
def _f(s, i):
    return carray(ptr_f64(s[2 * i]), (s[2 * i + 1],))


@njit(cache=True, inline="always")
def _i(s, i):
    return carray(ptr_i64(s[2 * i]), (s[2 * i + 1],))


@njit(cache=True)
def _faults(s, cfg, t):
    """FaultLayer.apply: the same function on the same arrays."""
    nf = cfg[C_NF]
    if nf == 0:
        return
    apply_rows(_f(s, FROWS), nf, _f(s, FNOM), _f(s, FGAIN), _f(s, FBIAS), _f(s, FFAILED),
               _f(s, GAINPRM), _f(s, BIASPRM), t)


@njit(cache=True)
def _environment(s, cfg, ist, t):
    """Environment.apply (disturbances, gusts, drag → xfrc_applied), same operation order."""
    if cfg[C_ENV_ACTIVE] == 0:
        return
    e = _f(s, ENVP)
    R = _f(s, XMAT)
    xf = _f(s, XFRC)
    fw0 = 0.0
    fw1 = 0.0
    fw2 = 0.0
    tb0 = 0.0
    tb1 = 0.0
    tb2 = 0.0
    nd = cfg[C_ND]
    if nd:
        rows = _f(s, DROWS)
        for k in range(nd):
            o = k * ROW_N
            v = value_at(rows, o, t)
            if v == 0.0:
                continue
            kind = rows[o + 1]
            a = int(rows[o])
            if kind == 0.0:
                if a == 0:
                    fw0 += v
                elif a == 1:
                    fw1 += v
                else:
                    fw2 += v
            elif kind == 1.0:
                mv = e[E_MASS] * v
                if a == 0:
                    fw0 += mv
                elif a == 1:
                    fw1 += mv
                else:
                    fw2 += mv
            elif kind == 2.0:
                if a == 0:
                    tb0 += v
                elif a == 1:
                    tb1 += v
                else:
                    tb2 += v
            else:
                iv = e[E_I + a] * v
                if a == 0:
                    tb0 += iv
                elif a == 1:
                    tb1 += iv
                else:
                    tb2 += iv
    df = _f(s, DISTF)
    df[0] = fw0
    df[1] = fw1
    df[2] = fw2
    tw0 = R[0] * tb0 + R[1] * tb1 + R[2] * tb2
    tw1 = R[3] * tb0 + R[4] * tb1 + R[5] * tb2
    tw2 = R[6] * tb0 + R[7] * tb1 + R[8] * tb2
    dt_ = _f(s, DISTT)
    dt_[0] = tw0
    dt_[1] = tw1
    dt_[2] = tw2
    if cfg[C_HAS_DRAG]:
        g = _f(s, ENVS)
        if cfg[C_GUSTS]:
            n = _f(s, GUSTN)
            r = ist[I_GROW]
            ist[I_GROW] = r + 1
            ist[I_NGUST] += 1
            a_ = e[E_A]
            b_ = e[E_B]
            g[0] = a_ * g[0] + b_ * n[3 * r]
            g[1] = a_ * g[1] + b_ * n[3 * r + 1]
            g[2] = (a_ * g[2] + b_ * n[3 * r + 2]) if cfg[C_VERT] else 0.0
        wx = e[E_MEAN] + g[0]
        wy = e[E_MEAN + 1] + g[1]
        wz = e[E_MEAN + 2] + g[2]
        w = _f(s, WIND)
        w[0] = wx
        w[1] = wy
        w[2] = wz
        qv = _f(s, QVEL)
        vx = qv[0] - wx
        vy = qv[1] - wy
        vz = qv[2] - wz
        bx = R[0] * vx + R[3] * vy + R[6] * vz
        by = R[1] * vx + R[4] * vy + R[7] * vz
        bz = R[2] * vx + R[5] * vy + R[8] * vz
        fbx = -(e[E_DL] * bx + e[E_DQ] * abs(bx) * bx)
        fby = -(e[E_DL + 1] * by + e[E_DQ + 1] * abs(by) * by)
        fbz = -(e[E_DL + 2] * bz + e[E_DQ + 2] * abs(bz) * bz)
        fw0 += R[0] * fbx + R[1] * fby + R[2] * fbz
        fw1 += R[3] * fbx + R[4] * fby + R[5] * fbz
        fw2 += R[6] * fbx + R[7] * fby + R[8] * fbz
        tbx = -e[E_DA] * qv[3]
        tby = -e[E_DA + 1] * qv[4]
        tbz = -e[E_DA + 2] * qv[5]
        tw0 += R[0] * tbx + R[1] * tby + R[2] * tbz
        tw1 += R[3] * tbx + R[4] * tby + R[5] * tbz
        tw2 += R[6] * tbx + R[7] * tby + R[8] * tbz
    xf[0] = fw0
    xf[1] = fw1
    xf[2] = fw2
    xf[3] = tw0
    xf[4] = tw1
    xf[5] = tw2


@njit(cache=True)
def _channel_disturbance(s, cfg, t, out, o):
    """Environment.disturbance(t): [d_z, d_φ, d_θ, d_ψ] for the oracle, into out[o:o+4]."""
    for c in range(4):
        out[o + c] = 0.0
    nd = cfg[C_ND]
    if nd == 0:
        return
    rows = _f(s, DROWS)
    e = _f(s, ENVP)
    for k in range(nd):
        r = k * ROW_N
        v = value_at(rows, r, t)
        kind = rows[r + 1]
        a = int(rows[r])
        if kind == 1.0 and a == 2:
            out[o] += v
        elif kind == 0.0 and a == 2:
            out[o] += v / e[E_MASS]
        elif kind == 3.0:
            out[o + 1 + a] += v
        elif kind == 2.0:
            out[o + 1 + a] += v / e[E_I + a]


@njit(cache=True)
def _sensors(s, cfg, ist, step):
    """SensorSuite.read (noise, bias, sample and hold, attitude noise rotation, Euler)."""
    sd = _f(s, SD)
    p = _f(s, SENP)
    buf = _f(s, MEAS)
    noisy = cfg[C_NOISY] != 0
    row = 0
    if noisy:
        row = ist[I_NROW]
        ist[I_NROW] = row + 1
        ist[I_NREADS] += 1
    sc = _f(s, SCALED)
    uniform = cfg[C_UNIFORM] != 0
    for c in range(12):
        v = sd[int(p[S_IDX12 + c])] + p[S_BIAS12 + c]
        if noisy:
            v += sc[12 * row + c]
        if uniform or step % int(p[S_EVERY12 + c]) == 0:
            buf[c] = v
    if step % cfg[C_EVERY_ATT] == 0:
        a = int(p[S_QADR])
        w = sd[a]
        x = sd[a + 1]
        y = sd[a + 2]
        z = sd[a + 3]
        if cfg[C_ATT_ROT]:
            if noisy:
                n = _f(s, NOISE)
                dx = p[S_BIAS_ATT] + p[S_STD_ATT] * n[15 * row + 12]
                dy = p[S_BIAS_ATT + 1] + p[S_STD_ATT + 1] * n[15 * row + 13]
                dz = p[S_BIAS_ATT + 2] + p[S_STD_ATT + 2] * n[15 * row + 14]
            else:
                dx = p[S_BIAS_ATT] + 0.0
                dy = p[S_BIAS_ATT + 1] + 0.0
                dz = p[S_BIAS_ATT + 2] + 0.0
            ang = math.sqrt(dx * dx + dy * dy + dz * dz)
            if ang > 0.0:
                c_ = math.cos(ang / 2)
                si = math.sin(ang / 2) / ang
                ew = c_
                ex = dx * si
                ey = dy * si
                ez = dz * si
                w, x, y, z = (
                    w * ew - x * ex - y * ey - z * ez,
                    w * ex + x * ew + y * ez - z * ey,
                    w * ey - x * ez + y * ew + z * ex,
                    w * ez + x * ey - y * ex + z * ew,
                )
        buf[12] = w
        buf[13] = x
        buf[14] = y
        buf[15] = z
        # uav_mj.rotations.quat_to_rpy
        buf[16] = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
        sp = 2.0 * (w * y - z * x)
        buf[17] = math.asin(1.0 if sp > 1.0 else (-1.0 if sp < -1.0 else sp))
        buf[18] = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


@njit(cache=True)
def _reference(s, cfg, t):
    """uav_mj.references.Reference.sample into the REF buffer."""
    p = _f(s, REFP)
    out = _f(s, REF)
    kind = cfg[C_REF_KIND]
    for c in range(9):
        out[c] = 0.0
    out[lay.R_YAW_RATE] = 0.0
    out[lay.R_YAW_ACC] = 0.0
    if kind == 0:
        for c in range(3):
            out[c] = p[RP_POS + c]
        out[lay.R_YAW] = p[RP_YAW]
    elif kind == 1:
        after = t >= p[RP_T0]
        for c in range(3):
            out[c] = p[RP_POS + c] if after else p[RP_START + c]
        out[lay.R_YAW] = p[RP_YAW] if after else p[RP_START_YAW]
    elif kind == 2:
        w = p[RP_OMEGA]
        r = p[RP_RADIUS]
        c_ = math.cos(w * t)
        si = math.sin(w * t)
        out[0] = p[RP_CENTER] + r * c_
        out[1] = p[RP_CENTER + 1] + r * si
        out[2] = p[RP_CENTER + 2] + p[RP_CLIMB] * t
        out[3] = -r * w * si
        out[4] = r * w * c_
        out[5] = p[RP_CLIMB]
        out[6] = -r * w * w * c_
        out[7] = -r * w * w * si
        out[8] = 0.0
        out[lay.R_YAW] = p[RP_YAW]
    else:
        pts = _f(s, REFPTS)
        T = p[RP_SEG]
        k = int(t // T)
        npts = cfg[C_NPTS]
        if k >= npts - 1:
            for c in range(3):
                out[c] = pts[4 * (npts - 1) + c]
            out[lay.R_YAW] = pts[4 * (npts - 1) + 3]
            return
        x = (t - k * T) / T
        h = x * x * x * (10 - 15 * x + 6 * x * x)
        # the exponent read at run time: a literal ``** 2`` becomes x·x in numba, while
        # CPython calls pow(), which differs from x·x in the last bit for ~0.1 % of inputs
        hd = 30 * x * x * (1 - x) ** p[RP_TWO] / T
        hdd = 60 * x * (1 - x) * (1 - 2 * x) / (T * T)
        for c in range(4):
            a = pts[4 * k + c]
            d = pts[4 * (k + 1) + c] - a
            if c < 3:
                out[c] = a + h * d
                out[3 + c] = hd * d
                out[6 + c] = hdd * d
            else:
                out[lay.R_YAW] = a + h * d
                out[lay.R_YAW_RATE] = hd * d
                out[lay.R_YAW_ACC] = hdd * d


# ALLOC layout (nu actuators): P (nu×4, row-major), Bb (4), lo (nu), hi (nu), active (nu),
# has_bias (1), gain (nu), bias (nu), B (4×nu, row-major)
AO_P, AO_BB, AO_LO, AO_HI, AO_ACT, AO_HB, AO_G, AO_B, AO_BMAT = range(9)


@njit(cache=True, inline="always")
def _alloc_offsets(nu):
    o_p = 0
    o_bb = 4 * nu
    o_lo = o_bb + 4
    o_hi = o_lo + nu
    o_act = o_hi + nu
    o_hb = o_act + nu
    o_g = o_hb + 1
    o_b = o_g + nu
    o_B = o_b + nu
    return o_p, o_bb, o_lo, o_hi, o_act, o_hb, o_g, o_b, o_B


@njit(cache=True)
def _alloc_rebuild(A, nu):
    """PseudoInverseAllocator._rebuild (every wrench axis allocated)."""
    o = _alloc_offsets(nu)
    Be = np.empty((4, nu))
    for j in range(nu):
        gj = A[o[AO_G] + j] if (A[o[AO_ACT] + j] != 0.0 and A[o[AO_G] + j] > 1e-6) else 0.0
        for r in range(4):
            Be[r, j] = A[o[AO_BMAT] + r * nu + j] * gj
    P = np.linalg.pinv(Be)
    for j in range(nu):
        for c in range(4):
            A[o[AO_P] + 4 * j + c] = P[j, c]


@njit(cache=True)
def _alloc_bias_terms(A, nu):
    """PseudoInverseAllocator._set_bias_terms: B b and whether any bias is set."""
    o = _alloc_offsets(nu)
    anyb = False
    for r in range(4):
        acc = 0.0
        for j in range(nu):
            acc += A[o[AO_BMAT] + r * nu + j] * A[o[AO_B] + j]
        A[o[AO_BB] + r] = acc
    for j in range(nu):
        if A[o[AO_B] + j] != 0.0:
            anyb = True
    A[o[AO_HB]] = 1.0 if anyb else 0.0


@njit(cache=True)
def _alloc_set(A, nu, gain, og, bias, ob, with_bias):
    """PseudoInverseAllocator.set_effectiveness(gain[og:], bias[ob:] or None)."""
    o = _alloc_offsets(nu)
    if with_bias:
        same = True
        for j in range(nu):
            if bias[ob + j] != A[o[AO_B] + j]:
                same = False
        if not same:
            for j in range(nu):
                A[o[AO_B] + j] = bias[ob + j]
            _alloc_bias_terms(A, nu)
    same = True
    for j in range(nu):
        if gain[og + j] != A[o[AO_G] + j]:
            same = False
    if not same:
        for j in range(nu):
            A[o[AO_G] + j] = gain[og + j]
        _alloc_rebuild(A, nu)


@njit(cache=True)
def _allocate(A, nu, w, u):
    """PseudoInverseAllocator.allocate: yaw scaled back first on saturation, then clipped."""
    o = _alloc_offsets(nu)
    w0 = w[0]
    w1 = w[1]
    w2 = w[2]
    w3 = w[3]
    if A[o[AO_HB]] != 0.0:
        w0 = w0 - A[o[AO_BB]]
        w1 = w1 - A[o[AO_BB] + 1]
        w2 = w2 - A[o[AO_BB] + 2]
        w3 = w3 - A[o[AO_BB] + 3]
    lam = 1.0
    for j in range(nu):
        r = o[AO_P] + 4 * j
        u0 = A[r] * w0 + A[r + 1] * w1 + A[r + 2] * w2
        uy = A[r + 3] * w3
        uu = u0 + uy
        hi = A[o[AO_HI] + j]
        lo = A[o[AO_LO] + j]
        if uu > hi and uy > 0.0:
            lam = min(lam, max(0.0, (hi - u0) / uy))
        elif uu < lo and uy < 0.0:
            lam = min(lam, max(0.0, (lo - u0) / uy))
    for j in range(nu):
        if A[o[AO_ACT] + j] != 0.0:
            r = o[AO_P] + 4 * j
            u0 = A[r] * w0 + A[r + 1] * w1 + A[r + 2] * w2
            uy = A[r + 3] * w3
            uu = u0 + lam * uy
            hi = A[o[AO_HI] + j]
            lo = A[o[AO_LO] + j]
            u[j] = hi if uu > hi else (lo if uu < lo else uu)
        else:
            u[j] = 0.0


@njit(cache=True)
def _hush_after_flag(s, cfg):
    """Once a flight is flagged, mark each bad warning as already seen (count ≥ 1).

    MuJoCo cannot be stopped inside ``mj_step(m, d, n)``: it takes the chunk's remaining steps
    (nothing of the flight runs or is recorded in them), and would log its warnings for them
    with times after the divergence. It logs a warning type only while its count is 0.
    """
    warn = carray(ptr_i32(s[2 * WARN]), (s[2 * WARN + 1],))
    for k in range(cfg[C_NWARN]):
        i = 2 * cfg[C_WARN0 + k]
        if warn[i] == 0:
            warn[i] = 1


@njit(cache=True)
def _check_state(s, cfg, ist, fst, t):
    """Simulation._check at every control tick: instability warnings, NaN or runaway velocity."""
    warn = carray(ptr_i32(s[2 * WARN]), (s[2 * WARN + 1],))
    for k in range(cfg[C_NWARN]):
        if warn[2 * cfg[C_WARN0 + k]] != 0:
            ist[I_FLAG] = FLAG_WARNING + 16 * k
            fst[F_FLAG_T] = t
            return False
    q = _f(s, QVEL)
    tot = q[0] + q[1] + q[2] + q[3] + q[4] + q[5]
    if not math.isfinite(tot):
        ist[I_FLAG] = FLAG_NAN_VEL
        fst[F_FLAG_T] = t
        return False
    lim = fst[F_VEL_LIMIT]
    for c in range(6):
        if abs(q[c]) > lim:
            ist[I_FLAG] = FLAG_VEL_LIMIT
            fst[F_FLAG_T] = t
            return False
    return True


@njit(cache=True)
def pre(s):
    """Start of one callback: faults, environment, and at ticks the checks and the sensors.

    Returns a bit mask: 1 observer tick, 2 controller tick (0: nothing more this step).
    """
    cfg = _i(s, CFG)
    ist = _i(s, IST)
    if ist[I_FLAG] != 0:
        return 0
    fst = _f(s, FST)
    k = ist[I_K]
    ist[I_K] = k + 1
    t = _f(s, TIME)[0]
    _faults(s, cfg, t)
    _environment(s, cfg, ist, t)
    ctrl_tick = k % cfg[C_CTRL_DIV] == 0
    od = cfg[C_OBS_DIV]
    obs_tick = od > 0 and k % od == 0
    if not (ctrl_tick or obs_tick):
        return 0
    # the previous sample's actuator force: what MuJoCo applied over the last control period
    # (the Python loop reads it after each control period's chunk, i.e. before this tick, and
    # so also when this tick's check fails: written before it)
    afp = ist[I_AFP]
    if ctrl_tick and afp >= 0:
        af = _f(s, AFORCE)
        ta = _f(s, T_AFORCE)
        nu = cfg[C_NU]
        for j in range(nu):
            ta[afp * nu + j] = af[j]
        ist[I_AFP] = -1
    # t is MuJoCo's own time: Simulation disables its automatic reset, so after a bad state it
    # is still the time of the flight, not 0
    if not _check_state(s, cfg, ist, fst, t):
        if ctrl_tick and ist[I_J] == 0:
            # a bad initial state: the trace keeps it, without control (Simulation._check_first)
            _sensors(s, cfg, ist, k)
            _reference(s, cfg, t)
            _record(s, cfg, ist, t, np.zeros(4), 0)
        _hush_after_flag(s, cfg)
        return 0
    _sensors(s, cfg, ist, k)
    return (1 if obs_tick else 0) | (2 if ctrl_tick else 0)


@njit(cache=True)
def after_observer(s):
    """The bank has stepped: a Diagnosis now exists (Simulation._diag is set)."""
    ist = _i(s, IST)
    ist[I_HAS_DIAG] = 1


@njit(cache=True)
def before_controller(s):
    """Reference sample and the knowledge the scenario grants (aux), before compute."""
    cfg = _i(s, CFG)
    ist = _i(s, IST)
    t = _f(s, TIME)[0]
    _reference(s, cfg, t)
    aux = _f(s, AUX)
    aux[lay.A_T] = t
    nu = cfg[C_NU]
    if cfg[C_KNOW] == 1:
        gain = _f(s, FGAIN)
        bias = _f(s, FBIAS)
        for j in range(nu):
            aux[lay.A_OR_GAIN + j] = gain[j]
            aux[lay.A_OR_BIAS + j] = bias[j]
        _channel_disturbance(s, cfg, t, aux, lay.A_OR_DIST)
    if ist[I_HAS_DIAG]:
        aux[lay.A_DIAG] = 1.0
        dg = _f(s, DIAG)
        for j in range(nu):
            aux[lay.A_EST_GAIN + j] = dg[j]
            aux[lay.A_CLASS + j] = dg[nu + j]
        aux[lay.A_ISOLATED] = dg[2 * nu]
    else:
        aux[lay.A_DIAG] = 0.0


@njit(cache=True)
def _record(s, cfg, ist, t, wrench, w_off):
    j = ist[I_J]
    if j >= cfg[C_NMAX]:
        return
    ist[I_J] = j + 1
    nu = cfg[C_NU]
    _f(s, T_T)[j] = t
    qp = _f(s, QPOS)
    tp = _f(s, T_POS)
    tq = _f(s, T_QUAT)
    for c in range(3):
        tp[3 * j + c] = qp[c]
    for c in range(4):
        tq[4 * j + c] = qp[3 + c]
    qv = _f(s, QVEL)
    tv = _f(s, T_QVEL)
    for c in range(6):
        tv[6 * j + c] = qv[c]
    m = _f(s, MEAS)
    tm = _f(s, T_MEAS)
    for c in range(lay.MEAS_N):
        tm[lay.MEAS_N * j + c] = m[c]
    ref = _f(s, REF)
    trp = _f(s, T_REFPOS)
    trv = _f(s, T_REFVEL)
    for c in range(3):
        trp[3 * j + c] = ref[lay.R_POS + c]
        trv[3 * j + c] = ref[lay.R_VEL + c]
    _f(s, T_REFYAW)[j] = ref[lay.R_YAW]
    out = _f(s, OUT)
    tr = _f(s, T_RPY)
    for c in range(3):
        tr[3 * j + c] = out[lay.O_RPY + c]
    tw = _f(s, T_WRENCH)
    for c in range(4):
        tw[4 * j + c] = wrench[w_off + c]
    ctrl = _f(s, CTRL)
    tt = _f(s, T_THRUST)
    for c in range(nu):
        tt[nu * j + c] = ctrl[c]
    if cfg[C_REC_FAULTS]:
        g = _f(s, FGAIN)
        b = _f(s, FBIAS)
        tg = _f(s, T_FGAIN)
        tb = _f(s, T_FBIAS)
        for c in range(nu):
            tg[nu * j + c] = g[c]
            tb[nu * j + c] = b[c]
    if cfg[C_REC_WIND]:
        w = _f(s, WIND)
        tww = _f(s, T_WIND)
        for c in range(3):
            tww[3 * j + c] = w[c]
    nt = cfg[C_NTEL]
    if nt:
        tt2 = _f(s, T_CTEL)
        for c in range(nt):
            tt2[nt * j + c] = out[lay.O_TEL + c]
    if ist[I_HAS_DIAG]:
        dg = _f(s, DIAG)
        te = _f(s, T_EST)
        tc = carray(ptr_i8(s[2 * T_CLASS]), (s[2 * T_CLASS + 1],))
        for c in range(nu):
            te[nu * j + c] = dg[c]
            tc[nu * j + c] = np.int8(dg[nu + c])
        no = cfg[C_NOTEL]
        if no:
            ot = _f(s, OTEL)
            to = _f(s, T_OTEL)
            for c in range(no):
                to[no * j + c] = ot[c]


@njit(cache=True)
def after_controller(s):
    """Allocation, the non-finite-command check, ``data.ctrl``, the recorder."""
    cfg = _i(s, CFG)
    ist = _i(s, IST)
    t = _f(s, TIME)[0]
    nu = cfg[C_NU]
    out = _f(s, OUT)
    u = _f(s, U)
    A = _f(s, ALLOC)
    aux = _f(s, AUX)
    o_B = _alloc_offsets(nu)[AO_BMAT]
    if cfg[C_WRENCH]:
        if cfg[C_ROTOR]:
            know = cfg[C_KNOW]
            if know == 1:
                _alloc_set(A, nu, _f(s, FGAIN), 0, _f(s, FBIAS), 0, True)
            elif know == 3 and ist[I_HAS_DIAG]:
                _alloc_set(A, nu, aux, lay.A_EST_GAIN, aux, 0, False)
        _allocate(A, nu, out, u)
        w_off = lay.O_CMD
    else:
        for j in range(nu):
            u[j] = out[lay.O_CMD + j]
        # B4 @ u, kept in the spare tail of ``out`` so the recorder reads both cases alike
        w_off = lay.O_TEL + lay.TEL_MAX - 4
        for r in range(4):
            acc = 0.0
            for j in range(nu):
                acc += A[o_B + r * nu + j] * u[j]
            out[w_off + r] = acc
    tot = 0.0
    for j in range(nu):
        tot += u[j]
    if not math.isfinite(tot):
        if ist[I_J] == 0:
            # the trace keeps the state the flight started from (Simulation._callback too);
            # data.ctrl, not the command, which never reached MuJoCo
            _record(s, cfg, ist, t, out, w_off)
        ist[I_FLAG] = FLAG_COMMAND
        _f(s, FST)[F_FLAG_T] = t
        _hush_after_flag(s, cfg)
        return
    ctrl = _f(s, CTRL)
    for j in range(nu):
        ctrl[j] = u[j]
    j = ist[I_J]
    _record(s, cfg, ist, t, out, w_off)
    if ist[I_J] > j:
        ist[I_AFP] = j


@njit(cache=True)
def final_sample(s):
    """Simulation._callback_final: the state at t = duration (no control applied after it)."""
    cfg = _i(s, CFG)
    ist = _i(s, IST)
    t = _f(s, TIME)[0]
    _faults(s, cfg, t)
    afp = ist[I_AFP]
    nu = cfg[C_NU]
    af = _f(s, AFORCE)
    ta = _f(s, T_AFORCE)
    if afp >= 0:
        for j in range(nu):
            ta[afp * nu + j] = af[j]
        ist[I_AFP] = -1
    j = ist[I_J]
    if j >= cfg[C_NMAX]:
        return
    _sensors(s, cfg, ist, ist[I_K])
    _reference(s, cfg, t)
    tw = _f(s, T_WRENCH)
    prev = max(j - 1, 0)
    w = np.empty(4)
    for c in range(4):
        w[c] = tw[4 * prev + c]
    _record(s, cfg, ist, t, w, 0)
    for c in range(nu):
        ta[j * nu + c] = af[c]


@njit(cache=True)
def no_observer(P, S, t, meas, u, diag_out, tel_out):
    pass


# ------------------------------------------------------------------------------------------
# The cfunc trampoline (one per controller/observer kernel pair and process)
# ------------------------------------------------------------------------------------------
_SLOT = np.zeros(SLOT_N, dtype=np.int64)
_SLOT_ADDR = address(_SLOT)
_CALLBACKS: dict[tuple[str, str], Any] = {}

# the cached callbacks find the slot table through this symbol (uav_mj._native)
_llvm.add_symbol(SLOT_SYMBOL, _SLOT_ADDR)

#: A cached callback module per controller/observer kernel pair: generated source, so that
#: numba can cache the cfunc (it caches functions defined in files, not closures).
_TEMPLATE = '''"""Generated by uav_mj.fastpath for {ctrl} + {obs}; safe to delete (rebuilt)."""
from numba import carray, cfunc, types

import uav_mj.fastpath as F
from uav_mj._native import ptr_i64, slot_symbol_address
from {ctrl} import step as ctrl_step
{obs_import}


@cfunc(types.void(types.voidptr, types.voidptr), cache=True)
def control_callback(m, d):
    s = carray(ptr_i64(slot_symbol_address()), (F.SLOT_N,))
    r = F.pre(s)
    if r & 1:
        t = F._f(s, F.TIME)[0]
        obs_step(F._f(s, F.OP), F._f(s, F.OS), t, F._f(s, F.MEAS), F._f(s, F.U), F._f(s, F.DIAG),
                 F._f(s, F.OTEL))
        F.after_observer(s)
    if r & 2:
        F.before_controller(s)
        ctrl_step(F._f(s, F.CP), F._f(s, F.CS), F._f(s, F.MEAS), F._f(s, F.REF), F._f(s, F.AUX),
                  F._f(s, F.OUT))
        F.after_controller(s)
'''


def callback_cache_dir() -> Path:
    """Where the generated callback modules live: ``$UAV_MJ_CACHE_DIR``, else
    ``$XDG_CACHE_HOME/uav_mj/callbacks`` (``~/.cache/uav_mj/callbacks``)."""
    env = os.environ.get("UAV_MJ_CACHE_DIR")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "uav_mj" / "callbacks"


_NOT_HASHED = {"numpy", "numba", "llvmlite", "mujoco", "scipy"}  # their versions are hashed


def _linked_files(modules: list[Any]) -> set[Path]:
    """Source files of ``modules`` and of every module their globals reach (imported modules,
    njit functions, classes, constants' modules), recursively; the standard library and the
    numeric packages (whose versions are hashed instead) are left out."""
    import sysconfig
    import types as pytypes

    stdlib = {Path(sysconfig.get_paths()[k]).resolve() for k in ("stdlib", "platstdlib")}
    seen: dict[str, Path] = {}
    todo = [m for m in modules if m is not None]
    while todo:
        mod = todo.pop()
        name = getattr(mod, "__name__", "")
        f = getattr(mod, "__file__", None)
        if name in seen or not f or name.partition(".")[0] in _NOT_HASHED:
            continue
        path = Path(f).resolve()
        if any(root in path.parents for root in stdlib) and "site-packages" not in path.parts:
            continue
        seen[name] = path
        for v in vars(mod).values():
            if isinstance(v, pytypes.ModuleType):
                todo.append(v)
                continue
            owner = getattr(getattr(v, "py_func", v), "__module__", None)
            if isinstance(owner, str) and owner in sys.modules and owner not in seen:
                todo.append(sys.modules[owner])
    return set(seen.values())


def _sources_digest(modules: list[Any]) -> str:
    """Hash of everything a cached callback's machine code depends on.

    numba's cache notices changes to a function's own file only; the callback links the
    compiled path, the kernels and whatever they call, so the source of every module they reach
    (:func:`_linked_files`: a researcher's kernel anywhere on ``sys.path`` and its helpers too)
    and the versions of numba, MuJoCo and Python name the generated file: any change gives a
    new file and a fresh compile.
    """
    import hashlib

    import numba

    h = hashlib.sha256()
    h.update(f"{numba.__version__} {mujoco.__version__} {sys.version}".encode())
    for f in sorted(_linked_files([sys.modules[__name__], *modules])):
        if f.exists():
            h.update(str(f).encode())
            h.update(f.read_bytes())
    return h.hexdigest()[:16]


def _cached_callback(ctrl_mod: Any, obs_mod: Any | None) -> Any:
    """The pair's callback from a generated module in :func:`callback_cache_dir` (numba
    loads it from its cache after the first process: ≈ 0.3 s instead of ≈ 2 s)."""
    import importlib.util

    digest = _sources_digest([ctrl_mod, obs_mod])
    obs_name = obs_mod.__name__ if obs_mod is not None else "none"
    stem = f"cb_{ctrl_mod.__name__}__{obs_name}".replace(".", "_") + f"_{digest}"
    folder = callback_cache_dir()
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{stem}.py"
    if not path.exists():
        obs_import = (f"from {obs_mod.__name__} import step as obs_step" if obs_mod is not None
                      else "from uav_mj.fastpath import no_observer as obs_step")
        text = _TEMPLATE.format(ctrl=ctrl_mod.__name__, obs=obs_name, obs_import=obs_import)
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(text)
        os.replace(tmp, path)  # atomic: campaign workers may write the same file at once
        for old in folder.glob(f"cb_{ctrl_mod.__name__}__{obs_name}".replace(".", "_") + "_*.py"):
            if old != path:  # sources changed since: the old module can never be used again
                old.unlink(missing_ok=True)
    if stem in sys.modules:
        return sys.modules[stem].control_callback
    spec = importlib.util.spec_from_file_location(stem, path)
    module = importlib.util.module_from_spec(spec)
    # registered before it runs: numba's cache names the defining module when it loads
    sys.modules[stem] = module
    try:
        spec.loader.exec_module(module)
    except BaseException:
        del sys.modules[stem]
        raise
    return module.control_callback


def _callback(ctrl_step: Any, obs_step: Any) -> Any:
    slot_addr = _SLOT_ADDR

    @cfunc(types.void(types.voidptr, types.voidptr))
    def control_callback(m, d):
        s = carray(ptr_i64(slot_addr), (SLOT_N,))
        r = pre(s)
        if r & 1:
            t = _f(s, TIME)[0]
            obs_step(_f(s, OP), _f(s, OS), t, _f(s, MEAS), _f(s, U), _f(s, DIAG), _f(s, OTEL))
            after_observer(s)
        if r & 2:
            before_controller(s)
            ctrl_step(_f(s, CP), _f(s, CS), _f(s, MEAS), _f(s, REF), _f(s, AUX), _f(s, OUT))
            after_controller(s)

    return control_callback


def _kernel_module(obj: Any) -> Any | None:
    return kernel_module(obj)


class KernelImportError(ImportError):
    """A class names a kernel module that cannot be imported, or one that is not its law."""


def _importable_kernel(obj: Any, what: str) -> Any | None:
    try:
        return kernel_module(obj)
    except KernelMismatchError as exc:
        raise KernelImportError(f"{what} {obj.name!r}: {exc}") from exc
    except Exception as exc:  # the kernel's own bug: reported, never half-used
        raise KernelImportError(
            f"{what} {obj.name!r} names the kernel {type(obj).kernel!r}, which cannot be "
            f"imported: {type(exc).__name__}: {exc}"
        ) from exc


def unavailable_reason(sim: Any) -> str | None:
    """Why ``sim`` cannot fly the compiled path (None: it can).

    Raises :class:`KernelImportError` when a class names a kernel that does not import. A MuJoCo
    whose struct layout the callback was not checked on is a reason too, and under
    ``sim.backend = "auto"`` it is said (one warning) rather than silently flown in Python.
    """
    problem = layout_problem(sim.data)
    if problem is not None:
        if sim.sc.sim.backend == "auto":
            warnings.warn(f"{problem}; flying the Python callback", RuntimeWarning,
                          stacklevel=3)
        return problem
    c = sim.controller
    if _importable_kernel(c, "controller") is None:
        return f"controller {c.name!r} has no compiled kernel (class attribute 'kernel')"
    if sim.observer is not None and _importable_kernel(sim.observer, "observer") is None:
        return f"observer {sim.observer.name!r} has no compiled kernel"
    if sim.params.nu > lay.NU_MAX:
        return f"{sim.params.nu} actuators; the compiled path handles up to {lay.NU_MAX}"
    n_tel = len(getattr(c, "telemetry_names", ()))
    if n_tel > lay.TEL_MAX - 4:
        return f"controller telemetry has {n_tel} values; the compiled path logs up to 28"
    return None


def _f64(n: int | tuple[int, ...]) -> np.ndarray:
    return np.zeros(n, dtype=np.float64)


class CompiledFlight:
    """Everything the compiled callback reads and writes for one :class:`Simulation`."""

    def __init__(self, sim: Any):
        reason = unavailable_reason(sim)
        if reason is not None:
            raise ConfigError(f"sim.backend = 'compiled' is not possible: {reason}",
                              source=sim.sc.source, key="sim.backend")
        self.sim = sim
        p, sc = sim.params, sim.sc
        nu = p.nu
        self.nu = nu
        self.ctrl_mod = _kernel_module(sim.controller)
        self.obs_mod = _kernel_module(sim.observer) if sim.observer is not None else None
        key = (self.ctrl_mod.__name__, self.obs_mod.__name__ if self.obs_mod else "")
        if key not in _CALLBACKS:
            try:
                cb = _cached_callback(self.ctrl_mod, self.obs_mod)
            except (OSError, ImportError) as exc:  # e.g. no writable cache folder
                warnings.warn(f"compiled callback not cached ({exc}); compiling it for this "
                              "process", RuntimeWarning, stacklevel=2)
                obs_step = self.obs_mod.step if self.obs_mod else no_observer
                cb = _callback(self.ctrl_mod.step, obs_step)
            _CALLBACKS[key] = (cb, ctypes.cast(
                cb.address, ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_void_p)))
        self.cfunc, self.fnptr = _CALLBACKS[key]
        # the two kernels Python calls itself, loaded now so no flight's wall time includes it
        sig = "(Array(int64, 1, 'C'),)"
        final_sample.compile(sig)
        _check_final.compile(sig)

        # --- faults
        fl = sim.faults
        self.frows, self.ffailed, self.fnom = fl.rows, fl.failed, fl.nom
        # --- environment
        env = sim.env
        drows = [s_.profile.row(float({"x": 0, "y": 1, "z": 2}[s_.axis]),
                                float(DIST_KIND[s_.kind])) for s_ in env.dist]
        self.drows = np.array(drows, dtype=float).ravel() if drows else _f64(ROW_N)
        self.envp = np.array([env.mass, *env.I, *env.D_lin, *env.D_quad, *env.D_ang, env._a,
                              env._b, *env.wind.mean_w], dtype=float)
        self.envs = _f64(3)
        self.gust_cap = 2 * GUST_BLOCK
        self.gustn = _f64(3 * self.gust_cap)
        # --- sensors
        ss = sim.sensors
        senp = _f64(SENP_N)
        senp[S_BIAS12:S_BIAS12 + 12] = ss._bias12
        senp[S_STD_ATT:S_STD_ATT + 3] = ss._std["attitude"]
        senp[S_BIAS_ATT:S_BIAS_ATT + 3] = ss._bias["attitude"]
        senp[S_EVERY12:S_EVERY12 + 12] = [ss._every[k] for k in ss._vec for _ in range(3)]
        senp[S_IDX12:S_IDX12 + 12] = ss._idx
        senp[S_QADR] = ss._qadr
        self.senp = senp
        self.noise_cap = 2 * NOISE_BLOCK
        self.noise = _f64(15 * self.noise_cap)
        self.scaled = _f64(12 * self.noise_cap)
        # --- reference
        rs = sim.reference.spec
        refp = _f64(REFP_N)
        refp[RP_POS:RP_POS + 3] = rs.pos_w
        refp[RP_YAW] = rs.yaw
        refp[RP_START:RP_START + 3] = rs.start_w
        refp[RP_START_YAW] = rs.start_yaw
        refp[RP_T0] = rs.t0
        refp[RP_CENTER:RP_CENTER + 3] = rs.center_w
        refp[RP_RADIUS], refp[RP_OMEGA], refp[RP_CLIMB] = rs.radius, rs.omega, rs.climb_rate
        refp[RP_SEG] = rs.segment_s
        refp[RP_TWO] = 2.0
        self.refp = refp
        self.refpts = (np.ascontiguousarray(sim.reference._pts, dtype=float).ravel()
                       if rs.kind == "waypoints" else _f64(4))
        self.ref = _f64(lay.REF_N)
        # --- allocator, controller, observer
        self.alloc = _f64(4 * nu + 4 + 3 * nu + 1 + 2 * nu + 4 * nu)
        self.aux = _f64(lay.AUX_N)
        self.out = _f64(lay.OUT_N)
        self.diag = _f64(2 * nu + 1)
        n_otel = len(sim.observer.telemetry_names) if sim.observer is not None else 0
        self.otel = _f64(max(n_otel, 1))
        self.fst = _f64(FST_N)
        self.fst[F_VEL_LIMIT] = _vel_limit()
        self.ist = np.zeros(IST_N, dtype=np.int64)
        # --- configuration
        cfg = np.zeros(CFG_N, dtype=np.int64)
        cfg[C_NU] = nu
        cfg[C_CTRL_DIV] = sim.ctrl_div
        cfg[C_OBS_DIV] = sim.obs_div if sim.observer is not None else 0
        cfg[C_NF] = len(fl.faults)
        cfg[C_ND] = len(env.dist)
        cfg[C_KNOW] = KNOW[sc.controller.knowledge]
        cfg[C_ROTOR] = p.kind == "rotor"
        cfg[C_WRENCH] = sim.controller.output == "wrench"
        cfg[C_NOISY] = ss.noisy
        cfg[C_UNIFORM] = ss._uniform
        cfg[C_EVERY_ATT] = ss._every["attitude"]
        cfg[C_ATT_ROT] = ss.noisy or any(ss._bias["attitude"])
        cfg[C_REC_FAULTS] = sim._rec_faults
        cfg[C_REC_WIND] = sim._rec_wind
        cfg[C_NTEL] = len(getattr(sim.controller, "telemetry_names", ()))
        cfg[C_NOTEL] = n_otel if sim._rec_obs_tel else 0
        cfg[C_NMAX] = len(sim.trace.arrays["t"])
        cfg[C_HAS_DRAG] = env.has_drag
        cfg[C_GUSTS] = env.has_drag and env.wind.gust_std > 0
        cfg[C_VERT] = env.wind.vertical_gusts
        cfg[C_ENV_ACTIVE] = env.active
        cfg[C_REF_KIND] = REF_KIND[rs.kind]
        cfg[C_NPTS] = len(self.refpts) // 4
        cfg[C_NOISE_CAP] = self.noise_cap
        cfg[C_GUST_CAP] = self.gust_cap
        bad = _bad_warnings()
        cfg[C_NWARN] = len(bad)
        cfg[C_WARN0:C_WARN0 + len(bad)] = bad
        self.cfg = cfg
        self._fill_slot()

    # ---------------------------------------------------------------------------------------
    def _fill_slot(self) -> None:
        sim = self.sim
        m, d = sim.model, sim.data
        A = sim.trace.arrays
        body = sim.body
        s = np.zeros(SLOT_N, dtype=np.int64)
        keep: list[np.ndarray] = []

        def put(i: int, a: np.ndarray) -> None:
            if a.dtype != np.float64:
                raise TypeError(f"slot {i}: expected float64, got {a.dtype}")
            keep.append(a)
            s[2 * i], s[2 * i + 1] = address(a), a.size

        put(SD, d.sensordata)
        put(CTRL, d.ctrl)
        put(QPOS, d.qpos)
        put(QVEL, d.qvel)
        xf, xm = d.xfrc_applied, d.xmat
        s[2 * XFRC], s[2 * XFRC + 1] = address(xf) + 8 * 6 * body, 6
        s[2 * XMAT], s[2 * XMAT + 1] = address(xm) + 8 * 9 * body, 9
        keep += [xf, xm]
        put(GAINPRM, m.actuator_gainprm)
        put(BIASPRM, m.actuator_biasprm)
        put(AFORCE, d.actuator_force)
        s[2 * TIME], s[2 * TIME + 1] = time_address(d), 1
        put(FROWS, self.frows)
        put(FGAIN, sim.faults.gain)
        put(FBIAS, sim.faults.bias)
        put(FFAILED, self.ffailed)
        put(FNOM, self.fnom)
        put(DROWS, self.drows)
        put(ENVP, self.envp)
        put(ENVS, self.envs)
        put(GUSTN, self.gustn)
        put(WIND, sim.env.wind_w)
        put(DISTF, sim.env.dist_force_w)
        put(DISTT, sim.env.dist_torque_w)
        put(SENP, self.senp)
        put(NOISE, self.noise)
        put(SCALED, self.scaled)
        put(MEAS, sim.sensors.buffer)
        put(REFP, self.refp)
        put(REFPTS, self.refpts)
        put(REF, self.ref)
        put(ALLOC, self.alloc)
        put(AUX, self.aux)
        put(OUT, self.out)
        put(DIAG, self.diag)
        put(OTEL, self.otel)
        put(U, sim._u)
        put(FST, self.fst)
        for i, name in (
            (T_T, "t"), (T_POS, "pos_w"), (T_QUAT, "quat_wxyz"), (T_QVEL, "_qvel"),
            (T_MEAS, "_meas"), (T_REFPOS, "ref_pos_w"), (T_REFVEL, "ref_vel_w"),
            (T_REFYAW, "ref_yaw"), (T_RPY, "desired_rpy"), (T_WRENCH, "wrench_cmd"),
            (T_THRUST, "thrust_cmd"), (T_FGAIN, "fault_gain"), (T_FBIAS, "fault_bias"),
            (T_WIND, "wind_w"), (T_CTEL, "ctrl_telemetry"), (T_EST, "est_gain"),
            (T_OTEL, "obs_telemetry"), (T_AFORCE, "actuator_force"),
        ):
            put(i, A[name])
        keep.append(self.cfg)
        s[2 * CFG], s[2 * CFG + 1] = address(self.cfg), self.cfg.size
        keep.append(self.ist)
        s[2 * IST], s[2 * IST + 1] = address(self.ist), self.ist.size
        fc = A["fault_class"]
        keep.append(fc)
        s[2 * T_CLASS], s[2 * T_CLASS + 1] = address(fc), fc.size
        wn = d.warning.number
        s[2 * WARN], s[2 * WARN + 1] = int(wn.ctypes.data), 2 * len(wn)
        self._slot, self._keep = s, keep

    # ---------------------------------------------------------------------------------------
    def reset(self) -> None:
        """After Simulation.reset: copy the Python components' initial state into the kernels."""
        sim = self.sim
        p = sim.params
        nu = self.nu
        self.ist[:] = 0
        self.ist[I_AFP] = -1
        self.fst[F_FLAG_T] = 0.0
        self.ffailed[:] = 0.0
        self.envs[:] = sim.env._gust
        # noise tables: empty; refilled before each chunk from the reset generators
        self._noise_filled = 0
        self._gust_filled = 0
        self.ist[I_NROW] = 0
        self.ist[I_GROW] = 0
        # allocator: PseudoInverseAllocator after reset
        al = sim.allocator
        A = self.alloc
        A[0:4 * nu] = al.P.ravel()
        A[4 * nu:4 * nu + 4] = al._Bb
        o = 4 * nu + 4
        A[o:o + nu] = al.u_min
        A[o + nu:o + 2 * nu] = al.u_max
        A[o + 2 * nu:o + 3 * nu] = al.active
        A[o + 3 * nu] = float(al._has_bias)
        o2 = o + 3 * nu + 1
        A[o2:o2 + nu] = al.gain
        A[o2 + nu:o2 + 2 * nu] = al.bias
        A[o2 + 2 * nu:] = np.asarray(p.B4, dtype=float).ravel()
        self.cP, S0 = self.ctrl_mod.pack(sim.controller)
        self.cS = np.array(S0, dtype=float)
        self.cP = np.ascontiguousarray(self.cP, dtype=float)
        self.out[:] = 0.0
        self.out[lay.O_RPY:lay.O_RPY + 3] = sim.controller.desired_rpy
        self.aux[:] = 0.0
        self.diag[:] = 0.0
        if self.obs_mod is not None:
            oP, oS = self.obs_mod.pack(sim.observer)
            self.oP = np.ascontiguousarray(oP, dtype=float)
            self.oS = np.array(oS, dtype=float)
        else:
            self.oP, self.oS = _f64(1), _f64(1)
        for i, a in ((CP, self.cP), (CS, self.cS), (OP, self.oP), (OS, self.oS)):
            self._keep.append(a)
            self._slot[2 * i], self._slot[2 * i + 1] = address(a), a.size

    def _refill(self, reads: int, gust_steps: int) -> None:
        """Keep enough pre-drawn noise for the next chunk: whole blocks, in the Python order."""
        ss, env = self.sim.sensors, self.sim.env
        if self.cfg[C_NOISY]:
            row = int(self.ist[I_NROW])
            left = self._noise_filled - row
            if left < reads:
                n, sc = self.noise.reshape(-1, 15), self.scaled.reshape(-1, 12)
                n[:left] = n[row:self._noise_filled]
                sc[:left] = sc[row:self._noise_filled]
                filled = left
                while filled < reads:
                    if filled + NOISE_BLOCK > self.noise_cap:
                        raise RuntimeError("noise table too small for one chunk")
                    blk = ss._rng.standard_normal((NOISE_BLOCK, 15))
                    n[filled:filled + NOISE_BLOCK] = blk
                    sc[filled:filled + NOISE_BLOCK] = ss._std12 * blk[:, :12]
                    filled += NOISE_BLOCK
                self._noise_filled = filled
                self.ist[I_NROW] = 0
        if self.cfg[C_GUSTS]:
            row = int(self.ist[I_GROW])
            left = self._gust_filled - row
            if left < gust_steps:
                g = self.gustn.reshape(-1, 3)
                g[:left] = g[row:self._gust_filled]
                filled = left
                while filled < gust_steps:
                    if filled + GUST_BLOCK > self.gust_cap:
                        raise RuntimeError("gust table too small for one chunk")
                    g[filled:filled + GUST_BLOCK] = env._rng.standard_normal((GUST_BLOCK, 3))
                    filled += GUST_BLOCK
                self._gust_filled = filled
                self.ist[I_GROW] = 0

    @property
    def chunk_limit(self) -> int:
        """Most physics steps one ``mj_step`` call may take without running out of noise."""
        div = min(self.sim.ctrl_div, self.sim.obs_div or self.sim.ctrl_div)
        return max(1, min(NOISE_BLOCK * div, GUST_BLOCK) - 2 * div)

    # ---------------------------------------------------------------------------------------
    def run(self, n: int, on_chunk: Callable[[int], None] | None, every: int) -> tuple[int, Any]:
        """Step ``n`` physics steps through the compiled callback.

        ``on_chunk(steps)`` is called every ``every`` steps (the video's frame interval, the
        progress bar's update); without it MuJoCo takes ``chunk_limit`` steps per call.
        Returns (steps done, divergence (reason, t) or None).
        """
        sim = self.sim
        m, d = sim.model, sim.data
        _SLOT[:] = self._slot
        div = min(sim.ctrl_div, sim.obs_div or sim.ctrl_div)
        # with a hook, chunks land on its interval; without one, as long as the noise allows
        chunk = _chunk(every, self.chunk_limit) if on_chunk is not None else self.chunk_limit
        steps = 0
        previous = mujoco.get_mjcb_control()
        if previous is not None:
            raise RuntimeError("another MuJoCo control callback is installed; one flight at a time")
        mujoco.set_mjcb_control(self.fnptr)
        try:
            while steps < n:
                c = min(chunk, n - steps)
                self._refill(c // div + 2, c + 1)
                mujoco.mj_step(m, d, c)
                steps += c
                if self.ist[I_FLAG]:
                    # the flag was raised in the callback of step k (I_K = k + 1 then): k steps
                    # were flown; MuJoCo's steps after it, to the end of this chunk, are not the
                    # flight (nothing ran, nothing was recorded)
                    return int(self.ist[I_K]) - 1, self._divergence()
                if on_chunk is not None:
                    self.sync()
                    on_chunk(steps)
            # warnings raised on the very last steps are seen by the final check
            flag = self._final_check()
            if flag is not None:
                return steps, flag
            self._refill(2, 1)
            final_sample(_SLOT)
        finally:
            mujoco.set_mjcb_control(None)
            self.sync()
        return steps, None

    def _final_check(self) -> tuple[str, float] | None:
        return None if _check_final(_SLOT) else self._divergence()

    def _divergence(self) -> tuple[str, float]:
        code = int(self.ist[I_FLAG])
        t = float(self.fst[F_FLAG_T])
        if code == FLAG_COMMAND:
            u = self.sim._u
            return (f"controller {self.sim.controller.name!r} returned a non-finite command {u}", t)
        if code % 16 == FLAG_WARNING:
            w = int(self.cfg[C_WARN0 + code // 16])
            return (f"MuJoCo warning {mujoco.mjtWarning(w).name} (instability)", t)
        if code == FLAG_NAN_VEL:
            return ("non-finite velocity", t)
        return (f"velocity beyond {self.fst[F_VEL_LIMIT]:g} (numerical blow-up)", t)

    def sync(self) -> None:
        """Mirror the kernels' state into the Python objects that readers look at."""
        sim = self.sim
        sim.trace.n = int(self.ist[I_J])
        sim._step = int(self.ist[I_K])
        sim._j = int(self.ist[I_J])
        if hasattr(self.ctrl_mod, "unpack"):
            # the kernel's state back into the Python controller (events, allocator mode, ...)
            self.ctrl_mod.unpack(sim.controller, self.cS, self.out)
        else:
            sim.controller.desired_rpy[:] = self.out[lay.O_RPY:lay.O_RPY + 3]
        if self.ist[I_HAS_DIAG]:
            from uav_mj.types import Diagnosis

            nu = self.nu
            sim._diag = Diagnosis(
                est_gain=self.diag[:nu].copy(),
                fault_class=self.diag[nu:2 * nu].astype(int),
                isolated=int(self.diag[2 * nu]),
            )
        if self.obs_mod is not None and hasattr(self.obs_mod, "events_from_state"):
            self.events = self.obs_mod.events_from_state(self.oP, self.oS, sim.observer)
        if self.obs_mod is not None and hasattr(self.obs_mod, "unpack"):
            # the kernel's state back into the Python bank (filters, decision, events), so that
            # sim.observer reads as after a Python flight and a Python step can continue it
            self.obs_mod.unpack(sim.observer, self.oP, self.oS)


def _chunk(every: int, limit: int) -> int:
    """Steps per ``mj_step`` call: ``every`` itself, or its largest divisor within ``limit``
    (the hook must see every multiple of ``every``)."""
    every = max(1, every)
    if every <= limit:
        return every
    k = -(-every // limit)
    while every % k:
        k += 1
    return every // k


def warm(sim: Any) -> bool:
    """Prepare the compiled callback for ``sim``'s kernels in this process (campaign workers
    call it once per controller/observer pair, so no flight pays the one-off compilation).
    Returns whether ``sim`` flies the compiled path."""
    if sim.backend != "compiled":
        return False
    if sim._fast is None:
        sim._fast = CompiledFlight(sim)
    return True


@njit(cache=True)
def _check_final(s):
    cfg = _i(s, CFG)
    ist = _i(s, IST)
    fst = _f(s, FST)
    if ist[I_FLAG] != 0:
        return False
    return _check_state(s, cfg, ist, fst, _f(s, TIME)[0])


def _bad_warnings() -> list[int]:
    return [int(w) for w in BAD_WARNINGS]


def _vel_limit() -> float:
    return float(VEL_LIMIT)
