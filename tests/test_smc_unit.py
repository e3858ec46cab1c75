"""Unit tests of the sliding-mode controllers on analytic plants (no MuJoCo simulation).

Double integrators and a single-axis attitude model check the per-channel laws (the compiled
functions of ``controllers/smc.py``, called directly on a channel's block) against the papers'
Lyapunov and finite-time claims; a full 6-DoF rigid body (SPEC §1 equations, thrust and body
torques as inputs, rotor/channel saturation and first-order motor lag) checks that every
controller flies both airframes through its ``compute`` (the same compiled ``step`` the
simulation's compiled callback runs).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from controllers import ftsmc as ftsmc_law
from controllers.ftsmc import FTSMC, FTSMCGains
from controllers.nftsmc import NFTSMC, NFTSMCGains
from controllers.rbf_smc import RBFSMC, RBFSMCGains
from controllers.rgftsmc import RGFTSMC, RGFTSMCGains
from controllers.smc import (
    CH_K3,
    CH_K4,
    CH_N,
    CH_POWER,
    K_CH,
    K_CTH,
    NonsingularTerminalChannel,
    SlidingChannel,
    channel_law,
    channel_surface,
    exponential_reaching_time,
    ftsmc_reaching_time,
    gftsm_settling_time,
    nonsingular_gains,
    nonsingular_power,
    nt_law,
    nt_surface,
    sat,
    sgn,
    signed_pow,
    switch,
    switching_code,
    theta,
    thrust_and_attitude,
)
from uav_mj.control.controller import ControllerContext
from uav_mj.errors import ConfigError
from uav_mj.params import NominalParams
from uav_mj.rotations import quat_to_rpy
from uav_mj.types import Diagnosis, FaultBounds, Measurement, ReferenceSample

pytestmark = pytest.mark.unit

G = 9.81


# ------------------------------------------------------------------------------------ helpers


def _ro(a) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


def make_params(airframe: str) -> NominalParams:
    """NominalParams built with the dataclass constructor (no MuJoCo model).

    ``"pixhawk"``: seed 002 / SPEC §2.1 (0.625 kg, plus mixer, 0–5 N rotors, 0.03 s motor lag
    and the drag numbers of ``models/pixhawk_quad``). ``"wrench"``: seed 000 Table 1 / SPEC §2.3
    (2 kg, four channel actuators with the 2 ms lag, 0–100 N and ±100 N·m of
    ``models/wrench_quad``). Seed 000 gives no limits; its Table 2 attitude gains (k = 60,
    δ = 15 on I = 1.25 kg·m²) need about 100 N·m per axis for the 1 m step (with ±30 N·m they
    tumble).
    """
    if airframe == "pixhawk":
        L, c = 0.1275, 2.091e-8 / 2.103e-6
        B4 = [[1, 1, 1, 1], [0, L, 0, -L], [-L, 0, L, 0], [c, -c, c, -c]]
        pos = [[L, 0, 0], [0, L, 0], [-L, 0, 0], [0, -L, 0]]
        return NominalParams(
            airframe="pixhawk_quad", kind="rotor", mass=0.625, gravity=G,
            inertia=_ro(np.diag([2.3e-3, 2.4e-3, 2.6e-3])),
            actuator_names=("rotor1", "rotor2", "rotor3", "rotor4"),
            B6=_ro(np.vstack([np.zeros((2, 4)), B4])), B4=_ro(B4),
            ctrl_min=_ro(np.zeros(4)), ctrl_max=_ro(np.full(4, 5.0)),
            motor_tau=_ro(np.full(4, 0.03)), rotor_pos_b=_ro(pos),
            rotor_axis_b=_ro(np.tile([0.0, 0.0, 1.0], (4, 1))),
            torque_ratio=_ro([c, -c, c, -c]), drag_linear=_ro(np.zeros(3)),
            drag_quadratic=_ro([0.00735, 0.00735, 0.01225]), drag_angular=_ro(np.full(3, 2e-4)),
            hover_ctrl=_ro(np.full(4, 0.625 * G / 4)), dt_physics=0.001,
        )
    if airframe == "wrench":
        return NominalParams(
            airframe="wrench_quad", kind="wrench", mass=2.0, gravity=G,
            inertia=_ro(np.diag([1.25, 1.25, 2.5])),
            actuator_names=("thrust", "torque_x", "torque_y", "torque_z"),
            B6=_ro(np.vstack([np.zeros((2, 4)), np.eye(4)])), B4=_ro(np.eye(4)),
            ctrl_min=_ro([0.0, -100.0, -100.0, -100.0]),
            ctrl_max=_ro([100.0, 100.0, 100.0, 100.0]),
            motor_tau=_ro(np.full(4, 0.002)), rotor_pos_b=_ro(np.zeros((4, 3))),
            rotor_axis_b=_ro(np.zeros((4, 3))), torque_ratio=_ro(np.zeros(4)),
            # seed 000 Table 1: K1,2,3 = 0.010 N·s/m; K4,5 l = 0.012·0.2, K6 = 0.012
            drag_linear=_ro(np.full(3, 0.01)), drag_quadratic=_ro(np.zeros(3)),
            drag_angular=_ro([0.0024, 0.0024, 0.012]),
            hover_ctrl=_ro([2.0 * G, 0.0, 0.0, 0.0]), dt_physics=0.001,
        )
    raise ValueError(airframe)


class RigidBody:
    """6-DoF rigid body (SPEC §1): ``m v̇ = R [0,0,Fz] − m g e_z + drag + d_F``,
    ``I ω̇ = τ − ω × I ω − K_ω ω + d_τ``, quaternion kinematics; RK4 with the input held.

    The commanded wrench goes through the actuators as the simulation would: ``u = B4⁻¹ w``,
    clipped to the control range, first-order lag ``motor_tau``, then ``w_act = B4 u``. Drag is
    applied in body axes as ``models/pixhawk_quad`` says (linear + quadratic). ``disturbance(t)``
    returns (force_w (3,), torque_b (3,)); ``fault(t)`` returns (gain (nu,), bias (nu,)) applied
    to the actuator outputs as seed 000 eq. 1 (``u (1 − ρ) + f``). Written with floats: a numpy
    RK4 costs ~180 µs/step.
    """

    def __init__(self, params: NominalParams, dt: float = 1e-3, disturbance=None, fault=None):
        self.P = params
        self.dt = dt
        self.m = params.mass
        self.I = tuple(np.diag(params.inertia).tolist())
        self.B4 = np.array(params.B4)
        self.B4inv = np.linalg.pinv(self.B4)
        tau = np.array(params.motor_tau)
        self.lag = np.where(tau > 0, np.exp(-dt / np.maximum(tau, 1e-12)), 0.0)
        self.kl = tuple(params.drag_linear.tolist())
        self.kq = tuple(params.drag_quadratic.tolist())
        self.kw = tuple(params.drag_angular.tolist())
        self.dist = disturbance
        self.fault = fault
        # state: x y z vx vy vz qw qx qy qz wx wy wz
        self.x = [0.0] * 13
        self.x[6] = 1.0
        self.u_act = np.array(params.hover_ctrl, dtype=float)
        self.t = 0.0
        self.applied = np.zeros(4)

    @property
    def pos(self) -> np.ndarray:
        return np.array(self.x[0:3])

    def _f(self, x, wr, dF, dT):
        _, _, _, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz = x
        r00 = 1 - 2 * (qy * qy + qz * qz)
        r01 = 2 * (qx * qy - qw * qz)
        r02 = 2 * (qx * qz + qw * qy)
        r10 = 2 * (qx * qy + qw * qz)
        r11 = 1 - 2 * (qx * qx + qz * qz)
        r12 = 2 * (qy * qz - qw * qx)
        r20 = 2 * (qx * qz - qw * qy)
        r21 = 2 * (qy * qz + qw * qx)
        r22 = 1 - 2 * (qx * qx + qy * qy)
        ub = r00 * vx + r10 * vy + r20 * vz
        vb = r01 * vx + r11 * vy + r21 * vz
        wb = r02 * vx + r12 * vy + r22 * vz
        kl, kq = self.kl, self.kq
        fx = -kl[0] * ub - kq[0] * abs(ub) * ub
        fy = -kl[1] * vb - kq[1] * abs(vb) * vb
        fz = -kl[2] * wb - kq[2] * abs(wb) * wb + wr[0]
        m = self.m
        ax = (r00 * fx + r01 * fy + r02 * fz + dF[0]) / m
        ay = (r10 * fx + r11 * fy + r12 * fz + dF[1]) / m
        az = (r20 * fx + r21 * fy + r22 * fz + dF[2]) / m - self.P.gravity
        Ix, Iy, Iz = self.I
        kw = self.kw
        dwx = (wr[1] - (Iz - Iy) * wy * wz - kw[0] * wx + dT[0]) / Ix
        dwy = (wr[2] - (Ix - Iz) * wz * wx - kw[1] * wy + dT[1]) / Iy
        dwz = (wr[3] - (Iy - Ix) * wx * wy - kw[2] * wz + dT[2]) / Iz
        dqw = 0.5 * (-qx * wx - qy * wy - qz * wz)
        dqx = 0.5 * (qw * wx + qy * wz - qz * wy)
        dqy = 0.5 * (qw * wy - qx * wz + qz * wx)
        dqz = 0.5 * (qw * wz + qx * wy - qy * wx)
        return (vx, vy, vz, ax, ay, az, dqw, dqx, dqy, dqz, dwx, dwy, dwz)

    def step(self, wrench_cmd: np.ndarray) -> None:
        dt = self.dt
        u = np.clip(self.B4inv @ wrench_cmd, self.P.ctrl_min, self.P.ctrl_max)
        self.u_act = self.lag * self.u_act + (1.0 - self.lag) * u
        u_out = self.u_act
        if self.fault is not None:
            gain, bias = self.fault(self.t)
            u_out = u_out * gain + bias
        self.applied = self.B4 @ u_out
        wr = self.applied.tolist()
        dF, dT = ((0.0,) * 3, (0.0,) * 3) if self.dist is None else self.dist(self.t)
        x = self.x
        k1 = self._f(x, wr, dF, dT)
        k2 = self._f([a + 0.5 * dt * b for a, b in zip(x, k1, strict=True)], wr, dF, dT)
        k3 = self._f([a + 0.5 * dt * b for a, b in zip(x, k2, strict=True)], wr, dF, dT)
        k4 = self._f([a + dt * b for a, b in zip(x, k3, strict=True)], wr, dF, dT)
        x = [a + dt / 6 * (b + 2 * c + 2 * d + e)
             for a, b, c, d, e in zip(x, k1, k2, k3, k4, strict=True)]
        n = math.sqrt(x[6] ** 2 + x[7] ** 2 + x[8] ** 2 + x[9] ** 2)
        x[6:10] = [v / n for v in x[6:10]]
        self.x = x
        self.t += dt

    def measure(self, meas: Measurement) -> Measurement:
        x = self.x
        meas.t = self.t
        meas.pos_w[:] = x[0:3]
        meas.vel_w[:] = x[3:6]
        meas.quat_wxyz[:] = x[6:10]
        meas.euler_rpy[:] = quat_to_rpy(meas.quat_wxyz)
        meas.omega_b[:] = x[10:13]
        return meas


def step_reference(t: float, ref: ReferenceSample) -> ReferenceSample:
    """SPEC §6 S002-step: x = y = z = 1 m, ψ_d = 0.3 rad from t = 0."""
    ref.pos_w[:] = (1.0, 1.0, 1.0)
    ref.yaw = 0.3
    return ref


def fly(ctrl, params: NominalParams, T: float, dt: float = 1e-3, reference=step_reference,
        disturbance=None, fault=None):
    """Closed loop at 1 kHz (control = physics step). Returns a dict of logged arrays."""
    body = RigidBody(params, dt, disturbance, fault)
    meas, ref = Measurement(), ReferenceSample()
    n = round(T / dt)
    log = {k: np.zeros((n, 3)) for k in ("pos", "rpy", "rpy_d")}
    log["wrench"] = np.zeros((n, 4))
    log["applied"] = np.zeros((n, 4))
    log["tel"] = np.zeros((n, len(ctrl.telemetry_names)))
    ctrl.reset()
    for i in range(n):
        t = i * dt
        body.measure(meas)
        reference(t, ref)
        w = ctrl.compute(t, meas, ref, None)
        body.step(w)
        log["pos"][i] = body.x[0:3]
        log["rpy"][i] = meas.euler_rpy
        log["rpy_d"][i] = ctrl.desired_rpy
        log["wrench"][i] = w
        log["applied"][i] = body.applied
        log["tel"][i] = ctrl.telemetry
    log["t"] = np.arange(n) * dt
    return log


def ctx_for(params: NominalParams, **kw) -> ControllerContext:
    return ControllerContext(params=params, dt=1e-3, **kw)


#: RGFTSMC gains for the Pixhawk quad. Table 2's attitude gains (δ = 15, σ = 13, k = 60) were
#: set for I = 1.25 kg·m² without actuator limits; on the 2.4e-3 kg·m² quad with 0.6375 N·m and
#: a 0.03 s motor lag they saturate and tumble. Position gains stay at Table 2.
RG_PIXHAWK = RGFTSMCGains(delta_att=8.0, sigma_att=6.0, k_att=15.0)


def law_of(ch: SlidingChannel):
    """The compiled law (``channel_law``, or ``nt_law`` for an NFTSM channel) on the block of
    ``ch``'s constants: ``law(e, ė, ẍ_d, f, b, D, ρ, F) -> (u, s)``."""
    P = ch.block()
    fn = nt_law if isinstance(ch, NonsingularTerminalChannel) else channel_law

    def law(e, de, acc_d=0.0, f=0.0, b=1.0, D=0.0, rho=0.0, F=0.0):
        return fn(P, 0, float(e), float(de), float(acc_d), float(f), float(b), float(D),
                  float(rho), float(F))

    return law


