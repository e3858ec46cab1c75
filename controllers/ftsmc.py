"""FTSMC: fast terminal sliding-mode cascade with a non-singular surface (seed 002 §3).

Liao, Zong, Ma, *Modeling and finite-time control for quad-rotor mini UAVs*, Control Theory &
Applications 32(10), 2015. Also the "TSMC" baseline of seed 000 (its ref. [16]).

Position loop (eq. 10, ``ẍ = U_x``, ``ÿ = U_y``, ``z̈ = U_z``, b = 1, f = 0) → eq. 28 (U_F,
φ_d, θ_d) → attitude loop (eq. 11, ``φ̈ = a1 θ̇ψ̇ + b1 τx`` …). Every channel runs the eq. 19 law
on the non-singular fast terminal surface of eqs. 26–27 (:class:`controllers.smc.SlidingChannel`)::

    s = ė + α e + β h(e),
    u = −(1/b) [ f + (α + β h'(e)) ė − ẍ_d + k1 s + (D + k2 |s|^r) w(s) ],

with w = sgn or, against chattering, sat(s/δ) (eq. 29). The paper's L (eqs. 14, 17) drops the
q/p factor of the surface derivative and writes ė^{q/p−1}; the derivative is what is meant
(SPEC §4.1). The model has no drag (seed 002 §2.2 neglects air drag and the rotor gyroscopic
effect): drag, the motor lag and every other mismatch are left to the D bound, as in the
paper. The controller therefore runs unchanged on any airframe (rotor or wrench kind): it only
reads mass, gravity, inertia and the actuator limits.

The law is written once, in :func:`step` (a :class:`~uav_mj.control.KernelController`): the
Python and the compiled callback both run it. ``P`` (float64, ``P_N``)::

    0 .. CASCADE_N-1     cascade block of controllers.smc (constants, 6 channel blocks)
    F_D .. F_D+5         D bound per channel x, y, z, φ, θ, ψ (FTSMC.D)
    F_DOB, F_DOB_LIM     position DOB bandwidth L (0: off) and clamp, m/s² (ours)
    F_DT                 control period, s

``S`` (float64, ``S_N`` = 15): the four desired-attitude filters of :mod:`controllers.smc`
(φ̇_d, θ̇_d, φ̈_d, θ̈_d; ``prev, y, started`` each), then ``S_DOB`` (3), the state ``z`` of the
position disturbance observer (``disturbance_observer`` > 0; ``controllers/smc.py``,
"position DOB": Chen et al., IEEE TIE 2000; not in the paper). The sliding variables are
outputs only (telemetry), not state. ``out``: ``O_CMD..O_CMD+3`` the clipped wrench
``[Fz, τx, τy, τz]``, ``O_RPY`` desired_rpy, ``O_TEL..O_TEL+5`` telemetry
``s_x, s_y, s_z, s_roll, s_pitch, s_yaw``. ``t``, ``aux`` and the diagnosis are not read
(FTSMC ignores knowledge and diag).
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
    CascadeBase,
    SlidingChannel,
    attitude_command,
    attitude_reference,
    channel_law,
    check_dob,
    check_positive,
    check_range,
    clip_wrench,
    dob_estimate,
    dob_update,
    put,
    sensed_state,
    switching_code,
    triple,
    unpack_surfaces,
    wrap,
    write_surfaces,
)
from uav_mj.config import rng
from uav_mj.control.controller import ControllerContext
from uav_mj.control.layout import R_ACC, R_POS, R_VEL, R_YAW
from uav_mj.errors import ConfigError

Gain = float | tuple[float, float, float]


@dataclass(frozen=True)
class FTSMCGains:
    """Gains of :class:`FTSMC` (the paper gives none; these defaults are ours, tuned on the
    analytic Pixhawk model of ``tests/test_smc_unit.py``: the S002 step settles within 5 cm in
    1.5 s with a 0.25 N·m peak torque). The set tuned in MuJoCo for the S002 step (larger D
    sized for a 30 % rotor loss, separate yaw gains) is in ``scenarios/s002_step.toml``; how and
    why: ``docs/seed002.md``.

    Each ``*_pos`` gain is one float for x, y, z or three (x, y, z); each ``*_att`` gain one
    float or three (roll, pitch, yaw). Names follow seed 002 eqs. 13, 19, 27, 29.
    """

    # --- position channels x, y, z (s in m/s, u in m/s²)
    #: 1/s, linear surface gain α (eq. 13)
    alpha_pos: Gain = field(default=2.0, metadata=rng(gt=0))
    #: m^(1−q/p)/s, terminal gain β
    beta_pos: Gain = field(default=0.7, metadata=rng(gt=0))
    #: surface exponent q/p, p and q positive odd with 1 < p/q < 2 (eq. 13)
    p_pos: int = field(default=5, metadata=rng(gt=0, odd=True))
    q_pos: int = field(default=3, metadata=rng(gt=0, odd=True))
    #: 1/s, linear reaching gain k1 (eq. 19)
    k1_pos: Gain = field(default=2.5, metadata=rng(gt=0))
    #: (m/s)^(1−r)/s, power reaching gain k2
    k2_pos: Gain = field(default=0.8, metadata=rng(gt=0))
    #: power reaching exponent, 0 < r < 1
    r_pos: float = field(default=0.5, metadata=rng(gt=0, lt=1))
    #: m/s², bound D on |Δf + d| (eq. 12)
    D_pos: Gain = field(default=0.2, metadata=rng(ge=0))
    #: m, half-width ε of the non-singular region (eq. 27)
    epsilon_pos: Gain = field(default=0.02, metadata=rng(gt=0))
    #: m/s, boundary layer δ of sat(s/δ) (eq. 29)
    delta_pos: Gain = field(default=0.3, metadata=rng(gt=0))
    # --- attitude channels φ, θ, ψ (s in rad/s, u in N·m)
    #: 1/s
    alpha_att: Gain = field(default=12.0, metadata=rng(gt=0))
    #: rad^(1−q/p)/s
    beta_att: Gain = field(default=2.0, metadata=rng(gt=0))
    p_att: int = field(default=5, metadata=rng(gt=0, odd=True))
    q_att: int = field(default=3, metadata=rng(gt=0, odd=True))
    #: 1/s
    k1_att: Gain = field(default=12.0, metadata=rng(gt=0))
    #: (rad/s)^(1−r)/s
    k2_att: Gain = field(default=4.0, metadata=rng(gt=0))
    r_att: float = field(default=0.5, metadata=rng(gt=0, lt=1))
    #: rad/s²
    D_att: Gain = field(default=1.0, metadata=rng(ge=0))
    #: rad
    epsilon_att: Gain = field(default=0.01, metadata=rng(gt=0))
    #: rad/s
    delta_att: Gain = field(default=1.0, metadata=rng(gt=0))
    # --- common
    #: "sgn" (eq. 19) or "sat" (eq. 29)
    switching: Literal["sgn", "sat"] = "sat"
    #: rad, limit of the commanded tilt (ours)
    max_tilt: float = field(default=math.radians(35.0), metadata=rng(gt=0, lt=math.pi / 2))
    #: φ̇_d, θ̇_d, φ̈_d, θ̈_d from the position loop: "zero", "rate" (filtered φ̇_d, θ̇_d, zero
    #: acceleration) or "filtered" (both filtered); "zero" is the default: see the README
    attitude_derivative: Literal["zero", "rate", "filtered"] = "zero"
    #: s, time constant of the filtered derivative
    deriv_tau: float = field(default=0.02, metadata=rng(gt=0))
    #: rad/s, bandwidth L of the position disturbance observer (ours, not in the paper:
    #: ``controllers/smc.py``, "position DOB"); it holds the position after a loss that no
    #: diagnosis reports. 0 (default): off, eq. 19 as printed
    disturbance_observer: float = field(default=0.0, metadata=rng(ge=0, doc="rad/s, 0 = off"))
    #: m/s², clamp of the disturbance estimate per world axis (anti-windup)
    dob_limit: float = field(default=3.0, metadata=rng(gt=0, doc="m/s², per axis"))


def _check_ratio(p: int, q: int, key: str) -> float:
    """q/p from positive integers with 1 < p/q < 2 (seed 002 eq. 13)."""
    if int(p) != p or int(q) != q or p <= 0 or q <= 0 or not 1.0 < p / q < 2.0:
        raise ConfigError(
            f"p, q must be positive integers with 1 < p/q < 2 (seed 002 eq. 13), got p={p!r}, "
            f"q={q!r}",
            key=key,
        )
    return q / p


class FTSMC(CascadeBase):
    """Seed 002 cascade FTSMC; ``compute`` returns ``[Fz, τx, τy, τz]`` (N, N·m, body axes).

    Knowledge: none needed (``ctx.knowledge`` is ignored; the disturbance bounds are the gains
    ``D_pos``, ``D_att``, as in the paper). ``diag`` is ignored. After a flight ``channels[i].s``
    holds the last surface values.
    """

    name = "ftsmc"
    output = "wrench"
    kernel = __name__  # this module's pack/step/unpack are the law
    Gains = FTSMCGains
    telemetry_names = ("s_x", "s_y", "s_z", "s_roll", "s_pitch", "s_yaw")

    def __init__(self, ctx: ControllerContext, gains: FTSMCGains | None = None):
        gains = FTSMCGains() if gains is None else gains
        self._init_cascade(ctx, gains, ctx.dt, gains.max_tilt, gains.attitude_derivative,
                           gains.deriv_tau)
        switching_code(gains.switching, 1.0)  # name check first: clear message
        self.channels = self._group(gains, "pos") + self._group(gains, "att")
        self.D = triple(gains.D_pos, "D_pos") + triple(gains.D_att, "D_att")
        check_dob(gains.disturbance_observer, gains.dob_limit, self.dt)
        self._bind()  # pack now: what the kernel cannot run is refused at construction

    @staticmethod
    def _group(g: FTSMCGains, grp: str) -> tuple[SlidingChannel, ...]:
        get = lambda n: getattr(g, f"{n}_{grp}")  # noqa: E731
        a = _check_ratio(get("p"), get("q"), f"p_{grp}, q_{grp}")
        for n in ("alpha", "beta", "k1", "k2", "epsilon"):
            check_positive(f"{n}_{grp}", get(n))
        check_positive(f"D_{grp}", get("D"), allow_zero=True)
        check_range(f"r_{grp}", get("r"), 0.0, 1.0)
        if g.switching == "sat":
            check_positive(f"delta_{grp}", get("delta"))
        al, be, k1, k2, ep, de = (
            triple(get(n), f"{n}_{grp}") for n in ("alpha", "beta", "k1", "k2", "epsilon", "delta")
        )
        return tuple(
            SlidingChannel(
                alpha=al[i], beta=be[i], power=a, eps=ep[i], k=k1[i], k_pow=k2[i],
                r=float(get("r")), switching=g.switching, width=de[i],
            )
            for i in range(3)
        )


F_D = CASCADE_N
F_DOB = F_D + 6  # disturbance_observer (L, rad/s; 0 = off)
F_DOB_LIM = F_D + 7  # dob_limit
F_DT = F_D + 8  # control period, s
P_N = F_D + 9
S_DOB = CASCADE_S_N  # the position DOB's state z (3), zero after reset()
S_N = CASCADE_S_N + 3


def pack(ctrl: FTSMC) -> tuple[np.ndarray, np.ndarray]:
    """``(P, S0)`` from a constructed FTSMC (module docstring); ``S0``: filters not started.
    Raises :class:`ConfigError` on a value the kernel cannot run (not finite)."""
    P = np.zeros(P_N)
    ctrl.pack_cascade(P)
    if len(ctrl.D) != 6:
        raise ConfigError(f"expected 6 D bounds, got {ctrl.D!r}", key="D")
    for j, v in enumerate(ctrl.D):
        put(P, F_D + j, v, "D_pos" if j < 3 else "D_att")
    put(P, F_DOB, ctrl.gains.disturbance_observer, "disturbance_observer")
    put(P, F_DOB_LIM, ctrl.gains.dob_limit, "dob_limit")
    put(P, F_DT, ctrl.dt, "dt")
    return P, np.zeros(S_N)


def unpack(ctrl: FTSMC, S: np.ndarray, out: np.ndarray) -> None:
    """The last step's surfaces, desired attitude and telemetry into the object."""
    unpack_surfaces(ctrl, out)


