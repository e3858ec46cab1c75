"""RGFTSMC: robust global fast terminal sliding-mode fault-tolerant control (seed 000 §3).

Zhang, Wu, Zheng, *Finite-time fault tolerant control of quadrotor UAV with actuator faults*,
Control Theory & Applications 40(7), 2023.

Fault model (eq. 1): ``U_j = u_j (1 − ρ_j) + α_j f_j`` on the four channels [thrust, τx, τy, τz].

* Attitude (eqs. 4–12, 20–28): ``s = ė + δ e + σ e^{n/m}``, reaching law ``ṡ = −k s − η sgn s``,
  ``u_θ = 1/(1 − ρ3) [(θ̈_d − f_θ − δ θ̇_e − σ (n/m) θ_e^{n/m−1} θ̇_e − D3 sgn s + ṡ1)/g_θ
  − α3 F3 sgn s]``, ``f_θ = (Iz − Ix)/Iy φ̇ψ̇ − K5 l/Iy θ̇``, ``g_θ = 1/Iy`` (J_r γ̇ = 0,
  SPEC §2.3); roll and yaw alike. This is :meth:`controllers.smc.SlidingChannel.law` with
  α = δ, β = σ, power n/m, k_pow = 0.
* Position (eqs. 31–39): seed 000 writes ``E = P_r − P``; we use ``e = P − P_r`` on every
  channel, for which the surface is ``s = −S`` and the same law results (see
  :mod:`controllers.smc`). Eq. 35 prints ``Ṡ = kS + η sgn S``; SPEC §4.2 reads it as the
  closed-loop ``Ṡ = −kS − η sgn S``, which is what eq. 36 achieves when the "+ṡ" it adds is
  ``+(kS + η sgn S)``: we implement that closed loop (reading eq. 35 as −kS − η sgn S *and*
  adding it with eq. 36's + sign would be unstable).
* Eq. 36 ``u1z = (z̈_d + … + K3/m ż + g − α1 f1 − d1 + ṡ_z)/(1 − ρ1)``, eq. 37 read as
  ``u1 = m u1z/(cos φ_d cos θ_d)`` (SPEC typo fix), eqs. 38–39 for φ_d, θ_d, with eq. 38's
  cos θ_d applied to both terms (the inversion of eq. 31 needs it; eq. 38 prints it on the
  first term only). These are exactly seed 002 eq. 28 (:func:`controllers.smc.thrust_and_attitude`),
  which we use. The fault division and the bias are applied to the total thrust:
  ``u1 = (m |a| − f1)/(1 − ρ1)``, identical to eq. 36–37 on z, and consistent with the fault
  acting on U1 for x and y too (the paper's eq. 32 leaves ρ1 out of x, y).
* Switching (eqs. 29–30): ``sgn`` → ``Θ(s) = s/(|s| + τ)`` (odd version, SPEC §4.2) or
  ``sat(s/Δ)``, in both loops (the paper replaces sgn by Θ in the position reaching law too).
* Singularity (ours): the σ (n/m) e^{n/m−1} ė term of eq. 12 is unbounded at e = 0 (the paper
  does not treat it). We reuse seed 002's non-singular switch (eqs. 26–27) with a small
  ``epsilon`` (1e-3), which changes the surface only for |e| < ε.
* Drag: f terms use ``ctx.params.drag_linear`` (+ ``drag_quadratic`` |v| v) per world axis
  for K1..K3 (exact for a level body; the physics applies it in body axes) and
  ``drag_angular`` as the paper's K4 l, K5 l, K6 (torque per unit rate, N·m·s/rad).

The law is written once, in :func:`step` (a :class:`~uav_mj.control.KernelController`): the
Python and the compiled callback both run it. :func:`reaching_time` is an analysis function
(the closed-form reaching times of eq. 11 with each switching function), not part of the law.

``P`` (float64, ``P_N``)::

    0 .. CASCADE_N-1     cascade block of controllers.smc (constants, 6 channel blocks)
    G_KNOW               knowledge: 0 none, 1 oracle, 2 bounds, 3 estimated
    G_CHF                1.0 on a wrench airframe (channel faults: ρ, f act per channel)
    G_RHO_MAX            gains.rho_max
    G_NU                 actuator count nu (≤ NU_MAX)
    G_F0 .. +3           bounds.F (zeros for knowledge "none")
    G_D0 .. +3           bounds.D (zeros for knowledge "none")
    G_KL, G_KQ, G_KW     drag_linear, drag_quadratic, drag_angular (3 each)
    G_B4 .. +4·NU_MAX    B4, row-major with row stride NU_MAX (first nu columns used)
    G_DOB, G_DOB_LIM     position DOB bandwidth L (0: off) and clamp, m/s² (ours)
    G_DT                 control period, s

``S`` (float64, ``S_N`` = 15): the four desired-attitude filters of :mod:`controllers.smc`,
then ``S_DOB`` (3), the state ``z`` of the position disturbance observer
(``disturbance_observer`` > 0; ``controllers/smc.py``, "position DOB": Chen et al., IEEE TIE
2000; not in the paper; it needs no knowledge and reads no diagnosis).
``out``: ``O_CMD..O_CMD+3`` the clipped wrench, ``O_RPY`` desired_rpy, ``O_TEL..O_TEL+9``
telemetry ``s_x … s_yaw, rho_z, rho_roll, rho_pitch, rho_yaw``. The fault truth (oracle) and
the diagnosis (estimated) are read from ``aux`` (:mod:`uav_mj.control.layout`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numba import njit

from controllers.smc import (
    CASCADE_N,
    CASCADE_S_N,
    K_A1,
    K_A2,
    K_A3,
    K_CPHI,
    K_CPSI,
    K_CTH,
    K_CX,
    K_CY,
    K_CZ,
    K_FZ_MAX,
    K_G,
    K_IXX,
    K_IYY,
    K_IZZ,
    K_MASS,
    CascadeBase,
    SlidingChannel,
    attitude_command,
    attitude_reference,
    channel_law,
    check_dob,
    check_positive,
    clip_wrench,
    dob_estimate,
    dob_update,
    put,
    pymax,
    pymin,
    sensed_state,
    switching_code,
    triple,
    unpack_surfaces,
    wrap,
    write_surfaces,
)
from uav_mj.config import rng
from uav_mj.control.controller import ControllerContext
from uav_mj.control.layout import (
    A_DIAG,
    A_EST_ACCEL,
    A_EST_GAIN,
    A_OR_BIAS,
    A_OR_DIST,
    A_OR_GAIN,
    NU_MAX,
    O_TEL,
    R_ACC,
    R_POS,
    R_VEL,
    R_YAW,
)
from uav_mj.errors import ConfigError

Gain = float | tuple[float, float, float]


@dataclass(frozen=True)
class RGFTSMCGains:
    """Gains of :class:`RGFTSMC`; defaults = seed 000 Table 2 (the row printed "n_i = 0.10" is
    the η_i, SPEC §4.2).

    Each ``*_pos`` gain is one float for x, y, z or three (x, y, z); each ``*_att`` gain one
    float or three (roll, pitch, yaw). The exponent pair is shared per group. Table 2's attitude
    gains assume large torques: on I = 1.25 kg·m² the 1 m step needs ≈ 100 N·m per axis; for the
    Pixhawk quad use e.g. delta_att = 8, sigma_att = 6, k_att = 15 (README).
    """

    # --- position channels x, y, z (s in m/s, u in m/s²)
    #: 1/s, δ_{x,y,z} (eq. 34)
    delta_pos: Gain = field(default=1.0, metadata=rng(gt=0))
    #: m^(1−n/m)/s, σ_{x,y,z}
    sigma_pos: Gain = field(default=1.0, metadata=rng(gt=0))
    #: exponent n/m, m > n positive odd (eq. 34)
    m_pos: int = field(default=15, metadata=rng(gt=0, odd=True))
    n_pos: int = field(default=13, metadata=rng(gt=0, odd=True))
    #: 1/s, k_{x,y,z} (eq. 35)
    k_pos: Gain = field(default=5.0, metadata=rng(gt=0))
    #: m/s², η_{x,y,z}
    eta_pos: Gain = field(default=0.10, metadata=rng(ge=0))
    #: m, non-singular region of σ (n/m) e^{n/m−1} (ours, seed 002 eq. 27)
    epsilon_pos: float = field(default=1e-3, metadata=rng(gt=0))
    # --- attitude channels φ, θ, ψ (s in rad/s, u in N·m)
    #: 1/s, δ_{φ,θ,ψ} (eq. 8)
    delta_att: Gain = field(default=15.0, metadata=rng(gt=0))
    #: rad^(1−n/m)/s, σ_{φ,θ,ψ}
    sigma_att: Gain = field(default=13.0, metadata=rng(gt=0))
    m_att: int = field(default=15, metadata=rng(gt=0, odd=True))
    n_att: int = field(default=13, metadata=rng(gt=0, odd=True))
    #: 1/s, k_{1,2,3} (eq. 11)
    k_att: Gain = field(default=60.0, metadata=rng(gt=0))
    #: rad/s², η_{1,2,3}
    eta_att: Gain = field(default=0.10, metadata=rng(ge=0))
    #: rad
    epsilon_att: float = field(default=1e-3, metadata=rng(gt=0))
    # --- switching
    #: "theta" (eq. 30, odd), "sat" (eq. 29) or "sgn" (eq. 11)
    switching: Literal["theta", "sat", "sgn"] = "theta"
    #: position loop; "" = same as ``switching`` (the paper's sat variant changes the attitude
    #: loop only: set switching = "sat", switching_pos = "theta" for that)
    switching_pos: Literal["", "theta", "sat", "sgn"] = ""
    #: Θ width τ (Table 2), in units of s
    tau: float = field(default=0.015, metadata=rng(gt=0))
    #: sat boundary layer Δ (seed 000 §4), in units of s
    Delta: float = field(default=0.2, metadata=rng(gt=0))
    # --- limits and references (ours)
    #: the ρ used in 1/(1 − ρ) is clipped to [0, rho_max]
    rho_max: float = field(default=0.9, metadata=rng(ge=0, lt=1))
    #: rad
    max_tilt: float = field(default=math.radians(35.0), metadata=rng(gt=0, lt=math.pi / 2))
    #: φ̇_d, θ̇_d, φ̈_d, θ̈_d: "zero", "rate" or "filtered" (README)
    attitude_derivative: Literal["zero", "rate", "filtered"] = "zero"
    #: s
    deriv_tau: float = field(default=0.02, metadata=rng(gt=0))
    #: rad/s, bandwidth L of the position disturbance observer (ours, not in the paper:
    #: ``controllers/smc.py``, "position DOB"); it holds the position after a loss that no
    #: diagnosis reports (knowledge "none"). 0 (default): off, eqs. 34–39 as printed
    disturbance_observer: float = field(default=0.0, metadata=rng(ge=0, doc="rad/s, 0 = off"))
    #: m/s², clamp of the disturbance estimate per world axis (anti-windup)
    dob_limit: float = field(default=3.0, metadata=rng(gt=0, doc="m/s², per axis"))


def reaching_time(
    s0: float, b: float, k: float, eta: float, switching: str = "theta", width: float = 0.015
) -> float:
    """Time for the reaching law ``ṡ = −k s − η w(s)`` (seed 000 eq. 11 with sgn replaced by w,
    eqs. 29–30) to bring |s| from |s0| down to ``b`` ≥ 0; 0 if |s0| ≤ b. Exact, closed form:

    * ``"sgn"``: ``(1/k) ln((k|s0| + η)/(k b + η))`` (b = 0: eq. 11's finite reaching time);
    * ``"theta"`` (Θ = s/(|s| + τ), width = τ): with ``c = kτ + η``,
      ``(τ/c) ln(|s0|/b) + η/(c k) · ln((k|s0| + c)/(k b + c))`` (partial fractions of
      ``(s + τ)/(s (k s + c))``); infinite for b = 0: Θ is linear near 0, so s only decays
      exponentially inside |s| ≲ τ — with Θ the surface is reached to a band, not exactly;
    * ``"sat"`` (width = Δ): ``(1/k) ln((k|s0| + η)/(k max(b, Δ) + η))`` outside the layer, then
      ``ln(min(|s0|, Δ)/b)/(k + η/Δ)`` inside it.

    Any extra dissipation (the D, F terms of eq. 12 against a smaller true disturbance) makes it
    an upper bound; k > 0, η ≥ 0.
    """
    a = abs(s0)
    if a <= b:
        return 0.0
    if switching == "sgn":
        return math.log((k * a + eta) / (k * b + eta)) / k
    if b <= 0.0:
        return math.inf
    if switching == "theta":
        c = k * width + eta
        return width / c * math.log(a / b) + eta / (c * k) * math.log((k * a + c) / (k * b + c))
    if switching == "sat":
        t = 0.0
        if a > width:
            s1 = max(b, width)
            t += math.log((k * a + eta) / (k * s1 + eta)) / k
            a = s1
        if a > b:
            t += math.log(a / b) / (k + eta / width)
        return t
    raise ConfigError(f"unknown switching function {switching!r}; expected theta, sat or sgn",
                      key="switching")


def _check_exponent(m: int, n: int, key: str) -> float:
    if int(m) != m or int(n) != n or not 0 < n < m:
        raise ConfigError(
            f"m, n must be integers with 0 < n < m (seed 000 eq. 8), got m={m!r}, n={n!r}",
            key=key,
        )
    return n / m


class RGFTSMC(CascadeBase):
    """Seed 000 RGFTSMC cascade; ``compute`` returns ``[Fz, τx, τy, τz]`` (N, N·m, body).

    What each ``ctx.knowledge`` mode reads (channel order [z/thrust, roll, pitch, yaw]):

    * ``"oracle"``: ``ctx.oracle(t) -> (gain (nu,), bias (nu,), dist (4,))`` every step.
      Channel bias ``f = B4 @ bias`` (N, N·m), channel disturbance ``d = dist`` (m/s², rad/s²).
      Wrench airframe (actuators = channels): ``ρ_j = 1 − gain_j``; thrust: ``f1`` and ``d1``
      compensated exactly as eq. 36 does; attitude: eq. 12's ``α_j F_j`` and ``D_j`` are
      ``max(|f_j(t)|, bounds.F_j)`` and ``max(|d_j(t)|, bounds.D_j)``. Rotor airframe: the
      simulation's fault-aware allocator realises the wrench with the true rotor gains and
      biases, so here ``ρ = 0``, ``f1 = 0`` and ``F = bounds.F``; ``d1`` exact, ``D`` as above.
    * ``"bounds"``: ``ρ = 0``; ``F = ctx.bounds.F``, ``D = ctx.bounds.D`` (Assumption 2); on
      thrust the robust term ``(D1 + F1/m) w(s_z)`` replaces eq. 36's exact ``−α1 f1 − d1``.
    * ``"estimated"``: as ``"bounds"``, and, when ``diag`` is given on the wrench airframe,
      ``ρ̂_j = 1 − diag.est_gain_j``. Rotor airframe: ρ = 0 (allocation handles ρ̂). Both: d1 is
      ``diag.est_accel`` z (an observer's external acceleration estimate, zero from one without
      it), compensated as eq. 36 does the oracle's true d1; the robust z term stays, with
      ``ctx.bounds`` then the bounds on the estimate's error (the simulation scales what the
      observer estimates by ``controller.residual_bounds``:
      :func:`uav_mj.simulation.controller_bounds`).
    * ``"none"``: ``ρ = 0``, ``F = D = 0``.

    ρ is clipped to ``[0, rho_max]`` before the 1/(1 − ρ) division (:func:`_faults`). After a
    flight ``channels[i].s`` holds the last surface values.
    """

    name = "rgftsmc"
    output = "wrench"
    kernel = __name__  # this module's pack/step/unpack are the law
    Gains = RGFTSMCGains
    telemetry_names = ("s_x", "s_y", "s_z", "s_roll", "s_pitch", "s_yaw",
                       "rho_z", "rho_roll", "rho_pitch", "rho_yaw")

    def __init__(self, ctx: ControllerContext, gains: RGFTSMCGains | None = None):
        g = RGFTSMCGains() if gains is None else gains
        self._init_cascade(ctx, g, ctx.dt, g.max_tilt, g.attitude_derivative, g.deriv_tau)
        if ctx.knowledge not in KNOWLEDGE_CODES:
            raise ConfigError(
                f"unknown knowledge {ctx.knowledge!r}; expected none, oracle, bounds or "
                "estimated",
                key="knowledge",
            )
        if ctx.knowledge == "oracle" and ctx.oracle is None:
            raise ConfigError("knowledge 'oracle' needs ctx.oracle", key="knowledge")
        if not 0.0 <= g.rho_max < 1.0:
            raise ConfigError(f"must lie in [0, 1), got {g.rho_max!r}", key="rho_max")
        sw_pos = g.switching_pos or g.switching
        widths = {"theta": g.tau, "sat": g.Delta, "sgn": 1.0}
        for key, sw in (("switching", g.switching), ("switching_pos", sw_pos)):
            switching_code(sw, widths.get(sw, 1.0), key=key)
        self.channels = self._group(g, "pos", sw_pos, widths[sw_pos]) + self._group(
            g, "att", g.switching, widths[g.switching]
        )
        P = ctx.params
        B4 = np.asarray(P.B4, dtype=float)
        self._B4 = B4
        self.channel_faults = P.kind == "wrench"
        diagonal = B4.shape == (4, 4) and np.allclose(B4, np.diag(np.diag(B4)))
        if self.channel_faults and not diagonal:
            raise ConfigError(
                f"a 'wrench' airframe must have one actuator per channel [thrust, τx, τy, τz] "
                f"(diagonal B4), got B4 = {B4.tolist()}",
                source=P.airframe,
            )
        self.kl = tuple(float(v) for v in P.drag_linear)
        self.kq = tuple(float(v) for v in P.drag_quadratic)
        self.kw = tuple(float(v) for v in P.drag_angular)
        if ctx.knowledge in ("bounds", "estimated", "oracle"):
            self.F0 = tuple(float(v) for v in ctx.bounds.F)
            self.D0 = tuple(float(v) for v in ctx.bounds.D)
        else:
            self.F0 = (0.0,) * 4
            self.D0 = (0.0,) * 4
        for name, v in (("bounds.F", self.F0), ("bounds.D", self.D0)):
            if min(v) < 0.0:
                raise ConfigError(f"must be ≥ 0, got {v!r}", key=name)
        check_dob(g.disturbance_observer, g.dob_limit, self.dt)
        self._bind()  # pack now: what the kernel cannot run is refused at construction

    @staticmethod
    def _group(g: RGFTSMCGains, grp: str, sw: str, width: float) -> tuple[SlidingChannel, ...]:
        get = lambda n: getattr(g, f"{n}_{grp}")  # noqa: E731
        a = _check_exponent(get("m"), get("n"), f"m_{grp}, n_{grp}")
        for n in ("delta", "sigma", "k", "epsilon"):
            check_positive(f"{n}_{grp}", get(n))
        check_positive(f"eta_{grp}", get("eta"), allow_zero=True)
        de, si, k, eta = (triple(get(n), f"{n}_{grp}") for n in ("delta", "sigma", "k", "eta"))
        return tuple(
            SlidingChannel(alpha=de[i], beta=si[i], power=a, eps=float(get("epsilon")), k=k[i],
                           eta=eta[i], switching=sw, width=width)
            for i in range(3)
        )


KNOWLEDGE_CODES = {"none": 0.0, "oracle": 1.0, "bounds": 2.0, "estimated": 3.0}
KN_ORACLE = 1.0
KN_ESTIMATED = 3.0

G_KNOW = CASCADE_N
G_CHF = G_KNOW + 1
G_RHO_MAX = G_KNOW + 2
G_NU = G_KNOW + 3
G_F0 = G_KNOW + 4
G_D0 = G_F0 + 4
G_KL = G_D0 + 4
G_KQ = G_KL + 3
G_KW = G_KQ + 3
G_B4 = G_KW + 3
G_DOB = G_B4 + 4 * NU_MAX  # disturbance_observer (L, rad/s; 0 = off)
G_DOB_LIM = G_DOB + 1  # dob_limit
G_DT = G_DOB + 2  # control period, s
P_N = G_DOB + 3
S_DOB = CASCADE_S_N  # the position DOB's state z (3), zero after reset()
S_N = CASCADE_S_N + 3


def pack(ctrl: RGFTSMC) -> tuple[np.ndarray, np.ndarray]:
    """``(P, S0)`` from a constructed RGFTSMC (module docstring); ``S0``: filters not started.
    Raises :class:`ConfigError` on anything the kernel cannot run (a non-finite bound, …)."""
    P = np.zeros(P_N)
    ctrl.pack_cascade(P)
    put(P, G_KNOW, KNOWLEDGE_CODES[ctrl.ctx.knowledge], "knowledge")
    B4 = np.asarray(ctrl._B4, dtype=float)
    nu = B4.shape[1] if B4.ndim == 2 else 0
    if B4.shape != (4, nu) or not 1 <= nu <= NU_MAX:
        raise ConfigError(f"B4 must be (4, nu) with nu ≤ {NU_MAX}, got {B4.shape}", key="B4")
    if ctrl.channel_faults and nu != 4:
        # _faults indexes ρ per channel from the nu actuators: one actuator per channel
        raise ConfigError(f"a wrench airframe needs nu = 4, got {nu}", key="B4")
    put(P, G_CHF, 1.0 if ctrl.channel_faults else 0.0, "channel_faults")
    rho_max = ctrl.gains.rho_max
    if not 0.0 <= rho_max < 1.0:
        raise ConfigError(f"must lie in [0, 1), got {rho_max!r}", key="rho_max")
    put(P, G_RHO_MAX, rho_max, "rho_max")
    put(P, G_NU, nu, "nu")
    for name, o, vals, n in (("bounds.F", G_F0, ctrl.F0, 4), ("bounds.D", G_D0, ctrl.D0, 4),
                             ("drag_linear", G_KL, ctrl.kl, 3),
                             ("drag_quadratic", G_KQ, ctrl.kq, 3),
                             ("drag_angular", G_KW, ctrl.kw, 3)):
        if len(vals) != n:
            raise ConfigError(f"expected {n} values, got {vals!r}", key=name)
        for j in range(n):
            put(P, o + j, vals[j], name)
    for j in range(4):
        for i in range(nu):
            put(P, G_B4 + j * NU_MAX + i, B4[j, i], "B4")
    put(P, G_DOB, ctrl.gains.disturbance_observer, "disturbance_observer")
    put(P, G_DOB_LIM, ctrl.gains.dob_limit, "dob_limit")
    put(P, G_DT, ctrl.dt, "dt")
    return P, np.zeros(S_N)


def unpack(ctrl: RGFTSMC, S: np.ndarray, out: np.ndarray) -> None:
    """The last step's surfaces, desired attitude and telemetry into the object."""
    unpack_surfaces(ctrl, out)


