"""The compiled sliding-mode kernels equal the Python controllers.

``controllers/compiled/ftsmc.py`` and ``rgftsmc.py`` (building blocks in ``_smc.py``) re-write
``FTSMC.compute`` and ``RGFTSMC.compute`` as numba kernels on the array layouts of
``uav_mj/control/layout.py``. The Python classes are the reference: here both run side by
side, on the nominal parameters MuJoCo derives for ``pixhawk_quad`` (rotor) and ``wrench_quad``
(channel actuators), over 2000-step synthetic streams around a moving reference whose error
amplitude cycles through tiny (inside the non-singular regions ε), exactly zero, moderate,
large (thrust, torque and tilt limits, az_min) and huge values (pitch exactly ±90°, the gimbal
guard, yaw errors that wrap). The attitude measurement follows the previous desired attitude
plus the error, so the attitude errors reach the small and zero regions too.

Every output element (command, desired_rpy, telemetry) is compared at every step to 1e-12,
absolute below 1 and relative above; the kernels use the Python operation order and the
comparison is in fact exact (asserted separately for the building blocks).
"""

from __future__ import annotations

import functools
import math
import zlib
from collections.abc import Callable
from dataclasses import replace
from types import ModuleType

import numpy as np
import pytest

pytest.importorskip("numba")
pytest.importorskip("mujoco")

from controllers import smc
from controllers.compiled import _smc
from controllers.compiled import ftsmc as k_ftsmc
from controllers.compiled import rgftsmc as k_rgftsmc
from controllers.ftsmc import FTSMC, FTSMCGains
from controllers.rgftsmc import RGFTSMC, RGFTSMCGains
from tests.conftest import make_scenario
from uav_mj.control.controller import ControllerContext
from uav_mj.control.layout import (
    A_CLASS,
    A_DIAG,
    A_EST_GAIN,
    A_ISOLATED,
    A_OR_BIAS,
    A_OR_DIST,
    A_OR_GAIN,
    A_T,
    AUX_N,
    M_ACC,
    M_EULER,
    M_OMEGA,
    M_POS,
    M_QUAT,
    M_VEL,
    MEAS_N,
    O_CMD,
    O_RPY,
    O_TEL,
    OUT_N,
    R_ACC,
    R_POS,
    R_VEL,
    R_YAW,
    R_YAW_ACC,
    R_YAW_RATE,
    REF_N,
)
from uav_mj.errors import ConfigError
from uav_mj.params import NominalParams
from uav_mj.rotations import rpy_to_quat
from uav_mj.scene import build_scene
from uav_mj.types import Diagnosis, FaultBounds, Measurement, ReferenceSample

pytestmark = pytest.mark.unit

N = 2000
DT = 0.002
TOL = 1e-12
SEG = 250  # steps per amplitude segment
#: error amplitude per segment: tiny (inside ε), moderate, large, exactly zero, moderate, huge
AMPS = (3e-4, 0.05, 1.5, 0.0, 0.2, 6.0, 1e-5, 0.8)
BOUNDS = FaultBounds(F=(0.5, 0.02, 0.03, 0.01), D=(0.3, 0.5, 0.4, 0.2))
#: Pixhawk attitude gains for RGFTSMC (controllers/README.md); Table 2's need ~100 N·m
#: pitch offsets from ±90° that land inside the gimbal guard (|cos θ| = 6e-17 … 5e-7)
GIMBAL = (0.0, -5e-7, 3e-7, 1e-12)
RG_PIXHAWK = {"delta_att": 8.0, "sigma_att": 6.0, "k_att": 15.0}


@functools.cache
def nominal(airframe: str) -> NominalParams:
    """The parameters the simulation hands its controller (built scene, ``from_model``)."""
    model, _ = build_scene(airframe, make_scenario(airframe).arena)
    return NominalParams.from_model(model, airframe)


