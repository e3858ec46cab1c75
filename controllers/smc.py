"""Sliding-mode building blocks, written once and shared by every SMC in this package.

One *channel* is a second-order system ``ẍ = f + b u + Δ`` (seed 002 eq. 12, seed 000 eq. 5)
with tracking error ``e = x − x_d``. The law is compiled (``@njit``): the four controllers
(:mod:`controllers.ftsmc`, :mod:`controllers.rgftsmc`, :mod:`controllers.nftsmc`,
:mod:`controllers.rbf_smc`) are :class:`~uav_mj.control.KernelController` classes whose ``step``
calls the functions below, on both the Python and the compiled callback. ``NUMBA_DISABLE_JIT=1``
runs them as plain Python, for a debugger.

* switching functions: :func:`sgn`, :func:`sat` (seed 002 eq. 29, seed 000 eq. 29),
  :func:`theta` (seed 000 eq. 30, odd version), and :func:`switch`, the one the laws call,
  selected by the code that :func:`switching_code` makes from a name;
* :func:`signed_pow`, the ``e^{q/p}`` of the papers for odd ``p, q``;
* :func:`nonsingular_power`, seed 002's non-singular switch ``h(e)`` (eqs. 26–27) and its slope;
* :func:`channel_law` (with :func:`channel_surface`, :func:`channel_reaching`): the fast
  terminal surface ``s = ė + α e + β h(e)`` (seed 002 eq. 13 / 26; seed 000 eq. 8 with δ, σ,
  n/m) and the "equivalent + reaching" law
  ``u = 1/(1 − ρ) · [(ẍ_d − f − (α + β h'(e)) ė − k s − (η + D + k_pow |s|^r) w(s)) / b − F w(s)]``
  with ``w`` the switching function. It is FTSMC's eq. 19 (η = 0, ρ = F = 0), RGFTSMC's eq. 12
  (k_pow = 0) and, with β = 0, the linear surface of RBF-SMC; its constants are one
  :class:`SlidingChannel` block of ``P``;
* :func:`nt_law` (with :func:`nt_surface`): the same law on the NFTSM surface
  ``s = e + |e|^{γ1} sgn(e)/α + |ė|^{γ2} sgn(ė)/β`` (NFTSMC), constants in a
  :class:`NonsingularTerminalChannel` block;
* finite-time bounds (analysis, plain Python; not part of any flying law):
  :func:`ftsmc_reaching_time` (seed 002 eq. 25), :func:`gftsm_settling_time` (seed 000 Lemma 1,
  eq. 14), :func:`exponential_reaching_time`;
* the cascade pieces every controller here shares (:class:`CascadeBase` and the ``@njit``
  :func:`sensed_state`, :func:`thrust_and_attitude`, :func:`attitude_reference`,
  :func:`clip_wrench`): sensed state with Euler rates, the position-to-attitude conversion
  (seed 002 eq. 28 = corrected seed 000 eqs. 37–39), the desired-attitude derivatives, the
  output limits.

Sign convention: every channel uses ``e = x − x_d`` (seed 002; seed 000's attitude). Seed 000's
position error ``E = P_r − P`` is ``−e``; its surface (eq. 34, odd powers) is then ``S = −s`` and
its closed loop ``Ṡ = −kS − η sgn S`` is the same as ``ṡ = −ks − η sgn s``: one law serves both.

Parameter block shared by the cascade kernels (``P[0:CASCADE_N]``, float64, written by
:meth:`CascadeBase.pack_cascade`)::

    K_MASS      0   m, kg                     K_TAN_TILT 8   tan(max_tilt)
    K_G         1   g, m/s²                   K_AZ_MIN   9   0.1 g
    K_IXX..IZZ  2-4 diag(I), kg·m²            K_FZ_MAX  10   Fz clip
    K_A1..A3    5-7 (Iyy−Izz)/Ixx, …          K_TAU_LO  11-13, K_TAU_HI 14-16  torque clips
    K_DERIV    17   attitude_derivative: 0 "zero", 1 "rate", 2 "filtered"
    K_FD       18-25  (a, b) of the filters φ̇_d, θ̇_d, φ̈_d, θ̈_d (:func:`fd_update`)
    K_CH       26   six channel blocks x, y, z, φ, θ, ψ of CH_N floats each

Channel block (``CH_N`` = 12, offset ``K_CH + i·CH_N``): alpha, beta, power, eps, k, eta, k_pow,
r, k3, k4 (the :class:`SlidingChannel` attributes of the same names), the switching code
``CH_SW`` (0 sgn, 1 sat, 2 theta) and its width ``CH_W`` (1/δ for sat, τ for theta, 0 for sgn).

State block (``S[0:CASCADE_S_N]``): the four filters φ̇_d, θ̇_d, φ̈_d, θ̈_d, each
``(prev, y, started)``; ``started`` is 0.0 or 1.0; all zeros after ``reset()``.

NFTSM channel block (``NT_N`` = 16, :class:`NonsingularTerminalChannel`, for :func:`nt_surface`
/ :func:`nt_law`): the channel block above at the same offsets (so :func:`channel_reaching`
reads k, eta, k_pow, r and the switching function unchanged; alpha, beta, power, eps, k3, k4 are
the record's attributes, the last four unused by the NFTSM surface) followed by ``NT_GAMMA1``,
``NT_GAMMA2``, ``NT_INV_ALPHA``, ``NT_INV_BETA``. An NFTSM cascade (``P[0:NT_CASCADE_N]``) has
the constants ``P[0:K_CH]`` above and its six channel blocks at ``K_CH + i·NT_N``
(``K_NT_X`` … ``K_NT_PSI``).

Every value packed goes through :func:`put`, which refuses a non-finite one
(:class:`~uav_mj.errors.ConfigError`): the kernel would run on it without complaint.
"""

