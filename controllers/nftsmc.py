"""NFTSMC: non-singular fast terminal sliding mode with extended state observers.

Seed 000's comparison controller "NFTSMC", its ref. [15]: Zhao, Xiao, Jiang et al., *Fast
nonsingular terminal sliding mode trajectory tracking control of a quadrotor UAV based on
extended state observers*, Control and Decision 37(9), 2022. That paper is not available to us
(no copy in the project, no search access when this was written), so this module implements the
standard published forms it builds on, and says so:

* NFTSM surface (Yang & Yang, Int. J. Robust Nonlinear Control 21(16), 2011; Feng, Yu & Man,
  Automatica 38(12), 2002), per channel with ``e = x − x_d``::

      s = e + |e|^{γ1} sgn(e)/α + |ė|^{γ2} sgn(ė)/β,   1 < γ2 < 2,  γ1 > γ2,

  with the fast reaching law ``−k s − (η + k2 |s|^r) w(s)`` (w = sgn or sat(s/δ)); the law and
  its singularity guard are :class:`controllers.smc.NonsingularTerminalChannel`.
* Linear ESO (Han's ESO in Gao's linear, bandwidth-parametrised form, "Scaling and bandwidth-
  parameterization based controller tuning", ACC 2003) per channel, for ``ẍ = f0 + b0 u + w``
  with w the lumped disturbance (faults, mismatch, disturbances)::

      ε = z1 − y;  ż1 = z2 − β1 ε;  ż2 = z3 − β2 ε + f0 + b0 u;  ż3 = −β3 ε,
      β1 = 3 ω0,  β2 = 3 ω0²,  β3 = ω0³,

  integrated with forward Euler at ``ctx.dt`` after the control of the step is computed (so
  the control uses the estimate z3 made from data up to the previous step). The law then uses
  ``f = f0 + z3``: the switching gain η only has to cover the estimation error.

Choices (ours): position ``f0 + b0 u`` is the acceleration the commanded thrust gives at the
*measured* attitude, ``(U_F/m) R(φ, θ, ψ) e_z − g e_z`` minus the nominal drag, so the ESO does
not mistake the attitude loop's lag for a disturbance; attitude ``b0 u = τ/I`` with the clipped
torque, ``f0`` the gyroscopic and drag terms of seed 000 eq. 2. ``ctx.knowledge`` is ignored:
this controller has no fault knowledge, it estimates.

The law is written once, in :func:`step` (a :class:`~uav_mj.control.KernelController`): the
Python and the compiled callback both run it. ``P`` (float64, ``P_N``)::

    0 .. K_CH-1          cascade constants of controllers.smc (K_MASS … K_FD)
    K_CH .. +6·NT_N      six NFTSM channel blocks x, y, z, φ, θ, ψ (smc's NT_* layout)
    N_KL, N_KQ, N_KW     drag_linear, drag_quadratic, drag_angular (3 each)
    N_ESO + i·E_N        ESO i (x, y, z, φ, θ, ψ): E_B1, E_B2, E_B3 (β1 = 3ω0, β2 = 3ω0²,
                         β3 = ω0³, as :class:`LinearESO` computed them), E_DT (its dt),
                         E_ANGLE (1.0: innovation and z1 wrapped; the yaw ESO)

``S`` (float64, ``S_N`` = 36)::

    0 .. 11              the four desired-attitude filters of controllers.smc
    S_ESO + i·Z_N        ESO i: Z_1, Z_2, Z_3 (z1, z2, z3), Z_STARTED (0.0 / 1.0)

``out``: ``O_CMD..O_CMD+3`` the clipped wrench ``[Fz, τx, τy, τz]``, ``O_RPY`` desired_rpy,
``O_TEL..O_TEL+11`` telemetry ``s_x … s_yaw, w_x … w_yaw`` (the surfaces, then z3 after this
step's ESO update). ``t``, ``aux`` and the diagnosis are not read. :func:`unpack` writes the
ESO states into ``eso[i]`` (``z1, z2, z3, started``) and the surfaces into ``channels[i].s``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numba import njit

from controllers.smc import (
    CASCADE_S_N,
    K_A1,
    K_A2,
    K_A3,
    K_G,
    K_IXX,
    K_IYY,
    K_IZZ,
    K_MASS,
    K_NT_PHI,
    K_NT_PSI,
    K_NT_TH,
    K_NT_X,
    K_NT_Y,
    K_NT_Z,
    NT_CASCADE_N,
    CascadeBase,
    NonsingularTerminalChannel,
    attitude_command,
    attitude_reference,
    check_positive,
    check_range,
    clip_wrench,
    nt_law,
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
from uav_mj.control.layout import O_CMD, O_TEL, R_ACC, R_POS, R_VEL, R_YAW
from uav_mj.errors import ConfigError

Gain = float | tuple[float, float, float]


@dataclass(frozen=True)
class NFTSMCGains:
    """Gains of :class:`NFTSMC` (ours; tuned on the analytic models of the unit tests).

    ``*_pos``: one float for x, y, z or three; ``*_att``: one float or three (roll, pitch, yaw).
    s has the units of e (m, rad).
    """

    # --- position
    #: m^(γ1−1), weight 1/α of |e|^γ1
    alpha_pos: Gain = field(default=2.0, metadata=rng(gt=0))
    #: m^(γ2−1)/s^γ2, weight 1/β of |ė|^γ2
    beta_pos: Gain = field(default=1.5, metadata=rng(gt=0))
    #: γ1 > γ2
    gamma1_pos: float = field(default=2.0, metadata=rng(gt=1))
    #: 1 < γ2 < 2
    gamma2_pos: float = field(default=1.5, metadata=rng(gt=1, lt=2))
    #: 1/s², linear reaching gain
    k_pos: Gain = field(default=2.0, metadata=rng(gt=0))
    #: m^(1−r)/s², power reaching gain
    k2_pos: Gain = field(default=1.0, metadata=rng(gt=0))
    r_pos: float = field(default=0.5, metadata=rng(gt=0, lt=1))
    #: m/s², switching gain covering the ESO error
    eta_pos: Gain = field(default=0.2, metadata=rng(ge=0))
    #: m, boundary layer of sat(s/δ)
    delta_pos: Gain = field(default=0.05, metadata=rng(gt=0))
    #: rad/s, ESO bandwidth ω0
    omega_pos: Gain = field(default=10.0, metadata=rng(gt=0))
    # --- attitude
    #: rad^(γ1−1)
    alpha_att: Gain = field(default=2.0, metadata=rng(gt=0))
    #: rad^(γ2−1)/s^γ2
    beta_att: Gain = field(default=10.0, metadata=rng(gt=0))
    gamma1_att: float = field(default=2.0, metadata=rng(gt=1))
    gamma2_att: float = field(default=1.5, metadata=rng(gt=1, lt=2))
    #: 1/s²
    k_att: Gain = field(default=40.0, metadata=rng(gt=0))
    #: rad^(1−r)/s²
    k2_att: Gain = field(default=10.0, metadata=rng(gt=0))
    r_att: float = field(default=0.5, metadata=rng(gt=0, lt=1))
    #: rad/s²
    eta_att: Gain = field(default=1.0, metadata=rng(ge=0))
    #: rad
    delta_att: Gain = field(default=0.02, metadata=rng(gt=0))
    #: rad/s
    omega_att: Gain = field(default=25.0, metadata=rng(gt=0))
    # --- common
    #: "sat" or "sgn" ("theta" also accepted, width = delta)
    switching: Literal["sat", "sgn", "theta"] = "sat"
    #: rad
    max_tilt: float = field(default=math.radians(35.0), metadata=rng(gt=0, lt=math.pi / 2))
    #: "zero", "rate" or "filtered" (README)
    attitude_derivative: Literal["zero", "rate", "filtered"] = "zero"
    #: s
    deriv_tau: float = field(default=0.02, metadata=rng(gt=0))


class LinearESO:
    """The constants and (after a flight, by ``unpack``) the state of one channel's third-order
    linear extended state observer (module docstring; the update is :func:`_eso_update`).

    ``z1, z2, z3``: estimates of x, ẋ and the lumped disturbance w (units of ẍ).
    ``angle``: wrap the innovation to (−π, π] (yaw).
    """

    __slots__ = ("angle", "b1", "b2", "b3", "dt", "started", "z1", "z2", "z3")

    def __init__(self, omega0: float, dt: float, angle: bool = False):
        self.b1, self.b2, self.b3 = 3.0 * omega0, 3.0 * omega0**2, omega0**3
        self.dt = dt
        self.angle = angle
        self.z1 = self.z2 = self.z3 = 0.0
        self.started = False


class NFTSMC(CascadeBase):
    """NFTSM + linear ESO cascade; ``compute`` returns ``[Fz, τx, τy, τz]`` (N, N·m, body).

    Knowledge: none (``ctx.knowledge``, ``ctx.bounds`` and ``diag`` are ignored). Telemetry:
    the six surfaces and the six ESO disturbance estimates z3 (m/s², rad/s²).
    """

    name = "nftsmc"
    output = "wrench"
    kernel = __name__  # this module's pack/step/unpack are the law
    Gains = NFTSMCGains
    telemetry_names = ("s_x", "s_y", "s_z", "s_roll", "s_pitch", "s_yaw",
                       "w_x", "w_y", "w_z", "w_roll", "w_pitch", "w_yaw")

    def __init__(self, ctx: ControllerContext, gains: NFTSMCGains | None = None):
        g = NFTSMCGains() if gains is None else gains
        self._init_cascade(ctx, g, ctx.dt, g.max_tilt, g.attitude_derivative, g.deriv_tau)
        switching_code(g.switching, 1.0)
        self.channels = self._group(g, "pos") + self._group(g, "att")
        om = triple(g.omega_pos, "omega_pos") + triple(g.omega_att, "omega_att")
        check_positive("omega_pos", g.omega_pos)
        check_positive("omega_att", g.omega_att)
        self.eso = tuple(LinearESO(om[i], ctx.dt, angle=(i == 5)) for i in range(6))
        P = ctx.params
        self.kl = tuple(float(v) for v in P.drag_linear)
        self.kq = tuple(float(v) for v in P.drag_quadratic)
        self.kw = tuple(float(v) for v in P.drag_angular)
        self._bind()  # pack now: what the kernel cannot run is refused at construction

    @staticmethod
    def _group(g: NFTSMCGains, grp: str) -> tuple[NonsingularTerminalChannel, ...]:
        get = lambda n: getattr(g, f"{n}_{grp}")  # noqa: E731
        g1, g2 = float(get("gamma1")), float(get("gamma2"))
        if not (1.0 < g2 < 2.0 and g1 > g2):
            raise ConfigError(
                f"need 1 < gamma2 < 2 and gamma1 > gamma2, got gamma1={g1!r}, gamma2={g2!r}",
                key=f"gamma1_{grp}, gamma2_{grp}",
            )
        for n in ("alpha", "beta", "k", "k2"):
            check_positive(f"{n}_{grp}", get(n))
        check_positive(f"eta_{grp}", get("eta"), allow_zero=True)
        check_range(f"r_{grp}", get("r"), 0.0, 1.0)
        if g.switching != "sgn":
            check_positive(f"delta_{grp}", get("delta"))
        al, be, k, k2, eta, de = (
            triple(get(n), f"{n}_{grp}") for n in ("alpha", "beta", "k", "k2", "eta", "delta")
        )
        return tuple(
            NonsingularTerminalChannel(alpha=al[i], beta=be[i], gamma1=g1, gamma2=g2, k=k[i],
                                       eta=eta[i], k_pow=k2[i], r=float(get("r")),
                                       switching=g.switching, width=de[i])
            for i in range(3)
        )


# --- P: after the NFTSM cascade block
N_KL = NT_CASCADE_N
N_KQ = N_KL + 3
N_KW = N_KQ + 3
N_ESO = N_KW + 3
E_B1 = 0
E_B2 = 1
E_B3 = 2
E_DT = 3
E_ANGLE = 4
E_N = 5
P_N = N_ESO + 6 * E_N

# --- S: after the filter block
S_ESO = CASCADE_S_N
Z_1 = 0
Z_2 = 1
Z_3 = 2
Z_STARTED = 3
Z_N = 4
S_N = S_ESO + 6 * Z_N

_ESO_NAMES = ("omega_pos x", "omega_pos y", "omega_pos z", "omega_att roll", "omega_att pitch",
              "omega_att yaw")


def pack(ctrl: NFTSMC) -> tuple[np.ndarray, np.ndarray]:
    """``(P, S0)`` from a constructed NFTSMC (module docstring); ``S0``: filters and ESOs not
    started. Raises :class:`ConfigError` on a value the kernel cannot run (not finite)."""
    P = np.zeros(P_N)
    ctrl.pack_cascade(P, nftsm=True)
    for name, o, vals in (("drag_linear", N_KL, ctrl.kl), ("drag_quadratic", N_KQ, ctrl.kq),
                          ("drag_angular", N_KW, ctrl.kw)):
        if len(vals) != 3:
            raise ConfigError(f"expected 3 values, got {vals!r}", key=name)
        for j in range(3):
            put(P, o + j, vals[j], name)
    if len(ctrl.eso) != 6:
        raise ConfigError(f"expected 6 ESOs, got {ctrl.eso!r}", key="eso")
    for i, o in enumerate(ctrl.eso):
        p = N_ESO + i * E_N
        for j, name in ((E_B1, "b1"), (E_B2, "b2"), (E_B3, "b3"), (E_DT, "dt")):
            put(P, p + j, getattr(o, name), f"{_ESO_NAMES[i]}: {name}")
        P[p + E_ANGLE] = 1.0 if o.angle else 0.0
    return P, np.zeros(S_N)


def unpack(ctrl: NFTSMC, S: np.ndarray, out: np.ndarray) -> None:
    """The ESO states into ``ctrl.eso``, the last step's surfaces, desired attitude and
    telemetry into the object."""
    for i, o in enumerate(ctrl.eso):
        s = S_ESO + i * Z_N
        o.z1 = float(S[s + Z_1])
        o.z2 = float(S[s + Z_2])
        o.z3 = float(S[s + Z_3])
        o.started = bool(S[s + Z_STARTED] != 0.0)
    unpack_surfaces(ctrl, out)


@njit(cache=True)
def _eso_update(P: np.ndarray, S: np.ndarray, i: int, y: float, fb: float) -> float:
    """One forward-Euler step of ESO ``i`` with measurement ``y`` and model acceleration
    ``fb = f0 + b0 u`` (module docstring: ε = z1 − y, ż1 = z2 − β1 ε, ż2 = z3 − β2 ε + fb,
    ż3 = −β3 ε); returns the new z3 (the telemetry). The yaw ESO wraps ε and z1."""
    p = N_ESO + i * E_N
    s = S_ESO + i * Z_N
    z1 = S[s + Z_1]
    z2 = S[s + Z_2]
    z3 = S[s + Z_3]
    angle = P[p + E_ANGLE] != 0.0
    eps = z1 - y
    if angle:
        eps = wrap(eps)
    dt = P[p + E_DT]
    z1n = z1 + dt * (z2 - P[p + E_B1] * eps)
    S[s + Z_2] = z2 + dt * (z3 - P[p + E_B2] * eps + fb)
    z3n = z3 - dt * P[p + E_B3] * eps
    S[s + Z_3] = z3n
    S[s + Z_1] = wrap(z1n) if angle else z1n
    return z3n


@njit(cache=True)
def _eso_start(S: np.ndarray, i: int, y: float, dy: float) -> None:
    """Initialise ESO ``i`` on the first sample: z1 = y, z2 = ẏ, z3 = 0."""
    s = S_ESO + i * Z_N
    S[s + Z_1] = y
    S[s + Z_2] = dy
    S[s + Z_3] = 0.0
    S[s + Z_STARTED] = 1.0


@njit(cache=True)
def step(P: np.ndarray, S: np.ndarray, meas: np.ndarray, ref: np.ndarray, aux: np.ndarray,
         out: np.ndarray) -> None:
    """One control step: NFTSM laws with ``f = f0 + z3``, then the ESO updates."""
    x, y, z, vx, vy, vz, phi, th, psi, dphi, dth, dpsi, _, _, _ = sensed_state(meas)
    # the six ESOs start together: the x ESO's flag stands for all
    if S[S_ESO + Z_STARTED] == 0.0:
        _eso_start(S, 0, x, vx)
        _eso_start(S, 1, y, vy)
        _eso_start(S, 2, z, vz)
        _eso_start(S, 3, phi, dphi)
        _eso_start(S, 4, th, dth)
        _eso_start(S, 5, psi, dpsi)
    xd, yd, zd = ref[R_POS], ref[R_POS + 1], ref[R_POS + 2]
    vxd, vyd, vzd = ref[R_VEL], ref[R_VEL + 1], ref[R_VEL + 2]
    axd, ayd, azd = ref[R_ACC], ref[R_ACC + 1], ref[R_ACC + 2]
    m = P[K_MASS]
    # nominal drift of each position channel (drag per world axis, gravity on z)
    f0x = -(P[N_KL] + P[N_KQ] * abs(vx)) * vx / m
    f0y = -(P[N_KL + 1] + P[N_KQ + 1] * abs(vy)) * vy / m
    f0z = -(P[N_KL + 2] + P[N_KQ + 2] * abs(vz)) * vz / m - P[K_G]
    ax, sx = nt_law(P, K_NT_X, x - xd, vx - vxd, axd, f0x + S[S_ESO + Z_3], 1.0, 0.0, 0.0, 0.0)
    ay, sy = nt_law(P, K_NT_Y, y - yd, vy - vyd, ayd, f0y + S[S_ESO + Z_N + Z_3], 1.0, 0.0,
                    0.0, 0.0)
    az, sz = nt_law(P, K_NT_Z, z - zd, vz - vzd, azd, f0z + S[S_ESO + 2 * Z_N + Z_3], 1.0,
                    0.0, 0.0, 0.0)
    psi_d = ref[R_YAW]
    T, phi_d, th_d, _, _, _ = attitude_command(P, ax, ay, az, psi_d)
    dphi_d, dth_d, dpsi_d, ddphi_d, ddth_d, ddpsi_d = attitude_reference(P, S, phi_d, th_d, ref)
    # attitude: f0 = gyroscopic and drag terms of seed 000 eq. 2, b0 = 1/I
    Ixx, Iyy, Izz = P[K_IXX], P[K_IYY], P[K_IZZ]
    f0phi = P[K_A1] * dth * dpsi - P[N_KW] / Ixx * dphi
    f0th = P[K_A2] * dphi * dpsi - P[N_KW + 1] / Iyy * dth
    f0psi = P[K_A3] * dphi * dth - P[N_KW + 2] / Izz * dpsi
    tx, sphi = nt_law(P, K_NT_PHI, phi - phi_d, dphi - dphi_d, ddphi_d,
                      f0phi + S[S_ESO + 3 * Z_N + Z_3], 1.0 / Ixx, 0.0, 0.0, 0.0)
    ty, sth = nt_law(P, K_NT_TH, th - th_d, dth - dth_d, ddth_d,
                     f0th + S[S_ESO + 4 * Z_N + Z_3], 1.0 / Iyy, 0.0, 0.0, 0.0)
    tz, spsi = nt_law(P, K_NT_PSI, wrap(psi - psi_d), dpsi - dpsi_d, ddpsi_d,
                      f0psi + S[S_ESO + 5 * Z_N + Z_3], 1.0 / Izz, 0.0, 0.0, 0.0)
    clip_wrench(P, T, tx, ty, tz, out)
    # ESO step with what was actually commanded (after the limits); position f0 + b0 u is the
    # acceleration the thrust gives at the *measured* attitude, (U_F/m) R e_z − g e_z − drag
    T = out[O_CMD]
    tx = out[O_CMD + 1]
    ty = out[O_CMD + 2]
    tz = out[O_CMD + 3]
    sf = math.sin(phi)
    cf = math.cos(phi)
    st = math.sin(th)
    ct = math.cos(th)
    ss = math.sin(psi)
    cs = math.cos(psi)
    a = T / m
    out[O_TEL + 6] = _eso_update(P, S, 0, x, a * (cf * st * cs + sf * ss) + f0x)
    out[O_TEL + 7] = _eso_update(P, S, 1, y, a * (cf * st * ss - sf * cs) + f0y)
    out[O_TEL + 8] = _eso_update(P, S, 2, z, a * cf * ct + f0z)
    out[O_TEL + 9] = _eso_update(P, S, 3, phi, f0phi + tx / Ixx)
    out[O_TEL + 10] = _eso_update(P, S, 4, th, f0th + ty / Iyy)
    out[O_TEL + 11] = _eso_update(P, S, 5, psi, f0psi + tz / Izz)
    write_surfaces(out, sx, sy, sz, sphi, sth, spsi, phi_d, th_d, psi_d)