def surface_of(ch: SlidingChannel):
    """The compiled surface of ``ch``: ``surface(e, ė) -> (s, surface-derivative term)``."""
    P = ch.block()
    fn = nt_surface if isinstance(ch, NonsingularTerminalChannel) else channel_surface
    return lambda e, de: fn(P, 0, float(e), float(de))


def switching_fn(name: str, width: float = 0.0):
    """``w(s)``: the compiled switching function the laws call for ``name`` and ``width``."""
    code, w = switching_code(name, width)
    return lambda s: switch(code, w, float(s))


def rk4(f, x, t, h):
    k1 = f(t, x)
    k2 = f(t + h / 2, [a + h / 2 * b for a, b in zip(x, k1, strict=True)])
    k3 = f(t + h / 2, [a + h / 2 * b for a, b in zip(x, k2, strict=True)])
    k4 = f(t + h, [a + h * b for a, b in zip(x, k3, strict=True)])
    return [a + h / 6 * (b + 2 * c + 2 * d + e) for a, b, c, d, e in zip(x, k1, k2, k3, k4,
                                                                       strict=True)]


# ---------------------------------------------------------------------------- tests
# --- switching functions


def test_theta_is_odd_bounded_continuous_and_tends_to_sgn():
    s = np.linspace(-3.0, 3.0, 60001)
    for tau in (0.015, 0.2, 1.0):
        v = np.array([theta(x, tau) for x in s])
        assert all(theta(-x, tau) == -theta(x, tau) for x in s)  # odd, exactly
        assert np.all(np.abs(v) < 1.0)
        # continuous: Lipschitz with constant 1/τ, so neighbouring samples differ by ≤ ds/τ
        assert np.abs(np.diff(v)).max() <= (s[1] - s[0]) / tau * (1 + 1e-9)
        assert np.all(np.sign(v) == np.sign(s))
    for x in (-0.5, -1e-3, 1e-3, 0.5):
        errs = [abs(theta(x, tau) - sgn(x)) for tau in (1e-2, 1e-4, 1e-6, 1e-9)]
        assert errs == sorted(errs, reverse=True) and errs[-1] < 1e-5
    assert theta(0.0, 0.015) == 0.0


def test_sat_and_switching_by_name():
    assert sat(0.05, 0.1) == pytest.approx(0.5)
    assert sat(-3.0, 0.1) == -1.0 and sat(3.0, 0.1) == 1.0
    assert switching_fn("sgn")(-2.0) == -1.0 and switching_fn("sgn")(0.0) == 0.0
    assert switching_fn("sat", 0.2)(0.1) == pytest.approx(0.5)
    assert switching_fn("sat", 0.2)(-0.3) == -1.0
    assert switching_fn("theta", 0.015)(0.015) == pytest.approx(0.5)
    # the laws' sat multiplies by the stored 1/δ: the same function as s/δ to the last bit or so
    for x in np.linspace(-0.3, 0.3, 61):
        assert switching_fn("sat", 0.2)(x) == pytest.approx(sat(x, 0.2), rel=1e-15, abs=1e-300)


@pytest.mark.parametrize("name", ["tanh", "Theta", ""])
def test_bad_switching_name_raises_config_error(name):
    with pytest.raises(ConfigError, match=repr(name)):
        switching_code(name, 0.1)
    P = make_params("pixhawk")
    with pytest.raises(ConfigError, match=repr(name)):
        FTSMC(ctx_for(P), FTSMCGains(switching=name))
    with pytest.raises(ConfigError, match=repr(name)):
        RGFTSMC(ctx_for(P), RGFTSMCGains(switching=name))
    with pytest.raises(ConfigError, match=repr(name)):
        NFTSMC(ctx_for(P), NFTSMCGains(switching=name))


def test_switching_width_must_be_positive():
    with pytest.raises(ConfigError, match="width > 0"):
        switching_code("sat", 0.0)
    with pytest.raises(ConfigError, match="width > 0"):
        switching_code("theta", float("inf"))
    with pytest.raises(ConfigError, match="width > 0"):
        RGFTSMC(ctx_for(make_params("wrench")), RGFTSMCGains(tau=-1.0))