def context(airframe: str, knowledge: str = "none", oracle=None,
            bounds: FaultBounds = BOUNDS) -> ControllerContext:
    return ControllerContext(params=nominal(airframe), dt=DT, knowledge=knowledge, bounds=bounds,
                             oracle=oracle if knowledge == "oracle" else None)


def oracle_fn(nu: int) -> Callable[[float], tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """A time-varying fault truth: gains sweep [−0.1, 1.1] (ρ clipped at both ends), biases and
    disturbances cross the bounds (the max picks either side)."""
    idx = np.arange(nu)

    def oracle(t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        gain = 0.5 + 0.6 * np.sin(2.3 * t + idx)
        bias = 0.6 * np.sin(1.7 * t + 2.0 * idx)
        dist = 0.9 * np.sin(1.3 * t + np.arange(4.0))
        return gain, bias, dist

    return oracle


def diag_fn(nu: int) -> Callable[[int, float], Diagnosis | None]:
    """A diagnosis that appears at step 300, varies, disappears again for a while."""

    def diag(k: int, t: float) -> Diagnosis | None:
        if k < 300 or 1200 <= k < 1400:
            return None
        g = 0.5 + 0.6 * np.cos(1.9 * t + np.arange(nu))
        cls = np.where(g < 0.2, 2, np.where(g < 0.9, 1, 0))
        return Diagnosis(est_gain=g, fault_class=cls, isolated=int(np.argmin(g)))

    return diag


@functools.cache
def stream(seed: int) -> dict[str, np.ndarray]:
    """Reference and error signals of one synthetic flight (the attitude part is completed
    step by step from the previous desired attitude)."""
    rng = np.random.default_rng(seed)
    t = np.arange(N) * DT
    w = np.array([0.8, 0.6, 1.1])
    a = np.array([1.5, 1.0, 0.5])
    ph = rng.uniform(0, 2 * np.pi, 3)
    ref = np.zeros((N, REF_N))
    ref[:, R_POS:R_POS + 3] = a * np.sin(np.outer(t, w) + ph) + [0.0, 0.0, 1.0]
    ref[:, R_VEL:R_VEL + 3] = a * w * np.cos(np.outer(t, w) + ph)
    ref[:, R_ACC:R_ACC + 3] = -a * w * w * np.sin(np.outer(t, w) + ph)
    # a yaw ramp that crosses ±π several times, plus a wobble
    ref[:, R_YAW] = 2.0 * t + 0.3 * np.sin(3.0 * t) - 1.0
    ref[:, R_YAW_RATE] = 2.0 + 0.9 * np.cos(3.0 * t)
    ref[:, R_YAW_ACC] = -2.7 * np.sin(3.0 * t)
    amp = np.array([AMPS[(k // SEG) % len(AMPS)] for k in range(N)])[:, None]
    smooth = lambda f: np.sin(np.outer(t, f) + rng.uniform(0, 6, 3))  # noqa: E731
    err = {
        "pos": amp * (smooth([1.3, 2.1, 0.7]) + 0.3 * rng.standard_normal((N, 3))),
        "vel": amp * (2.0 * smooth([1.9, 0.9, 2.6]) + 0.5 * rng.standard_normal((N, 3))),
        "att": np.minimum(amp, 1.0) * (smooth([3.1, 2.3, 1.7]) + 0.2 * rng.standard_normal((N, 3))),
        "omega": np.minimum(amp, 3.0) * (3.0 * smooth([2.9, 3.7, 1.1])
                                         + rng.standard_normal((N, 3))),
        "acc": rng.standard_normal((N, 3)),
    }
    # the gimbal guard |cos θ| < 1e-6, on either side of ±90°, for a few steps of the huge
    # segment
    gimbal = np.zeros(N)
    huge = [k for k in range(N) if AMPS[(k // SEG) % len(AMPS)] == 6.0]
    for j, k in enumerate(huge[10:240:23]):
        gimbal[k] = (-1.0) ** j * (0.5 * math.pi + GIMBAL[j % len(GIMBAL)])
    return {"ref": ref, "amp": amp[:, 0], "gimbal": gimbal, **err}


def seed_of(*names: str) -> int:
    """A stable seed per case (``hash`` of a str changes between processes)."""
    return zlib.crc32(" ".join(names).encode()) % 1000


def wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def fly(ctrl, kernel: ModuleType, *, seed: int = 0, n: int = N, k0: int = 0,
        oracle=None, diag=None, P=None, S=None) -> dict[str, np.ndarray]:
    """Run ``ctrl.compute`` and ``kernel.step`` on the same stream (steps k0 … k0 + n − 1).

    Returns the Python and kernel outputs, (n, 4 + 3 + ntel) each, and the position errors.
    """
    sig = stream(seed)
    if P is None:
        P, S = kernel.pack(ctrl)
    ntel = len(ctrl.telemetry_names)
    nu = ctrl.params.nu
    meas, ref = Measurement(), ReferenceSample()
    M, R, A = np.zeros(MEAS_N), np.zeros(REF_N), np.zeros(AUX_N)
    O = np.full(OUT_N, np.nan)  # untouched entries must stay NaN
    py = np.zeros((n, 7 + ntel))
    kn = np.zeros((n, 7 + ntel))
    epos = np.zeros((n, 3))
    rpy_prev = (0.0, 0.0, 0.0)
    for j in range(n):
        k = k0 + j
        t = k * DT
        r = sig["ref"][k]
        pos = r[R_POS:R_POS + 3] + sig["pos"][k]
        vel = r[R_VEL:R_VEL + 3] + sig["vel"][k]
        ea = sig["att"][k]
        roll = rpy_prev[0] + ea[0]
        pitch = sig["gimbal"][k] if sig["gimbal"][k] else rpy_prev[1] + ea[1]
        yaw = wrap(r[R_YAW] + 3.0 * ea[2])
        meas.t = t
        meas.pos_w[:] = pos
        meas.vel_w[:] = vel
        meas.euler_rpy[:] = (roll, pitch, yaw)
        meas.quat_wxyz[:] = rpy_to_quat(roll, pitch, yaw)
        meas.omega_b[:] = sig["omega"][k]
        meas.acc_b[:] = sig["acc"][k]
        ref.pos_w[:] = r[R_POS:R_POS + 3]
        ref.vel_w[:] = r[R_VEL:R_VEL + 3]
        ref.acc_w[:] = r[R_ACC:R_ACC + 3]
        ref.yaw, ref.yaw_rate, ref.yaw_acc = r[R_YAW], r[R_YAW_RATE], r[R_YAW_ACC]
        M[M_POS:M_POS + 3] = meas.pos_w
        M[M_VEL:M_VEL + 3] = meas.vel_w
        M[M_EULER:M_EULER + 3] = meas.euler_rpy
        M[M_QUAT:M_QUAT + 4] = meas.quat_wxyz
        M[M_OMEGA:M_OMEGA + 3] = meas.omega_b
        M[M_ACC:M_ACC + 3] = meas.acc_b
        R[:] = r
        A[:] = 0.0
        A[A_T] = t
        A[A_ISOLATED] = -1.0
        if oracle is not None:
            g, b, d = oracle(t)
            A[A_OR_GAIN:A_OR_GAIN + nu] = g
            A[A_OR_BIAS:A_OR_BIAS + nu] = b
            A[A_OR_DIST:A_OR_DIST + 4] = d
        dg = diag(k, t) if diag is not None else None
        if dg is not None:
            A[A_DIAG] = 1.0
            A[A_EST_GAIN:A_EST_GAIN + nu] = dg.est_gain
            A[A_CLASS:A_CLASS + nu] = dg.fault_class
            A[A_ISOLATED] = dg.isolated
        u = ctrl.compute(t, meas, ref, dg)
        kernel.step(P, S, M, R, A, O)
        py[j, :4] = u
        py[j, 4:7] = ctrl.desired_rpy
        py[j, 7:] = ctrl.telemetry
        kn[j, :4] = O[O_CMD:O_CMD + 4]
        kn[j, 4:7] = O[O_RPY:O_RPY + 3]
        kn[j, 7:] = O[O_TEL:O_TEL + ntel]
        epos[j] = pos - r[R_POS:R_POS + 3]
        rpy_prev = tuple(ctrl.desired_rpy.tolist())
    untouched = np.r_[O[O_CMD + 4:O_RPY], O[O_TEL + ntel:]]
    assert np.isnan(untouched).all(), "the kernel wrote outside its outputs"
    return {"py": py, "kernel": kn, "epos": epos, "P": P, "S": S}


def assert_equal(res: dict[str, np.ndarray], what: str) -> None:
    py, kn = res["py"], res["kernel"]
    assert np.isfinite(py).all(), what
    bad = np.abs(kn - py) > TOL * np.maximum(1.0, np.abs(py))
    if bad.any():
        k, c = np.argwhere(bad)[0]
        raise AssertionError(f"{what}: step {k} column {c}: kernel {kn[k, c]!r} python "
                             f"{py[k, c]!r} ({bad.sum()} mismatches)")


def assert_coverage(ctrl, res: dict[str, np.ndarray], eps_pos: float) -> None:
    """The stream really reached the limits and the non-singular region."""
    py = res["py"]
    fz = py[:, 0]
    assert (fz == ctrl.fz_max).any(), "thrust clip never hit"
    tau = py[:, 1:4]
    assert (tau == np.array(ctrl.tau_hi)).any() and (tau == np.array(ctrl.tau_lo)).any()
    assert (np.abs(tau) < np.array(ctrl.tau_hi)).any(axis=0).all()
    # total tilt of the commanded thrust: cos = cos φ_d cos θ_d (eq. 28)
    tilt = np.arccos(np.cos(py[:, 4]) * np.cos(py[:, 5])).max()
    assert tilt >= math.atan(ctrl.tan_tilt) - 1e-7, "tilt limit never reached"
    e = np.abs(res["epos"])
    assert ((e > 0.0) & (e < eps_pos)).any() and (e == 0.0).any()
    assert (e > 1.0).any()


# ------------------------------------------------------------------------------ building blocks


def test_building_blocks_bit_equal():
    rng = np.random.default_rng(1)
    vals = np.r_[0.0, -0.0, 1e-300, -1e-300, 0.02, -0.02, 0.01, 1e-3, -1e-3, 1.0, -1.0, 1e6,
                 rng.standard_normal(60) * np.logspace(-5, 2, 60)]
    for s in vals:
        s = float(s)
        assert _smc.sgn(s) == smc.sgn(s)
        for w in (0.3, 1.0, 0.015):
            assert _smc.sat(s, w) == smc.sat(s, w)
            assert _smc.theta(s, w) == smc.theta(s, w)
            f_sat = smc.switching_function("sat", w)
            f_th = smc.switching_function("theta", w)
            assert _smc.switch(_smc.SW_SAT, 1.0 / w, s) == f_sat(s)
            assert _smc.switch(_smc.SW_THETA, w, s) == f_th(s)
        assert _smc.switch(_smc.SW_SGN, 0.0, s) == smc.sgn(s)
        for a in (0.6, 13 / 15, 1.3):
            assert _smc.signed_pow(s, a) == smc.signed_pow(s, a)
        for a, eps in ((0.6, 0.02), (13 / 15, 1e-3), (0.6, 0.01)):
            k3, k4 = smc.nonsingular_gains(a, eps)
            assert _smc.nonsingular_gains(a, eps) == (k3, k4)
            assert _smc.nonsingular_power(s, a, eps, k3, k4) == smc.nonsingular_power(
                s, a, eps, k3, k4)
        assert _smc.wrap(s * 20.0) == smc.wrap(s * 20.0)
    for a in (-math.pi, math.pi, 3 * math.pi, -5 * math.pi, 2 * math.pi, 0.0, -0.0):
        assert _smc.wrap(a) == smc.wrap(a)
    for _ in range(300):
        ax, ay = rng.standard_normal(2) * rng.choice([0.1, 5.0, 50.0])
        az = rng.standard_normal() * 20.0
        yaw = rng.uniform(-7, 7)
        args = (ax, ay, az, yaw, 0.625, math.tan(math.radians(35.0)), 0.981)
        assert _smc.thrust_and_attitude(*args) == smc.thrust_and_attitude(*args)
    d = smc.FilteredDerivative(0.02, DT)
    S = np.zeros(3)
    for x in rng.standard_normal(50):
        assert _smc.fd_update(S, 0, d.a, d.b, float(x)) == d.update(float(x))


def test_sensed_state_bit_equal():
    rng = np.random.default_rng(2)
    M = np.zeros(MEAS_N)
    meas = Measurement()
    for k in range(400):
        e = rng.standard_normal(3) * 1.5
        if k % 50 == 0:  # the gimbal guard
            e[1] = math.copysign(0.5 * math.pi + GIMBAL[(k // 50) % len(GIMBAL)], e[1])
        meas.pos_w[:], meas.vel_w[:] = rng.standard_normal(3), rng.standard_normal(3)
        meas.euler_rpy[:], meas.omega_b[:] = e, rng.standard_normal(3) * 4
        M[M_POS:M_POS + 3], M[M_VEL:M_VEL + 3] = meas.pos_w, meas.vel_w
        M[M_EULER:M_EULER + 3], M[M_OMEGA:M_OMEGA + 3] = meas.euler_rpy, meas.omega_b
        assert _smc.sensed_state(M) == smc.CascadeBase.state(meas)


# ------------------------------------------------------------------------------ FTSMC

FT_PER_AXIS = {
    "alpha_pos": (2.0, 2.5, 3.0), "beta_pos": (0.7, 0.5, 0.9), "k1_pos": (2.5, 2.0, 3.5),
    "k2_pos": (0.8, 0.3, 1.2), "D_pos": (0.0, 0.2, 0.4), "epsilon_pos": (0.02, 0.05, 0.01),
    "delta_pos": (0.3, 0.2, 0.5), "alpha_att": (12.0, 10.0, 6.0), "beta_att": (2.0, 3.0, 1.0),
    "k1_att": (12.0, 12.0, 6.0), "k2_att": (4.0, 3.0, 2.0), "D_att": (1.0, 0.5, 0.0),
    "epsilon_att": (0.01, 0.02, 0.005), "delta_att": (1.0, 3.0, 0.5), "p_att": 7, "q_att": 5,
    "r_att": 0.7,
}


@pytest.mark.parametrize("airframe", ["pixhawk_quad", "wrench_quad"])
@pytest.mark.parametrize("deriv", ["zero", "rate", "filtered"])
@pytest.mark.parametrize("switching", ["sgn", "sat"])
def test_ftsmc_equals_python(airframe, deriv, switching):
    g = FTSMCGains(switching=switching, attitude_derivative=deriv)
    ctrl = FTSMC(context(airframe), g)
    ctrl.reset()
    res = fly(ctrl, k_ftsmc, seed=seed_of(airframe, deriv, switching))
    assert_equal(res, f"ftsmc {airframe} {switching} {deriv}")
    assert_coverage(ctrl, res, 0.02)


@pytest.mark.parametrize("airframe", ["pixhawk_quad", "wrench_quad"])
@pytest.mark.parametrize("switching", ["sgn", "sat", "theta"])
def test_ftsmc_per_axis_gains(airframe, switching):
    # "theta" is not in FTSMCGains' Literal but FTSMC accepts it (delta_* as τ): mirrored too
    g = FTSMCGains(switching=switching, attitude_derivative="filtered", deriv_tau=0.05,
                   max_tilt=math.radians(50.0), **FT_PER_AXIS)
    ctrl = FTSMC(context(airframe), g)
    res = fly(ctrl, k_ftsmc, seed=7)
    assert_equal(res, f"ftsmc per-axis {airframe} {switching}")
    assert_coverage(ctrl, res, 0.01)


# ------------------------------------------------------------------------------ RGFTSMC


DERIVS = ("zero", "rate", "filtered")
KNOWLEDGE = ("none", "bounds", "oracle", "estimated")
SWITCHING = ("theta", "sat", "sgn")


def rg_gains(airframe: str, **kw) -> RGFTSMCGains:
    base = RG_PIXHAWK if airframe == "pixhawk_quad" else {}
    return RGFTSMCGains(**{**base, **kw})


def rg_controller(airframe: str, knowledge: str, **kw) -> tuple[RGFTSMC, dict]:
    nu = nominal(airframe).nu
    orc = oracle_fn(nu) if knowledge == "oracle" else None
    ctrl = RGFTSMC(context(airframe, knowledge, orc), rg_gains(airframe, **kw))
    ctrl.reset()
    return ctrl, {"oracle": orc, "diag": diag_fn(nu) if knowledge == "estimated" else None}


@pytest.mark.parametrize("airframe", ["pixhawk_quad", "wrench_quad"])
@pytest.mark.parametrize("knowledge", KNOWLEDGE)
@pytest.mark.parametrize("switching", SWITCHING)
def test_rgftsmc_equals_python(airframe, knowledge, switching):
    # every attitude_derivative mode meets every knowledge mode and every switching function
    deriv = DERIVS[(KNOWLEDGE.index(knowledge) + SWITCHING.index(switching)) % 3]
    ctrl, extra = rg_controller(airframe, knowledge, switching=switching,
                                attitude_derivative=deriv)
    res = fly(ctrl, k_rgftsmc, seed=seed_of(airframe, knowledge, switching), **extra)
    assert_equal(res, f"rgftsmc {airframe} {knowledge} {switching} {deriv}")
    assert_coverage(ctrl, res, 1e-3)
    rho = res["py"][:, 13:17]
    if airframe == "wrench_quad" and knowledge in ("oracle", "estimated"):
        # ρ really varies and is clipped at both ends
        assert (rho == 0.0).any() and (rho == ctrl.gains.rho_max).any()
        assert ((rho > 0.0) & (rho < ctrl.gains.rho_max)).any()
    else:
        assert (rho == 0.0).all()


@pytest.mark.parametrize("airframe", ["pixhawk_quad", "wrench_quad"])
@pytest.mark.parametrize("knowledge", ["oracle", "estimated"])
def test_rgftsmc_per_axis_and_mixed_switching(airframe, knowledge):
    ctrl, extra = rg_controller(
        airframe, knowledge, switching="sat", switching_pos="theta", tau=0.05, Delta=0.5,
        delta_pos=(1.0, 1.5, 2.0), sigma_pos=(1.0, 0.5, 2.0), k_pos=(5.0, 4.0, 6.0),
        eta_pos=(0.1, 0.0, 0.3), epsilon_pos=0.01, m_att=5, n_att=3, rho_max=0.6,
        delta_att=(8.0, 9.0, 5.0), sigma_att=(6.0, 6.5, 3.0), k_att=(15.0, 14.0, 8.0),
        eta_att=(0.1, 0.2, 0.0), attitude_derivative="filtered", deriv_tau=0.01)
    res = fly(ctrl, k_rgftsmc, seed=11, **extra)
    assert_equal(res, f"rgftsmc per-axis {airframe} {knowledge}")
    assert_coverage(ctrl, res, 0.01)


def test_rgftsmc_zero_bounds_oracle():
    """Oracle with zero bounds: F, D come from the truth alone (max picks |f|, |d|)."""
    nu = nominal("wrench_quad").nu
    orc = oracle_fn(nu)
    ctrl = RGFTSMC(context("wrench_quad", "oracle", orc, FaultBounds()),
                   rg_gains("wrench_quad", switching="sgn"))
    assert_equal(fly(ctrl, k_rgftsmc, seed=5, n=800, oracle=orc), "oracle, zero bounds")


# ------------------------------------------------------------------------------ reset, packing


@pytest.mark.parametrize("kernel", ["ftsmc", "rgftsmc"])
def test_reset_semantics(kernel):
    """pack after reset = pack of a fresh controller, and that state flies like a fresh one;
    pack in mid-flight captures the filter state (the kernel continues seamlessly)."""
    km = k_ftsmc if kernel == "ftsmc" else k_rgftsmc

    def make():
        if kernel == "ftsmc":
            return FTSMC(context("pixhawk_quad"), FTSMCGains(attitude_derivative="filtered"))
        return rg_controller("wrench_quad", "bounds", attitude_derivative="filtered")[0]

    used, fresh = make(), make()
    P0, S0 = km.pack(fresh)
    assert not S0.any(), "reset state: filters at zero, not started"
    fly(used, km, n=700)
    _, S_mid = km.pack(used)
    assert S_mid[_smc.FD_STARTED] == 1.0 and S_mid.any()
    used.reset()
    P1, S1 = km.pack(used)
    np.testing.assert_array_equal(P1, P0)
    np.testing.assert_array_equal(S1, S0)
    # the reset state against a never-flown controller, over a stream that starts mid-flight
    res = fly(make(), km, k0=700, n=600, P=P1, S=S1)
    assert_equal(res, f"{kernel} after reset")
    # hand-over in mid-flight: Python flies 500 steps, then pack and both continue
    ctrl = make()
    fly(ctrl, km, n=500)
    P2, S2 = km.pack(ctrl)
    assert_equal(fly(ctrl, km, k0=500, n=600, P=P2, S=S2), f"{kernel} hand-over")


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
    # the Python class checks bounds for ≥ 0 only: NaN and inf pass it, the kernel refuses them
    {"bounds": FaultBounds(F=(float("nan"), 0.0, 0.0, 0.0))},
    {"bounds": FaultBounds(D=(0.0, float("inf"), 0.0, 0.0))}, {"knowledge": "psychic"},
]


@pytest.mark.parametrize("bad", BAD_FTSMC, ids=lambda b: ",".join(b))
def test_bad_ftsmc_gains_refused(bad):
    with pytest.raises(ConfigError):
        k_ftsmc.pack(FTSMC(context("pixhawk_quad"), replace(FTSMCGains(), **bad)))


@pytest.mark.parametrize("bad", BAD_RGFTSMC, ids=lambda b: ",".join(
    f"{k}={v}" if k != "gains" else ",".join(v) for k, v in b.items()))
def test_bad_rgftsmc_gains_refused(bad):
    with pytest.raises(ConfigError):
        ctx = replace(context("wrench_quad", "bounds"), **{k: v for k, v in bad.items()
                                                           if k != "gains"})
        k_rgftsmc.pack(RGFTSMC(ctx, RGFTSMCGains(**bad.get("gains", {}))))


def test_pack_refuses_what_it_cannot_mirror():
    ft = FTSMC(context("pixhawk_quad"))
    rg = RGFTSMC(context("wrench_quad"))
    with pytest.raises(ConfigError):
        k_ftsmc.pack(rg)
    with pytest.raises(ConfigError):
        k_rgftsmc.pack(ft)
    # an object altered after construction, in ways compute would follow silently
    for mutate in (
        lambda c: setattr(c.channels[4], "sw", lambda s: math.tanh(s)),
        lambda c: setattr(c.channels[1], "alpha", float("nan")),
        lambda c: setattr(c, "attitude_derivative", "exact"),
        lambda c: setattr(c, "channels", c.channels[:5]),
        lambda c: setattr(c, "D", (1.0,) * 5),
    ):
        c = FTSMC(context("pixhawk_quad"))
        mutate(c)
        with pytest.raises(ConfigError):
            k_ftsmc.pack(c)
    c = RGFTSMC(context("wrench_quad", "bounds"))
    object.__setattr__(c.gains, "rho_max", 1.5)  # frozen dataclass, forced
    with pytest.raises(ConfigError):
        k_rgftsmc.pack(c)