from __future__ import annotations

import math
from typing import ClassVar

import numpy as np
from numba import njit

from uav_mj.control.kernel import KernelController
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

__all__ = [
    "SWITCHING_FUNCTIONS",
    "CascadeBase",
    "NonsingularTerminalChannel",
    "SlidingChannel",
    "channel_law",
    "channel_reaching",
    "channel_surface",
    "check_dob",
    "check_positive",
    "check_range",
    "dob_estimate",
    "dob_update",
    "exponential_reaching_time",
    "ftsmc_reaching_time",
    "gftsm_settling_time",
    "nonsingular_gains",
    "nonsingular_power",
    "nt_law",
    "nt_surface",
    "sat",
    "sgn",
    "signed_pow",
    "switch",
    "switching_code",
    "theta",
    "thrust_and_attitude",
    "tilt_acceleration",
    "triple",
    "wrap",
]

#: Names accepted by :func:`switching_code`.
SWITCHING_FUNCTIONS = ("sgn", "sat", "theta")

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
    """Sign function, sgn(0) = 0 (seed 002 eq. 19, seed 000 eq. 11)."""
    return 1.0 if s > 0.0 else (-1.0 if s < 0.0 else 0.0)


@njit(cache=True)
def sat(s: float, delta: float) -> float:
    """Saturation ``sat(s/δ)``: s/δ inside the boundary layer |s| ≤ δ, ±1 outside.

    Seed 002 eq. 29 (boundary layer δ), seed 000 eq. 29 (Δ). ``delta`` > 0. The laws call
    :func:`switch`, which multiplies by a stored 1/δ instead.
    """
    x = s / delta
    return 1.0 if x > 1.0 else (-1.0 if x < -1.0 else x)


@njit(cache=True)
def theta(s: float, tau: float) -> float:
    """Seed 000's continuous switching function ``Θ(s) = s / (|s| + τ)`` (eq. 30), τ > 0.

    Eq. 30 prints ``|s| / (|s| + τ)``, which is never negative and cannot replace sgn; the odd
    version is meant (SPEC §4.2). Θ is odd, |Θ| < 1, smooth except for a kink at 0, and tends to
    sgn(s) as τ → 0.
    """
    return s / (abs(s) + tau)


@njit(cache=True)
def switch(code: float, width: float, s: float) -> float:
    """The switching function ``w(s)`` of a channel: ``code`` SW_SGN (sgn), SW_SAT
    (``sat(s/δ)``, ``width`` = 1/δ) or SW_THETA (Θ, ``width`` = τ); see :func:`switching_code`.

    sat multiplies by the stored 1/δ rather than dividing by δ: ``s·(1/δ)`` can differ from
    ``s/δ`` in the last bit, and the multiplication is what the traces recorded before the law
    was compiled once used (the Python closure held ``1/δ``)."""
    if code == SW_SAT:
        x = s * width
        return 1.0 if x > 1.0 else (-1.0 if x < -1.0 else x)
    if code == SW_THETA:
        return s / (abs(s) + width)
    return sgn(s)


def switching_code(name: str, width: float = 0.0, *, key: str = "switching") -> tuple[
    float, float
]:
    """``(CH_SW, CH_W)`` of the switching function called ``name``: ``"sgn"``, ``"sat"``
    (width = δ, stored as 1/δ) or ``"theta"`` (width = τ), for :func:`switch`.

    Raises :class:`~uav_mj.errors.ConfigError` (naming ``key``) on an unknown name or a width
    ≤ 0 (or not finite) for ``sat``/``theta``.
    """
    if name == "sgn":
        return SW_SGN, 0.0
    if name not in ("sat", "theta"):
        raise ConfigError(
            f"unknown switching function {name!r}; expected one of "
            f"{', '.join(repr(n) for n in SWITCHING_FUNCTIONS)}",
            key=key,
        )
    if not (width > 0.0 and math.isfinite(width)):
        raise ConfigError(
            f"switching function {name!r} needs a width > 0 (boundary layer δ for 'sat', τ for "
            f"'theta'), got {width!r}",
            key=key,
        )
    if name == "sat":
        return SW_SAT, 1.0 / width
    return SW_THETA, float(width)


# --------------------------------------------------------------------------- powers and surfaces


@njit(cache=True)
def signed_pow(x: float, a: float) -> float:
    """``sign(x) |x|^a`` for a > 0: the papers' ``e^{q/p}`` (p, q odd) on real numbers.

    Seed 002 eq. 13 (``e^{q/p}``), seed 000 eq. 8 (``e^{n/m}``). Returns 0.0 at x = 0.
    """
    return x**a if x >= 0.0 else -((-x) ** a)


@njit(cache=True)
def nonsingular_gains(a: float, eps: float) -> tuple[float, float]:
    """``k3 = (2 − a) ε^{a−1}``, ``k4 = (a − 1) ε^{a−2}`` of seed 002 eq. 27 (a = q/p).

    With these, ``k3 e + k4 e² sgn e`` meets ``sign(e)|e|^a`` at |e| = ε with the same value and
    the same slope (``a ε^{a−1}``), so h is C¹.
    """
    return (2.0 - a) * eps ** (a - 1.0), (a - 1.0) * eps ** (a - 2.0)