def test_bad_gains_raise_config_error():
    P = make_params("pixhawk")
    with pytest.raises(ConfigError, match="p/q"):
        FTSMC(ctx_for(P), FTSMCGains(p_att=3, q_att=3))
    with pytest.raises(ConfigError, match="0 < n < m"):
        RGFTSMC(ctx_for(P), RGFTSMCGains(m_pos=13, n_pos=15))
    with pytest.raises(ConfigError, match="gamma2"):
        NFTSMC(ctx_for(P), NFTSMCGains(gamma1_pos=1.4, gamma2_pos=1.5))
    with pytest.raises(ConfigError, match="k1_att"):
        FTSMC(ctx_for(P), FTSMCGains(k1_att=(1.0, -1.0, 1.0)))
    with pytest.raises(ConfigError, match="3 numbers"):
        RBFSMC(ctx_for(P), RBFSMCGains(c_pos=(1.0, 2.0)))
    with pytest.raises(ConfigError, match="oracle"):
        RGFTSMC(ctx_for(P, knowledge="oracle"))


# --- non-singular switch h(e), seed 002 eqs. 26–27


@pytest.mark.parametrize("a, eps", [(3 / 5, 0.05), (5 / 7, 0.01), (13 / 15, 1e-3)])
def test_h_is_continuous_and_c1_at_eps(a, eps):
    k3, k4 = nonsingular_gains(a, eps)

    def h(e):
        return nonsingular_power(e, a, eps, k3, k4)

    dx = eps * 1e-7
    for edge in (eps, -eps):
        left, right = h(edge - dx), h(edge + dx)
        assert left[0] == pytest.approx(right[0], rel=1e-5)  # value
        assert left[1] == pytest.approx(right[1], rel=1e-5)  # analytic slope
        # finite-difference slopes on each side (steps inside one branch each)
        fd = eps * 1e-4
        inner = edge - math.copysign(fd, edge)
        outer = edge + math.copysign(fd, edge)
        slope_in = (h(edge)[0] - h(inner)[0]) / (edge - inner)
        slope_out = (h(outer)[0] - h(edge)[0]) / (outer - edge)
        assert slope_in == pytest.approx(slope_out, rel=1e-3)
        assert slope_in == pytest.approx(a * eps ** (a - 1), rel=1e-3)
    # the slope h' returned matches the derivative of h everywhere, and is bounded at 0
    for e in np.linspace(-3 * eps, 3 * eps, 61):
        fd = (h(e + 1e-9)[0] - h(e - 1e-9)[0]) / 2e-9
        assert h(e)[1] == pytest.approx(fd, rel=1e-4, abs=1e-6)
        assert abs(h(e)[1]) <= k3 * (1 + 1e-12)  # bounded: max slope k3 = h'(0)
    assert h(0.0) == (0.0, k3)
    # outside the region it is the pure power
    assert h(2 * eps)[0] == pytest.approx(signed_pow(2 * eps, a))
    assert h(-2 * eps)[0] == pytest.approx(-((2 * eps) ** a))


# --- no singularity at e = 0, ė = 0


def _channels():
    yield "ftsmc", SlidingChannel(alpha=1.5, beta=0.5, power=3 / 5, eps=0.05, k=2.0, k_pow=1.0,
                                  r=0.5, switching="sat", width=0.1)
    yield "rgftsmc", SlidingChannel(alpha=15, beta=13, power=13 / 15, eps=1e-3, k=60, eta=0.1,
                                    switching="theta", width=0.015)
    yield "nftsmc", NonsingularTerminalChannel(alpha=2.0, beta=10.0, gamma1=2.0, gamma2=1.5,
                                               k=40.0, eta=1.0, k_pow=10.0, switching="sat",
                                               width=0.02)
    yield "linear", SlidingChannel(alpha=1.5, k=2.0, eta=0.3, switching="sat", width=0.2)


@pytest.mark.parametrize("name, ch", list(_channels()))
def test_laws_finite_at_zero_error_and_rate(name, ch):
    law, surface = law_of(ch), surface_of(ch)
    tiny = 5e-324  # smallest subnormal: |e|^{negative} would overflow here
    for e, de in [(0.0, 0.0), (-0.0, 0.0), (tiny, 0.0), (0.0, tiny), (-tiny, -tiny), (0.0, 1.0),
                  (1.0, 0.0), (1e-12, -1e-12)]:
        u, s = law(e, de, 0.0, 0.0, 1.0, 0.5, 0.3, 0.2)
        s2, dterm = surface(e, de)
        assert math.isfinite(u) and math.isfinite(s) and math.isfinite(dterm), (e, de)
        assert s2 == s
    assert law(0.0, 0.0) == (0.0, 0.0)
    assert surface(0.0, 0.0) == (0.0, 0.0)


@pytest.mark.parametrize("cls", [FTSMC, RGFTSMC, NFTSMC, RBFSMC])
@pytest.mark.parametrize("airframe", ["pixhawk", "wrench"])
def test_at_reference_outputs_hover(cls, airframe):
    """Exactly at the reference (e = ė = 0 on every channel): hover thrust, zero torque."""
    P = make_params(airframe)
    c = cls(ctx_for(P))
    meas, ref = Measurement(), ReferenceSample()
    for _ in range(3):
        w = c.compute(0.0, meas, ref, None)
    assert np.all(np.isfinite(w)) and np.all(np.isfinite(c.telemetry))
    assert w[0] == pytest.approx(P.mass * P.gravity, rel=1e-9)
    assert np.allclose(w[1:], 0.0, atol=1e-12)


# --- seed 002 FTSMC on a double integrator


def test_ftsmc_channel_lyapunov_decrease_and_eq25_reaching_time():
    """ẍ = u + d, d = 0.5 sin(3t), x_d = sin t; the eq. 19 law with D = 0.6 ≥ |d| and sat(s/δ).

    The control is held over 1 ms (1 kHz) while the plant is integrated with RK4 in ten 0.1 ms
    sub-steps; V̇ = s ṡ is evaluated at every sub-step with the held u. Outside the layer the
    law guarantees ṡ sgn s ≤ −(k1 δ + k2 δ^r + D − |d|) ≈ −0.42 at the sample instants; the
    hold changes ṡ within 1 ms by at most ~1e-2 here (|d/dt (d − ẍ_d + (α + βh')ė)| ≲ 10/s), so
    no slack is needed: we assert V̇ < 0 strictly at every sub-step with |s| > δ.
    """
    alpha, beta, a, eps, k1, k2, r, D, delta = 1.5, 0.5, 3 / 5, 0.05, 2.0, 1.0, 0.5, 0.6, 0.05
    ch = SlidingChannel(alpha=alpha, beta=beta, power=a, eps=eps, k=k1, k_pow=k2, r=r,
                        switching="sat", width=delta)
    law, surface = law_of(ch), surface_of(ch)
    k3, k4 = nonsingular_gains(a, eps)

    def dist(t):
        return 0.5 * math.sin(3 * t)

    x, v, t = 3.0, 0.0, 0.0
    hp = 1e-4  # plant sub-step; the control is held for 10 of them (1 kHz)
    s0 = surface(x - math.sin(0.0), v - math.cos(0.0))[0]
    t_bound = ftsmc_reaching_time(s0, k1, k2, r)
    t_reach = None
    vdots = []
    while t < 6.0 - 1e-12:
        u, _ = law(x - math.sin(t), v - math.cos(t), -math.sin(t), 0.0, 1.0, D)
        for _ in range(10):
            x, v = rk4(lambda tt, s, u=u: [s[1], u + dist(tt)], [x, v], t, hp)
            t += hp
            e, de = x - math.sin(t), v - math.cos(t)
            h, dh = nonsingular_power(e, a, eps, k3, k4)
            s = de + alpha * e + beta * h
            sdot = (u + dist(t) + math.sin(t)) + (alpha + beta * dh) * de
            if abs(s) > delta:
                vdots.append(s * sdot)
            elif t_reach is None:
                t_reach = t
    assert abs(s0) > 1.0 and len(vdots) > 100
    assert max(vdots) < 0.0
    assert t_reach is not None and t_reach <= t_bound, (t_reach, t_bound)
    assert abs(x - math.sin(t)) < 0.02  # inside the layer the error stays small


@pytest.mark.parametrize("p, q, eps", [(5, 3, 0.03), (7, 5, 0.01), (15, 13, 1e-3)])
def test_nonsingular_gains_are_eq27_and_ftsmc_uses_them(p, q, eps):
    """k3 = (2 − q/p) ε^{q/p−1}, k4 = (q/p − 1) ε^{q/p−2}, as printed in seed 002 eq. 27."""
    a = q / p
    k3, k4 = nonsingular_gains(a, eps)
    assert k3 == pytest.approx((2 - q / p) * eps ** (q / p - 1), rel=1e-14)
    assert k4 == pytest.approx((q / p - 1) * eps ** (q / p - 2), rel=1e-14)
    c = FTSMC(ctx_for(make_params("pixhawk")),
              FTSMCGains(p_att=p, q_att=q, epsilon_att=eps, p_pos=p, q_pos=q, epsilon_pos=eps))
    for i, ch in enumerate(c.channels):
        assert (ch.power, ch.k3, ch.k4) == (a, k3, k4)
        o = K_CH + i * CH_N  # and they are what the compiled law reads
        assert (c._P[o + CH_POWER], c._P[o + CH_K3], c._P[o + CH_K4]) == (a, k3, k4)


@pytest.mark.parametrize("switching", ["sgn", "sat"])
def test_ftsmc_law_cancels_the_surface_derivative_with_q_over_p(switching):
    """Eq. 19 with L = f + [α + β (q/p) e^{q/p−1}] ė − ẍ_d (SPEC §4.1): on the exact model
    ``ë = f + b u − ẍ_d`` the closed loop is exactly the reaching law
    ``ṡ = −k1 s − (D + k2|s|^r) w(s)``, for e inside and outside the non-singular region.

    ṡ is computed here from eqs. 26–27 independently of the code (h' written out). The law as
    printed in eqs. 14/17 (no q/p factor, ė^{q/p−1}) would leave β (q/p − 1)|e|^{q/p−1} ė on
    |e| ≥ ε: checked to be non-zero, so the test does tell the two apart.
    """
    P = make_params("pixhawk")
    c = FTSMC(ctx_for(P), FTSMCGains(switching=switching))
    ch = c.channels[4]  # pitch: b = 1/Iyy
    Pk, _ = ftsmc_law.pack(c)  # the law on the controller's own constants (pitch block K_CTH)
    g = c.gains
    a, eps, al, be = ch.power, ch.eps, ch.alpha, ch.beta
    k1, k2, r, D = ch.k, ch.k_pow, ch.r, 1.0
    b = 1.0 / P.inertia[1, 1]
    k3 = (2 - a) * eps ** (a - 1)
    k4 = (a - 1) * eps ** (a - 2)
    rng = np.random.default_rng(2)
    checked_outer = 0
    for _ in range(400):
        e = float(rng.choice([-1, 1]) * 10 ** rng.uniform(-5, 0))
        de, acc_d, f = (float(v) for v in rng.normal(0.0, [2.0, 3.0, 5.0]))
        u, s_law = channel_law(Pk, K_CTH, e, de, acc_d, f, b, D, 0.0, 0.0)
        if abs(e) >= eps:
            h, dh = math.copysign(abs(e) ** a, e), a * abs(e) ** (a - 1)
        else:
            h, dh = k3 * e + k4 * e * e * math.copysign(1, e), k3 + 2 * k4 * abs(e)
        s = de + al * e + be * h
        assert s_law == pytest.approx(s, rel=1e-12, abs=1e-15)
        sdot = (f + b * u - acc_d) + (al + be * dh) * de  # eq. 26 differentiated
        w = math.copysign(1.0, s) if switching == "sgn" else max(-1.0, min(1.0, s / g.delta_att))
        target = -k1 * s - (D + k2 * abs(s) ** r) * w
        assert sdot == pytest.approx(target, rel=1e-9, abs=1e-9), (e, de)
        if abs(e) >= eps and abs(de) > 0.1:
            u_printed = u + (be * dh * de - be * abs(e) ** (a - 1) * de) / b
            miss = (f + b * u_printed - acc_d) + (al + be * dh) * de - target
            assert abs(miss) > 1e-3 * abs(de)
            checked_outer += 1
    assert checked_outer > 50


def _lemma_time(s0: float, k1: float, k2: float, r: float) -> float:
    """Zhu, Xia & Fu 2011 Lemma 3.4 for V̇ ≤ −λV − μV^a with λ = 2k1, μ = 2^a k2, a = (r+1)/2
    (what eq. 24 gives for V = s²/2)."""
    a = 0.5 * (r + 1.0)
    lam, mu = 2.0 * k1, 2.0**a * k2
    V0 = 0.5 * s0 * s0
    return math.log((lam * V0 ** (1.0 - a) + mu) / mu) / (lam * (1.0 - a))


def _exact_time(s0: float, target: float, k1: float, k2: float, r: float) -> float:
    """Time for ``d|s|/dt = −k1|s| − k2|s|^r`` to go from |s0| to ``target``: with
    y = |s|^{1−r}, ẏ = −(1 − r)(k1 y + k2), so t = ln((k1 y0 + k2)/(k1 y1 + k2)) / ((1 − r) k1)."""
    y0, y1 = abs(s0) ** (1.0 - r), target ** (1.0 - r)
    return math.log((k1 * y0 + k2) / (k1 * y1 + k2)) / ((1.0 - r) * k1)


@pytest.mark.parametrize("switching", ["sgn", "sat"])
@pytest.mark.parametrize("x0, v0", [(3.0, 0.0), (-0.5, 2.5), (0.005, -4.0)])
def test_eq25_bound_holds_under_the_worst_disturbance(switching, x0, v0):
    """ẍ = u + d with the worst disturbance the premise allows, d = D sgn s (|d| = D, always
    pushing s away from 0), x_d = 0, eq. 19 law held over 0.1 ms, RK4.

    Then ṡ = −k1 s − k2|s|^r sgn s outside the layer: V = s²/2 decreases strictly, and |s|
    reaches the target (sat: the layer δ; sgn: 1e-3, since a sampled sgn law approaches s = 0
    without landing on it) at the closed-form time of that ODE (to 0.5 %). That is below the
    exact reaching time to s = 0, which equals the comparison lemma with 2k1, 2^a k2, which is
    below the paper's eq. 25 with k1, k2: the printed bound is valid and conservative, as the
    ``ftsmc_reaching_time`` docstring states.
    """
    alpha, beta, a, eps, k1, k2, r, D, delta = 1.5, 0.5, 3 / 5, 0.05, 2.0, 1.0, 0.5, 0.8, 0.1
    ch = SlidingChannel(alpha=alpha, beta=beta, power=a, eps=eps, k=k1, k_pow=k2, r=r,
                        switching=switching, width=delta)
    law, surface = law_of(ch), surface_of(ch)
    s0 = surface(x0, v0)[0]
    target = delta if switching == "sat" else 1e-3
    bound = ftsmc_reaching_time(s0, k1, k2, r)
    exact0 = _lemma_time(s0, k1, k2, r)
    assert exact0 == pytest.approx(_exact_time(s0, 0.0, k1, k2, r), rel=1e-12)
    assert exact0 < bound
    x, v, t, h = x0, v0, 0.0, 1e-4
    s_prev, t_hit = s0, None
    while t < 2 * bound:
        u, s_law = law(x, v, 0.0, 0.0, 1.0, D)
        d = D * sgn(s_law)
        x, v = rk4(lambda tt, st, u=u, d=d: [st[1], u + d], [x, v], t, h)
        t += h
        s_now = surface(x, v)[0]
        if abs(s_now) <= target:
            t_hit = t
            break
        assert abs(s_now) < abs(s_prev)  # V = s²/2 strictly decreasing outside the layer
        s_prev = s_now
    assert t_hit is not None and t_hit <= exact0 < bound, (t_hit, exact0, bound)
    assert t_hit == pytest.approx(_exact_time(s0, target, k1, k2, r), rel=5e-3, abs=2e-4)


def test_nftsm_channel_converges_on_double_integrator():
    """The NFTSM law with D ≥ |d| brings e to a small band and stays finite through ė = 0."""
    ch = NonsingularTerminalChannel(alpha=2.0, beta=1.5, gamma1=2.0, gamma2=1.5, k=2.0,
                                    eta=0.1, k_pow=1.0, switching="sat", width=0.02)
    law = law_of(ch)
    x, v, t, h = 1.0, 0.0, 0.0, 1e-3
    crossings, last = 0, v
    for _ in range(8000):
        u, s = law(x, v, 0.0, 0.0, 1.0, 0.5)
        assert math.isfinite(u)
        x, v = rk4(lambda tt, s, u=u: [s[1], u + 0.5 * math.sin(2 * tt)], [x, v], t, h)
        t += h
        crossings += (v > 0) != (last > 0)
        last = v
    assert crossings >= 1  # it passed through ė = 0 on the way
    assert abs(x) < 0.02 and abs(s) < 0.05


def test_finite_time_bounds_against_integration():
    # eq. 14 is exact for the equality Ẇ = −δW − σW^{n/m}
    d, sg, m, n, W = 15.0, 13.0, 15, 13, 0.5
    t_s = gftsm_settling_time(W, d, sg, m, n)
    t, h = 0.0, 1e-6
    while W > 0.0:
        W -= h * (d * W + sg * W ** (n / m))
        t += h
    assert t == pytest.approx(t_s, rel=1e-3)
    # the reaching time of ṡ = −ks − η sgn s is exact
    s, t, k, eta = 2.0, 0.0, 5.0, 0.1
    t_r = exponential_reaching_time(s, k, eta)
    while s > 0.0:
        s -= 1e-6 * (k * s + eta)
        t += 1e-6
    assert t == pytest.approx(t_r, rel=1e-3)
    # eq. 25 bounds the reaching time of ṡ = −k1 s − k2 |s|^r sgn s (conservatively)
    s, t, k1, k2, r = 2.0, 0.0, 2.0, 1.0, 0.5
    t_25 = ftsmc_reaching_time(s, k1, k2, r)
    while s > 0.0:
        s -= 1e-6 * (k1 * s + k2 * s**r)
        t += 1e-6
    assert t < t_25


# --- seed 000 attitude law, single axis


