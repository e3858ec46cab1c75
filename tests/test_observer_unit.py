"""Unit tests of the seed 001 EKF fault-observer bank, on an analytic plant (no MuJoCo).

The analytic plant (also used by ``test_reconfig_unit.py``): a rigid body (quaternion attitude,
full Euler rotational equation, translational dynamics in the world frame) integrated with
semi-implicit Euler at 2 kHz; each rotor's thrust is the command through a first-order lag
(Euler-integrated at the physics rate, as MuJoCo does) times the true effectiveness gain.

Sensors, sampled at the bank/control rate (500 Hz): gyro = ω + N(0, 0.005² (rad/s)²),
accelerometer = specific force F_b / m + N(0, 0.05² (m/s²)²), both white; position, velocity and
attitude exact (the observer reads only gyro and accelerometer).

Excitation: the craft hovers under a small PD attitude/altitude controller with nominal
pseudo-inverse allocation (no dither, no manoeuvre). That is enough: the observer's sensitivity to
rotor i's gain is rotor i's column of B6 times its thrust, non-zero at hover (see ekf_bank).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from controllers.observers import ekf_bank as eb
from controllers.observers.ekf_bank import EKFBank, EKFBankGains, RotorModel
from controllers.observers.ekf_filter import observable_into
from uav_mj.params import NominalParams
from uav_mj.rotations import quat_to_matrix, quat_to_rpy
from uav_mj.types import Measurement

pytestmark = pytest.mark.unit

GYRO_SIGMA = 0.005  # rad/s
ACC_SIGMA = 0.05  # m/s²


# ----------------------------------------------------------------------------------------------
# Analytic airframes and plant (shared with test_reconfig_unit.py)
# ----------------------------------------------------------------------------------------------


def _frozen(a) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


def rotor_params(name: str, mass: float, inertia, arm: float, azimuth_deg, spin, tilt_deg: float,
                 torque_ratio: float, ctrl_max: float, motor_tau: float,
                 drag_angular=(0.0, 0.0, 0.0)) -> NominalParams:
    """NominalParams of a planar multirotor, built analytically (what ``from_model`` derives).

    Rotor i sits at ``arm`` along azimuth_deg[i] (x forward, y left); ``spin[i] = +1`` for a
    rotor whose reaction torque is along +z. Each axis is tilted by ``tilt_deg`` about the arm,
    towards the tangent that adds to the reaction torque (SPEC §2.2).
    """
    az = np.radians(azimuth_deg)
    nu = len(az)
    gam = math.radians(tilt_deg)
    B6 = np.zeros((6, nu))
    pos = np.zeros((nu, 3))
    axis = np.zeros((nu, 3))
    for i, (a, s) in enumerate(zip(az, spin, strict=True)):
        r = arm * np.array([math.cos(a), math.sin(a), 0.0])
        t = np.array([-math.sin(a), math.cos(a), 0.0])
        ax = math.cos(gam) * np.array([0.0, 0.0, 1.0]) + math.sin(gam) * s * t
        B6[:3, i] = ax
        B6[3:, i] = np.cross(r, ax) + s * torque_ratio * ax
        pos[i] = r
        axis[i] = ax
    return NominalParams(
        airframe=name,
        kind="rotor",
        mass=mass,
        gravity=9.81,
        inertia=_frozen(np.diag(inertia)),
        actuator_names=tuple(f"rotor{i + 1}" for i in range(nu)),
        B6=_frozen(B6),
        B4=_frozen(B6[2:]),
        ctrl_min=_frozen(np.zeros(nu)),
        ctrl_max=_frozen(np.full(nu, ctrl_max)),
        motor_tau=_frozen(np.full(nu, motor_tau)),
        rotor_pos_b=_frozen(pos),
        rotor_axis_b=_frozen(axis),
        torque_ratio=_frozen(np.asarray(spin, dtype=float) * torque_ratio),
        drag_linear=_frozen(np.zeros(3)),
        drag_quadratic=_frozen(np.zeros(3)),
        drag_angular=_frozen(drag_angular),
        hover_ctrl=_frozen(np.full(nu, mass * 9.81 / nu / math.cos(gam))),
        dt_physics=0.0005,
    )


def hex_params(**kw) -> NominalParams:
    """Seed 001's tilted hex (SPEC §2.2): 7.5 kg, arm 0.45 m, 10° alternate tilt, c = 0.0220 m."""
    return rotor_params("tilted_hex", 7.5, (0.363, 0.363, 0.651), 0.45,
                        (-30, -90, -150, 150, 90, 30), (1, -1, 1, -1, 1, -1), 10.0, 0.0220,
                        ctrl_max=kw.pop("ctrl_max", 25.0), motor_tau=kw.pop("motor_tau", 0.04),
                        **kw)


def quad_params(**kw) -> NominalParams:
    """Seed 002's Pixhawk quad (SPEC §2.1): 0.625 kg, plus layout, 5 N per rotor."""
    return rotor_params("pixhawk_quad", 0.625, (2.3e-3, 2.4e-3, 2.6e-3), 0.1275,
                        (0, 90, 180, 270), (1, -1, 1, -1), 0.0, 9.943e-3,
                        ctrl_max=kw.pop("ctrl_max", 5.0), motor_tau=kw.pop("motor_tau", 0.02),
                        **kw)


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array([
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
        w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
    ])


