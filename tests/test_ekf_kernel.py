"""The compiled (numba) kernels of the EKF observer bank equal the numpy path (issue 8).

``controllers/observers/_kernel.py`` re-writes ``EKFBank._filter_step6`` and the every-step part
of ``FaultDecision.update`` as loops compiled by numba. The numpy path is the reference; here both
run side by side on a realistic stream: the analytic plant of ``test_observer_unit.py`` with the
tilted hex's nominal parameters as MuJoCo derives them (quadratic and angular drag, 60 ms motor
lag), noisy gyro and accelerometer, hovering under the small PD, a 30 % loss on rotor 3 at 0.1 s
that the bank detects, after which it re-bases the other filters (``base`` moves).

Tolerances. The filter kernel evaluates the same expressions, but (a) numpy's ``matmul`` leaves
the summation order to BLAS (fused multiply-adds included), the kernel sums in a fixed order, and
(b) the kernel factorises S by Cholesky where numpy inverts it by LU and calls ``slogdet``. Both
are round-off differences, amplified by at most the condition number of S (≈ 1e2 to 1e4 here) and
not accumulated by the filter (it is contractive); observed ≤ 3e-13. The bound is the issue's
1e-12, each quantity at its own scale: x relative to max(1, |x|) (as the bank-vs-per-filter
test); P entry (i, j) relative to √(P_ii P_jj), its natural scale (|P_ij| ≤ √(P_ii P_jj)), much
stricter than relative to max |P| for the small gain variances; νᵀS⁻¹ν relative to max(1, νᵀS⁻¹ν);
νᵀS⁻¹ν + ln|S| relative to max(1, νᵀS⁻¹ν + |ln|S||) (a sum of terms of opposite sign). The
decision kernel and the two small helpers are elementwise and equal bit for bit.
"""

from __future__ import annotations

import copy
import dataclasses
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("numba")

sys.path.insert(0, str(Path(__file__).parent))
from test_observer_unit import AnalyticPlant, HoverPD, hex_params, step_gain

from controllers.observers import _kernel
from controllers.observers.decision import FaultDecision
from controllers.observers.ekf_bank import EKFBank, EKFBankGains, drag_specific_force
from uav_mj.params import NominalParams
from uav_mj.types import Measurement

REPO = Path(__file__).resolve().parent.parent
DT = 0.002
SIGMA_GYRO, SIGMA_ACC = 0.005, 0.05  # the analytic plant's sensor noise
#: the bank has the ``backend`` switch (numpy / numba) once the kernel is wired in
HAS_BACKEND = "backend" in {f.name for f in dataclasses.fields(EKFBankGains)}


# ----------------------------------------------------------------------------------------------
# The kernel wired in, as the proposed ``backend="numba"`` path does it
# ----------------------------------------------------------------------------------------------


class KernelBank(EKFBank):
    """EKFBank whose ``_filter_step6`` calls the compiled kernel."""

    def reset(self) -> None:
        super().reset()
        self._no_drag = np.zeros(3)
        self._kconst = _kernel.bank_constants(self)

    def _filter_step6(self, T6, base, z, a_drag) -> None:
        self._n_steps += 1
        if a_drag is None:
            a_drag, use_drag = self._no_drag, False
        else:
            use_drag = True
        _kernel.filter_step6(self.x, self.P, self._Phi, self.nis, self._nis_logdet, T6, base, z,
                             a_drag, use_drag, self._n_steps & 7 == 0, *self._kconst)


class KernelDecision(FaultDecision):
    """FaultDecision whose ``update`` runs the compiled every-step part."""

    def reset(self) -> None:
        super().reset()
        self._all_observable = np.ones(self.nu, dtype=bool)
        self._n_delta2 = self.n_window * self.g.delta**2

    def update(self, t, g_raw, nis, nis_logdet, observable=None):
        code = _kernel.decision_accumulate(
            self._buf, self._sum, self._k, nis, nis_logdet, self._n_delta2,
            self._all_observable if observable is None else observable, observable is not None,
            self.consistent, self.trusted, g_raw, self._dev, self._lam, self._dev_cap,
            self._n_faulty, self._n_pending, self._g_all_healthy, self._faulty, self.base,
            self._lo, self._hi)
        self._k += 1
        self._wsum = self._wsum * self._lam + 1.0
        if code == _kernel.TRANSITIONS:
            return self._transitions(t, 1.0 - self.trusted)
        if code >= 0:
            self.isolated = code
        return []