def _single_axis(rho_law, F_law, D_law, T=1.5):
    """θ̈ = f_θ + g_θ (1 − ρ) u + g_θ α f + d with ρ = 0.36, f = 2 N·m (α = 1),
    d = 2 sin(0.5πt) rad/s², g_θ = 1/1.25, f_θ = −0.5 θ̇ + 0.3 sin t (known), θ_d = 0.2 sin t,
    θ(0) = 0.5; seed 000 eq. 12 with Table 2 gains and sgn, control and RK4 at 10 kHz."""
    law = law_of(SlidingChannel(alpha=15.0, beta=13.0, power=13 / 15, eps=1e-3, k=60.0,
                                eta=0.1, switching="sgn"))
    g_th, rho, bias = 1 / 1.25, 0.36, 2.0

    def dist(t):
        return 2.0 * math.sin(0.5 * math.pi * t)

    x, v, t, h = 0.5, 0.0, 0.0, 1e-4
    log = []
    s0 = None
    while t < T:
        e, de = x - 0.2 * math.sin(t), v - 0.2 * math.cos(t)
        f_th = -0.5 * v + 0.3 * math.sin(t)
        u, s = law(e, de, -0.2 * math.sin(t), f_th, g_th, D_law, rho_law, F_law)
        s0 = s if s0 is None else s0
        log.append((t, e, s))

        def rhs(tt, st, u=u):
            return [st[1], -0.5 * st[1] + 0.3 * math.sin(tt) + g_th * ((1 - rho) * u + bias)
                    + dist(tt)]

        x, v = rk4(rhs, [x, v], t, h)
        t += h
    return np.array(log), s0


def test_rgftsmc_attitude_law_converges_within_lemma1_bound():
    """Known ρ and bias (as seed 000 assumes): |e| ≤ tol = ε = 1e-3 rad within the bound.

    Reaching: with D ≥ |d| and F ≥ |f| the closed loop gives d|s|/dt ≤ −k|s| − η, so s = 0
    within t_r = (1/k) ln(1 + k|s0|/η). In discrete time with sgn, s then chatters in a band
    |s| ≤ b: one 0.1 ms step moves s by at most h (k|s| + η + D + |d| + g_θ(F + |f|)) ≈ 7.3e-4,
    and we take b = 2e-3. On |e| ≥ ε the surface is the pure power, so
    Ẇ ≤ −δW − σ'W^{n/m} with W = |e| and σ' = σ − b/ε^{n/m}, and Lemma 1 (eq. 14) bounds the
    time from the reaching instant to |e| = ε. We assert both bounds and that |e| stays
    below 2ε afterwards.
    """
    log, s0 = _single_axis(rho_law=0.36, F_law=2.0, D_law=2.0)
    t, e, s = log.T
    band, eps = 2e-3, 1e-3
    t_r = exponential_reaching_time(s0, 60.0, 0.1)
    i_r = int(np.argmax(np.abs(s) <= band))
    assert abs(s[i_r]) <= band and t[i_r] <= t_r, (t[i_r], t_r)
    assert np.abs(s[i_r:]).max() <= band  # stays in the band
    sigma_eff = 13.0 - band / eps ** (13 / 15)
    assert sigma_eff > 0
    t_s = gftsm_settling_time(abs(e[i_r]), 15.0, sigma_eff, 15, 13)
    i_e = int(np.argmax(np.abs(e) <= eps))
    assert abs(e[i_e]) <= eps and t[i_e] <= t[i_r] + t_s, (t[i_e], t[i_r], t_s)
    assert np.abs(e[i_e:]).max() <= 2 * eps


def test_rgftsmc_attitude_law_needs_the_compensation():
    """Without 1/(1 − ρ), F and D (only η = 0.1 left) s leaves the band and |e| exceeds ε
    (the compensated law of the previous test keeps |e| < 1e-5 on the same plant)."""
    log, _ = _single_axis(rho_law=0.0, F_law=0.0, D_law=0.0, T=3.0)
    t, e, s = log.T
    assert np.abs(s[t > 0.75]).max() > 0.05
    assert np.abs(e[t > 0.75]).max() > 1e-3


# --- position-to-attitude conversion


def test_thrust_and_attitude_inverts_eq4_and_limits_tilt():
    m, g = 0.625, G
    for phi, th, psi, T in [(0.1, -0.2, 0.3, 7.0), (-0.3, 0.25, -2.0, 5.0), (0.0, 0.0, 1.0, 6.1)]:
        cf, sf, ct, st, cp, sp = (math.cos(phi), math.sin(phi), math.cos(th), math.sin(th),
                                  math.cos(psi), math.sin(psi))
        ax = (cf * st * cp + sf * sp) * T / m  # seed 002 eq. 4
        ay = (cf * st * sp - sf * cp) * T / m
        az = cf * ct * T / m
        UF, phi_d, th_d, *_ = thrust_and_attitude(ax, ay, az, psi, m, math.tan(1.2), 0.1 * g)
        assert (UF, phi_d, th_d) == pytest.approx((T, phi, th), abs=1e-12)
        # seed 000 eqs. 37–39 (eq. 37 and eq. 38 corrected) give the same numbers
        th_000 = math.atan((cp * ax + sp * ay) / az)
        phi_000 = math.atan(math.cos(th_000) * (sp * ax - cp * ay) / az)
        u1_000 = m * az / (math.cos(phi_000) * math.cos(th_000))
        assert (u1_000, phi_000, th_000) == pytest.approx((T, phi, th), abs=1e-12)
    # a demand beyond the tilt limit is scaled down in direction, keeping az
    tilt = math.radians(35)
    UF, phi_d, th_d, ax, ay, az = thrust_and_attitude(30.0, -40.0, 9.81, 0.0, m, math.tan(tilt),
                                                      0.98)
    assert math.hypot(ax, ay) / az == pytest.approx(math.tan(tilt))
    assert ax / ay == pytest.approx(30.0 / -40.0) and az == 9.81
    assert max(abs(phi_d), abs(th_d)) <= tilt + 1e-12
    # and it never asks for a downward thrust
    UF, *_, az = thrust_and_attitude(0.0, 0.0, -5.0, 0.0, m, 1.0, 0.98)
    assert az == 0.98
    assert pytest.approx(m * 0.98) == UF


# --- closed loop on the analytic rigid body


FLIGHTS = [
    ("ftsmc", lambda P: FTSMC(ctx_for(P))),
    ("rgftsmc-theta", lambda P: RGFTSMC(
        ctx_for(P), RG_PIXHAWK if P.kind == "rotor" else RGFTSMCGains())),
    ("rgftsmc-sat", lambda P: RGFTSMC(
        ctx_for(P), replace(RG_PIXHAWK if P.kind == "rotor" else RGFTSMCGains(),
                            switching="sat"))),
    ("nftsmc", lambda P: NFTSMC(ctx_for(P))),
    ("rbf_smc", lambda P: RBFSMC(ctx_for(P))),
]


@pytest.mark.parametrize("airframe", ["pixhawk", "wrench"])
@pytest.mark.parametrize("name, make", FLIGHTS, ids=[f[0] for f in FLIGHTS])
def test_flies_1m_step(name, make, airframe):
    """SPEC §6 S002-step (x = y = z = 1 m, ψ_d = 0.3 rad) for 3.5 s at 1 kHz.

    Bounds: within 5 cm and 0.02 rad of the target at the end, overshoot < 5 cm, tilt < 40°
    (35° command limit + attitude overshoot), outputs within the actuator limits.
    """
    P = make_params(airframe)
    ctrl = make(P)
    log = fly(ctrl, P, 3.5)
    pos, w = log["pos"], log["wrench"]
    assert np.all(np.isfinite(pos)) and np.all(np.isfinite(w)) and np.all(np.isfinite(log["tel"]))
    assert np.abs(pos[-1] - 1.0).max() < 0.05, pos[-1]
    assert (pos - 1.0).max() < 0.05
    assert abs(log["rpy"][-1, 2] - 0.3) < 0.02
    assert np.degrees(np.abs(log["rpy"][:, :2]).max()) < 40.0
    assert np.abs(log["rpy_d"][:, :2]).max() <= math.radians(35.0) + 1e-9
    assert w[:, 0].min() >= 0.0 and w[:, 0].max() <= (P.ctrl_max * P.B4[0]).sum() + 1e-9
    if airframe == "pixhawk":
        assert np.abs(w[:, 1:3]).max() <= 0.6375 + 1e-9
    if name == "ftsmc" and airframe == "pixhawk":
        # seed 002 §4: peak actuator torque ≈ 0.3 N·m, well below the 0.6375 N·m limit
        assert 0.15 < np.abs(w[:, 1:3]).max() < 0.45


def _s000_faults(t: float, t0: float = 0.5):
    """Seed 000 §4 faults (SPEC §6 S000-fault), switched on at t0 on the wrench channels."""
    if t < t0:
        return np.ones(4), np.zeros(4), np.zeros(4)
    gain = np.array([0.52, 0.64, 0.64, 0.64])
    bias = np.array([4.0, 0.1 * math.sin(0.1 * math.pi * t), 2.0, 3 * math.sin(0.3 * math.pi * t)])
    return gain, bias, np.array([5.0, 0.5, 2 * math.sin(0.5 * math.pi * t), 1.5])