class AnalyticPlant:
    """Rigid multirotor with motor lag and per-rotor effectiveness gains (the fault truth).

    ``gain_fn(t) -> (nu,)`` gives the true gains. ``step(u)`` advances one control period
    (``n_sub`` physics steps) with the command held, then returns the measurement.
    """

    def __init__(self, params: NominalParams, dt_ctrl: float = 0.002, n_sub: int = 4,
                 gain_fn=None, seed: int = 0, noise: bool = True, quat0=None):
        self.p = params
        self.dt = dt_ctrl / n_sub
        self.n_sub = n_sub
        self.gain_fn = gain_fn or (lambda t: np.ones(params.nu))
        self.rng = np.random.default_rng(seed)
        self.noise = noise
        self.J = np.asarray(params.inertia)
        self.Jinv = np.linalg.inv(self.J)
        self.t = 0.0
        self.pos = np.zeros(3)
        self.vel = np.zeros(3)
        self.quat = np.array([1.0, 0, 0, 0]) if quat0 is None else np.asarray(quat0, float)
        self.omega = np.zeros(3)
        self.T = np.array(params.hover_ctrl, dtype=float)  # lag state starts at hover
        tau = np.asarray(params.motor_tau, dtype=float)
        # Euler step of the lag at the physics rate (MuJoCo's default integrator does the same)
        self._lag_alpha = np.where(tau > 0, self.dt / np.where(tau > 0, tau, 1.0), 1.0)
        self.meas = Measurement()
        self._spec = np.zeros(3)
        self._update_meas()

    def step(self, u: np.ndarray) -> Measurement:
        p = self.p
        u = np.clip(u, p.ctrl_min, p.ctrl_max)
        for _ in range(self.n_sub):
            g = self.gain_fn(self.t)
            thrust = g * self.T
            w = p.B6 @ thrust
            F_b, tau_b = w[:3], w[3:]
            tau_b = tau_b - p.drag_angular * self.omega
            R = quat_to_matrix(self.quat)
            acc_w = R @ F_b / p.mass - np.array([0.0, 0.0, p.gravity])
            om_dot = self.Jinv @ (tau_b - np.cross(self.omega, self.J @ self.omega))
            self._spec = F_b / p.mass
            # semi-implicit Euler
            self.vel = self.vel + self.dt * acc_w
            self.pos = self.pos + self.dt * self.vel
            self.omega = self.omega + self.dt * om_dot
            th = self.omega * self.dt
            a = np.linalg.norm(th)
            dq = np.array([1.0, 0, 0, 0]) if a < 1e-15 else np.concatenate(
                [[math.cos(a / 2)], math.sin(a / 2) * th / a])
            self.quat = _quat_mul(self.quat, dq)
            self.quat /= np.linalg.norm(self.quat)
            self.T = self.T + self._lag_alpha * (u - self.T)
            self.t += self.dt
        # specific force at the sample time (with the lag state reached at the end)
        self._spec = p.B6[:3] @ (self.gain_fn(self.t) * self.T) / p.mass
        self._update_meas()
        return self.meas

    def _update_meas(self) -> None:
        m = self.meas
        m.t = self.t
        m.pos_w = self.pos.copy()
        m.vel_w = self.vel.copy()
        m.quat_wxyz = self.quat.copy()
        m.euler_rpy = np.array(quat_to_rpy(self.quat))
        gyro = self.omega.copy()
        acc = self._spec.copy() if self.t > 0 else self.p.B6[:3] @ self.T / self.p.mass
        if self.noise:
            gyro += self.rng.normal(0.0, GYRO_SIGMA, 3)
            acc += self.rng.normal(0.0, ACC_SIGMA, 3)
        m.omega_b = gyro
        m.acc_b = acc


class HoverPD:
    """Small PD attitude + altitude hold with nominal pseudo-inverse allocation (test helper)."""

    def __init__(self, params: NominalParams, kp_att=30.0, kd_att=8.0, kp_z=4.0, kd_z=3.0):
        self.p = params
        self.pinv = np.linalg.pinv(params.B4)
        self.kp_att, self.kd_att, self.kp_z, self.kd_z = kp_att, kd_att, kp_z, kd_z

    def __call__(self, meas: Measurement) -> np.ndarray:
        p = self.p
        rpy = meas.euler_rpy
        err = np.array([rpy[0], rpy[1], 0.0])
        alpha = -self.kp_att * err - self.kd_att * meas.omega_b
        tau = np.asarray(p.inertia) @ alpha
        az = -self.kp_z * meas.pos_w[2] - self.kd_z * meas.vel_w[2]
        fz = p.mass * (p.gravity + az) / max(0.5, math.cos(rpy[0]) * math.cos(rpy[1]))
        return np.clip(self.pinv @ np.array([fz, *tau]), p.ctrl_min, p.ctrl_max)