# ----------------------------------------------------------------------------------------------
# A realistic measurement stream
# ----------------------------------------------------------------------------------------------


def _mujoco_hex() -> NominalParams:
    mujoco = pytest.importorskip("mujoco")
    model = mujoco.MjModel.from_xml_path(str(REPO / "models" / "tilted_hex" / "tilted_hex.xml"))
    return NominalParams.from_model(model)


def _gains(**kw) -> EKFBank.Gains:
    return EKFBank.Gains(r_omega=(SIGMA_GYRO**2,) * 3, r_acc=(SIGMA_ACC**2,) * 3, **kw)


def _numpy(G: EKFBankGains) -> EKFBankGains:
    """The same gains, forcing the numpy reference path where the bank has a backend switch."""
    return dataclasses.replace(G, backend="numpy") if HAS_BACKEND else G


def _copy(m: Measurement) -> Measurement:
    return Measurement(t=m.t, pos_w=m.pos_w.copy(), vel_w=m.vel_w.copy(),
                       quat_wxyz=m.quat_wxyz.copy(), euler_rpy=m.euler_rpy.copy(),
                       omega_b=m.omega_b.copy(), acc_b=m.acc_b.copy())


def _stream(params, gain_fn, T, seed=0):
    """[(t, measurement, command applied since the last step)] of a closed-loop hover."""
    plant = AnalyticPlant(params, dt_ctrl=DT, gain_fn=gain_fn, seed=seed)
    ctrl = HoverPD(params)
    u = np.array(params.hover_ctrl, dtype=float)
    meas = plant.meas
    out = []
    for k in range(round(T / DT)):
        out.append((k * DT, _copy(meas), u.copy()))
        u = ctrl(meas)
        meas = plant.step(u)
    return out


@pytest.fixture(scope="module")
def hex_stream():
    P = _mujoco_hex()
    assert np.any(P.drag_quadratic) and np.any(P.drag_angular)  # the drag path is exercised
    return P, _stream(P, step_gain(2, 0.7, 0.1), 0.6)


def _assert_close(a: EKFBank, b: EKFBank, k) -> None:
    tol = 1e-12
    assert np.abs(a.x - b.x).max() <= tol * max(1.0, np.abs(a.x).max()), k
    d = np.sqrt(np.einsum("fii->fi", a.P))
    assert np.all(np.abs(a.P - b.P) <= tol * d[:, :, None] * d[:, None, :]), k
    assert np.all(np.abs(a.nis - b.nis) <= tol * np.maximum(1.0, a.nis)), k
    logdet = np.abs(a._nis_logdet - a.nis)
    assert np.all(np.abs(a._nis_logdet - b._nis_logdet)
                  <= tol * np.maximum(1.0, a.nis + logdet)), k


# ----------------------------------------------------------------------------------------------
# Filter kernel
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("extra", [{}, {"q_thrust_rel": 0.02, "q_gain": 1e-6}],
                         ids=["defaults", "q_thrust_rel"])
def test_filter_kernel_equals_numpy_over_a_faulty_flight(hex_stream, extra):
    P, stream = hex_stream
    G = _gains(**extra)
    ref, fast = EKFBank(P, _numpy(G), DT), KernelBank(P, G, DT)
    n_compared = 0
    for k, (t, meas, u) in enumerate(stream):
        ref.step(t, meas, u)
        fast.step(t, meas, u)
        if ref._n_steps:
            _assert_close(ref, fast, k)
            n_compared += 1
    assert n_compared > 250
    # the fault was detected and the other filters re-based, identically in both
    assert [e[1].split(":")[0] for e in ref.events] == ["rotor3"]
    assert fast.events == ref.events
    np.testing.assert_allclose(fast.decision.base, ref.decision.base, rtol=1e-12)
    assert fast.decision.base[2] < 0.8
    # Φ̄ buffer as the numpy path leaves it; P exactly symmetric
    np.testing.assert_allclose(fast._Phi, ref._Phi, rtol=1e-12, atol=1e-15)
    assert np.array_equal(fast.P, fast.P.transpose(0, 2, 1))