@njit(cache=True)
def nonsingular_power(e: float, a: float, eps: float, k3: float, k4: float) -> tuple[float, float]:
    """Seed 002's non-singular switch ``h(e)`` (eqs. 26–27) and its slope ``h'(e)``.

    ``h = sign(e)|e|^a`` for |e| ≥ ε, ``k3 e + k4 e² sgn e`` for |e| < ε (a = q/p < 1), with
    ``k3, k4`` from :func:`nonsingular_gains`. The slope ``a |e|^{a−1}`` of the pure power is
    unbounded at e = 0 (the singularity of eq. 19's ``e^{q/p−1}``); here it is bounded by its
    value at e = 0, ``k3 = (2 − a) ε^{a−1}`` (k4 < 0 for a < 1).

    Departure: eq. 27 also selects the pure power when s̄ = ė + αe + βe^{q/p} = 0 exactly; that
    is an exact float equality (measure zero) and would make h discontinuous there, so h here
    depends on e alone. ``eps`` must be > 0.
    """
    ae = abs(e)
    if ae >= eps:
        p = ae ** (a - 1.0)
        return p * e, a * p
    return k3 * e + k4 * e * ae, k3 + 2.0 * k4 * ae


def put(P: np.ndarray, o: int, value: object, key: str) -> None:
    """``P[o] = float(value)``, refusing a non-finite value: the kernel would run on it without
    complaint (the gain checks do not cover every value the laws read, e.g. NaN bounds)."""
    v = float(value)  # type: ignore[arg-type]
    if not math.isfinite(v):
        raise ConfigError(f"the compiled kernel needs a finite value, got {value!r}", key=key)
    P[o] = v


class SlidingChannel:
    """The constants of one channel of the fast terminal sliding-mode laws of seeds 002 and 000
    (the law itself is :func:`channel_law`, on the block :meth:`block` writes).

    Surface (seed 002 eq. 13 with the non-singular h of eqs. 26–27; seed 000 eq. 8 with
    α = δ, β = σ, a = n/m)::

        s = ė + α e + β h(e),         ds/dt = ë + (α + β h'(e)) ė

    * FTSMC (seed 002 eq. 19): ``k = k1``, ``k_pow = k2``, ``r = r``, ``η = 0``, D the bound
      |Δf + d| ≤ D, ρ = F = 0. The eq. 19 L term includes the factor q/p (SPEC §4.1).
    * RGFTSMC (seed 000 eq. 12): ``k = k``, ``η = η``, ``k_pow = 0``, the 1/(1 − ρ) division and
      the ``−α F sgn s`` bias compensation.
    * RBF-SMC: β = 0 (linear surface ``s = ė + c e``), f includes the network output.

    ``power`` = 1 (or β = 0) gives a linear surface and skips h (k3 = k4 = 0). ``eps`` (> 0 when
    power < 1) is the half-width of the non-singular region. ``switching``/``width`` select w
    (:func:`switching_code`: ``sw``, ``w``). ``s``: the channel's last surface value, made
    current after a flight by the controller's ``unpack``.
    """

    __slots__ = ("alpha", "beta", "eps", "eta", "k", "k3", "k4", "k_pow", "power", "r", "s",
                 "sw", "w")

    def __init__(
        self,
        *,
        alpha: float,
        beta: float = 0.0,
        power: float = 1.0,
        eps: float = 0.0,
        k: float = 0.0,
        eta: float = 0.0,
        k_pow: float = 0.0,
        r: float = 0.5,
        switching: str = "sgn",
        width: float = 0.0,
        key: str = "switching",
    ):
        self.alpha = float(alpha)
        self.beta = float(beta)
        self.power = float(power)
        self.eps = float(eps)
        self.k = float(k)
        self.eta = float(eta)
        self.k_pow = float(k_pow)
        self.r = float(r)
        self.sw, self.w = switching_code(switching, width, key=key)
        if self.beta != 0.0 and self.power != 1.0:
            if not self.eps > 0.0:
                raise ConfigError(
                    f"the non-singular switch needs epsilon > 0, got {eps!r}", key="epsilon"
                )
            self.k3, self.k4 = nonsingular_gains(self.power, self.eps)
        else:
            self.k3 = self.k4 = 0.0
        self.s = 0.0

    def write(self, P: np.ndarray, o: int, key: str) -> None:
        """This channel into the channel block ``P[o:o + CH_N]``."""
        for j, name in enumerate(_CH_NAMES):
            put(P, o + j, getattr(self, name), f"{key}.{name}")
        put(P, o + CH_SW, self.sw, f"{key}.switching")
        put(P, o + CH_W, self.w, f"{key}.switching")

    def block(self) -> np.ndarray:
        """This channel alone as a block (offset 0), e.g. for ``channel_law(ch.block(), 0, …)``."""
        P = np.zeros(CH_N)
        self.write(P, 0, "channel")
        return P


