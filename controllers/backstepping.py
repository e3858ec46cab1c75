"""Backstepping sliding-mode reconfigurable controller of seed 001 (§3.2, eq. 28; SPEC §4.3).

Attitude law (seed 001 eq. 28), per channel of η = (φ, θ, ψ), with the small-angle kinematics
η̇ ≈ ω the paper uses (T ≈ I):

    z₁ = η − η_d,   α_v = η̇_d − C z₁ (virtual control),   z₂ = η̇ − α_v = ż₁ + C z₁,
    σ = A z₁ + z₂,
    η̈_cmd = −A (z₂ − C z₁) − F + η̈_d − C ż₁ − H (σ + α sgn σ),     τ = J η̈_cmd,

so that σ̇ = −H (σ + α sgn σ). The paper does not print σ; σ = A z₁ + z₂ is the surface for which
eq. 28 is exactly that reaching law (ż₁ = z₂ − C z₁, so A ż₁ = A(z₂ − C z₁)), and it matches the
terms of eq. 24. F = −J⁻¹ (ω × J ω) is the lumped rigid-body term (for diagonal J, seed 002 eq. 7:
F = [(I_y − I_z)/I_x q r, (I_z − I_x)/I_y p r, (I_x − I_y)/I_z p q]). ``boundary > 0`` replaces
sgn σ by sat(σ / boundary) against chattering (our choice; 0 gives the paper's sgn). The paper
prints no gain values: the defaults are ours (angular-acceleration units, so they carry over
between airframes).

What we add (the paper flies attitude only): an outer PID position loop producing the desired
acceleration, mapped to thrust and tilt as in the seed 000/002 cascade (SPEC §4.1 eq. 28):
U_F = m √(U_x² + U_y² + (U_z + g)²), φ_d = asin(m (U_x sψ − U_y cψ) / U_F),
θ_d = atan((U_x cψ + U_y sψ) / (U_z + g)), with a feed-forward of the in-plane force the tilted
rotors produce (B6's F_x, F_y rows, last step's commands and gains, rotated by the measured yaw)
removed from U while yaw is controlled. η̇_d for roll and pitch is a filtered (dirty)
derivative of φ_d, θ_d; η̈_d for them is 0; yaw uses the reference's rate and acceleration.

Reconfiguration (``reconfigure=True``, the default), through the allocation below:

* every step the bank's estimates ĝ set the allocation gains (eq. 22; the paper also corrects
  the controller for healthy-class fluctuations);
* a rotor diagnosed as failed (class 2) is removed (eq. 25), and yaw is dropped if needed
  (eqs. 26–27);
* while a rotor is in the gain-fault class, the eq. 24 criterion is checked on every step; if it
  fails continuously for ``eq24_hold`` seconds, while the trim allocation is itself close to a
  limit (``eq24_trim_margin``, our guard), the rotor with the largest β̂ is switched off and
  handled as failed (only while no rotor has been removed yet).

With yaw dropped the yaw channel is free (no yaw torque demand, ψ_d := measured ψ for the position
loop) and the roll/pitch channels are computed in the body frame rotated about z_b so that x lies
on the failed arm (eq. 27): the attitude errors, rates, F and η̈_d of roll/pitch are rotated into
that frame (small-angle: body-axis rotations ≈ Euler-angle errors), the law is applied per rotated
channel and the torque is rotated back.

``diag=None`` (no bank) or ``reconfigure=False``: nominal allocation (all gains 1, no removal).

The allocation itself (seed 001 §3.2, eqs. 20–27: modes, eq. 22's two weightings, eq. 23, our
reading of eq. 24, the allocator settings) is :mod:`controllers.reconfig_law`: ``@njit``
functions this law calls on the first ``P_ALLOC_N``/``S_ALLOC_N`` slots of its vectors, a module
that does not import this one. :class:`controllers.reconfig.ReconfigAllocator` is a Python
handle on them (stand-alone, or ``BacksteppingSMC.alloc`` on the controller's own state).

The law written once
--------------------

Everything above is :func:`step` and the ``@njit`` functions it calls (the one-law form of
:mod:`controllers.template`): :meth:`BacksteppingSMC.compute` and the compiled callback run the
same machine code. Its arithmetic keeps the float semantics of the Python controller it replaced
where that is free: ``min``/``max`` are numba's, which follow Python's rule for two floats;
NumPy's NaN rules where that code used NumPy (``np.sign``, ``np.argmin``); ``x ** 2`` written
``x * x``. ``math.hypot`` is libm's (numba's), not CPython's correctly rounded one: a last-bit
difference that changes no shipped trace by more than 4e-15 (``docs/performance.md``, "One copy
of each law"). The allocation's own rules are in :mod:`controllers.reconfig_law`.

Events (rotor removed, rotor switched off) are recorded in ``S`` (``S_EV``: time, kind, rotor,
ξ̂, yaw dropped); :func:`events` formats them (``BacksteppingSMC.events``).

Parameter vector ``P`` (float64, ``P_N``): the allocation's ``P_ALLOC_N`` slots
(:mod:`controllers.reconfig_law`: ``P_NU``, settings, ``B4``, limits, rotated rows), then the
controller's; per-actuator blocks have ``NU_MAX`` slots, matrix rows stride ``NU_MAX``:

==============  ============  =========================================================
offset          size          content
==============  ============  =========================================================
P_DT            1             control period, s
P_M, P_GRAV     1, 1          nominal mass (kg), gravity (m/s²)
P_J, P_JINV     9, 9          inertia J and J⁻¹, row-major
P_KP/KD/KI      3, 3, 3       position PID gains
P_ILIM          1             i_limit
P_MAXTILT       1             max_tilt, rad
P_C/A/H/ALPHA   3 each        eq. 28 gains per channel
P_BL            1             boundary (0: sgn)
P_DTAU          1             deriv_tau
P_HOLD          1             eq24_hold, s
P_TRIM_MARGIN   1             eq24_trim_margin
P_YAW_DAMP      1             yaw_rate_damping, 1/s
P_RECONF        1             reconfigure (1/0)
P_HA3, P_HA2    1, 1          ‖Hα‖ over 3 and over 2 channels (eq. 24's left-hand side)
P_SINMT         1             sin(max_tilt)
P_DA            1             dirty-derivative weight dt / (deriv_tau + dt), or 0
P_HASLAT        1             the airframe has in-plane rotor forces (1/0)
P_BLAT          2 × NU_MAX    B6 rows Fx, Fy
P_DOB           1             disturbance_observer: the position DOB's bandwidth L (0: off)
P_DOB_LIM       1             dob_limit, m/s²
==============  ============  =========================================================

State vector ``S`` (float64, ``S_N``): the allocation's ``S_ALLOC_N`` slots
(:mod:`controllers.reconfig_law`: active rotors, yaw drop and its frame, ĝ, commands, k̃, ξ̂, the
allocation matrix, cond(B); ``ReconfigAllocator.reset`` restores only them), then the
controller's:

==============  ============  =========================================================
offset          size          content
==============  ============  =========================================================
S_INTEG         3             position integrator
S_PREV_OK       1             1 once the previous φ_d, θ_d are set (0 after reset)
S_PREV          2             previous (φ_d, θ_d)
S_TRATE         2             filtered (φ̇_d, θ̇_d)
S_FAIL_OK       1             1 while the eq. 24 failure timer runs
S_FAIL_SINCE    1             its start, s
S_CLASSES       NU_MAX        last diagnosis' classes
S_MAXCLASS      1             their maximum
S_FLAT          2             body in-plane force of the last trim allocation (F_x, F_y), N
S_NEV           1             number of recorded events
S_EV            NU_MAX × 5    events: t, kind (0 removed, 1 switched off), rotor, ξ̂, yaw dropped
S_DOB           3             position DOB state z (d̂ = z + L v; :mod:`controllers.smc`)
==============  ============  =========================================================

At most one event per rotor can occur (each removes an active rotor), so ``NU_MAX`` slots hold
all of them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import numpy as np
from numba import njit

from controllers.reconfig import ReconfigAllocator
from controllers.reconfig_law import (
    P_ALLOC_N,
    P_NU,
    S_ACTIVE,
    S_ALLOC_N,
    S_COND,
    S_EST,
    S_FC,
    S_FS,
    S_MODE,
    S_NFAILED,
    S_UG,
    S_XI,
    S_YAWDROP,
    _allocate,
    _eq24_rhs,
    _fail,
    _set_gains,
    _trim_command,
    _trim_margin,
    pack_allocator,
)
from controllers.smc import check_dob, dob_estimate, dob_update, tilt_acceleration
from uav_mj.config import rng
from uav_mj.control import KernelController
from uav_mj.control.controller import ControllerContext
from uav_mj.control.layout import (
    A_CLASS,
    A_DIAG,
    A_T,
    M_EULER,
    M_OMEGA,
    M_POS,
    M_VEL,
    NU_MAX,
    O_RPY,
    O_TEL,
    R_ACC,
    R_POS,
    R_VEL,
    R_YAW,
    R_YAW_ACC,
    R_YAW_RATE,
)
from uav_mj.errors import ConfigError

__all__ = ["P_N", "S_N", "BacksteppingSMC", "BacksteppingSMCGains", "events", "pack", "step",
           "unpack"]

Vec3 = tuple[float, float, float]

@dataclass(frozen=True)
class BacksteppingSMCGains:
    """Gains of :class:`BacksteppingSMC` (seed 001 prints none; these are ours).

    Attributes
    ----------
    reconfigure : bool
        Use the bank's diagnosis (gain correction, rotor removal, yaw dropping). False: nominal.
    kp_pos, kd_pos, ki_pos : 3 floats
        Position PID on (x, y, z), 1/s², 1/s, 1/s³.
    i_limit : float
        Clamp of the integral term's acceleration, m/s².
    max_tilt : float
        Limit of φ_d and θ_d, rad.
    C, A, H : 3 floats
        Virtual-control gain, surface gain and reaching gain per channel (φ, θ, ψ), 1/s.
    alpha : 3 floats
        Switching gain α per channel, rad/s (the term is H α sgn σ).
    boundary : float
        Boundary layer of sat(σ/boundary), rad/s; 0 uses the paper's sgn.
    deriv_tau : float
        Time constant of the dirty derivative giving φ̇_d, θ̇_d, s (0: η̇_d = 0).
    weighting : str
        Allocation weighting, ``"scaled"`` or ``"paper"`` (module docstring, eq. 22).
    eq24_hold : float
        How long the eq. 24 criterion must fail before a gain-faulted rotor is switched off, s.
    eq24_trim_margin : float
        Guard (ours): eq. 24 failures count only while the trim allocation (weight only) leaves
        some rotor closer than this fraction of the mean trim thrust to a command limit, i.e.
        while the gain fault itself has eaten the allocation's margin. Without it, saturation
        from a second, not yet diagnosed fault would switch off the wrong rotor.
    yaw_drop_fraction : float
        Passed to the allocator (rotor near zero thrust ⇒ drop yaw).
    yaw_rate_damping : float
        Ours, 1/s. With yaw dropped the paper leaves the yaw torque free and the hex spins up
        (≈ 10 rad/s within 3 s of a failure in MuJoCo, where the small-angle attitude loop then
        loses roll/pitch). With k > 0 the controller asks τz = −I_z k r and the allocator
        realises it only in the null space of the kept rows (thrust, roll, pitch), as far as
        the rotor limits allow: the yaw angle stays given up, its rate is damped with what is
        left. 0 (default): the paper's eqs. 26-28 as printed.
    disturbance_observer : float
        Ours, rad/s: bandwidth L of the position disturbance observer of the outer loop
        (``controllers/smc.py``, "position DOB"). ``ki_pos`` alone holds the hover through an
        undiagnosed loss only slowly (docs/seed001.md, "Holding position without a
        diagnosis"). 0 (default): off, the outer PID as before.
    dob_limit : float
        Clamp of the disturbance estimate per world axis, m/s² (anti-windup).
    """

    reconfigure: bool = True
    kp_pos: Vec3 = (2.0, 2.0, 4.0)
    kd_pos: Vec3 = (2.5, 2.5, 4.0)
    ki_pos: Vec3 = (0.3, 0.3, 1.0)
    i_limit: float = 2.0
    max_tilt: float = 0.5
    C: Vec3 = (6.0, 6.0, 3.0)
    A: Vec3 = (6.0, 6.0, 3.0)
    H: Vec3 = (15.0, 15.0, 8.0)
    alpha: Vec3 = (0.2, 0.2, 0.2)
    boundary: float = 0.2
    deriv_tau: float = 0.03
    weighting: str = "scaled"
    eq24_hold: float = 0.05
    eq24_trim_margin: float = 0.25
    yaw_drop_fraction: float = 0.05
    yaw_rate_damping: float = 0.0
    disturbance_observer: float = field(default=0.0, metadata=rng(ge=0, doc="rad/s, 0 = off"))
    dob_limit: float = field(default=3.0, metadata=rng(gt=0, doc="m/s², per axis"))

    def __post_init__(self) -> None:
        for key in ("kp_pos", "kd_pos", "ki_pos", "C", "A", "H", "alpha"):
            v = getattr(self, key)
            if len(v) != 3 or not all(x >= 0 for x in v):  # (NaN too)
                raise ConfigError(f"needs 3 non-negative values, got {v!r}",
                                  key=f"controller.gains.{key}")
        for key in ("i_limit", "boundary", "deriv_tau", "eq24_hold", "eq24_trim_margin",
                    "yaw_drop_fraction", "yaw_rate_damping"):
            if not getattr(self, key) >= 0:
                raise ConfigError(f"must be ≥ 0, got {getattr(self, key)!r}",
                                  key=f"controller.gains.{key}")
        if not 0 < self.max_tilt < math.pi / 2:
            raise ConfigError(f"max_tilt must be in (0, π/2), got {self.max_tilt!r}",
                              key="controller.gains.max_tilt")
        if self.weighting not in ("scaled", "paper"):
            raise ConfigError(f"weighting must be 'scaled' or 'paper', got {self.weighting!r}",
                              key="controller.gains.weighting")

    @classmethod
    def from_dict(cls, d: dict) -> BacksteppingSMCGains:
        names = {f.name for f in fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ConfigError(f"unknown key(s) {sorted(unknown)}; expected some of "
                              f"{sorted(names)}", key="controller.gains")
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})



class BacksteppingSMC(KernelController):
    """Seed 001 backstepping SMC with reconfiguring allocation; returns rotor thrusts (nu,).

    ``alloc`` (a :class:`controllers.reconfig.ReconfigAllocator` on this controller's state)
    and ``events`` read the law's state: current after every ``compute`` and, after a compiled
    flight, once the simulation has called ``sync``.
    """

    name = "backstepping_smc"
    output = "actuators"
    kernel = __name__  # this module's pack/step/unpack are the law
    Gains = BacksteppingSMCGains

    telemetry_names = (
        "sigma_roll", "sigma_pitch", "sigma_yaw",
        "z1_roll", "z1_pitch", "z1_yaw",
        "thrust_cmd", "xi_hat", "eq24_margin", "alloc_mode",
    )

    def __init__(self, ctx: ControllerContext, gains: BacksteppingSMCGains | None = None):
        super().__init__(ctx, gains if gains is not None else BacksteppingSMCGains())
        self.gains = self.g
        p = ctx.params
        if p.kind != "rotor":
            raise ConfigError(f"backstepping_smc needs a rotor airframe, got {p.airframe!r} "
                              f"(kind {p.kind!r})", key="controller")
        if p.nu > NU_MAX:
            raise ConfigError(f"{p.nu} actuators, the law handles at most {NU_MAX}",
                              key="controller")
        self.p = p
        self.dt = float(ctx.dt)
        self.J = np.asarray(p.inertia, dtype=float)
        self.Jinv = np.linalg.inv(self.J)
        g = self.gains
        self._B_lat = np.asarray(p.B6, dtype=float)[:2]
        self._has_lateral = bool(np.any(np.abs(self._B_lat) > 1e-12))
        # per-step constants of the law, evaluated once (Python's math: the values the Python
        # controller computed)
        H, alpha = g.H, g.alpha
        self._h_alpha3 = math.sqrt(sum((H[k] * alpha[k]) ** 2 for k in range(3)))
        self._h_alpha2 = math.hypot(H[0] * alpha[0], H[1] * alpha[1])
        self._sin_max_tilt = math.sin(g.max_tilt)
        self._deriv_a = self.dt / (g.deriv_tau + self.dt) if g.deriv_tau > 0 else 0.0
        check_dob(g.disturbance_observer, g.dob_limit, self.dt)
        self.reset()
        self.alloc = ReconfigAllocator.of(self)

    @property
    def events(self) -> list[tuple[float, str]]:
        """``(t, text)`` per reconfiguration event: rotor removed, rotor switched off."""
        return events(self._S)


# --- P: the allocation's P_ALLOC_N slots (controllers.reconfig_law), then the controller's -----
P_DT = P_ALLOC_N
P_M = P_DT + 1
P_GRAV = P_M + 1
P_J = P_GRAV + 1
P_JINV = P_J + 9
P_KP = P_JINV + 9
P_KD = P_KP + 3
P_KI = P_KD + 3
P_ILIM = P_KI + 3
P_MAXTILT = P_ILIM + 1
P_C = P_MAXTILT + 1
P_A = P_C + 3
P_H = P_A + 3
P_ALPHA = P_H + 3
P_BL = P_ALPHA + 3
P_DTAU = P_BL + 1
P_HOLD = P_DTAU + 1
P_TRIM_MARGIN = P_HOLD + 1
P_YAW_DAMP = P_TRIM_MARGIN + 1
P_RECONF = P_YAW_DAMP + 1
P_HA3 = P_RECONF + 1
P_HA2 = P_HA3 + 1
P_SINMT = P_HA2 + 1
P_DA = P_SINMT + 1
P_HASLAT = P_DA + 1
P_BLAT = P_HASLAT + 1
P_DOB = P_BLAT + 2 * NU_MAX  # disturbance_observer (L, rad/s; 0 = off)
P_DOB_LIM = P_DOB + 1  # dob_limit
P_N = P_DOB + 2

# --- S: the allocation's S_ALLOC_N slots (controllers.reconfig_law), then the controller's -----
S_INTEG = S_ALLOC_N
S_PREV_OK = S_INTEG + 3
S_PREV = S_PREV_OK + 1
S_TRATE = S_PREV + 2
S_FAIL_OK = S_TRATE + 2
S_FAIL_SINCE = S_FAIL_OK + 1
S_CLASSES = S_FAIL_SINCE + 1
S_MAXCLASS = S_CLASSES + NU_MAX
S_FLAT = S_MAXCLASS + 1
S_NEV = S_FLAT + 2
S_EV = S_NEV + 1
EV_W = 5
S_DOB = S_EV + NU_MAX * EV_W  # the position DOB's state z (3), zero after reset()
S_N = S_DOB + 3

EV_REMOVED = 0
EV_SWITCHED_OFF = 1


# --- NumPy-semantics scalar helper ---------------------------------------------------


@njit(cache=True)
def _sign(x):
    # np.sign: NaN stays NaN, ±0 gives 0
    if x > 0.0:
        return 1.0
    if x < 0.0:
        return -1.0
    if x == 0.0:
        return 0.0
    return x


@njit(cache=True)
def _record(S, t, kind, i, xi, dropped):
    """Append an event to ``S_EV`` (formatted by :func:`events`)."""
    n = int(S[S_NEV])
    if n < NU_MAX:
        b = S_EV + EV_W * n
        S[b] = t
        S[b + 1] = kind
        S[b + 2] = i
        S[b + 3] = xi
        S[b + 4] = 1.0 if dropped else 0.0
        S[S_NEV] = n + 1


# --- controller --------------------------------------------------------------------------------


@njit(cache=True)
def _reconfigure(P, S, t, aux):
    """Act on the diagnosis: every class-2 rotor still active is removed (eq. 25, yaw dropped
    if needed, eqs. 26–27), the classes are kept for eq. 24, the gains set (eq. 22)."""
    nu = int(P[P_NU])
    mx = aux[A_CLASS]
    for j in range(1, nu):
        mx = max(mx, aux[A_CLASS + j])
    S[S_MAXCLASS] = float(int(mx))
    if int(mx) >= 2:
        for j in range(nu):
            # one rotor's removal never deactivates another: the live flag is the snapshot's
            if aux[A_CLASS + j] == 2 and S[S_ACTIVE + j] != 0.0:
                dropped = _fail(P, S, j)
                _record(S, t, EV_REMOVED, j, 0.0, dropped)
    for j in range(nu):
        S[S_CLASSES + j] = aux[A_CLASS + j]
    _set_gains(P, S, aux)


@njit(cache=True)
def _check_eq24(P, S, t, h_alpha, demand, Fz):
    """Eq. 24 for the last allocation, ‖Hα‖ ≥ cond(B) ξ̂ ‖A(z₂ − C z₁) + F − η̈_d + C ż₁‖, and
    the switch-off of a gain-faulted rotor when it keeps failing; returns lhs − rhs."""
    xi = S[S_XI]
    if xi <= 0:  # no saturation: the criterion holds
        S[S_FAIL_OK] = 0.0
        return h_alpha - 0.0
    rhs = _eq24_rhs(S[S_COND], xi, demand)
    ok = h_alpha >= rhs
    # a second rotor is never switched off: with one already removed the airframe has no
    # redundancy left (the paper's criterion is for a gain fault on an otherwise healthy hex)
    if ok or S[S_MAXCLASS] < 1 or S[S_NFAILED] > 0:
        S[S_FAIL_OK] = 0.0
        return h_alpha - rhs
    nu = int(P[P_NU])
    i_min = -1
    gmin = 0.0
    for j in range(nu):
        if S[S_CLASSES + j] == 1 and S[S_ACTIVE + j] != 0.0:
            # the gain-faulted rotor with the smallest ĝ (largest β̂); np.argmin semantics:
            # the first minimum, or the first NaN
            g = S[S_EST + j]
            if i_min < 0 or (gmin == gmin and (g != g or g < gmin)):
                i_min, gmin = j, g
    # our guard: failures count only while the trim allocation itself is near a limit (the
    # gain fault has eaten the margin), so saturation from a second, not yet diagnosed fault
    # does not switch off the wrong rotor
    if i_min < 0 or _trim_margin(P, S, Fz) >= P[P_TRIM_MARGIN]:
        S[S_FAIL_OK] = 0.0
        return h_alpha - rhs
    if S[S_FAIL_OK] == 0.0:  # the failure must persist eq24_hold seconds
        S[S_FAIL_OK] = 1.0
        S[S_FAIL_SINCE] = t
    elif t - S[S_FAIL_SINCE] >= P[P_HOLD] - 1e-9:
        dropped = _fail(P, S, i_min)
        _record(S, t, EV_SWITCHED_OFF, i_min, S[S_XI], dropped)
        S[S_FAIL_OK] = 0.0
    return h_alpha - rhs


@njit(cache=True)
def _wrap(a):
    """Angle wrapped to (−π, π]."""
    return math.atan2(math.sin(a), math.cos(a))


@njit(cache=True)
def step(P, S, meas, ref, aux, out) -> None:
    """One control step; ``S`` updated in place, rotor commands, desired attitude and telemetry
    in ``out``. Scalar arithmetic on 3-vectors; the allocation is a product with ``S_MFULL``."""
    t = aux[A_T]
    reconf = P[P_RECONF] != 0.0
    if reconf and aux[A_DIAG] != 0.0:
        _reconfigure(P, S, t, aux)
    yaw_free = S[S_YAWDROP] != 0.0
    roll, pitch, yaw = meas[M_EULER], meas[M_EULER + 1], meas[M_EULER + 2]
    wx, wy, wz = meas[M_OMEGA], meas[M_OMEGA + 1], meas[M_OMEGA + 2]
    px, py, pz = meas[M_POS], meas[M_POS + 1], meas[M_POS + 2]
    vx, vy, vz = meas[M_VEL], meas[M_VEL + 1], meas[M_VEL + 2]
    rpx, rpy, rpz = ref[R_POS], ref[R_POS + 1], ref[R_POS + 2]
    rvx, rvy, rvz = ref[R_VEL], ref[R_VEL + 1], ref[R_VEL + 2]
    rax, ray, raz = ref[R_ACC], ref[R_ACC + 1], ref[R_ACC + 2]
    dt = P[P_DT]
    m = P[P_M]
    grav = P[P_GRAV]

    # --- outer position loop (our addition) → U_F, φ_d, θ_d -----------------------------------
    kp0, kp1, kp2 = P[P_KP], P[P_KP + 1], P[P_KP + 2]
    kd0, kd1, kd2 = P[P_KD], P[P_KD + 1], P[P_KD + 2]
    ki0, ki1, ki2 = P[P_KI], P[P_KI + 1], P[P_KI + 2]
    lim = P[P_ILIM]
    e0, e1, e2 = rpx - px, rpy - py, rpz - pz
    i0 = S[S_INTEG] + e0 * dt
    i1 = S[S_INTEG + 1] + e1 * dt
    i2 = S[S_INTEG + 2] + e2 * dt
    it0, it1, it2 = ki0 * i0, ki1 * i1, ki2 * i2
    # anti-windup: clamp and keep the state consistent
    if it0 > lim or it0 < -lim:
        it0 = lim if it0 > 0 else -lim
        i0 = it0 / ki0
    if it1 > lim or it1 < -lim:
        it1 = lim if it1 > 0 else -lim
        i1 = it1 / ki1
    if it2 > lim or it2 < -lim:
        it2 = lim if it2 > 0 else -lim
        i2 = it2 / ki2
    S[S_INTEG], S[S_INTEG + 1], S[S_INTEG + 2] = i0, i1, i2
    U0 = rax + kp0 * e0 + kd0 * (rvx - vx) + it0
    U1 = ray + kp1 * e1 + kd1 * (rvy - vy) + it1
    U2 = raz + kp2 * e2 + kd2 * (rvz - vz) + it2
    # position DOB (ours, off at L = 0): ask for U − d̂
    L = P[P_DOB]
    dx = dy = dz = 0.0
    if L > 0.0:
        dx, dy, dz = dob_estimate(S, S_DOB, L, P[P_DOB_LIM], vx, vy, vz)
        U0 -= dx
        U1 -= dy
        U2 -= dz
    ffx = ffy = 0.0
    cy, sy = math.cos(yaw), math.sin(yaw)
    if not yaw_free:
        # feed-forward of the in-plane body force the tilted rotors' trim thrusts produced
        # on the last step (B6's Fx, Fy rows with the allocation's gains): uneven thrusts
        # after a gain fault leave one the integral would remove only slowly. Not with yaw
        # free: the force then spins with the body and averages out, while chasing it would
        # make the tilt command rotate at the spin rate (tried with the yaw-rate damping's
        # slow spin in MuJoCo: a smaller position error, but larger roll/pitch tracking
        # errors after a failure and more tilt when no thrust margin is left; kept off)
        fx, fy = S[S_FLAT], S[S_FLAT + 1]
        ffx = (cy * fx - sy * fy) / m
        ffy = (sy * fx + cy * fy) / m
        U0 -= ffx
        U1 -= ffy
    psi_d = yaw if yaw_free else ref[R_YAW]
    gz = max(U2 + grav, 0.2 * grav)  # never ask for less than 0.2 g upwards
    UF = m * math.sqrt(U0 * U0 + U1 * U1 + gz * gz)
    cp, sp = math.cos(psi_d), math.sin(psi_d)
    st = P[P_SINMT]
    mt = P[P_MAXTILT]
    phi_d = math.asin(min(max(m * (U0 * sp - U1 * cp) / UF, -st), st))
    theta_d = min(max(math.atan((U0 * cp + U1 * sp) / gz), -mt), mt)
    if L > 0.0:
        # the model acceleration of the command: thrust along the desired attitude plus the
        # in-plane force the feed-forward expects; a limit (tilt, 0.2 g, a rotor clipped on
        # the last step: ξ̂ > 0) freezes the DOB
        ax_c, ay_c, az_c = tilt_acceleration(UF, m, grav, phi_d, theta_d, psi_d)
        sphi = m * (U0 * sp - U1 * cp) / UF
        frozen = (gz != U2 + grav or sphi > st or sphi < -st or abs(theta_d) >= mt
                  or S[S_XI] > 0.0)
        dob_update(S, S_DOB, L, P[P_DOB_LIM], dt, vx, vy, vz, dx, dy, dz, ax_c + ffx,
                   ay_c + ffy, az_c, frozen)
    # η̇_d of roll, pitch: dirty derivative of φ_d, θ_d (time constant deriv_tau)
    if P[P_DTAU] > 0 and S[S_PREV_OK] != 0.0:
        a = P[P_DA]
        r0, r1 = S[S_TRATE], S[S_TRATE + 1]
        r0 += a * ((phi_d - S[S_PREV]) / dt - r0)
        r1 += a * ((theta_d - S[S_PREV + 1]) / dt - r1)
        S[S_TRATE], S[S_TRATE + 1] = r0, r1
    S[S_PREV], S[S_PREV + 1] = phi_d, theta_d
    S[S_PREV_OK] = 1.0
    out[O_RPY], out[O_RPY + 1], out[O_RPY + 2] = phi_d, theta_d, psi_d

    # --- attitude backstepping SMC (eq. 28) -------------------------------------------------
    z10, z11, z12 = roll - phi_d, pitch - theta_d, _wrap(yaw - psi_d)
    ed0, ed1 = S[S_TRATE], S[S_TRATE + 1]
    if yaw_free:
        ed2 = 0.0
        edd0 = edd1 = edd2 = 0.0
    else:
        ed2 = ref[R_YAW_RATE]
        edd0 = edd1 = 0.0
        edd2 = ref[R_YAW_ACC]
    # F = −J⁻¹ (ω × Jω), the lumped rigid-body term
    J00, J01, J02 = P[P_J], P[P_J + 1], P[P_J + 2]
    J10, J11, J12 = P[P_J + 3], P[P_J + 4], P[P_J + 5]
    J20, J21, J22 = P[P_J + 6], P[P_J + 7], P[P_J + 8]
    hx = J00 * wx + J01 * wy + J02 * wz
    hy = J10 * wx + J11 * wy + J12 * wz
    hz = J20 * wx + J21 * wy + J22 * wz
    cx, cyy, cz = wy * hz - wz * hy, wz * hx - wx * hz, wx * hy - wy * hx
    I00, I01, I02 = P[P_JINV], P[P_JINV + 1], P[P_JINV + 2]
    I10, I11, I12 = P[P_JINV + 3], P[P_JINV + 4], P[P_JINV + 5]
    I20, I21, I22 = P[P_JINV + 6], P[P_JINV + 7], P[P_JINV + 8]
    F0 = -(I00 * cx + I01 * cyy + I02 * cz)
    F1 = -(I10 * cx + I11 * cyy + I12 * cz)
    F2 = -(I20 * cx + I21 * cyy + I22 * cz)
    zd0, zd1, zd2 = wx - ed0, wy - ed1, wz - ed2  # η̇ ≈ ω (T ≈ I)
    if yaw_free:
        # roll/pitch channels in the failed-arm frame (eq. 27); yaw channel unused
        c, s_ = S[S_FC], S[S_FS]
        z10, z11 = c * z10 + s_ * z11, -s_ * z10 + c * z11
        zd0, zd1 = c * zd0 + s_ * zd1, -s_ * zd0 + c * zd1
        F0, F1 = c * F0 + s_ * F1, -s_ * F0 + c * F1
        edd0, edd1 = c * edd0 + s_ * edd1, -s_ * edd0 + c * edd1
    C0, C1, C2 = P[P_C], P[P_C + 1], P[P_C + 2]
    A0, A1, A2 = P[P_A], P[P_A + 1], P[P_A + 2]
    bl = P[P_BL]
    # per channel: z₂, σ, the bracket of eq. 24 (dm) and the commanded acceleration
    z2 = zd0 + C0 * z10
    s0 = A0 * z10 + z2
    dm0 = A0 * (z2 - C0 * z10) + F0 - edd0 + C0 * zd0
    z2 = zd1 + C1 * z11
    s1 = A1 * z11 + z2
    dm1 = A1 * (z2 - C1 * z11) + F1 - edd1 + C1 * zd1
    z2 = zd2 + C2 * z12
    s2 = A2 * z12 + z2
    dm2 = A2 * (z2 - C2 * z12) + F2 - edd2 + C2 * zd2
    # sat(σ/boundary) against chattering; boundary = 0 is the paper's sgn
    if bl > 0:
        sw0 = min(max(s0 / bl, -1.0), 1.0)
        sw1 = min(max(s1 / bl, -1.0), 1.0)
        sw2 = min(max(s2 / bl, -1.0), 1.0)
    else:
        sw0, sw1, sw2 = _sign(s0), _sign(s1), _sign(s2)
    a0 = -dm0 - P[P_H] * (s0 + P[P_ALPHA] * sw0)
    a1 = -dm1 - P[P_H + 1] * (s1 + P[P_ALPHA + 1] * sw1)
    a2 = -dm2 - P[P_H + 2] * (s2 + P[P_ALPHA + 2] * sw2)
    if yaw_free:
        # the torque back from the failed-arm frame; eq. 24 over the two kept channels
        c, s_ = S[S_FC], S[S_FS]
        a0, a1, a2 = c * a0 - s_ * a1, s_ * a0 + c * a1, 0.0
        h_alpha = P[P_HA2]
        demand_norm = math.hypot(dm0, dm1)
    else:
        h_alpha = P[P_HA3]
        demand_norm = math.sqrt(dm0 * dm0 + dm1 * dm1 + dm2 * dm2)
    tx = J00 * a0 + J01 * a1 + J02 * a2
    ty = J10 * a0 + J11 * a1 + J12 * a2
    # yaw free: given up; optionally its rate damped in the allocator's null space (ours)
    tz = -J22 * P[P_YAW_DAMP] * wz if yaw_free else J20 * a0 + J21 * a1 + J22 * a2

    _allocate(P, S, UF, tx, ty, tz, out)
    if P[P_HASLAT] != 0.0:
        # B_lat (ĝ u_trim): the in-plane force of the *trim* allocation (weight only), the
        # steady part left by uneven thrusts after a gain fault. Not the commanded u: its
        # attitude-control part, fed back through φd, θd and their derivative, closes a fast
        # loop that oscillated at 4 Hz with the scaled weighting and a 40 % loss
        # (docs/seed001.md)
        nu = int(P[P_NU])
        f0 = 0.0
        f1 = 0.0
        for j in range(nu):
            ut = _trim_command(P, S, j, UF)
            x = S[S_UG + j] * ut
            f0 += P[P_BLAT + j] * x
            f1 += P[P_BLAT + NU_MAX + j] * x
        S[S_FLAT], S[S_FLAT + 1] = f0, f1
    margin = _check_eq24(P, S, t, h_alpha, demand_norm, UF) if reconf else 0.0
    # telemetry; a non-finite eq. 24 margin (inf cond(B): no rotor left) is logged as −1e9
    out[O_TEL], out[O_TEL + 1], out[O_TEL + 2] = s0, s1, s2
    out[O_TEL + 3], out[O_TEL + 4], out[O_TEL + 5] = z10, z11, z12
    out[O_TEL + 6], out[O_TEL + 7] = UF, S[S_XI]
    out[O_TEL + 8] = margin if math.isfinite(margin) else -1e9
    out[O_TEL + 9] = S[S_MODE]


# --- Python side: constants and initial state, state → events ---------------------------------


def pack(ctrl: BacksteppingSMC) -> tuple[np.ndarray, np.ndarray]:
    """``(P, S0)`` of a :class:`BacksteppingSMC`: its constants and the state after ``reset()``
    (nominal allocation, no event, integrators and filters at zero)."""
    if not isinstance(ctrl, BacksteppingSMC):
        raise TypeError(f"pack needs a BacksteppingSMC, got {type(ctrl).__name__}")
    g, p = ctrl.gains, ctrl.p
    P, S = np.zeros(P_N), np.zeros(S_N)
    P[:P_ALLOC_N], S[:S_ALLOC_N] = pack_allocator(
        p, weighting=g.weighting, yaw_drop_fraction=g.yaw_drop_fraction,
        yaw_secondary=g.yaw_rate_damping > 0)
    nu = p.nu
    P[P_DT] = ctrl.dt
    P[P_M] = p.mass
    P[P_GRAV] = p.gravity
    P[P_J : P_J + 9] = ctrl.J.ravel()
    P[P_JINV : P_JINV + 9] = ctrl.Jinv.ravel()
    P[P_KP : P_KP + 3] = g.kp_pos
    P[P_KD : P_KD + 3] = g.kd_pos
    P[P_KI : P_KI + 3] = g.ki_pos
    P[P_ILIM] = g.i_limit
    P[P_MAXTILT] = g.max_tilt
    P[P_C : P_C + 3] = g.C
    P[P_A : P_A + 3] = g.A
    P[P_H : P_H + 3] = g.H
    P[P_ALPHA : P_ALPHA + 3] = g.alpha
    P[P_BL] = g.boundary
    P[P_DTAU] = g.deriv_tau
    P[P_HOLD] = g.eq24_hold
    P[P_TRIM_MARGIN] = g.eq24_trim_margin
    P[P_YAW_DAMP] = g.yaw_rate_damping
    P[P_RECONF] = 1.0 if g.reconfigure else 0.0
    P[P_HA3] = ctrl._h_alpha3
    P[P_HA2] = ctrl._h_alpha2
    P[P_SINMT] = ctrl._sin_max_tilt
    P[P_DA] = ctrl._deriv_a
    P[P_HASLAT] = 1.0 if ctrl._has_lateral else 0.0
    P[P_DOB] = g.disturbance_observer
    P[P_DOB_LIM] = g.dob_limit
    for r in range(2):
        P[P_BLAT + r * NU_MAX : P_BLAT + r * NU_MAX + nu] = ctrl._B_lat[r]
    return P, S


def events(S: np.ndarray) -> list[tuple[float, str]]:
    """The events recorded in ``S``, as ``(t, text)``."""
    res: list[tuple[float, str]] = []
    for n in range(int(S[S_NEV])):
        t, kind, i, xi, dropped = S[S_EV + EV_W * n : S_EV + EV_W * (n + 1)].tolist()
        tail = "; yaw dropped" if dropped else ""
        if kind == EV_REMOVED:
            res.append((t, f"rotor{int(i) + 1} removed (failure){tail}"))
        else:
            res.append((t, f"rotor{int(i) + 1} switched off (eq. 24 failed, ξ̂={xi:.2f}){tail}"))
    return res


def unpack(ctrl: BacksteppingSMC, S: np.ndarray, out: np.ndarray | None = None) -> None:
    """A kernel state flown elsewhere (the compiled callback) becomes the controller's own:
    ``events``, ``alloc``, ``desired_rpy`` and ``telemetry`` read it, ``compute`` continues."""
    ctrl.adopt(S, out)
