"""Fault decision of the EKF observer bank: residual window test, β classes, isolation (seed 001).

What seed 001 §3.1 says (eq. 19 and the text around it): for each observer i, if the 2-norm of
its residual ‖δX_i‖₂ stays below a constant δ over a time window, its lift-factor estimate k̂_i is
trusted and β_i = 1 − k̂_i / k̄_i; β_i < 0.15 is an environmental fluctuation, 0.15 ≤ β_i < 1 a gain
fault, β_i = 1 a failure (seed 001 §2, SPEC §3.2). In this testbed k̂_i / k̄_i is the effectiveness
gain g_i of rotor i (applied thrust = g_i × lagged commanded thrust), so β_i = 1 − ĝ_i.

What the paper leaves open, and what we do (documented in ``controllers/observers/README.md``):

* **Residual norm.** The residual mixes rad/s and m/s²; we whiten it with the filter's own
  innovation covariance and test the *windowed RMS* of the whitened norm,
  ``sqrt(mean_window(νᵀ S⁻¹ ν)) < δ``. A consistent 6-channel filter has E[νᵀS⁻¹ν] = 6, so the
  statistic sits near √6 ≈ 2.45; the default δ = 3.2 leaves ≈ 5 standard deviations of the
  windowed mean over 20 samples. A window mean is far more powerful than the paper's
  "every sample below δ" against the small persistent biases an almost-right model leaves.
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
  leaks into the bank.
* **Hysteresis.** Classes change with a band ±``hysteresis`` around 0.15 and the failure
  threshold, and only after the target class has persisted ``confirm_time``.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np

from controllers.observers.backend import numba_kernel

HEALTHY, GAIN_FAULT, FAILURE = 0, 1, 2
_LOG_2PI = math.log(2.0 * math.pi)

class DecisionGains(Protocol):
    """The fields of :class:`controllers.observers.ekf_bank.EKFBankGains` the decision reads."""

    t_start: float
    window: float
    delta: float
    beta_gain: float
    beta_fail: float
    hysteresis: float
    confirm_time: float
    loglik_tau: float
    loglik_floor: float
    prob_floor: float
    g0: float


def classify(beta: np.ndarray, current: np.ndarray, beta_gain: float, beta_fail: float,
             hysteresis: float) -> np.ndarray:
    """Target class of each rotor from β̂ with a hysteresis band (seed 001 §2 classes).

    Going up a class needs β̂ ≥ threshold + h, going down needs β̂ < threshold − h; inside the band
    the current class is kept. ``current`` and the result are int arrays (0 healthy, 1 gain fault,
    2 failure).
    """
    up_g, dn_g = beta_gain + hysteresis, beta_gain - hysteresis
    up_f, dn_f = beta_fail + hysteresis, beta_fail - hysteresis
    tgt = np.where(beta >= up_f, FAILURE, np.where(beta >= up_g, GAIN_FAULT, HEALTHY))
    # inside the bands keep the current class
    keep_g = (beta >= dn_g) & (beta < up_g) & (current >= GAIN_FAULT)
    tgt = np.where(keep_g, np.maximum(tgt, GAIN_FAULT), tgt)
    keep_f = (beta >= dn_f) & (beta < up_f) & (current == FAILURE)
    tgt = np.where(keep_f, FAILURE, tgt)
    return tgt.astype(int)


class FaultDecision:
    """Window test, classification and cross-bank isolation for ``nu`` observers.

    Call :meth:`update` once per bank step with the raw gain estimates, the normalised innovation
    squares νᵀS⁻¹ν and νᵀS⁻¹ν + ln|S| (i.e. −2 × log-likelihood − 6 ln 2π) of every filter.
    Read ``trusted`` (the last estimate that passed the window test), ``fault_class``, ``base``
    (the gain every *other* filter must assume for each rotor), ``isolated``, ``loglik``.
    """

    def __init__(self, nu: int, dt: float, gains: DecisionGains):
        self.nu = nu
        self.dt = dt
        self.g = gains
        self.n_window = max(1, round(gains.window / dt))
        self._lam = math.exp(-dt / gains.loglik_tau) if gains.loglik_tau > 0 else 0.0
        # floor on −½(nis + ln|S|) − 3 ln 2π  ⇔  cap on nis + ln|S|
        self._dev_cap = -2.0 * (gains.loglik_floor + 3.0 * _LOG_2PI)
        self._g_all_healthy = 1.0 - (gains.beta_gain + gains.hysteresis)
        # the every-step part compiled (``_kernel.decision_accumulate``, equal bit for bit) where
        # the gains ask for it (EKFBankGains.backend) and numba is importable
        self._use_kernel = (getattr(gains, "backend", "numpy") != "numpy"
                            and numba_kernel() is not None)
        self._n_delta2 = self.n_window * gains.delta**2
        self._all_observable = np.ones(nu, dtype=bool)
        self.reset()

    def reset(self) -> None:
        nu = self.nu
        g0 = self.g.g0
        self.trusted = np.full(nu, g0 if g0 > 0 else 1.0)
        self.fault_class = np.zeros(nu, dtype=int)
        self.consistent = np.zeros(nu, dtype=bool)
        self._dev = np.zeros(nu)  # exponentially forgotten Σ (νᵀS⁻¹ν + ln|S|)
        self._wsum = 0.0
        self.prob = np.full(nu, 1.0 / nu)
        self.base = np.ones(nu)
        self.isolated = -1
        self._buf = np.zeros((nu, self.n_window))
        self._sum = np.zeros(nu)  # running sum of the window
        self._k = 0  # samples written into the window buffer
        self._pending = np.zeros(nu, dtype=int)
        self._since = np.zeros(nu)
        self._n_pending = 0
        self._n_faulty = 0
        self._faulty = np.zeros(nu, dtype=bool)
        self._set_bands()

    @property
    def loglik(self) -> np.ndarray:
        """Exponentially forgotten sum of the floored innovation log-likelihoods, per filter."""
        return -0.5 * self._dev - 3.0 * _LOG_2PI * self._wsum

    @property
    def nis_mean(self) -> np.ndarray:
        """Window mean of νᵀS⁻¹ν per filter (≈ 6 for a consistent filter; test: < δ²)."""
        n = min(max(self._k, 1), self.n_window)
        return self._sum * (1.0 / n)

    @property
    def nis_rms(self) -> np.ndarray:
        """Windowed RMS of the whitened innovation norm, per filter (the paper's ‖δX_i‖₂)."""
        n = min(max(self._k, 1), self.n_window)
        return np.sqrt(np.maximum(self._sum, 0.0) / n)

    def _set_bands(self) -> None:
        """β interval in which each rotor's current class persists (hysteresis bands)."""
        g = self.g
        h = g.hysteresis
        lo = np.array([-np.inf, g.beta_gain - h, g.beta_fail - h])
        hi = np.array([g.beta_gain + h, g.beta_fail + h, np.inf])
        self._lo = lo[self.fault_class]
        self._hi = hi[self.fault_class]

    def update(self, t: float, g_raw: np.ndarray, nis: np.ndarray,
               nis_logdet: np.ndarray, observable: np.ndarray | None = None
               ) -> list[tuple[int, int, int]]:
        """Advance one bank step; return the class changes ``(rotor, old, new)`` it commits.

        ``nis`` = νᵀS⁻¹ν and ``nis_logdet`` = νᵀS⁻¹ν + ln|S| per filter (the innovation
        log-likelihood is −½ nis_logdet − 3 ln 2π). ``observable`` (bool per rotor, default
        all): rotors whose gain the data currently inform (thrust high enough for long
        enough, see ``EKFBankGains.min_excitation``); the others keep their trusted estimate,
        so their class cannot change.
        """
        if self._use_kernel:
            return self._update_kernel(t, g_raw, nis, nis_logdet, observable)
        g = self.g
        N = self.n_window
        j = self._k % N
        col = self._buf[:, j]
        self._sum += nis
        self._sum -= col
        col[:] = nis
        self._k += 1
        if self._k >= N:
            if j == N - 1:  # refresh the running sum exactly once per window (no drift)
                self._buf.sum(axis=1, out=self._sum)
            # mean over the window of νᵀS⁻¹ν below δ²  ⇔  windowed RMS norm below δ
            np.less(self._sum, N * g.delta**2, out=self.consistent)
            if observable is not None:
                # an unexcited rotor's gain is unobservable: its filter can explain anything
                # with it (variance inflated by S), so it is neither trusted nor a candidate
                self.consistent &= observable
            np.copyto(self.trusted, g_raw, where=self.consistent)
        # log-space accumulation with a per-step floor: bounded by |floor| / (1 − λ), never
        # underflows, and a filter that was wrong for a while can win again. Kept as the
        # "deviance" D = Σ λ^k min(nis + ln|S|, cap), so that loglik = −½ D − c Σ λ^k
        # (cap ⇔ floor on the per-step log-likelihood).
        dev = self._dev
        dev *= self._lam
        dev += np.minimum(nis_logdet, self._dev_cap)
        self._wsum = self._wsum * self._lam + 1.0

        if self._n_faulty == 0 and self._n_pending == 0:
            # common case, all healthy: nothing can change while every β̂ is below the band
            if self.trusted.min() > self._g_all_healthy:
                return []
            return self._transitions(t, 1.0 - self.trusted)
        beta = 1.0 - self.trusted
        if self._n_faulty:
            np.copyto(self.base, self.trusted, where=self._faulty)
        stay = (beta >= self._lo) & (beta < self._hi)
        if self._n_pending == 0 and stay.all():
            if self._n_faulty > 1:
                self.isolated = int(np.argmax(np.where(self._faulty, beta, -np.inf)))
            return []
        return self._transitions(t, beta)

    def _update_kernel(self, t: float, g_raw: np.ndarray, nis: np.ndarray,
                       nis_logdet: np.ndarray, observable: np.ndarray | None
                       ) -> list[tuple[int, int, int]]:
        """:meth:`update` with its every-step part compiled; the transitions stay in Python."""
        code = numba_kernel().decision_accumulate(
            self._buf, self._sum, self._k, nis, nis_logdet, self._n_delta2,
            self._all_observable if observable is None else observable, observable is not None,
            self.consistent, self.trusted, g_raw, self._dev, self._lam, self._dev_cap,
            self._n_faulty, self._n_pending, self._g_all_healthy, self._faulty, self.base,
            self._lo, self._hi)
        self._k += 1
        self._wsum = self._wsum * self._lam + 1.0
        if code == numba_kernel().TRANSITIONS:
            return self._transitions(t, 1.0 - self.trusted)
        if code >= 0:
            self.isolated = code
        return []

    def _transitions(self, t: float, beta: np.ndarray) -> list[tuple[int, int, int]]:
        g = self.g
        cls = self.fault_class
        cons = self.consistent
        tgt = classify(beta, cls, g.beta_gain, g.beta_fail, g.hysteresis)
        healthy = cls == HEALTHY
        up = healthy & (tgt > HEALTHY)
        if up.any():
            # isolation gate: only the healthy rotor whose filter explains the data best, and
            # only while its filter passes the window test
            best = int(np.argmin(np.where(healthy, self._dev, np.inf)))  # max log-likelihood
            gate = np.zeros(self.nu, dtype=bool)
            gate[best] = cons[best]
            tgt = np.where(up & ~gate, HEALTHY, tgt)

        changes: list[tuple[int, int, int]] = []
        differ = tgt != cls
        restart = differ & (tgt != self._pending)
        self._since[restart] = t
        self._pending = np.where(differ, tgt, cls)
        due = differ & (t - self._since >= g.confirm_time - 1e-9)
        accepted_one = False
        for i in np.flatnonzero(due):
            new = int(tgt[i])
            if cls[i] == HEALTHY:  # one new faulty rotor per step (sequential acceptance)
                if accepted_one:
                    continue
                accepted_one = True
            changes.append((int(i), int(cls[i]), new))
            cls[i] = new
            self._pending[i] = new
        self._n_pending = int(np.count_nonzero(self._pending != cls))
        if changes:
            self._set_bands()
        self._faulty = cls > HEALTHY
        self._n_faulty = int(np.count_nonzero(self._faulty))
        # what every other filter assumes for rotor k: its trusted estimate once k is declared
        # faulty, the nominal 1 while it is healthy
        np.copyto(self.base, np.where(self._faulty, self.trusted, 1.0))
        if self._n_faulty:
            self.isolated = int(np.argmax(np.where(self._faulty, beta, -np.inf)))
        else:
            self.isolated = -1
        return changes

    def probabilities(self) -> np.ndarray:
        """Posterior-like weights of the bank's hypotheses from the log-likelihoods.

        Normalised with log-sum-exp and floored at ``prob_floor`` (then renormalised), so a
        hypothesis is never driven to an unrecoverable exact zero.
        """
        L = self.loglik
        e = np.exp(L - L.max())  # log-sum-exp
        p = e / e.sum()
        p = np.maximum(p, self.g.prob_floor)
        self.prob[:] = p / p.sum()
        return self.prob