class NonsingularTerminalChannel(SlidingChannel):
    """The constants of one non-singular fast terminal sliding mode (NFTSM) channel (the law is
    :func:`nt_law`, surface :func:`nt_surface`).

    Surface (Yang & Yang, Int. J. Robust Nonlinear Control 21, 2011; Feng, Yu & Man,
    Automatica 38, 2002, in the "fast" form)::

        s = e + |e|^{γ1} sgn(e) / α + |ė|^{γ2} sgn(ė) / β,     1 < γ2 < 2,  γ1 > γ2.

    ``inv_alpha`` = 1/α and ``inv_beta`` = 1/β are computed here once.
    """

    __slots__ = ("gamma1", "gamma2", "inv_alpha", "inv_beta")

    def __init__(
        self,
        *,
        alpha: float,
        beta: float,
        gamma1: float,
        gamma2: float,
        k: float = 0.0,
        eta: float = 0.0,
        k_pow: float = 0.0,
        r: float = 0.5,
        switching: str = "sgn",
        width: float = 0.0,
        key: str = "switching",
    ):
        super().__init__(alpha=alpha, k=k, eta=eta, k_pow=k_pow, r=r, switching=switching,
                         width=width, key=key)
        self.beta = float(beta)
        self.gamma1 = float(gamma1)
        self.gamma2 = float(gamma2)
        self.inv_alpha = 1.0 / self.alpha
        self.inv_beta = 1.0 / self.beta

    def write(self, P: np.ndarray, o: int, key: str) -> None:
        """This channel into the NFTSM channel block ``P[o:o + NT_N]``."""
        super().write(P, o, key)
        for j, name in ((NT_GAMMA1, "gamma1"), (NT_GAMMA2, "gamma2"),
                        (NT_INV_ALPHA, "inv_alpha"), (NT_INV_BETA, "inv_beta")):
            put(P, o + j, getattr(self, name), f"{key}.{name}")

    def block(self) -> np.ndarray:
        P = np.zeros(NT_N)
        self.write(P, 0, "channel")
        return P


@njit(cache=True)
def channel_surface(P: np.ndarray, o: int, e: float, de: float) -> tuple[float, float]:
    """``(s, dterm)`` of the channel block at ``o``: ``s`` (seed 002 eq. 26) and
    ``(α + β h'(e)) ė`` (the surface-derivative term of eq. 17 / seed 000 eq. 12)."""
    k3 = P[o + CH_K3]
    k4 = P[o + CH_K4]
    beta = P[o + CH_BETA]
    if k3 != 0.0 or k4 != 0.0:
        h, dh = nonsingular_power(e, P[o + CH_POWER], P[o + CH_EPS], k3, k4)
    elif beta != 0.0:  # power == 1: linear term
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
    """Reaching term ``k s + (η + D + k_pow |s|^r) w(s)`` (seed 002 eq. 19, seed 000 eq. 11
    with the D of eq. 12)."""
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
    """``(u, s)``: the control of one channel and its surface value.

    Law, for ``ë = f + b (1 − ρ) u + F-bounded bias·b + D-bounded disturbance − ẍ_d``::

        u = 1/(1 − ρ) · [ (ẍ_d − f − (α + β h'(e)) ė − k s − (η + D + k_pow |s|^r) w(s)) / b
                          − F w(s) ]

    so that, with w = sgn, ``ṡ = −k s − (η + k_pow |s|^r) sgn s`` + (disturbance − D sgn s) +
    b (bias − F sgn s): V = s²/2 decreases outside s = 0.

    ``e, de``: error and its rate; ``acc_d``: ẍ_d; ``f, b``: known drift and input gain;
    ``D``: disturbance bound (units of ẍ); ``rho``: known effectiveness loss (< 1); ``F``:
    bias bound (units of u, seed 000's α_j F_j). Pass 0.0 for no D, ρ, F.
    """
    s, dterm = channel_surface(P, o, e, de)
    u = (acc_d - f - dterm - channel_reaching(P, o, s, D)) / b
    if F != 0.0:
        u -= F * switch(P[o + CH_SW], P[o + CH_W], s)
    if rho != 0.0:
        u /= 1.0 - rho
    return u, s


@njit(cache=True)
def nt_surface(P: np.ndarray, o: int, e: float, de: float) -> tuple[float, float]:
    """``(s, dterm)`` of the NFTSM channel block at ``o`` (:class:`NonsingularTerminalChannel`)::

        s = e + |e|^{γ1} sgn(e)/α + |ė|^{γ2} sgn(ė)/β,
        ds/dt = ė (1 + (γ1/α) |e|^{γ1−1}) + (γ2/β) |ė|^{γ2−1} ë.

    With ``ë = f + b u − ẍ_d + Δ`` the law of :func:`channel_law` takes as surface-derivative
    term ``dterm = (β/γ2) |ė|^{2−γ2} sgn(ė) (1 + (γ1/α)|e|^{γ1−1})``, which cancels the first
    part of ds/dt, so ``ṡ = (γ2/β) |ė|^{γ2−1} [Δ − k s − (η + D + k_pow|s|^r) w(s)]``.

    Singularity guard: the textbook derivation writes the equivalent control with
    ``ė / |ė|^{γ2−1}``, which is 0/0 at ė = 0; we evaluate ``|ė|^{2−γ2}`` directly (exponent
    2 − γ2 ∈ (0, 1)), which is 0 at ė = 0, and ``|e|^{γ1−1}`` has a positive exponent: no
    division by ė or e anywhere. At ė = 0, s ≠ 0 the law still gives ë = −(reaching) ≠ 0, so
    ė = 0 is not an attractor off the surface (Feng et al. 2002). ``β/γ2`` is divided at every
    call (as the traces recorded before the law was compiled once did).
    """
    ae = abs(e)
    ade = abs(de)
    g1 = P[o + NT_GAMMA1]
    g2 = P[o + NT_GAMMA2]
    inv_alpha = P[o + NT_INV_ALPHA]
    pe = ae ** (g1 - 1.0)  # |e|^{γ1−1}, γ1 > 1: finite at 0
    pde = ade ** (g2 - 1.0)  # |ė|^{γ2−1}, γ2 > 1: finite at 0
    s = e + inv_alpha * pe * e + P[o + NT_INV_BETA] * pde * de
    # (β/γ2) |ė|^{2−γ2} sgn ė (1 + (γ1/α)|e|^{γ1−1}); |ė|^{2−γ2} sgn ė = signed_pow(ė, 2−γ2)
    dterm = (P[o + CH_BETA] / g2) * signed_pow(de, 2.0 - g2) * (1.0 + g1 * inv_alpha * pe)
    return s, dterm


