"""Sliding-mode building blocks, written once and shared by every SMC in this package.

One *channel* is a second-order system ``ẍ = f + b u + Δ`` (seed 002 eq. 12, seed 000 eq. 5)
with tracking error ``e = x − x_d``. Everything here works on one channel with plain Python
floats and :mod:`math` (a numpy call on a 3-vector costs about a microsecond; these run six times
per control step at 1 kHz):

* switching functions: :func:`sgn`, :func:`sat` (seed 002 eq. 29, seed 000 eq. 29),
  :func:`theta` (seed 000 eq. 30, odd version), selected by name with
  :func:`switching_function`;
* :func:`signed_pow`, the ``e^{q/p}`` of the papers for odd ``p, q``;
* :func:`nonsingular_power`, seed 002's non-singular switch ``h(e)`` (eqs. 26–27) and its slope;
* :class:`SlidingChannel`: the fast terminal surface ``s = ė + α e + β h(e)`` (seed 002 eq. 13 /
  26; seed 000 eq. 8 with δ, σ, n/m) and the "equivalent + reaching" law
  ``u = 1/(1 − ρ) · [(ẍ_d − f − (α + β h'(e)) ė − k s − (η + D + k_pow |s|^r) w(s)) / b − F w(s)]``
  with ``w`` the switching function. It is FTSMC's eq. 19 (η = 0, ρ = F = 0), RGFTSMC's eq. 12
  (k_pow = 0) and, with β = 0, the linear surface of RBF-SMC;
* :class:`NonsingularTerminalChannel`: the same law on the NFTSM surface
  ``s = e + |e|^{γ1} sgn(e)/α + |ė|^{γ2} sgn(ė)/β`` (NFTSMC);
* finite-time bounds: :func:`ftsmc_reaching_time` (seed 002 eq. 25),
  :func:`gftsm_settling_time` (seed 000 Lemma 1, eq. 14), :func:`exponential_reaching_time`;
* the cascade pieces every controller here shares (:class:`CascadeBase`): sensed state with
  Euler rates, the position-to-attitude conversion (seed 002 eq. 28 = corrected seed 000
  eqs. 37–39), the desired-attitude derivatives, the output limits.

Sign convention: every channel uses ``e = x − x_d`` (seed 002; seed 000's attitude). Seed 000's
position error ``E = P_r − P`` is ``−e``; its surface (eq. 34, odd powers) is then ``S = −s`` and
its closed loop ``Ṡ = −kS − η sgn S`` is the same as ``ṡ = −ks − η sgn s``: one law serves both.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import ClassVar

import numpy as np

from uav_mj.errors import ConfigError
from uav_mj.params import NominalParams
from uav_mj.types import Measurement, ReferenceSample

__all__ = [
    "SWITCHING_FUNCTIONS",
    "CascadeBase",
    "FilteredDerivative",
    "NonsingularTerminalChannel",
    "SlidingChannel",
    "check_positive",
    "check_range",
    "exponential_reaching_time",
    "ftsmc_reaching_time",
    "gftsm_settling_time",
    "nonsingular_gains",
    "nonsingular_power",
    "sat",
    "sgn",
    "signed_pow",
    "switching_function",
    "theta",
    "thrust_and_attitude",
    "triple",
    "wrap",
]

#: Names accepted by :func:`switching_function`.
SWITCHING_FUNCTIONS = ("sgn", "sat", "theta")


# --------------------------------------------------------------------------- switching functions


def sgn(s: float) -> float:
    """Sign function, sgn(0) = 0 (seed 002 eq. 19, seed 000 eq. 11)."""
    return 1.0 if s > 0.0 else (-1.0 if s < 0.0 else 0.0)


def sat(s: float, delta: float) -> float:
    """Saturation ``sat(s/δ)``: s/δ inside the boundary layer |s| ≤ δ, ±1 outside.

    Seed 002 eq. 29 (boundary layer δ), seed 000 eq. 29 (Δ). ``delta`` > 0.
    """
    x = s / delta
    return 1.0 if x > 1.0 else (-1.0 if x < -1.0 else x)


def theta(s: float, tau: float) -> float:
    """Seed 000's continuous switching function ``Θ(s) = s / (|s| + τ)`` (eq. 30), τ > 0.

    Eq. 30 prints ``|s| / (|s| + τ)``, which is never negative and cannot replace sgn; the odd
    version is meant (SPEC §4.2). Θ is odd, |Θ| < 1, smooth except for a kink at 0, and tends to
    sgn(s) as τ → 0.
    """
    return s / (abs(s) + tau)


def switching_function(name: str, width: float = 0.0, *, key: str = "switching") -> Callable[
    [float], float
]:
    """The switching function called ``name``: ``"sgn"``, ``"sat"`` (width = δ) or ``"theta"``
    (width = τ), as a one-argument callable ``w(s)``.

    Raises :class:`~uav_mj.errors.ConfigError` (naming ``key``) on an unknown name or a width
    ≤ 0 for ``sat``/``theta``.
    """
    if name == "sgn":
        return sgn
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
        inv = 1.0 / width

        def _sat(s: float) -> float:
            x = s * inv
            return 1.0 if x > 1.0 else (-1.0 if x < -1.0 else x)

        return _sat

    tau = float(width)

    def _theta(s: float) -> float:
        return s / (abs(s) + tau)

    return _theta


# --------------------------------------------------------------------------- powers and surfaces


def signed_pow(x: float, a: float) -> float:
    """``sign(x) |x|^a`` for a > 0: the papers' ``e^{q/p}`` (p, q odd) on real numbers.

    Seed 002 eq. 13 (``e^{q/p}``), seed 000 eq. 8 (``e^{n/m}``). Returns 0.0 at x = 0.
    """
    return x**a if x >= 0.0 else -((-x) ** a)


def nonsingular_gains(a: float, eps: float) -> tuple[float, float]:
    """``k3 = (2 − a) ε^{a−1}``, ``k4 = (a − 1) ε^{a−2}`` of seed 002 eq. 27 (a = q/p).

    With these, ``k3 e + k4 e² sgn e`` meets ``sign(e)|e|^a`` at |e| = ε with the same value and
    the same slope (``a ε^{a−1}``), so h is C¹.
    """
    return (2.0 - a) * eps ** (a - 1.0), (a - 1.0) * eps ** (a - 2.0)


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


class SlidingChannel:
    """One channel of the fast terminal sliding-mode laws of seeds 002 and 000.

    Surface (seed 002 eq. 13 with the non-singular h of eqs. 26–27; seed 000 eq. 8 with
    α = δ, β = σ, a = n/m)::

        s = ė + α e + β h(e),         ds/dt = ë + (α + β h'(e)) ė

    Law, for ``ë = f + b (1 − ρ) u + F-bounded bias·b + D-bounded disturbance − ẍ_d``::

        u = 1/(1 − ρ) · [ (ẍ_d − f − (α + β h'(e)) ė − k s − (η + D + k_pow |s|^r) w(s)) / b
                          − F w(s) ]

    so that, with w = sgn, ``ṡ = −k s − (η + k_pow |s|^r) sgn s`` + (disturbance − D sgn s) +
    b (bias − F sgn s): V = s²/2 decreases outside s = 0.

    * FTSMC (seed 002 eq. 19): ``k = k1``, ``k_pow = k2``, ``r = r``, ``η = 0``, D the bound
      |Δf + d| ≤ D, ρ = F = 0. The eq. 19 L term includes the factor q/p (SPEC §4.1).
    * RGFTSMC (seed 000 eq. 12): ``k = k``, ``η = η``, ``k_pow = 0``, the 1/(1 − ρ) division and
      the ``−α F sgn s`` bias compensation.
    * RBF-SMC: β = 0 (linear surface ``s = ė + c e``), f includes the network output.

    ``power`` = 1 (or β = 0) gives a linear surface and skips h. ``eps`` (> 0 when power < 1) is
    the half-width of the non-singular region. ``switching``/``width`` select w
    (:func:`switching_function`). After :meth:`law`, ``self.s`` holds the surface value.
    """

    __slots__ = ("alpha", "beta", "dterm", "eps", "eta", "k", "k3", "k4", "k_pow", "power", "r",
                 "s", "sw")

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
        self.sw = switching_function(switching, width, key=key)
        if self.beta != 0.0 and self.power != 1.0:
            if not self.eps > 0.0:
                raise ConfigError(
                    f"the non-singular switch needs epsilon > 0, got {eps!r}", key="epsilon"
                )
            self.k3, self.k4 = nonsingular_gains(self.power, self.eps)
        else:
            self.k3 = self.k4 = 0.0
        self.s = 0.0
        self.dterm = 0.0

    def surface(self, e: float, de: float) -> float:
        """``s`` (seed 002 eq. 26); stores it in ``self.s`` and ``(α + β h'(e)) ė`` in
        ``self.dterm`` (the surface-derivative term of eq. 17 / eq. 12)."""
        if self.k3 != 0.0 or self.k4 != 0.0:
            h, dh = nonsingular_power(e, self.power, self.eps, self.k3, self.k4)
        elif self.beta != 0.0:  # power == 1: linear term
            h, dh = e, 1.0
        else:
            h = dh = 0.0
        s = de + self.alpha * e + self.beta * h
        self.s = s
        self.dterm = (self.alpha + self.beta * dh) * de
        return s

    def reaching(self, s: float, D: float = 0.0) -> float:
        """Reaching term ``k s + (η + D + k_pow |s|^r) w(s)`` (seed 002 eq. 19, seed 000 eq. 11
        with the D of eq. 12)."""
        g = self.eta + D
        if self.k_pow != 0.0:
            g += self.k_pow * abs(s) ** self.r
        return self.k * s + g * self.sw(s)

    def law(
        self,
        e: float,
        de: float,
        acc_d: float,
        f: float,
        b: float,
        D: float = 0.0,
        rho: float = 0.0,
        F: float = 0.0,
    ) -> float:
        """Control ``u`` of one channel (see class docstring).

        ``e, de``: error and its rate; ``acc_d``: ẍ_d; ``f, b``: known drift and input gain;
        ``D``: disturbance bound (units of ẍ); ``rho``: known effectiveness loss (< 1); ``F``:
        bias bound (units of u, seed 000's α_j F_j).
        """
        s = self.surface(e, de)
        u = (acc_d - f - self.dterm - self.reaching(s, D)) / b
        if F != 0.0:
            u -= F * self.sw(s)
        if rho != 0.0:
            u /= 1.0 - rho
        return u


class NonsingularTerminalChannel(SlidingChannel):
    """Non-singular fast terminal sliding mode (NFTSM) channel.

    Surface (Yang & Yang, Int. J. Robust Nonlinear Control 21, 2011; Feng, Yu & Man,
    Automatica 38, 2002, in the "fast" form)::

        s = e + |e|^{γ1} sgn(e) / α + |ė|^{γ2} sgn(ė) / β,     1 < γ2 < 2,  γ1 > γ2,

        ds/dt = ė (1 + (γ1/α) |e|^{γ1−1}) + (γ2/β) |ė|^{γ2−1} ë.

    With ``ë = f + b u − ẍ_d + Δ`` the law of :meth:`SlidingChannel.law` takes as
    surface-derivative term ``(β/γ2) |ė|^{2−γ2} sgn(ė) (1 + (γ1/α)|e|^{γ1−1})``, which cancels
    the first part of ds/dt, so ``ṡ = (γ2/β) |ė|^{γ2−1} [Δ − k s − (η + D + k_pow|s|^r) w(s)]``.

    Singularity guard: the textbook derivation writes the equivalent control with
    ``ė / |ė|^{γ2−1}``, which is 0/0 at ė = 0; we evaluate ``|ė|^{2−γ2}`` directly (exponent
    2 − γ2 ∈ (0, 1)), which is 0 at ė = 0, and ``|e|^{γ1−1}`` has a positive exponent: no
    division by ė or e anywhere. At ė = 0, s ≠ 0 the law still gives ë = −(reaching) ≠ 0, so
    ė = 0 is not an attractor off the surface (Feng et al. 2002).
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

    def surface(self, e: float, de: float) -> float:
        """NFTSM surface; stores ``s`` and the surface-derivative term (class docstring)."""
        ae = abs(e)
        ade = abs(de)
        g1, g2 = self.gamma1, self.gamma2
        pe = ae ** (g1 - 1.0)  # |e|^{γ1−1}, γ1 > 1: finite at 0
        pde = ade ** (g2 - 1.0)  # |ė|^{γ2−1}, γ2 > 1: finite at 0
        s = e + self.inv_alpha * pe * e + self.inv_beta * pde * de
        self.s = s
        # (β/γ2) |ė|^{2−γ2} sgn ė (1 + (γ1/α)|e|^{γ1−1}); |ė|^{2−γ2} sgn ė = signed_pow(ė, 2−γ2)
        self.dterm = (self.beta / g2) * signed_pow(de, 2.0 - g2) * (1.0 + g1 * self.inv_alpha * pe)
        return s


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


class FilteredDerivative:
    """First-order filtered ("dirty") derivative ``s / (T s + 1)`` at a fixed period dt.

    Backward-Euler discretisation: ``y_k = (T y_{k−1} + x_k − x_{k−1}) / (T + dt)``. The first
    sample only initialises (y = 0), so a reference that starts away from zero gives no spike.
    """

    __slots__ = ("a", "b", "prev", "started", "y")

    def __init__(self, T: float, dt: float):
        self.a = T / (T + dt)
        self.b = 1.0 / (T + dt)
        self.prev = 0.0
        self.y = 0.0
        self.started = False

    def reset(self) -> None:
        self.prev = 0.0
        self.y = 0.0
        self.started = False

    def update(self, x: float) -> float:
        if self.started:
            self.y = self.a * self.y + self.b * (x - self.prev)
        else:
            self.started = True
        self.prev = x
        return self.y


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
    cy, sy = math.cos(yaw_d), math.sin(yaw_d)
    x = (ax * sy - ay * cy) / norm
    phi_d = math.asin(1.0 if x > 1.0 else (-1.0 if x < -1.0 else x))
    theta_d = math.atan((ax * cy + ay * sy) / az)
    return mass * norm, phi_d, theta_d, ax, ay, az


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


class CascadeBase:
    """What every cascade SMC here shares (seed 002 Fig. 5, seed 000 Fig. 2).

    Holds the nominal constants read once from :class:`NominalParams` as floats, and gives:

    * :meth:`state`: the sensed state as floats. The Euler-angle rates are computed from the
      gyro by the exact ZYX kinematics ``[φ̇, θ̇, ψ̇] = W(φ, θ) [p, q, r]`` (a few float
      operations), not by the papers' small-angle ``φ̇ ≈ p`` (seed 002 §3, SPEC §1): the
      surfaces are then built on the true error rates; the model terms keep the papers'
      small-angle form ``φ̈ ≈ ṗ = a1 θ̇ψ̇ + τx/Ixx``.
    * :meth:`attitude_command`: eq. 28 with the tilt and thrust-direction limits.
    * :meth:`attitude_reference`: φ_d, θ_d come from the position loop; their derivatives are
      either a first-order filtered derivative (``"filtered"``: rate = filtered difference of
      φ_d, acceleration = filtered difference of that rate, time constant ``deriv_tau``) or 0
      (``"zero"``). ψ_d and its derivatives come from the reference.
    * :meth:`clip_wrench`: the wrench clipped to what the actuators can give: Fz to
      ``[0, Σ_i max(B4[0,i] ctrl_max_i, B4[0,i] ctrl_min_i)]`` and each torque to its per-axis
      extremes over the actuator box (0.6375 N·m roll/pitch and 0.0994 N·m yaw on the Pixhawk
      quad). The coupling between thrust and torque limits is left to the allocator.
    """

    output: ClassVar[str] = "wrench"
    name: ClassVar[str]

    def _init_cascade(
        self,
        params: NominalParams,
        dt: float,
        max_tilt: float,
        attitude_derivative: str,
        deriv_tau: float,
        telemetry_names: tuple[str, ...],
    ) -> None:
        if not dt > 0.0:
            raise ConfigError(f"control period dt must be > 0, got {dt!r}", key="dt")
        if not 0.0 < max_tilt < 0.5 * math.pi:
            raise ConfigError(f"must lie in (0, π/2) rad, got {max_tilt!r}", key="max_tilt")
        if attitude_derivative not in ("filtered", "rate", "zero"):
            raise ConfigError(
                f"unknown attitude_derivative {attitude_derivative!r}; expected 'filtered', "
                "'rate' or 'zero'",
                key="attitude_derivative",
            )
        check_positive("deriv_tau", deriv_tau)
        self.params = params
        self.dt = float(dt)
        self.mass = float(params.mass)
        self.g = float(params.gravity)
        Ixx, Iyy, Izz = (float(v) for v in np.diag(params.inertia))
        self.Ixx, self.Iyy, self.Izz = Ixx, Iyy, Izz
        # seed 002 eq. 11 / seed 000 eq. 2 (J_r γ̇ = 0, SPEC §2.3)
        self.a1 = (Iyy - Izz) / Ixx
        self.a2 = (Izz - Ixx) / Iyy
        self.a3 = (Ixx - Iyy) / Izz
        self.tan_tilt = math.tan(max_tilt)
        # Thrust cannot point down; 10 % of g keeps eq. 28's division by U_z + g well away from 0.
        self.az_min = 0.1 * self.g
        B4 = np.asarray(params.B4, dtype=float)
        lo = np.minimum(B4 * params.ctrl_min, B4 * params.ctrl_max).sum(axis=1)
        hi = np.maximum(B4 * params.ctrl_min, B4 * params.ctrl_max).sum(axis=1)
        self.fz_max = float(hi[0])
        self.tau_lo = tuple(float(v) for v in lo[1:])
        self.tau_hi = tuple(float(v) for v in hi[1:])
        self.attitude_derivative = attitude_derivative
        self._dphi = FilteredDerivative(deriv_tau, dt)
        self._dtheta = FilteredDerivative(deriv_tau, dt)
        self._ddphi = FilteredDerivative(deriv_tau, dt)
        self._ddtheta = FilteredDerivative(deriv_tau, dt)
        self.telemetry_names = telemetry_names
        self.telemetry = np.zeros(len(telemetry_names))
        self.desired_rpy = np.zeros(3)

    def _reset_cascade(self) -> None:
        for d in (self._dphi, self._dtheta, self._ddphi, self._ddtheta):
            d.reset()
        self.telemetry[:] = 0.0
        self.desired_rpy[:] = 0.0

    @staticmethod
    def state(meas: Measurement) -> tuple[float, ...]:
        """``(x, y, z, vx, vy, vz, φ, θ, ψ, φ̇, θ̇, ψ̇, p, q, r)`` as floats (SI, world/body)."""
        x, y, z = meas.pos_w.tolist()
        vx, vy, vz = meas.vel_w.tolist()
        phi, th, psi = meas.euler_rpy.tolist()
        p, q, r = meas.omega_b.tolist()
        sf, cf = math.sin(phi), math.cos(phi)
        ct = math.cos(th)
        if abs(ct) < 1e-6:  # gimbal lock: W(φ, θ) is singular; never near it below max_tilt
            ct = math.copysign(1e-6, ct)
        tt = math.sin(th) / ct
        dphi = p + (sf * q + cf * r) * tt
        dth = cf * q - sf * r
        dpsi = (sf * q + cf * r) / ct
        return x, y, z, vx, vy, vz, phi, th, psi, dphi, dth, dpsi, p, q, r

    def attitude_command(
        self, ax: float, ay: float, az: float, yaw_d: float
    ) -> tuple[float, float, float, float, float, float]:
        """:func:`thrust_and_attitude` (seed 002 eq. 28) with this controller's limits."""
        return thrust_and_attitude(ax, ay, az, yaw_d, self.mass, self.tan_tilt, self.az_min)

    def attitude_reference(
        self, phi_d: float, theta_d: float, ref: ReferenceSample
    ) -> tuple[float, float, float, float, float, float]:
        """``(φ̇_d, θ̇_d, ψ̇_d, φ̈_d, θ̈_d, ψ̈_d)`` (see class docstring)."""
        if self.attitude_derivative == "filtered":
            dphi = self._dphi.update(phi_d)
            dth = self._dtheta.update(theta_d)
            ddphi = self._ddphi.update(dphi)
            ddth = self._ddtheta.update(dth)
        elif self.attitude_derivative == "rate":
            dphi = self._dphi.update(phi_d)
            dth = self._dtheta.update(theta_d)
            ddphi = ddth = 0.0
        else:
            dphi = dth = ddphi = ddth = 0.0
        return dphi, dth, float(ref.yaw_rate), ddphi, ddth, float(ref.yaw_acc)

    def clip_wrench(self, fz: float, tx: float, ty: float, tz: float) -> np.ndarray:
        """The clipped wrench ``[Fz, τx, τy, τz]`` as a new array (the caller may keep it)."""
        lo, hi = self.tau_lo, self.tau_hi
        fz = 0.0 if fz < 0.0 else (self.fz_max if fz > self.fz_max else fz)
        tx = lo[0] if tx < lo[0] else (hi[0] if tx > hi[0] else tx)
        ty = lo[1] if ty < lo[1] else (hi[1] if ty > hi[1] else ty)
        tz = lo[2] if tz < lo[2] else (hi[2] if tz > hi[2] else tz)
        return np.array((fz, tx, ty, tz))


def wrap(a: float) -> float:
    """Angle wrapped to [−π, π) (cheaper than atan2 for the yaw error)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi
