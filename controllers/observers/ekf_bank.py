"""EKF fault-observer bank with S-weighted fading memory (seed 001 §3.1, eqs. 5–19; SPEC §5).

The bank's law is written once, in this module, as the compiled function :func:`step` (numba):
:meth:`EKFBank.step` packs its inputs into arrays and calls it, and the compiled flight path
(``uav_mj/fastpath/``) calls the same function from its ``cfunc``, so both callbacks fly the
same machine code. The EKF arithmetic it calls is :mod:`controllers.observers.ekf_filter`. For a
debugger, run with ``NUMBA_DISABLE_JIT=1``: the step is then plain Python, line by line.

One augmented extended Kalman filter per rotor. Filter i estimates

    x_i = [p, q, r, a_x, a_y, a_z, g_i]

(body rates, rad/s; specific force in body axes, m/s²; the effectiveness gain of rotor i) from the
gyro and the accelerometer only, with the commanded rotor thrusts as inputs.

Mapping to the paper
--------------------
Seed 001 writes rotor i's lift as f_i = k_i Ω_i² (eq. 1) with k_i = (1 − β_i) k̄_i (eq. 2) and
its observer i augments the state with k̂_i (eq. 12). Our actuators take rotor *thrust* in newtons
(``data.ctrl``), so the nominal lift factor k̄_i is already inside the command, and the fault layer
scales the applied thrust: ``thrust_i = g_i × lag(u_i)``. Hence

    g_i = k_i / k̄_i = k̂_i / k̄_i (estimated),   β_i = 1 − g_i   (eq. 19),   nominal g_i = 1,

and the paper's "input Ω_i²" is our commanded thrust u_i (N).

Process model (discrete, one bank period dt)
-------------------------------------------
Motor lag. The simulator filters each command through a first-order lag of time constant
``params.motor_tau`` (nominal, designed value: knowledge the observer may use, unlike the fault
truth). The bank propagates that lag itself, shared by all filters, with the command held over
the period (the simulator applies the previous control step's command, zero-order hold):

    T_{k+1} = u + (T_k − u) e^{−dt/τ}                      (lagged thrust at the sample)
    T̄_k    = u + (T_k − u) (τ/dt)(1 − e^{−dt/τ})          (its mean over the period)

exact for a held command; τ = 0 means no lag (T = u). The lag state starts at the first command
received, in steady state (README).

Rotational dynamics (seed 001 eq. 5, Euler step, torque from the period-mean thrust):

    ω_{k+1} = ω_k + dt J⁻¹ ( B_τ W T̄_k − ω_k × J ω_k − D_ω ω_k )

Specific force (seed 001 eqs. 6 and 9). The accelerometer measures ``a = (F_thrust + F_drag)/m``
in body axes: the paper's eq. 9 (V̇ + ω × V − gravity, in body axes) is exactly that. It is an
algebraic function of the applied thrust, so the a-states carry no dynamics of their own: we make
them the *predicted* specific force at the next sample,

    a_{k+1} = ( B_F W T_{k+1} + F_drag(v_b) ) / m,

and their process noise q_a is the unmodelled specific force (gusts, vibration). Here
``W = diag(w)``, ``w_j = base_j`` (the gain the bank assumes for rotor j ≠ i: 1 while j is healthy,
its trusted estimate once j is declared faulty) and ``w_i = g_i`` (the state); ``B_F``, ``B_τ`` are
the force and torque rows of ``params.B6`` (N and N·m per newton of rotor thrust, tilt and reaction
torque included). ``F_drag`` uses the measured velocity (``ekf_filter.drag_specific_force_into``,
whose docstring states the drag convention we assume) and ``D_ω = diag(params.drag_angular)``;
both vanish for models without drag.

    g_{k+1} = g_k     (a constant; S-weighted fading lets it move).

Augmentation (SPEC §5, seed 001 eqs. 13–16): rotor i's input column moves into the state
Jacobian, scaled by its input, ``Φ̄_i = [[Φ, Γ^(i) u_i], [0, 1]]``, and the input-noise matrix Γ̄_i
is Γ with column i zeroed. Analytic Jacobian (tested against central differences):

    ∂ω⁺/∂ω = I + dt J⁻¹ ( [Jω]× − [ω]× J − D_ω ),   ∂ω⁺/∂g = dt J⁻¹ B_τ[:, i] T̄_i,
    ∂a⁺/∂g = B_F[:, i] T_{k+1,i} / m,               ∂a⁺/∂a = 0,   ∂g⁺/∂g = 1.

Filter (seed 001 eq. 18): ``P⁻ = S Φ P Φᵀ + Γ̄ Q_u Γ̄ᵀ + Q_x``, H = [I₆ 0], Joseph-form update.
Q_u is a relative thrust uncertainty of the other rotors (variance ``q_thrust_rel²`` on each
thrust, so Γ̄'s column j is ∂x⁺/∂ln T_j); Q_x = diag(q_omega, q_acc, q_gain) is additive. All
filters are stepped together, exploiting the structure: Φ̄'s a-columns are zero, H = [I₆ 0] so
S = P⁻[:6, :6] + R, K = P⁻[:, :6] S⁻¹, and the Joseph product is expanded with H's structure
(exactly, no optimality assumption; ``ekf_filter.filter_step_into``).

Observability at hover
----------------------
The measurement's sensitivity to g_i is ``[dt J⁻¹ B_τ[:, i] T̄_i ; B_F[:, i] T_i / m]``, non-zero as
soon as rotor i carries thrust: a loss on one rotor of a hovering craft produces a torque
imbalance (angular acceleration, seen by the gyro) and a specific-force drop (seen by the
accelerometer) whose direction is that rotor's column of B6. No excitation beyond hover is needed
for the single-rotor hypotheses; the columns of B6 differ, so the hypotheses are distinguishable.
A rotor switched off (T_i = 0) is unobservable: its estimate then holds, and the covariance,
inflated by S every step, is capped at ``p_gain_max``.

Convergence and S
-----------------
At steady state the fading filter's gain error shrinks by ≈ 1/S per step, independently of the
noise levels (e⁺ = e / (1 + S P I) with S P* I = S − 1): the time constant is dt / ln S, i.e.
51 ms for S = 1.04 at a 500 Hz bank. S is per step as in the paper; changing the bank rate
changes the memory in seconds.

Decision (seed 001 eq. 19 and the text around it; SPEC §5)
-----------------------------------------------------------
What seed 001 §3.1 says: for each observer i, if the 2-norm of its residual ‖δX_i‖₂ stays below a
constant δ over a time window, its lift-factor estimate k̂_i is trusted and β_i = 1 − k̂_i / k̄_i;
β_i < 0.15 is an environmental fluctuation, 0.15 ≤ β_i < 1 a gain fault, β_i = 1 a failure (seed
001 §2, SPEC §3.2). Here k̂_i / k̄_i is g_i, so β_i = 1 − ĝ_i.

What the paper leaves open, and what we do (documented in ``controllers/observers/README.md``):

* **Residual norm.** The residual mixes rad/s and m/s²; we whiten it with the filter's own
  innovation covariance and test the *windowed RMS* of the whitened norm,
  ``sqrt(mean_window(νᵀ S⁻¹ ν)) < δ``. A consistent 6-channel filter has E[νᵀS⁻¹ν] = 6, so the
  statistic sits near √6 ≈ 2.45; the default δ = 3.2 leaves ≈ 5 standard deviations of the
  windowed mean over 20 samples. A window mean is far more powerful than the paper's
  "every sample below δ" against the small persistent biases an almost-right model leaves.
* **Observability gate (ours).** A rotor whose modelled thrust is below ``min_excitation`` × its
  hover thrust, or has been above it for less than a window, is treated as failing the window
  test: its gain is unobservable at zero thrust (variance inflated by S), so its filter could
  explain anything with it; its trusted estimate and class are frozen.
* **Isolation across the bank.** Each filter alone may look plausible for a while, because every
  filter can explain the total-thrust drop by lowering its own gain. A healthy rotor is declared
  faulty only if (a) its filter passes the window test, (b) its β̂ is past the gain-fault
  threshold plus hysteresis, and (c) among all rotors not yet declared faulty, its filter has the
  largest innovation log-likelihood, accumulated in log space with exponential forgetting and a
  per-step floor (filterpy's lesson: a product of likelihoods underflows and never recovers).
  The condition must hold for ``confirm_time`` before the class changes.
* **Several faults.** Acceptance is sequential: once rotor k is declared faulty, every other
  filter's model uses k's trusted estimate in place of the nominal gain ("re-basing"), and its own
  gain state is re-initialised; a second faulty rotor then becomes the best explanation of what is
  left and is accepted in turn (seed 001 Fig. 7: rotor 3 and rotor 6). Healthy rotors' filters
  keep the nominal gain 1 in the others' models, so a wrong filter's transient estimate never
  leaks into the bank. One new faulty rotor per step at most.
* **Hysteresis.** Classes change with a band ±``hysteresis`` around 0.15 and the failure
  threshold, and only after the target class has persisted ``confirm_time``.

``Diagnosis.isolated`` is the faulty rotor with the largest β̂ (−1 if none).

One step (:func:`step`), in this order
--------------------------------------
1. The motor lag (the lag state starts at the first command); period-mean and end thrust.
2. ``t < t_start − 1e-9``: nothing else (nominal diagnosis); the first step at or after
   ``t_start`` only initialises the filters from the measurement (:func:`_start`).
3. The drag specific force when the bank models drag.
4. The filters (``ekf_filter.filter_step_into``) with the every-8th-step divergence guards.
5. The observability gate (``ekf_filter.observable_into``) when ``min_excitation > 0``.
6. The decision (:func:`_decide`): the every-step part (:func:`_decision_accumulate`: window
   buffer, running sum with an exact re-sum once per window, window test, trusted estimates,
   forgotten deviance, the "nothing can change" fast paths), then, when something may change,
   the transitions (:func:`_transitions`: classification with hysteresis, isolation gate,
   confirmation time, sequential acceptance, bands, ``base``, ``isolated``) and the class
   changes (:func:`_apply_changes`: an event record each, re-basing on a new fault).
7. The outputs (:func:`_outputs`): the diagnosis into ``diag_out``, the telemetry into ``tel_out``.

Arrays
------
:func:`pack` builds two flat float64 arrays from a constructed :class:`EKFBank`: ``P``
(parameters, constant for the flight) and ``S`` (every mutable quantity, plus scratch). The
bank keeps its own pair (``kernel_P``, ``kernel_S``) and its attributes (``x``, ``P``, ...) are
views into ``kernel_S``; :func:`unpack` writes a compiled flight's ``S`` into the bank
(``uav_mj/fastpath/``, ``CompiledFlight.sync``), after which it reads, and continues, as if it
had made those steps itself.

Events. Each class change is a record of ``EV_REC`` floats (t, rotor index, old class, new class,
β̂ as reported) in a buffer of ``event_capacity`` records; once it is full further changes are
counted (``S[S_EV_LOST]``), not stored. :func:`events_from_state` formats the records as
``(t, "rotor3: gain fault, β̂=0.26")``. :meth:`EKFBank.step` moves them into ``EKFBank.events``
after every step (so a Python flight's list is unbounded).

Layout (all offsets are indices into the float64 arrays; integers and flags are stored as
floats; per-rotor regions are ``NU_MAX`` long, of which the first ``nu`` are used; matrices are
row-major, ``x`` as (nu, 7), the covariances as (nu, 7, 7), ``Cbase`` as (6, nu))

P (``P_N`` floats)
    ====================  ======  ============================================================
    P_NU                  1       number of rotors nu (≤ NU_MAX)
    P_DT                  1       bank period, s
    P_T_START             1       ``gains.t_start``
    P_USE_DRAG            1       1: the bank adds the drag specific force
    P_MASS                1       ``model.mass``
    P_DRAG_LIN/QUAD       3 + 3   ``model.drag_lin``, ``model.drag_quad``
    P_USE_GATE            1       1: observability gate on (``min_excitation > 0``)
    P_WINDOW              1       ``gains.window``, s
    P_G0                  1       ``gains.g0``
    P_SQS                 1       √S
    P_Q2                  1       ``q_thrust_rel²``
    P_GAIN_LO/HI          1 + 1   ``gains.gain_bounds``
    P_PGAIN_MAX           1       ``gains.p_gain_max``
    P_N_WINDOW            1       window length N in samples, max(1, round(window / dt))
    P_N_DELTA2            1       N δ²
    P_LAM                 1       log-likelihood forgetting factor λ = e^{−dt/loglik_tau}
    P_DEV_CAP             1       cap of νᵀS⁻¹ν + ln|S| (the log-likelihood floor)
    P_G_ALL_HEALTHY       1       1 − (β_gain + h): above it nothing can change while healthy
    P_BETA_GAIN/FAIL      1 + 1   class thresholds
    P_HYST                1       hysteresis
    P_CONFIRM             1       ``confirm_time``
    P_P0_GAIN             1       ``p0_gain`` (re-basing)
    P_EV_CAP              1       event capacity (records)
    P_S_BUF               1       offset of the window buffer in S (after the events)
    P_S_LEN               1       len(S)
    P_P0                  7       diagonal of the initial covariance
    P_DECAY, P_MEANF      NU_MAX  motor-lag factors e^{−dt/τ} and (τ/dt)(1 − e^{−dt/τ})
    P_THRUST_MIN          NU_MAX  gate thresholds, N (``min_excitation`` × hover thrust)
    P_CBASE               6·NU_MAX  [dt J⁻¹B_τ; B_F / m] (6, nu)
    P_GSTACK              81      [dt G, ½ dt G, √S dt G]ᵀ (3, 27), G of :class:`RotorModel`
    P_A0, P_A0S           9 + 9   A0 = I − dt J⁻¹D_ω and √S A0 (3, 3)
    P_QMAT, P_RMAT        49 + 36 Q_x (7, 7), R (6, 6)
    ====================  ======  ============================================================

S (``int(P[P_S_LEN])`` floats)
    ====================  ======  ============================================================
    S_STARTED             1       the filters were initialised (``t_start`` reached)
    S_LAG_INIT            1       the motor-lag state was initialised (first command)
    S_N_STEPS             1       filter steps (for the every-8th-step guards)
    S_K                   1       samples written into the window
    S_WSUM                1       Σ λ^k (the forgotten count of log-likelihood terms)
    S_ISOLATED            1       ``Diagnosis.isolated``
    S_N_PENDING           1       rotors with a pending (unconfirmed) class
    S_N_FAULTY            1       rotors declared faulty
    S_EV_N                1       events stored
    S_EV_LOST             1       events not stored (buffer full)
    S_LAG_T               NU_MAX  lagged thrust, N
    S_X                   7·NU_MAX   filter states (nu, 7)
    S_COV                 49·NU_MAX  filter covariances (nu, 7, 7)
    S_NIS, S_NIS_LOGDET   NU_MAX  νᵀS⁻¹ν and νᵀS⁻¹ν + ln|S| of the last update
    S_EXCITED             NU_MAX  time each rotor became excited (±inf allowed)
    S_TRUSTED             NU_MAX  trusted estimates (last raw ĝ that passed the window test)
    S_CLASS               NU_MAX  classes (0 healthy, 1 gain fault, 2 failure)
    S_CONSISTENT          NU_MAX  window test passed (0/1)
    S_DEV                 NU_MAX  forgotten deviance D = Σ λ^k min(nis + ln|S|, cap)
    S_BASE                NU_MAX  the gain every *other* filter assumes for each rotor
    S_SUM                 NU_MAX  running sum of the window
    S_PENDING             NU_MAX  pending class
    S_SINCE               NU_MAX  time the pending class was first seen
    S_FAULTY              NU_MAX  declared faulty (0/1)
    S_LO, S_HI            NU_MAX  β band in which the current class persists (hysteresis)
    S_SCRATCH … S_SCRATCH_END     work arrays, overwritten by every step (not state)
    S_EV                  EV_REC·cap  event records [t, rotor, old, new, β̂]
    P[P_S_BUF]            nu·N    window buffer of νᵀS⁻¹ν (nu, N)
    ====================  ======  ============================================================

numba caching: ``cache=True`` does not notice edits to the functions of ``ekf_filter`` called
from here; after editing those, delete this package's ``__pycache__/*.nbi, *.nbc``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

import numpy as np
from numba import njit

from controllers.observers.ekf_filter import (
    drag_specific_force_into,
    filter_step_into,
    filter_work_size,
    motor_lag_into,
    observable_into,
    pairwise_sum_into,
)
from uav_mj.control import layout as lay
from uav_mj.control.layout import NU_MAX
from uav_mj.errors import ConfigError
from uav_mj.params import NominalParams
from uav_mj.types import CLASS_NAMES, Diagnosis, Measurement

# the filters read z = [gyro; accelerometer] as one slice of the measurement
assert lay.M_ACC == lay.M_OMEGA + 3, "ekf_bank reads z = meas[M_OMEGA:M_OMEGA + 6]"

#: The class whose law this module's :func:`step` is (its ``step`` calls it); the compiled path
#: refuses to fly the kernel for any other class (uav_mj.control.kernel.kernel_module).
MIRRORS = "controllers.observers.ekf_bank:EKFBank"

__all__ = [
    "EVENT_CAPACITY",
    "EKFBank",
    "EKFBankGains",
    "RotorModel",
    "diagnosis",
    "events_from_state",
    "pack",
    "reset_state",
    "step",
    "unpack",
]

_LOG_2PI = math.log(2.0 * math.pi)
HEALTHY, GAIN_FAULT, FAILURE = 0, 1, 2
#: _decision_accumulate's return codes (a value ≥ 0 is the new ``isolated`` rotor).
NO_CHANGE = -2
TRANSITIONS = -3

#: Measurement variances of a bank built without a sensor model (σ = 0.005 rad/s, 0.05 m/s²).
R_OMEGA_DEFAULT = (2.5e-5, 2.5e-5, 2.5e-5)
R_ACC_DEFAULT = (2.5e-3, 2.5e-3, 2.5e-3)
#: Smallest variances :meth:`EKFBankGains.with_sensor_noise` sets: the model mismatch that the
#: bank sees with noise-free sensors in MuJoCo (motor-lag discretisation, the accelerometer's
#: one-physics-step delay, Euler propagation), measured in docs/seed001.md.
R_OMEGA_FLOOR = 1.0e-6
R_ACC_FLOOR = 1.0e-4


def r_from_sensors(gains, gyro_std, acc_std, gyro_hold: float, acc_hold: float):
    """``gains`` with its unset measurement noise (``r_omega``, ``r_acc`` None) filled from the
    sensor model: σ² per axis × the sample-and-hold factor, at least the model-mismatch floors.
    Shared by every observer whose gains have those two fields (``with_sensor_noise``)."""
    kw = {}
    if gains.r_omega is None:
        kw["r_omega"] = tuple(max(float(s) ** 2 * max(gyro_hold, 1.0), R_OMEGA_FLOOR)
                              for s in gyro_std)
    if gains.r_acc is None:
        kw["r_acc"] = tuple(max(float(s) ** 2 * max(acc_hold, 1.0), R_ACC_FLOOR)
                            for s in acc_std)
    return replace(gains, **kw) if kw else gains


@dataclass(frozen=True)
class EKFBankGains:
    """Tuning of the observer bank. Seed 001 gives only S; the rest is ours (see README).

    Attributes
    ----------
    S : float
        Fading-memory factor of eq. 18 (per bank step). Seed 001 §4 compares 1.0, 1.04, 1.08 and
        chooses 1.04.
    q_omega : tuple of 3 floats
        Additive process noise of the body rates per step, (rad/s)².
    q_acc : tuple of 3 floats
        Process noise of the predicted specific force, (m/s²)² (unmodelled aerodynamics).
    q_gain : float
        Random-walk noise of g_i per step. 0: the paper's Γ̄ has a zero last row; S adapts.
    q_thrust_rel : float
        Relative 1-σ uncertainty of each other rotor's thrust, through Γ̄ (column i zeroed).
    r_omega, r_acc : tuple of 3 floats, or None
        Measurement noise variances of gyro (rad/s)² and accelerometer (m/s²)² per bank sample.
        None (the default): in a flight, the simulation derives them from the scenario's sensor
        model (:meth:`with_sensor_noise`: σ² per axis, times the sample-and-hold factor, floored
        by the model-mismatch levels ``R_OMEGA_FLOOR``/``R_ACC_FLOOR``); a bank built directly
        uses ``R_OMEGA_DEFAULT``/``R_ACC_DEFAULT`` (σ = 0.005 rad/s, 0.05 m/s²). The window test
        is absolute, so R must match the real noise or the bank is blind (README).
    p0_omega, p0_acc, p0_gain : float
        Initial variances at ``t_start``. p0_gain is small on purpose: the filter then converges at
        the rate S sets (seed 001 Fig. 5) instead of jumping in one step.
    g0 : float
        Initial gain estimate at ``t_start``.
    p_gain_max : float
        Cap on the gain variance (a switched-off rotor is unobservable and S inflates P).
    gain_bounds : (float, float)
        Clamp of the gain state (guards against divergence; the report is clipped to ≥ 0).
    t_start : float
        Time the estimation starts, s (seed 001 Fig. 6: 0.025 s). Before it the bank only tracks
        the motor lag and reports nominal gains.
    window : float
        Length of the residual window test, s.
    delta : float
        Threshold on the windowed RMS of the whitened innovation norm (healthy ≈ √6 = 2.45).
    beta_gain, beta_fail : float
        Class thresholds on β̂ = 1 − ĝ: healthy below 0.15 (seed 001 §2), failure from beta_fail.
    hysteresis : float
        Half-width of the band around each threshold.
    confirm_time : float
        A new class must persist this long before it is committed, s.
    loglik_tau : float
        Forgetting time constant of the accumulated log-likelihood, s.
    loglik_floor : float
        Per-step floor of the innovation log-likelihood (filterpy's lesson).
    prob_floor : float
        Floor of the hypothesis weights reported in telemetry.
    model_drag : bool
        Use ``params.drag_*`` and the measured velocity in the specific-force prediction.
    min_excitation : float
        Observability gate (ours): rotor i's estimate is trusted (and its class may change) only
        while its modelled thrust has stayed at least this fraction of its nominal hover thrust
        for a whole ``window``. At zero thrust g_i is unobservable: its variance grows by S per
        step and the filter can then explain any residual with it; without the gate the rotor
        opposite a failed one (commanded to zero once yaw is given up) is falsely declared
        faulty. 0 disables the gate.
    """

    S: float = 1.04
    q_omega: tuple[float, float, float] = (1e-7, 1e-7, 1e-7)
    q_acc: tuple[float, float, float] = (1e-3, 1e-3, 1e-3)
    q_gain: float = 0.0
    q_thrust_rel: float = 0.0
    r_omega: tuple[float, float, float] | None = None
    r_acc: tuple[float, float, float] | None = None
    p0_omega: float = 1e-4
    p0_acc: float = 1e-2
    p0_gain: float = 1e-5
    g0: float = 1.0
    p_gain_max: float = 0.25
    gain_bounds: tuple[float, float] = (-0.5, 2.0)
    t_start: float = 0.025
    window: float = 0.04
    delta: float = 3.2
    beta_gain: float = 0.15
    beta_fail: float = 0.9
    hysteresis: float = 0.03
    confirm_time: float = 0.01
    loglik_tau: float = 0.05
    loglik_floor: float = -200.0
    prob_floor: float = 1e-9
    model_drag: bool = True
    min_excitation: float = 0.2

    def __post_init__(self) -> None:
        def bad(key: str, why: str, value: object) -> ConfigError:
            return ConfigError(f"{why}, got {value!r}", key=f"observer.gains.{key}")

        if not 1.0 <= self.S <= 2.0:
            raise bad("S", "fading factor S must lie in [1, 2]", self.S)
        for key in ("q_omega", "q_acc", "r_omega", "r_acc"):
            v = getattr(self, key)
            if v is None and key in ("r_omega", "r_acc"):
                continue
            if len(v) != 3 or not all(x >= 0 for x in v):  # (NaN too)
                raise bad(key, "needs 3 non-negative variances", v)
        r_om, r_ac = self.measurement_variances()
        if not all(x > 0 for x in (*r_om, *r_ac)):
            raise bad("r_omega/r_acc", "measurement variances must be > 0", (r_om, r_ac))
        for key in ("q_gain", "q_thrust_rel", "p0_omega", "p0_acc", "p0_gain", "window",
                    "confirm_time", "loglik_tau", "t_start", "min_excitation"):
            if not getattr(self, key) >= 0:
                raise bad(key, "must be ≥ 0", getattr(self, key))
        if not 0 < self.beta_gain < self.beta_fail <= 1.0:
            raise bad("beta_gain/beta_fail", "need 0 < beta_gain < beta_fail ≤ 1",
                      (self.beta_gain, self.beta_fail))
        if not 0 <= self.hysteresis < min(self.beta_gain, self.beta_fail - self.beta_gain) / 2:
            raise bad("hysteresis", "must be ≥ 0 and below half the gap between thresholds",
                      self.hysteresis)
        if not (self.delta > 0 and self.p_gain_max > 0 and self.p0_gain > 0):
            raise bad("delta/p_gain_max/p0_gain", "must be > 0",
                      (self.delta, self.p_gain_max, self.p0_gain))
        lo, hi = self.gain_bounds
        if not lo < self.g0 < hi:
            raise bad("gain_bounds", "must bracket g0", (self.gain_bounds, self.g0))

    def measurement_variances(self) -> tuple[tuple[float, float, float],
                                             tuple[float, float, float]]:
        """``(r_omega, r_acc)`` actually used: the set values, else the stand-alone defaults."""
        r_om = self.r_omega if self.r_omega is not None else R_OMEGA_DEFAULT
        r_ac = self.r_acc if self.r_acc is not None else R_ACC_DEFAULT
        return tuple(r_om), tuple(r_ac)  # type: ignore[return-value]

    def with_sensor_noise(self, gyro_std, acc_std, gyro_hold: float = 1.0,
                          acc_hold: float = 1.0) -> EKFBankGains:
        """R from the sensor model, for whichever of ``r_omega``/``r_acc`` is unset (None).

        ``gyro_std``, ``acc_std``: per-axis white-noise σ (rad/s, m/s²) of the scenario's
        sensors. ``*_hold``: bank samples per sensor sample (a sensor slower than the bank
        repeats its sample, so its noise is no longer white at the bank rate; inflating R by
        the hold factor keeps the filter from over-trusting the repeats). Each variance is at
        least the model-mismatch floor (``R_OMEGA_FLOOR``, ``R_ACC_FLOOR``), so noise-free
        sensors still give a usable window test. Values already set are kept.
        """
        return r_from_sensors(self, gyro_std, acc_std, gyro_hold, acc_hold)

    @classmethod
    def from_dict(cls, d: dict) -> EKFBankGains:
        """Build from a scenario table, rejecting unknown keys."""
        names = {f.name for f in fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ConfigError(
                f"unknown key(s) {sorted(unknown)}; expected some of {sorted(names)}",
                key="observer.gains",
            )
        conv = {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}
        return cls(**conv)




class RotorModel:
    """Constant matrices of the process model, derived once from :class:`NominalParams`.

    ``G`` (9, 3) maps ω to vec(J⁻¹([Jω]× − [ω]×J)), which is linear in ω: the rate Jacobian is
    ``I + dt (G ω reshaped − J⁻¹ D_ω)``, and J⁻¹(ω × Jω) = −½ (G ω reshaped) ω (so one product
    with ``G`` gives both, see ``P_GSTACK``).
    """

    def __init__(self, params: NominalParams, dt: float):
        if dt <= 0:
            raise ConfigError(f"bank period dt must be > 0, got {dt!r}", key="observer.dt")
        B6 = np.asarray(params.B6, dtype=float)
        if B6.shape[0] != 6:
            raise ConfigError(f"params.B6 must have 6 rows, has shape {B6.shape}")
        self.nu = B6.shape[1]
        self.dt = float(dt)
        self.mass = float(params.mass)
        self.J = np.asarray(params.inertia, dtype=float)
        self.Jinv = np.linalg.inv(self.J)
        self.Bf = B6[:3].copy()
        self.Bt = B6[3:].copy()
        self.JinvBt = self.Jinv @ self.Bt
        self.Bf_m = self.Bf / self.mass
        self.drag_ang = np.asarray(params.drag_angular, dtype=float)
        self.drag_lin = np.asarray(params.drag_linear, dtype=float)
        self.drag_quad = np.asarray(params.drag_quadratic, dtype=float)
        self.JinvD = self.Jinv @ np.diag(self.drag_ang)
        self.G = np.stack([self.rate_matrix(e) for e in np.eye(3)], axis=-1).reshape(9, 3)
        self.A0 = np.eye(3) - dt * self.JinvD
        self.motor_tau = np.asarray(params.motor_tau, dtype=float)

    def rate_matrix(self, omega: np.ndarray) -> np.ndarray:
        """J⁻¹([Jω]× − [ω]× J), (3, 3): ∂(−J⁻¹ ω × Jω)/∂ω."""
        return self.Jinv @ (_skew(self.J @ omega) - _skew(omega) @ self.J)


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _lag_factors(motor_tau: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """``(decay, mean_factor)`` of the motor lag held over one period (module docstring):
    T⁺ = u + (T − u) decay, T̄ = u + (T − u) mean_factor; τ = 0 gives no lag (both 0)."""
    tau = np.asarray(motor_tau, dtype=float)
    pos = tau > 0
    safe = np.where(pos, tau, 1.0)
    decay = np.where(pos, np.exp(-dt / safe), 0.0)
    mean_factor = np.where(pos, safe / dt * (1.0 - decay), 0.0)
    return decay, mean_factor


# --- P: parameters ------------------------------------------------------------------------------
P_NU = 0
P_DT = 1
P_T_START = 2
P_USE_DRAG = 3
P_MASS = 4
P_DRAG_LIN = 5
P_DRAG_QUAD = P_DRAG_LIN + 3
P_USE_GATE = P_DRAG_QUAD + 3
P_WINDOW = P_USE_GATE + 1
P_G0 = P_WINDOW + 1
P_SQS = P_G0 + 1
P_Q2 = P_SQS + 1
P_GAIN_LO = P_Q2 + 1
P_GAIN_HI = P_GAIN_LO + 1
P_PGAIN_MAX = P_GAIN_HI + 1
P_N_WINDOW = P_PGAIN_MAX + 1
P_N_DELTA2 = P_N_WINDOW + 1
P_LAM = P_N_DELTA2 + 1
P_DEV_CAP = P_LAM + 1
P_G_ALL_HEALTHY = P_DEV_CAP + 1
P_BETA_GAIN = P_G_ALL_HEALTHY + 1
P_BETA_FAIL = P_BETA_GAIN + 1
P_HYST = P_BETA_FAIL + 1
P_CONFIRM = P_HYST + 1
P_P0_GAIN = P_CONFIRM + 1
P_EV_CAP = P_P0_GAIN + 1
P_S_BUF = P_EV_CAP + 1
P_S_LEN = P_S_BUF + 1
P_P0 = P_S_LEN + 1
P_DECAY = P_P0 + 7
P_MEANF = P_DECAY + NU_MAX
P_THRUST_MIN = P_MEANF + NU_MAX
P_CBASE = P_THRUST_MIN + NU_MAX
P_GSTACK = P_CBASE + 6 * NU_MAX
P_A0 = P_GSTACK + 81
P_A0S = P_A0 + 9
P_QMAT = P_A0S + 9
P_RMAT = P_QMAT + 49
P_N = P_RMAT + 36

# --- S: state -----------------------------------------------------------------------------------
S_STARTED = 0
S_LAG_INIT = 1
S_N_STEPS = 2
S_K = 3
S_WSUM = 4
S_ISOLATED = 5
S_N_PENDING = 6
S_N_FAULTY = 7
S_EV_N = 8
S_EV_LOST = 9
S_LAG_T = 10
S_X = S_LAG_T + NU_MAX
S_COV = S_X + 7 * NU_MAX
S_NIS = S_COV + 49 * NU_MAX
S_NIS_LOGDET = S_NIS + NU_MAX
S_EXCITED = S_NIS_LOGDET + NU_MAX
S_TRUSTED = S_EXCITED + NU_MAX
S_CLASS = S_TRUSTED + NU_MAX
S_CONSISTENT = S_CLASS + NU_MAX
S_DEV = S_CONSISTENT + NU_MAX
S_BASE = S_DEV + NU_MAX
S_SUM = S_BASE + NU_MAX
S_PENDING = S_SUM + NU_MAX
S_SINCE = S_PENDING + NU_MAX
S_FAULTY = S_SINCE + NU_MAX
S_LO = S_FAULTY + NU_MAX
S_HI = S_LO + NU_MAX
S_SCRATCH = S_HI + NU_MAX
# scratch (W_*): the work arrays of one step
W_TM = S_SCRATCH  # period-mean lagged thrust (nu)
W_TN = W_TM + NU_MAX  # lagged thrust at the sample (nu)
W_OBS = W_TN + NU_MAX  # observable flags (nu)
W_ADRAG = W_OBS + NU_MAX  # drag specific force (3)
#: the filter step's work space (ekf_filter.filter_step_into): 12·NU_MAX + 400 floats
W_FILTER = W_ADRAG + 3
W_BETA = W_FILTER + 12 * NU_MAX + 400  # β̂ = 1 − trusted (nu)
W_TGT = W_BETA + NU_MAX  # target classes (nu)
W_CHG = W_TGT + NU_MAX  # class changes of one step, (rotor, old, new) × nu
#: entries of each of the four stacks of the exact window re-sum: numpy's pairwise recursion
#: needs 1 + 2·depth ≤ 93 for any window below 2⁵³ samples
PW_CAP = 128
W_PW = W_CHG + 3 * NU_MAX  # (4, PW_CAP): lo, n, combine flag, partial sums
S_SCRATCH_END = W_PW + 4 * PW_CAP
S_EV = S_SCRATCH_END
#: floats per event record: t, rotor index, old class, new class, β̂ as reported
EV_REC = 5
#: default event capacity (records); class changes are rare (confirm time, hysteresis)
EVENT_CAPACITY = 256

#: IEEE semantics (no fastmath), numpy's error model (x/0 → inf), no GIL; cached machine code
_jit = njit(cache=True, error_model="numpy", nogil=True)

# ------------------------------------------------------------------------------------------------
# Python side: the arrays of a bank, events
# ------------------------------------------------------------------------------------------------


def pack(bank: EKFBank, event_capacity: int = EVENT_CAPACITY) -> tuple[np.ndarray, np.ndarray]:
    """``(P, S0)`` for an :class:`EKFBank`: its constants, and its state right after ``reset()``
    (whatever state ``bank`` is in now; its current state is ``bank.kernel_S``)."""
    nu = int(bank.nu)
    if not 1 <= nu <= NU_MAX:
        raise ValueError(f"compiled bank supports 1..{NU_MAX} rotors, got {nu}")
    if event_capacity < 0:
        raise ValueError(f"event_capacity must be ≥ 0, got {event_capacity}")
    g = bank.gains
    m = bank.model
    dt = bank.dt
    n_window = max(1, round(g.window / dt))
    sqS = math.sqrt(g.S)
    Gd = dt * m.G  # (9, 3)
    decay, mean_factor = _lag_factors(m.motor_tau, dt)
    P = np.zeros(P_N)
    P[P_NU] = nu
    P[P_DT] = dt
    P[P_T_START] = g.t_start
    use_drag = g.model_drag and bool(np.any(m.drag_lin) or np.any(m.drag_quad))
    P[P_USE_DRAG] = 1.0 if use_drag else 0.0
    P[P_MASS] = m.mass
    P[P_DRAG_LIN:P_DRAG_LIN + 3] = m.drag_lin
    P[P_DRAG_QUAD:P_DRAG_QUAD + 3] = m.drag_quad
    P[P_USE_GATE] = 1.0 if g.min_excitation > 0 else 0.0
    P[P_WINDOW] = g.window
    P[P_G0] = g.g0
    P[P_SQS] = sqS
    P[P_Q2] = float(g.q_thrust_rel) ** 2
    P[P_GAIN_LO], P[P_GAIN_HI] = (float(b) for b in g.gain_bounds)
    P[P_PGAIN_MAX] = g.p_gain_max
    P[P_N_WINDOW] = n_window
    # mean over the window of νᵀS⁻¹ν below δ²  ⇔  windowed RMS norm below δ
    P[P_N_DELTA2] = n_window * g.delta**2
    P[P_LAM] = math.exp(-dt / g.loglik_tau) if g.loglik_tau > 0 else 0.0
    # floor on −½(nis + ln|S|) − 3 ln 2π  ⇔  cap on nis + ln|S|
    P[P_DEV_CAP] = -2.0 * (g.loglik_floor + 3.0 * _LOG_2PI)
    P[P_G_ALL_HEALTHY] = 1.0 - (g.beta_gain + g.hysteresis)
    P[P_BETA_GAIN] = g.beta_gain
    P[P_BETA_FAIL] = g.beta_fail
    P[P_HYST] = g.hysteresis
    P[P_CONFIRM] = g.confirm_time
    P[P_P0_GAIN] = g.p0_gain
    P[P_EV_CAP] = event_capacity
    P[P_S_BUF] = S_EV + EV_REC * event_capacity
    P[P_S_LEN] = P[P_S_BUF] + nu * n_window
    P[P_P0:P_P0 + 7] = [g.p0_omega] * 3 + [g.p0_acc] * 3 + [g.p0_gain]
    P[P_DECAY:P_DECAY + nu] = decay
    P[P_MEANF:P_MEANF + nu] = mean_factor
    if g.min_excitation > 0:
        P[P_THRUST_MIN:P_THRUST_MIN + nu] = (g.min_excitation
                                             * np.asarray(bank.params.hover_ctrl, dtype=float))
    P[P_CBASE:P_CBASE + 6 * nu] = np.vstack([dt * m.JinvBt, m.Bf_m]).ravel()
    P[P_GSTACK:P_GSTACK + 81] = np.hstack([Gd.T, 0.5 * Gd.T, sqS * Gd.T]).ravel()
    P[P_A0:P_A0 + 9] = m.A0.ravel()
    P[P_A0S:P_A0S + 9] = (sqS * m.A0).ravel()
    P[P_QMAT:P_QMAT + 49] = np.diag(np.concatenate([g.q_omega, g.q_acc, [g.q_gain]])).ravel()
    P[P_RMAT:P_RMAT + 36] = np.diag(np.concatenate(g.measurement_variances())).ravel()
    return P, reset_state(P)


def reset_state(P: np.ndarray) -> np.ndarray:
    """The state ``S`` of a freshly reset bank."""
    nu = int(P[P_NU])
    S = np.zeros(int(P[P_S_LEN]))
    g0 = float(P[P_G0])
    S[S_ISOLATED] = -1.0
    S[S_X:S_X + 7 * nu].reshape(nu, 7)[:, 6] = g0
    S[S_COV:S_COV + 49 * nu].reshape(nu, 7, 7)[:] = np.diag(P[P_P0:P_P0 + 7])
    # −inf: the lag state starts at the first command, in steady state: excited from the start
    S[S_EXCITED:S_EXCITED + nu] = -np.inf
    # trusted before any window test: the initial estimate (the nominal 1 when it starts at 0)
    S[S_TRUSTED:S_TRUSTED + nu] = g0 if g0 > 0 else 1.0
    S[S_BASE:S_BASE + nu] = 1.0
    S[S_LO:S_LO + nu] = -np.inf  # healthy: β band (−inf, β_gain + h)
    S[S_HI:S_HI + nu] = P[P_BETA_GAIN] + P[P_HYST]
    return S


def unpack(bank: EKFBank, P: np.ndarray, S: np.ndarray) -> None:
    """Write the kernel state ``S`` (of a compiled flight) into ``bank``.

    ``P`` must be ``pack(bank)``'s. Afterwards ``bank`` reads as if its own :meth:`EKFBank.step`
    had made the kernel's steps (filters, decision, events, diagnosis, telemetry), and continues
    exactly as the kernel would. ``bank.events`` is updated in place (a reader holding the list
    sees the events); records lost to a full buffer are reported with a warning.
    """
    nu = int(P[P_NU])
    if int(bank.nu) != nu:
        raise ValueError(f"P is for {nu} rotors, the bank has {bank.nu}")
    if int(bank.kernel_P[P_N_WINDOW]) != int(P[P_N_WINDOW]):
        raise ValueError(f"P has a {int(P[P_N_WINDOW])}-sample window, the bank "
                         f"{int(bank.kernel_P[P_N_WINDOW])}: not this bank's pack()")
    if len(S) != int(P[P_S_LEN]) or len(S) != len(bank.kernel_S):
        raise ValueError(f"S has {len(S)} entries, P's layout {int(P[P_S_LEN])}")
    if not np.array_equal(P, bank.kernel_P):
        raise ValueError("P is not this bank's pack() (another configuration)")
    # the events first: events_from_state may warn or raise, and the bank is then untouched
    events = events_from_state(P, S, bank)
    bank.kernel_S[:] = S
    # the records are now in bank.events (a Python step drains them the same way)
    bank.kernel_S[S_EV_N] = 0.0
    bank.kernel_S[S_EV_LOST] = 0.0
    bank.events[:] = events
    _outputs(bank.kernel_P, bank.kernel_S, nu, bank._diag, bank._tel)


def _event(S: np.ndarray, n: int) -> tuple[float, str]:
    o = S_EV + EV_REC * n
    t, i, new, beta = float(S[o]), int(S[o + 1]), int(S[o + 3]), float(S[o + 4])
    return t, f"rotor{i + 1}: {CLASS_NAMES[new]}, β̂={beta:.2f}"


def events_from_state(P: np.ndarray, S: np.ndarray,
                      bank_or_params: object | None = None) -> list[tuple[float, str]]:
    """The ``(t, text)`` events recorded in ``S``, e.g. ``(0.17, "rotor3: gain fault, β̂=0.26")``.

    ``bank_or_params``, when given (an ``EKFBank`` or anything with ``nu``), is only checked
    against ``P``'s rotor count. Lost records (full buffer) are reported with a warning.
    """
    import warnings

    nu = int(P[P_NU])
    other = getattr(bank_or_params, "nu", None)
    if other is not None and int(other) != nu:
        raise ValueError(f"P is for {nu} rotors, the bank has {other}")
    out = [_event(S, n) for n in range(int(S[S_EV_N]))]
    lost = int(S[S_EV_LOST])
    if lost:
        warnings.warn(f"compiled bank: {lost} class change(s) after the first "
                      f"{int(P[P_EV_CAP])} were not recorded (event buffer full)", stacklevel=2)
    return out


def diagnosis(P: np.ndarray, diag_out: np.ndarray) -> Diagnosis:
    """``diag_out`` of :func:`step` as a :class:`~uav_mj.types.Diagnosis`."""
    nu = int(P[P_NU])
    return Diagnosis(est_gain=diag_out[:nu].copy(),
                     fault_class=diag_out[nu:2 * nu].astype(int),
                     isolated=int(diag_out[2 * nu]))


@_jit
def step(P, S, t, meas, u, diag_out, tel_out):
    """One bank step at time ``t``, in place on ``S``: the law (module docstring, "One step").

    ``meas`` float64[19] (uav_mj/control/layout.py M_*), ``u`` float64[≥ nu] the commands
    applied since the last call (the simulator applied them, zero-order hold, over the period
    that ends now); writes ``diag_out[:2 nu + 1]`` [est_gain (nu), fault_class (nu), isolated
    (−1: none)] and ``tel_out[:3 nu]`` (``EKFBank.telemetry_names`` order). Longer buffers
    (NU_MAX-sized) are fine: only the first entries are used. No allocation.
    """
    nu = int(P[P_NU])
    # --- motor lag, held command (module docstring): T̄ over the period, T⁺ at the sample -------
    T = S[S_LAG_T:S_LAG_T + nu]
    Tm = S[W_TM:W_TM + nu]
    Tn = S[W_TN:W_TN + nu]
    motor_lag_into(T, Tm, Tn, u[:nu], P[P_MEANF:P_MEANF + nu], P[P_DECAY:P_DECAY + nu],
                   S[S_LAG_INIT:S_LAG_INIT + 1])
    if t < P[P_T_START] - 1e-9:  # before t_start the bank only tracks the lag (seed 001 Fig. 6)
        _outputs(P, S, nu, diag_out, tel_out)
        return
    if S[S_STARTED] == 0.0:
        _start(P, S, nu, meas)
        _outputs(P, S, nu, diag_out, tel_out)
        return
    use_drag = P[P_USE_DRAG] != 0.0
    a_drag = S[W_ADRAG:W_ADRAG + 3]
    if use_drag:
        drag_specific_force_into(a_drag, P[P_DRAG_LIN:P_DRAG_LIN + 3],
                                 P[P_DRAG_QUAD:P_DRAG_QUAD + 3], P[P_MASS],
                                 meas[lay.M_VEL:lay.M_VEL + 3], meas[lay.M_QUAT:lay.M_QUAT + 4])
    # the measurement layout puts the gyro and the accelerometer side by side: z = [ω; a]
    _filter(P, S, nu, meas[lay.M_OMEGA:lay.M_OMEGA + 6], use_drag)
    use_gate = P[P_USE_GATE] != 0.0
    if use_gate:
        observable_into(t, Tn, P[P_THRUST_MIN:P_THRUST_MIN + nu], S[S_EXCITED:S_EXCITED + nu],
                        P[P_WINDOW], S[W_OBS:W_OBS + nu])
    _decide(P, S, nu, t, use_gate)
    _outputs(P, S, nu, diag_out, tel_out)


@_jit
def _start(P, S, nu, meas):
    """Initialise every filter from the measurement (ω, a) with g = g0 and the initial
    covariance diag(p0_omega ×3, p0_acc ×3, p0_gain) (at ``t_start``)."""
    x = S[S_X:S_X + 7 * nu].reshape((nu, 7))
    cov = S[S_COV:S_COV + 49 * nu].reshape((nu, 7, 7))
    g0 = P[P_G0]
    for f in range(nu):
        for r in range(6):
            x[f, r] = meas[lay.M_OMEGA + r]
        x[f, 6] = g0
        for r in range(7):
            for c in range(7):
                cov[f, r, c] = P[P_P0 + r] if r == c else 0.0
    S[S_STARTED] = 1.0


@_jit
def _outputs(P, S, nu, diag_out, tel_out):
    """The diagnosis (ĝ = trusted clipped at 0, classes, isolated) and the telemetry (per
    rotor: raw ĝ; window mean of νᵀS⁻¹ν; −½ × the forgotten deviance, i.e. the accumulated
    log-likelihood less its constant 3 ln 2π Σλ^k, the same for every filter, so differences
    between filters are log-likelihood ratios)."""
    for i in range(nu):
        tr = S[S_TRUSTED + i]
        # ĝ clipped at 0 (a NaN stays NaN)
        diag_out[i] = 0.0 if tr < 0.0 else tr
        diag_out[nu + i] = S[S_CLASS + i]
    diag_out[2 * nu] = S[S_ISOLATED]
    started = S[S_STARTED] != 0.0
    N = int(P[P_N_WINDOW])
    k = int(S[S_K])
    n = min(max(k, 1), N)
    inv = 1.0 / n
    for i in range(nu):
        tel_out[i] = S[S_X + 7 * i + 6]
        if started:
            tel_out[nu + i] = S[S_SUM + i] * inv
            tel_out[2 * nu + i] = -0.5 * S[S_DEV + i]
        else:
            tel_out[nu + i] = 0.0
            tel_out[2 * nu + i] = 0.0


@_jit
def _filter(P, S, nu, z, use_drag):
    """The filters' predict/update (``ekf_filter.filter_step_into``) on the ``S`` layout, with
    the lagged thrusts in ``W_TM``/``W_TN``, the drag in ``W_ADRAG`` and ``base``; its work
    arrays in ``S``'s scratch. The divergence guards run every 8th filter step."""
    n_steps = S[S_N_STEPS] + 1.0
    S[S_N_STEPS] = n_steps
    x = S[S_X:S_X + 7 * nu].reshape((nu, 7))
    filter_step_into(
        x, S[S_COV:S_COV + 49 * nu].reshape((nu, 7, 7)), S[S_NIS:S_NIS + nu],
        S[S_NIS_LOGDET:S_NIS_LOGDET + nu], S[W_TM:W_TM + nu], S[W_TN:W_TN + nu],
        S[S_BASE:S_BASE + nu], z, S[W_ADRAG:W_ADRAG + 3], use_drag, (int(n_steps) & 7) == 0,
        P[P_CBASE:P_CBASE + 6 * nu].reshape((6, nu)), P[P_GSTACK:P_GSTACK + 81].reshape((3, 27)),
        P[P_A0:P_A0 + 9].reshape((3, 3)), P[P_A0S:P_A0S + 9].reshape((3, 3)), P[P_SQS],
        P[P_QMAT:P_QMAT + 49].reshape((7, 7)), P[P_RMAT:P_RMAT + 36].reshape((6, 6)), P[P_Q2],
        P[P_GAIN_LO], P[P_GAIN_HI], P[P_PGAIN_MAX], S[W_FILTER:W_FILTER + filter_work_size(nu)],
    )


@_jit
def _decide(P, S, nu, t, use_gate):
    """The decision of one step (module docstring, "Decision"): the every-step part, then the
    transitions and class changes when something may change."""
    code = _decision_accumulate(P, S, nu, use_gate)
    S[S_K] += 1.0
    S[S_WSUM] = S[S_WSUM] * P[P_LAM] + 1.0
    if code == TRANSITIONS:
        n_changes = _transitions(P, S, nu, t)
        if n_changes > 0:
            _apply_changes(P, S, nu, t, n_changes)
    elif code >= 0:
        S[S_ISOLATED] = code


@_jit
def _decision_accumulate(P, S, nu, use_observable):
    """The every-step part of the decision, in place; returns what is left to do.

    Window test: the running window sum of νᵀS⁻¹ν below N δ² (the windowed RMS of the whitened
    innovation norm below δ, the paper's ‖δX_i‖₂ < δ) makes filter i *consistent*, and only a
    consistent filter updates its trusted estimate. With the observability gate an unexcited
    rotor is never consistent. Returns ``NO_CHANGE``, ``TRANSITIONS`` (call
    :func:`_transitions`) or, when several rotors are faulty and all stay in their classes, the
    new ``isolated`` (≥ 0).
    """
    N = int(P[P_N_WINDOW])
    ob = int(P[P_S_BUF])
    buf = S[ob:ob + nu * N]
    k = int(S[S_K])
    j = k % N
    win_sum = S[S_SUM:S_SUM + nu]
    nis = S[S_NIS:S_NIS + nu]
    nis_logdet = S[S_NIS_LOGDET:S_NIS_LOGDET + nu]
    trusted = S[S_TRUSTED:S_TRUSTED + nu]
    for i in range(nu):
        s = win_sum[i] + nis[i]
        s -= buf[i * N + j]
        win_sum[i] = s
        buf[i * N + j] = nis[i]
    if k + 1 >= N:
        # refresh the running sum exactly once per window (no drift), in numpy's pairwise order
        if j == N - 1:
            st = S[W_PW:W_PW + 4 * PW_CAP]
            for i in range(nu):
                win_sum[i] = pairwise_sum_into(buf, i * N, N, st)
        n_delta2 = P[P_N_DELTA2]
        for i in range(nu):
            c = win_sum[i] < n_delta2
            if use_observable:
                # an unexcited rotor's gain is unobservable: its filter can explain anything
                # with it (variance inflated by S), so it is neither trusted nor a candidate
                c = c and S[W_OBS + i] != 0.0
            S[S_CONSISTENT + i] = 1.0 if c else 0.0
            if c:
                trusted[i] = S[S_X + 7 * i + 6]
    # log-space accumulation with a per-step floor: bounded by |floor| / (1 − λ), never
    # underflows, and a filter that was wrong for a while can win again. Kept as the
    # "deviance" D = Σ λ^k min(nis + ln|S|, cap), so that loglik = −½ D − 3 ln 2π Σ λ^k
    # (cap ⇔ floor on the per-step log-likelihood)
    lam = P[P_LAM]
    dev_cap = P[P_DEV_CAP]
    for i in range(nu):
        m = nis_logdet[i]
        if m > dev_cap:  # a NaN stays NaN
            m = dev_cap
        S[S_DEV + i] = S[S_DEV + i] * lam + m

    n_faulty = S[S_N_FAULTY]
    n_pending = S[S_N_PENDING]
    if n_faulty == 0.0 and n_pending == 0.0:
        # common case, all healthy: nothing can change while every β̂ is below the band
        g_all_healthy = P[P_G_ALL_HEALTHY]
        for i in range(nu):
            if not trusted[i] > g_all_healthy:  # a NaN estimate goes to the transitions
                return TRANSITIONS
        return NO_CHANGE
    if n_faulty != 0.0:  # the others assume a faulty rotor at its (moving) trusted estimate
        for i in range(nu):
            if S[S_FAULTY + i] != 0.0:
                S[S_BASE + i] = trusted[i]
    for i in range(nu):  # every β̂ inside its class's hysteresis band: no class can change
        beta = 1.0 - trusted[i]
        if not (beta >= S[S_LO + i] and beta < S[S_HI + i]):
            return TRANSITIONS
    if n_pending != 0.0:
        return TRANSITIONS
    if n_faulty > 1.0:  # isolated: the faulty rotor with the largest β̂ (first; NaN wins)
        best = 0
        bmax = -np.inf
        for i in range(nu):
            b = 1.0 - trusted[i] if S[S_FAULTY + i] != 0.0 else -np.inf
            if b != b:
                return i
            if b > bmax or i == 0:
                bmax = b
                best = i
        return best
    return NO_CHANGE


@_jit
def _transitions(P, S, nu, t):
    """Class transitions; the committed changes (rotor, old, new) into ``W_CHG``, returns
    their count.

    Target class of each rotor from β̂ with a hysteresis band (seed 001 §2 classes): going up a
    class needs β̂ ≥ threshold + h, going down needs β̂ < threshold − h; inside the band the
    current class is kept. Isolation gate: only the healthy rotor whose filter explains the data
    best (largest accumulated log-likelihood, i.e. smallest deviance) may go up, and only while
    its filter passes the window test. A target must persist ``confirm_time`` before it is
    committed, and at most one healthy rotor is accepted as faulty per step (sequential
    acceptance). Then the bands, ``base`` (what every other filter assumes for rotor k: its
    trusted estimate once k is declared faulty, the nominal 1 while it is healthy) and
    ``isolated``.
    """
    beta_gain = P[P_BETA_GAIN]
    beta_fail = P[P_BETA_FAIL]
    h = P[P_HYST]
    up_g = beta_gain + h
    dn_g = beta_gain - h
    up_f = beta_fail + h
    dn_f = beta_fail - h
    beta = S[W_BETA:W_BETA + nu]
    tgt = S[W_TGT:W_TGT + nu]
    cls = S[S_CLASS:S_CLASS + nu]
    pending = S[S_PENDING:S_PENDING + nu]
    since = S[S_SINCE:S_SINCE + nu]
    any_up = False
    for i in range(nu):
        b = 1.0 - S[S_TRUSTED + i]
        beta[i] = b
        cur = cls[i]
        if b >= up_f:
            tg = FAILURE
        elif b >= up_g:
            tg = GAIN_FAULT
        else:
            tg = HEALTHY
        if b >= dn_g and b < up_g and cur >= GAIN_FAULT:
            tg = max(tg, GAIN_FAULT)
        if b >= dn_f and b < up_f and cur == FAILURE:
            tg = FAILURE
        tgt[i] = tg
        if cur == HEALTHY and tg > HEALTHY:
            any_up = True
    if any_up:
        # isolation gate: the healthy rotor of smallest deviance (first minimum; NaN wins)
        best = -1
        dmin = np.inf
        for i in range(nu):
            dv = S[S_DEV + i] if cls[i] == HEALTHY else np.inf
            if dv != dv:
                best = i
                break
            if best < 0 or dv < dmin:
                dmin = dv
                best = i
        gate_ok = S[S_CONSISTENT + best] != 0.0
        for i in range(nu):
            if cls[i] == HEALTHY and tgt[i] > HEALTHY and not (i == best and gate_ok):
                tgt[i] = HEALTHY

    confirm = P[P_CONFIRM] - 1e-9
    for i in range(nu):
        if tgt[i] != cls[i]:
            if tgt[i] != pending[i]:
                since[i] = t
            pending[i] = tgt[i]
        else:
            pending[i] = cls[i]
    n_changes = 0
    accepted_one = False
    for i in range(nu):
        if not (tgt[i] != cls[i] and t - since[i] >= confirm):
            continue
        new = tgt[i]
        if cls[i] == HEALTHY:  # one new faulty rotor per step (sequential acceptance)
            if accepted_one:
                continue
            accepted_one = True
        o = W_CHG + 3 * n_changes
        S[o] = i
        S[o + 1] = cls[i]
        S[o + 2] = new
        n_changes += 1
        cls[i] = new
        pending[i] = new
    n_pending = 0
    n_faulty = 0
    for i in range(nu):
        if pending[i] != cls[i]:
            n_pending += 1
        if n_changes > 0:  # the β band in which each rotor's (new) class persists
            c = cls[i]
            if c == HEALTHY:
                S[S_LO + i] = -np.inf
                S[S_HI + i] = beta_gain + h
            elif c == GAIN_FAULT:
                S[S_LO + i] = beta_gain - h
                S[S_HI + i] = beta_fail + h
            else:
                S[S_LO + i] = beta_fail - h
                S[S_HI + i] = np.inf
        faulty = cls[i] > HEALTHY
        S[S_FAULTY + i] = 1.0 if faulty else 0.0
        if faulty:
            n_faulty += 1
            S[S_BASE + i] = S[S_TRUSTED + i]
        else:
            S[S_BASE + i] = 1.0
    S[S_N_PENDING] = n_pending
    S[S_N_FAULTY] = n_faulty
    if n_faulty:
        best = 0
        bmax = -np.inf
        for i in range(nu):
            b = beta[i] if S[S_FAULTY + i] != 0.0 else -np.inf
            if b != b:
                best = i
                break
            if b > bmax or i == 0:
                bmax = b
                best = i
        S[S_ISOLATED] = best
    else:
        S[S_ISOLATED] = -1.0
    return n_changes


@_jit
def _apply_changes(P, S, nu, t, n_changes):
    """Record each class change as an event and, for a rotor newly declared faulty, re-base:
    every other filter now assumes rotor i at its estimate (``base``, set by the transitions)
    and restarts its own gain from its trusted value with the initial variance p0_gain."""
    cap = int(P[P_EV_CAP])
    p0_gain = P[P_P0_GAIN]
    for c in range(n_changes):
        o = W_CHG + 3 * c
        i = int(S[o])
        old = S[o + 1]
        new = S[o + 2]
        tr = S[S_TRUSTED + i]
        # β̂ as reported: ĝ clipped at 0 (a NaN stays NaN)
        beta = 1.0 - (0.0 if tr < 0.0 else tr)
        n_ev = int(S[S_EV_N])
        if n_ev < cap:
            e = S_EV + EV_REC * n_ev
            S[e] = t
            S[e + 1] = i
            S[e + 2] = old
            S[e + 3] = new
            S[e + 4] = beta
            S[S_EV_N] = n_ev + 1
        else:
            S[S_EV_LOST] += 1.0
        if old == HEALTHY and new != HEALTHY:
            for f in range(nu):
                if f == i:
                    continue
                S[S_X + 7 * f + 6] = S[S_TRUSTED + f]
                cov = S_COV + 49 * f
                for r in range(7):
                    S[cov + 7 * 6 + r] = 0.0
                    S[cov + 7 * r + 6] = 0.0
                S[cov + 48] = p0_gain


# ------------------------------------------------------------------------------------------------
# The class: the law's state kept in the object
# ------------------------------------------------------------------------------------------------


class EKFBank:
    """Bank of ``nu`` augmented EKFs (one per rotor) plus the fault decision (seed 001 §3.1).

    :meth:`step` is this module's compiled :func:`step` on the bank's own arrays ``kernel_P``,
    ``kernel_S`` (:func:`pack`); the attributes below are views into ``kernel_S`` (always
    current, also after :func:`unpack`).

    Parameters
    ----------
    params : NominalParams
        Frozen nominal parameters (mass, inertia, B6, motor lag, drag).
    gains : EKFBankGains
        Tuning; ``EKFBank.Gains`` is the class.
    dt : float
        Bank period, s (the interval between :meth:`step` calls).

    Attributes
    ----------
    est_gain : ndarray (nu,)
        Trusted gain estimates ĝ (1 healthy, 0 failed), as reported in the Diagnosis.
    fault_class : ndarray (nu,) of int
        0 healthy, 1 gain fault, 2 failure.
    x : ndarray (nu, 7)
        Filter states [p, q, r, a_x, a_y, a_z, g_i].
    P : ndarray (nu, 7, 7)
        Filter covariances.
    events : list of (t, str)
        Class changes, e.g. ``(0.17, "rotor3: gain fault, β̂=0.26")``.
    telemetry_names, telemetry
        Per rotor: raw ĝ (filter state); window mean of νᵀS⁻¹ν (≈ 6 healthy, the window test
        is ``< δ²``); accumulated log-likelihood without its constant 3 ln 2π Σλ^k (the same
        for every filter, so differences between filters are the log-likelihood ratios).
    """

    name = "ekf_bank"
    Gains = EKFBankGains
    #: the module whose compiled ``step`` is this class's law (uav_mj/fastpath/ flies it)
    kernel = __name__

    def __init__(self, params: NominalParams, gains: EKFBankGains | None = None,
                 dt: float = 0.002):
        self.params = params
        self.gains = gains if gains is not None else EKFBankGains()
        self.dt = float(dt)
        self.model = RotorModel(params, dt)
        nu = self.nu = self.model.nu
        self.kernel_P, self._S0 = pack(self)
        self.kernel_S = self._S0.copy()
        S = self.kernel_S
        # views into the state (module docstring, layout S)
        self.x = S[S_X:S_X + 7 * nu].reshape(nu, 7)
        self.P = S[S_COV:S_COV + 49 * nu].reshape(nu, 7, 7)
        self.nis = S[S_NIS:S_NIS + nu]
        self._nis_logdet = S[S_NIS_LOGDET:S_NIS_LOGDET + nu]
        self._excited_since = S[S_EXCITED:S_EXCITED + nu]
        self.trusted = S[S_TRUSTED:S_TRUSTED + nu]
        self.base = S[S_BASE:S_BASE + nu]
        self._dev = S[S_DEV:S_DEV + nu]
        # the step's inputs and outputs in the layout of uav_mj/control/layout.py
        self._meas = np.zeros(lay.MEAS_N)
        self._u = np.zeros(nu)
        self._diag = np.zeros(2 * nu + 1)
        self._tel = np.zeros(3 * nu)
        self.telemetry_names = tuple(
            f"{what}_{k + 1}"
            for what in ("ghat", "nis_mean", "loglik_rel")
            for k in range(nu)
        )
        self.reset()

    # -- lifecycle --------------------------------------------------------------------------

    def reset(self) -> None:
        self.kernel_S[:] = self._S0
        self.events: list[tuple[float, str]] = []
        _outputs(self.kernel_P, self.kernel_S, self.nu, self._diag, self._tel)

    def start(self, omega_b: np.ndarray, acc_b: np.ndarray) -> None:
        """Initialise every filter from the measurement (what the step does at ``t_start``)."""
        m = self._meas
        m[lay.M_OMEGA:lay.M_OMEGA + 3] = omega_b
        m[lay.M_ACC:lay.M_ACC + 3] = acc_b
        _start(self.kernel_P, self.kernel_S, self.nu, m)

    # -- one bank step ----------------------------------------------------------------------

    def step(self, t: float, meas: Measurement, thrust_cmd: np.ndarray) -> Diagnosis:
        """Propagate with the commands of the previous control step, update with the sensors.

        ``thrust_cmd`` (nu,) N: the commands the simulator applied since the last call.
        """
        m = self._meas
        for name, sl in lay.MEAS_SLICES.items():
            m[sl] = getattr(meas, name)
        self._u[:] = thrust_cmd
        S = self.kernel_S
        step(self.kernel_P, S, float(t), m, self._u, self._diag, self._tel)  # the module's law
        if S[S_EV_N] != 0.0:
            self._drain_events()
        return diagnosis(self.kernel_P, self._diag)

    def _drain_events(self) -> None:
        """Move the step's event records into ``events`` (a Python flight keeps them all)."""
        S = self.kernel_S
        self.events.extend(_event(S, n) for n in range(int(S[S_EV_N])))
        S[S_EV_N] = 0.0

    def filter_step(self, T_mean: np.ndarray, T_next: np.ndarray, base: np.ndarray,
                    z: np.ndarray, a_drag: np.ndarray | None = None) -> None:
        """The step's predict/update of every filter alone (no lag, no decision), with given
        lagged thrusts, assumed gains ``base`` (written into the bank's ``base``), measurement
        ``z`` = [gyro; accelerometer] and drag specific force: for tests and analysis."""
        S, nu = self.kernel_S, self.nu
        S[W_TM:W_TM + nu] = T_mean
        S[W_TN:W_TN + nu] = T_next
        S[S_BASE:S_BASE + nu] = base
        S[W_ADRAG:W_ADRAG + 3] = 0.0 if a_drag is None else a_drag
        _filter(self.kernel_P, S, nu, np.array(z, dtype=float), a_drag is not None)

    # -- what the state says ----------------------------------------------------------------

    def _diagnosis(self) -> Diagnosis:
        return diagnosis(self.kernel_P, self._diag)

    @property
    def est_gain(self) -> np.ndarray:
        return self._diag[:self.nu].copy()

    @property
    def fault_class(self) -> np.ndarray:
        return self._diag[self.nu:2 * self.nu].astype(int)

    @property
    def isolated(self) -> int:
        return int(self.kernel_S[S_ISOLATED])

    @property
    def started(self) -> bool:
        """The filters were initialised (``t_start`` reached)."""
        return bool(self.kernel_S[S_STARTED] != 0.0)

    @property
    def n_window(self) -> int:
        """Window length in bank steps."""
        return int(self.kernel_P[P_N_WINDOW])

    @property
    def telemetry(self) -> np.ndarray:
        """Per rotor [ĝ raw, window mean of νᵀS⁻¹ν, log-likelihood less its constant] (3nu,)."""
        return self._tel.copy()

    @property
    def loglik(self) -> np.ndarray:
        """Innovation log-likelihood of the last update per filter, −½(νᵀS⁻¹ν + ln|S| + 6 ln 2π)."""
        return -0.5 * self._nis_logdet - 3.0 * _LOG_2PI

    @property
    def accumulated_loglik(self) -> np.ndarray:
        """Exponentially forgotten sum of the floored innovation log-likelihoods, per filter."""
        return -0.5 * self._dev - 3.0 * _LOG_2PI * self.kernel_S[S_WSUM]

    def probabilities(self) -> np.ndarray:
        """Posterior-like weights of the bank's hypotheses from the accumulated log-likelihoods.

        Normalised with log-sum-exp and floored at ``prob_floor`` (then renormalised), so a
        hypothesis is never driven to an unrecoverable exact zero. A read-out: the decision does
        not use it.
        """
        L = self.accumulated_loglik
        e = np.exp(L - L.max())  # log-sum-exp
        p = np.maximum(e / e.sum(), self.gains.prob_floor)
        return p / p.sum()