@njit(cache=True)
def nt_law(
    P: np.ndarray, o: int, e: float, de: float, acc_d: float, f: float, b: float, D: float,
    rho: float, F: float,
) -> tuple[float, float]:
    """``(u, s)``: the law of :func:`channel_law` (same reaching term, D, ρ, F) on the NFTSM
    surface of :func:`nt_surface`; pass 0.0 for no D, ρ, F."""
    s, dterm = nt_surface(P, o, e, de)
    u = (acc_d - f - dterm - channel_reaching(P, o, s, D)) / b
    if F != 0.0:
        u -= F * switch(P[o + CH_SW], P[o + CH_W], s)
    if rho != 0.0:
        u /= 1.0 - rho
    return u, s


# --------------------------------------------------------------------------- finite-time bounds


def ftsmc_reaching_time(s0: float, k1: float, k2: float, r: float) -> float:
    """Seed 002 eq. 25: reaching-time bound of the FTSMC law (eq. 19) from s(0) = s0.

    ``t_r ≤ 1/(k1 (1 − a)) · ln((k1 V0^{1−a} + k2) / k2)``, ``a = (r + 1)/2``, ``V0 = s0²/2``.

    Eq. 24 gives ``V̇ ≤ −2 k1 V − 2^a k2 V^a``; the lemma cited (Zhu, Xia & Fu 2011, Lemma 3.4)
    then gives the same formula with ``2k1`` and ``2^a k2``. The paper's version with k1, k2 is
    larger (the bound decreases in both constants), hence still a valid, conservative bound.
    """
    a = 0.5 * (r + 1.0)
    V0 = 0.5 * s0 * s0
    return math.log((k1 * V0 ** (1.0 - a) + k2) / k2) / (k1 * (1.0 - a))


def gftsm_settling_time(W0: float, delta: float, sigma: float, m: float, n: float) -> float:
    """Seed 000 Lemma 1, eq. 14: if ``Ẇ + δ W + σ W^{n/m} ≤ 0`` then W reaches 0 within

    ``t_s ≤ m / (δ (m − n)) · ln((δ W0^{(m−n)/m} + σ) / σ)``.

    On the sliding surface ``s = ė + δ e + σ e^{n/m} = 0`` this applies to ``W = |e|``.
    """
    return m / (delta * (m - n)) * math.log((delta * W0 ** ((m - n) / m) + sigma) / sigma)


def exponential_reaching_time(s0: float, k: float, eta: float) -> float:
    """Reaching time of ``ṡ = −k s − η sgn s`` (seed 000 eq. 11) from s(0) = s0.

    ``d|s|/dt = −k|s| − η`` gives ``t_r = (1/k) ln(1 + k |s0| / η)`` exactly (k, η > 0); any
    extra dissipation (``|d| ≤ D`` with the D term) makes it an upper bound.
    """
    return math.log(1.0 + k * abs(s0) / eta) / k


# --------------------------------------------------------------------------- cascade pieces