@njit(cache=True)
def step(P: np.ndarray, S: np.ndarray, meas: np.ndarray, ref: np.ndarray, aux: np.ndarray,
         out: np.ndarray) -> None:
    """One control step (seed 002 eqs. 19, 26–29); ``S`` updated in place, results in ``out``."""
    x, y, z, vx, vy, vz, phi, th, psi, dphi, dth, dpsi, _, _, _ = sensed_state(meas)
    xd, yd, zd = ref[R_POS], ref[R_POS + 1], ref[R_POS + 2]
    vxd, vyd, vzd = ref[R_VEL], ref[R_VEL + 1], ref[R_VEL + 2]
    axd, ayd, azd = ref[R_ACC], ref[R_ACC + 1], ref[R_ACC + 2]
    # position loop, eq. 10: ẍ = U_x (+Δf + d), b = 1, f = 0
    Ux, sx = channel_law(P, K_CX, x - xd, vx - vxd, axd, 0.0, 1.0, P[F_D], 0.0, 0.0)
    Uy, sy = channel_law(P, K_CY, y - yd, vy - vyd, ayd, 0.0, 1.0, P[F_D + 1], 0.0, 0.0)
    Uz, sz = channel_law(P, K_CZ, z - zd, vz - vzd, azd, 0.0, 1.0, P[F_D + 2], 0.0, 0.0)
    # position DOB (ours, off at L = 0): the law asks for U − d̂
    L = P[F_DOB]
    dx = dy = dz = 0.0
    if L > 0.0:
        dx, dy, dz = dob_estimate(S, S_DOB, L, P[F_DOB_LIM], vx, vy, vz)
        Ux -= dx
        Uy -= dy
        Uz -= dz
    # eq. 28 (with our tilt limit)
    psi_d = ref[R_YAW]
    az_req = Uz + P[K_G]
    UF, phi_d, th_d, axl, ayl, azl = attitude_command(P, Ux, Uy, az_req, psi_d)
    if L > 0.0:
        # a limited command (tilt, minimum vertical force, thrust clip) freezes the DOB
        frozen = axl != Ux or ayl != Uy or azl != az_req or P[K_FZ_MAX] < UF
        dob_update(S, S_DOB, L, P[F_DOB_LIM], P[F_DT], vx, vy, vz, dx, dy, dz, axl, ayl,
                   azl - P[K_G], frozen)
    dphi_d, dth_d, dpsi_d, ddphi_d, ddth_d, ddpsi_d = attitude_reference(P, S, phi_d, th_d, ref)
    # attitude loop, eq. 11: φ̈ = a1 θ̇ψ̇ + τx/Ixx (+Δf + d)
    tx, sphi = channel_law(P, K_CPHI, phi - phi_d, dphi - dphi_d, ddphi_d,
                           P[K_A1] * dth * dpsi, 1.0 / P[K_IXX], P[F_D + 3], 0.0, 0.0)
    ty, sth = channel_law(P, K_CTH, th - th_d, dth - dth_d, ddth_d, P[K_A2] * dphi * dpsi,
                          1.0 / P[K_IYY], P[F_D + 4], 0.0, 0.0)
    tz, spsi = channel_law(P, K_CPSI, wrap(psi - psi_d), dpsi - dpsi_d, ddpsi_d,
                           P[K_A3] * dphi * dth, 1.0 / P[K_IZZ], P[F_D + 5], 0.0, 0.0)
    write_surfaces(out, sx, sy, sz, sphi, sth, spsi, phi_d, th_d, psi_d)
    clip_wrench(P, UF, tx, ty, tz, out)
