"""The compiled NFTSMC and RBF-SMC kernels equal the Python controllers.

``controllers/compiled/nftsmc.py`` and ``rbf_smc.py`` re-write ``NFTSMC.compute`` (NFTSM laws
and six linear ESOs) and ``RBFSMC.compute`` (SMC with six adaptive RBF networks) as numba
kernels on the array layouts of ``uav_mj/control/layout.py``. The Python classes are the
reference: both run side by side, as in ``tests/test_compiled_smc.py``, on the nominal
parameters of ``pixhawk_quad`` (rotor) and ``wrench_quad`` (channel actuators), over 2000-step
synthetic streams whose error amplitude cycles through tiny, exactly zero, moderate, large
(thrust, torque and tilt limits; adaptation frozen) and huge values (pitch at ±90°, the gimbal
guard; yaw errors that wrap). Every output element (command, desired_rpy, telemetry) is compared
at every step to 1e-12, and the kernel state (ESO estimates, network weights and hidden layers,
filters) against the Python object's at the end; on Python 3.11 the comparison is exact.

Both controllers ignore the fault knowledge: every case runs under one of the four modes with
the oracle truth and a diagnosis fed to both sides, and the kernel must not read them. Then: the
reset semantics, ``unpack`` (a kernel flight handed back to Python continues identically),
refusals, and one flight per controller on both ``sim.backend`` values (faults at 0.3 s).
"""

from __future__ import annotations

import functools
import math
import sys
import zlib
from collections.abc import Callable
from types import ModuleType

import numpy as np
import pytest

pytest.importorskip("numba")
pytest.importorskip("mujoco")

from controllers.compiled import _smc
from controllers.compiled import nftsmc as k_nft
from controllers.compiled import rbf_smc as k_rbf
from controllers.nftsmc import NFTSMC
from controllers.rbf_smc import RBFSMC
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
from uav_mj.sensors import PIXHAWK_MOCAP_NOISE
from uav_mj.simulation import Simulation
from uav_mj.types import Diagnosis, FaultBounds, Measurement, ReferenceSample

pytestmark = pytest.mark.unit

N = 2000
DT = 0.002
TOL = 1e-12
#: bit for bit where Python sums floats left to right (3.12 compensates: last-bit differences)
EXACT = sys.version_info < (3, 12)
SEG = 250  # steps per amplitude segment
#: error amplitude per segment: tiny, moderate, large, exactly zero, moderate, huge, tiny, large
AMPS = (3e-4, 0.05, 1.5, 0.0, 0.2, 6.0, 1e-5, 0.8)
#: pitch offsets from ±90° that land inside the gimbal guard (|cos θ| < 1e-6)
GIMBAL = (0.0, -5e-7, 3e-7, 1e-12)
AIRFRAMES = ("pixhawk_quad", "wrench_quad")
KNOWLEDGE = ("none", "bounds", "oracle", "estimated")
DERIVS = ("zero", "rate", "filtered")
BOUNDS = FaultBounds(F=(0.5, 0.02, 0.03, 0.01), D=(0.3, 0.5, 0.4, 0.2))


# ------------------------------------------------------------------------------ harness


@functools.cache
def nominal(airframe: str) -> NominalParams:
    """The parameters the simulation hands its controller (built scene, ``from_model``)."""
    model, _ = build_scene(airframe, make_scenario(airframe).arena)
    return NominalParams.from_model(model, airframe)