def fly(params, bank, gain_fn, T, seed=0, dt=0.002, record=False):
    """Closed-loop hover of the analytic plant with ``bank`` in the loop (diagnosis only)."""
    plant = AnalyticPlant(params, dt_ctrl=dt, gain_fn=gain_fn, seed=seed)
    ctrl = HoverPD(params)
    u = np.array(params.hover_ctrl, dtype=float)
    n = round(T / dt)
    log = {"t": [], "ghat": [], "est": [], "cls": [], "raw": []}
    meas = plant.meas
    for k in range(n):
        t = k * dt
        diag = bank.step(t, meas, u)
        if record:
            log["t"].append(t)
            log["est"].append(diag.est_gain.copy())
            log["cls"].append(diag.fault_class.copy())
            log["raw"].append(bank.x[:, 6].copy())
        u = ctrl(meas)
        meas = plant.step(u)
    return {k: np.array(v) for k, v in log.items()} if record else None


def step_gain(rotor: int, value: float, t0: float, nu: int = 6):
    """True gains: rotor ``rotor`` (0-based) steps to ``value`` at ``t0``."""

    def fn(t):
        g = np.ones(nu)
        if t >= t0:
            g[rotor] = value
        return g

    return fn


def _random_inputs(params, rng, k):
    u = np.array(params.hover_ctrl) * (1.0 + 0.3 * rng.standard_normal(params.nu))
    return np.clip(u, 0.0, None) + 0.1 * k % 3


# ----------------------------------------------------------------------------------------------
# Textbook oracle: the model and one EKF per filter with full matrices (readable, slow)
# ----------------------------------------------------------------------------------------------


class MotorLag:
    """Nominal first-order lag, exact for a command held over one period (ekf_bank docstring):
    ``advance(u)`` returns ``(T_mean, T_next)``; the state starts at the first command."""

    def __init__(self, motor_tau, dt):
        tau = np.asarray(motor_tau, dtype=float)
        self.decay = np.exp(-dt / tau)
        self.mean_factor = tau / dt * (1.0 - self.decay)
        self.T = None

    def advance(self, u):
        u = np.asarray(u, dtype=float)
        if self.T is None:
            self.T = u.copy()
        T_mean = u + (self.T - u) * self.mean_factor
        self.T = u + (self.T - u) * self.decay
        return T_mean, self.T.copy()


def process_model(model, x, i, T_mean, T_next, base, a_drag):
    """x⁺ = f(x, u) of filter i (ekf_bank docstring). x = [p, q, r, a_x, a_y, a_z, g_i]."""
    w = np.array(base, dtype=float)
    w[i] = x[6]
    om = x[:3]
    dt = model.dt
    om_next = om + dt * (model.JinvBt @ (w * T_mean)
                         - model.Jinv @ np.cross(om, model.J @ om)
                         - model.JinvD @ om)
    a_next = model.Bf_m @ (w * T_next) + a_drag
    return np.concatenate([om_next, a_next, [x[6]]])


def process_jacobian(model, x, i, T_mean, T_next):
    """Analytic Φ̄_i = ∂f/∂x (7, 7) of filter i (seed 001 eq. 15 with our model)."""
    dt = model.dt
    Phi = np.zeros((7, 7))
    Phi[:3, :3] = np.eye(3) + dt * (model.rate_matrix(x[:3]) - model.JinvD)
    Phi[:3, 6] = dt * model.JinvBt[:, i] * T_mean[i]
    Phi[3:6, 6] = model.Bf_m[:, i] * T_next[i]
    Phi[6, 6] = 1.0
    return Phi


def input_matrix(model, i, T_mean, T_next, base):
    """Γ̄_i (7, nu): ∂x⁺/∂(relative thrust of rotor j), column i zeroed (seed 001 eq. 16)."""
    G = np.zeros((7, model.nu))
    G[:3] = model.dt * model.JinvBt * (base * T_mean)
    G[3:6] = model.Bf_m * (base * T_next)
    G[:, i] = 0.0
    return G


class SingleRotorEKF:
    """Observer i as a plain EKF with full 7×7 matrices: the oracle of the bank's structured,
    compiled filter step (which skips Φ̄'s zeros, expands the Joseph form with H = [I₆ 0] and
    factorises S by Cholesky). It applies the divergence guards every step, the bank every 8th
    (inactive here)."""

    def __init__(self, model, i, gains):
        self.model, self.i, self.gains = model, i, gains
        self.H = np.hstack([np.eye(6), np.zeros((6, 1))])
        self.R = np.diag(np.concatenate(gains.measurement_variances()))
        self.Qx = np.diag(np.concatenate([gains.q_omega, gains.q_acc, [gains.q_gain]]))
        self.x = np.zeros(7)
        self.P = np.eye(7)
        self.nis = 0.0
        self.loglik = 0.0

    def init(self, omega, acc):
        g = self.gains
        self.x = np.concatenate([omega, acc, [g.g0]])
        self.P = np.diag([g.p0_omega] * 3 + [g.p0_acc] * 3 + [g.p0_gain])

    def step(self, T_mean, T_next, base, z, a_drag):
        m, i, g = self.model, self.i, self.gains
        Phi = process_jacobian(m, self.x, i, T_mean, T_next)
        x_pred = process_model(m, self.x, i, T_mean, T_next, base, a_drag)
        Gam = input_matrix(m, i, T_mean, T_next, base)
        P_pred = g.S * Phi @ self.P @ Phi.T + g.q_thrust_rel**2 * Gam @ Gam.T + self.Qx  # eq. 18
        H, R = self.H, self.R
        nu_ = z - H @ x_pred
        S_in = H @ P_pred @ H.T + R
        K = np.linalg.solve(S_in, H @ P_pred).T  # = P⁻Hᵀ S⁻¹ (S, P⁻ symmetric)
        self.x = x_pred + K @ nu_
        IKH = np.eye(7) - K @ H
        self.P = IKH @ P_pred @ IKH.T + K @ R @ K.T  # Joseph form
        self.P = 0.5 * (self.P + self.P.T)
        self.nis = float(nu_ @ np.linalg.solve(S_in, nu_))
        self.loglik = -0.5 * (self.nis + np.linalg.slogdet(S_in)[1] + 6 * math.log(2 * math.pi))
        lo, hi = g.gain_bounds
        self.x[6] = min(max(self.x[6], lo), hi)
        if self.P[6, 6] > g.p_gain_max:
            f = math.sqrt(g.p_gain_max / self.P[6, 6])
            self.P[6, :] *= f
            self.P[:, 6] *= f