def test_filter_kernel_without_drag_and_through_filter_step():
    """``filter_step`` (public, no drag term) and the every-8th-step divergence guards."""
    P = hex_params(drag_angular=(0.01, 0.01, 0.03))
    G = _gains(p_gain_max=1e-3)
    ref, fast = EKFBank(P, _numpy(G), DT), KernelBank(P, G, DT)
    rng = np.random.default_rng(5)
    om0, acc0 = np.array([0.3, -0.2, 0.5]), np.array([0.1, 0.0, 9.8])
    for b in (ref, fast):
        b.start(om0, acc0)
        b.x[2, 6] = 2.5  # beyond gain_bounds: clamped at the 8th step
        b.P[4, 6, 6] = 5e-3  # beyond p_gain_max: rescaled at the 8th step
    clamped = False
    for k in range(64):
        Tm = np.array(P.hover_ctrl) * (1.0 + 0.3 * rng.standard_normal(6))
        Tn = Tm * (1.0 + 0.05 * rng.standard_normal(6))
        base = np.ones(6)
        base[1] = 0.6
        z = np.concatenate([om0 + rng.normal(0, 0.05, 3), acc0 + rng.normal(0, 0.3, 3)])
        ref.filter_step(Tm, Tn, base, z)
        fast.filter_step(Tm, Tn, base, z)
        _assert_close(ref, fast, k)
        clamped |= ref.x[2, 6] == G.gain_bounds[1]
    assert clamped and ref.P[:, 6, 6].max() <= G.p_gain_max * (1 + 1e-12)


@pytest.mark.skipif(not HAS_BACKEND, reason="EKFBankGains has no backend switch yet")
def test_bank_backend_switch(hex_stream):
    """``backend="numba"`` (and "auto" with numba installed) is the kernel path, bit for bit."""
    P, stream = hex_stream
    G = _gains(q_thrust_rel=0.02)
    banks = [EKFBank(P, dataclasses.replace(G, backend=b), DT) for b in ("auto", "numba")]
    banks.append(KernelBank(P, _numpy(G), DT))
    assert [b.backend for b in banks[:2]] == ["numba", "numba"]  # banks[2]: kernel subclass
    for t, m, u in stream:
        for b in banks:
            b.step(t, m, u)
    for b in banks[:2]:
        for name in ("x", "P", "nis", "_nis_logdet", "_Phi"):
            assert np.array_equal(getattr(b, name), getattr(banks[2], name)), name
        assert b.events == banks[2].events
    with pytest.raises(ValueError, match="backend"):
        _gains(backend="cuda")


def test_uncompiled_kernel_is_the_same_function(hex_stream):
    """The Python source of the kernel (what runs without numba) gives the compiled results."""
    P, stream = hex_stream
    bank = KernelBank(P, _gains(q_thrust_rel=0.02), DT)
    for t, m, u in stream[:200]:
        bank.step(t, m, u)
    t, m, u = stream[200]
    args = (bank.lag.advance6(u), bank.decision.base, np.concatenate([m.omega_b, m.acc_b]),
            drag_specific_force(bank.model, m.vel_w, m.quat_wxyz), True, True)
    out = []
    for fn in (_kernel.filter_step6, _kernel.filter_step6.py_func):
        b = copy.deepcopy(bank)
        fn(b.x, b.P, b._Phi, b.nis, b._nis_logdet, *args, *b._kconst)
        out.append(b)
    _assert_close(out[0], out[1], "py_func")