@njit(cache=True)
def fd_update(S: np.ndarray, o: int, a: float, b: float, x: float) -> float:
    """First-order filtered ("dirty") derivative ``s / (T s + 1)`` at a fixed period dt, state
    ``S[o:o + 3]`` = (prev, y, started), ``a = T/(T + dt)``, ``b = 1/(T + dt)``.

    Backward-Euler discretisation: ``y_k = (T y_{k−1} + x_k − x_{k−1}) / (T + dt)``. The first
    sample only initialises (y = 0), so a reference that starts away from zero gives no spike.
    """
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
    """``(x, y, z, vx, vy, vz, φ, θ, ψ, φ̇, θ̇, ψ̇, p, q, r)`` (SI, world/body) from ``meas``.

    The Euler-angle rates are computed from the gyro by the exact ZYX kinematics
    ``[φ̇, θ̇, ψ̇] = W(φ, θ) [p, q, r]`` (a few float operations), not by the papers' small-angle
    ``φ̇ ≈ p`` (seed 002 §3, SPEC §1): the surfaces are then built on the true error rates; the
    model terms keep the papers' small-angle form ``φ̈ ≈ ṗ = a1 θ̇ψ̇ + τx/Ixx``.
    """
    phi = meas[M_EULER]
    th = meas[M_EULER + 1]
    p = meas[M_OMEGA]
    q = meas[M_OMEGA + 1]
    r = meas[M_OMEGA + 2]
    sf = math.sin(phi)
    cf = math.cos(phi)
    ct = math.cos(th)
    if abs(ct) < 1e-6:  # gimbal lock: W(φ, θ) is singular; never near it below max_tilt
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
    """Seed 002 eq. 28: total thrust and desired roll/pitch for a desired acceleration.

    ``ax = U_x``, ``ay = U_y`` (m/s², world) and ``az = U_z + g`` (m/s², the vertical specific
    force). Returns ``(U_F, φ_d, θ_d, ax, ay, az)`` with the limited demand::

        U_F = m sqrt(ax² + ay² + az²),  φ_d = asin(m/U_F (ax sψd − ay cψd)),
        θ_d = atan((ax cψd + ay sψd) / az).

    Seed 000's eqs. 37–39 (with eq. 37 read as ``u1 = m u1z / (cφd cθd)``, SPEC §4.2, and
    eq. 38's cos θ_d applied to both terms, ``φ_d = atan(cθ_d (sψd u1x − cψd u1y)/u1z)``, as the
    inversion of eq. 31 requires; eq. 38 prints it on the first term only) are algebraically the
    same map: with A = ax cψ + ay sψ, B = ax sψ − ay cψ, tan φ_d = B/√(A² + az²) both ways and
    m az/(cφ_d cθ_d) = m √(A² + B² + az²). One function serves both papers.

    Limits (ours, neither paper has them): ``az ≥ az_min`` (the thrust cannot pull down), and
    the horizontal demand is scaled down, direction kept, so that the total tilt
    ``atan(|a_h| / az)`` ≤ atan(tan_tilt); then |φ_d|, |θ_d| ≤ that tilt too.
    """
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
    """:func:`thrust_and_attitude` (seed 002 eq. 28) with this cascade's limits."""
    return thrust_and_attitude(ax, ay, az, yaw_d, P[K_MASS], P[K_TAN_TILT], P[K_AZ_MIN])


@njit(cache=True)
def attitude_reference(
    P: np.ndarray, S: np.ndarray, phi_d: float, theta_d: float, ref: np.ndarray
) -> tuple[float, float, float, float, float, float]:
    """``(φ̇_d, θ̇_d, ψ̇_d, φ̈_d, θ̈_d, ψ̈_d)``.

    φ_d, θ_d come from the position loop; their derivatives are either a first-order filtered
    derivative (``"filtered"``: rate = filtered difference of φ_d, acceleration = filtered
    difference of that rate, time constant ``deriv_tau``), the rate alone (``"rate"``, zero
    acceleration) or 0 (``"zero"``). ψ_d and its derivatives come from the reference.
    """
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
    """The wrench clipped to what the actuators can give, into ``out[O_CMD:O_CMD + 4]``: Fz to
    ``[0, Σ_i max(B4[0,i] ctrl_max_i, B4[0,i] ctrl_min_i)]`` and each torque to its per-axis
    extremes over the actuator box (0.6375 N·m roll/pitch and 0.0994 N·m yaw on the Pixhawk
    quad). The coupling between thrust and torque limits is left to the allocator."""
    fz_max = P[K_FZ_MAX]
    lo0, lo1, lo2 = P[K_TAU_LO], P[K_TAU_LO + 1], P[K_TAU_LO + 2]
    hi0, hi1, hi2 = P[K_TAU_HI], P[K_TAU_HI + 1], P[K_TAU_HI + 2]
    out[O_CMD] = 0.0 if fz < 0.0 else (fz_max if fz > fz_max else fz)
    out[O_CMD + 1] = lo0 if tx < lo0 else (hi0 if tx > hi0 else tx)
    out[O_CMD + 2] = lo1 if ty < lo1 else (hi1 if ty > hi1 else ty)
    out[O_CMD + 3] = lo2 if tz < lo2 else (hi2 if tz > hi2 else tz)


@njit(cache=True)
def wrap(a: float) -> float:
    """Angle wrapped to [−π, π) (cheaper than atan2 for the yaw error); numba's float ``%``
    follows Python's (sign of the divisor), which this relies on."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@njit(cache=True)
def pymax(a: float, b: float) -> float:
    """Python's ``max(a, b)`` (b only when strictly larger: same result with NaN and ±0)."""
    return b if b > a else a


@njit(cache=True)
def pymin(a: float, b: float) -> float:
    """Python's ``min(a, b)``."""
    return b if b < a else a


# --------------------------------------------------------------------------- position DOB
#
# Position disturbance observer (ours, an option of every cascade with a position loop: FTSMC,
# RGFTSMC, the PID and the backstepping SMC's outer loop; off by default). It is the linear
# disturbance observer of Chen, Ballance, Gawthrop & O'Reilly, "A nonlinear disturbance observer
# for robotic manipulators", IEEE Transactions on Industrial Electronics 47(4), 2000 (its
# observer with the linear choice p(v) = L v, a constant gain), on each world axis of the
# translational dynamics ``v̇ = a + d``: ``a`` is the acceleration the law *commanded*, after
# its tilt and thrust limits (the limited U of seed 002 eq. 28 plus the law's own model
# terms), ``d`` everything else (a thrust loss no diagnosis reports, the in-plane force of a
# tilted rotor pair, the lag of the attitude loop, drag the model lacks). With the auxiliary
# state ``z`` (3 floats per controller, ``S[o:o + 3]``)
#
#     d̂ = z + L v,    ż = −L (d̂ + a)    ⇒    d̂̇ = L (v̇ − a − d̂) = L (d − d̂),
#
# so d̂ follows a constant d with the time constant 1/L and no differentiation of the measured
# velocity; the law then asks for ``U − d̂``. Because ``a`` is the *commanded* acceleration, a
# steady state has d̂ = −a = d exactly and the law's own term U_law(e, ė) = 0: the position
# error goes to zero whatever d is made of (the DOB is integral action on the law's output,
# U = (1 + L/s) U_law − L v in Laplace terms). Anti-windup (ours): d̂ is clamped to ±``lim``
# per axis, and ``z`` is frozen on a step whose command hit a limit (tilt, minimum vertical
# force, thrust), so a saturated command does not charge the estimate with what the vehicle
# cannot do. ``L = 0`` never calls these functions: the laws fly as printed.


