"""Compiled (numba) building blocks of the sliding-mode kernels, mirroring :mod:`controllers.smc`.

Every ``@njit`` function here is the float-for-float twin of a piece of :mod:`controllers.smc`,
written in the same operation order so that the kernels equal the Python controllers bit for bit
(``tests/test_compiled_smc.py``):

* switching functions :func:`sgn`, :func:`sat`, :func:`theta` and :func:`switch`, the latter
  being what :func:`controllers.smc.switching_function` returns (its ``sat`` closure multiplies
  by a stored ``1/δ``; so does :func:`switch`, which is why the ``sat`` width slot holds 1/δ);
* :func:`signed_pow`, :func:`nonsingular_gains`, :func:`nonsingular_power`;
* :class:`~controllers.smc.SlidingChannel` as :func:`channel_surface`, :func:`channel_reaching`
  and :func:`channel_law`, on one channel block of ``P`` (table below); ``law`` returns
  ``(u, s)`` where the Python object stores ``s`` in ``self.s``;
* :class:`~controllers.smc.FilteredDerivative` as :func:`fd_update` on a 3-float block of ``S``;
* the :class:`~controllers.smc.CascadeBase` pieces: :func:`sensed_state` (``state``, Euler rates
  by the exact ZYX kinematics), :func:`thrust_and_attitude`, :func:`attitude_reference`,
  :func:`clip_wrench` (writes ``out[O_CMD:O_CMD + 4]`` instead of returning a new array) and
  :func:`wrap`.

Parameter block shared by the cascade kernels (``P[0:CASCADE_N]``, float64)::

    K_MASS      0   m, kg                     K_TAN_TILT 8   tan(max_tilt)
    K_G         1   g, m/s²                   K_AZ_MIN   9   0.1 g
    K_IXX..IZZ  2-4 diag(I), kg·m²            K_FZ_MAX  10   Fz clip
    K_A1..A3    5-7 (Iyy−Izz)/Ixx, …          K_TAU_LO  11-13, K_TAU_HI 14-16  torque clips
    K_DERIV    17   attitude_derivative: 0 "zero", 1 "rate", 2 "filtered"
    K_FD       18-25  (a, b) of the filters φ̇_d, θ̇_d, φ̈_d, θ̈_d (FilteredDerivative.a, .b)
    K_CH       26   six channel blocks x, y, z, φ, θ, ψ of CH_N floats each

Channel block (``CH_N`` = 12, offset ``K_CH + i·CH_N``): alpha, beta, power, eps, k, eta, k_pow,
r, k3, k4 (the SlidingChannel attributes of the same names), the switching code ``CH_SW``
(0 sgn, 1 sat, 2 theta) and its width ``CH_W`` (1/δ for sat, τ for theta, 0 for sgn).

State block (``S[0:CASCADE_S_N]``): the four filters φ̇_d, θ̇_d, φ̈_d, θ̈_d, each
``(prev, y, started)``; ``started`` is 0.0 or 1.0.

NFTSM channel block (``NT_N`` = 16, :class:`~controllers.smc.NonsingularTerminalChannel`, for
:func:`nt_surface` / :func:`nt_law`): the channel block above at the same offsets (so
:func:`channel_reaching` reads k, eta, k_pow, r and the switching function unchanged; alpha,
beta, power, eps, k3, k4 hold the object's attributes, the last four unused by the NFTSM surface)
followed by ``NT_GAMMA1``, ``NT_GAMMA2``, ``NT_INV_ALPHA``, ``NT_INV_BETA``. An NFTSM cascade
(:func:`pack_nt_cascade`, ``P[0:NT_CASCADE_N]``) has the constants ``P[0:K_CH]`` above and its six
channel blocks at ``K_CH + i·NT_N`` (``K_NT_X`` … ``K_NT_PSI``).

The Python-side helpers (:func:`pack_cascade`, :func:`pack_filters`) read everything from the
constructed Python object (not from its gains), so the kernel runs exactly what ``compute``
would run, and refuse what has no compiled counterpart or is not finite (:class:`ConfigError`).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from numba import njit

from controllers import smc
from uav_mj.control.layout import (
    M_EULER,
    M_OMEGA,
    M_POS,
    M_VEL,
    O_CMD,
    O_RPY,
    O_TEL,
    R_YAW_ACC,
    R_YAW_RATE,
)
from uav_mj.errors import ConfigError

# --- switching codes (CH_SW)
SW_SGN = 0.0
SW_SAT = 1.0
SW_THETA = 2.0

# --- attitude_derivative codes (K_DERIV)
DERIV_CODES = {"zero": 0.0, "rate": 1.0, "filtered": 2.0}
DERIV_RATE = 1.0
DERIV_FILTERED = 2.0

# --- channel block
CH_ALPHA = 0
CH_BETA = 1
CH_POWER = 2
CH_EPS = 3
CH_K = 4
CH_ETA = 5
CH_KPOW = 6
CH_R = 7
CH_K3 = 8
CH_K4 = 9
CH_SW = 10
CH_W = 11
CH_N = 12

# --- cascade parameter block
K_MASS = 0
K_G = 1
K_IXX = 2
K_IYY = 3
K_IZZ = 4
K_A1 = 5
K_A2 = 6
K_A3 = 7
K_TAN_TILT = 8
K_AZ_MIN = 9
K_FZ_MAX = 10
K_TAU_LO = 11
K_TAU_HI = 14
K_DERIV = 17
K_FD = 18
K_CH = 26
#: channel block offsets, order x, y, z, φ, θ, ψ
K_CX = K_CH
K_CY = K_CH + CH_N
K_CZ = K_CH + 2 * CH_N
K_CPHI = K_CH + 3 * CH_N
K_CTH = K_CH + 4 * CH_N
K_CPSI = K_CH + 5 * CH_N
CASCADE_N = K_CH + 6 * CH_N

# --- NFTSM channel block: the channel block (same offsets) + the NFTSM surface constants
NT_GAMMA1 = CH_N
NT_GAMMA2 = CH_N + 1
NT_INV_ALPHA = CH_N + 2
NT_INV_BETA = CH_N + 3
NT_N = CH_N + 4
#: NFTSM cascade: constants P[0:K_CH], then six NFTSM channel blocks x, y, z, φ, θ, ψ
K_NT_X = K_CH
K_NT_Y = K_CH + NT_N
K_NT_Z = K_CH + 2 * NT_N
K_NT_PHI = K_CH + 3 * NT_N
K_NT_TH = K_CH + 4 * NT_N
K_NT_PSI = K_CH + 5 * NT_N
NT_CASCADE_N = K_CH + 6 * NT_N

# --- filter state block
FD_PREV = 0
FD_Y = 1
FD_STARTED = 2
FD_N = 3
S_DPHI = 0
S_DTHETA = FD_N
S_DDPHI = 2 * FD_N
S_DDTHETA = 3 * FD_N
CASCADE_S_N = 4 * FD_N

_CH_NAMES = ("alpha", "beta", "power", "eps", "k", "eta", "k_pow", "r", "k3", "k4")
_AXES = ("x", "y", "z", "roll", "pitch", "yaw")


# --------------------------------------------------------------------------- switching functions


@njit(cache=True)
def sgn(s: float) -> float:
    return 1.0 if s > 0.0 else (-1.0 if s < 0.0 else 0.0)


@njit(cache=True)
def sat(s: float, delta: float) -> float:
    x = s / delta
    return 1.0 if x > 1.0 else (-1.0 if x < -1.0 else x)


@njit(cache=True)
def theta(s: float, tau: float) -> float:
    return s / (abs(s) + tau)


@njit(cache=True)
def switch(code: float, width: float, s: float) -> float:
    """The ``w(s)`` that :func:`controllers.smc.switching_function` builds; ``width`` is 1/δ for
    sat (the closure multiplies by its precomputed inverse, and ``s·(1/δ)`` can differ from
    ``s/δ`` in the last bit) and τ for theta."""
    if code == SW_SAT:
        x = s * width
        return 1.0 if x > 1.0 else (-1.0 if x < -1.0 else x)
    if code == SW_THETA:
        return s / (abs(s) + width)
    return sgn(s)


# --------------------------------------------------------------------------- powers and surfaces


@njit(cache=True)
def signed_pow(x: float, a: float) -> float:
    return x**a if x >= 0.0 else -((-x) ** a)


@njit(cache=True)
def nonsingular_gains(a: float, eps: float) -> tuple[float, float]:
    return (2.0 - a) * eps ** (a - 1.0), (a - 1.0) * eps ** (a - 2.0)


@njit(cache=True)
def nonsingular_power(e: float, a: float, eps: float, k3: float, k4: float) -> tuple[float, float]:
    ae = abs(e)
    if ae >= eps:
        p = ae ** (a - 1.0)
        return p * e, a * p
    return k3 * e + k4 * e * ae, k3 + 2.0 * k4 * ae


@njit(cache=True)
def channel_surface(P: np.ndarray, o: int, e: float, de: float) -> tuple[float, float]:
    """``(s, dterm)`` of :meth:`SlidingChannel.surface` for the channel block at ``o``."""
    k3 = P[o + CH_K3]
    k4 = P[o + CH_K4]
    beta = P[o + CH_BETA]
    if k3 != 0.0 or k4 != 0.0:
        h, dh = nonsingular_power(e, P[o + CH_POWER], P[o + CH_EPS], k3, k4)
    elif beta != 0.0:
        h = e
        dh = 1.0
    else:
        h = 0.0
        dh = 0.0
    alpha = P[o + CH_ALPHA]
    s = de + alpha * e + beta * h
    return s, (alpha + beta * dh) * de


@njit(cache=True)
def channel_reaching(P: np.ndarray, o: int, s: float, D: float) -> float:
    g = P[o + CH_ETA] + D
    k_pow = P[o + CH_KPOW]
    if k_pow != 0.0:
        g += k_pow * abs(s) ** P[o + CH_R]
    return P[o + CH_K] * s + g * switch(P[o + CH_SW], P[o + CH_W], s)


@njit(cache=True)
def channel_law(
    P: np.ndarray, o: int, e: float, de: float, acc_d: float, f: float, b: float, D: float,
    rho: float, F: float,
) -> tuple[float, float]:
    """``(u, s)`` of :meth:`SlidingChannel.law` (pass 0.0 for the defaults of D, rho, F)."""
    s, dterm = channel_surface(P, o, e, de)
    u = (acc_d - f - dterm - channel_reaching(P, o, s, D)) / b
    if F != 0.0:
        u -= F * switch(P[o + CH_SW], P[o + CH_W], s)
    if rho != 0.0:
        u /= 1.0 - rho
    return u, s


# --------------------------------------------------------------------------- cascade pieces


@njit(cache=True)
def fd_update(S: np.ndarray, o: int, a: float, b: float, x: float) -> float:
    """:meth:`FilteredDerivative.update` on the state block ``S[o:o + 3]``."""
    if S[o + FD_STARTED] != 0.0:
        S[o + FD_Y] = a * S[o + FD_Y] + b * (x - S[o + FD_PREV])
    else:
        S[o + FD_STARTED] = 1.0
    S[o + FD_PREV] = x
    return S[o + FD_Y]


@njit(cache=True)
def sensed_state(meas: np.ndarray) -> tuple[
    float, float, float, float, float, float, float, float, float, float, float, float, float,
    float, float,
]:
    """:meth:`CascadeBase.state`: ``(x, y, z, vx, vy, vz, φ, θ, ψ, φ̇, θ̇, ψ̇, p, q, r)``."""
    phi = meas[M_EULER]
    th = meas[M_EULER + 1]
    p = meas[M_OMEGA]
    q = meas[M_OMEGA + 1]
    r = meas[M_OMEGA + 2]
    sf = math.sin(phi)
    cf = math.cos(phi)
    ct = math.cos(th)
    if abs(ct) < 1e-6:
        ct = math.copysign(1e-6, ct)
    tt = math.sin(th) / ct
    dphi = p + (sf * q + cf * r) * tt
    dth = cf * q - sf * r
    dpsi = (sf * q + cf * r) / ct
    return (meas[M_POS], meas[M_POS + 1], meas[M_POS + 2], meas[M_VEL], meas[M_VEL + 1],
            meas[M_VEL + 2], phi, th, meas[M_EULER + 2], dphi, dth, dpsi, p, q, r)


@njit(cache=True)
def thrust_and_attitude(
    ax: float, ay: float, az: float, yaw_d: float, mass: float, tan_tilt: float, az_min: float
) -> tuple[float, float, float, float, float, float]:
    if az < az_min:
        az = az_min
    h2 = ax * ax + ay * ay
    hmax = az * tan_tilt
    if h2 > hmax * hmax:
        c = hmax / math.sqrt(h2)
        ax *= c
        ay *= c
        h2 = hmax * hmax
    norm = math.sqrt(h2 + az * az)
    cy = math.cos(yaw_d)
    sy = math.sin(yaw_d)
    x = (ax * sy - ay * cy) / norm
    phi_d = math.asin(1.0 if x > 1.0 else (-1.0 if x < -1.0 else x))
    theta_d = math.atan((ax * cy + ay * sy) / az)
    return mass * norm, phi_d, theta_d, ax, ay, az


@njit(cache=True)
def attitude_command(
    P: np.ndarray, ax: float, ay: float, az: float, yaw_d: float
) -> tuple[float, float, float, float, float, float]:
    return thrust_and_attitude(ax, ay, az, yaw_d, P[K_MASS], P[K_TAN_TILT], P[K_AZ_MIN])


@njit(cache=True)
def attitude_reference(
    P: np.ndarray, S: np.ndarray, phi_d: float, theta_d: float, ref: np.ndarray
) -> tuple[float, float, float, float, float, float]:
    """:meth:`CascadeBase.attitude_reference`: ``(φ̇_d, θ̇_d, ψ̇_d, φ̈_d, θ̈_d, ψ̈_d)``."""
    mode = P[K_DERIV]
    if mode == DERIV_FILTERED:
        dphi = fd_update(S, S_DPHI, P[K_FD], P[K_FD + 1], phi_d)
        dth = fd_update(S, S_DTHETA, P[K_FD + 2], P[K_FD + 3], theta_d)
        ddphi = fd_update(S, S_DDPHI, P[K_FD + 4], P[K_FD + 5], dphi)
        ddth = fd_update(S, S_DDTHETA, P[K_FD + 6], P[K_FD + 7], dth)
    elif mode == DERIV_RATE:
        dphi = fd_update(S, S_DPHI, P[K_FD], P[K_FD + 1], phi_d)
        dth = fd_update(S, S_DTHETA, P[K_FD + 2], P[K_FD + 3], theta_d)
        ddphi = 0.0
        ddth = 0.0
    else:
        dphi = 0.0
        dth = 0.0
        ddphi = 0.0
        ddth = 0.0
    return dphi, dth, ref[R_YAW_RATE], ddphi, ddth, ref[R_YAW_ACC]


@njit(cache=True)
def write_surfaces(out: np.ndarray, sx: float, sy: float, sz: float, sphi: float, sth: float,
                   spsi: float, phi_d: float, th_d: float, psi_d: float) -> None:
    """The six sliding variables (telemetry 0–5 of every SMC here) and the desired attitude."""
    out[O_TEL] = sx
    out[O_TEL + 1] = sy
    out[O_TEL + 2] = sz
    out[O_TEL + 3] = sphi
    out[O_TEL + 4] = sth
    out[O_TEL + 5] = spsi
    out[O_RPY] = phi_d
    out[O_RPY + 1] = th_d
    out[O_RPY + 2] = psi_d


@njit(cache=True)
def clip_wrench(P: np.ndarray, fz: float, tx: float, ty: float, tz: float,
                out: np.ndarray) -> None:
    """:meth:`CascadeBase.clip_wrench` into ``out[O_CMD:O_CMD + 4]``."""
    fz_max = P[K_FZ_MAX]
    lo0, lo1, lo2 = P[K_TAU_LO], P[K_TAU_LO + 1], P[K_TAU_LO + 2]
    hi0, hi1, hi2 = P[K_TAU_HI], P[K_TAU_HI + 1], P[K_TAU_HI + 2]
    out[O_CMD] = 0.0 if fz < 0.0 else (fz_max if fz > fz_max else fz)
    out[O_CMD + 1] = lo0 if tx < lo0 else (hi0 if tx > hi0 else tx)
    out[O_CMD + 2] = lo1 if ty < lo1 else (hi1 if ty > hi1 else ty)
    out[O_CMD + 3] = lo2 if tz < lo2 else (hi2 if tz > hi2 else tz)


@njit(cache=True)
def wrap(a: float) -> float:
    # numba's float % follows Python's (sign of the divisor), as smc.wrap relies on
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@njit(cache=True)
def pymax(a: float, b: float) -> float:
    """Python's ``max(a, b)`` (b only when strictly larger: same result with NaN and ±0)."""
    return b if b > a else a