def _fly_faulted(ctrl, P, diag=None, T=3.0):
    """Hover at the origin (ψ = π/3) under the seed 000 faults; ``diag(t)`` → Diagnosis."""
    I = np.diag(P.inertia)

    def fault(t):
        gain, bias, _ = _s000_faults(t)
        return gain, bias

    def dist(t):
        d = _s000_faults(t)[2]
        return (0.0, 0.0, P.mass * d[0]), tuple((I * d[1:]).tolist())

    def hold(t, ref):
        ref.pos_w[:] = 0.0
        ref.yaw = math.pi / 3
        return ref

    body = RigidBody(P, 1e-3, dist, fault)
    body.x[6:10] = [math.cos(math.pi / 6), 0.0, 0.0, math.sin(math.pi / 6)]  # start at ψ = π/3
    meas, ref = Measurement(), ReferenceSample()
    err = []
    for i in range(round(T / 1e-3)):
        t = i * 1e-3
        w = ctrl.compute(t, body.measure(meas), hold(t, ref), None if diag is None else diag(t))
        body.step(w)
        err.append(np.linalg.norm(body.x[0:3]))
    return np.array(err), ctrl


@pytest.mark.parametrize("knowledge, tol", [("oracle", 5e-3), ("estimated", 0.08),
                                            ("bounds", 0.08)])
def test_rgftsmc_fault_compensation_on_wrench(knowledge, tol):
    """Seed 000's concurrent faults (ρ1 = 0.48, f1 = 4, d1 = 5; ρ2,3,4 = 0.36, …) at 0.5 s.

    Without fault knowledge ("none") the z channel settles about 0.4 m off (ρ1, f1, d1
    uncompensated). The oracle compensates f1, d1 exactly (eq. 36) and ρ: error < 5 mm.
    With the Assumption 2 bounds (and, for "estimated", a perfect diagnosis of ρ) the bias and
    disturbance on z are only countered by (D1 + F1/m) Θ(s), and Θ < 1 needs |s| ≫ τ to
    produce it: k s + 7.1 Θ(s) = 7 m/s² gives |s| ≈ 0.1 m/s, |e| ≈ 5 cm (bounds: 1 cm, the
    uncompensated ρ1 happens to offset d1 + f1); we allow 8 cm.
    """
    P = make_params("wrench")
    bounds = FaultBounds(F=(4.0, 0.1, 2.0, 3.0), D=(5.0, 0.5, 2.0, 1.5))
    diag = None
    if knowledge == "estimated":  # a perfect diagnosis: the true gains, from the fault on

        def diag(t):
            return Diagnosis(est_gain=_s000_faults(t)[0], fault_class=np.zeros(4, dtype=int))

    ctx = ctx_for(P, knowledge=knowledge, bounds=bounds,
                  oracle=_s000_faults if knowledge == "oracle" else None)
    err, ctrl = _fly_faulted(RGFTSMC(ctx), P, diag)
    assert err[:500].max() < 1e-3  # healthy hover before the faults
    assert err.max() < tol, err.max()
    rho = [0.48, 0.36, 0.36, 0.36] if knowledge != "bounds" else [0, 0, 0, 0]
    assert ctrl.telemetry[6:10] == pytest.approx(rho)
    err_none, _ = _fly_faulted(RGFTSMC(ctx_for(P)), P)
    assert err_none[-500:].min() > 0.2


def test_rgftsmc_knowledge_modes_read_what_the_docstring_says():
    calls = []

    def oracle(t):
        calls.append(t)
        return np.array([0.5, 0.8, 1.0, 1.0]), np.zeros(4), np.zeros(4)

    meas, ref = Measurement(), ReferenceSample()
    # wrench airframe: ρ_j = 1 − gain_j
    c = RGFTSMC(ctx_for(make_params("wrench"), knowledge="oracle", oracle=oracle))
    c.compute(0.25, meas, ref, None)
    assert calls == [0.25] and c.telemetry[6:10] == pytest.approx([0.5, 0.2, 0.0, 0.0])
    # rotor airframe: the allocator handles rotor gains, ρ = 0 on the channels
    c = RGFTSMC(ctx_for(make_params("pixhawk"), knowledge="oracle", oracle=oracle))
    w = c.compute(0.5, meas, ref, None)
    assert c.telemetry[6:10] == pytest.approx([0, 0, 0, 0])
    assert w[0] == pytest.approx(0.625 * G)
    # estimated: ρ̂ from the diagnosis (wrench), nothing without one
    c = RGFTSMC(ctx_for(make_params("wrench"), knowledge="estimated"))
    d = Diagnosis(est_gain=np.array([0.9, 1.0, 0.7, 1.0]), fault_class=np.zeros(4, dtype=int))
    w = c.compute(0.0, meas, ref, d)
    assert c.telemetry[6:10] == pytest.approx([0.1, 0.0, 0.3, 0.0])
    assert w[0] == pytest.approx(2.0 * G / 0.9)
    c.compute(0.0, meas, ref, None)
    assert c.telemetry[6:10] == pytest.approx([0, 0, 0, 0])


def test_interface_and_registry():
    from uav_mj.control.controller import Controller
    from uav_mj.control.registry import controller_class

    P = make_params("pixhawk")
    for key, cls in [("ftsmc", FTSMC), ("rgftsmc", RGFTSMC), ("nftsmc", NFTSMC),
                     ("rbf_smc", RBFSMC)]:
        assert controller_class(key) is cls and cls.name == key and cls.output == "wrench"
        c = cls(ctx_for(P), cls.Gains())
        assert isinstance(c, Controller)
        assert c.telemetry.shape == (len(c.telemetry_names),) and c.desired_rpy.shape == (3,)
        with pytest.raises(AttributeError):  # frozen gains
            c.gains.max_tilt = 1.0  # type: ignore[misc]


def test_reset_gives_identical_runs():
    P = make_params("pixhawk")
    for make in (lambda: NFTSMC(ctx_for(P)), lambda: RBFSMC(ctx_for(P))):
        c = make()
        a = fly(c, P, 0.5)["wrench"]
        b = fly(c, P, 0.5)["wrench"]  # fly() calls reset()
        np.testing.assert_array_equal(a, b)


def test_gains_parse_from_scenario_tables():
    """Gains go through the scenario parser: per-channel triples, Literal names, odd exponents."""
    from uav_mj.config import parse

    g = parse(FTSMCGains, {"k1_att": [12, 12, 6], "switching": "sgn", "p_pos": 7, "q_pos": 5})
    assert g.k1_att == (12.0, 12.0, 6.0) and g.switching == "sgn" and g.q_pos / g.p_pos == 5 / 7
    c = FTSMC(ctx_for(make_params("pixhawk")), g)
    assert [ch.k for ch in c.channels[3:]] == [12.0, 12.0, 6.0]
    with pytest.raises(ConfigError, match=r"controller\.gains\.switching"):
        parse(FTSMCGains, {"switching": "tanh"}, prefix="controller.gains")
    with pytest.raises(ConfigError, match="odd"):
        parse(RGFTSMCGains, {"m_att": 14})
    with pytest.raises(ConfigError, match=r"k_att"):
        parse(RGFTSMCGains, {"k_att": -1.0})
    with pytest.raises(ConfigError, match="unknown key 'kp'"):
        parse(NFTSMCGains, {"kp": 1.0})
    g = parse(RBFSMCGains, {"gamma_att": [40, 40, 10], "n_centres": 7})
    c = RBFSMC(ctx_for(make_params("wrench")), g)
    assert len(c.nets[0].w) == 7 and c.nets[5].gamma == 10.0


# ---------------------------------------------------------------------------- seed 000 additions
# (issue 4: the reaching times of the switching functions, RGFTSMC's fault compensation at the
# controller level, and its finite-time convergence under known faults with Θ and sgn)


@pytest.mark.parametrize("switching, width", [("sgn", 0.0), ("theta", 0.015), ("sat", 0.2)])
@pytest.mark.parametrize("s0, b", [(2.0, 1e-3), (0.1, 1e-2), (5e-3, 1e-3)])
def test_reaching_time_closed_forms_match_integration(switching, width, s0, b):
    """``controllers.rgftsmc.reaching_time``: ṡ = −k s − η w(s) from s0 to |s| = b, against an
    RK4 integration (h = 1e-5 s). sgn to b = 0 is eq. 11's exponential_reaching_time; Θ never
    reaches 0 (linear near 0), only a band."""
    from controllers.rgftsmc import reaching_time

    k, eta = 60.0, 2.8
    w = switching_fn(switching, width or 1.0)
    t_cf = reaching_time(s0, b, k, eta, switching, width)
    s, t, h = s0, 0.0, 1e-5

    def f(_, x):
        return [-k * x[0] - eta * w(x[0])]

    while s > b:
        s_new = rk4(f, [s], t, h)[0]
        if s_new <= b:  # linear interpolation of the crossing inside the last step
            t += h * (s - b) / (s - s_new)
            break
        s, t = s_new, t + h
    assert t_cf == pytest.approx(t, rel=1e-4, abs=2e-6)
    assert reaching_time(b / 2, b, k, eta, switching, width) == 0.0
    assert reaching_time(s0, 0.0, k, eta, "sgn") == pytest.approx(
        exponential_reaching_time(s0, k, eta))
    assert reaching_time(s0, 0.0, k, eta, "theta", 0.015) == math.inf


