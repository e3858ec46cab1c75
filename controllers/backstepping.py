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

Reconfigurable allocation (seed 001 §3.2, eqs. 20–27), generic over ``nu`` rotors
--------------------------------------------------------------------------------

Notation. Our actuators take rotor thrust (N); the fault layer applies ``thrust_i = g_i × u_i``.
Seed 001's lift factor ratio k̂_i / k̄_i is the estimated gain ĝ_i, its K̂ = diag(ĝ), and its
Ω_i² (rotor speed squared, the input) is our command u_i. The effectiveness matrix ``B4`` (rows
Fz, τx, τy, τz, per newton of thrust) comes from :class:`uav_mj.params.NominalParams`; the
paper's B (eq. 21) is ``J⁻¹ B4[1:]`` (angular acceleration per newton), which only rescales rows.

Modes (``alloc_mode`` telemetry: 0 … 3):

``nominal`` / ``gain_fault``
    Pseudo-inverse allocation with the estimated gains (eq. 22). Default
    ``weighting="scaled"``: u = (B4 diag(ĝ))⁺ w, the minimum-norm command that produces w with the
    degraded rotors (a weak rotor gets a share ∝ ĝ², it is unloaded). ``weighting="paper"``: eq. 22
    as printed, u = diag(ĝ)⁻¹ B4⁺ w (the healthy thrust distribution, each command scaled up by
    1/ĝ: the weak rotor is driven towards saturation). Both give B4 diag(ĝ) u = w exactly when
    nothing saturates. Commands are then clipped to ``[ctrl_min, ctrl_max]``.
    Saturation-equivalent gain (eq. 23): a rotor that cannot reach its command acts as
    ``k̃_i = ĝ_i u_applied,i / u_cmd,i``; ξ̂ = ‖I − K̃ K̂⁻¹‖₂ = max_i |1 − u_applied,i / u_cmd,i|.
    The mode reads ``gain_fault`` from β̂ = 1 − ĝ ≥ 0.15 on an active rotor (seed 001's β̂).
``rotor_off``
    A failed (or switched-off) rotor's column is removed: B is 4 × (nu − 1) (eq. 25).
``yaw_dropped``
    When removing the rotor leaves another near zero or negative thrust at hover (the opposite
    rotor: seed 001 eq. 25 shows rotor 4 ≈ 0 when rotor 1 fails; in our tilted hex it is exactly
    0, because the null space of the 4×5 matrix has no component on rotor 4), yaw is given up:
    rows (Fz, τ_roll, τ_pitch) only, 3 × (nu − 1) (eq. 26), with roll/pitch expressed in a body
    frame rotated about z_b so that x_b lies along the failed arm (eq. 27: B̄₃ₓ₅). The rotation
    is orthogonal on the two torque rows, so the minimum-norm solution is the same as with the
    unrotated rows; what the frame changes is how the controller splits its roll/pitch channels
    (above), which is what the paper uses it for ("to avoid the asymmetry of B₃ₓ₅ in roll and
    pitch making the controller diverge"). "Near zero": below ``yaw_drop_fraction`` of the mean
    hover thrust, or the hover wrench not reachable at all.

Stability criterion (eq. 24). From V̇₂ = −‖σ‖ (‖Hα‖ − ρ̂ ξ̂ ρ̃ ‖A(z₂ − C z₁) + F − η̈_d + C ż₁‖)
− ZᵀQZ ≤ 0: the switching term must dominate the allocation mismatch. The paper writes
ρ̂ = √λmax(BᵀB), ρ̃ = √λmin(BᵀB); for a 3 × 6 B the latter is literally 0, and the bound it comes
from is ‖B (I − K̃K̂⁻¹) B⁺‖ ≤ ‖B‖ ξ̂ ‖B⁺‖, so we take ρ̃ = ‖B⁺‖ = 1 / σ_min(B): the criterion is
``‖Hα‖ ≥ cond(B) ξ̂ ‖demand‖`` with B = J⁻¹ B4[torque rows, active] diag(ĝ) (2 rows, in the
failed-arm frame, with yaw dropped). The controller switches a gain-faulted rotor off when it
keeps failing (guards above).

Allocator settings (not scenario gains): ``min_gain`` = 0.05, the lower clip of the gains used
for allocation (an active rotor at ĝ ≈ 0 should be failed); ``refresh_tol`` = 5e-3, the
pseudo-inverse is recomputed only when a gain moved by more than this (about 3σ of the bank's
converged estimate noise, so it is not rebuilt on noise every step); ``yaw_secondary`` (ours, on
when ``yaw_rate_damping > 0``): with yaw dropped, the yaw torque the controller still passes is
realised as a *secondary* objective, in the null space of the three kept rows, scaled back so
that no command leaves its limits (``yaw_fraction`` = the λ used); roll, pitch and thrust are
never traded for it. :class:`controllers.reconfig.ReconfigAllocator` is a Python handle on these
functions (stand-alone, or ``BacksteppingSMC.alloc`` on the controller's own state).

The law written once
--------------------

Everything above is :func:`step` and the ``@njit`` functions it calls (the one-law form of
:mod:`controllers.template`): :meth:`BacksteppingSMC.compute` and the compiled callback run the
same machine code. Its arithmetic keeps the float semantics of the Python controller it replaced
(the traces recorded then are reproduced): ``min``/``max`` of two floats as CPython's
(:func:`~controllers.compiled._pymath.pmin`/``pmax``), NumPy's NaN rules where that code used
NumPy (``_npmin``/``_npmax``, ``np.sign``, ``np.argmin``, ``np.max``), ``math.hypot`` as CPython
3.11's (:func:`~controllers.compiled._pymath.py_hypot`), ``x ** 2`` written ``x * x``. Matrix
products are sums in index order; pseudo-inverses, least squares and singular values come from
numba's LAPACK binding. The nominal allocation after ``reset()`` is computed by NumPy in
:func:`pack_allocator` (the bits the recorded traces start from); every rebuild in flight is
:func:`_rebuild`'s.

Events (rotor removed, rotor switched off) are recorded in ``S`` (``S_EV``: time, kind, rotor,
ξ̂, yaw dropped); :func:`events` formats them (``BacksteppingSMC.events``).

Parameter vector ``P`` (float64, ``P_N``); per-actuator blocks have ``NU_MAX`` slots, matrix rows
are stored with stride ``NU_MAX``:

==============  ============  =========================================================
offset          size          content
==============  ============  =========================================================
P_NU            1             number of rotors nu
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
P_PAPER         1             weighting: 1 "paper", 0 "scaled"
P_YDF           1             allocator yaw_drop_fraction
P_GFB           1             allocator gain_fault_beta (β̂ from which the mode is gain_fault)
P_MING          1             allocator min_gain
P_RTOL          1             allocator refresh_tol
P_YSEC          1             allocator yaw_secondary (1/0)
P_HA3, P_HA2    1, 1          ‖Hα‖ over 3 and over 2 channels (eq. 24's left-hand side)
P_SINMT         1             sin(max_tilt)
P_DA            1             dirty-derivative weight dt / (deriv_tau + dt), or 0
P_HASLAT        1             the airframe has in-plane rotor forces (1/0)
P_MG            1             mass · gravity (the hover thrust of ``_yaw_drop_needed``)
P_B4            4 × NU_MAX    B4 rows Fz, τx, τy, τz
P_BLAT          2 × NU_MAX    B6 rows Fx, Fy
P_CMIN, P_CMAX  NU_MAX each   command limits
P_AZ            NU_MAX        rotor azimuths atan2(y, x)
P_FC, P_FS      NU_MAX each   cos, sin of the azimuths (the failed-arm frame)
P_JB            3 × NU_MAX    J⁻¹ B4[1:] (B of eq. 21, NumPy's product)
P_RB            NU_MAX × 2 ×  per axis rotor i: R_iᵀ B4[1:3] (NumPy's product)
                NU_MAX
P_RJB           NU_MAX × 2 ×  per axis rotor i: R_iᵀ (J⁻¹ B4[1:])[:2] (NumPy's product)
                NU_MAX
==============  ============  =========================================================

State vector ``S`` (float64, ``S_N``):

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
S_ACTIVE        NU_MAX        allocator: rotor active (1/0)
S_NFAILED       1             number of removed rotors
S_FAILED        NU_MAX        removed rotors, in removal order
S_YAWDROP       1             yaw dropped (1/0)
S_FRAME_IDX     1             rotor whose arm is the frame's x axis (−1: angle 0)
S_FRAME_ANGLE   1             the failed-arm frame's angle, rad
S_FC, S_FS      1, 1          its cos, sin
S_EST           NU_MAX        estimated gains ĝ (last diagnosis)
S_UCMD, S_U     NU_MAX each   commanded and clipped commands of the last allocation
S_EQUIV         NU_MAX        saturation-equivalent gains k̃ (eq. 23)
S_XI            1             ξ̂ (eq. 23)
S_USED          NU_MAX        gains the allocation was built with (ĝ clipped to min_gain)
S_YAWFRAC       1             λ of the secondary yaw objective
S_MODE          1             mode index (nominal, gain_fault, rotor_off, yaw_dropped)
S_K             1             rows of the allocation (4, or 3 with yaw dropped)
S_MFULL         NU_MAX × 4    allocation matrix (row i: rotor i, zero when removed; column 0:
                              the trim allocation per newton of Fz)
S_UG            NU_MAX        gains as used, 0 for removed rotors
S_HAS_NZ        1             the secondary yaw direction exists (1/0)
S_NZ, S_BZ      NU_MAX each   that direction n, and the achieved yaw row
S_COND          1             cond(B) of eq. 24 (inf: no rotor left)
S_NEV           1             number of recorded events
S_EV            NU_MAX × 5    events: t, kind (0 removed, 1 switched off), rotor, ξ̂, yaw dropped
==============  ============  =========================================================

At most one event per rotor can occur (each removes an active rotor), so ``NU_MAX`` slots hold
all of them. ``S_ACTIVE`` … ``S_COND`` is the allocator's part (``ReconfigAllocator.reset``
restores only it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np
from numba import njit

from controllers.compiled._pymath import pmax, pmin, py_hypot
from uav_mj.control import KernelController
from uav_mj.control.controller import ControllerContext
from uav_mj.control.layout import (
    A_CLASS,
    A_DIAG,
    A_EST_GAIN,
    A_T,
    M_EULER,
    M_OMEGA,
    M_POS,
    M_VEL,
    NU_MAX,
    O_CMD,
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
from uav_mj.params import NominalParams

__all__ = ["MODES", "P_N", "S_N", "BacksteppingSMC", "BacksteppingSMCGains", "condition_number",
           "events", "pack", "pack_allocator", "step", "unpack"]

Vec3 = tuple[float, float, float]

#: allocation modes, by ``S[S_MODE]`` (the ``alloc_mode`` telemetry)
MODES = ("nominal", "gain_fault", "rotor_off", "yaw_dropped")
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

    def __post_init__(self) -> None:
        for key in ("kp_pos", "kd_pos", "ki_pos", "C", "A", "H", "alpha"):
            v = getattr(self, key)
            if len(v) != 3 or min(v) < 0:
                raise ConfigError(f"needs 3 non-negative values, got {v!r}",
                                  key=f"controller.gains.{key}")
        for key in ("i_limit", "boundary", "deriv_tau", "eq24_hold", "eq24_trim_margin",
                    "yaw_drop_fraction", "yaw_rate_damping"):
            if getattr(self, key) < 0:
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
        self.reset()
        from controllers.reconfig import ReconfigAllocator  # it imports this module

        self.alloc = ReconfigAllocator.of(self)

    @property
    def events(self) -> list[tuple[float, str]]:
        """``(t, text)`` per reconfiguration event: rotor removed, rotor switched off."""
        return events(self._S)


# --- P --------------------------------------------------------------------------------------
P_NU = 0
P_DT = 1
P_M = 2
P_GRAV = 3
P_J = 4
P_JINV = 13
P_KP = 22
P_KD = 25
P_KI = 28
P_ILIM = 31
P_MAXTILT = 32
P_C = 33
P_A = 36
P_H = 39
P_ALPHA = 42
P_BL = 45
P_DTAU = 46
P_HOLD = 47
P_TRIM_MARGIN = 48
P_YAW_DAMP = 49
P_RECONF = 50
P_PAPER = 51
P_YDF = 52
P_GFB = 53
P_MING = 54
P_RTOL = 55
P_YSEC = 56
P_HA3 = 57
P_HA2 = 58
P_SINMT = 59
P_DA = 60
P_HASLAT = 61
P_MG = 62
P_B4 = 63
P_BLAT = P_B4 + 4 * NU_MAX
P_CMIN = P_BLAT + 2 * NU_MAX
P_CMAX = P_CMIN + NU_MAX
P_AZ = P_CMAX + NU_MAX
P_FC = P_AZ + NU_MAX
P_FS = P_FC + NU_MAX
P_JB = P_FS + NU_MAX
P_RB = P_JB + 3 * NU_MAX
P_RJB = P_RB + NU_MAX * 2 * NU_MAX
P_N = P_RJB + NU_MAX * 2 * NU_MAX

# --- S --------------------------------------------------------------------------------------
S_INTEG = 0
S_PREV_OK = 3
S_PREV = 4
S_TRATE = 6
S_FAIL_OK = 8
S_FAIL_SINCE = 9
S_CLASSES = 10
S_MAXCLASS = S_CLASSES + NU_MAX
S_FLAT = S_MAXCLASS + 1
S_ACTIVE = S_FLAT + 2
S_NFAILED = S_ACTIVE + NU_MAX
S_FAILED = S_NFAILED + 1
S_YAWDROP = S_FAILED + NU_MAX
S_FRAME_IDX = S_YAWDROP + 1
S_FRAME_ANGLE = S_FRAME_IDX + 1
S_FC = S_FRAME_ANGLE + 1
S_FS = S_FC + 1
S_EST = S_FS + 1
S_UCMD = S_EST + NU_MAX
S_U = S_UCMD + NU_MAX
S_EQUIV = S_U + NU_MAX
S_XI = S_EQUIV + NU_MAX
S_USED = S_XI + 1
S_YAWFRAC = S_USED + NU_MAX
S_MODE = S_YAWFRAC + 1
S_K = S_MODE + 1
S_MFULL = S_K + 1
S_UG = S_MFULL + 4 * NU_MAX
S_HAS_NZ = S_UG + NU_MAX
S_NZ = S_HAS_NZ + 1
S_BZ = S_NZ + NU_MAX
S_COND = S_BZ + NU_MAX
S_NEV = S_COND + 1
S_EV = S_NEV + 1
EV_W = 5
S_N = S_EV + NU_MAX * EV_W

EV_REMOVED = 0
EV_SWITCHED_OFF = 1

_EPS = float(np.finfo(float).eps)


# --- Python/NumPy-semantics scalar helpers ---------------------------------------------------


@njit(cache=True)
def _npmax(a, b):
    # np.maximum: a NaN in either argument propagates
    if a != a:
        return a
    if b != b:
        return b
    return a if a >= b else b


@njit(cache=True)
def _npmin(a, b):
    if a != a:
        return a
    if b != b:
        return b
    return a if a <= b else b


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


# --- reconfigurable allocation (seed 001 eqs. 20–27; module docstring) ------------------------


@njit(cache=True)
def _active_index(P, S):
    """Indices of the active rotors, ascending."""
    nu = int(P[P_NU])
    na = 0
    for j in range(nu):
        if S[S_ACTIVE + j] != 0.0:
            na += 1
    idx = np.empty(na, np.int64)
    jj = 0
    for j in range(nu):
        if S[S_ACTIVE + j] != 0.0:
            idx[jj] = j
            jj += 1
    return idx


@njit(cache=True)
def _rebuild(P, S):
    """The allocation of the current mode with the gains in use: eq. 22 (all rows), eq. 25 (the
    removed rotors' columns dropped), eqs. 26–27 (yaw dropped: rows Fz and τ_roll, τ_pitch in
    the failed-arm frame); then the secondary yaw direction and eq. 24's cond(B). The only
    place that allocates (rare: a mode change, or a gain beyond ``refresh_tol``)."""
    nu = int(P[P_NU])
    yd = S[S_YAWDROP] != 0.0
    k = 3 if yd else 4
    fi = int(S[S_FRAME_IDX])
    idx = _active_index(P, S)
    na = idx.size
    Ba = np.empty((k, na))
    A = np.empty((k, na))  # achieved rows per unit command, Ba diag(g)
    for jj in range(na):
        j = idx[jj]
        Ba[0, jj] = P[P_B4 + j]
        if yd:
            if fi >= 0:
                Ba[1, jj] = P[P_RB + fi * 2 * NU_MAX + j]
                Ba[2, jj] = P[P_RB + fi * 2 * NU_MAX + NU_MAX + j]
            else:  # frame angle 0: R = I, numpy's R @ B4[1:3] is B4[1:3] exactly
                Ba[1, jj] = P[P_B4 + NU_MAX + j]
                Ba[2, jj] = P[P_B4 + 2 * NU_MAX + j]
        else:
            for r in range(1, 4):
                Ba[r, jj] = P[P_B4 + r * NU_MAX + j]
        gj = S[S_USED + j]
        for r in range(k):
            A[r, jj] = Ba[r, jj] * gj
    for i in range(4 * NU_MAX):
        S[S_MFULL + i] = 0.0
    if na > 0:
        if P[P_PAPER] != 0.0:
            # eq. 22 as printed: diag(ĝ)⁻¹ B⁺ (the healthy distribution, scaled up by 1/ĝ)
            M = np.linalg.pinv(Ba)
            for ii in range(na):
                gi = S[S_USED + idx[ii]]
                for r in range(k):
                    S[S_MFULL + 4 * idx[ii] + r] = M[ii, r] / gi
        else:
            # (B diag ĝ)⁺: the minimum-norm command with the degraded rotors
            M = np.linalg.pinv(A)
            for ii in range(na):
                for r in range(k):
                    S[S_MFULL + 4 * idx[ii] + r] = M[ii, r]
    # removed rotors keep a zero row of the matrix: the clip then commands ctrl_min
    S[S_K] = k
    # gains as used, 0 for removed rotors (k̃ with nothing saturated; the lateral force)
    for j in range(NU_MAX):
        S[S_UG + j] = S[S_USED + j] if (j < nu and S[S_ACTIVE + j] != 0.0) else 0.0
    # yaw as a secondary objective with yaw dropped: n (nu,) with rows·n = 0 and yaw·n = 1,
    # the minimum-norm such direction (null-space projection of the yaw row, A the achieved
    # rows per unit command in both weightings)
    S[S_HAS_NZ] = 0.0
    if yd and P[P_YSEC] != 0.0 and na > 0:
        Bz = np.empty(na)
        for jj in range(na):
            Bz[jj] = P[P_B4 + 3 * NU_MAX + idx[jj]] * S[S_USED + idx[jj]]
        ABz = np.zeros(k)
        for r in range(k):
            acc = 0.0
            for jj in range(na):
                acc += A[r, jj] * Bz[jj]
            ABz[r] = acc
        Ap = np.linalg.pinv(A)
        v = np.empty(na)
        for jj in range(na):
            acc = 0.0
            for r in range(k):
                acc += Ap[jj, r] * ABz[r]
            v[jj] = Bz[jj] - acc
        den = 0.0
        bb = 0.0
        for jj in range(na):
            den += Bz[jj] * v[jj]
            bb += Bz[jj] * Bz[jj]
        if den > 1e-9 * bb:
            for j in range(NU_MAX):
                S[S_NZ + j] = 0.0
                S[S_BZ + j] = 0.0
            for jj in range(na):
                j = idx[jj]
                S[S_NZ + j] = v[jj] / den
                S[S_BZ + j] = P[P_B4 + 3 * NU_MAX + j] * S[S_USED + j]
            S[S_HAS_NZ] = 1.0
    # the paper's B (eq. 21, angular acceleration per unit command of the active rotors, in
    # the failed-arm frame with yaw dropped) and its condition number: ρ̂ ρ̃ of eq. 24
    if na == 0:
        S[S_COND] = math.inf
    else:
        kk = 2 if yd else 3
        Bat = np.empty((kk, na))
        for jj in range(na):
            j = idx[jj]
            gj = S[S_USED + j]
            for r in range(kk):
                if yd:
                    if fi >= 0:
                        v_ = P[P_RJB + fi * 2 * NU_MAX + r * NU_MAX + j]
                    else:
                        v_ = P[P_JB + r * NU_MAX + j]
                else:
                    v_ = P[P_JB + r * NU_MAX + j]
                Bat[r, jj] = v_ * gj
        sv = np.linalg.svd(Bat, full_matrices=False)[1]
        S[S_COND] = sv[0] / sv[-1] if sv[-1] > 0 else math.inf


@njit(cache=True)
def _mode_without_est(P, S):
    """The mode from the state: rotor_off / yaw_dropped once a rotor is removed, else
    gain_fault when β̂ = 1 − ĝ ≥ gain_fault_beta on an active rotor (NumPy's max: a NaN among
    the active ĝ gives 'nominal')."""
    if S[S_NFAILED] > 0:
        S[S_MODE] = 3.0 if S[S_YAWDROP] != 0.0 else 2.0
        return
    nu = int(P[P_NU])
    have = False
    bmax = 0.0
    for j in range(nu):
        if S[S_ACTIVE + j] != 0.0:
            b = 1.0 - S[S_EST + j]
            if not have:
                bmax = b
                have = True
            elif b != b or bmax != bmax:
                bmax = math.nan
            elif b > bmax:
                bmax = b
    S[S_MODE] = 1.0 if (have and bmax >= P[P_GFB]) else 0.0


@njit(cache=True)
def _yaw_drop_needed(P, S):
    """Would the 4-row allocation leave a rotor near zero or negative thrust at hover (below
    ``yaw_drop_fraction`` of the mean hover thrust), or not reach the hover wrench at all?"""
    idx = _active_index(P, S)
    n = idx.size
    if n < 4:  # fewer rotors than rows
        return True
    w0 = P[P_MG]
    B = np.empty((4, n))
    for jj in range(n):
        j = idx[jj]
        for r in range(4):
            B[r, jj] = P[P_B4 + r * NU_MAX + j] * S[S_USED + j]
    w = np.zeros(4)
    w[0] = w0
    # numpy's rcond=None is eps · max(M, N)
    u = np.linalg.lstsq(B, w, _EPS * max(4, n))[0]
    ss = 0.0
    for r in range(4):
        acc = 0.0
        for jj in range(n):
            acc += B[r, jj] * u[jj]
        d = acc - w[r]
        ss += d * d
    if math.sqrt(ss) > 1e-6 * w0:  # the hover wrench is not reachable
        return True
    if P[P_PAPER] != 0.0:  # the hover share as eq. 22 prints it: diag(ĝ)⁻¹ B⁺ w
        B0 = np.empty((4, n))
        for jj in range(n):
            for r in range(4):
                B0[r, jj] = P[P_B4 + r * NU_MAX + idx[jj]]
        Mp = np.linalg.pinv(B0)
        for jj in range(n):
            # pinv @ [w0, 0, 0, 0]: the zero entries add exact zeros
            u[jj] = Mp[jj, 0] * w0 / S[S_USED + idx[jj]]
    umin = u[0]
    for jj in range(1, n):
        umin = _npmin(umin, u[jj])
    return umin < P[P_YDF] * w0 / n


@njit(cache=True)
def _drop_yaw(P, S, i):
    """Give up yaw (eqs. 26–27): roll/pitch rows in the frame whose x lies on rotor i's arm."""
    S[S_FRAME_IDX] = i
    S[S_FRAME_ANGLE] = P[P_AZ + i]
    S[S_FC] = P[P_FC + i]
    S[S_FS] = P[P_FS + i]
    S[S_YAWDROP] = 1.0
    _rebuild(P, S)
    _mode_without_est(P, S)


@njit(cache=True)
def _fail(P, S, i):
    """Remove rotor ``i`` (eq. 25); True if yaw had to be dropped as a consequence."""
    if S[S_ACTIVE + i] == 0.0:
        return False
    S[S_ACTIVE + i] = 0.0
    nf = int(S[S_NFAILED])
    S[S_FAILED + nf] = i
    S[S_NFAILED] = nf + 1
    _rebuild(P, S)
    _mode_without_est(P, S)
    if S[S_YAWDROP] == 0.0 and _yaw_drop_needed(P, S):
        _drop_yaw(P, S, i)
        return True
    return False


@njit(cache=True)
def _set_gains(P, S, aux):
    """Use the estimated effectiveness ĝ (``aux``'s est_gain; failed rotors' values are
    ignored): rebuilt only when an active rotor's gain, clipped to ``min_gain``, moved by more
    than ``refresh_tol``; then the mode."""
    nu = int(P[P_NU])
    mg = P[P_MING]
    tol = P[P_RTOL]
    tot = 0.0
    for j in range(nu):
        v = aux[A_EST_GAIN + j]
        S[S_EST + j] = v
        tot += v
    if not math.isnan(tot):  # no NaN: the test on floats
        for j in range(nu):
            v = aux[A_EST_GAIN + j]
            if S[S_ACTIVE + j] != 0.0 and abs((v if v >= mg else mg) - S[S_USED + j]) > tol:
                for jj in range(nu):
                    S[S_USED + jj] = _npmax(aux[A_EST_GAIN + jj], mg)
                _rebuild(P, S)
                break
        if S[S_NFAILED] > 0:
            S[S_MODE] = 3.0 if S[S_YAWDROP] != 0.0 else 2.0
            return
        thr = P[P_GFB]
        mode = 0.0
        for j in range(nu):
            if S[S_ACTIVE + j] != 0.0 and 1.0 - aux[A_EST_GAIN + j] >= thr:
                mode = 1.0
                break
        S[S_MODE] = mode
        return
    # a NaN (or inf − inf) among the estimates: numpy's semantics
    dmax = 0.0
    for j in range(nu):
        gu = _npmax(aux[A_EST_GAIN + j], mg)
        d = abs(gu - S[S_USED + j]) if S[S_ACTIVE + j] != 0.0 else 0.0
        if j == 0:
            dmax = d
        elif d != d or dmax != dmax:
            dmax = math.nan
        elif d > dmax:
            dmax = d
    if dmax > tol:
        for j in range(nu):
            S[S_USED + j] = _npmax(aux[A_EST_GAIN + j], mg)
        _rebuild(P, S)
    _mode_without_est(P, S)


@njit(cache=True)
def _allocate(P, S, Fz, tx, ty, tz, out):
    """Rotor commands for the body wrench [Fz, τx, τy, τz] into ``out[O_CMD:]`` (and ``S_U``),
    clipped to the limits, with eq. 23's k̃ and ξ̂. With yaw dropped τz is ignored, or
    (``yaw_secondary``) realised only in the null space of the kept rows and only as far as the
    limits allow (``S_YAWFRAC``)."""
    nu = int(P[P_NU])
    if S[S_YAWDROP] != 0.0:
        c, s = S[S_FC], S[S_FS]
        w0, w1, w2, w3 = Fz, c * tx + s * ty, -s * tx + c * ty, 0.0
        four = False
    else:
        w0, w1, w2, w3 = Fz, tx, ty, tz
        four = True
    for i in range(nu):  # zero rows for removed rotors
        b = S_MFULL + 4 * i
        acc = S[b] * w0 + S[b + 1] * w1 + S[b + 2] * w2
        if four:
            acc = acc + S[b + 3] * w3
        S[S_UCMD + i] = acc
    if S[S_HAS_NZ] != 0.0 and tz != 0.0:
        # secondary yaw: u0 + λ n (τz − τz(u0)), λ ∈ [0, 1] the largest keeping every active
        # command in its limits (u0's own excursions are left to the clip: λ never makes them
        # worse)
        bz = 0.0
        for i in range(nu):
            bz += S[S_BZ + i] * S[S_UCMD + i]
        d = tz - bz
        lam = 1.0
        for i in range(nu):
            y = S[S_NZ + i] * d
            if y != 0.0:  # np.flatnonzero: NaN counts as non-zero
                u0 = S[S_UCMD + i]
                room = P[P_CMAX + i] - u0 if y > 0 else P[P_CMIN + i] - u0
                lam = pmin(lam, pmax(0.0, room / y))
        S[S_YAWFRAC] = lam
        for i in range(nu):
            S[S_UCMD + i] = S[S_UCMD + i] + lam * (S[S_NZ + i] * d)
    same = True
    for i in range(nu):
        u = _npmin(_npmax(S[S_UCMD + i], P[P_CMIN + i]), P[P_CMAX + i])
        S[S_U + i] = u
        out[O_CMD + i] = u
        if u != S[S_UCMD + i]:  # list == of the Python side: NaN never equal
            same = False
    if same:  # nothing saturated: k̃ = ĝ, ξ̂ = 0
        for i in range(nu):
            S[S_EQUIV + i] = S[S_UG + i]
        S[S_XI] = 0.0
        return
    # eq. 23: a rotor that cannot reach its command acts as k̃ = ĝ u_applied / u_cmd;
    # ξ̂ = max |1 − u_applied / u_cmd| over the active rotors
    xi = 0.0
    have = False
    tot = 0.0
    for i in range(nu):
        if S[S_ACTIVE + i] != 0.0:
            c = S[S_UCMD + i]
            r = S[S_U + i] / c if abs(c) > 1e-9 else 1.0
            dev = abs(1.0 - r)
            if not have:
                xi = dev
                have = True
            elif dev > xi:
                xi = dev
            tot += dev
        else:
            r = 0.0
        S[S_EQUIV + i] = S[S_USED + i] * r
    # np.max semantics: a NaN anywhere gives NaN; initial=0 (the deviations are ≥ 0 anyway)
    S[S_XI] = math.nan if math.isnan(tot) else pmax(xi, 0.0)


@njit(cache=True)
def _trim_command(P, S, j, Fz):
    """Rotor j's command for the wrench [Fz, 0, 0, 0] (weight only), clipped to its limits;
    the state is not changed."""
    # = row j of the allocation times [Fz, 0, 0, 0]: the zero entries add exact zeros
    return _npmin(_npmax(S[S_MFULL + 4 * j] * Fz, P[P_CMIN + j]), P[P_CMAX + j])


@njit(cache=True)
def _trim_margin(P, S, Fz):
    """Smallest distance of the trim allocation ([Fz, 0, 0, 0]) to the command limits, in units
    of the mean trim thrust per active rotor: 0 means a rotor is already at a limit when only
    the weight is carried. The state is not changed."""
    nu = int(P[P_NU])
    na = 0
    for j in range(nu):
        if S[S_ACTIVE + j] != 0.0:
            na += 1
    mean = Fz / max(na, 1)
    if mean <= 0:
        return 0.0
    lo_min = 0.0
    hi_min = 0.0
    first = True
    for j in range(nu):
        if S[S_ACTIVE + j] != 0.0:
            u = S[S_MFULL + 4 * j] * Fz  # _M @ [Fz, 0, 0(, 0)]: the zeros add exact zeros
            lo = (u - P[P_CMIN + j]) / mean
            hi = (P[P_CMAX + j] - u) / mean
            if first:
                lo_min, hi_min, first = lo, hi, False
            else:
                lo_min = _npmin(lo_min, lo)
                hi_min = _npmin(hi_min, hi)
    return pmin(lo_min, hi_min)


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
        mx = pmax(mx, aux[A_CLASS + j])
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
def _eq24_rhs(cond, xi, demand):
    """Right-hand side of eq. 24, cond(B) ξ̂ ‖demand‖ (ρ̃ read as 1/σ_min(B): module doc)."""
    return cond * xi * demand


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
        U0 -= (cy * fx - sy * fy) / m
        U1 -= (sy * fx + cy * fy) / m
    psi_d = yaw if yaw_free else ref[R_YAW]
    gz = pmax(U2 + grav, 0.2 * grav)  # never ask for less than 0.2 g upwards
    UF = m * math.sqrt(U0 * U0 + U1 * U1 + gz * gz)
    cp, sp = math.cos(psi_d), math.sin(psi_d)
    st = P[P_SINMT]
    mt = P[P_MAXTILT]
    phi_d = math.asin(pmin(pmax(m * (U0 * sp - U1 * cp) / UF, -st), st))
    theta_d = pmin(pmax(math.atan((U0 * cp + U1 * sp) / gz), -mt), mt)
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
        sw0 = pmin(pmax(s0 / bl, -1.0), 1.0)
        sw1 = pmin(pmax(s1 / bl, -1.0), 1.0)
        sw2 = pmin(pmax(s2 / bl, -1.0), 1.0)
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
        demand_norm = py_hypot(dm0, dm1)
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


def condition_number(B: np.ndarray) -> float:
    """σ_max / σ_min of B (k, n), k ≤ n; inf if rank-deficient: ρ̂ ρ̃ of eq. 24 (NumPy's SVD)."""
    sv = np.linalg.svd(B, compute_uv=False)
    return float(sv[0] / sv[-1]) if sv.size and sv[-1] > 0 else math.inf


def pack_allocator(params: NominalParams, weighting: str = "scaled",
                   yaw_drop_fraction: float = 0.05, gain_fault_beta: float = 0.15,
                   min_gain: float = 0.05, refresh_tol: float = 5e-3,
                   yaw_secondary: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """``(P, S)`` with the allocation's slots filled (the controller's left zero): the
    airframe's constants, the settings (module docstring) and the nominal allocation, all
    rotors active and ĝ = 1. That allocation, its condition number and the rotated rows are
    NumPy's (the bits the recorded traces start from); every rebuild in flight is the kernel's.
    """
    if weighting not in ("scaled", "paper"):
        raise ConfigError(f"weighting must be 'scaled' or 'paper', got {weighting!r}",
                          key="controller.gains.weighting")
    B4 = np.asarray(params.B4, dtype=float)
    if B4.shape[0] != 4:
        raise ConfigError(f"params.B4 must have 4 rows, has shape {B4.shape}")
    nu = B4.shape[1]
    if nu > NU_MAX:
        raise ConfigError(f"{nu} actuators, the law handles at most {NU_MAX}")
    Jinv = np.linalg.inv(np.asarray(params.inertia, dtype=float))
    pos = np.asarray(params.rotor_pos_b, dtype=float)
    azimuth = np.arctan2(pos[:, 1], pos[:, 0])
    P = np.zeros(P_N)
    P[P_NU] = nu
    P[P_M] = params.mass
    P[P_GRAV] = params.gravity
    P[P_PAPER] = 1.0 if weighting == "paper" else 0.0
    P[P_YDF] = float(yaw_drop_fraction)
    P[P_GFB] = float(gain_fault_beta)
    P[P_MING] = float(min_gain)
    P[P_RTOL] = float(refresh_tol)
    P[P_YSEC] = 1.0 if yaw_secondary else 0.0
    P[P_MG] = params.mass * params.gravity
    for r in range(4):
        P[P_B4 + r * NU_MAX : P_B4 + r * NU_MAX + nu] = B4[r]
    P[P_CMIN : P_CMIN + nu] = np.asarray(params.ctrl_min, dtype=float)
    P[P_CMAX : P_CMAX + nu] = np.asarray(params.ctrl_max, dtype=float)
    P[P_AZ : P_AZ + nu] = azimuth
    JB = Jinv @ B4[1:]
    for r in range(3):
        P[P_JB + r * NU_MAX : P_JB + r * NU_MAX + nu] = JB[r]
    for i in range(nu):
        angle = float(azimuth[i])
        c, s = math.cos(angle), math.sin(angle)
        P[P_FC + i], P[P_FS + i] = c, s
        # Rᵀ, body (τx, τy) → the frame whose x lies on rotor i's arm (eq. 27)
        R = np.array([[c, s], [-s, c]])
        RB, RJB = R @ B4[1:3], R @ JB[:2]
        for r in range(2):
            b = i * 2 * NU_MAX + r * NU_MAX
            P[P_RB + b : P_RB + b + nu] = RB[r]
            P[P_RJB + b : P_RJB + b + nu] = RJB[r]

    S = np.zeros(S_N)
    act = np.ones(nu, dtype=bool)
    g = np.ones(nu)
    S[S_ACTIVE : S_ACTIVE + nu] = 1.0
    S[S_FRAME_IDX] = -1.0
    S[S_FC], S[S_FS] = math.cos(0.0), math.sin(0.0)
    S[S_EST : S_EST + nu] = 1.0
    S[S_EQUIV : S_EQUIV + nu] = 1.0
    S[S_USED : S_USED + nu] = g
    S[S_K] = 4
    # the nominal allocation as _rebuild builds it, in NumPy (see above)
    M = np.linalg.pinv(B4[:, act] * g[act]) if weighting == "scaled" else (
        np.linalg.pinv(B4[:, act]) / g[act][:, None])
    for i in range(nu):
        S[S_MFULL + 4 * i : S_MFULL + 4 * i + 4] = M[i]
    S[S_UG : S_UG + nu] = g
    S[S_COND] = condition_number(JB[:, act] * g[act])
    return P, S


def pack(ctrl: BacksteppingSMC) -> tuple[np.ndarray, np.ndarray]:
    """``(P, S0)`` of a :class:`BacksteppingSMC`: its constants and the state after ``reset()``
    (nominal allocation, no event, integrators and filters at zero)."""
    if not isinstance(ctrl, BacksteppingSMC):
        raise TypeError(f"pack needs a BacksteppingSMC, got {type(ctrl).__name__}")
    g, p = ctrl.gains, ctrl.p
    P, S = pack_allocator(p, weighting=g.weighting, yaw_drop_fraction=g.yaw_drop_fraction,
                          yaw_secondary=g.yaw_rate_damping > 0)
    nu = p.nu
    P[P_DT] = ctrl.dt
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