def oracle_fn(nu: int) -> Callable[[float], tuple[np.ndarray, np.ndarray, np.ndarray]]:
    idx = np.arange(nu)

    def oracle(t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return (0.5 + 0.6 * np.sin(2.3 * t + idx), 0.6 * np.sin(1.7 * t + 2.0 * idx),
                0.9 * np.sin(1.3 * t + np.arange(4.0)))

    return oracle


def diag_fn(nu: int) -> Callable[[int, float], Diagnosis | None]:
    def diag(k: int, t: float) -> Diagnosis | None:
        if k < 300 or 1200 <= k < 1400:
            return None
        g = 0.5 + 0.6 * np.cos(1.9 * t + np.arange(nu))
        return Diagnosis(est_gain=g, fault_class=np.where(g < 0.2, 2, np.where(g < 0.9, 1, 0)),
                         isolated=int(np.argmin(g)))

    return diag


def build(cls: type, airframe: str, knowledge: str = "none", **gains) -> tuple[object, dict]:
    """A reset controller and the knowledge inputs (oracle, diagnosis) of its mode."""
    nu = nominal(airframe).nu
    orc = oracle_fn(nu) if knowledge == "oracle" else None
    ctx = ControllerContext(params=nominal(airframe), dt=DT, knowledge=knowledge, bounds=BOUNDS,
                            oracle=orc)
    ctrl = cls(ctx, cls.Gains(**gains))
    ctrl.reset()
    return ctrl, {"oracle": orc, "diag": diag_fn(nu) if knowledge == "estimated" else None}


@functools.cache
def stream(seed: int) -> dict[str, np.ndarray]:
    """Reference and error signals of one synthetic flight (the attitude is completed step by
    step from the previous desired attitude, so attitude errors get small and zero too)."""
    rng = np.random.default_rng(seed)
    t = np.arange(N) * DT
    w, a = np.array([0.8, 0.6, 1.1]), np.array([1.5, 1.0, 0.5])
    arg = np.outer(t, w) + rng.uniform(0, 2 * np.pi, 3)
    ref = np.zeros((N, REF_N))
    ref[:, R_POS:R_POS + 3] = a * np.sin(arg) + [0.0, 0.0, 1.0]
    ref[:, R_VEL:R_VEL + 3] = a * w * np.cos(arg)
    ref[:, R_ACC:R_ACC + 3] = -a * w * w * np.sin(arg)
    ref[:, R_YAW] = 2.0 * t + 0.3 * np.sin(3.0 * t) - 1.0  # crosses ±π several times
    ref[:, R_YAW_RATE] = 2.0 + 0.9 * np.cos(3.0 * t)
    ref[:, R_YAW_ACC] = -2.7 * np.sin(3.0 * t)
    amp = np.array([AMPS[(k // SEG) % len(AMPS)] for k in range(N)])[:, None]
    smooth = lambda f: np.sin(np.outer(t, f) + rng.uniform(0, 6, 3))  # noqa: E731
    sig = {
        "ref": ref,
        "pos": amp * (smooth([1.3, 2.1, 0.7]) + 0.3 * rng.standard_normal((N, 3))),
        "vel": amp * (2.0 * smooth([1.9, 0.9, 2.6]) + 0.5 * rng.standard_normal((N, 3))),
        "att": np.minimum(amp, 1.0) * (smooth([3.1, 2.3, 1.7]) + 0.2 * rng.standard_normal((N, 3))),
        "omega": np.minimum(amp, 3.0) * (3.0 * smooth([2.9, 3.7, 1.1])
                                         + rng.standard_normal((N, 3))),
        "acc": rng.standard_normal((N, 3)),
        "gimbal": np.zeros(N),
    }
    huge = [k for k in range(N) if AMPS[(k // SEG) % len(AMPS)] == 6.0]
    # far below the reference, then far above it: the thrust limit and the az_min floor (both
    # freeze the z network of RBF-SMC) in every stream, whatever the random signs
    sig["pos"][huge[:100], 2] = -np.abs(sig["pos"][huge[:100], 2]) - 3.0
    sig["pos"][huge[100:200], 2] = np.abs(sig["pos"][huge[100:200], 2]) + 3.0
    for j, k in enumerate(huge[10:240:23]):
        sig["gimbal"][k] = (-1.0) ** j * (0.5 * math.pi + GIMBAL[j % len(GIMBAL)])
    return sig


def seed_of(*names: object) -> int:
    return zlib.crc32(" ".join(map(str, names)).encode()) % 1000


def wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def fly(ctrl, kernel: ModuleType | None, *, seed: int = 0, n: int = N, k0: int = 0,
        oracle=None, diag=None, P=None, S=None,
        rpy0: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> dict[str, np.ndarray]:
    """``ctrl.compute`` and ``kernel.step`` on the same stream, steps k0 … k0 + n − 1 (the
    kernel is skipped with ``kernel=None``; with ``ctrl=None`` the kernel flies alone).
    ``rpy0``: the desired attitude of the step before k0 (the attitude measurement follows it).

    Returns the outputs (n, 7 + 12): [command (4), desired_rpy, telemetry], the position errors,
    the kernel's final ``P, S`` and ``out``.
    """
    sig = stream(seed)
    if kernel is not None and P is None:
        P, S = kernel.pack(ctrl)
    nu = 4 if ctrl is None else ctrl.params.nu
    meas, ref = Measurement(), ReferenceSample()
    M, R, A = np.zeros(MEAS_N), np.zeros(REF_N), np.zeros(AUX_N)
    O = np.full(OUT_N, np.nan)  # untouched entries must stay NaN
    py, kn = np.zeros((n, 19)), np.zeros((n, 19))
    epos = np.zeros((n, 3))
    rpy_prev = rpy0
    for j in range(n):
        k = k0 + j
        t = k * DT
        r = sig["ref"][k]
        pos = r[R_POS:R_POS + 3] + sig["pos"][k]
        ea = sig["att"][k]
        roll = rpy_prev[0] + ea[0]
        pitch = sig["gimbal"][k] if sig["gimbal"][k] else rpy_prev[1] + ea[1]
        yaw = wrap(r[R_YAW] + 3.0 * ea[2])
        meas.t = t
        meas.pos_w[:] = pos
        meas.vel_w[:] = r[R_VEL:R_VEL + 3] + sig["vel"][k]
        meas.euler_rpy[:] = (roll, pitch, yaw)
        meas.quat_wxyz[:] = rpy_to_quat(roll, pitch, yaw)
        meas.omega_b[:] = sig["omega"][k]
        meas.acc_b[:] = sig["acc"][k]
        ref.pos_w[:] = r[R_POS:R_POS + 3]
        ref.vel_w[:] = r[R_VEL:R_VEL + 3]
        ref.acc_w[:] = r[R_ACC:R_ACC + 3]
        ref.yaw, ref.yaw_rate, ref.yaw_acc = r[R_YAW], r[R_YAW_RATE], r[R_YAW_ACC]
        M[M_POS:M_POS + 3], M[M_VEL:M_VEL + 3] = meas.pos_w, meas.vel_w
        M[M_EULER:M_EULER + 3], M[M_QUAT:M_QUAT + 4] = meas.euler_rpy, meas.quat_wxyz
        M[M_OMEGA:M_OMEGA + 3], M[M_ACC:M_ACC + 3] = meas.omega_b, meas.acc_b
        R[:] = r
        A[:] = 0.0
        A[A_T] = t
        A[A_ISOLATED] = -1.0
        if oracle is not None:
            g, b, d = oracle(t)
            A[A_OR_GAIN:A_OR_GAIN + nu], A[A_OR_BIAS:A_OR_BIAS + nu] = g, b
            A[A_OR_DIST:A_OR_DIST + 4] = d
        dg = diag(k, t) if diag is not None else None
        if dg is not None:
            A[A_DIAG] = 1.0
            A[A_EST_GAIN:A_EST_GAIN + nu] = dg.est_gain
            A[A_CLASS:A_CLASS + nu] = dg.fault_class
            A[A_ISOLATED] = dg.isolated
        if ctrl is not None:
            py[j, :4] = ctrl.compute(t, meas, ref, dg)
            py[j, 4:7] = ctrl.desired_rpy
            py[j, 7:] = ctrl.telemetry
        if kernel is not None:
            kernel.step(P, S, M, R, A, O)
            kn[j, :4] = O[O_CMD:O_CMD + 4]
            kn[j, 4:7] = O[O_RPY:O_RPY + 3]
            kn[j, 7:] = O[O_TEL:O_TEL + 12]
        epos[j] = pos - r[R_POS:R_POS + 3]
        rpy_prev = tuple((py if ctrl is not None else kn)[j, 4:7].tolist())
    if kernel is not None:
        assert np.isnan(np.r_[O[O_CMD + 4:O_RPY], O[O_TEL + 12:]]).all(), "wrote outside out"
    return {"py": py, "kernel": kn, "epos": epos, "P": P, "S": S, "out": O}


def assert_equal(py: np.ndarray, kn: np.ndarray, what: str) -> None:
    """Within 1e-12 (absolute below 1, relative above) everywhere; identical on 3.11."""
    assert np.isfinite(py).all(), what
    bad = np.abs(kn - py) > TOL * np.maximum(1.0, np.abs(py))
    if EXACT:
        bad |= kn != py
    if bad.any():
        k, c = np.argwhere(bad)[0]
        raise AssertionError(f"{what}: step {k} column {c}: kernel {kn[k, c]!r} python "
                             f"{py[k, c]!r} ({bad.sum()} mismatches)")


def assert_flown_equal(ctrl, kernel: ModuleType, res: dict, what: str) -> None:
    """Outputs equal, and the kernel's final state is the Python object's (``pack`` reads it)."""
    assert_equal(res["py"], res["kernel"], what)
    P, S = kernel.pack(ctrl)
    np.testing.assert_array_equal(P, res["P"], err_msg=f"{what}: P changed in flight")
    assert_equal(S[None], res["S"][None], f"{what}: final state")


def assert_coverage(ctrl, res: dict) -> None:
    """The stream reached the limits (so RBF's adaptation was frozen on some steps and ran on
    others, channel by channel), exact zeros and the gimbal guard."""
    py = res["py"]
    assert (py[:, 0] == ctrl.fz_max).any() and (py[:, 0] < ctrl.fz_max).any()
    tau = py[:, 1:4]
    clipped = (tau == np.array(ctrl.tau_hi)) | (tau == np.array(ctrl.tau_lo))
    assert clipped.any(axis=0).all() and (~clipped).any(axis=0).all()
    tilt = np.arccos(np.cos(py[:, 4]) * np.cos(py[:, 5])).max()
    assert tilt >= math.atan(ctrl.tan_tilt) - 1e-7, "tilt limit never reached"
    e = np.abs(res["epos"])
    assert (e == 0.0).any() and ((e > 0.0) & (e < 1e-3)).any() and (e > 1.0).any()


# ------------------------------------------------------------------------------ NFTSMC


@pytest.mark.parametrize("airframe", AIRFRAMES)
@pytest.mark.parametrize("deriv", DERIVS)
@pytest.mark.parametrize("switching", ["sgn", "sat", "theta"])
def test_nftsmc_equals_python(airframe, deriv, switching):
    knowledge = KNOWLEDGE[(DERIVS.index(deriv) + AIRFRAMES.index(airframe)) % 4]
    ctrl, extra = build(NFTSMC, airframe, knowledge, switching=switching,
                        attitude_derivative=deriv)
    what = f"nftsmc {airframe} {switching} {deriv} {knowledge}"
    res = fly(ctrl, k_nft, seed=seed_of(airframe, deriv, switching), **extra)
    assert_flown_equal(ctrl, k_nft, res, what)
    assert_coverage(ctrl, res)
    assert (res["py"][:, 13:19] != 0.0).any(axis=0).all(), "ESO estimates never moved"


NFT_PER_AXIS = {
    "alpha_pos": (2.0, 1.5, 3.0), "beta_pos": (1.5, 1.0, 2.5), "gamma1_pos": 1.5,
    "gamma2_pos": 1.2, "k_pos": (2.0, 3.0, 1.5), "k2_pos": (1.0, 0.5, 2.0), "r_pos": 0.7,
    "eta_pos": (0.2, 0.0, 0.4), "delta_pos": (0.05, 0.1, 0.02), "omega_pos": (10.0, 8.0, 15.0),
    "alpha_att": (2.0, 3.0, 1.0), "beta_att": (10.0, 8.0, 5.0), "gamma1_att": 2.5,
    "gamma2_att": 1.7, "k_att": (40.0, 30.0, 20.0), "k2_att": (10.0, 5.0, 3.0), "r_att": 0.3,
    "eta_att": (1.0, 0.5, 0.0), "delta_att": (0.02, 0.05, 0.1), "omega_att": (25.0, 20.0, 12.0),
    "max_tilt": math.radians(50.0), "deriv_tau": 0.05, "attitude_derivative": "filtered",
}


@pytest.mark.parametrize("airframe", AIRFRAMES)
def test_nftsmc_per_axis_gains(airframe):
    ctrl, extra = build(NFTSMC, airframe, "oracle", **NFT_PER_AXIS)
    res = fly(ctrl, k_nft, seed=17, **extra)
    assert_flown_equal(ctrl, k_nft, res, f"nftsmc per-axis {airframe}")
    assert_coverage(ctrl, res)


def test_nt_surface_bit_equal():
    """The NFTSM block at the singular points e = 0, ė = 0, subnormals, and far out."""
    ctrl, _ = build(NFTSMC, "wrench_quad", **NFT_PER_AXIS)
    P, _ = k_nft.pack(ctrl)
    rng = np.random.default_rng(4)
    vals = np.r_[0.0, -0.0, 5e-324, -5e-324, 1e-300, -1e-300, 1e-8, -1e-3, 1.0, -7.0, 1e3,
                 rng.standard_normal(30) * np.logspace(-6, 2, 30)]
    for i, ch in enumerate(ctrl.channels):
        o = _smc.K_CH + i * _smc.NT_N
        for e in vals:
            for de in vals[::3]:
                e, de = float(e), float(de)
                assert _smc.nt_surface(P, o, e, de) == (ch.surface(e, de), ch.dterm)
                u = ch.law(e, de, 0.3, -0.2, 1.7, 0.4, 0.25, 0.1)
                assert _smc.nt_law(P, o, e, de, 0.3, -0.2, 1.7, 0.4, 0.25, 0.1) == (u, ch.s)


# ------------------------------------------------------------------------------ RBF-SMC


@pytest.mark.parametrize("airframe", AIRFRAMES)
@pytest.mark.parametrize("deriv", DERIVS)
def test_rbf_smc_equals_python(airframe, deriv):
    knowledge = KNOWLEDGE[(DERIVS.index(deriv) + 2 * AIRFRAMES.index(airframe)) % 4]
    ctrl, extra = build(RBFSMC, airframe, knowledge, attitude_derivative=deriv)
    what = f"rbf_smc {airframe} {deriv} {knowledge}"
    res = fly(ctrl, k_rbf, seed=seed_of("rbf", airframe, deriv), **extra)
    assert_flown_equal(ctrl, k_rbf, res, what)
    assert_coverage(ctrl, res)
    w = np.array([net.w for net in ctrl.nets])
    assert np.isfinite(w).all() and (w != 0.0).all(axis=1).all(), "weights never adapted"


RBF_VARIANTS = {
    "one_centre": {"n_centres": 1, "width": 0.3},
    "two_centres_no_leak": {"n_centres": 2, "sigma_pos": 0.0, "sigma_att": (0.0, 0.02, 0.0),
                            "eta_att": 0.0},
    "per_axis_7": {
        "n_centres": 7, "width": 0.8, "c_pos": (1.5, 2.0, 1.0), "k_pos": (2.0, 1.0, 3.0),
        "eta_pos": (0.3, 0.0, 0.5), "phi_pos": (0.2, 0.5, 0.1), "gamma_pos": (5.0, 20.0, 1.0),
        "sigma_pos": (0.01, 0.1, 0.0), "e_scale_pos": 0.5, "v_scale_pos": 2.0,
        "c_att": (10.0, 8.0, 4.0), "k_att": (15.0, 10.0, 5.0), "phi_att": (0.5, 1.0, 0.2),
        "gamma_att": (50.0, 80.0, 10.0), "e_scale_att": 0.3, "v_scale_att": 4.0,
        "max_tilt": math.radians(45.0), "attitude_derivative": "filtered", "deriv_tau": 0.01,
    },
}


@pytest.mark.parametrize("airframe", AIRFRAMES)
@pytest.mark.parametrize("variant", list(RBF_VARIANTS))
def test_rbf_smc_variants(airframe, variant):
    ctrl, extra = build(RBFSMC, airframe, **RBF_VARIANTS[variant])
    res = fly(ctrl, k_rbf, seed=seed_of("rbf", variant), n=1000, **extra)
    assert_flown_equal(ctrl, k_rbf, res, f"rbf_smc {variant} {airframe}")
    assert len(res["S"]) == k_rbf.s_size(len(ctrl.nets[0].w))


# ------------------------------------------------------------------------------ state


KERNELS = {"nftsmc": (NFTSMC, k_nft, {"attitude_derivative": "filtered"}),
           "rbf_smc": (RBFSMC, k_rbf, {"attitude_derivative": "filtered", "n_centres": 4})}


@pytest.mark.parametrize("name", list(KERNELS))
def test_reset_and_hand_over(name):
    """pack after reset = pack of a fresh controller, and flies like one; pack in mid-flight
    captures the state (the kernel continues seamlessly)."""
    cls, km, gains = KERNELS[name]
    make = lambda: build(cls, "pixhawk_quad", **gains)[0]  # noqa: E731
    used, fresh = make(), make()
    P0, S0 = km.pack(fresh)
    assert not S0.any(), "reset state: all zero, nothing started"
    fly(used, None, n=700)
    P_mid, S_mid = km.pack(used)
    assert S_mid[_smc.FD_STARTED] == 1.0 and np.count_nonzero(S_mid) > len(S_mid) // 2
    res = fly(used, km, k0=700, n=600, P=P_mid, S=S_mid)
    assert_equal(res["py"], res["kernel"], f"{name} hand-over")
    used.reset()
    P1, S1 = km.pack(used)
    np.testing.assert_array_equal(P1, P0)
    np.testing.assert_array_equal(S1, S0)
    # the reset state against a never-flown controller, over a stream that starts mid-flight
    res = fly(make(), km, k0=700, n=600, P=P1, S=S1)
    assert_equal(res["py"], res["kernel"], f"{name} after reset")


@pytest.mark.parametrize("name", list(KERNELS))
def test_unpack_continues_with_python(name):
    """The kernel flies 800 steps alone; unpack into a reset controller; Python then continues
    exactly as the kernel does, and as a Python-only flight of the whole stream does."""
    cls, km, gains = KERNELS[name]
    make = lambda: build(cls, "wrench_quad", **gains)[0]  # noqa: E731
    ref = fly(make(), None, seed=9, n=1600)["py"]
    ctrl = make()
    P, S = km.pack(ctrl)
    res = fly(None, km, seed=9, n=800, P=P, S=S)
    assert_equal(ref[:800], res["kernel"], f"{name} kernel alone")
    km.unpack(ctrl, res["S"], res["out"])
    assert_equal(km.pack(ctrl)[1][None], res["S"][None], f"{name} pack(unpack(S))")
    np.testing.assert_array_equal(ctrl.desired_rpy, res["out"][O_RPY:O_RPY + 3])
    np.testing.assert_array_equal(ctrl.telemetry, res["out"][O_TEL:O_TEL + 12])
    np.testing.assert_array_equal([c.s for c in ctrl.channels], res["out"][O_TEL:O_TEL + 6])
    cont = fly(ctrl, km, seed=9, k0=800, n=800, P=res["P"], S=res["S"],
               rpy0=tuple(ctrl.desired_rpy.tolist()))
    assert_equal(cont["py"], cont["kernel"], f"{name} continued")
    assert_equal(ref[800:], cont["py"], f"{name} continued vs Python-only")


# ------------------------------------------------------------------------------ refusals


def test_pack_refuses_what_it_cannot_mirror():
    nft, _ = build(NFTSMC, "pixhawk_quad")
    rbf, _ = build(RBFSMC, "pixhawk_quad")
    with pytest.raises(ConfigError):
        k_nft.pack(rbf)
    with pytest.raises(ConfigError):
        k_rbf.pack(nft)
    for mutate in (
        lambda c: setattr(c.channels[4], "sw", lambda s: math.tanh(s)),
        lambda c: setattr(c.channels[1], "gamma2", float("nan")),
        lambda c: setattr(c, "channels", (*c.channels[:5], rbf.channels[5])),
        lambda c: setattr(c.eso[2], "b3", float("inf")),
        lambda c: setattr(c, "eso", c.eso[:5]),
        lambda c: setattr(c, "kw", (0.0, 0.0)),
        lambda c: setattr(c, "attitude_derivative", "exact"),
    ):
        c, _ = build(NFTSMC, "pixhawk_quad")
        mutate(c)
        with pytest.raises(ConfigError):
            k_nft.pack(c)
    for mutate in (
        lambda c: setattr(c.nets[3], "gamma", float("nan")),
        lambda c: setattr(c.nets[5], "w", [0.0] * 4),
        lambda c: setattr(c.nets[0], "c", [0.0]),
        lambda c: setattr(c, "nets", c.nets[:5]),
        lambda c: setattr(c, "channels", (*c.channels[:5], nft.channels[5])),
        lambda c: setattr(c.channels[2], "sw", lambda s: s),
    ):
        c, _ = build(RBFSMC, "pixhawk_quad")
        mutate(c)
        with pytest.raises(ConfigError):
            k_rbf.pack(c)


# ------------------------------------------------------------------------------ flights


def _trace_identical(a, b) -> None:
    assert not a.diverged and not b.diverged
    assert a.physics_steps == b.physics_steps
    assert set(a.trace) == set(b.trace)
    for k, x in a.trace.items():
        y = b.trace[k]
        assert x.shape == y.shape, k
        if x.dtype.kind in "fiu":
            assert np.array_equal(x, y, equal_nan=True), (
                f"{k}: max |Δ| = {np.nanmax(np.abs(x.astype(float) - y.astype(float))):.3g}")
        else:
            assert (x == y).all(), k


#: seed 000's faults (scaled per airframe as scenarios/s000_*.toml do) from 0.3 s, 2 s after
FLIGHTS = {
    "nftsmc": ("wrench_quad", {}, [
        {"actuator": "thrust", "type": "loss", "profile": {"kind": "step", "t0": 0.3,
                                                           "value": 0.48}},
        {"actuator": "thrust", "type": "bias", "profile": {"kind": "step", "t0": 0.3,
                                                           "value": 4.0}},
        {"actuator": "torque_y", "type": "bias", "profile": {"kind": "step", "t0": 0.3,
                                                             "value": 2.0}},
        {"actuator": "torque_z", "type": "bias", "profile": {
            "kind": "sine", "t0": 0.3, "amplitude": 3.0, "frequency_hz": 0.15}},
    ]),
    "rbf_smc": ("pixhawk_quad", {"sensors": PIXHAWK_MOCAP_NOISE}, [
        *({"actuator": f"rotor{i}", "type": "loss",
           "profile": {"kind": "step", "t0": 0.3, "value": 0.36}} for i in range(1, 5)),
        {"actuator": "rotor3", "type": "bias", "profile": {"kind": "step", "t0": 0.3,
                                                           "value": 0.3}},
    ]),
}
DISTURBANCES = [
    {"kind": "accel", "axis": "z", "profile": {"kind": "step", "t0": 0.3, "value": 5.0}},
    {"kind": "ang_accel", "axis": "x", "profile": {"kind": "step", "t0": 0.3, "value": 0.5}},
    {"kind": "ang_accel", "axis": "y", "profile": {"kind": "sine", "t0": 0.3, "amplitude": 2.0,
                                                   "frequency_hz": 0.25}},
]


@pytest.mark.parametrize("name", list(FLIGHTS))
def test_flight_is_the_same_on_both_backends(name):
    airframe, extra, faults = FLIGHTS[name]
    runs, sims = [], []
    for backend in ("python", "compiled"):
        sim = Simulation(make_scenario(
            airframe, controller={"name": name}, faults=faults, disturbances=DISTURBANCES,
            reference={"kind": "helix", "center_w": [0.0, 0.5, 1.5], "radius": 0.5,
                       "omega": 1.0, "climb_rate": 0.2, "yaw": math.pi / 3},
            sim={"duration_s": 2.3, "seed": 1, "backend": backend}, **extra))
        assert sim.backend == backend
        runs.append(sim.run())
        sims.append(sim)
    _trace_identical(*runs)
    assert (runs[0].trace["fault_gain"] < 1.0).any()
    # the compiled flight's state was written back into its Python controller (unpack)
    km = KERNELS[name][1]
    np.testing.assert_array_equal(km.pack(sims[1].controller)[1], km.pack(sims[0].controller)[1])
    np.testing.assert_array_equal(sims[0].controller.telemetry, sims[1].controller.telemetry)