@njit(cache=True)
def pymin(a: float, b: float) -> float:
    """Python's ``min(a, b)``."""
    return b if b < a else a


# --------------------------------------------------------------------------- NFTSM channel


@njit(cache=True)
def nt_surface(P: np.ndarray, o: int, e: float, de: float) -> tuple[float, float]:
    """``(s, dterm)`` of :meth:`NonsingularTerminalChannel.surface` for the NFTSM channel block
    at ``o`` (``β/γ2`` is divided at every call, as the Python method does)."""
    ae = abs(e)
    ade = abs(de)
    g1 = P[o + NT_GAMMA1]
    g2 = P[o + NT_GAMMA2]
    inv_alpha = P[o + NT_INV_ALPHA]
    pe = ae ** (g1 - 1.0)
    pde = ade ** (g2 - 1.0)
    s = e + inv_alpha * pe * e + P[o + NT_INV_BETA] * pde * de
    dterm = (P[o + CH_BETA] / g2) * signed_pow(de, 2.0 - g2) * (1.0 + g1 * inv_alpha * pe)
    return s, dterm


@njit(cache=True)
def nt_law(
    P: np.ndarray, o: int, e: float, de: float, acc_d: float, f: float, b: float, D: float,
    rho: float, F: float,
) -> tuple[float, float]:
    """``(u, s)`` of :meth:`SlidingChannel.law` on the NFTSM surface (the Python class inherits
    ``law`` and ``reaching`` and overrides ``surface`` only); 0.0 for the defaults of D, rho, F."""
    s, dterm = nt_surface(P, o, e, de)
    u = (acc_d - f - dterm - channel_reaching(P, o, s, D)) / b
    if F != 0.0:
        u -= F * switch(P[o + CH_SW], P[o + CH_W], s)
    if rho != 0.0:
        u /= 1.0 - rho
    return u, s


