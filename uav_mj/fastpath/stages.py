"""The stages of the compiled control callback, in the order MuJoCo's control hook runs them.

:func:`pre` (fault layer, environment, sensors at ticks), then the observer kernel,
:func:`after_observer`, :func:`before_controller` (reference, knowledge), the controller kernel,
:func:`after_controller` (allocation, non-finite check, ``data.ctrl``, recorder); and
:func:`final_sample`, :func:`_check_final` that Python calls after the last chunk. Each stage is
a thin adapter: it slices the slot and calls the component's own numba function.
"""

from __future__ import annotations

import numpy as np
from numba import carray, njit

from uav_mj._native import (
    ptr_i32,
)
from uav_mj.allocation import allocate_into, set_effectiveness_into, wrench_into
from uav_mj.control import layout as lay
from uav_mj.divergence import (
    COMMAND,
    check_state,
    command_finite,
)
from uav_mj.environment import apply_into, disturbance_into, gust_step
from uav_mj.fastpath.slot import (
    AFORCE,
    ALLOC,
    AUX,
    BIASPRM,
    C_CTRL_DIV,
    C_ENV_ACTIVE,
    C_GUSTS,
    C_KNOW,
    C_NF,
    C_NMAX,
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
    GAINPRM,
    GUSTN,
    I_AFP,
    I_FLAG,
    I_GROW,
    I_HAS_DIAG,
    I_J,
    I_K,
    I_NGUST,
    I_NREADS,
    I_NROW,
    IST,
    MEAS,
    NOISE,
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
    TIME,
    TTAB,
    WARN,
    WIND,
    XFRC,
    XMAT,
    U,
    _f,
    _i,
)
from uav_mj.faults import apply_rows
from uav_mj.references import sample_into
from uav_mj.sensors import read_into
from uav_mj.trace import T_AFORCE, T_WRENCH, column, record_into


@njit(cache=True)
def _faults(s, cfg, t):
    """FaultLayer.apply: the same function on the same arrays."""
    nf = cfg[C_NF]
    if nf == 0:
        return
    apply_rows(_f(s, FROWS), nf, _f(s, FNOM), _f(s, FGAIN), _f(s, FBIAS), _f(s, FFAILED),
               _f(s, GAINPRM), _f(s, BIASPRM), t)


@njit(cache=True, inline="always")
def _environment(s, cfg, ist, t):
    """Disturbances, gusts and drag into xfrc_applied: :func:`uav_mj.environment.gust_step`
    on this step's row of the pre-drawn gust noise, then :func:`~uav_mj.environment.apply_into`."""
    if cfg[C_ENV_ACTIVE] == 0:
        return
    e = _f(s, ENVP)
    g = _f(s, ENVS)
    if cfg[C_GUSTS]:
        r = ist[I_GROW]
        ist[I_GROW] = r + 1
        ist[I_NGUST] += 1
        gust_step(e, g, _f(s, GUSTN), r)
    apply_into(e, _f(s, DROWS), t, _f(s, XMAT), _f(s, QVEL), g, _f(s, XFRC), _f(s, WIND),
               _f(s, DISTF), _f(s, DISTT))


@njit(cache=True, inline="always")
def _channel_disturbance(s, cfg, t, out, o):
    """The oracle's channel disturbance into out[o:o+4]:
    :func:`uav_mj.environment.disturbance_into`."""
    disturbance_into(_f(s, ENVP), _f(s, DROWS), t, out, o)


@njit(cache=True, inline="always")
def _sensors(s, cfg, ist, step):
    """The sensors due at ``step`` into MEAS: :func:`uav_mj.sensors.read_into` on this read's
    row of the pre-drawn noise table."""
    row = 0
    if cfg[C_NOISY] != 0:
        row = ist[I_NROW]
        ist[I_NROW] = row + 1
        ist[I_NREADS] += 1
    read_into(_f(s, SENP), _f(s, SD), _f(s, NOISE), _f(s, SCALED), row, step, _f(s, MEAS))


