"""The compiled flight driver: :class:`CompiledFlight` fills the slot, flies chunks of
``mj_step`` with the compiled callback installed, refills the noise tables between chunks and
writes the kernels' state back into the Python objects.
"""

from __future__ import annotations

import ctypes
import warnings
from collections.abc import Callable
from typing import Any

import mujoco
import numpy as np

from uav_mj._native import (
    address,
    time_address,
)
from uav_mj.control import layout as lay
from uav_mj.divergence import (
    BAD_WARNING_IDS,
    VEL_LIMIT,
    describe,
)
from uav_mj.environment import GUST_BLOCK
from uav_mj.errors import ConfigError
from uav_mj.fastpath.codegen import (
    _cached_callback,
    _callback,
    _kernel_module,
    unavailable_reason,
)
from uav_mj.fastpath.slot import (
    _SLOT,
    AFORCE,
    ALLOC,
    AUX,
    BIASPRM,
    C_CTRL_DIV,
    C_ENV_ACTIVE,
    C_GUST_CAP,
    C_GUSTS,
    C_KNOW,
    C_NF,
    C_NMAX,
    C_NOISE_CAP,
    C_NOISY,
    C_NOTEL,
    C_NTEL,
    C_NU,
    C_NWARN,
    C_OBS_DIV,
    C_REC_FAULTS,
    C_REC_WIND,
    C_ROTOR,
    C_WARN0,
    C_WRENCH,
    CFG,
    CFG_N,
    CP,
    CS,
    CTRL,
    DIAG,
    DISTF,
    DISTT,
    DROWS,
    ENVP,
    ENVS,
    F_FLAG_T,
    F_VEL_LIMIT,
    FBIAS,
    FFAILED,
    FGAIN,
    FNOM,
    FROWS,
    FST,
    FST_N,
    GAINPRM,
    GUSTN,
    I_AFP,
    I_FLAG,
    I_GROW,
    I_HAS_DIAG,
    I_J,
    I_K,
    I_NROW,
    IST,
    IST_N,
    KNOW,
    MEAS,
    NOISE,
    NOISE_BLOCK,
    OP,
    OS,
    OTEL,
    OUT,
    QPOS,
    QVEL,
    REF,
    REFP,
    REFPTS,
    SCALED,
    SD,
    SENP,
    SLOT_N,
    TIME,
    TTAB,
    WARN,
    WIND,
    XFRC,
    XMAT,
    U,
)
from uav_mj.fastpath.stages import (
    _check_final,
    final_sample,
    no_observer,
)
from uav_mj.sensors import NOISE_COLS

_CALLBACKS: dict[tuple[str, str], Any] = {}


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
        self.gust_cap = 2 * GUST_BLOCK
        self.gustn = _f64(3 * self.gust_cap)
        # --- sensors
        ss = sim.sensors
        self.senp = ss.params
        self.noise_cap = 2 * NOISE_BLOCK
        self.noise = _f64(NOISE_COLS * self.noise_cap)
        self.scaled = _f64(12 * self.noise_cap)
        # --- reference
        self.refp, self.refpts = sim.reference.params, sim.reference.points
        self.ref = _f64(lay.REF_N)
        # --- allocator, controller, observer
        self.aux = _f64(lay.AUX_N)
        self.out = _f64(lay.OUT_N)
        self.diag = _f64(lay.diag_n(nu))  # est_gain, class, isolated, est_bias, est_accel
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
        cfg[C_KNOW] = KNOW[sc.controller.knowledge]
        cfg[C_ROTOR] = p.kind == "rotor"
        cfg[C_WRENCH] = sim.controller.output == "wrench"
        cfg[C_NOISY] = ss.noisy
        cfg[C_REC_FAULTS] = sim._rec_faults
        cfg[C_REC_WIND] = sim._rec_wind
        cfg[C_NTEL] = len(getattr(sim.controller, "telemetry_names", ()))
        cfg[C_NOTEL] = n_otel if sim._rec_obs_tel else 0
        cfg[C_NMAX] = len(sim.trace.arrays["t"])
        cfg[C_GUSTS] = env.has_gusts
        cfg[C_ENV_ACTIVE] = env.active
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
        put(DROWS, sim.env.rows)
        put(ENVP, sim.env.params)
        put(ENVS, sim.env.gust)  # the gust state itself (Environment.reset starts it)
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
        put(ALLOC, sim.allocator.state)  # the allocator itself (Simulation.reset resets it)
        put(AUX, self.aux)
        put(OUT, self.out)
        put(DIAG, self.diag)
        put(OTEL, self.otel)
        put(U, sim._u)
        put(FST, self.fst)
        keep.append(self.cfg)
        s[2 * CFG], s[2 * CFG + 1] = address(self.cfg), self.cfg.size
        keep.append(self.ist)
        s[2 * IST], s[2 * IST + 1] = address(self.ist), self.ist.size
        tt = sim.trace.table  # addresses of the trace's own arrays (kept alive by the trace)
        keep.append(tt)
        s[2 * TTAB], s[2 * TTAB + 1] = address(tt), tt.size
        wn = d.warning.number
        s[2 * WARN], s[2 * WARN + 1] = int(wn.ctypes.data), 2 * len(wn)
        self._slot, self._keep = s, keep

    # ---------------------------------------------------------------------------------------
    def reset(self) -> None:
        """After Simulation.reset: copy the Python components' initial state into the kernels."""
        sim = self.sim
        self.ist[:] = 0
        self.ist[I_AFP] = -1
        self.fst[F_FLAG_T] = 0.0
        self.ffailed[:] = 0.0
        # noise tables: empty; refilled before each chunk from the reset generators
        self._noise_filled = 0
        self._gust_filled = 0
        self.ist[I_NROW] = 0
        self.ist[I_GROW] = 0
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
                n, sc = self.noise.reshape(-1, NOISE_COLS), self.scaled.reshape(-1, 12)
                n[:left] = n[row:self._noise_filled]
                sc[:left] = sc[row:self._noise_filled]
                filled = left
                while filled < reads:
                    if filled + NOISE_BLOCK > self.noise_cap:
                        raise RuntimeError("noise table too small for one chunk")
                    blk, blk_scaled = ss.draw_block()
                    n[filled:filled + NOISE_BLOCK] = blk
                    sc[filled:filled + NOISE_BLOCK] = blk_scaled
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
                    g[filled:filled + GUST_BLOCK] = env.draw_gust_block()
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
        return describe(code, self.sim.controller.name, self.sim._u), float(self.fst[F_FLAG_T])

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
            # the kernel module's own reading of its output (the one its Python observer
            # returns), else the blocks every observer writes
            read = getattr(self.obs_mod, "diagnosis", None)
            if read is not None:
                sim._diag = read(self.oP, self.diag)
            else:
                from uav_mj.types import Diagnosis

                nu = self.nu
                sim._diag = Diagnosis(est_gain=self.diag[:nu].copy(),
                                      fault_class=self.diag[nu:2 * nu].astype(int),
                                      isolated=int(self.diag[2 * nu]))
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



def _bad_warnings() -> list[int]:
    return [int(w) for w in BAD_WARNING_IDS]


def _vel_limit() -> float:
    return float(VEL_LIMIT)
