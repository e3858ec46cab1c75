"""The bank's per-step helpers (controllers/observers/ekf_filter.py), its compiled code's cache,
and the debug path: the law run as plain Python (``NUMBA_DISABLE_JIT=1``) is the same law.

The filter arithmetic itself is checked against a textbook EKF per filter in
``test_observer_unit.py`` (``test_bank_equals_per_filter_loop``, 1e-12).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("numba")

sys.path.insert(0, str(Path(__file__).parent))
from test_observer_unit import hex_params

from controllers.observers.ekf_filter import drag_specific_force_into, pairwise_sum_into
from uav_mj.rotations import quat_to_matrix

REPO = Path(__file__).resolve().parent.parent


@pytest.mark.parametrize("n", [1, 5, 8, 20, 40, 127, 128, 129, 300, 1000])
def test_pairwise_sum_is_numpys(n):
    """The window's exact re-sum is numpy's pairwise sum, bit for bit (also past 128 samples,
    where numpy recurses)."""
    rng = np.random.default_rng(n)
    buf = rng.standard_normal((6, n)) * 10.0 ** rng.uniform(-3, 3, (6, n))
    out = np.empty(6)
    buf.sum(axis=1, out=out)
    st = np.empty(4 * 128)
    flat = buf.ravel()
    assert [pairwise_sum_into(flat, i * n, n, st) for i in range(6)] == list(out)


def test_drag_specific_force_convention():
    """−(c_lin ⊙ v_b + c_quad ⊙ |v_b| ⊙ v_b) / m with v_b = Rᵀ v_w (R body→world)."""
    rng = np.random.default_rng(2)
    lin, quad, mass = np.array([0.1, 0.2, 0.3]), np.array([0.05, 0.04, 0.2]), 7.5
    out = np.empty(3)
    for _ in range(50):
        q = rng.standard_normal(4)
        q /= np.linalg.norm(q)
        v = rng.normal(0.0, 3.0, 3)
        drag_specific_force_into(out, lin, quad, mass, v, q)
        vb = quat_to_matrix(q).T @ v
        np.testing.assert_allclose(out, -(lin * vb + quad * np.abs(vb) * vb) / mass,
                                   rtol=1e-12, atol=1e-15)


# ----------------------------------------------------------------------------------------------
# One law: compiled (cached) and interpreted
# ----------------------------------------------------------------------------------------------

_RUN = r"""
import json, sys, time
import numpy as np
sys.path.insert(0, "tests")
t0 = time.perf_counter()
from test_observer_unit import fly, hex_params, step_gain
from controllers.observers.ekf_bank import EKFBank, EKFBankGains
t1 = time.perf_counter()
P = hex_params()
bank = EKFBank(P, EKFBankGains(), 0.002)
log = fly(P, bank, step_gain(2, 0.7, 0.1), float(sys.argv[1]), record=True)
t2 = time.perf_counter()
print(json.dumps({"est": log["est"].tolist(), "raw": log["raw"].tolist(),
                  "cov": bank.P.tolist(), "events": bank.events, "t": [t1 - t0, t2 - t1]}))
"""


def _run(env: dict, duration: float) -> dict:
    r = subprocess.run([sys.executable, "-c", _RUN, str(duration)], env={**os.environ, **env,
                       "PYTHONPATH": str(REPO)}, cwd=REPO, text=True, capture_output=True,
                       timeout=900, check=True)
    return json.loads(r.stdout)


def test_law_compiles_loads_back_from_the_cache_and_runs_interpreted():
    """A fresh process compiles the law into an empty cache, a second one loads the machine code
    back (numba once segfaulted on a cached recursive function: ekf_filter.pairwise_sum_into);
    with ``NUMBA_DISABLE_JIT=1`` the same functions run as plain Python (the debug path) and
    give the same diagnosis, events and filters. Timings are printed, not gated."""
    hex_params()  # the helpers import
    with tempfile.TemporaryDirectory() as cache:
        env = {"NUMBA_CACHE_DIR": cache}
        cold = _run(env, 0.4)
        assert any(Path(cache).rglob("*.nbi")), "nothing was cached"
        warm = _run(env, 0.4)
    interp = _run({"NUMBA_DISABLE_JIT": "1"}, 0.4)
    assert cold["events"] == warm["events"] == interp["events"]
    assert [e[1].split(":")[0] for e in interp["events"]] == ["rotor3"]
    assert cold["est"] == warm["est"] and cold["raw"] == warm["raw"]
    for key in ("est", "raw", "cov"):
        np.testing.assert_allclose(interp[key], cold[key], rtol=1e-12, atol=1e-15, err_msg=key)
    print(f"\nimport + bank: cold {cold['t'][0]:.2f} s, 0.4 s flight {cold['t'][1]:.2f} s "
          f"(compiling); cached {warm['t'][1]:.2f} s; interpreted {interp['t'][1]:.2f} s")