@njit(cache=True)
def _rho(gain: float, rmax: float) -> float:
    """ρ = 1 − gain clipped to [0, rho_max] (Python's min/max semantics, :func:`pymin`)."""
    return pymin(pymax(1.0 - gain, 0.0), rmax)


@njit(cache=True)
def _faults(P: np.ndarray, aux: np.ndarray) -> tuple[
    float, float, float, float, float, float, float, float, float, float, float, float, float,
    float,
]:
    """``(ρ0..ρ3, F0..F3, D0..D3, f1, d1)`` per the knowledge mode (class docstring).

    ``f = B4 @ bias`` is summed left to right. The Python law this replaced let numpy hand it
    to BLAS (its own order, fused multiply-adds); on a diagonal B4 (the only case where f is
    used: the wrench airframe) every off-diagonal product is an exact zero, so the two agree bit
    for bit; a B4 with round-off off-diagonals would differ in the last bit of f.
    """
    kn = P[G_KNOW]
    rmax = P[G_RHO_MAX]
    if kn == KN_ORACLE:
        d0 = aux[A_OR_DIST]
        D0 = pymax(abs(d0), P[G_D0])
        D1 = pymax(abs(aux[A_OR_DIST + 1]), P[G_D0 + 1])
        D2 = pymax(abs(aux[A_OR_DIST + 2]), P[G_D0 + 2])
        D3 = pymax(abs(aux[A_OR_DIST + 3]), P[G_D0 + 3])
        if P[G_CHF] != 0.0:
            nu = int(P[G_NU])
            f0 = 0.0
            f1 = 0.0
            f2 = 0.0
            f3 = 0.0
            for i in range(nu):
                b = aux[A_OR_BIAS + i]
                f0 += P[G_B4 + i] * b
                f1 += P[G_B4 + NU_MAX + i] * b
                f2 += P[G_B4 + 2 * NU_MAX + i] * b
                f3 += P[G_B4 + 3 * NU_MAX + i] * b
            return (_rho(aux[A_OR_GAIN], rmax), _rho(aux[A_OR_GAIN + 1], rmax),
                    _rho(aux[A_OR_GAIN + 2], rmax), _rho(aux[A_OR_GAIN + 3], rmax),
                    pymax(abs(f0), P[G_F0]), pymax(abs(f1), P[G_F0 + 1]),
                    pymax(abs(f2), P[G_F0 + 2]), pymax(abs(f3), P[G_F0 + 3]),
                    D0, D1, D2, D3, f0, d0)
        # Rotor airframe: the simulation's fault-aware allocator solves B diag(1 − ρ) u =
        # w − B·bias with the true gains and biases, so the wrench this law returns is
        # delivered as is; compensating f1 here too would remove the thrust bias twice
        # (measured on S000-quad: a 0.17 m steady z error). The bounds stay as robustness.
        return (0.0, 0.0, 0.0, 0.0, P[G_F0], P[G_F0 + 1], P[G_F0 + 2], P[G_F0 + 3],
                D0, D1, D2, D3, 0.0, d0)
    if kn == KN_ESTIMATED and aux[A_DIAG] != 0.0:
        # d1: the diagnoser's external acceleration estimate where the oracle has the truth
        # (zero from an observer without one, the seed 001 bank); the robust term stays
        d0 = aux[A_EST_ACCEL + 2]
        if P[G_CHF] != 0.0:
            return (_rho(aux[A_EST_GAIN], rmax), _rho(aux[A_EST_GAIN + 1], rmax),
                    _rho(aux[A_EST_GAIN + 2], rmax), _rho(aux[A_EST_GAIN + 3], rmax),
                    P[G_F0], P[G_F0 + 1], P[G_F0 + 2], P[G_F0 + 3],
                    P[G_D0], P[G_D0 + 1], P[G_D0 + 2], P[G_D0 + 3], 0.0, d0)
        return (0.0, 0.0, 0.0, 0.0, P[G_F0], P[G_F0 + 1], P[G_F0 + 2], P[G_F0 + 3],
                P[G_D0], P[G_D0 + 1], P[G_D0 + 2], P[G_D0 + 3], 0.0, d0)
    return (0.0, 0.0, 0.0, 0.0, P[G_F0], P[G_F0 + 1], P[G_F0 + 2], P[G_F0 + 3],
            P[G_D0], P[G_D0 + 1], P[G_D0 + 2], P[G_D0 + 3], 0.0, 0.0)