# --------------------------------------------------------------------------- packing (Python)


def put(P: np.ndarray, o: int, value: object, key: str) -> None:
    """``P[o] = float(value)``, refusing a non-finite value: the kernel would run on it without
    complaint (the Python checks do not cover every value the laws read)."""
    v = float(value)  # type: ignore[arg-type]
    if not math.isfinite(v):
        raise ConfigError(f"the compiled kernel needs a finite value, got {value!r}", key=key)
    P[o] = v


def switching_code(sw: Callable[[float], float], key: str) -> tuple[float, float]:
    """``(CH_SW, CH_W)`` of a function made by :func:`controllers.smc.switching_function`.

    Read from the function the channel really calls (its closure holds 1/δ or τ), not from the
    gains, so the kernel cannot drift from the object; anything else is refused.
    """
    if sw is smc.sgn:
        return SW_SGN, 0.0
    code = getattr(sw, "__code__", None)
    cells = getattr(sw, "__closure__", None)
    if getattr(sw, "__module__", None) == smc.__name__ and code is not None and cells:
        name, free = getattr(sw, "__name__", ""), code.co_freevars
        if name == "_sat" and free == ("inv",):
            return SW_SAT, float(cells[0].cell_contents)
        if name == "_theta" and free == ("tau",):
            return SW_THETA, float(cells[0].cell_contents)
    raise ConfigError(f"switching function {sw!r} has no compiled counterpart", key=key)


