"""Joint diagnoser of all rotors: one augmented Kalman filter over every rotor's effectiveness
g_i and additive thrust bias f_i at once (registry name ``joint_ekf``).

Method
------
An augmented (parameter-estimating) extended Kalman filter in the spirit of the two-stage /
augmented filters for actuator fault diagnosis of multirotors: Amoozgar, Chamseddine, Zhang,
"Experimental test of a two-stage Kalman filter for actuator fault detection and diagnosis of an
unmanned quadrotor helicopter", J. Intell. Robot. Syst. 70, 2013 (all four effectiveness factors
estimated in one filter, as a random walk); the bias states follow the augmented-state treatment
of Hajiyev & Caliskan, "Fault Diagnosis and Reconfiguration in Flight Control Systems",
Springer, 2003 (ch. 5: bias and gain of an actuator as extra states). Unlike the seed 001 bank
(one single-fault hypothesis per rotor, ``ekf_bank.py``), this filter explains the residual with
every rotor at once, so simultaneous and common-mode faults are estimated, not rejected.

State ``x = [p, q, r, g_1 … g_nu, f_1 … f_nu, d_x, d_y, d_z]`` (body rates rad/s; effectiveness,
nominal 1; bias, N; an external force in world axes, N). The applied thrust of rotor i is
modelled as ``g_i T_i + f_i`` with ``T_i`` the lagged command (the simulator's fault law,
``uav_mj/faults.py``: ``thrust = g × lag(u) + bias``).

* Motor lag as in the bank (held command): ``T⁺ = u + (T − u)e^{−dt/τ}``, period mean
  ``T̄ = u + (T − u)(τ/dt)(1 − e^{−dt/τ})``.
* Rates: ``ω⁺ = A0 ω − dt J⁻¹(ω × Jω) + C_τ (g ⊙ T̄ + f)``, ``A0 = I − dt J⁻¹D_ω``,
  ``C_τ = dt J⁻¹B_τ``.
* g, f, d: random walks (variances ``q_gain``, ``q_bias``, ``q_force`` per step).
* Measurement ``z = [gyro; accelerometer]``,
  ``h(x) = [ω⁺; B_F (g ⊙ T⁺ + f)/m + a_drag + Rᵀ d/m]`` with R the diagnoser's attitude (the gyro
  and the measured attitude, complementary, ``attitude_tau``): the
  accelerometer is algebraic in the parameters, so it enters as a measurement of them,
  H = [[I₃, 0, 0, 0], [0, B_F diag(T⁺)/m, B_F/m, Rᵀ/m]]; update P − K S Kᵀ, symmetrised.
  ``r_acc`` is inflated by ``q_acc``
  (unmodelled specific force).
* Why d: a force that does not turn with the body (wind drag, seed 000's d₁ = 5 m/s² push) is,
  for a level craft, indistinguishable from a common rotor bias along body z, but it appears on
  the accelerometer's body x/y axes as soon as the craft tilts; without d the filter put it into
  the rotors (a 3 % effectiveness rise in the hex's wind; on seed 000's fault set the allocator
  then "compensated" a world-vertical push with body thrust and the position loop lost 5 cm
  laterally). ``q_force`` is small (1e-6 N²/step): d takes slow forces, the rotors fast changes.

Observability
-------------
Per sample the IMU gives the six components of the wrench (gyro differences: torque;
accelerometer: force); the hex's 6×6 effectiveness matrix has rank 6, the quad's force/torque rows
rank 4, so every rotor's *effective thrust* ``g_i T_i + f_i`` is observable at once, at hover.
The split between g_i and f_i is not: at constant T_i a gain loss and a bias on the same rotor
give the same thrust. Our handling:

1. The prior favours the gain (``q_gain T² ≫ q_bias``): a sudden change at hover goes into g_i;
   when the thrust varies (manoeuvres, the controller's reaction), the filter moves what a
   constant bias explains better into f_i (the correlation of the two is in P).
2. A rotor cannot produce more thrust than nominal through its *effectiveness*: an estimate
   ĝ_i > 1 is reported as a positive bias, ``f̂_i + (ĝ_i − 1) T_i`` at the current thrust, with
   ĝ_i = 1 (the same thrust at this operating point).
3. A thrust *deficit* at hover is reported as a gain fault once β̂ passes the gain-fault band
   (the common physical case); a negative bias is named only once excitation has moved it into
   f̂ (so at pure hover a −0.4 N bias on the quad reads as a gain fault of 0.4/T_i). A deficit
   of at least the bias threshold that is too small for a gain fault (a loss below 15 % or a
   negative bias: not separable at constant thrust) is "fault detected, not isolated" on that
   rotor.
4. When the window test on the whitened innovation fails (the model explains nothing) while no
   rotor's estimate leaves its healthy band, "not isolated" is given to the rotor whose effective
   thrust has moved most (relative to hover).

Classes (``uav_mj.types.CLASS_NAMES``): healthy, gain fault (β̂ = 1 − ĝ ≥ ``beta_gain``), failure
(β̂ ≥ ``beta_fail``), bias (|f̂| ≥ ``bias_threshold`` with ĝ healthy), not isolated; each with a
hysteresis band and a ``confirm_time``; a rotor whose modelled thrust is below ``min_excitation``
× hover thrust keeps its class (g unobservable at zero thrust).

The law is written once: :func:`step` (numba) over the flat arrays of :func:`pack`; the Python
:meth:`JointEKF.step` and the compiled flight path (``uav_mj/fastpath/``) call the same
function. The filter reads only ``meas`` (gyro, accelerometer; velocity and attitude estimate
for the drag model) and the commands it was given; it never sees the fault truth.

Diagnosis output ``diag_out`` (``uav_mj.control.layout.diag_n(nu)`` = ``3 nu + 4``):
``[est_gain (nu), class (nu), isolated, est_bias (nu), est_accel (3)]`` (:func:`diagnosis` reads
it, for the Python observer and after a compiled flight). ``est_accel`` is the external force
estimate divided by the nominal mass, world axes: in ``estimated`` mode a controller that
compensates a known disturbance (seed 000's RGFTSMC, eq. 36's d₁) uses it where the oracle
hands it the truth.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, fields

import numpy as np
from numba import njit

from controllers.observers.ekf_bank import r_from_sensors
from controllers.observers.ekf_filter import drag_specific_force_into, motor_lag_into
from uav_mj.control import layout as lay
from uav_mj.control.layout import NU_MAX
from uav_mj.errors import ConfigError
from uav_mj.params import NominalParams
from uav_mj.types import (
    BIAS,
    CLASS_NAMES,
    FAILURE,
    GAIN_FAULT,
    HEALTHY,
    NOT_ISOLATED,
    Diagnosis,
    Measurement,
)

MIRRORS = "controllers.observers.joint:JointEKF"

NX_MAX = 6 + 2 * NU_MAX
EV_REC = 6  # t, rotor, old, new, β̂, f̂
EVENT_CAPACITY = 256

__all__ = ["JointEKF", "JointGains", "diagnosis", "events_from_state", "pack", "step", "unpack"]


@dataclass(frozen=True)
class JointGains:
    """Tuning of the joint diagnoser (ours; the table in ``docs/diagnosis.md``).

    Attributes
    ----------
    q_omega : float
        Process noise of the body rates per step, (rad/s)².
    q_gain, q_bias : float
        Random-walk variances of each g_i (1/step) and f_i (N²/step).
    q_acc : float
        Unmodelled specific force, (m/s²)², added to the accelerometer variance.
    q_force, p0_force : float
        Random-walk and initial variance (N²) of the external force in world axes (wind, a
        push, seed 000's d): it does not turn with the body, the rotors' thrust does, so the
        attitude separates the two (docstring); 0 for q_force: no such state moves.
    r_omega, r_acc : tuple of 3 floats or None
        Gyro and accelerometer variances; None: from the scenario's sensor model in a flight
        (:meth:`with_sensor_noise`), else σ = 0.005 rad/s, 0.05 m/s².
    p0_gain, p0_bias : float
        Initial variances of g and f.
    p_gain_max, p_bias_max : float
        Variance caps (a rotor at zero thrust: g unobservable).
    t_start : float
        Estimation starts at this time, s.
    window, delta : float
        Window test: mean over ``window`` of νᵀS⁻¹ν below δ² (healthy mean 6).
    beta_gain, beta_fail, hysteresis : float
        Class thresholds on β̂ = 1 − ĝ and their hysteresis.
    bias_threshold, bias_rel : float
        A rotor is in the bias class from |f̂| ≥ max(bias_threshold, bias_rel × its hover
        thrust) (N); it leaves below 0.7 × that. The relative part keeps the wind drag the
        filter cannot see (≈ 3 % of the hex's hover thrust in 3.6 m/s) out of the bias class.
    confirm_time : float
        A new class must persist this long, s.
    not_isolated_time : float
        "Not isolated" must persist this long before it is declared (and the window test fail
        this long for the residual-based one), s.
    min_excitation : float
        Class frozen while the modelled thrust is below this fraction of hover thrust.
    model_drag : bool
        Use the model's drag with the measured velocity in the accelerometer prediction.
    report_bias : bool
        Put f̂ into ``Diagnosis.est_bias`` (what the allocator compensates in ``estimated``
        mode); False reports zeros there (the classes still use f̂).
    report_force : bool
        Add the estimated external force's body-z component, shared equally, to
        ``est_bias`` (what the allocator can cancel through the rotors; not a rotor fault:
        off by default, the classes never use it).
    attitude_tau : float
        Time constant, s, of the diagnoser's own attitude: the gyro integrated and pulled
        towards the measured attitude (a complementary filter; 0: the measured attitude as is).
        The filter rotates its world-frame force estimate into body axes with it, and white
        attitude noise there is not harmless: it adds noise to the world-force hypothesis'
        prediction and none to a body-fixed bias', so the filter drifts towards the bias (in
        an open-loop replay of seed 000's helix, 0.002 rad of attitude noise moved 1.2 of the
        4.8 m/s² push estimate into the rotors' biases, 0.004 rad 2.7; a constant 0.002 rad
        offset moved nothing). 0.05 s at 1 kHz cuts that noise ≈ 10× (gain α = dt / (τ + dt),
        σ √(α / (2 − α))); the gyro's own noise, integrated over τ, stays below 1e-4 rad.
    report_accel : bool
        Put the external force estimate divided by the mass (world axes, m/s²) into
        ``Diagnosis.est_accel``, which a controller in ``estimated`` mode compensates where its
        oracle mode uses the true disturbance; False reports zeros there.
    """

    q_omega: float = 1e-7
    q_gain: float = 2e-5
    q_bias: float = 2e-7
    q_acc: float = 1e-3
    q_force: float = 1e-6
    p0_force: float = 1e-2
    r_omega: tuple[float, float, float] | None = None
    r_acc: tuple[float, float, float] | None = None
    p0_gain: float = 1e-4
    p0_bias: float = 1e-4
    p_gain_max: float = 0.25
    p_bias_max: float = 1.0
    t_start: float = 0.025
    window: float = 0.04
    delta: float = 3.5
    beta_gain: float = 0.15
    beta_fail: float = 0.9
    hysteresis: float = 0.02
    bias_threshold: float = 0.15
    bias_rel: float = 0.06
    confirm_time: float = 0.02
    not_isolated_time: float = 0.1
    min_excitation: float = 0.2
    model_drag: bool = True
    report_bias: bool = True
    report_force: bool = False
    report_accel: bool = True
    attitude_tau: float = 0.05

    def __post_init__(self) -> None:
        def bad(key: str, why: str, value: object) -> ConfigError:
            return ConfigError(f"{why}, got {value!r}", key=f"observer.gains.{key}")

        if self.report_force and self.report_accel:
            raise bad("report_force", "report_force = true puts the external force into est_bias; "
                      "set report_accel = false too, or the force is compensated twice",
                      self.report_force)
        for key in ("q_omega", "q_gain", "q_bias", "q_acc", "q_force", "p0_force", "window",
                    "confirm_time", "bias_rel", "not_isolated_time", "t_start",
                    "min_excitation", "attitude_tau"):
            if not getattr(self, key) >= 0:  # (NaN too)
                raise bad(key, "must be ≥ 0", getattr(self, key))
        for key in ("p0_gain", "p0_bias", "p_gain_max", "p_bias_max", "delta",
                    "bias_threshold"):
            if not getattr(self, key) > 0:
                raise bad(key, "must be > 0", getattr(self, key))
        for key in ("r_omega", "r_acc"):
            v = getattr(self, key)
            if v is not None and (len(v) != 3 or not all(x > 0 for x in v)):
                raise bad(key, "needs 3 positive variances", v)
        if not 0 < self.beta_gain < self.beta_fail <= 1.0:
            raise bad("beta_gain/beta_fail", "need 0 < beta_gain < beta_fail ≤ 1",
                      (self.beta_gain, self.beta_fail))
        if not 0 <= self.hysteresis < self.beta_gain / 2:
            raise bad("hysteresis", "must be ≥ 0 and below beta_gain / 2", self.hysteresis)

    def measurement_variances(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        r_om = self.r_omega if self.r_omega is not None else (2.5e-5,) * 3
        r_ac = self.r_acc if self.r_acc is not None else (2.5e-3,) * 3
        return tuple(r_om), tuple(r_ac)

    def with_sensor_noise(self, gyro_std, acc_std, gyro_hold: float = 1.0,
                          acc_hold: float = 1.0) -> JointGains:
        """R from the sensor model, as the seed 001 bank does (``EKFBankGains``)."""
        return r_from_sensors(self, gyro_std, acc_std, gyro_hold, acc_hold)

    @classmethod
    def from_dict(cls, d: dict) -> JointGains:
        names = {f.name for f in fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ConfigError(f"unknown key(s) {sorted(unknown)}; expected some of "
                              f"{sorted(names)}", key="observer.gains")
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})


# --- P: parameters ------------------------------------------------------------------------------
P_NU, P_NX, P_DT, P_T_START, P_USE_DRAG, P_MASS = 0, 1, 2, 3, 4, 5
P_DRAG_LIN = 6
P_DRAG_QUAD = 9
P_N_WINDOW = 12
P_N_DELTA2 = 13
P_BETA_GAIN = 14
P_BETA_FAIL = 15
P_HYST = 16
P_BIAS_THR = 17
P_CONFIRM = 18
P_NI_TIME = 19
P_EV_CAP = 20
P_S_BUF = 21
P_S_LEN = 22
P_PGMAX = 23
P_PFMAX = 24
P_BIAS_REL = 25
P_REPORT_BIAS = 26
P_REPORT_FORCE = 27
P_REPORT_ACCEL = 28
P_ATT_ALPHA = 29  # complementary-filter gain per step, dt / (τ + dt); 1: measured
P_DECAY = 32
P_MEANF = P_DECAY + NU_MAX
P_THRUST_MIN = P_MEANF + NU_MAX
P_HOVER = P_THRUST_MIN + NU_MAX
P_CTAU = P_HOVER + NU_MAX  # dt J⁻¹ B_τ (3, NU_MAX)
P_BFM = P_CTAU + 3 * NU_MAX  # B_F / m (3, NU_MAX)
P_J = P_BFM + 3 * NU_MAX
P_JINV = P_J + 9
P_A0 = P_JINV + 9
P_Q = P_A0 + 9  # diagonal (NX_MAX)
P_R = P_Q + NX_MAX  # diagonal (6)
P_X0VAR = P_R + 6  # initial variances (NX_MAX)
P_N = P_X0VAR + NX_MAX

# --- S: state --------------------------------------------------------------------------------
S_STARTED, S_LAG_INIT, S_K, S_ISOLATED, S_EV_N, S_EV_LOST, S_BAD_SINCE, S_WSUM = range(8)
S_LAG_T = 8
S_X = S_LAG_T + NU_MAX
S_COV = S_X + NX_MAX
S_CLASS = S_COV + NX_MAX * NX_MAX
S_PENDING = S_CLASS + NU_MAX
S_SINCE = S_PENDING + NU_MAX
S_EXCITED = S_SINCE + NU_MAX
S_GREP = S_EXCITED + NU_MAX  # reported ĝ
S_FREP = S_GREP + NU_MAX  # reported f̂
S_NIS = S_FREP + NU_MAX
# scratch
W_TM = S_NIS + 1
W_TN = W_TM + NU_MAX
W_AD = W_TN + NU_MAX
W_F = W_AD + 3  # (NX_MAX, NX_MAX) Jacobian
W_T1 = W_F + NX_MAX * NX_MAX  # (NX_MAX, NX_MAX)
W_H = W_T1 + NX_MAX * NX_MAX  # (6, NX_MAX), rows 3..5 used (accelerometer)
W_PH = W_H + 6 * NX_MAX  # (P Hᵀ)ᵀ (6, NX_MAX)
W_SM = W_PH + 6 * NX_MAX  # S (6, 6) then its Cholesky factor
W_K = W_SM + 36  # W = L⁻¹ (P Hᵀ)ᵀ (6, NX_MAX), S = L Lᵀ
W_NU = W_K + 6 * NX_MAX  # innovation ν (6) and L⁻¹ν (6)
W_XP = W_NU + 12  # predicted state (NX_MAX)
W_TMP = W_XP + NX_MAX  # spare (6): keeps the layout of S
W_FZB = W_TMP + 6  # body-z component of the external force estimate, N
S_QF = W_FZB + 1  # the diagnoser's attitude (w, x, y, z); w = 0 before the first sample
S_EV = S_QF + 4
_jit = njit(cache=True, error_model="numpy", nogil=True)


def _lag_factors(tau: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    tau = np.asarray(tau, dtype=float)
    pos = tau > 0
    safe = np.where(pos, tau, 1.0)
    decay = np.where(pos, np.exp(-dt / safe), 0.0)
    return decay, np.where(pos, safe / dt * (1.0 - decay), 0.0)


def pack(obs: JointEKF, event_capacity: int = EVENT_CAPACITY) -> tuple[np.ndarray, np.ndarray]:
    """``(P, S0)``: the constants of ``obs`` and its state right after ``reset()``."""
    p, g, dt = obs.params, obs.gains, obs.dt
    B6 = np.asarray(p.B6, dtype=float)
    nu = B6.shape[1]
    if not 1 <= nu <= NU_MAX:
        raise ValueError(f"joint diagnoser supports 1..{NU_MAX} rotors, got {nu}")
    nx = 6 + 2 * nu
    J = np.asarray(p.inertia, dtype=float)
    Jinv = np.linalg.inv(J)
    m = float(p.mass)
    n_window = max(1, round(g.window / dt))
    P = np.zeros(P_N)
    P[P_NU], P[P_NX], P[P_DT], P[P_T_START] = nu, nx, dt, g.t_start
    dl = np.asarray(p.drag_linear, dtype=float)
    dq = np.asarray(p.drag_quadratic, dtype=float)
    P[P_USE_DRAG] = 1.0 if g.model_drag and (np.any(dl) or np.any(dq)) else 0.0
    P[P_MASS] = m
    P[P_DRAG_LIN:P_DRAG_LIN + 3] = dl
    P[P_DRAG_QUAD:P_DRAG_QUAD + 3] = dq
    P[P_N_WINDOW] = n_window
    P[P_N_DELTA2] = n_window * g.delta**2
    P[P_BETA_GAIN], P[P_BETA_FAIL], P[P_HYST] = g.beta_gain, g.beta_fail, g.hysteresis
    P[P_BIAS_THR], P[P_CONFIRM], P[P_NI_TIME] = g.bias_threshold, g.confirm_time, \
        g.not_isolated_time
    P[P_EV_CAP] = event_capacity
    P[P_S_BUF] = S_EV + EV_REC * event_capacity
    P[P_S_LEN] = P[P_S_BUF] + n_window
    P[P_PGMAX], P[P_PFMAX] = g.p_gain_max, g.p_bias_max
    P[P_BIAS_REL] = g.bias_rel
    P[P_REPORT_BIAS] = 1.0 if g.report_bias else 0.0
    P[P_REPORT_FORCE] = 1.0 if g.report_force else 0.0
    P[P_REPORT_ACCEL] = 1.0 if g.report_accel else 0.0
    P[P_ATT_ALPHA] = dt / (g.attitude_tau + dt)
    decay, meanf = _lag_factors(p.motor_tau, dt)
    hover = np.asarray(p.hover_ctrl, dtype=float)
    P[P_DECAY:P_DECAY + nu] = decay
    P[P_MEANF:P_MEANF + nu] = meanf
    P[P_THRUST_MIN:P_THRUST_MIN + nu] = g.min_excitation * hover
    P[P_HOVER:P_HOVER + nu] = np.maximum(hover, 1e-6)
    ctau = np.zeros((3, NU_MAX))
    ctau[:, :nu] = dt * Jinv @ B6[3:]
    bfm = np.zeros((3, NU_MAX))
    bfm[:, :nu] = B6[:3] / m
    P[P_CTAU:P_CTAU + 3 * NU_MAX] = ctau.ravel()
    P[P_BFM:P_BFM + 3 * NU_MAX] = bfm.ravel()
    P[P_J:P_J + 9] = J.ravel()
    P[P_JINV:P_JINV + 9] = Jinv.ravel()
    P[P_A0:P_A0 + 9] = (np.eye(3) - dt * Jinv @ np.diag(np.asarray(p.drag_angular,
                                                                    dtype=float))).ravel()
    q = np.zeros(NX_MAX)
    q[:3] = g.q_omega
    q[3:3 + nu] = g.q_gain
    q[3 + nu:3 + 2 * nu] = g.q_bias
    q[3 + 2 * nu:nx] = g.q_force
    P[P_Q:P_Q + NX_MAX] = q
    r_om, r_ac = g.measurement_variances()
    P[P_R:P_R + 6] = [*r_om, *(v + g.q_acc for v in r_ac)]
    x0 = np.zeros(NX_MAX)
    x0[:3] = 1e-4
    x0[3:3 + nu] = g.p0_gain
    x0[3 + nu:3 + 2 * nu] = g.p0_bias
    x0[3 + 2 * nu:nx] = g.p0_force
    P[P_X0VAR:P_X0VAR + NX_MAX] = x0
    return P, reset_state(P)


def reset_state(P: np.ndarray) -> np.ndarray:
    nu, nx = int(P[P_NU]), int(P[P_NX])
    S = np.zeros(int(P[P_S_LEN]))
    S[S_ISOLATED] = -1.0
    S[S_BAD_SINCE] = np.inf
    S[S_X + 3:S_X + 3 + nu] = 1.0
    cov = S[S_COV:S_COV + NX_MAX * NX_MAX].reshape(NX_MAX, NX_MAX)
    cov[:nx, :nx] = np.diag(P[P_X0VAR:P_X0VAR + nx])
    S[S_EXCITED:S_EXCITED + nu] = -np.inf
    S[S_GREP:S_GREP + nu] = 1.0
    return S


# ------------------------------------------------------------------------------------------------
# The law
# ------------------------------------------------------------------------------------------------


@_jit
def step(P, S, t, meas, u, diag_out, tel_out):
    """One diagnoser step at ``t`` in place on ``S`` (module docstring). ``meas`` float64[19]
    (layout M_*), ``u`` the commands applied since the last call; writes ``diag_out[:3 nu + 1]``
    and ``tel_out[:3 nu + 3]`` (raw ĝ, raw f̂, effective-thrust change ΔT/T_hover per rotor; the
    external force estimate / m, world axes, m/s², whatever ``report_accel`` says)."""
    nu = int(P[P_NU])
    T = S[S_LAG_T:S_LAG_T + nu]
    Tm = S[W_TM:W_TM + nu]
    Tn = S[W_TN:W_TN + nu]
    motor_lag_into(T, Tm, Tn, u[:nu], P[P_MEANF:P_MEANF + nu], P[P_DECAY:P_DECAY + nu],
                   S[S_LAG_INIT:S_LAG_INIT + 1])
    if t < P[P_T_START] - 1e-9:
        _outputs(P, S, nu, diag_out, tel_out)
        return
    if S[S_STARTED] == 0.0:
        for r in range(3):
            S[S_X + r] = meas[lay.M_OMEGA + r]
        S[S_STARTED] = 1.0
        _outputs(P, S, nu, diag_out, tel_out)
        return
    qf = S[S_QF:S_QF + 4]
    _attitude(P, qf, meas)
    ad = S[W_AD:W_AD + 3]
    if P[P_USE_DRAG] != 0.0:
        drag_specific_force_into(ad, P[P_DRAG_LIN:P_DRAG_LIN + 3], P[P_DRAG_QUAD:P_DRAG_QUAD + 3],
                                 P[P_MASS], meas[lay.M_VEL:lay.M_VEL + 3], qf)
    else:
        for c in range(3):
            ad[c] = 0.0
    _filter(P, S, nu, meas)
    _decide(P, S, nu, t)
    _outputs(P, S, nu, diag_out, tel_out)


@_jit
def _attitude(P, q, meas):
    """The diagnoser's attitude ``q`` (in place): the previous one turned by the measured body
    rate over one step (first order), then pulled by ``P_ATT_ALPHA`` towards the measured
    attitude (normalised linear blend on the same hemisphere, a complementary filter); the
    measured attitude itself at the first sample or with ``attitude_tau = 0``."""
    mw, mx, my, mz = (meas[lay.M_QUAT], meas[lay.M_QUAT + 1], meas[lay.M_QUAT + 2],
                      meas[lay.M_QUAT + 3])
    a = P[P_ATT_ALPHA]
    if (q[0] == 0.0 and q[1] == 0.0 and q[2] == 0.0 and q[3] == 0.0) or a >= 1.0:
        q[0], q[1], q[2], q[3] = mw, mx, my, mz
        return
    h = 0.5 * P[P_DT]
    wx, wy, wz = meas[lay.M_OMEGA] * h, meas[lay.M_OMEGA + 1] * h, meas[lay.M_OMEGA + 2] * h
    qw, qx, qy, qz = q[0], q[1], q[2], q[3]
    # q ⊗ (1, ω dt / 2): the body rate turns the body frame
    pw = qw - qx * wx - qy * wy - qz * wz
    px = qx + qw * wx + qy * wz - qz * wy
    py = qy + qw * wy + qz * wx - qx * wz
    pz = qz + qw * wz + qx * wy - qy * wx
    if pw * mw + px * mx + py * my + pz * mz < 0.0:
        mw, mx, my, mz = -mw, -mx, -my, -mz
    pw += a * (mw - pw)
    px += a * (mx - px)
    py += a * (my - py)
    pz += a * (mz - pz)
    n = math.sqrt(pw * pw + px * px + py * py + pz * pz)
    if not n > 0.0:  # a NaN measurement: restart from the next one
        q[0] = q[1] = q[2] = q[3] = 0.0
        return
    q[0], q[1], q[2], q[3] = pw / n, px / n, py / n, pz / n


@_jit
def _filter(P, S, nu, meas):
    """EKF predict and update over the full state (structured: F is the identity below its
    first three rows, H = [[I₃, 0], [0, Ha]])."""
    nx = 6 + 2 * nu
    od = 3 + 2 * nu  # the external force (world, N)
    x = S[S_X:S_X + nx]
    cov = S[S_COV:S_COV + NX_MAX * NX_MAX].reshape((NX_MAX, NX_MAX))
    F = S[W_F:W_F + NX_MAX * NX_MAX].reshape((NX_MAX, NX_MAX))
    T1 = S[W_T1:W_T1 + NX_MAX * NX_MAX].reshape((NX_MAX, NX_MAX))
    H = S[W_H:W_H + 6 * NX_MAX].reshape((6, NX_MAX))
    PHt = S[W_PH:W_PH + 6 * NX_MAX].reshape((6, NX_MAX))
    Sm = S[W_SM:W_SM + 36].reshape((6, 6))
    W = S[W_K:W_K + 6 * NX_MAX].reshape((6, NX_MAX))
    nv = S[W_NU:W_NU + 12]
    xp = S[W_XP:W_XP + NX_MAX]
    Tm = S[W_TM:W_TM + nu]
    Tn = S[W_TN:W_TN + nu]
    ad = S[W_AD:W_AD + 3]
    J = P[P_J:P_J + 9].reshape((3, 3))
    Ji = P[P_JINV:P_JINV + 9].reshape((3, 3))
    A0 = P[P_A0:P_A0 + 9].reshape((3, 3))
    Ct = P[P_CTAU:P_CTAU + 3 * NU_MAX].reshape((3, NU_MAX))
    Bf = P[P_BFM:P_BFM + 3 * NU_MAX].reshape((3, NU_MAX))
    dt = P[P_DT]
    w0, w1, w2 = x[0], x[1], x[2]
    # Jω and ω × Jω
    h0 = J[0, 0] * w0 + J[0, 1] * w1 + J[0, 2] * w2
    h1 = J[1, 0] * w0 + J[1, 1] * w1 + J[1, 2] * w2
    h2 = J[2, 0] * w0 + J[2, 1] * w1 + J[2, 2] * w2
    c0 = w1 * h2 - w2 * h1
    c1 = w2 * h0 - w0 * h2
    c2 = w0 * h1 - w1 * h0
    # --- prediction
    for r in range(3):
        acc = A0[r, 0] * w0 + A0[r, 1] * w1 + A0[r, 2] * w2
        acc -= dt * (Ji[r, 0] * c0 + Ji[r, 1] * c1 + Ji[r, 2] * c2)
        for j in range(nu):
            acc += Ct[r, j] * (x[3 + j] * Tm[j] + x[3 + nu + j])
        xp[r] = acc
    for i in range(3, nx):
        xp[i] = x[i]
    # Jacobian rows 0..2: ∂ω⁺/∂ω = A0 + dt J⁻¹([Jω]× − [ω]× J) and the parameter columns. F is
    # the identity below them and zero in their d columns, so only F[:3, :od] is formed and used.
    # M = [Jω]× − [ω]× J
    M = T1  # borrow the first 3×3 of the scratch
    sk_h = ((0.0, -h2, h1), (h2, 0.0, -h0), (-h1, h0, 0.0))
    sk_w = ((0.0, -w2, w1), (w2, 0.0, -w0), (-w1, w0, 0.0))
    for r in range(3):
        for c in range(3):
            s = sk_h[r][c]
            for k in range(3):
                s -= sk_w[r][k] * J[k, c]
            M[r, c] = s
    for r in range(3):
        for c in range(3):
            s = A0[r, c]
            for k in range(3):
                s += dt * Ji[r, k] * M[k, c]
            F[r, c] = s
        for j in range(nu):
            F[r, 3 + j] = Ct[r, j] * Tm[j]
            F[r, 3 + nu + j] = Ct[r, j]
    # P⁻ = F P Fᵀ + Q. F is the identity below its first three rows (the parameters and d are
    # random walks), so only those rows and columns change: T1[:3] = F[:3] P, then
    # P⁻[:3, 3:] = T1[:3, 3:], P⁻[:3, :3] = T1[:3] F[:3]ᵀ; P⁻[3:, 3:] = P[3:, 3:].
    # Speed (here and below; `scripts/joint_diagnosis.py --speed` times the step): P is
    # exactly symmetric (every write is mirrored), so its rows serve as columns and every
    # product reads contiguous rows; the products of F P and P Hᵀ keep three independent sums
    # in registers (the three rows of F, of H's accelerometer block) instead of re-reading
    # and re-writing each output once per term; P⁺ = P⁻ − Wᵀ W subtracts the six-term sum at
    # once; the forward solve multiplies by the reciprocal of the pivot. Terms that are
    # structurally zero (F's d columns, H's zero blocks) are skipped.
    # F's gain and bias columns share Ct (F[r, 3+j] = Ct[r, j] Tm[j], F[r, 3+nu+j] = Ct[r, j]):
    # the two are summed per rotor first, which saves a third of the products
    for c in range(nx):
        # P is exactly symmetric: its row c serves as column c
        a0 = F[0, 0] * cov[c, 0] + F[0, 1] * cov[c, 1] + F[0, 2] * cov[c, 2]
        a1 = F[1, 0] * cov[c, 0] + F[1, 1] * cov[c, 1] + F[1, 2] * cov[c, 2]
        a2 = F[2, 0] * cov[c, 0] + F[2, 1] * cov[c, 1] + F[2, 2] * cov[c, 2]
        for j in range(nu):
            v = Tm[j] * cov[c, 3 + j] + cov[c, 3 + nu + j]
            a0 += Ct[0, j] * v
            a1 += Ct[1, j] * v
            a2 += Ct[2, j] * v
        T1[0, c] = a0
        T1[1, c] = a1
        T1[2, c] = a2
    for r in range(3):
        for c in range(3, nx):
            cov[r, c] = T1[r, c]
            cov[c, r] = T1[r, c]
        for c in range(r, 3):
            s = 0.0
            for k in range(od):
                s += T1[r, k] * F[c, k]
            cov[r, c] = s
            cov[c, r] = s
    for i in range(nx):
        cov[i, i] += P[P_Q + i]
    # caps (a rotor at zero thrust: its g is unobservable and its variance would grow)
    for j in range(nu):
        if cov[3 + j, 3 + j] > P[P_PGMAX]:
            _scale_row_col(cov, nx, 3 + j, math.sqrt(P[P_PGMAX] / cov[3 + j, 3 + j]))
        k = 3 + nu + j
        if cov[k, k] > P[P_PFMAX]:
            _scale_row_col(cov, nx, k, math.sqrt(P[P_PFMAX] / cov[k, k]))
    # --- measurement: H = [[I₃, 0], [0, Ha]]; of the accelerometer block Ha = H[3:, 3:] only its d
    # columns are stored (its gain and bias columns are Bf Tn and Bf, read through Bf; the gyro
    # rows select ω, so their products are copies)
    # body-to-world rotation of the diagnoser's attitude: the force's body components are Rᵀ d
    qw = S[S_QF]
    qx = S[S_QF + 1]
    qy = S[S_QF + 2]
    qz = S[S_QF + 3]
    n2 = qw * qw + qx * qx + qy * qy + qz * qz
    if n2 > 0.0:
        sc = 1.0 / n2
    else:
        qw, sc = 1.0, 1.0
    Rm = ((1.0 - 2.0 * sc * (qy * qy + qz * qz), 2.0 * sc * (qx * qy - qw * qz),
           2.0 * sc * (qx * qz + qw * qy)),
          (2.0 * sc * (qx * qy + qw * qz), 1.0 - 2.0 * sc * (qx * qx + qz * qz),
           2.0 * sc * (qy * qz - qw * qx)),
          (2.0 * sc * (qx * qz - qw * qy), 2.0 * sc * (qy * qz + qw * qx),
           1.0 - 2.0 * sc * (qx * qx + qy * qy)))
    im = 1.0 / P[P_MASS]
    for r in range(3):
        nv[r] = meas[lay.M_OMEGA + r] - xp[r]
        a = ad[r]
        for c in range(3):
            a += Rm[c][r] * xp[od + c] * im
            H[3 + r, od + c] = Rm[c][r] * im
        for j in range(nu):
            a += Bf[r, j] * (xp[3 + j] * Tn[j] + xp[3 + nu + j])
        nv[3 + r] = meas[lay.M_ACC + r] - a
    # PHt = (P Hᵀ)ᵀ: the gyro rows are rows 0..2 of P, the accelerometer rows Ha P[3:, :]
    for c in range(3):
        for r in range(nx):
            PHt[c, r] = cov[c, r]
    # (Ha's gain and bias columns share Bf, as F's share Ct)
    for r in range(nx):
        a3 = 0.0
        a4 = 0.0
        a5 = 0.0
        for j in range(nu):
            v = Tn[j] * cov[r, 3 + j] + cov[r, 3 + nu + j]
            a3 += Bf[0, j] * v
            a4 += Bf[1, j] * v
            a5 += Bf[2, j] * v
        for k in range(od, nx):
            v = cov[r, k]
            a3 += H[3, k] * v
            a4 += H[4, k] * v
            a5 += H[5, k] * v
        PHt[3, r] = a3
        PHt[4, r] = a4
        PHt[5, r] = a5
    # S = H P Hᵀ + R, lower triangle (all the Cholesky factorisation reads)
    for r in range(6):
        for c in range(r + 1):
            if r < 3:
                s = PHt[c, r]
            else:
                s = 0.0
                for j in range(nu):
                    s += Bf[r - 3, j] * (Tn[j] * PHt[c, 3 + j] + PHt[c, 3 + nu + j])
                for k in range(od, nx):
                    s += H[r, k] * PHt[c, k]
            Sm[r, c] = s
        Sm[r, r] += P[P_R + r]
    # Cholesky S = L Lᵀ in place (lower; the upper triangle is never read)
    for c in range(6):
        s = Sm[c, c]
        for k in range(c):
            s -= Sm[c, k] * Sm[c, k]
        d = math.sqrt(s) if s > 1e-300 else 1e-150
        Sm[c, c] = d
        for r in range(c + 1, 6):
            s = Sm[r, c]
            for k in range(c):
                s -= Sm[r, k] * Sm[c, k]
            Sm[r, c] = s / d
    # With S = L Lᵀ and W = L⁻¹ (P Hᵀ)ᵀ, y = L⁻¹ ν: K ν = Wᵀ y, K S Kᵀ = Wᵀ W and NIS = yᵀ y,
    # so one forward solve serves the gain, the update and the test (no backward solve, and
    # no K formed)
    y = nv[6:12]
    for r in range(6):
        s = nv[r]
        for k in range(r):
            s -= Sm[r, k] * y[k]
        y[r] = s / Sm[r, r]
    nis = 0.0
    for r in range(6):
        nis += y[r] * y[r]
    S[S_NIS] = nis
    for c in range(6):
        for r in range(nx):
            W[c, r] = PHt[c, r]
        for k in range(c):
            lck = Sm[c, k]
            for r in range(nx):
                W[c, r] -= lck * W[k, r]
        d = 1.0 / Sm[c, c]
        for r in range(nx):
            W[c, r] *= d
    # state update
    for r in range(nx):
        x[r] = xp[r]
    for c in range(6):
        v = y[c]
        for r in range(nx):
            x[r] += W[c, r] * v
    S[W_FZB] = Rm[0][2] * x[od] + Rm[1][2] * x[od + 1] + Rm[2][2] * x[od + 2]
    # P⁺ = P⁻ − K S Kᵀ = P⁻ − Wᵀ W, upper triangle mirrored (symmetric by construction;
    # the Joseph form cost 4× more on the hex, and the added Q keeps P⁻ well inside PSD)
    for r in range(nx):
        k0, k1, k2, k3, k4, k5 = W[0, r], W[1, r], W[2, r], W[3, r], W[4, r], W[5, r]
        for c in range(r, nx):
            cov[r, c] -= (k0 * W[0, c] + k1 * W[1, c] + k2 * W[2, c]
                          + k3 * W[3, c] + k4 * W[4, c] + k5 * W[5, c])
        for c in range(r + 1, nx):
            cov[c, r] = cov[r, c]


@_jit
def _scale_row_col(cov, nx, i, f):
    for k in range(nx):
        cov[i, k] *= f
        cov[k, i] *= f


@_jit
def _decide(P, S, nu, t):
    """Window test, reported estimates, classes with hysteresis and confirmation, events."""
    N = int(P[P_N_WINDOW])
    buf0 = int(P[P_S_BUF])
    k = int(S[S_K])
    slot = k % N
    S[S_WSUM] += S[S_NIS] - (S[buf0 + slot] if k >= N else 0.0)
    S[buf0 + slot] = S[S_NIS]
    S[S_K] = k + 1
    if k + 1 >= N and (k + 1) % N == 0:  # exact re-sum once per window (no drift)
        s = 0.0
        for i in range(N):
            s += S[buf0 + i]
        S[S_WSUM] = s
    bad = k + 1 >= N and S[S_WSUM] > P[P_N_DELTA2]
    if bad:
        if S[S_BAD_SINCE] == np.inf:
            S[S_BAD_SINCE] = t
    else:
        S[S_BAD_SINCE] = np.inf
    bg, bf, h, fthr = P[P_BETA_GAIN], P[P_BETA_FAIL], P[P_HYST], P[P_BIAS_THR]
    Tn = S[W_TN:W_TN + nu]
    any_fault = False
    best, best_v = -1, 0.0
    for i in range(nu):
        g = S[S_X + 3 + i]
        f = S[S_X + 3 + nu + i]
        # an effectiveness above nominal is a positive bias at this thrust (docstring, 2.)
        if g > 1.0:
            f = f + (g - 1.0) * Tn[i]
            g = 1.0
        S[S_GREP + i] = g
        S[S_FREP + i] = f
        dev = abs((g - 1.0) * Tn[i] + f) / P[P_HOVER + i]
        if dev > best_v:
            best, best_v = i, dev
        # observability gate: the class of a rotor at (near) zero thrust is frozen
        if Tn[i] < P[P_THRUST_MIN + i]:
            S[S_EXCITED + i] = np.inf
            continue
        if S[S_EXCITED + i] == np.inf:
            S[S_EXCITED + i] = t
        if t - S[S_EXCITED + i] < P[P_N_WINDOW] * P[P_DT]:
            continue
        beta = 1.0 - g
        cur = int(S[S_CLASS + i])
        # hysteresis: leaving the current class needs the threshold passed by h
        up_g = bg + (h if cur < GAIN_FAULT or cur >= BIAS else -h)
        up_f = bf + (h if cur != FAILURE else -h)
        fth = max(fthr, P[P_BIAS_REL] * P[P_HOVER + i])
        if cur >= BIAS:  # bias or not isolated: leaving needs the lower threshold
            fth *= 0.7
        # the effective-thrust change at this thrust, N (g and f together)
        dthrust = (g - 1.0) * Tn[i] + f
        if beta >= up_f:
            tgt = FAILURE
        elif beta >= up_g:
            tgt = GAIN_FAULT
        elif abs(f) >= fth:
            tgt = BIAS
        elif -dthrust >= fth:
            # a deficit below the gain-fault band that f̂ does not (yet) explain: a small loss
            # or a negative bias, not separable at constant thrust (docstring, 3.)
            tgt = NOT_ISOLATED
        elif cur == NOT_ISOLATED and bad:
            tgt = cur  # declared from the residual (below): held while it stays significant
        else:
            tgt = HEALTHY
        if tgt != HEALTHY:
            any_fault = True
        _propose(P, S, i, t, cur, tgt)
    # not isolated: the residual is significant for long, but no rotor's estimate explains it
    if (not any_fault) and S[S_BAD_SINCE] != np.inf and t - S[S_BAD_SINCE] >= P[P_NI_TIME] \
            and best >= 0:
        for i in range(nu):
            cur = int(S[S_CLASS + i])
            if i == best and cur == HEALTHY:
                _propose(P, S, i, t, cur, NOT_ISOLATED)
    # isolated: the faulty rotor with the largest effective-thrust change
    iso, iso_v = -1, -1.0
    for i in range(nu):
        c = int(S[S_CLASS + i])
        if c != HEALTHY:
            v = abs((S[S_GREP + i] - 1.0) * Tn[i] + S[S_FREP + i]) + (10.0 if c == FAILURE else 0)
            if v > iso_v:
                iso, iso_v = i, v
    S[S_ISOLATED] = iso


@_jit
def _propose(P, S, i, t, cur, tgt):
    """Commit class ``tgt`` for rotor ``i`` once it has persisted ``confirm_time``."""
    if tgt == cur:
        S[S_PENDING + i] = cur
        return
    if S[S_PENDING + i] != tgt:
        S[S_PENDING + i] = tgt
        S[S_SINCE + i] = t
    # "not isolated" must persist longer: right after a large step the joint estimate spreads
    # the deficit over a neighbour for a few tens of ms while it converges
    confirm = P[P_NI_TIME] if tgt == NOT_ISOLATED else P[P_CONFIRM]
    if t - S[S_SINCE + i] >= confirm - 1e-12:
        S[S_CLASS + i] = tgt
        n = int(S[S_EV_N])
        if n < int(P[P_EV_CAP]):
            o = S_EV + EV_REC * n
            S[o] = t
            S[o + 1] = i
            S[o + 2] = cur
            S[o + 3] = tgt
            S[o + 4] = 1.0 - S[S_GREP + i]
            S[o + 5] = S[S_FREP + i]
            S[S_EV_N] = n + 1
        else:
            S[S_EV_LOST] += 1.0


@_jit
def _outputs(P, S, nu, diag_out, tel_out):
    for i in range(nu):
        diag_out[i] = S[S_GREP + i] if S[S_GREP + i] > 0.0 else 0.0
        diag_out[nu + i] = S[S_CLASS + i]
        b = S[S_FREP + i] if P[P_REPORT_BIAS] != 0.0 else 0.0
        if P[P_REPORT_FORCE] != 0.0:
            b += S[W_FZB] / nu
        diag_out[2 * nu + 1 + i] = b
        tel_out[i] = S[S_X + 3 + i]
        tel_out[nu + i] = S[S_X + 3 + nu + i]
        tel_out[2 * nu + i] = ((S[S_GREP + i] - 1.0) * S[W_TN + i] + S[S_FREP + i]) \
            / P[P_HOVER + i]
    diag_out[2 * nu] = S[S_ISOLATED]
    od = S_X + 3 + 2 * nu
    im = 1.0 / P[P_MASS]
    for c in range(3):
        a = S[od + c] * im
        tel_out[3 * nu + c] = a
        diag_out[3 * nu + 1 + c] = a if P[P_REPORT_ACCEL] != 0.0 else 0.0


# ------------------------------------------------------------------------------------------------
# Python side
# ------------------------------------------------------------------------------------------------


def _event(S: np.ndarray, n: int) -> tuple[float, str]:
    o = S_EV + EV_REC * n
    t, i, new = float(S[o]), int(S[o + 1]), int(S[o + 3])
    beta, f = float(S[o + 4]), float(S[o + 5])
    name = CLASS_NAMES[new]
    if new == BIAS:
        return t, f"rotor{i + 1}: {name}, f̂={f:+.2f} N"
    if new == NOT_ISOLATED:
        return t, f"rotor{i + 1}: {name}"
    return t, f"rotor{i + 1}: {name}, β̂={beta:.2f}"


def events_from_state(P: np.ndarray, S: np.ndarray, obs: object | None = None
                      ) -> list[tuple[float, str]]:
    """The ``(t, text)`` class changes recorded in ``S``."""
    lost = int(S[S_EV_LOST])
    if lost:
        warnings.warn(f"joint diagnoser: {lost} class change(s) not recorded (buffer full)",
                      stacklevel=2)
    return [_event(S, n) for n in range(int(S[S_EV_N]))]


def diagnosis(P: np.ndarray, diag_out: np.ndarray) -> Diagnosis:
    nu = int(P[P_NU])
    return Diagnosis(est_gain=diag_out[:nu].copy(), fault_class=diag_out[nu:2 * nu].astype(int),
                     isolated=int(diag_out[2 * nu]),
                     est_bias=diag_out[2 * nu + 1:3 * nu + 1].copy(),
                     est_accel=diag_out[3 * nu + 1:3 * nu + 4].copy())


def unpack(obs: JointEKF, P: np.ndarray, S: np.ndarray) -> None:
    """Write a compiled flight's state ``S`` into ``obs`` (it then continues that flight)."""
    if len(S) != len(obs.kernel_S) or not np.array_equal(P, obs.kernel_P):
        raise ValueError("P/S are not this diagnoser's pack()")
    events = events_from_state(P, S, obs)
    obs.kernel_S[:] = S
    obs.kernel_S[S_EV_N] = 0.0
    obs.kernel_S[S_EV_LOST] = 0.0
    obs.events[:] = events
    _outputs(obs.kernel_P, obs.kernel_S, obs.nu, obs._diag, obs._tel)


class JointEKF:
    """Joint diagnoser of all rotors (module docstring). ``step`` is the module's :func:`step`.

    Parameters
    ----------
    params : NominalParams
        Frozen nominal parameters (mass, inertia, B6, motor lag, drag, hover thrust).
    gains : JointGains
        Tuning.
    dt : float
        Period, s.
    """

    name = "joint_ekf"
    Gains = JointGains
    kernel = __name__

    def __init__(self, params: NominalParams, gains: JointGains | None = None,
                 dt: float = 0.002):
        if dt <= 0:
            raise ConfigError(f"observer period dt must be > 0, got {dt!r}", key="observer.dt")
        self.params = params
        self.gains = gains if gains is not None else JointGains()
        self.dt = float(dt)
        self.nu = int(np.asarray(params.B6).shape[1])
        #: what the diagnosis gives a controller in estimated mode (its robust terms need then
        #: only bound the estimate's error: ``controller.residual_bounds``)
        self.estimates = frozenset({"bias"} | ({"accel"} if self.gains.report_accel else set()))
        self.kernel_P, self._S0 = pack(self)
        self.kernel_S = self._S0.copy()
        nu = self.nu
        self._meas = np.zeros(lay.MEAS_N)
        self._u = np.zeros(nu)
        self._diag = np.zeros(lay.diag_n(nu))
        self._tel = np.zeros(3 * nu + 3)
        self.telemetry_names = (*(f"{w}_{k + 1}" for w in ("ghat", "fhat", "dthrust_rel")
                                  for k in range(nu)), "dhat_x", "dhat_y", "dhat_z")
        self.reset()

    def reset(self) -> None:
        self.kernel_S[:] = self._S0
        self.events: list[tuple[float, str]] = []
        _outputs(self.kernel_P, self.kernel_S, self.nu, self._diag, self._tel)

    def step(self, t: float, meas: Measurement, thrust_cmd: np.ndarray) -> Diagnosis:
        """One step with the sensors and the commands applied since the last call (N)."""
        m = self._meas
        for name, sl in lay.MEAS_SLICES.items():
            m[sl] = getattr(meas, name)
        return self.step_arrays(float(t), m, thrust_cmd)

    def step_arrays(self, t: float, meas: np.ndarray, thrust_cmd: np.ndarray) -> Diagnosis:
        """:meth:`step` on a measurement already in the layout of ``uav_mj.control.layout``
        (the only inputs the law gets: sensor values and commands)."""
        self._u[:] = thrust_cmd
        S = self.kernel_S
        step(self.kernel_P, S, float(t), np.asarray(meas, dtype=float), self._u, self._diag,
             self._tel)
        if S[S_EV_N] != 0.0:
            self.events.extend(_event(S, n) for n in range(int(S[S_EV_N])))
            S[S_EV_N] = 0.0
        return diagnosis(self.kernel_P, self._diag)

    @property
    def telemetry(self) -> np.ndarray:
        return self._tel.copy()

    @property
    def x(self) -> np.ndarray:
        """Filter state [p, q, r, g (nu), f (nu), d_w (3)]."""
        return self.kernel_S[S_X:S_X + 6 + 2 * self.nu].copy()

    @property
    def cov(self) -> np.ndarray:
        nx = 6 + 2 * self.nu
        return self.kernel_S[S_COV:S_COV + NX_MAX * NX_MAX].reshape(NX_MAX, NX_MAX)[:nx, :nx]

    @property
    def est_gain(self) -> np.ndarray:
        return self._diag[:self.nu].copy()

    @property
    def est_bias(self) -> np.ndarray:
        return self._diag[2 * self.nu + 1:3 * self.nu + 1].copy()

    @property
    def est_accel(self) -> np.ndarray:
        return self._diag[3 * self.nu + 1:3 * self.nu + 4].copy()

    @property
    def fault_class(self) -> np.ndarray:
        return self._diag[self.nu:2 * self.nu].astype(int)