# ----------------------------------------------------------------------------------------------
# Model and filter mathematics
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("i", [0, 2, 5])
def test_jacobian_matches_central_differences(i):
    P = hex_params(drag_angular=(0.02, 0.02, 0.05))
    m = RotorModel(P, 0.002)
    rng = np.random.default_rng(i)
    x = np.concatenate([rng.normal(0, 2.0, 3), rng.normal(0, 1, 3), [0.8]])
    T_mean = 12.0 + rng.normal(0, 3, 6)
    T_next = 12.0 + rng.normal(0, 3, 6)
    base = np.array([1.0, 0.9, 0.8, 1.0, 1.1, 0.7])
    a_drag = rng.normal(0, 0.1, 3)
    Phi = process_jacobian(m, x, i, T_mean, T_next)
    num = np.zeros((7, 7))
    for k in range(7):
        h = 1e-6 * max(1.0, abs(x[k]))
        xp, xm = x.copy(), x.copy()
        xp[k] += h
        xm[k] -= h
        num[:, k] = (process_model(m, xp, i, T_mean, T_next, base, a_drag)
                     - process_model(m, xm, i, T_mean, T_next, base, a_drag)) / (2 * h)
    scale = np.maximum(np.abs(Phi), 1e-3)
    assert np.max(np.abs(num - Phi) / scale) < 1e-6
    # the a-columns are exactly zero: the specific force has no memory (ekf_bank docstring);
    # the bank's compiled filter, which skips them, equals the full-matrix EKF built on this
    # Φ̄ (test_bank_equals_per_filter_loop)
    assert np.all(Phi[:, 3:6] == 0.0)


def test_ekf_equals_plain_kalman_filter_on_linear_model():
    """Isotropic inertia, no drag: ω × Jω ≡ 0, so the model is linear and the EKF is a KF."""
    P = rotor_params("iso", 2.0, (0.05, 0.05, 0.05), 0.3, (0, 60, 120, 180, 240, 300),
                     (1, -1, 1, -1, 1, -1), 10.0, 0.02, ctrl_max=20.0, motor_tau=0.03)
    dt = 0.002
    G = EKFBankGains(S=1.04, q_thrust_rel=0.0, q_gain=1e-6)
    bank = EKFBank(P, G, dt)
    rng = np.random.default_rng(3)
    om0, acc0 = np.array([0.1, -0.2, 0.3]), np.array([0.0, 0.0, 9.8])
    bank.start(om0, acc0)
    lag = MotorLag(P.motor_tau, dt)
    # plain KF per filter, matrices written out from B6 directly
    Bf, Bt = np.asarray(P.B6[:3]), np.asarray(P.B6[3:])
    Jinv = np.linalg.inv(np.asarray(P.inertia))
    H = np.hstack([np.eye(6), np.zeros((6, 1))])
    R = np.diag(np.concatenate(G.measurement_variances()))
    Q = np.diag(G.q_omega + G.q_acc + (G.q_gain,))
    xs = [np.concatenate([om0, acc0, [G.g0]]) for _ in range(6)]
    Ps = [np.diag([G.p0_omega] * 3 + [G.p0_acc] * 3 + [G.p0_gain]) for _ in range(6)]
    base = np.ones(6)
    for k in range(250):
        u = _random_inputs(P, rng, k)
        Tm, Tn = lag.advance(u)
        z = np.concatenate([om0 + rng.normal(0, 0.01, 3), acc0 + rng.normal(0, 0.2, 3)])
        bank.filter_step(Tm, Tn, base, z)
        for i in range(6):
            others = base * Tm
            others[i] = 0.0
            others_n = base * Tn
            others_n[i] = 0.0
            F = np.zeros((7, 7))
            F[:3, :3] = np.eye(3)
            F[:3, 6] = dt * Jinv @ Bt[:, i] * Tm[i]
            F[3:6, 6] = Bf[:, i] * Tn[i] / P.mass
            F[6, 6] = 1.0
            b = np.concatenate([dt * Jinv @ Bt @ others, Bf @ others_n / P.mass, [0.0]])
            x_pred = F @ xs[i] + b
            P_pred = G.S * F @ Ps[i] @ F.T + Q
            S_in = H @ P_pred @ H.T + R
            K = P_pred @ H.T @ np.linalg.inv(S_in)
            xs[i] = x_pred + K @ (z - H @ x_pred)
            Ps[i] = (np.eye(7) - K @ H) @ P_pred  # textbook short form
        X = np.array(xs)
        PP = np.array(Ps)
        assert np.max(np.abs(X - bank.x)) < 1e-12 * max(1.0, np.abs(X).max())
        assert np.max(np.abs(PP - bank.P)) < 1e-12 * np.abs(PP).max()


