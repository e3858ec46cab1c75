"""The fault layer: the only writer of actuator gain and bias (SPEC §3.3).

Per actuator ``j`` the applied force is, with MuJoCo's ``gaintype="fixed"``,
``biastype="affine"`` actuators,

    force_j = gain_j · act_j + bias_j,
    gain_j = ḡ_j · Π_k (1 − ρ_k(t)),   bias_j = b̄_j + Σ_k f_k(t)

which is seed 000 eq. 1 (U = u(1 − ρ) + α f) applied inside the
physics. A ``failure`` forces
gain and bias to 0 from its onset (rotor stuck at zero thrust, seed 001 β = 1). Several faults
may act on one actuator at once: losses multiply, biases add. ``reset`` restores the nominal
model bit for bit.

The schedule is evaluated by one compiled function, :func:`apply_rows`, over a table of profile
rows (:mod:`uav_mj.profiles`): :meth:`FaultLayer.apply` calls it on the Python callback and the
compiled callback (:mod:`uav_mj.fastpath`) calls it on the same arrays.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import mujoco
import numpy as np
from numba import njit

from uav_mj.errors import ConfigError
from uav_mj.profiles import ROW_N, Profile, Step, value_at


@dataclass(frozen=True)
class FaultKind:
    """One kind of actuator fault: its code in the profile rows and what its profile means."""

    name: str
    code: int
    meaning: str
    #: axis label of its severity in campaign reports
    severity_label: str


#: Every fault kind, declared once: the scenario parser, campaigns, both callbacks, metrics
#: and the report read this table.
FAULT_KINDS: dict[str, FaultKind] = {k.name: k for k in (
    FaultKind("loss", 0, "profile gives ρ(t) ∈ [0, 1], the effectiveness loss", "loss ρ"),
    FaultKind("bias", 1, "profile gives f(t) in the actuator's units (N or N·m)",
              "bias, N (N·m)"),
    FaultKind("failure", 2, "from t0 on (until t1) the actuator produces nothing", "variant"),
)}
FaultType = Literal[*FAULT_KINDS]  # type: ignore[valid-type]
_LOSS, _BIAS = FAULT_KINDS["loss"].code, FAULT_KINDS["bias"].code


@njit(cache=True)
def apply_rows(rows, nf, nom, gain, bias, failed, gainprm, biasprm, t):
    """Evaluate ``nf`` fault rows at ``t`` and write the actuator parameters.

    ``rows``: ``nf`` profile rows (owner = actuator index, type = :data:`FAULT_KINDS` code);
    ``nom``: nominal gain (nu), nominal bias (nu), affected flags (nu); ``gain``, ``bias``,
    ``failed`` (nu): the truth, written; ``gainprm``, ``biasprm``: MuJoCo's
    ``actuator_gainprm`` / ``actuator_biasprm`` flattened (10 per actuator).
    """
    nu = gain.shape[0]
    for i in range(nu):
        if nom[2 * nu + i] != 0.0:
            gain[i] = 1.0
            bias[i] = 0.0
            failed[i] = 0.0
    for k in range(nf):
        o = k * ROW_N
        i = int(rows[o])
        typ = rows[o + 1]
        if typ == _LOSS:  # losses multiply
            gain[i] *= 1.0 - value_at(rows, o, t)
        elif typ == _BIAS:  # biases add
            bias[i] += value_at(rows, o, t)
        elif t >= rows[o + 3] and t < rows[o + 4]:
            failed[i] = 1.0
    for i in range(nu):
        if nom[2 * nu + i] != 0.0:
            if failed[i] != 0.0:
                gain[i] = 0.0
                bias[i] = 0.0
            gainprm[i * 10] = nom[i] * gain[i]
            biasprm[i * 10] = nom[nu + i] + bias[i]


@dataclass(frozen=True)
class FaultSpec:
    """One scheduled fault on one actuator.

    ``type`` is one of :data:`FAULT_KINDS` (loss: ``profile`` gives ρ(t) ∈ [0, 1]; bias: f(t)
    in the actuator's units; failure: from ``profile.t0`` on, the actuator produces nothing).
    """

    actuator: str
    type: FaultType
    profile: Profile

    @property
    def t0(self) -> float:
        return self.profile.t0


class FaultLayer:
    """Writes ``actuator_gainprm[:, 0]`` and ``actuator_biasprm[:, 0]`` on a schedule."""

    def __init__(self, model: mujoco.MjModel, faults: tuple[FaultSpec, ...] | list[FaultSpec]):
        self.model = model
        self.faults = tuple(faults)
        self.nominal_gainprm = model.actuator_gainprm.copy()
        self.nominal_biasprm = model.actuator_biasprm.copy()
        self._g0 = self.nominal_gainprm[:, 0].copy()
        self._b0 = self.nominal_biasprm[:, 0].copy()
        self._idx: list[int] = []
        for k, f in enumerate(self.faults):
            i = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, f.actuator)
            if i < 0:
                names = [model.actuator(j).name for j in range(model.nu)]
                raise ConfigError(
                    f"unknown actuator {f.actuator!r}; this airframe has {', '.join(names)}",
                    key=f"faults[{k}].actuator",
                )
            if f.type == "loss":
                p = f.profile
                lo = getattr(p, "offset", 0.0) - abs(getattr(p, "amplitude", 0.0))
                hi = getattr(p, "offset", 0.0) + abs(getattr(p, "amplitude", 0.0))
                val = getattr(p, "value", None)
                if val is not None:
                    lo, hi = min(lo, val), max(hi, val)
                if lo < 0.0 or hi > 1.0:
                    raise ConfigError(
                        f"a loss ρ(t) must stay in [0, 1]; this profile reaches [{lo}, {hi}]",
                        key=f"faults[{k}].profile",
                    )
            self._idx.append(i)
        nu = model.nu
        #: Truth, logged: effectiveness multiplier 1 − ρ (relative to nominal), bias (N) and
        #: failed (1.0 failed, 0.0 not).
        self.gain = np.ones(nu)
        self.bias = np.zeros(nu)
        self.failed = np.zeros(nu)
        self._affected = sorted(set(self._idx))
        #: The schedule as profile rows and the nominal parameters, as :func:`apply_rows` reads
        #: them (the compiled callback reads these same arrays).
        rows = [f.profile.row(float(i), float(FAULT_KINDS[f.type].code))
                for f, i in zip(self.faults, self._idx, strict=True)]
        self.rows = np.array(rows, dtype=float).ravel() if rows else np.zeros(ROW_N)
        aff = np.zeros(nu)
        aff[self._affected] = 1.0
        self.nom = np.concatenate([self._g0, self._b0, aff]).astype(float)

    def reset(self) -> None:
        """Restore the nominal gain and bias parameters exactly."""
        self.model.actuator_gainprm[:] = self.nominal_gainprm
        self.model.actuator_biasprm[:] = self.nominal_biasprm
        self.gain[:] = 1.0
        self.bias[:] = 0.0
        self.failed[:] = 0.0

    def apply(self, t: float) -> None:
        """Evaluate the schedule at time ``t`` and write the actuator parameters."""
        if not self.faults:
            return
        m = self.model
        apply_rows(self.rows, len(self.faults), self.nom, self.gain, self.bias, self.failed,
                   m.actuator_gainprm.reshape(-1), m.actuator_biasprm.reshape(-1), t)


def failure(actuator: str, t0: float) -> FaultSpec:
    """Convenience: a total failure of ``actuator`` from ``t0``."""
    return FaultSpec(actuator=actuator, type="failure", profile=Step(t0=t0, value=1.0))