@njit(cache=True, inline="always")
def _reference(s, cfg, t):
    """The reference at t into the REF buffer: :func:`uav_mj.references.sample_into`."""
    sample_into(_f(s, REFP), _f(s, REFPTS), t, _f(s, REF))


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
    """The state check of a control tick (:func:`uav_mj.divergence.check_state`); on a finding
    the flight is flagged at ``t``."""
    warn = carray(ptr_i32(s[2 * WARN]), (s[2 * WARN + 1],))
    # mjData.warning[] is (lastinfo, number) int32 pairs: a count every 2 int32
    code = check_state(warn, 2, cfg[C_WARN0:C_WARN0 + cfg[C_NWARN]], _f(s, QVEL),
                       fst[F_VEL_LIMIT])
    if code != 0:
        ist[I_FLAG] = code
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
        ta = column(_i(s, TTAB), T_AFORCE)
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
        for c in range(3):  # est_accel follows est_bias (zeros for a bank without one)
            aux[lay.A_EST_ACCEL + c] = dg[3 * nu + 1 + c]
    else:
        aux[lay.A_DIAG] = 0.0


@njit(cache=True, inline="always")
def _record(s, cfg, ist, t, wrench, w_off):
    """The next trace sample (:func:`uav_mj.trace.record_into`), if the trace has room."""
    j = ist[I_J]
    if j >= cfg[C_NMAX]:
        return
    ist[I_J] = j + 1
    nu = cfg[C_NU]
    out = _f(s, OUT)
    dg = _f(s, DIAG)
    record_into(_i(s, TTAB), j, t, _f(s, QPOS), _f(s, QVEL), _f(s, MEAS), _f(s, REF),
                out[lay.O_RPY:lay.O_RPY + 3], wrench[w_off:w_off + 4], _f(s, CTRL)[:nu],
                _f(s, FGAIN), _f(s, FBIAS), _f(s, WIND), out[lay.O_TEL:lay.O_TEL + cfg[C_NTEL]],
                dg[:nu], dg[nu:2 * nu], _f(s, OTEL)[:cfg[C_NOTEL]], cfg[C_REC_FAULTS] != 0,
                cfg[C_REC_WIND] != 0, ist[I_HAS_DIAG] != 0)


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
    if cfg[C_WRENCH]:
        if cfg[C_ROTOR]:
            # fault-aware allocation: the knowledge the scenario grants, and nothing more
            know = cfg[C_KNOW]
            if know == 1:
                set_effectiveness_into(A, nu, _f(s, FGAIN), 0, _f(s, FBIAS), 0, True)
            elif know == 3 and ist[I_HAS_DIAG]:
                # est_bias follows isolated in the diagnosis (zeros for a bank without one)
                set_effectiveness_into(A, nu, aux, lay.A_EST_GAIN, _f(s, DIAG), 2 * nu + 1, True)
        allocate_into(A, nu, out, u)
        w_off = lay.O_CMD
    else:
        for j in range(nu):
            u[j] = out[lay.O_CMD + j]
        # B u, kept in the spare tail of ``out`` so the recorder reads both cases alike
        w_off = lay.O_TEL + lay.TEL_MAX - 4
        wrench_into(A, nu, u, out, w_off)
    if not command_finite(u, nu):
        if ist[I_J] == 0:
            # the trace keeps the state the flight started from (Simulation._callback too);
            # data.ctrl, not the command, which never reached MuJoCo
            _record(s, cfg, ist, t, out, w_off)
        ist[I_FLAG] = COMMAND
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
    ta = column(_i(s, TTAB), T_AFORCE)
    if afp >= 0:
        for j in range(nu):
            ta[afp * nu + j] = af[j]
        ist[I_AFP] = -1
    j = ist[I_J]
    if j >= cfg[C_NMAX]:
        return
    _sensors(s, cfg, ist, ist[I_K])
    _reference(s, cfg, t)
    tw = column(_i(s, TTAB), T_WRENCH)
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



@njit(cache=True)
def _check_final(s):
    cfg = _i(s, CFG)
    ist = _i(s, IST)
    fst = _f(s, FST)
    if ist[I_FLAG] != 0:
        return False
    return _check_state(s, cfg, ist, fst, _f(s, TIME)[0])