@njit(cache=True)
def step(P: np.ndarray, S: np.ndarray, meas: np.ndarray, ref: np.ndarray, aux: np.ndarray,
         out: np.ndarray) -> None:
    """One control step (seed 000 eqs. 12, 27–28, 34–39); ``S`` updated in place."""
    x, y, z, vx, vy, vz, phi, th, psi, dphi, dth, dpsi, _, _, _ = sensed_state(meas)
    xd, yd, zd = ref[R_POS], ref[R_POS + 1], ref[R_POS + 2]
    vxd, vyd, vzd = ref[R_VEL], ref[R_VEL + 1], ref[R_VEL + 2]
    axd, ayd, azd = ref[R_ACC], ref[R_ACC + 1], ref[R_ACC + 2]
    rho0, rho1, rho2, rho3, F0, F1, F2, F3, D0, D1, D2, D3, f1, d1 = _faults(P, aux)
    m = P[K_MASS]
    # position, eqs. 32/36: f = −K/m v (− g + d1 on z); oracle: d1 and f1 exact (eq. 36),
    # bounds: robust (D1 + F1/m) w(s_z)
    fx = -(P[G_KL] + P[G_KQ] * abs(vx)) * vx / m
    fy = -(P[G_KL + 1] + P[G_KQ + 1] * abs(vy)) * vy / m
    fz = -(P[G_KL + 2] + P[G_KQ + 2] * abs(vz)) * vz / m - P[K_G] + d1
    ax, sx = channel_law(P, K_CX, x - xd, vx - vxd, axd, fx, 1.0, 0.0, 0.0, 0.0)
    ay, sy = channel_law(P, K_CY, y - yd, vy - vyd, ayd, fy, 1.0, 0.0, 0.0, 0.0)
    Dz = D0 + F0 / m if P[G_KNOW] != KN_ORACLE else 0.0
    az, sz = channel_law(P, K_CZ, z - zd, vz - vzd, azd, fz, 1.0, Dz, 0.0, 0.0)
    # position DOB (ours, off at L = 0): the law asks for U − d̂
    L = P[G_DOB]
    dx = dy = dz = 0.0
    if L > 0.0:
        dx, dy, dz = dob_estimate(S, S_DOB, L, P[G_DOB_LIM], vx, vy, vz)
        ax -= dx
        ay -= dy
        az -= dz
    psi_d = ref[R_YAW]
    T, phi_d, th_d, axl, ayl, azl = attitude_command(P, ax, ay, az, psi_d)
    u1 = (T - f1) / (1.0 - rho0)  # eqs. 36–37: divide by (1 − ρ1), remove the bias f1
    if L > 0.0:
        # model acceleration ẍ = f + u of the limited command; a limit (tilt, minimum vertical
        # force, thrust clip) freezes the DOB
        frozen = axl != ax or ayl != ay or azl != az or u1 > P[K_FZ_MAX] or u1 < 0.0
        dob_update(S, S_DOB, L, P[G_DOB_LIM], P[G_DT], vx, vy, vz, dx, dy, dz, axl + fx,
                   ayl + fy, azl + fz, frozen)
    dphi_d, dth_d, dpsi_d, ddphi_d, ddth_d, ddpsi_d = attitude_reference(P, S, phi_d, th_d, ref)
    # attitude, eqs. 12, 27, 28
    Ixx, Iyy, Izz = P[K_IXX], P[K_IYY], P[K_IZZ]
    f_phi = P[K_A1] * dth * dpsi - P[G_KW] / Ixx * dphi
    f_th = P[K_A2] * dphi * dpsi - P[G_KW + 1] / Iyy * dth
    f_psi = P[K_A3] * dphi * dth - P[G_KW + 2] / Izz * dpsi
    tx, sphi = channel_law(P, K_CPHI, phi - phi_d, dphi - dphi_d, ddphi_d, f_phi, 1.0 / Ixx, D1,
                           rho1, F1)
    ty, sth = channel_law(P, K_CTH, th - th_d, dth - dth_d, ddth_d, f_th, 1.0 / Iyy, D2, rho2,
                          F2)
    tz, spsi = channel_law(P, K_CPSI, wrap(psi - psi_d), dpsi - dpsi_d, ddpsi_d, f_psi,
                           1.0 / Izz, D3, rho3, F3)
    write_surfaces(out, sx, sy, sz, sphi, sth, spsi, phi_d, th_d, psi_d)
    out[O_TEL + 6] = rho0
    out[O_TEL + 7] = rho1
    out[O_TEL + 8] = rho2
    out[O_TEL + 9] = rho3
    clip_wrench(P, u1, tx, ty, tz, out)