def pack_channel(ch: smc.SlidingChannel, P: np.ndarray, o: int, key: str) -> None:
    """One :class:`SlidingChannel` into the channel block at ``o`` (and a check that the
    compiled switching function gives the same values as the object's)."""
    if type(ch) is not smc.SlidingChannel:
        raise ConfigError(f"expected a SlidingChannel, got {type(ch).__name__}", key=key)
    for j, name in enumerate(_CH_NAMES):
        put(P, o + j, getattr(ch, name), f"{key}.{name}")
    code, width = switching_code(ch.sw, f"{key}.switching")
    put(P, o + CH_SW, code, f"{key}.switching")
    put(P, o + CH_W, width, f"{key}.switching")
    for s in (-3.0, -0.7, -1e-3, 0.0, 2e-4, 0.05, 0.4, 5.0):
        if switch(code, width, s) != ch.sw(s):
            raise ConfigError(f"compiled switching function differs at s = {s}", key=key)


def pack_cascade(ctrl: smc.CascadeBase, P: np.ndarray) -> None:
    """The :class:`CascadeBase` constants and the six channels into ``P[0:CASCADE_N]``."""
    pack_cascade_constants(ctrl, P)
    channels = ctrl.channels  # type: ignore[attr-defined]
    if len(channels) != 6:
        raise ConfigError(f"expected 6 channels, got {len(channels)}", key="channels")
    for i, ch in enumerate(channels):
        pack_channel(ch, P, K_CH + i * CH_N, f"channel {_AXES[i]}")


