"""EKF fault-observer bank with S-weighted fading memory (seed 001 §3.1, eqs. 5–19; SPEC §5).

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
torque included). ``F_drag`` uses the measured velocity (see :func:`drag_specific_force`) and
``D_ω = diag(params.drag_angular)``; both vanish for models without drag.

    g_{k+1} = g_k     (a constant; S-weighted fading lets it move).

Augmentation (SPEC §5, seed 001 eqs. 13–16): rotor i's input column moves into the state
Jacobian, scaled by its input, ``Φ̄_i = [[Φ, Γ^(i) u_i], [0, 1]]``, and the input-noise matrix Γ̄_i
is Γ with column i zeroed. Analytic Jacobian:

    ∂ω⁺/∂ω = I + dt J⁻¹ ( [Jω]× − [ω]× J − D_ω ),   ∂ω⁺/∂g = dt J⁻¹ B_τ[:, i] T̄_i,
    ∂a⁺/∂g = B_F[:, i] T_{k+1,i} / m,               ∂a⁺/∂a = 0,   ∂g⁺/∂g = 1.

Filter (seed 001 eq. 18): ``P⁻ = S Φ P Φᵀ + Γ̄ Q_u Γ̄ᵀ + Q_x``, H = [I₆ 0], Joseph-form update.
Q_u is a relative thrust uncertainty of the other rotors (variance ``q_thrust_rel²`` on each
thrust, so Γ̄'s column j is ∂x⁺/∂ln T_j); Q_x = diag(q_omega, q_acc, q_gain) is additive.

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

Speed
-----
:class:`EKFBank` steps all filters at once on stacked arrays ``x (nu, 7)``, ``P (nu, 7, 7)`` and
exploits the structure: Φ's a-columns are zero, H = [I₆ 0] so S = P⁻[:6, :6] + R, K = P⁻[:, :6] S⁻¹,
and the Joseph product is expanded with H's structure (exactly, no optimality assumption).
:class:`SingleRotorEKF` is the plain reference implementation with full matrices; a unit test
shows both agree to 1e-12. With numba installed (``EKFBankGains.backend``, default "auto"), the
same step runs as the compiled loops of :mod:`controllers.observers._kernel` (≈ 10× faster,
equal to the numpy path to 1e-12, tests/test_ekf_kernel.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Literal

import numpy as np

from controllers.observers.backend import numba_kernel
from controllers.observers.decision import HEALTHY, FaultDecision
from uav_mj.errors import ConfigError
from uav_mj.params import NominalParams
from uav_mj.types import CLASS_NAMES, Diagnosis, Measurement

__all__ = [
    "EKFBank",
    "EKFBankGains",
    "MotorLag",
    "RotorModel",
    "SingleRotorEKF",
    "drag_specific_force",
    "process_jacobian",
    "process_model",
]

_LOG_2PI = math.log(2.0 * math.pi)

#: Measurement variances of a bank built without a sensor model (σ = 0.005 rad/s, 0.05 m/s²).
R_OMEGA_DEFAULT = (2.5e-5, 2.5e-5, 2.5e-5)
R_ACC_DEFAULT = (2.5e-3, 2.5e-3, 2.5e-3)
#: Smallest variances :meth:`EKFBankGains.with_sensor_noise` sets: the model mismatch that the
#: bank sees with noise-free sensors in MuJoCo (motor-lag discretisation, the accelerometer's
#: one-physics-step delay, Euler propagation), measured in docs/seed001.md.
R_OMEGA_FLOOR = 1.0e-6
R_ACC_FLOOR = 1.0e-4


def _linalg_kernels():
    """Batched inverse and log-determinant.

    numpy's ``linalg.inv``/``slogdet`` wrappers cost more than the 6×6 LAPACK work itself; the
    gufuncs they call are used directly when available (the innovation covariance is symmetric
    positive definite, R > 0, so the wrappers' singularity checks are not needed), with the public
    functions as fallback.
    """
    try:
        from numpy.linalg import _umath_linalg as ul

        def inv(a: np.ndarray) -> np.ndarray:
            return ul.inv(a, signature="d->d")

        def logdet(a: np.ndarray) -> np.ndarray:
            return ul.slogdet(a, signature="d->dd")[1]

        eye = np.eye(2)[None] * 2.0
        if np.allclose(inv(eye), np.eye(2) / 2.0) and np.allclose(logdet(eye), 2 * math.log(2)):
            return inv, logdet
    except (ImportError, AttributeError, TypeError):  # pragma: no cover - numpy internals moved
        pass
    return np.linalg.inv, lambda a: np.linalg.slogdet(a)[1]  # pragma: no cover


_inv, _logdet = _linalg_kernels()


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
    backend : "auto", "numpy" or "numba"
        Implementation of the per-step filter algebra: the batched numpy path, or the compiled
        kernel of :mod:`controllers.observers._kernel` (same results to 1e-12, ≈ 10× faster;
        needs numba, a dependency). "auto": numba when importable.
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
    backend: Literal["auto", "numpy", "numba"] = "auto"

    def __post_init__(self) -> None:
        def bad(key: str, why: str, value: object) -> ConfigError:
            return ConfigError(f"{why}, got {value!r}", key=f"observer.gains.{key}")

        if not 1.0 <= self.S <= 2.0:
            raise bad("S", "fading factor S must lie in [1, 2]", self.S)
        for key in ("q_omega", "q_acc", "r_omega", "r_acc"):
            v = getattr(self, key)
            if v is None and key in ("r_omega", "r_acc"):
                continue
            if len(v) != 3 or min(v) < 0:
                raise bad(key, "needs 3 non-negative variances", v)
        r_om, r_ac = self.measurement_variances()
        if min(r_om) <= 0 or min(r_ac) <= 0:
            raise bad("r_omega/r_acc", "measurement variances must be > 0", (r_om, r_ac))
        for key in ("q_gain", "q_thrust_rel", "p0_omega", "p0_acc", "p0_gain", "window",
                    "confirm_time", "loglik_tau", "t_start", "min_excitation"):
            if getattr(self, key) < 0:
                raise bad(key, "must be ≥ 0", getattr(self, key))
        if not 0 < self.beta_gain < self.beta_fail <= 1.0:
            raise bad("beta_gain/beta_fail", "need 0 < beta_gain < beta_fail ≤ 1",
                      (self.beta_gain, self.beta_fail))
        if not 0 <= self.hysteresis < min(self.beta_gain, self.beta_fail - self.beta_gain) / 2:
            raise bad("hysteresis", "must be ≥ 0 and below half the gap between thresholds",
                      self.hysteresis)
        if self.delta <= 0 or self.p_gain_max <= 0 or self.p0_gain <= 0:
            raise bad("delta/p_gain_max/p0_gain", "must be > 0",
                      (self.delta, self.p_gain_max, self.p0_gain))
        lo, hi = self.gain_bounds
        if not lo < self.g0 < hi:
            raise bad("gain_bounds", "must bracket g0", (self.gain_bounds, self.g0))
        if self.backend not in ("auto", "numpy", "numba"):
            raise bad("backend", "must be 'auto', 'numpy' or 'numba'", self.backend)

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
        kw = {}
        if self.r_omega is None:
            kw["r_omega"] = tuple(max(float(s) ** 2 * max(gyro_hold, 1.0), R_OMEGA_FLOOR)
                                  for s in gyro_std)
        if self.r_acc is None:
            kw["r_acc"] = tuple(max(float(s) ** 2 * max(acc_hold, 1.0), R_ACC_FLOOR)
                                for s in acc_std)
        return replace(self, **kw) if kw else self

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


class MotorLag:
    """Nominal first-order motor lag, exact for a command held over one period.

    ``advance(u)`` returns ``(T_mean, T_next)``: the lagged thrust averaged over the period and at
    its end (N); ``advance6(u)`` the same as one (6, nu) array, rows ``[T_mean ×3; T_next ×3]``.
    τ = 0 means no lag (T = u).
    The lag state starts at the first command received (steady state; see README).
    """

    def __init__(self, motor_tau: np.ndarray, dt: float):
        tau = np.asarray(motor_tau, dtype=float)
        pos = tau > 0
        safe = np.where(pos, tau, 1.0)
        self.decay = np.where(pos, np.exp(-dt / safe), 0.0)
        self.mean_factor = np.where(pos, safe / dt * (1.0 - self.decay), 0.0)
        # rows 0..2 give the period mean, rows 3..5 the end value (the layout of the bank's
        # [ω; a] input matrix, so one product scales it)
        self._factors = np.vstack([self.mean_factor] * 3 + [self.decay] * 3)
        self.T = np.zeros(len(tau))
        self.initialised = False

    def reset(self) -> None:
        self.T = np.zeros(len(self.decay))
        self.initialised = False

    def advance6(self, u: np.ndarray) -> np.ndarray:
        if not self.initialised:
            self.T = np.array(u, dtype=float)
            self.initialised = True
        T6 = (self.T - u) * self._factors
        T6 += u
        self.T = T6[3]
        return T6

    def advance(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        T6 = self.advance6(u)
        return T6[0], T6[3]


class RotorModel:
    """Constant matrices of the process model, derived once from :class:`NominalParams`.

    ``G`` (9, 3) maps ω to vec(J⁻¹([Jω]× − [ω]×J)), which is linear in ω: the rate Jacobian is
    ``I + dt (G ω reshaped − J⁻¹ D_ω)``, and J⁻¹(ω × Jω) = −½ (G ω reshaped) ω.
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


def drag_specific_force(model: RotorModel, vel_w: np.ndarray, quat_wxyz: np.ndarray) -> np.ndarray:
    """Aerodynamic drag seen by the accelerometer, m/s², body axes.

    Convention assumed for ``params.drag_linear`` / ``drag_quadratic`` (per body axis):
    ``F_b = −(c_lin ⊙ v_b + c_quad ⊙ |v_b| ⊙ v_b)``, v_b the body-axis velocity (air at rest).
    """
    w, x, y, z = (float(c) for c in quat_wxyz)
    vx, vy, vz = (float(c) for c in vel_w)
    # v_b = Rᵀ v_w, R the body-to-world rotation of the unit quaternion
    vb = np.array([
        (1 - 2 * (y * y + z * z)) * vx + 2 * (x * y + w * z) * vy + 2 * (x * z - w * y) * vz,
        2 * (x * y - w * z) * vx + (1 - 2 * (x * x + z * z)) * vy + 2 * (y * z + w * x) * vz,
        2 * (x * z + w * y) * vx + 2 * (y * z - w * x) * vy + (1 - 2 * (x * x + y * y)) * vz,
    ])
    return -(model.drag_lin * vb + model.drag_quad * np.abs(vb) * vb) / model.mass


# ----------------------------------------------------------------------------------------------
# Plain per-filter reference (readable, full matrices)
# ----------------------------------------------------------------------------------------------


def process_model(model: RotorModel, x: np.ndarray, i: int, T_mean: np.ndarray,
                  T_next: np.ndarray, base: np.ndarray, a_drag: np.ndarray) -> np.ndarray:
    """x⁺ = f(x, u) of filter i (see module docstring). x = [p, q, r, a_x, a_y, a_z, g_i]."""
    w = np.array(base, dtype=float)
    w[i] = x[6]
    om = x[:3]
    dt = model.dt
    om_next = om + dt * (model.JinvBt @ (w * T_mean)
                         - model.Jinv @ np.cross(om, model.J @ om)
                         - model.JinvD @ om)
    a_next = model.Bf_m @ (w * T_next) + a_drag
    return np.concatenate([om_next, a_next, [x[6]]])


def process_jacobian(model: RotorModel, x: np.ndarray, i: int, T_mean: np.ndarray,
                     T_next: np.ndarray) -> np.ndarray:
    """Analytic Φ̄_i = ∂f/∂x (7, 7) of filter i (seed 001 eq. 15 with our model)."""
    dt = model.dt
    Phi = np.zeros((7, 7))
    Phi[:3, :3] = np.eye(3) + dt * (model.rate_matrix(x[:3]) - model.JinvD)
    Phi[:3, 6] = dt * model.JinvBt[:, i] * T_mean[i]
    Phi[3:6, 6] = model.Bf_m[:, i] * T_next[i]
    Phi[6, 6] = 1.0
    return Phi


def input_matrix(model: RotorModel, i: int, T_mean: np.ndarray, T_next: np.ndarray,
                 base: np.ndarray) -> np.ndarray:
    """Γ̄_i (7, nu): ∂x⁺/∂(relative thrust of rotor j), column i zeroed (seed 001 eq. 16)."""
    G = np.zeros((7, model.nu))
    G[:3] = model.dt * model.JinvBt * (base * T_mean)
    G[3:6] = model.Bf_m * (base * T_next)
    G[:, i] = 0.0
    return G


class SingleRotorEKF:
    """Reference implementation of observer i, one filter, full 7×7 matrices.

    Used by the tests to check :class:`EKFBank`; slow but transparent. (It applies the divergence
    guards every step, the bank every 8th; they are inactive in normal operation.)
    """

    def __init__(self, model: RotorModel, i: int, gains: EKFBankGains):
        self.model = model
        self.i = i
        self.gains = gains
        self.H = np.hstack([np.eye(6), np.zeros((6, 1))])
        self.R = np.diag(np.concatenate(gains.measurement_variances()))
        self.Qx = np.diag(np.concatenate([gains.q_omega, gains.q_acc, [gains.q_gain]]))
        self.x = np.zeros(7)
        self.P = np.eye(7)
        self.nis = 0.0
        self.loglik = 0.0

    def init(self, omega: np.ndarray, acc: np.ndarray) -> None:
        g = self.gains
        self.x = np.concatenate([omega, acc, [g.g0]])
        self.P = np.diag([g.p0_omega] * 3 + [g.p0_acc] * 3 + [g.p0_gain])

    def step(self, T_mean: np.ndarray, T_next: np.ndarray, base: np.ndarray, z: np.ndarray,
             a_drag: np.ndarray) -> None:
        m, i, g = self.model, self.i, self.gains
        # predict (eq. 18, first and fourth lines)
        Phi = process_jacobian(m, self.x, i, T_mean, T_next)
        x_pred = process_model(m, self.x, i, T_mean, T_next, base, a_drag)
        Gam = input_matrix(m, i, T_mean, T_next, base)
        P_pred = g.S * Phi @ self.P @ Phi.T + g.q_thrust_rel**2 * Gam @ Gam.T + self.Qx
        # update
        H, R = self.H, self.R
        nu_ = z - H @ x_pred
        S_in = H @ P_pred @ H.T + R
        K = np.linalg.solve(S_in, H @ P_pred).T  # = P⁻Hᵀ S⁻¹ (S, P⁻ symmetric)
        self.x = x_pred + K @ nu_
        IKH = np.eye(7) - K @ H
        # Joseph form: stays symmetric positive definite under round-off and for any gain K,
        # where P = (I − KH)P⁻ can lose symmetry/definiteness (filterpy does the same)
        self.P = IKH @ P_pred @ IKH.T + K @ R @ K.T
        self.P = 0.5 * (self.P + self.P.T)
        self.nis = float(nu_ @ np.linalg.solve(S_in, nu_))
        self.loglik = -0.5 * (self.nis + np.linalg.slogdet(S_in)[1] + 6 * _LOG_2PI)
        _clamp_single(self.x, self.P, g)


def _clamp_single(x: np.ndarray, P: np.ndarray, g: EKFBankGains) -> None:
    lo, hi = g.gain_bounds
    x[6] = min(max(x[6], lo), hi)
    if P[6, 6] > g.p_gain_max:
        f = math.sqrt(g.p_gain_max / P[6, 6])
        P[6, :] *= f
        P[:, 6] *= f


# ----------------------------------------------------------------------------------------------
# The vectorised bank
# ----------------------------------------------------------------------------------------------


class EKFBank:
    """Bank of ``nu`` augmented EKFs (one per rotor) plus the fault decision (seed 001 §3.1).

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
    #: compiled twin of :meth:`step` for the fast flight path (uav_mj/fastpath.py)
    kernel = "controllers.observers.compiled_bank"

    def __init__(self, params: NominalParams, gains: EKFBankGains | None = None,
                 dt: float = 0.002):
        self.params = params
        self.gains = gains if gains is not None else EKFBankGains()
        self.dt = float(dt)
        self.model = RotorModel(params, dt)
        self.nu = self.model.nu
        self.lag = MotorLag(params.motor_tau, dt)
        self.decision = FaultDecision(self.nu, dt, self.gains)
        g = self.gains
        nu = self.nu
        self._R = np.concatenate(g.measurement_variances())
        self._Rmat = np.diag(self._R)
        self._qdiag = np.concatenate([g.q_omega, g.q_acc, [g.q_gain]])
        self._P0 = np.diag([g.p0_omega] * 3 + [g.p0_acc] * 3 + [g.p0_gain])
        self._use_drag = g.model_drag and bool(
            np.any(self.model.drag_lin) or np.any(self.model.drag_quad))
        self._rows = np.arange(nu)
        m = self.model
        dt = self.dt
        self._sqS = math.sqrt(g.S)
        self._Cbase = np.vstack([dt * m.JinvBt, m.Bf_m])  # (6, nu)
        Gd = dt * m.G  # (9, 3)
        self._Gstack = np.hstack([Gd.T, 0.5 * Gd.T, self._sqS * Gd.T])  # (3, 27)
        self._A0 = m.A0.copy()
        self._A0S = self._sqS * m.A0
        self._half_log2pi6 = 3.0 * _LOG_2PI
        self._Ah = np.zeros((nu, 3, 3))
        self._Z = np.zeros((nu, 8, 6))
        self._zbuf = np.zeros(6)
        self._Qmat = np.diag(self._qdiag)
        hover = np.asarray(params.hover_ctrl, dtype=float)
        self._thrust_min = (self.gains.min_excitation * hover
                            if self.gains.min_excitation > 0 else None)
        kernel = numba_kernel() if g.backend != "numpy" else None
        if g.backend == "numba" and kernel is None:
            raise ConfigError("backend 'numba' needs numba (pip install numba)",
                              key="observer.gains.backend")
        #: "numpy" or "numba": the implementation of the filter step in use
        self.backend = "numpy" if kernel is None else "numba"
        self._kconst = None if kernel is None else kernel.bank_constants(self)
        self._no_drag = np.zeros(3)
        self._drag = np.zeros(3)
        self._obs = np.ones(nu, dtype=bool)
        self.telemetry_names = tuple(
            f"{what}_{k + 1}"
            for what in ("ghat", "nis_mean", "loglik_rel")
            for k in range(nu)
        )
        self.reset()

    # -- lifecycle --------------------------------------------------------------------------

    def reset(self) -> None:
        nu = self.nu
        self.lag.reset()
        self.decision.reset()
        self.x = np.zeros((nu, 7))
        self.x[:, 6] = self.gains.g0
        self.P = np.broadcast_to(self._P0, (nu, 7, 7)).copy()
        # Φ̄ buffer (√S folded in): constant entries set once (zeros, the √S·1 of g⁺ = g)
        self._Phi = np.zeros((nu, 7, 7))
        self._Phi[:, 6, 6] = self._sqS
        self._started = False
        self.nis = np.zeros(nu)
        self._nis_logdet = np.zeros(nu)
        self.events: list[tuple[float, str]] = []
        self._n_steps = 0
        # excited since (s); −inf: the lag state starts at the first command (steady state)
        self._excited_since = np.full(nu, -np.inf)

    @property
    def est_gain(self) -> np.ndarray:
        return np.maximum(self.decision.trusted, 0.0)

    @property
    def fault_class(self) -> np.ndarray:
        return self.decision.fault_class.copy()

    def start(self, omega_b: np.ndarray, acc_b: np.ndarray) -> None:
        """Initialise every filter from the measurement (called at ``t_start``)."""
        self.x[:, :3] = omega_b
        self.x[:, 3:6] = acc_b
        self.x[:, 6] = self.gains.g0
        self.P[:] = self._P0
        self._started = True

    # -- one bank step ----------------------------------------------------------------------

    def step(self, t: float, meas: Measurement, thrust_cmd: np.ndarray) -> Diagnosis:
        """Propagate with the commands of the previous control step, update with the sensors.

        ``thrust_cmd`` (nu,) N: the commands the simulator applied since the last call.
        """
        u = np.asarray(thrust_cmd, dtype=float)
        T6 = self.lag.advance6(u)
        if t < self.gains.t_start - 1e-9:
            return self._diagnosis()
        if not self._started:
            self.start(meas.omega_b, meas.acc_b)
            return self._diagnosis()
        if self._use_drag:
            if self.backend == "numba":
                m, a_drag = self.model, self._drag
                numba_kernel().drag_specific_force_into(a_drag, m.drag_lin, m.drag_quad, m.mass,
                                                 meas.vel_w, meas.quat_wxyz)
            else:
                a_drag = drag_specific_force(self.model, meas.vel_w, meas.quat_wxyz)
        else:
            a_drag = None
        z = self._zbuf
        z[:3] = meas.omega_b
        z[3:] = meas.acc_b
        self._filter_step6(T6, self.decision.base, z, a_drag)
        observable = self._observable(t, T6[3])
        changes = self.decision.update(t, self.x[:, 6], self.nis, self._nis_logdet, observable)
        if changes:
            self._apply_changes(t, changes)
        return self._diagnosis()

    def _observable(self, t: float, T_next: np.ndarray) -> np.ndarray | None:
        """Rotors excited (thrust ≥ ``min_excitation`` × hover) for at least one window."""
        if self._thrust_min is None:
            return None
        if self.backend == "numba":  # in place, into a buffer reused every step
            numba_kernel().observable_into(t, T_next, self._thrust_min, self._excited_since,
                                    self.gains.window, self._obs)
            return self._obs
        low = T_next < self._thrust_min
        self._excited_since[low] = np.inf
        fresh = ~low & np.isposinf(self._excited_since)
        self._excited_since[fresh] = t
        return t - self._excited_since >= self.gains.window - 1e-9

    @property
    def loglik(self) -> np.ndarray:
        """Innovation log-likelihood of the last update per filter, −½(νᵀS⁻¹ν + ln|S| + 6 ln 2π)."""
        return -0.5 * self._nis_logdet - self._half_log2pi6

    def filter_step(self, T_mean: np.ndarray, T_next: np.ndarray, base: np.ndarray,
                    z: np.ndarray, a_drag: np.ndarray | None = None) -> None:
        """One predict/update of every filter (no decision). Sets ``x, P, nis, loglik``."""
        T6 = np.vstack([T_mean, T_mean, T_mean, T_next, T_next, T_next])
        self._filter_step6(T6, base, z, a_drag)

    def _filter_step6(self, T6: np.ndarray, base: np.ndarray, z: np.ndarray,
                      a_drag: np.ndarray | None) -> None:
        """:meth:`filter_step` with the thrusts as :meth:`MotorLag.advance6` stacks them.

        Same mathematics as :meth:`SingleRotorEKF.step`, arranged for few numpy calls (their
        fixed cost, not the flops, dominates at this size): √S is folded into Φ̄
        (S Φ P Φᵀ = (√S Φ) P (√S Φ)ᵀ); the rate Jacobian and the gyroscopic term come from one
        product with the constant map ``G``; the prediction is written straight into ``x``;
        one product with the stacked ``[P⁻Hᵀ; νᵀ]`` gives K H P⁻, the correction K ν and νᵀS⁻¹ν.
        With ``backend == "numba"`` the compiled kernel does the same in place.
        """
        if self.backend == "numba":
            self._n_steps += 1
            if a_drag is None:
                a_drag, use_drag = self._no_drag, False
            else:
                use_drag = True
            numba_kernel().filter_step6(
                self.x, self.P, self._Phi, self.nis, self._nis_logdet, T6, base, z, a_drag,
                use_drag, self._n_steps & 7 == 0, *self._kconst,
            )
            return
        g = self.gains
        x, P, Phi, Z = self.x, self.P, self._Phi, self._Z
        d = x[:, 6] - base  # each filter's own gain relative to what the others assume

        # --- state prediction ----------------------------------------------------------------
        # (6, nu): d[ω⁺; a⁺]/dg_j for every rotor j (period-mean thrust for ω, end thrust for a)
        C6 = self._Cbase * T6
        w0 = C6 @ base  # [dt·ω̇, a] with the assumed gains (6,)
        if a_drag is not None:
            w0[3:] += a_drag
        om = x[:, :3]
        # om @ [dt G | ½ dt G | √S dt G]ᵀ: M(ω)dt, ½M(ω)dt and √S M(ω)dt for every filter
        Mall = (om @ self._Gstack).reshape(-1, 3, 3, 3)
        Ah = np.add(Mall[:, 1], self._A0, out=self._Ah)  # ω⁺ = (A0 + ½ dt M(ω)) ω + inputs
        om_free = np.matmul(Ah, om[:, :, None])
        np.add(Mall[:, 2], self._A0S, out=Phi[:, :3, :3])  # Jacobian, √S folded in
        C6T = C6.T
        np.multiply(C6T, self._sqS, out=Phi[:, :6, 6])
        xp = np.multiply(C6T, d[:, None], out=x[:, :6])  # x now holds the prediction
        xp += w0
        xp[:, :3] += om_free[:, :, 0]

        # --- covariance prediction -----------------------------------------------------------
        Pp = np.matmul(np.matmul(Phi, P), Phi.transpose(0, 2, 1))
        if g.q_thrust_rel > 0:
            # Γ̄ Γ̄ᵀ = Σ_{j≠i} γ_j γ_jᵀ = (all columns) − (own column i), γ_j = C6[:, j] base_j
            gam = C6 * base
            own = gam.T[:, :, None] * gam.T[:, None, :]
            Pp[:, :6, :6] += g.q_thrust_rel**2 * (gam @ gam.T - own)
        Pp += self._Qmat

        # --- update with H = [I6 0] ----------------------------------------------------------
        np.subtract(z, xp, out=Z[:, 7])  # innovation ν (nu, 6), stored as the last row of Z
        Z[:, :7] = Pp[:, :, :6]  # P⁻Hᵀ
        S_in = Pp[:, :6, :6] + self._Rmat
        W = np.matmul(Z, _inv(S_in))  # rows 0..6: K = P⁻Hᵀ S⁻¹; row 7: (S⁻¹ν)ᵀ
        # [P⁻Hᵀ; νᵀ] S⁻¹ [H P⁻, ν]: K H P⁻ (7×7), K ν (the correction) and νᵀ S⁻¹ ν at once
        R8 = np.matmul(W, Z.transpose(0, 2, 1))
        self.nis = R8[:, 7, 7]
        self._nis_logdet = self.nis + _logdet(S_in)
        x += R8[:, :7, 7]
        K = W[:, :7]
        # Joseph form (I − KH)P⁻(I − KH)ᵀ + KRKᵀ, expanded exactly (for any K) with H = [I6 0]:
        #   = P⁻ − K H P⁻ − (K H P⁻)ᵀ + K (H P⁻ Hᵀ + R) Kᵀ,   H P⁻ Hᵀ + R = S.
        # Joseph keeps P symmetric positive definite under round-off and for a non-optimal gain,
        # where the short form (I − KH)P⁻ can lose definiteness (filterpy's choice too); the
        # last line removes the round-off asymmetry.
        KHP = R8[:, :7, :7]
        Pn = np.matmul(np.matmul(K, S_in), K.transpose(0, 2, 1))
        Pn += Pp
        Pn -= KHP
        Pn -= KHP.transpose(0, 2, 1)
        np.add(Pn, Pn.transpose(0, 2, 1), out=P)
        P *= 0.5
        # divergence guards (not part of the filter): every 8th step is enough, the gain
        # variance of an unobservable (switched-off) rotor grows by S per step, S⁸ ≈ 1.37
        self._n_steps += 1
        if self._n_steps & 7 == 0:
            _clamp_bank(x, P, g)

    # -- decision bookkeeping -----------------------------------------------------------------

    def _apply_changes(self, t: float, changes: list[tuple[int, int, int]]) -> None:
        dec = self.decision
        for i, old, new in changes:
            beta = 1.0 - max(dec.trusted[i], 0.0)  # as reported: ĝ clipped at 0
            self.events.append((float(t), f"rotor{i + 1}: {CLASS_NAMES[new]}, β̂={beta:.2f}"))
            if old == HEALTHY and new != HEALTHY:
                # re-base: every other filter now assumes rotor i at its estimate; restart
                # their own gain from their trusted value with the initial variance
                others = np.flatnonzero(self._rows != i)
                self.x[others, 6] = dec.trusted[others]
                self.P[others, 6, :] = 0.0
                self.P[others, :, 6] = 0.0
                self.P[others, 6, 6] = self.gains.p0_gain

    @property
    def telemetry(self) -> np.ndarray:
        """Per rotor [ĝ raw, window mean of νᵀS⁻¹ν, log-likelihood less its constant] (3nu,).

        Computed when read (a fresh array), so steps nobody logs cost nothing.
        """
        if not self._started:
            tel = np.zeros(3 * self.nu)
            tel[: self.nu] = self.x[:, 6]
            return tel
        dec = self.decision
        tel = np.concatenate((self.x[:, 6], dec.nis_mean, -0.5 * dec._dev))
        return tel

    def probabilities(self) -> np.ndarray:
        """Hypothesis weights from the accumulated log-likelihoods (log-sum-exp, floored)."""
        return self.decision.probabilities().copy()

    def _diagnosis(self) -> Diagnosis:
        dec = self.decision
        return Diagnosis(
            est_gain=np.maximum(dec.trusted, 0.0),
            fault_class=dec.fault_class.copy(),
            isolated=dec.isolated,
        )


def _clamp_bank(x: np.ndarray, P: np.ndarray, g: EKFBankGains) -> None:
    lo, hi = g.gain_bounds
    col = x[:, 6]
    np.maximum(col, lo, out=col)
    np.minimum(col, hi, out=col)
    p66 = P[:, 6, 6]
    if p66.max() > g.p_gain_max:
        f = np.sqrt(np.minimum(1.0, g.p_gain_max / p66))
        P[:, 6, :] *= f[:, None]
        P[:, :, 6] *= f[:, None]