# ----------------------------------------------------------------------------------------------
# Decision kernel and helpers: bit for bit
# ----------------------------------------------------------------------------------------------


def _two_fault_gains(t):
    """Seed 001 Fig. 7: rotor 3 to 74 % at 0.1 s, rotor 6 drifting to 68 % from 0.25 s."""
    g = np.ones(6)
    if t >= 0.1:
        g[2] = 0.74
    if t >= 0.25:
        g[5] = 1.0 - 0.32 * min(1.0, (t - 0.25) / 0.25)
    return g


_DECISION_STATE = ("_buf", "_sum", "consistent", "trusted", "_dev", "base", "fault_class",
                   "_pending", "_since", "_faulty", "_lo", "_hi", "prob")


def test_decision_kernel_equals_numpy_bit_for_bit():
    P = hex_params()
    G = _numpy(EKFBank.Gains())
    bank = EKFBank(P, G, DT)
    inputs = []
    orig = bank.decision.update

    def spy(t, g_raw, nis, nis_logdet, observable=None):
        inputs.append((t, g_raw.copy(), nis.copy(), nis_logdet.copy(),
                       None if observable is None else observable.copy()))
        return orig(t, g_raw, nis, nis_logdet, observable)

    bank.decision.update = spy
    plant = AnalyticPlant(P, dt_ctrl=DT, gain_fn=_two_fault_gains)
    ctrl, u, meas = HoverPD(P), np.array(P.hover_ctrl), plant.meas
    for k in range(500):
        bank.step(k * DT, meas, u)
        u = ctrl(meas)
        meas = plant.step(u)
    assert [e[1].split(":")[0] for e in bank.events] == ["rotor3", "rotor6"]

    ref, fast = FaultDecision(6, DT, G), KernelDecision(6, DT, G)
    n_isolated = 0
    for k, (t, g_raw, nis, nld, obs) in enumerate(inputs):
        if 300 <= k < 330:  # an unexcited rotor for a while: the observability gate
            obs = obs.copy()
            obs[0] = False
        # the bank passes a strided view of x[:, 6]: so does the test
        g_view = np.column_stack([np.zeros((6, 6)), g_raw])[:, 6]
        assert fast.update(t, g_view, nis, nld, obs) == ref.update(t, g_raw, nis, nld, obs), k
        for name in _DECISION_STATE:
            assert np.array_equal(getattr(fast, name), getattr(ref, name)), (k, name)
        assert (fast._k, fast._wsum, fast.isolated, fast._n_faulty, fast._n_pending) == (
            ref._k, ref._wsum, ref.isolated, ref._n_faulty, ref._n_pending), k
        n_isolated += ref._n_faulty > 1
    assert n_isolated > 50 and list(ref.fault_class) == [0, 0, 1, 0, 0, 1]
    # the same without the gate (observable=None)
    ref2, fast2 = FaultDecision(6, DT, G), KernelDecision(6, DT, G)
    for t, g_raw, nis, nld, _ in inputs:
        assert fast2.update(t, g_raw, nis, nld) == ref2.update(t, g_raw, nis, nld)
    for name in _DECISION_STATE:
        assert np.array_equal(getattr(fast2, name), getattr(ref2, name)), name


@pytest.mark.parametrize("n", [1, 5, 8, 20, 40, 127, 128, 129, 300, 1000])
def test_pairwise_sum_is_numpys(n):
    rng = np.random.default_rng(n)
    buf = rng.standard_normal((6, n)) * 10.0 ** rng.uniform(-3, 3, (6, n))
    out = np.empty(6)
    buf.sum(axis=1, out=out)
    assert [_kernel.pairwise_sum(buf[i], 0, n) for i in range(6)] == list(out)