@njit(cache=True)
def _clamp(x: float, lim: float) -> float:
    return lim if x > lim else (-lim if x < -lim else x)


@njit(cache=True)
def dob_estimate(S: np.ndarray, o: int, L: float, lim: float, vx: float, vy: float,
                 vz: float) -> tuple[float, float, float]:
    """``d̂ = z + L v`` per world axis (m/s²), clamped to ±``lim``; the state at ``S[o:o+3]``."""
    return (_clamp(S[o] + L * vx, lim), _clamp(S[o + 1] + L * vy, lim),
            _clamp(S[o + 2] + L * vz, lim))


@njit(cache=True)
def dob_update(S: np.ndarray, o: int, L: float, lim: float, dt: float, vx: float, vy: float,
               vz: float, dx: float, dy: float, dz: float, ax: float, ay: float, az: float,
               frozen: bool) -> None:
    """One forward-Euler step of ``ż = −L (d̂ + a)`` after the control (``a``: the commanded
    world acceleration, m/s², after the limits; ``d̂`` this step's :func:`dob_estimate`); ``z``
    kept so that ``z + L v`` stays within ±``lim``; nothing while ``frozen`` (anti-windup)."""
    if frozen:
        return
    zx = S[o] - dt * L * (dx + ax)
    zy = S[o + 1] - dt * L * (dy + ay)
    zz = S[o + 2] - dt * L * (dz + az)
    S[o] = _clamp(zx + L * vx, lim) - L * vx
    S[o + 1] = _clamp(zy + L * vy, lim) - L * vy
    S[o + 2] = _clamp(zz + L * vz, lim) - L * vz


@njit(cache=True)
def tilt_acceleration(thrust: float, mass: float, grav: float, phi: float, theta: float,
                      psi: float) -> tuple[float, float, float]:
    """World acceleration ``(thrust/m) R(φ, θ, ψ) e_z − g e_z`` of a thrust along the body z
    axis of the ZYX attitude (φ, θ, ψ): what a commanded thrust and attitude ask for."""
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    k = thrust / mass
    return (k * (cf * st * cp + sf * sp), k * (cf * st * sp - sf * cp), k * cf * ct - grav)


def check_dob(bandwidth: float, limit: float, dt: float) -> None:
    """ConfigError unless ``0 ≤ bandwidth`` with ``bandwidth·dt < 1`` (forward Euler) and
    ``limit > 0``, all finite."""
    if not (math.isfinite(bandwidth) and bandwidth >= 0.0 and bandwidth * dt < 1.0):
        raise ConfigError(f"must be ≥ 0 and < 1/dt = {1.0 / dt:g} rad/s, got {bandwidth!r}",
                          key="controller.gains.disturbance_observer")
    if not (math.isfinite(limit) and limit > 0.0):
        raise ConfigError(f"must be > 0 (m/s²), got {limit!r}", key="controller.gains.dob_limit")


# --------------------------------------------------------------------------- gain checks (Python)


def triple(value: object, name: str) -> tuple[float, float, float]:
    """A gain given as one float (all three channels) or three floats (x, y, z or φ, θ, ψ)."""
    if isinstance(value, int | float):
        v = float(value)
        return v, v, v
    try:
        vals = tuple(float(x) for x in value)  # type: ignore[union-attr]
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"must be a number or 3 numbers, got {value!r}", key=name) from exc
    if len(vals) != 3:
        raise ConfigError(f"must be a number or 3 numbers, got {len(vals)}: {value!r}", key=name)
    return vals  # type: ignore[return-value]


def check_positive(name: str, value: object, *, allow_zero: bool = False) -> None:
    """ConfigError unless every entry of ``value`` is > 0 (≥ 0 with ``allow_zero``)."""
    for v in triple(value, name):
        if not math.isfinite(v) or v < 0.0 or (v == 0.0 and not allow_zero):
            raise ConfigError(
                f"must be {'≥' if allow_zero else '>'} 0, got {value!r}", key=name
            )


def check_range(name: str, value: object, lo: float, hi: float) -> None:
    """ConfigError unless every entry of ``value`` lies in the open interval (lo, hi)."""
    for v in triple(value, name):
        if not lo < v < hi:
            raise ConfigError(f"must lie in ({lo:g}, {hi:g}), got {value!r}", key=name)


# --------------------------------------------------------------------------- the cascade class