#: Seed 000's attitude gains (Table 2) under a position loop 25× slower than Table 2's, with Θ
#: in it: the attitude tests below are about eq. 12, and the cascade's φd, θd are then nearly
#: constant (with Table 2's position loop the reference moves while the law takes φ̇d = 0, and
#: with sgn in the position loop too, eq. 11 everywhere, φd chatters at the control rate: the
#: attitude error stays at 0.05 rad — the cascade, not eq. 12; see docs/seed000.md).
SLOW_POSITION = RGFTSMCGains(switching_pos="theta", k_pos=0.2, delta_pos=0.05, sigma_pos=0.05)


#: The wrench airframe as seed 000 models it: actuator limits far above anything the law asks
#: for here and no actuator lag (Lemma 1 and eq. 11 are statements about the unconstrained law
#: on eq. 2; the paper has neither limits nor actuator dynamics).
def _wide_wrench() -> NominalParams:
    P = make_params("wrench")
    return replace(P, ctrl_min=_ro([0.0, -1e5, -1e5, -1e5]), ctrl_max=_ro([1e4, 1e5, 1e5, 1e5]),
                   motor_tau=_ro(np.zeros(4)))


def _meas_near_hover() -> Measurement:
    meas = Measurement()
    meas.pos_w[:] = (0.03, -0.02, 0.05)
    meas.vel_w[:] = (0.1, -0.05, 0.02)
    meas.euler_rpy[:] = (0.02, -0.015, math.pi / 3 + 0.01)
    meas.omega_b[:] = (0.05, -0.03, 0.02)
    return meas


def _hover_ref() -> ReferenceSample:
    ref = ReferenceSample()
    ref.pos_w[:] = 0.0
    ref.yaw = math.pi / 3
    return ref


@pytest.mark.parametrize("switching", ["theta", "sat", "sgn"])
def test_rgftsmc_controller_cancels_known_rho_and_thrust_bias_exactly(switching):
    """The RGFTSMC class (not just the channel law) on the wrench airframe, oracle mode: with
    ρ known it commands u/(1 − ρ) on every channel, so the plant receives (1 − ρ)·u = the
    healthy law's command (eqs. 12, 27, 28, 36); with the thrust bias f1 known it removes it,
    u1 + f1 = the unbiased command (eq. 36's −α1 f1). The attitude biases are dominated, not
    cancelled (eq. 12's −α F sgn s, with F = max(|f|, bounds F)), so they keep F equal here.
    Checked at one state near hover, with actuator limits that do not clip."""
    P = _wide_wrench()
    bias = np.array([0.0, 0.05, 2.0, 1.2])
    dist = np.array([5.0, 0.5, 1.3, 1.5])
    g = RGFTSMCGains(switching=switching)
    bounds = FaultBounds(F=(4.0, 0.1, 2.0, 3.0), D=(5.0, 0.5, 2.0, 1.5))

    def command(gain, b):
        def oracle(t):
            return np.asarray(gain, float), np.asarray(b, float), dist
        c = RGFTSMC(ctx_for(P, knowledge="oracle", bounds=bounds, oracle=oracle), g)
        return c.compute(0.0, _meas_near_hover(), _hover_ref(), None)

    healthy = command([1.0] * 4, bias)
    assert np.abs(healthy[1:]).max() > 1.0 and healthy[0] > 1.0
    f1 = np.array([4.0, 0.0, 0.0, 0.0])
    gain = np.array([0.52, 0.64, 0.64, 0.64])
    faulty = command(gain, bias)
    assert faulty * gain == pytest.approx(healthy, rel=1e-12)
    biased = command([1.0] * 4, bias + f1)
    assert biased[0] + 4.0 == pytest.approx(healthy[0], rel=1e-12)
    assert biased[1:] == pytest.approx(healthy[1:], rel=1e-12)
    both = command(gain, bias + f1)
    assert both[0] * gain[0] + 4.0 == pytest.approx(healthy[0], rel=1e-12)
    # and the knowledge matters: without it the command is the healthy one, not u/(1 − ρ)
    c = RGFTSMC(ctx_for(P, knowledge="bounds", bounds=bounds), g)
    assert c.compute(0.0, _meas_near_hover(), _hover_ref(), None)[1:] != pytest.approx(
        faulty[1:], rel=1e-3)


def _fly_attitude(ctrl, P, T, rpy0):
    """Hover at the origin (ψd = π/3) from attitude ``rpy0`` with seed 000's faults and
    disturbances (all of them) acting from t = 0; returns t, attitude error (N, 3), s (N, 3)."""
    I = np.diag(P.inertia)

    def fault(t):
        gain, bias, _ = _s000_faults(t, t0=0.0)
        return gain, bias

    def dist(t):
        d = _s000_faults(t, t0=0.0)[2]
        return (0.0, 0.0, P.mass * d[0]), tuple((I * d[1:]).tolist())

    body = RigidBody(P, 1e-3, dist, fault)
    from uav_mj.rotations import rpy_to_quat

    body.x[6:10] = list(rpy_to_quat(*rpy0))
    meas, ref = Measurement(), _hover_ref()
    n = round(T / 1e-3)
    err, s = np.zeros((n, 3)), np.zeros((n, 3))
    for i in range(n):
        t = i * 1e-3
        w = ctrl.compute(t, body.measure(meas), ref, None)
        body.step(w)
        e = meas.euler_rpy - ctrl.desired_rpy
        e[2] = (e[2] + math.pi) % (2 * math.pi) - math.pi
        err[i], s[i] = e, ctrl.telemetry[3:6]
    return np.arange(n) * 1e-3, err, s


#: One attitude channel offset at a time (roll 0.2, pitch −0.15, yaw −0.3 rad): with several
#: at once the Euler kinematics couple them (θ̇ = cφ q − sφ r: at φ = 0.2 the first yaw
#: transient, ṙ ≈ 500 rad/s², puts ≈ 100 rad/s² into θ̈), which eq. 12's small-angle model
#: (φ̈ ≈ ṗ, SPEC §1) does not contain; a single offset keeps each channel the decoupled
#: second-order system eqs. 5 and 20 assume.
OFFSETS = ((0.2, 0.0, math.pi / 3), (0.0, -0.15, math.pi / 3), (0.0, 0.0, math.pi / 3 - 0.3))


def test_rgftsmc_attitude_reaches_zero_in_finite_time_under_known_faults_sgn():
    """Seed 000's claim at the controller level: the RGFTSMC class, oracle (ρ, f, d known), sgn
    in the attitude loop (eqs. 11–12 as printed), on the 6-DoF analytic wrench plant with every
    S000 fault and disturbance from t = 0, from an initial error on one attitude channel.

    That channel: reaching within eq. 11's exponential reaching time from s(0) (the D, F terms
    only add dissipation) to the band b = σ ε^{n/m}/2, which bounds the discrete-time sgn
    chattering; it stays there; then |e| ≤ ε = 1 mrad within Lemma 1 (eq. 14) from the largest
    |e| during reaching with σ' = σ/2 (|s| ≤ b costs at most b/ε^{n/m} = σ/2 of the power term
    on |e| ≥ ε). With knowledge "none" (no 1/(1 − ρ), no F, D) the same flights do not get below
    1 mrad on pitch and yaw (the constant f3 and d4 are not rejected by k s alone).
    """
    P = _wide_wrench()
    bounds = FaultBounds(F=(4.0, 0.1, 2.0, 3.0), D=(5.0, 0.5, 2.0, 1.5))
    g = replace(SLOW_POSITION, switching="sgn")
    eps, k, eta, de, si, a = 1e-3, 60.0, 0.1, 15.0, 13.0, 13 / 15
    b = si * eps**a / 2
    for j, rpy0 in enumerate(OFFSETS):
        ctx = ctx_for(P, knowledge="oracle", bounds=bounds,
                      oracle=lambda t: _s000_faults(t, t0=0.0))
        t, e, s = _fly_attitude(RGFTSMC(ctx, g), P, 1.5, rpy0)
        t_r = exponential_reaching_time(s[0, j], k, eta)
        i_r = int(np.argmax(np.abs(s[:, j]) <= b))
        assert abs(s[i_r, j]) <= b and t[i_r] <= t_r, (j, t[i_r], t_r)
        assert np.abs(s[i_r:, j]).max() <= b, j  # stays in the band
        t_s = gftsm_settling_time(np.abs(e[: i_r + 1, j]).max(), de, si / 2, 15, 13)
        bad = np.flatnonzero(np.abs(e[:, j]) > eps)
        t_conv = t[bad[-1] + 1] if len(bad) else 0.0
        assert t_conv <= t[i_r] + t_s, (j, t_conv, t[i_r], t_s)
        if j:
            _, e_none, _ = _fly_attitude(RGFTSMC(ctx_for(P, bounds=bounds), g), P, 1.5, rpy0)
            assert np.abs(e_none[t > 1.0, j]).min() > eps, j