def test_bank_equals_per_filter_loop():
    """The compiled filter step of all filters equals one textbook EKF per filter (full
    matrices, LU solves) to 1e-12: state, covariance, νᵀS⁻¹ν and log-likelihood."""
    P = hex_params(drag_angular=(0.01, 0.01, 0.03))
    G = EKFBankGains(q_thrust_rel=0.02, q_gain=1e-6)
    dt = 0.002
    bank = EKFBank(P, G, dt)
    refs = [SingleRotorEKF(bank.model, i, G) for i in range(6)]
    rng = np.random.default_rng(1)
    om0, acc0 = np.array([0.3, -0.2, 0.5]), np.array([0.1, 0.0, 9.8])
    bank.start(om0, acc0)
    for r in refs:
        r.init(om0, acc0)
    lag = MotorLag(P.motor_tau, dt)
    for k in range(300):
        Tm, Tn = lag.advance(_random_inputs(P, rng, k))
        base = np.ones(6)
        if k > 100:  # re-based models after an accepted fault on rotor 3
            base[2] = 0.7
        z = np.concatenate([om0 + rng.normal(0, 0.05, 3), acc0 + rng.normal(0, 0.3, 3)])
        a_drag = rng.normal(0, 0.01, 3)
        bank.filter_step(Tm, Tn, base, z, a_drag)
        for r in refs:
            r.step(Tm, Tn, base, z, a_drag)
        X = np.array([r.x for r in refs])
        PP = np.array([r.P for r in refs])
        nis = np.array([r.nis for r in refs])
        ll = np.array([r.loglik for r in refs])
        assert np.max(np.abs(X - bank.x)) < 1e-12 * max(1.0, np.abs(X).max()), k
        assert np.max(np.abs(PP - bank.P)) < 1e-12 * np.abs(PP).max(), k
        assert np.max(np.abs(nis - bank.nis)) < 1e-12 * max(1.0, np.abs(nis).max()), k
        assert np.max(np.abs(ll - bank.loglik)) < 1e-12 * max(1.0, np.abs(ll).max()), k
    # and Γ̄ really has column i zeroed (seed 001 eq. 16)
    Gam = input_matrix(bank.model, 4, Tm, Tn, np.ones(6))
    assert np.all(Gam[:, 4] == 0.0) and np.all(Gam[6] == 0.0)


def test_joseph_covariance_stays_symmetric_positive_definite():
    P = hex_params()
    bank = EKFBank(P, EKFBankGains(S=1.08), 0.002)
    fly(P, bank, step_gain(2, 0.7, 0.1), 1.0)
    assert np.array_equal(bank.P, bank.P.transpose(0, 2, 1))
    assert np.linalg.eigvalsh(bank.P).min() > 0.0


# ----------------------------------------------------------------------------------------------
# Diagnosis on the analytic hex
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", [0, 1])
def test_no_fault_no_alarm_for_six_seconds(seed):
    P = hex_params()
    bank = EKFBank(P, EKFBankGains(), 0.002)
    log = fly(P, bank, lambda t: np.ones(6), 6.0, seed=seed, record=True)
    assert bank.events == []
    assert np.all(log["cls"] == 0)
    late = log["t"] > 0.3
    # estimates sit at 1 within well under the 0.15 environmental band
    assert np.abs(log["est"][late] - 1.0).max() < 0.02
    assert bank.isolated == -1


def test_thirty_percent_loss_on_rotor3_isolates_rotor3_only():
    P = hex_params()
    bank = EKFBank(P, EKFBankGains(), 0.002)
    log = fly(P, bank, step_gain(2, 0.7, 0.1), 0.8, record=True)
    assert [e[1].split(":")[0] for e in bank.events] == ["rotor3"]
    t_detect = bank.events[0][0]
    assert 0.1 < t_detect < 0.35  # detected 0.16 s after the step with the defaults
    cls = log["cls"]
    assert np.all(cls[:, [0, 1, 3, 4, 5]] == 0)  # the others never flicker
    assert cls[-1, 2] == 1
    assert abs(bank.est_gain[2] - 0.7) < 0.05
    assert np.abs(bank.est_gain[[0, 1, 3, 4, 5]] - 1.0).max() < 0.05
    diag = bank._diagnosis()
    assert diag.isolated == 2 and diag.fault_class[2] == 1