def pack_filters(ctrl: smc.CascadeBase, S: np.ndarray) -> None:
    """The controller's current filter state into ``S[0:CASCADE_S_N]`` (after ``reset()``:
    zeros, not started)."""
    for j, d in enumerate(_filters(ctrl)):
        o = j * FD_N
        S[o + FD_PREV] = d.prev
        S[o + FD_Y] = d.y
        S[o + FD_STARTED] = 1.0 if d.started else 0.0


def pack_cascade_constants(ctrl: smc.CascadeBase, P: np.ndarray) -> None:
    """The :class:`CascadeBase` constants (no channels) into ``P[0:K_CH]``: the first part of
    :func:`pack_cascade`, and all of it for cascades whose channels are not
    :class:`SlidingChannel` blocks."""
    mode = DERIV_CODES.get(ctrl.attitude_derivative)
    if mode is None:
        raise ConfigError(f"unknown attitude_derivative {ctrl.attitude_derivative!r}",
                          key="attitude_derivative")
    for o, name in ((K_MASS, "mass"), (K_G, "g"), (K_IXX, "Ixx"), (K_IYY, "Iyy"),
                    (K_IZZ, "Izz"), (K_A1, "a1"), (K_A2, "a2"), (K_A3, "a3"),
                    (K_TAN_TILT, "tan_tilt"), (K_AZ_MIN, "az_min"), (K_FZ_MAX, "fz_max")):
        put(P, o, getattr(ctrl, name), name)
    for j in range(3):
        put(P, K_TAU_LO + j, ctrl.tau_lo[j], "tau_lo")
        put(P, K_TAU_HI + j, ctrl.tau_hi[j], "tau_hi")
    put(P, K_DERIV, mode, "attitude_derivative")
    for j, d in enumerate(_filters(ctrl)):
        put(P, K_FD + 2 * j, d.a, "deriv_tau")
        put(P, K_FD + 2 * j + 1, d.b, "deriv_tau")