def test_rgftsmc_theta_converges_to_the_band_its_continuity_costs():
    """The same flight with Θ (the paper's chattering fix, and our default): Θ(s) = s/(|s| + τ)
    is < 1, so the D, F terms cancel the disturbance and the bias only to a residual. The
    equilibrium k s + ηΘ(s) = (D + g F)(1 − Θ(s)) (worst case: the whole uncancelled part
    against the motion) gives the largest quasi-static |s|, s_eq, and then |e| ≤ s_eq/δ
    (ė = −δe − σh(e) + s). Asserted from t = 1 s, each channel offset alone (``OFFSETS``):
    |s| ≤ 1.05 s_eq, |e| ≤ s_eq/δ, and the pitch error (constant f3 = 2 N·m) stays above 1e-5 rad:
    Θ converges to a band, where the sgn law of the previous test converges to 0."""
    P = _wide_wrench()
    bounds = FaultBounds(F=(4.0, 0.1, 2.0, 3.0), D=(5.0, 0.5, 2.0, 1.5))
    k, eta, tau, de = 60.0, 0.1, 0.015, 15.0
    I = np.diag(P.inertia)
    for j, rpy0 in enumerate(OFFSETS):
        ctx = ctx_for(P, knowledge="oracle", bounds=bounds,
                      oracle=lambda t: _s000_faults(t, t0=0.0))
        t, e, s = _fly_attitude(RGFTSMC(ctx, SLOW_POSITION), P, 1.5, rpy0)
        lump = bounds.D[j + 1] + bounds.F[j + 1] / I[j]
        lo, hi = 0.0, 10.0
        for _ in range(200):  # bisection: k s + ηΘ(s) − lump (1 − Θ(s)) is increasing in s
            mid = 0.5 * (lo + hi)
            th = mid / (mid + tau)
            lo, hi = (mid, hi) if k * mid + eta * th < lump * (1.0 - th) else (lo, mid)
        late = t >= 1.0
        # s sits at its quasi-static equilibrium; up to 5 % above it because the (slow) position
        # loop still moves θd while the law takes θ̇d = 0 (measured: +2.4 % on pitch at t = 1 s,
        # where d3 = 2 sin(0.5πt) peaks and the worst case is met exactly)
        assert np.abs(s[late, j]).max() <= 1.05 * lo, (j, np.abs(s[late, j]).max(), lo)
        assert np.abs(e[late, j]).max() <= lo / de, (j, np.abs(e[late, j]).max(), lo)
        if j == 1:  # constant f3 = 2 N·m: a band, not zero
            assert np.abs(e[late, j]).min() > 1e-5


def test_rgftsmc_oracle_on_rotor_airframe_leaves_the_bias_to_the_allocator():
    """Rotor airframe, oracle: the simulation's allocator already solves B diag(1 − ρ) u =
    w − B·bias with the true rotor gains and biases, so the wrench RGFTSMC asks for must not
    subtract the thrust bias again (it did once: 0.17 m steady z error on S000-quad). The
    disturbance d1 is still compensated (the allocator does not know it)."""
    P = make_params("pixhawk")
    bias = np.array([0.3125, 0.3125, 0.3125, 0.3125])

    def command(b, d1=0.0):
        def oracle(t):
            return np.full(4, 0.64), b, np.array([d1, 0.0, 0.0, 0.0])
        c = RGFTSMC(ctx_for(P, knowledge="oracle", oracle=oracle), RG_PIXHAWK)
        return c.compute(0.0, Measurement(), ReferenceSample(), None)

    healthy = command(np.zeros(4))
    assert command(bias) == pytest.approx(healthy, rel=1e-12)
    assert healthy[0] == pytest.approx(0.625 * G)
    assert command(np.zeros(4), d1=5.0)[0] == pytest.approx(0.625 * (G - 5.0))


# ---------------------------------------------------------------------------- construction, sync
# (issue 14: the law is each module's compiled step; what it cannot run is refused when the
# controller is built, and a flight's state is readable on the object after sync())

BAD_FTSMC = [
    {"alpha_pos": float("nan")}, {"k1_att": (12.0, float("inf"), 6.0)}, {"D_att": -1.0},
    {"epsilon_pos": 0.0}, {"p_pos": 3, "q_pos": 3}, {"r_att": 1.0}, {"switching": "tanh"},
    {"attitude_derivative": "exact"}, {"deriv_tau": float("nan")}, {"max_tilt": 2.0},
    {"delta_att": (1.0, 0.0, 1.0)}, {"beta_att": (1.0, 2.0)},
]
BAD_RGFTSMC = [
    {"gains": {"sigma_att": float("nan")}}, {"gains": {"eta_pos": -0.1}},
    {"gains": {"m_pos": 13, "n_pos": 15}}, {"gains": {"tau": 0.0}},
    {"gains": {"switching": "sat", "Delta": float("inf")}}, {"gains": {"rho_max": 1.0}},
    {"gains": {"switching_pos": "tanh"}}, {"gains": {"epsilon_att": float("nan")}},
    # the gain checks look for ≥ 0 only: NaN and inf pass them, packing refuses them
    {"bounds": FaultBounds(F=(float("nan"), 0.0, 0.0, 0.0))},
    {"bounds": FaultBounds(D=(0.0, float("inf"), 0.0, 0.0))}, {"knowledge": "psychic"},
]
BAD_OTHERS = [
    (NFTSMC, {"omega_att": (25.0, float("nan"), 25.0)}), (NFTSMC, {"gamma2_att": 2.0}),
    (NFTSMC, {"delta_pos": 0.0}), (NFTSMC, {"r_pos": 0.0}),
    (RBFSMC, {"width": float("inf")}), (RBFSMC, {"n_centres": 0}),
    (RBFSMC, {"phi_att": (0.5, 0.5, -1.0)}), (RBFSMC, {"sigma_pos": float("nan")}),
]


@pytest.mark.parametrize("bad", BAD_FTSMC, ids=lambda b: ",".join(b))
def test_bad_ftsmc_gains_refused_at_construction(bad):
    with pytest.raises(ConfigError):
        FTSMC(ctx_for(make_params("pixhawk")), replace(FTSMCGains(), **bad))


@pytest.mark.parametrize("bad", BAD_RGFTSMC, ids=lambda b: ",".join(
    f"{k}={v}" if k != "gains" else ",".join(v) for k, v in b.items()))
def test_bad_rgftsmc_gains_refused_at_construction(bad):
    ctx = ctx_for(make_params("wrench"), knowledge="bounds",
                  bounds=FaultBounds(F=(4.0, 0.1, 2.0, 3.0), D=(5.0, 0.5, 2.0, 1.5)))
    ctx = replace(ctx, **{k: v for k, v in bad.items() if k != "gains"})
    with pytest.raises(ConfigError):
        RGFTSMC(ctx, RGFTSMCGains(**bad.get("gains", {})))


@pytest.mark.parametrize("cls, bad", BAD_OTHERS, ids=lambda b: getattr(b, "name", None) or
                         ",".join(b))
def test_bad_nftsmc_rbf_gains_refused_at_construction(cls, bad):
    with pytest.raises(ConfigError):
        cls(ctx_for(make_params("pixhawk")), replace(cls.Gains(), **bad))


@pytest.mark.parametrize("cls", [FTSMC, RGFTSMC, NFTSMC, RBFSMC])
def test_sync_makes_the_flight_state_readable_and_reset_clears_it(cls):
    """After a flight, ``sync()`` (which the simulation calls on both backends) writes the
    kernel state into the public attributes: each channel's last surface ``s`` (= telemetry
    0–5), NFTSMC's ESO estimates (z3 = telemetry 6–11), RBF-SMC's weights (f̂ = Wᵀh = telemetry
    6–11); ``reset()`` returns all of it to the fresh state."""
    P = make_params("pixhawk")
    c = cls(ctx_for(P), RG_PIXHAWK) if cls is RGFTSMC else cls(ctx_for(P))
    log = fly(c, P, 0.3)
    c.sync()
    tel = log["tel"][-1]
    assert [ch.s for ch in c.channels] == tel[:6].tolist() and np.abs(tel[:6]).max() > 1e-3
    np.testing.assert_array_equal(c.desired_rpy, log["rpy_d"][-1])
    if cls is NFTSMC:
        assert all(o.started for o in c.eso)
        assert [o.z3 for o in c.eso] == tel[6:12].tolist()
        assert c.eso[0].z1 != 0.0  # x started at 0 and moved toward 1 m
    if cls is RBFSMC:
        fhat = [sum(w * h for w, h in zip(n.w, n.h, strict=True)) for n in c.nets]
        assert np.abs(fhat).max() > 0.0 and any(any(n.w) for n in c.nets)
    c.reset()
    assert all(ch.s == 0.0 for ch in c.channels) and not c.telemetry.any()
    if cls is NFTSMC:
        assert not any(o.started or o.z1 or o.z2 or o.z3 for o in c.eso)
    if cls is RBFSMC:
        assert not any(any(n.w) or any(n.h) for n in c.nets)


def test_a_kernel_controller_and_its_law_module():
    """Each controller is the law of its own module (no twin to keep equal): the compiled
    callback is handed that module, and ``compute`` runs that module's ``step``."""
    from uav_mj.control.kernel import kernel_module

    P = make_params("wrench")
    for cls in (FTSMC, RGFTSMC, NFTSMC, RBFSMC):
        c = cls(ctx_for(P))
        mod = kernel_module(c)
        assert mod.__name__ == cls.__module__ and c._step is mod.step