def test_two_faults_rotor3_step_and_rotor6_ramp_are_both_isolated():
    """Seed 001 Fig. 7: rotor 3 to 74 % at 0.1 s, rotor 6 drifting to 68 % from 0.25 s."""

    def gains(t):
        g = np.ones(6)
        if t >= 0.1:
            g[2] = 0.74
        if t >= 0.25:  # ramp over 0.25 s (the paper does not give the rate)
            g[5] = 1.0 - 0.32 * min(1.0, (t - 0.25) / 0.25)
        return g

    P = hex_params()
    bank = EKFBank(P, EKFBankGains(), 0.002)
    log = fly(P, bank, gains, 1.0, record=True)
    names = [e[1].split(":")[0] for e in bank.events]
    assert names == ["rotor3", "rotor6"]
    assert np.all(log["cls"][:, [0, 1, 3, 4]] == 0)
    assert list(bank.fault_class) == [0, 0, 1, 0, 0, 1]
    assert abs(bank.est_gain[2] - 0.74) < 0.05
    assert abs(bank.est_gain[5] - 0.68) < 0.05
    assert np.abs(bank.est_gain[[0, 1, 3, 4]] - 1.0).max() < 0.05


def test_failure_class_and_hysteresis():
    P = hex_params()
    bank = EKFBank(P, EKFBankGains(), 0.002)
    log = fly(P, bank, step_gain(4, 0.0, 0.1), 0.6, record=True)
    assert [e[1].split(",")[0] for e in bank.events] == ["rotor5: failure"]
    assert bank.fault_class[4] == 2 and bank.est_gain[4] < 0.1
    # once set, the class does not flicker although ĝ5 is noisy around 0
    k0 = np.flatnonzero(log["cls"][:, 4] == 2)[0]
    assert np.all(log["cls"][k0:, 4] == 2)


def _time_to_band(S: float, band: float = 0.05):
    P = hex_params()
    bank = EKFBank(P, EKFBankGains(S=S, g0=0.0), 0.002)
    log = fly(P, bank, lambda t: np.ones(6), 0.6, record=True)
    err = np.abs(log["raw"] - 1.0).max(axis=1)
    outside = np.flatnonzero(err >= band)
    t_in = log["t"][outside[-1] + 1] if outside[-1] + 1 < len(err) else math.inf
    spread = (log["raw"][log["t"] > 0.45] - 1.0).std(axis=0).mean()
    return t_in - bank.gains.t_start, spread


def test_larger_fading_factor_converges_faster_but_noisier():
    """Seed 001 Fig. 5: S = 1.0 slow (> 0.2 s), 1.04 ≈ 0.14 s, 1.08 ≈ 0.11 s but noisier."""
    t10, _ = _time_to_band(1.0)
    t104, n104 = _time_to_band(1.04)
    t108, n108 = _time_to_band(1.08)
    assert t10 > t104 > t108
    assert t10 > 0.2
    assert 0.08 < t104 < 0.25
    assert n108 > n104


def test_log_space_statistics_do_not_underflow_over_long_runs():
    P = hex_params()
    G = EKFBankGains()
    bank = EKFBank(P, G, 0.002)
    plant = AnalyticPlant(P, gain_fn=step_gain(2, 0.7, 0.5), seed=4)
    ctrl = HoverPD(P)
    u = np.array(P.hover_ctrl)
    meas = plant.meas
    # what a bank multiplying (normalised) likelihoods would hold: μ ← μ L / Σ μ L
    naive = np.full(6, 1.0 / 6)
    lam = math.exp(-0.002 / G.loglik_tau)
    for k in range(5000):  # 10 s
        bank.step(k * 0.002, meas, u)
        if k * 0.002 >= G.t_start:
            naive = naive * np.exp(bank.loglik - bank.loglik.max())
            naive /= naive.sum()
        u = ctrl(meas)
        meas = plant.step(u)
    # the product underflowed to exact zeros during the fault transient and can never recover,
    # although after re-basing the healthy filters explain the data as well as rotor 3's
    assert np.count_nonzero(naive == 0.0) >= 1
    L = bank.accumulated_loglik
    assert np.all(np.isfinite(L))
    assert L.min() >= G.loglik_floor / (1.0 - lam) - 1e-9
    p = bank.probabilities()
    assert np.all(np.isfinite(p)) and abs(p.sum() - 1.0) < 1e-12 and p.min() > 0.0
    assert list(bank.fault_class) == [0, 0, 1, 0, 0, 0]


def test_bank_is_generic_pixhawk_quad_rotor2_loss():
    P = quad_params()
    bank = EKFBank(P, EKFBankGains(), 0.002)
    fly(P, bank, step_gain(1, 0.7, 0.1, nu=4), 0.8)
    assert [e[1].split(":")[0] for e in bank.events] == ["rotor2"]
    assert abs(bank.est_gain[1] - 0.7) < 0.05
    assert list(bank.fault_class) == [0, 1, 0, 0]


def test_diagnosis_is_nominal_before_start_and_events_format():
    P = hex_params()
    bank = EKFBank(P, EKFBankGains(), 0.002)
    meas = Measurement(acc_b=np.array([0.0, 0.0, 9.81]))
    d = bank.step(0.0, meas, np.array(P.hover_ctrl))
    assert np.all(d.est_gain == 1.0) and np.all(d.fault_class == 0) and d.isolated == -1
    assert len(bank.telemetry) == len(bank.telemetry_names) == 18
    bank2 = EKFBank(P, EKFBankGains(), 0.002)
    fly(P, bank2, step_gain(2, 0.7, 0.1), 0.5)
    t, text = bank2.events[0]
    assert text.startswith("rotor3: gain fault, β̂=0.") and isinstance(t, float)
    bank2.reset()
    assert bank2.events == [] and np.all(bank2.fault_class == 0)


