"""Nominal parameters of an airframe, read once from its compiled MuJoCo model.

Controllers and observers get a frozen :class:`NominalParams` snapshot at construction and never
hold the live ``MjModel``: a fault injected into the model (actuator gain/bias) cannot leak into
them, and they can be unit-tested on an analytic plant without MuJoCo.

The allocation (effectiveness) matrix is derived here from the site poses and actuator gears,
never typed in a second time.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from uav_mj.errors import ConfigError


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float, copy=True)
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class NominalParams:
    """Nominal (healthy, as designed) parameters of one airframe.

    Attributes
    ----------
    airframe : str
        Model name (``pixhawk_quad``, ``tilted_hex``, ``wrench_quad``).
    kind : str
        ``"rotor"`` (one thrust actuator per rotor) or ``"wrench"`` (four channel actuators:
        body thrust and three body torques).
    mass : float
        Total mass, kg.
    gravity : float
        Magnitude of gravity, m/s².
    inertia : ndarray (3, 3)
        Inertia about the centre of mass in body axes, kg·m².
    actuator_names : tuple[str, ...]
        MJCF actuator names in actuator order (``rotor1``…``rotorN`` or the four channels).
    B6 : ndarray (6, nu)
        Body wrench ``[Fx, Fy, Fz, τx, τy, τz]`` (N, N·m, body axes, about the CoM) per unit of
        actuator force.
    B4 : ndarray (4, nu)
        Rows ``[Fz, τx, τy, τz]`` of ``B6``: the effectiveness matrix that seed 002 eq. 8 and seed
        001's B describe.
    ctrl_min, ctrl_max : ndarray (nu,)
        Actuator command range (N for rotors; N or N·m for channels).
    motor_tau : ndarray (nu,)
        First-order lag time constant of each actuator, s (0: no lag).
    rotor_pos_b : ndarray (nu, 3)
        Actuator site position relative to the CoM, body axes, m.
    rotor_axis_b : ndarray (nu, 3)
        Unit force direction of each actuator in body axes (tilted for the hex).
    torque_ratio : ndarray (nu,)
        Signed reaction torque per newton of thrust along the rotor axis, m (rotors only; +:
        clockwise rotor whose reaction is along +z).
    drag_linear, drag_quadratic, drag_angular : ndarray (3,)
        Aerodynamic drag coefficients from the model's ``<custom>`` numerics (see models' READMEs).
    hover_ctrl : ndarray (nu,)
        Controls of the ``hover`` keyframe.
    dt_physics : float
        Physics time step of the model, s.
    """

    airframe: str
    kind: str
    mass: float
    gravity: float
    inertia: np.ndarray
    actuator_names: tuple[str, ...]
    B6: np.ndarray
    B4: np.ndarray
    ctrl_min: np.ndarray
    ctrl_max: np.ndarray
    motor_tau: np.ndarray
    rotor_pos_b: np.ndarray
    rotor_axis_b: np.ndarray
    torque_ratio: np.ndarray
    drag_linear: np.ndarray
    drag_quadratic: np.ndarray
    drag_angular: np.ndarray
    hover_ctrl: np.ndarray
    dt_physics: float
    extra: dict = field(default_factory=dict)

    @property
    def nu(self) -> int:
        return len(self.actuator_names)

    @property
    def inertia_diag(self) -> np.ndarray:
        return np.diag(self.inertia).copy()

    @property
    def weight(self) -> float:
        return self.mass * self.gravity

    @staticmethod
    def from_model(model: mujoco.MjModel, airframe: str | None = None) -> NominalParams:
        """Read the nominal parameters of the (single free) vehicle body in ``model``.

        The model must be in its nominal state (no fault applied); :class:`uav_mj.faults.FaultLayer`
        guarantees that by restoring gains and biases on reset.
        """
        root = find_vehicle_body(model)
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        name = airframe or model.names[model.name_bodyadr[root] :].split(b"\0", 1)[0].decode()

        R_b = data.xmat[root].reshape(3, 3)
        com = data.subtree_com[root].copy()
        mass = float(model.body_subtreemass[root])
        inertia = _subtree_inertia(model, data, root, com, R_b)

        nu = model.nu
        names = tuple(model.actuator(i).name for i in range(nu))
        B6 = np.zeros((6, nu))
        pos_b = np.zeros((nu, 3))
        axis_b = np.zeros((nu, 3))
        ratio = np.zeros(nu)
        for i in range(nu):
            if model.actuator_trntype[i] != mujoco.mjtTrn.mjTRN_SITE:
                raise ConfigError(
                    f"actuator {names[i]!r} must use a site transmission (got trntype "
                    f"{int(model.actuator_trntype[i])})",
                    source=name,
                )
            sid = model.actuator_trnid[i, 0]
            R_s = R_b.T @ data.site_xmat[sid].reshape(3, 3)
            r = R_b.T @ (data.site_xpos[sid] - com)
            gear = model.actuator_gear[i]
            f = R_s @ gear[:3]
            tau = np.cross(r, f) + R_s @ gear[3:6]
            B6[:3, i] = f
            B6[3:, i] = tau
            pos_b[i] = r
            fn = np.linalg.norm(f)
            axis_b[i] = f / fn if fn > 0 else 0.0
            ratio[i] = gear[5] / gear[2] if gear[2] != 0 else 0.0

        kind = "rotor" if all(n.startswith("rotor") for n in names) else "wrench"
        dyn = model.actuator_dyntype
        tau_m = np.where(dyn != mujoco.mjtDyn.mjDYN_NONE, model.actuator_dynprm[:, 0], 0.0)

        key = model.key("hover").id if _has(model, mujoco.mjtObj.mjOBJ_KEY, "hover") else -1
        hover = model.key_ctrl[key].copy() if key >= 0 else np.zeros(nu)

        return NominalParams(
            airframe=name,
            kind=kind,
            mass=mass,
            gravity=float(-model.opt.gravity[2]),
            inertia=_frozen(inertia),
            actuator_names=names,
            B6=_frozen(B6),
            B4=_frozen(B6[2:]),
            ctrl_min=_frozen(model.actuator_ctrlrange[:, 0]),
            ctrl_max=_frozen(model.actuator_ctrlrange[:, 1]),
            motor_tau=_frozen(tau_m),
            rotor_pos_b=_frozen(pos_b),
            rotor_axis_b=_frozen(axis_b),
            torque_ratio=_frozen(ratio),
            drag_linear=_frozen(_numeric(model, "drag_linear", 3)),
            drag_quadratic=_frozen(_numeric(model, "drag_quadratic", 3)),
            drag_angular=_frozen(_numeric(model, "drag_angular", 3)),
            hover_ctrl=_frozen(hover),
            dt_physics=float(model.opt.timestep),
        )


def _has(model: mujoco.MjModel, objtype: int, name: str) -> bool:
    return mujoco.mj_name2id(model, objtype, name) >= 0


def _numeric(model: mujoco.MjModel, name: str, size: int) -> np.ndarray:
    i = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_NUMERIC, name)
    if i < 0:
        return np.zeros(size)
    adr, n = model.numeric_adr[i], model.numeric_size[i]
    if n != size:
        raise ConfigError(f"<numeric name={name!r}> must have {size} values, has {n}")
    return model.numeric_data[adr : adr + n].copy()


def find_vehicle_body(model: mujoco.MjModel) -> int:
    """Id of the body carrying the model's only free joint (the vehicle)."""
    free = [j for j in range(model.njnt) if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE]
    if len(free) != 1:
        raise ConfigError(
            f"the model must have exactly one free joint (the vehicle), has {len(free)}"
        )
    return int(model.jnt_bodyid[free[0]])


def _subtree_inertia(
    model: mujoco.MjModel, data: mujoco.MjData, root: int, com: np.ndarray, R_b: np.ndarray
) -> np.ndarray:
    """Inertia of the subtree of ``root`` about ``com``, in the root body's axes."""
    total = np.zeros((3, 3))
    for b in range(model.nbody):
        # body b belongs to the subtree if root is among its ancestors
        a = b
        while a not in (0, root):
            a = model.body_parentid[a]
        if a != root or model.body_mass[b] == 0:
            continue
        R_i = data.ximat[b].reshape(3, 3)
        I_w = R_i @ np.diag(model.body_inertia[b]) @ R_i.T
        d = data.xipos[b] - com
        I_w = I_w + model.body_mass[b] * (d @ d * np.eye(3) - np.outer(d, d))
        total += R_b.T @ I_w @ R_b
    return total