class CascadeBase(KernelController):
    """What every cascade SMC here shares (seed 002 Fig. 5, seed 000 Fig. 2).

    :meth:`_init_cascade` checks the common gains and reads the nominal constants once from
    :class:`~uav_mj.params.NominalParams` as floats (``mass``, ``gravity``, ``Ixx`` … ``a3``,
    ``tan_tilt``, ``az_min``, ``fz_max``, ``tau_lo``/``tau_hi``, the filter coefficients);
    :meth:`pack_cascade` writes them and the six :attr:`channels` into ``P``;
    :func:`unpack_surfaces` writes a step's surfaces, desired attitude and telemetry back. The
    law pieces are the ``@njit`` functions of this module (:func:`sensed_state`,
    :func:`attitude_command`, :func:`attitude_reference`, :func:`clip_wrench`).

    ``gains`` is the gains object (also ``g``, :class:`KernelController`'s name for it).
    """

    output: ClassVar[str] = "wrench"
    name: ClassVar[str]
    channels: tuple[SlidingChannel, ...]

    def _init_cascade(
        self,
        ctx,
        gains,
        dt: float,
        max_tilt: float,
        attitude_derivative: str,
        deriv_tau: float,
    ) -> None:
        if not dt > 0.0:
            raise ConfigError(f"control period dt must be > 0, got {dt!r}", key="dt")
        if not 0.0 < max_tilt < 0.5 * math.pi:
            raise ConfigError(f"must lie in (0, π/2) rad, got {max_tilt!r}", key="max_tilt")
        if attitude_derivative not in DERIV_CODES:
            raise ConfigError(
                f"unknown attitude_derivative {attitude_derivative!r}; expected 'filtered', "
                "'rate' or 'zero'",
                key="attitude_derivative",
            )
        check_positive("deriv_tau", deriv_tau)
        KernelController.__init__(self, ctx, gains)
        self.gains = gains
        params = ctx.params
        self.params = params
        self.dt = float(dt)
        self.mass = float(params.mass)
        self.gravity = float(params.gravity)
        Ixx, Iyy, Izz = (float(v) for v in np.diag(params.inertia))
        self.Ixx, self.Iyy, self.Izz = Ixx, Iyy, Izz
        # seed 002 eq. 11 / seed 000 eq. 2 (J_r γ̇ = 0, SPEC §2.3)
        self.a1 = (Iyy - Izz) / Ixx
        self.a2 = (Izz - Ixx) / Iyy
        self.a3 = (Ixx - Iyy) / Izz
        self.tan_tilt = math.tan(max_tilt)
        # Thrust cannot point down; 10 % of g keeps eq. 28's division by U_z + g well away from 0.
        self.az_min = 0.1 * self.gravity
        B4 = np.asarray(params.B4, dtype=float)
        lo = np.minimum(B4 * params.ctrl_min, B4 * params.ctrl_max).sum(axis=1)
        hi = np.maximum(B4 * params.ctrl_min, B4 * params.ctrl_max).sum(axis=1)
        self.fz_max = float(hi[0])
        self.tau_lo = tuple(float(v) for v in lo[1:])
        self.tau_hi = tuple(float(v) for v in hi[1:])
        self.attitude_derivative = attitude_derivative
        # the four filters φ̇_d, θ̇_d, φ̈_d, θ̈_d (fd_update) share T = deriv_tau
        T = float(deriv_tau)
        self.fd_ab = (T / (T + self.dt), 1.0 / (T + self.dt))

    def pack_cascade(self, P: np.ndarray, nftsm: bool = False) -> None:
        """The constants into ``P[0:K_CH]`` and the six channels after them (CH_N each, or NT_N
        with ``nftsm``: :class:`NonsingularTerminalChannel` blocks)."""
        for o, name in ((K_MASS, "mass"), (K_G, "gravity"), (K_IXX, "Ixx"), (K_IYY, "Iyy"),
                        (K_IZZ, "Izz"), (K_A1, "a1"), (K_A2, "a2"), (K_A3, "a3"),
                        (K_TAN_TILT, "tan_tilt"), (K_AZ_MIN, "az_min"), (K_FZ_MAX, "fz_max")):
            put(P, o, getattr(self, name), name)
        for j in range(3):
            put(P, K_TAU_LO + j, self.tau_lo[j], "tau_lo")
            put(P, K_TAU_HI + j, self.tau_hi[j], "tau_hi")
        put(P, K_DERIV, DERIV_CODES[self.attitude_derivative], "attitude_derivative")
        for j in range(4):
            put(P, K_FD + 2 * j, self.fd_ab[0], "deriv_tau")
            put(P, K_FD + 2 * j + 1, self.fd_ab[1], "deriv_tau")
        n = NT_N if nftsm else CH_N
        kind = NonsingularTerminalChannel if nftsm else SlidingChannel
        if len(self.channels) != 6:
            raise ConfigError(f"expected 6 channels, got {len(self.channels)}", key="channels")
        for i, ch in enumerate(self.channels):
            if type(ch) is not kind:
                raise ConfigError(f"expected a {kind.__name__}, got {type(ch).__name__}",
                                  key=f"channel {_AXES[i]}")
            ch.write(P, K_CH + i * n, f"channel {_AXES[i]}")


def unpack_surfaces(ctrl: CascadeBase, out: np.ndarray) -> None:
    """A step's outputs into the object: ``channel.s`` (telemetry 0–5), ``desired_rpy`` and
    ``telemetry`` (the part of every cascade's ``unpack`` that reads ``out``)."""
    for i, c in enumerate(ctrl.channels):
        c.s = float(out[O_TEL + i])
    ctrl.desired_rpy[:] = out[O_RPY:O_RPY + 3]
    ctrl.telemetry[:] = out[O_TEL:O_TEL + len(ctrl.telemetry)]