def test_gains_validation():
    with pytest.raises(ValueError, match=r"observer.gains.S.*\[1, 2\]"):
        EKFBankGains(S=0.9)
    with pytest.raises(ValueError, match="beta_gain < beta_fail"):
        EKFBankGains(beta_gain=0.5, beta_fail=0.4)
    with pytest.raises(ValueError, match="unknown key"):
        EKFBankGains.from_dict({"S": 1.04, "Q": 1})
    assert EKFBankGains.from_dict({"r_acc": [1e-3, 1e-3, 1e-3]}).r_acc == (1e-3, 1e-3, 1e-3)
    with pytest.raises(ValueError, match="dt must be > 0"):
        EKFBank(hex_params(), EKFBankGains(), 0.0)


# ----------------------------------------------------------------------------------------------
# Additions (seed 001 issue 5): R from the sensor model, observability gate
# ----------------------------------------------------------------------------------------------


def test_measurement_noise_from_the_sensor_model():
    from controllers.observers.ekf_bank import (
        R_ACC_DEFAULT,
        R_ACC_FLOOR,
        R_OMEGA_DEFAULT,
        R_OMEGA_FLOOR,
    )

    g = EKFBankGains()
    assert g.r_omega is None and g.measurement_variances() == (R_OMEGA_DEFAULT, R_ACC_DEFAULT)
    f = g.with_sensor_noise((0.003, 0.003, 0.004), (0.03, 0.03, 0.03))
    assert f.r_omega == pytest.approx((9e-6, 9e-6, 1.6e-5)) and f.r_acc == pytest.approx(
        (9e-4,) * 3)
    # a sensor slower than the bank repeats its sample: R inflated by the hold factor
    h = g.with_sensor_noise((0.003,) * 3, (0.03,) * 3, gyro_hold=2.0, acc_hold=4.0)
    assert h.r_omega == pytest.approx((1.8e-5,) * 3) and h.r_acc == pytest.approx((3.6e-3,) * 3)
    # noise-free sensors: the model-mismatch floor
    z = g.with_sensor_noise((0.0,) * 3, (0.0,) * 3)
    assert z.r_omega == (R_OMEGA_FLOOR,) * 3 and z.r_acc == (R_ACC_FLOOR,) * 3
    # explicit values are kept
    e = EKFBankGains(r_omega=(1e-4,) * 3).with_sensor_noise((0.003,) * 3, (0.03,) * 3)
    assert e.r_omega == (1e-4,) * 3 and e.r_acc == pytest.approx((9e-4,) * 3)
    with pytest.raises(ValueError, match="r_omega/r_acc"):
        EKFBankGains(r_acc=(0.0, 1e-3, 1e-3))


def _decide(bank, t, g_raw, nis, nis_logdet, observable=None):
    """One decision step of the bank's law (``ekf_bank._decide``, what ``step`` runs after the
    filters) on given filter outputs; returns the committed class changes (rotor, old, new)."""
    S, nu = bank.kernel_S, bank.nu
    bank.x[:, 6] = g_raw
    bank.nis[:] = nis
    bank._nis_logdet[:] = nis_logdet
    S[eb.W_OBS:eb.W_OBS + nu] = True if observable is None else observable
    n0 = len(bank.events)
    eb._decide(bank.kernel_P, S, nu, t, observable is not None)
    eb._outputs(bank.kernel_P, S, nu, bank._diag, bank._tel)  # as step ends
    rec = S[eb.S_EV:eb.S_EV + eb.EV_REC * int(S[eb.S_EV_N])].reshape(-1, eb.EV_REC)
    changes = [(int(r[1]), int(r[2]), int(r[3])) for r in rec]
    bank._drain_events()
    assert len(bank.events) == n0 + len(changes)
    return changes


