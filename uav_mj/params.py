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
        Model name (``pixhawk_quad``, ``tilted_hex``, ``wrench_quad``, or the path of a user's
        MJCF file).
    kind : str
        ``"rotor"`` (every actuator a rotor, :func:`is_rotor_actuator`) or ``"wrench"`` (four
        channel actuators: body thrust and three body torques).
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
        Actuator command range (N for rotors; N or N·m for channels): ``ctrlrange`` narrowed
        by ``forcerange`` (:func:`ctrl_limits`).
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
        Controls of the ``hover`` keyframe; without one, the least-norm controls whose thrust
        carries the weight with zero torque.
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

        # the kind is read from the gears, not the names: a user's model (Menagerie's X2 calls
        # its rotors thrust1…4) is a rotor airframe when every actuator is a rotor
        kind = "rotor" if nu and all(is_rotor_actuator(model, i) for i in range(nu)) else "wrench"
        dyn = model.actuator_dyntype
        tau_m = np.where(dyn != mujoco.mjtDyn.mjDYN_NONE, model.actuator_dynprm[:, 0], 0.0)
        lo, hi = ctrl_limits(model)

        key = model.key("hover").id if _has(model, mujoco.mjtObj.mjOBJ_KEY, "hover") else -1
        if key >= 0:
            hover = model.key_ctrl[key].copy()
        else:  # no keyframe (a user's model): the least-norm controls that carry the weight
            w = np.array([mass * -model.opt.gravity[2], 0.0, 0.0, 0.0])
            hover = np.linalg.lstsq(B6[2:], w, rcond=None)[0] if nu else np.zeros(0)

        return NominalParams(
            airframe=name,
            kind=kind,
            mass=mass,
            gravity=float(-model.opt.gravity[2]),
            inertia=_frozen(inertia),
            actuator_names=names,
            B6=_frozen(B6),
            B4=_frozen(B6[2:]),
            ctrl_min=_frozen(lo),
            ctrl_max=_frozen(hi),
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


def is_rotor_actuator(model: mujoco.MjModel, i: int) -> bool:
    """Whether actuator ``i`` is a rotor: a force along its site's z axis, optionally with a
    reaction moment about that axis (``gear = [0 0 1 0 0 ±c]``, any nonzero thrust gear)."""
    if model.actuator_trntype[i] != mujoco.mjtTrn.mjTRN_SITE or model.actuator_trnid[i, 1] >= 0:
        return False
    g = model.actuator_gear[i]
    return bool(g[2] != 0.0 and g[0] == 0.0 and g[1] == 0.0 and g[3] == 0.0 and g[4] == 0.0)


def ctrl_limits(model: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray]:
    """Command range of every actuator: its ``ctrlrange``, narrowed by its ``forcerange``.

    With a fixed gain ``g > 0`` (``<motor>``, ``<general gaintype="fixed">``) the nominal force is
    ``g·ctrl + b``, so a force range ``[f0, f1]`` is the command range ``[(f0 − b)/g, (f1 − b)/g]``
    (Menagerie-style models may limit either). Unlimited sides are ±inf.
    """
    nu = model.nu
    lo, hi = np.full(nu, -np.inf), np.full(nu, np.inf)
    for i in range(nu):
        if model.actuator_ctrllimited[i]:
            lo[i], hi[i] = model.actuator_ctrlrange[i]
        g = float(model.actuator_gainprm[i, 0])
        if (model.actuator_forcelimited[i] and g > 0.0
                and model.actuator_gaintype[i] == mujoco.mjtGain.mjGAIN_FIXED):
            affine = model.actuator_biastype[i] == mujoco.mjtBias.mjBIAS_AFFINE
            b = float(model.actuator_biasprm[i, 0]) if affine else 0.0
            f0, f1 = model.actuator_forcerange[i]
            lo[i], hi[i] = max(lo[i], (f0 - b) / g), min(hi[i], (f1 - b) / g)
    return lo, hi


#: What a user's airframe model may weigh and how far a rotor may sit from its centre of mass:
#: outside these it is almost surely in other units (grams, millimetres) than MuJoCo's SI.
PLAUSIBLE_MASS_KG = (1e-3, 1e3)
PLAUSIBLE_ARM_M = 10.0

_LAG_DYN = {int(mujoco.mjtDyn.mjDYN_NONE), int(mujoco.mjtDyn.mjDYN_FILTER),
            int(mujoco.mjtDyn.mjDYN_FILTEREXACT)}
_BIAS_OK = {int(mujoco.mjtBias.mjBIAS_NONE), int(mujoco.mjtBias.mjBIAS_AFFINE)}
_ROTOR_HINT = 'expected one <motor> per rotor on a thrust site, gear="0 0 1 0 0 ±c"'


def check_user_airframe(model: mujoco.MjModel, source: str) -> None:
    """Refuse, in one line naming ``source``, a user's MJCF model the testbed cannot fly.

    ``model`` is the user's model compiled alone (before :mod:`uav_mj.scene` converts it).
    Checked: one free joint (the vehicle); every actuator a rotor (:func:`is_rotor_actuator`)
    with a fixed gain, a bias the fault layer can write, a first-order lag at most, and a
    thrust range; no lumped body-wrench actuators (one actuator per thrust/moment channel, as
    Menagerie's Crazyflie 2 has: a fault of one rotor cannot be expressed on them); rotors that
    control thrust, roll, pitch and yaw (rank 4); SI-plausible mass, arm lengths and gravity;
    enough thrust to hover; no floor of its own (the scene adds one).
    """

    def fail(msg: str) -> ConfigError:
        return ConfigError(msg, source=source, key="sim.airframe")

    try:
        root = find_vehicle_body(model)
    except ConfigError as exc:
        raise fail(f"{exc}: expected one free-flying vehicle body (<freejoint/>)") from None
    for g in range(model.ngeom):
        if model.geom_bodyid[g] == 0 and model.geom_type[g] == mujoco.mjtGeom.mjGEOM_PLANE:
            raise fail("the model has a floor plane: expected the vehicle alone (point "
                       "sim.airframe at the vehicle's file, not its scene.xml); the testbed "
                       "adds floor, light and cameras")
    if model.nu == 0:
        raise fail(f"the model has no actuators: {_ROTOR_HINT}")
    lo, hi = ctrl_limits(model)
    for i in range(model.nu):
        name = model.actuator(i).name or f"#{i}"
        g = model.actuator_gear[i]
        gear = " ".join(f"{v:g}" for v in g)
        if model.actuator_trntype[i] != mujoco.mjtTrn.mjTRN_SITE:
            trn = mujoco.mjtTrn(model.actuator_trntype[i]).name.removeprefix("mjTRN_").lower()
            raise fail(f"actuator {name!r} drives a {trn}, not a site: every actuator must be a "
                       f"rotor ({_ROTOR_HINT})")
        if not np.any(g[:3]) and np.any(g[3:]):
            raise fail(f"actuator {name!r} applies a body moment (gear {gear}): this is a lumped "
                       "thrust/moment model (one actuator per body-wrench channel, like "
                       "Menagerie's Crazyflie 2), on which a fault of one rotor cannot be "
                       f"expressed; {_ROTOR_HINT}")
        if not is_rotor_actuator(model, i):
            raise fail(f"actuator {name!r} (gear {gear}) is not a thrust along its site's z "
                       f"axis: {_ROTOR_HINT}")
        sb = model.site_bodyid[model.actuator_trnid[i, 0]]
        while sb not in (0, root):
            sb = model.body_parentid[sb]
        if sb != root:
            raise fail(f"actuator {name!r} acts on a site outside the vehicle body")
        if model.actuator_gaintype[i] != mujoco.mjtGain.mjGAIN_FIXED:
            raise fail(f"actuator {name!r} must have a fixed gain (force = gain·ctrl, as "
                       "<motor> has): the fault layer scales that gain")
        if int(model.actuator_biastype[i]) not in _BIAS_OK:
            raise fail(f"actuator {name!r} must have no bias or an affine one (the fault layer "
                       "adds bias faults to biasprm[0])")
        if int(model.actuator_dyntype[i]) not in _LAG_DYN:
            raise fail(f"actuator {name!r}: expected no activation dynamics or a first-order "
                       "filter (dyntype filter/filterexact)")
        if not (np.isfinite(lo[i]) and np.isfinite(hi[i]) and hi[i] > lo[i] and hi[i] > 0):
            raise fail(f"actuator {name!r} needs a thrust range in N: expected ctrlrange (or "
                       f"forcerange) with an upper limit > 0, got [{lo[i]:g}, {hi[i]:g}]")
    grav = model.opt.gravity
    if not (grav[0] == 0.0 and grav[1] == 0.0 and grav[2] < 0.0):
        raise fail(f"gravity {' '.join(f'{v:g}' for v in grav)}: expected it along -z "
                   "(world z up)")
    p = NominalParams.from_model(model, source)
    m_lo, m_hi = PLAUSIBLE_MASS_KG
    if not m_lo <= p.mass <= m_hi:
        raise fail(f"total mass {p.mass:g} kg: expected {m_lo:g}–{m_hi:g} kg for a multirotor "
                   "(MuJoCo models are in SI units: kg, m, N)")
    arm = np.linalg.norm(p.rotor_pos_b, axis=1)
    if arm.max() > PLAUSIBLE_ARM_M:
        i = int(arm.argmax())
        raise fail(f"rotor {p.actuator_names[i]!r} is {arm[i]:g} m from the centre of mass: "
                   f"expected ≤ {PLAUSIBLE_ARM_M:g} m (MuJoCo models are in metres)")
    rank = int(np.linalg.matrix_rank(p.B4))
    if rank < 4:
        raise fail(f"the {p.nu} rotors span only {rank} of the 4 channels [Fz, τx, τy, τz]: "
                   "expected rotors placed and spun to control thrust, roll, pitch and yaw")
    lift = float(np.clip(p.B4[0], 0.0, None) @ hi)
    if lift <= p.weight:
        raise fail(f"the rotors lift at most {lift:g} N, not the weight {p.weight:g} N: "
                   "expected ctrlrange in N and mass in kg")


def motor_lag(model: mujoco.MjModel, source: str | None = None) -> np.ndarray | None:
    """The first-order motor lag a user's model asks for, s per actuator, or None.

    A user's model declares it as ``<custom><numeric name="motor_tau" data="τ"/></custom>``
    (one value, or one per actuator), as the drag coefficients are declared; :mod:`uav_mj.scene`
    then gives its rotors ``dyntype="filterexact"``, as the built-in airframes have.
    """
    i = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_NUMERIC, "motor_tau")
    if i < 0:
        return None
    adr, n = model.numeric_adr[i], model.numeric_size[i]
    tau = np.array(model.numeric_data[adr : adr + n], dtype=float)
    if n == 1:
        tau = np.full(model.nu, tau[0])
    if len(tau) != model.nu or not np.all(np.isfinite(tau)) or np.any(tau <= 0.0):
        raise ConfigError(f"<numeric name='motor_tau'> must hold one time constant > 0 s or one "
                          f"per actuator ({model.nu}), got {tau.tolist()}", source=source,
                          key="sim.airframe")
    if np.any(model.actuator_dyntype != mujoco.mjtDyn.mjDYN_NONE):
        raise ConfigError("<numeric name='motor_tau'> asks for a motor lag, but the actuators "
                          "already have activation dynamics: expected one of the two",
                          source=source, key="sim.airframe")
    return tau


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