def test_drag_and_observable_helpers_equal_numpy_bit_for_bit(hex_stream):
    P, stream = hex_stream
    bank = EKFBank(P, _gains(), DT)
    out = np.empty(3)
    rng = np.random.default_rng(2)
    for _, m, _ in stream[::10]:
        vel = m.vel_w + rng.normal(0.0, 3.0, 3)  # hover is too slow to exercise the drag
        _kernel.drag_specific_force_into(out, bank.model.drag_lin, bank.model.drag_quad,
                                         bank.model.mass, vel, m.quat_wxyz)
        assert np.array_equal(out, drag_specific_force(bank.model, vel, m.quat_wxyz))
    since = bank._excited_since.copy()
    obs = np.empty(6, dtype=bool)
    T = np.array(P.hover_ctrl, dtype=float)
    for k in range(100):
        t = k * DT
        T[3] = 0.1 * P.hover_ctrl[3] if 20 <= k < 40 else P.hover_ctrl[3]
        _kernel.observable_into(t, T, bank._thrust_min, since, bank.gains.window, obs)
        assert np.array_equal(obs, bank._observable(t, T)), k
        assert np.array_equal(since, bank._excited_since), k


# ----------------------------------------------------------------------------------------------
# Cost: compile time (cold, cached) and warm per-call time (reported, not gated)
# ----------------------------------------------------------------------------------------------

_COLD = r"""
import time
t0 = time.perf_counter()
import numba  # noqa: F401
import numpy as np
from controllers.observers import _kernel as K
t1 = time.perf_counter()
nu = 6
x = np.zeros((nu, 7)); x[:, 6] = 1.0
P = np.broadcast_to(np.eye(7) * 1e-3, (nu, 7, 7)).copy()
K.filter_step6(x, P, np.zeros((nu, 7, 7)), np.zeros(nu), np.zeros(nu), np.ones((6, nu)),
               np.ones(nu), np.zeros(6), np.zeros(3), True, False, np.ones((6, nu)),
               np.zeros((3, 27)), np.eye(3), np.eye(3), 1.02, np.eye(7) * 1e-6,
               np.eye(6) * 1e-3, 0.0, -0.5, 2.0, 0.25)
t2 = time.perf_counter()
b = np.zeros(nu, dtype=bool)
g_raw = x[:, 6]  # the bank passes this strided view
K.decision_accumulate(np.zeros((nu, 20)), np.zeros(nu), 0, np.ones(nu), np.ones(nu), 200.0, b,
                      True, b.copy(), np.ones(nu), g_raw, np.zeros(nu), 0.96, 400.0, 0, 0, 0.82,
                      b.copy(), np.ones(nu), np.zeros(nu), np.ones(nu))
K.observable_into(0.0, np.ones(nu), np.zeros(nu), np.zeros(nu), 0.04, b)
K.drag_specific_force_into(np.zeros(3), np.zeros(3), np.zeros(3), 1.0, np.zeros(3),
                           np.array([1.0, 0, 0, 0]))
t3 = time.perf_counter()
print(f"{t1 - t0:.3f} {t2 - t1:.3f} {t3 - t2:.3f}")
"""


def test_kernels_compile_and_load_back_from_the_cache():
    """Functional, not a speed gate: a fresh process compiles into an empty cache, a second one
    loads the machine code back and runs it (numba once segfaulted on a cached recursive
    function; see _kernel.py). Timings are printed for the record; benchmarks live in
    scripts/bench.py."""
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache, "PYTHONPATH": str(REPO)}
        runs = []
        for _ in range(2):  # 1: empty cache (compile), 2: machine code loaded from the cache
            r = subprocess.run([sys.executable, "-c", _COLD], env=env, cwd=REPO, text=True,
                               capture_output=True, timeout=600, check=True)
            runs.append([float(v) for v in r.stdout.split()])
        assert any(Path(cache).rglob("*.nbi")), "nothing was cached"
    (imp, cold_f, cold_rest), (_, warm_f, warm_rest) = runs
    print(f"\nimport numba + _kernel: {imp:.2f} s; first call, empty cache: filter_step6 "
          f"{cold_f:.2f} s, the three others {cold_rest:.2f} s; with the cache: "
          f"{warm_f:.2f} s and {warm_rest:.2f} s")
