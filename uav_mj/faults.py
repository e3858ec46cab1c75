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
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import mujoco
import numpy as np

from uav_mj.errors import ConfigError
from uav_mj.profiles import Profile, Step

FaultType = Literal["loss", "bias", "failure"]


@dataclass(frozen=True)
class FaultSpec:
    """One scheduled fault on one actuator.

    ``type = "loss"``: ``profile`` gives ρ(t) ∈ [0, 1] (effectiveness loss);
    ``"bias"``: ``profile`` gives f(t) in the actuator's units (N or N·m);
    ``"failure"``: from ``profile.t0`` on, the actuator produces nothing.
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
        #: Truth, logged: effectiveness multiplier 1 − ρ (relative to nominal) and bias (N).
        self.gain = np.ones(nu)
        self.bias = np.zeros(nu)
        self.failed = np.zeros(nu, dtype=bool)
        self._affected = sorted(set(self._idx))

    def reset(self) -> None:
        """Restore the nominal gain and bias parameters exactly."""
        self.model.actuator_gainprm[:] = self.nominal_gainprm
        self.model.actuator_biasprm[:] = self.nominal_biasprm
        self.gain[:] = 1.0
        self.bias[:] = 0.0
        self.failed[:] = False

    def apply(self, t: float) -> None:
        """Evaluate the schedule at time ``t`` and write the actuator parameters."""
        if not self.faults:
            return
        gain, bias, failed = self.gain, self.bias, self.failed
        for i in self._affected:
            gain[i] = 1.0
            bias[i] = 0.0
            failed[i] = False
        for f, i in zip(self.faults, self._idx, strict=True):
            if f.type == "loss":
                gain[i] *= 1.0 - f.profile(t)
            elif f.type == "bias":
                bias[i] += f.profile(t)
            elif t >= f.profile.t0 and t < getattr(f.profile, "t1", np.inf):
                failed[i] = True
        gp, bp = self.model.actuator_gainprm, self.model.actuator_biasprm
        for i in self._affected:
            if failed[i]:
                gain[i] = 0.0
                bias[i] = 0.0
            gp[i, 0] = self._g0[i] * gain[i]
            bp[i, 0] = self._b0[i] + bias[i]


def failure(actuator: str, t0: float) -> FaultSpec:
    """Convenience: a total failure of ``actuator`` from ``t0``."""
    return FaultSpec(actuator=actuator, type="failure", profile=Step(t0=t0, value=1.0))