def test_decision_window_classes_hysteresis_confirmation_isolation():
    """The decision on synthetic filter outputs (nis = 6: consistent, δ² = 10.24), defaults:
    no trust before a full window; β̂ bands 0.15 ± 0.03 and 0.9 ± 0.03; a class is committed
    confirm_time after it is first seen; among healthy rotors past the threshold only the one of
    largest log-likelihood goes up, one per step; re-basing of the others; isolated."""
    G = EKFBankGains()
    dt = 0.002
    bank = EKFBank(hex_params(), G, dt)
    N = bank.n_window
    assert N == 20
    nis = np.full(6, 6.0)
    dev = np.full(6, 10.0)
    dev[2] = 5.0  # rotor 3's filter explains the data best (isolation gate)
    k = 0

    def run(g_raw, n, dev=dev, nis=nis):
        nonlocal k
        out = []
        for _ in range(n):
            out += [(k * dt, c) for c in _decide(bank, k * dt, g_raw, nis, dev + nis)]
            k += 1
        return out

    g = np.ones(6)
    g[2] = 0.5
    assert run(g, N - 1) == [] and bank.trusted[2] == 1.0  # window not yet full: not trusted
    assert run(g, 1) == [] and bank.trusted[2] == 0.5  # full: trusted (target now pending)
    bank.reset()
    k = 0
    g[2] = 0.83  # β̂ = 0.17: inside the band below 0.15 + h, stays healthy
    assert run(g, 100) == [] and bank.trusted[2] == 0.83
    g[2] = 0.80  # β̂ = 0.20: a gain fault, committed confirm_time after it is first seen
    t_seen = k * dt
    ch = run(g, 20)
    assert [c for _, c in ch] == [(2, 0, 1)]
    assert ch[0][0] - t_seen == pytest.approx(G.confirm_time, abs=1e-9)
    assert bank.events[-1][1] == "rotor3: gain fault, β̂=0.20"
    # re-basing: the others assume rotor 3 at its estimate, their own gain restarts from their
    # trusted value with the initial variance
    assert bank.base[2] == 0.8 and np.all(bank.base[[0, 1, 3, 4, 5]] == 1.0)
    assert np.all(bank.P[[0, 1, 3, 4, 5], 6, :6] == 0.0)
    assert np.all(bank.P[[0, 1, 3, 4, 5], 6, 6] == G.p0_gain) and bank.isolated == 2
    g[2] = 0.87  # β̂ = 0.13: inside the band above 0.15 − h, stays a gain fault
    assert run(g, 50) == []
    g[2] = 0.05  # β̂ = 0.95 ≥ 0.9 + h: failure
    assert [c for _, c in run(g, 20)] == [(2, 1, 2)] and bank.fault_class[2] == 2
    g[2] = 0.12  # β̂ = 0.88 ≥ 0.9 − h: stays a failure
    assert run(g, 50) == []
    g[2] = 0.16  # β̂ = 0.84 < 0.9 − h: back to a gain fault
    assert [c for _, c in run(g, 20)] == [(2, 2, 1)]
    g[2] = 0.95  # β̂ = 0.05 < 0.15 − h: healthy again
    assert [c for _, c in run(g, 20)] == [(2, 1, 0)] and bank.isolated == -1

    # isolation: rotors 2 and 5 both past the threshold; 5's filter explains the data best
    bank.reset()
    k = 0
    g = np.ones(6)
    g[[1, 4]] = 0.7
    d = np.full(6, 10.0)
    d[4] = 5.0  # smaller deviance = larger accumulated log-likelihood
    d[1] = 7.0
    ch = run(g, 40, dev=d)
    # rotor 5 first; rotor 2 is held healthy while it is not the best explanation, then, as the
    # best of the remaining healthy rotors, accepted in turn (sequential acceptance): its target
    # is first seen only after 5's acceptance, so it is committed a confirm time later
    assert [c for _, c in ch] == [(4, 0, 1), (1, 0, 1)]
    assert ch[1][0] - ch[0][0] >= G.confirm_time - 1e-9
    assert list(bank.fault_class) == [0, 1, 0, 0, 1, 0]
    assert bank.isolated == 1  # equal β̂: the first of the largest


def test_unexcited_rotor_is_neither_trusted_nor_declared():
    """A rotor commanded to (near) zero thrust has an unobservable gain: the gate keeps its
    trusted estimate and class, however far its filter state drifts."""
    G = EKFBankGains()
    P = hex_params()
    bank = EKFBank(P, G, 0.002)
    nis = np.full(6, 6.0)
    g_raw = np.ones(6)
    g_raw[1] = 0.5  # filter 2's state has drifted (its variance grew while unexcited)
    dev = np.full(6, 10.0)
    dev[1] = 0.0  # ... and it explains the data best
    obs = np.ones(6, dtype=bool)
    obs[1] = False
    for k in range(200):
        assert _decide(bank, k * 0.002, g_raw, nis, dev + nis, obs) == []
    assert bank.trusted[1] == 1.0 and bank.fault_class[1] == 0
    changes = [c for k in range(200, 260)
               for c in _decide(bank, k * 0.002, g_raw, nis, dev + nis, np.ones(6, dtype=bool))]
    assert changes == [(1, 0, 1)]  # once excited (and consistent) it may be declared

    # the bank's gate: thrust below min_excitation × hover for any time ⇒ not observable;
    # back above it, observable again only after a whole window
    bank = EKFBank(P, G, 0.002)
    kP = bank.kernel_P
    thrust_min = kP[eb.P_THRUST_MIN:eb.P_THRUST_MIN + 6]
    assert np.allclose(thrust_min, G.min_excitation * np.asarray(P.hover_ctrl))
    since, out = bank._excited_since, np.zeros(6, dtype=bool)

    def gate(t, T):
        observable_into(t, T, thrust_min, since, G.window, out)
        return out.copy()

    T = np.array(P.hover_ctrl, dtype=float)
    assert gate(0.0, T).all()
    T[3] = 0.1 * P.hover_ctrl[3]
    assert list(gate(0.01, T)) == [True, True, True, False, True, True]
    T[3] = P.hover_ctrl[3]
    assert not gate(0.02, T)[3]
    assert gate(0.02 + G.window, T)[3]