def pack_nt_channel(ch: smc.NonsingularTerminalChannel, P: np.ndarray, o: int,
                    key: str) -> None:
    """One :class:`NonsingularTerminalChannel` into the NFTSM channel block at ``o`` (and the
    same check of the switching function as :func:`pack_channel`)."""
    if type(ch) is not smc.NonsingularTerminalChannel:
        raise ConfigError(f"expected a NonsingularTerminalChannel, got {type(ch).__name__}",
                          key=key)
    for j, name in enumerate(_CH_NAMES):
        put(P, o + j, getattr(ch, name), f"{key}.{name}")
    for j, name in ((NT_GAMMA1, "gamma1"), (NT_GAMMA2, "gamma2"), (NT_INV_ALPHA, "inv_alpha"),
                    (NT_INV_BETA, "inv_beta")):
        put(P, o + j, getattr(ch, name), f"{key}.{name}")
    code, width = switching_code(ch.sw, f"{key}.switching")
    put(P, o + CH_SW, code, f"{key}.switching")
    put(P, o + CH_W, width, f"{key}.switching")
    for s in (-3.0, -0.7, -1e-3, 0.0, 2e-4, 0.05, 0.4, 5.0):
        if switch(code, width, s) != ch.sw(s):
            raise ConfigError(f"compiled switching function differs at s = {s}", key=key)


def pack_nt_cascade(ctrl: smc.CascadeBase, P: np.ndarray) -> None:
    """The :class:`CascadeBase` constants and six NFTSM channels into ``P[0:NT_CASCADE_N]``."""
    pack_cascade_constants(ctrl, P)
    channels = ctrl.channels  # type: ignore[attr-defined]
    if len(channels) != 6:
        raise ConfigError(f"expected 6 channels, got {len(channels)}", key="channels")
    for i, ch in enumerate(channels):
        pack_nt_channel(ch, P, K_CH + i * NT_N, f"channel {_AXES[i]}")


def unpack_filters(ctrl: smc.CascadeBase, S: np.ndarray) -> None:
    """``S[0:CASCADE_S_N]`` back into the controller's four filters (the inverse of
    :func:`pack_filters`)."""
    for j, d in enumerate(_filters(ctrl)):
        o = j * FD_N
        d.prev = float(S[o + FD_PREV])
        d.y = float(S[o + FD_Y])
        d.started = bool(S[o + FD_STARTED] != 0.0)


def _filters(ctrl: smc.CascadeBase) -> tuple[smc.FilteredDerivative, ...]:
    return ctrl._dphi, ctrl._dtheta, ctrl._ddphi, ctrl._ddtheta
