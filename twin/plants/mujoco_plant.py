"""The MuJoCo twin: models/aero.xml with a parameter set applied through MjSpec, and its Plant.

There is one model file. :func:`apply_params` writes a :class:`~twin.core.params.ParamSet` into a spec
loaded from it (inertials, damping, stiffness, rotor positions, gears, voltage range, gravity, time
step), so no XML is copied per parameter set. models/README.md derives why the result has the
paper's mass matrix and bias forces at every pitch angle and the torques ``K @ V`` at zero pitch.

Axis order. MuJoCo's generalized coordinates are ``(yaw, pitch)`` (the yoke's hinge comes first in
the tree); the project's are ``(theta, psi) = (pitch, yaw)``. :class:`AxisMap` is the one place that
maps between them; nothing else in the project indexes ``qpos`` or ``qvel``.

Where the model files are: :mod:`twin.plants.mjcf` (the package ``twin.models``, read through
:mod:`importlib.resources`; :func:`~twin.plants.mjcf.model_spec`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from twin.core.disturbance_file import check_position
from twin.core.equations import PITCH_STOP, STOP_DAMPRATIO, STOP_IMPEDANCE, STOP_TIMECONST
from twin.core.errors import UserError
from twin.core.params import ParamSet, check_inertias
from twin.plants.mjcf import model_spec, set_linear
from twin.plants.plant_base import SimulatedPlant
from twin.plants.rotor_model import RotorMap, air_coefficients, air_controls, attach_rotors, midstep_speed

#: Names of the elements of models/aero.xml that a parameter set changes.
PITCH_JOINT, YAW_JOINT = "pitch", "yaw"
BEAM_BODY, YOKE_BODY = "beam", "yoke"
PITCH_ROTOR, YAW_ROTOR = "pitch_rotor", "yaw_rotor"
PITCH_MOUNT, YAW_MOUNT = "pitch_rotor_mount", "yaw_rotor_mount"
BEAM_TUBE = "beam_tube"
LEVEL_KEY = "level"


class MujocoWarningError(RuntimeError):
    """MuJoCo raised a warning while stepping (an instability, a NaN, a bad control).

    MuJoCo's own reaction to such a warning is to reset the state silently; the twin refuses to go
    on with a state that is not the integral of its dynamics.
    """


# -- where the model files are: twin.plants.mjcf (imported above) ----------------------------------

# -- what a parameter set means for the model ----------------------------------------------------
def side_inertia(p: ParamSet) -> float:
    """The beam's equal inertias about its long axis and its vertical axis, ``Is``, kg m^2.

    The paper's yaw inertia ``Jy + m l_cm^2 cos^2(theta)`` has no ``sin^2(theta)`` term, which needs
    the beam's inertias about x (along the beam) and z to be equal (models/README.md, step 3).
    ``Is`` must lie in ``[Jp/2, Jy)`` (:func:`twin.core.params.check_inertias`, which every loaded set
    passes). The rule: the midpoint of ``[Jp/2, Jy]``, which keeps a margin to both bounds. The
    dynamics do not depend on the choice.

    Raises
    ------
    UserError
        If ``Jy <= Jp/2``: no rigid beam and yoke give the paper's constant ``Jy``.
    """
    check_inertias(p, f"parameter set '{p.name}'")
    return 0.5 * (0.5 * p.Jp + p.Jy)


def trim_volts(p: ParamSet) -> np.ndarray:
    """Voltages ``(V_p, V_y)`` that hold the beam level at rest: ``K V = (m g l_cm, 0)``, clipped to ±v_max."""
    v = np.linalg.solve(p.K, np.array([p.m * p.g * p.l_cm, 0.0]))
    return np.clip(v, -p.v_max, p.v_max)


def apply_params(spec: mujoco.MjSpec, p: ParamSet, physics_dt: float = 1e-3) -> None:
    """Write the parameter set ``p`` into a spec of aero.xml (or of scene.xml, which includes it).

    Parameters
    ----------
    spec : mujoco.MjSpec
        Loaded from models/aero.xml or models/scene.xml; changed in place.
    p : ParamSet
    physics_dt : float
        MuJoCo time step, s.

    Raises
    ------
    UserError
        If ``p`` admits no beam inertia (see :func:`side_inertia`).
    """
    i_side = side_inertia(p)
    spec.option.timestep = physics_dt
    spec.option.gravity = [0.0, 0.0, -p.g]

    beam = spec.body(BEAM_BODY)
    beam.mass = p.m
    beam.ipos = [p.l_cm, 0.0, 0.0]
    beam.iquat = [1.0, 0.0, 0.0, 0.0]
    beam.inertia = [i_side, p.Jp, i_side]
    yoke = spec.body(YOKE_BODY)
    yoke.ipos = [0.0, 0.0, 0.0]
    yoke.iquat = [1.0, 0.0, 0.0, 0.0]
    i_yoke = p.Jy - i_side
    yoke.inertia = [i_yoke, i_yoke, i_yoke]

    pitch, yaw = spec.joint(PITCH_JOINT), spec.joint(YAW_JOINT)
    set_linear(pitch, "damping", p.Dp)
    set_linear(yaw, "damping", p.Dy)
    set_linear(pitch, "stiffness", p.Ksp)
    set_linear(yaw, "stiffness", 0.0)
    pitch.springref = 0.0
    set_pitch_stops(pitch)

    spec.frame(PITCH_MOUNT).pos = [p.r_p, 0.0, 0.0]
    spec.frame(YAW_MOUNT).pos = [-p.r_y, 0.0, 0.0]
    spec.geom(BEAM_TUBE).fromto = [-p.r_y, 0.0, 0.0, p.r_p, 0.0, 0.0]

    pr, yr = spec.actuator(PITCH_ROTOR), spec.actuator(YAW_ROTOR)
    pr.gear = [0.0, 0.0, p.Kpp / p.r_p, 0.0, 0.0, p.Kyp]
    yr.gear = [0.0, 0.0, p.Kyy / p.r_y, 0.0, 0.0, p.Kpy]
    for act in (pr, yr):
        act.ctrlrange = [-p.v_max, p.v_max]

    key = spec.key(LEVEL_KEY)
    key.qpos = [0.0, 0.0]
    key.qvel = [0.0, 0.0]
    key.ctrl = trim_volts(p).tolist()

    if p.fidelity == "rotor":

        attach_rotors(spec, p, i_side)
        # The stand twin's dry friction is a constraint at every step, whose solver warm-starts from the
        # last step (MuJoCo's default, as the stand twin was measured); aero.xml turns the warm start off
        # for the ideal model's one constraint, the pitch stop, which is then solved exactly.
        spec.option.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_WARMSTART)


#: MuJoCo's impedance curve of the stops' limit: constant (``d0 = dwidth``), so width, midpoint and power
#: (MuJoCo's defaults) do not matter.
STOP_SOLIMP = (STOP_IMPEDANCE, STOP_IMPEDANCE, 0.001, 0.5, 2.0)


def set_pitch_stops(pitch) -> None:
    """Give the pitch hinge of a spec the beam's stops: a soft limit at ``±PITCH_STOP`` (rad) with the contact
    of :func:`twin.core.equations.stop_lanes` (``solreflimit``, ``solimplimit``), the numbers' one place."""
    pitch.limited = mujoco.mjtLimited.mjLIMITED_TRUE
    pitch.range = [-PITCH_STOP, PITCH_STOP]
    pitch.solref_limit = [STOP_TIMECONST, STOP_DAMPRATIO]
    pitch.solimp_limit = list(STOP_SOLIMP)


def load_spec(p: ParamSet, physics_dt: float = 1e-3, scene: bool = False) -> mujoco.MjSpec:
    """A spec of aero.xml (or scene.xml) with ``p`` applied, not yet compiled."""
    spec = model_spec("scene.xml" if scene else "aero.xml")
    apply_params(spec, p, physics_dt)
    return spec


def build_model(p: ParamSet, physics_dt: float = 1e-3, scene: bool = False) -> mujoco.MjModel:
    """Compile the AERO with parameter set ``p``.

    Parameters
    ----------
    p : ParamSet
    physics_dt : float
        Time step, s.
    scene : bool
        Compile models/scene.xml (floor, lights, cameras; for rendering) instead of aero.xml alone.
        The dynamics are the same.
    """
    return load_spec(p, physics_dt, scene).compile()


def dynamics_model(p: ParamSet, physics_dt: float = 1e-3, payloads=()) -> mujoco.MjModel:
    """models/aero.xml with ``p`` applied and the visual elements removed: what the plants step.

    Geoms, meshes, materials and sensors carry no dynamics in models/aero.xml (``contype =
    conaffinity = 0``, ``mass = 0``, ``inertiafromgeom = false``); without them a step is cheaper
    (mostly the six sensors, evaluated at every RK4 stage; docs/performance.md §2) and the
    trajectory is the same bit for bit. Each of ``payloads`` (:class:`~twin.core.disturbance_file.Payload`)
    adds a body ``payload<i>`` welded to the beam at its position, massless until the plant gives it
    its mass (:func:`payload_body`).
    """
    spec = load_spec(p, physics_dt)
    for group in (spec.geoms, spec.meshes, spec.materials, spec.sensors):
        for element in list(group):
            spec.delete(element)
    beam = spec.body(BEAM_BODY)
    for i, load in enumerate(payloads):
        beam.add_body(name=payload_body(i), pos=list(load.position_m), ipos=[0.0, 0.0, 0.0], mass=0.0,
                      inertia=[0.0, 0.0, 0.0])
    return spec.compile()


def payload_body(i: int) -> str:
    """The name of the body of the ``i``-th payload (:func:`dynamics_model`)."""
    return f"payload{i}"


def model_xml(p: ParamSet, physics_dt: float = 1e-3) -> str:
    """The MJCF text of aero.xml with ``p`` applied (what a log attaches to say which model ran).

    MuJoCo's XML writer prints 6 significant digits; the attributes a parameter set changes are
    rewritten at full (round-trip) precision, so the text compiles to exactly the same dynamics.
    """
    spec = load_spec(p, physics_dt)
    spec.compile()
    return _restore_precision(spec.to_xml(), spec)


#: (tag, XML attribute) -> spec attribute, for the attributes :func:`apply_params` writes.
_APPLIED_ATTRIBUTES = {
    ("inertial", "pos"): "ipos", ("inertial", "mass"): "mass", ("inertial", "diaginertia"): "inertia",
    ("joint", "damping"): "damping", ("joint", "stiffness"): "stiffness", ("joint", "springref"): "springref",
    ("joint", "range"): "range", ("joint", "solreflimit"): "solref_limit", ("joint", "solimplimit"): "solimp_limit",
    ("frame", "pos"): "pos",
    ("general", "gear"): "gear", ("general", "ctrlrange"): "ctrlrange",
    ("dcmotor", "ctrlrange"): "ctrlrange",
    # the stand twin (twin.plants.rotor_model): dry friction, the DC motors' constants and current limit
    ("joint", "frictionloss"): "frictionloss", ("general", "gainprm"): "gainprm",
    ("general", "biasprm"): "biasprm", ("general", "forcerange"): "forcerange",
    ("motor", "gear"): "gear", ("motor", "ctrlrange"): "ctrlrange",
    ("key", "qpos"): "qpos", ("key", "qvel"): "qvel", ("key", "ctrl"): "ctrl",
    ("option", "timestep"): "timestep", ("option", "gravity"): "gravity",
}


def _restore_precision(xml: str, spec: mujoco.MjSpec) -> str:
    """Rewrite the applied numeric attributes of ``xml`` with the spec's values at full precision."""
    import xml.etree.ElementTree as ET

    root = ET.fromstring(xml)
    parents = {child: parent for parent in root.iter() for child in parent}
    finders = {"joint": spec.joint, "frame": spec.frame, "general": spec.actuator, "motor": spec.actuator,
               "key": spec.key}
    for elem in root.iter():
        if elem.tag == "option":
            owner = spec.option
        elif elem.tag == "inertial":
            owner = spec.body(parents[elem].get("name", ""))
        elif elem.tag in finders and elem.get("name"):
            owner = finders[elem.tag](elem.get("name"))
        else:
            continue
        if owner is None:
            continue
        if elem.tag == "frame" and "quat" in elem.attrib and owner.alt.type == mujoco.mjtOrientation.mjORIENTATION_ZAXIS:
            # a frame given by its z axis (the tail rotor's mount): the writer rounds the quaternion it
            # derives; the axis itself compiles to the original bits
            del elem.attrib["quat"]
            elem.set("zaxis", " ".join(repr(float(v)).removesuffix(".0") for v in owner.alt.zaxis))
        for attr, text in list(elem.attrib.items()):
            spec_attr = _APPLIED_ATTRIBUTES.get((elem.tag, attr))
            if spec_attr is None:
                continue
            values = np.ravel(getattr(owner, spec_attr))
            n = len(text.split())
            if values.size >= n:
                elem.set(attr, " ".join(repr(float(v)).removesuffix(".0") for v in values[:n]))
    return ET.tostring(root, encoding="unicode")


# -- the one place that knows MuJoCo's coordinate order -------------------------------------------
@dataclass(frozen=True)
class AxisMap:
    """Indices of (pitch, yaw) in MuJoCo's ``qpos`` and ``qvel`` / ``qacc`` / ``qfrc_*``.

    ``data.qpos[axes.qpos]`` is ``(theta, psi)``; ``data.qvel[axes.dof]`` is their rates.
    """

    qpos: np.ndarray
    dof: np.ndarray

    @classmethod
    def of(cls, model: mujoco.MjModel) -> "AxisMap":
        """Look the two hinges up by name in a compiled model."""
        ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in (PITCH_JOINT, YAW_JOINT)]
        if min(ids) < 0:
            raise RuntimeError("the model lacks a hinge named 'pitch' or 'yaw'")
        return cls(qpos=model.jnt_qposadr[ids].copy(), dof=model.jnt_dofadr[ids].copy())


def mass_matrix(model: mujoco.MjModel, data: mujoco.MjData, axes: AxisMap | None = None) -> np.ndarray:
    """MuJoCo's joint-space mass matrix at ``data``'s last forward pass, rows and columns (pitch, yaw).

    Parameters
    ----------
    model, data : MuJoCo model and data after ``mj_forward`` (or a step).
    axes : AxisMap, optional
        Looked up from ``model`` if not given.

    Returns
    -------
    ndarray, shape (2, 2), kg m^2
    """
    axes = axes or AxisMap.of(model)
    full = np.zeros((model.nv, model.nv))
    try:
        mujoco.mj_fullM(model, data, full)  # MuJoCo >= 3.5: (m, d, dst)
    except TypeError:
        mujoco.mj_fullM(model, full, data.qM)  # older: (m, dst, M)
    return full[np.ix_(axes.dof, axes.dof)]


# -- the plant ----------------------------------------------------------------------------------
class MujocoPlant(SimulatedPlant):
    """The MuJoCo twin behind the Plant interface.

    Voltage clamping, the disturbance, rotor lag and sensors are those of
    :class:`~twin.plants.plant_base.SimulatedPlant`; this class only advances MuJoCo. Voltages go to the
    actuators ``pitch_rotor`` and ``yaw_rotor``; a disturbance torque goes to ``qfrc_applied``.
    With a rotor-fidelity set the model is the stand twin (:mod:`twin.plants.rotor_model`): voltages go
    to the DC motors ``main_motor`` and ``tail_motor``, the rotors start at rest, and before every
    physics step the plant sets the air's thrust and drag from the rotor speeds.
    ``model`` is :func:`dynamics_model` (no geoms, meshes or sensors: nothing to render; use
    :func:`build_model` for that).

    Parameters
    ----------
    params : ParamSet
        True parameters of the helicopter.
    control_period, physics_dt, disturbance, realism
        As for :class:`~twin.plants.plant_base.SimulatedPlant`; ``physics_dt`` becomes MuJoCo's time step.

    Raises
    ------
    MujocoWarningError
        From :meth:`step` if MuJoCo warns (instability, NaN) while stepping.
    """

    name = "mujoco"
    takes_changes = True

    def __init__(self, params: ParamSet, control_period: float = 1e-3, physics_dt: float | None = None,
                 disturbance=None, realism=None, changes=()):
        super().__init__(params, control_period=control_period, physics_dt=physics_dt,
                         disturbance=disturbance, realism=realism, changes=changes)
        payloads = [c for c in self.changes if c.kind == "payload"]
        for c in payloads:
            check_position(c.position_m, params.r_p, params.r_y, "payload")
        self.model = dynamics_model(params, self.physics_dt, payloads)
        self._payload_ids = [mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, payload_body(i))
                             for i in range(len(payloads))]
        self.data = mujoco.MjData(self.model)
        self.axes = AxisMap.of(self.model)
        self._warnings = self.data.warning.number  # a live view of MuJoCo's warning counters
        self._no_warnings = bytes(self._warnings.nbytes)
        self.rotors = None
        if params.fidelity == "rotor":

            self._wprev = None
            self.rotors = RotorMap.of(self.model)
            self._air = air_coefficients(params)
        # The hot path works on plain ints and cached array views: fancy indexing with the AxisMap
        # arrays and MjData's attribute lookups cost more than the 2-dof physics between them.
        self._iq = (int(self.axes.qpos[0]), int(self.axes.qpos[1]))
        self._iv = (int(self.axes.dof[0]), int(self.axes.dof[1]))
        d = self.data
        self._qpos, self._qvel, self._qacc, self._qfrc, self._ctrl = d.qpos, d.qvel, d.qacc, d.qfrc_applied, d.ctrl
        # the hinges' own friction, which an added friction adds to (and a reset restores)
        self._base_friction = (self.model.dof_frictionloss.copy(), self.model.dof_damping.copy())

    # -- accessors by meaning (copies) --------------------------------------------------------
    def pitch(self) -> float:
        """True pitch angle theta, rad."""
        return float(self.data.qpos[self.axes.qpos[0]])

    def yaw(self) -> float:
        """True yaw angle psi, rad."""
        return float(self.data.qpos[self.axes.qpos[1]])

    def pitch_rate(self) -> float:
        """True pitch rate, rad/s."""
        return float(self.data.qvel[self.axes.dof[0]])

    def yaw_rate(self) -> float:
        """True yaw rate, rad/s."""
        return float(self.data.qvel[self.axes.dof[1]])

    def generalized_torque(self) -> np.ndarray:
        """Torques of the rotors on (pitch, yaw) at the current state and voltages, N m.

        A forward pass first: after a step that did not compute the acceleration
        (``report_accel`` false), MuJoCo's actuator forces are those of RK4's last stage.
        """
        mujoco.mj_forward(self.model, self.data)
        return self.data.qfrc_actuator[self.axes.dof].copy()

    # -- SimulatedPlant hooks -----------------------------------------------------------------
    def _set_state(self, x0):
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        d.qpos[self.axes.qpos] = x0[:2]
        d.qvel[self.axes.dof] = x0[2:]
        if self.rotors is not None:
            self._wprev = None
            self._set_air()
        mujoco.mj_forward(m, d)
        self._check("resetting")

    def set_rotor_speeds(self, omega) -> None:
        """Set the (main, tail) rotor speeds, rad/s, after :meth:`reset` (a replay from a logged state)."""
        if self.rotors is None:
            raise UserError(f"parameter set '{self.params.name}' has no rotors to set (ideal fidelity).")
        wm, wt = np.asarray(omega, dtype=float).reshape(2).tolist()
        self._qvel[self.rotors.dof[0]] = wm
        self._qvel[self.rotors.dof[1]] = wt
        self._wprev = None
        self._set_air()
        mujoco.mj_forward(self.model, self.data)

    def _apply_change(self, change) -> None:
        """A payload gets its mass (a point mass: no inertia about its own centre; MuJoCo adds its
        gravity, its inertia about the axes and its coupling); an added friction adds to the hinge's
        ``frictionloss`` (Coulomb, N m) and ``damping`` (viscous, N m s/rad)."""
        m = self.model
        if change.kind == "payload":
            b = self._payload_ids[[c for c in self.changes if c.kind == "payload"].index(change)]
            m.body_mass[b] = change.mass_kg
            m.body_inertia[b] = 0.0
        else:
            dof = self._iv[0] if change.axis == "pitch" else self._iv[1]
            m.dof_frictionloss[dof] += change.coulomb_N_m
            m.dof_damping[dof] += change.viscous_N_m_s

    def _revert_changes(self) -> None:
        m = self.model
        for b in self._payload_ids:
            m.body_mass[b] = 0.0
        m.dof_frictionloss[:], m.dof_damping[:] = self._base_friction

    def _rotor_speeds(self):
        if self.rotors is None:
            return None
        v = self._qvel
        return np.array((v[self.rotors.dof[0]], v[self.rotors.dof[1]]))

    def _set_air(self) -> None:
        """Thrust and drag controls for the next physics step (held over it), from the rotor speeds.

        Evaluated at the speed extrapolated to the middle of the step from the last two,
        ``omega + (omega - omega_prev)/2`` (:func:`twin.plants.rotor_model.midstep_speed`): second order
        in the step where holding the speed at the step's start would be first order.
        """
        r, v, ctrl = self.rotors, self._qvel, self._ctrl
        prev = self._wprev
        now = (v[r.dof[0]], v[r.dof[1]])
        for i in (0, 1):
            f, d = air_controls(self._air[i], midstep_speed(now[i], None if prev is None else prev[i]))
            ctrl[r.thrust[i]] = f
            ctrl[r.drag[i]] = d
        self._wprev = now

    def _advance(self, volts, tau, n_steps):
        if self.rotors is not None:
            self._advance_rotors(volts, tau, n_steps)
            return
        self._ctrl[:] = volts  # actuator order is (pitch_rotor, yaw_rotor) = (V_p, V_y)
        tp, ty = tau.tolist()
        self._qfrc[self._iv[0]] = tp
        self._qfrc[self._iv[1]] = ty
        mujoco.mj_step(self.model, self.data, n_steps)
        self._check("stepping")

    def _advance_rotors(self, volts, tau, n_steps):
        r, ctrl = self.rotors, self._ctrl
        vm, vt = volts.tolist()
        ctrl[r.motor[0]] = vm
        ctrl[r.motor[1]] = vt
        tp, ty = tau.tolist()
        self._qfrc[self._iv[0]] = tp
        self._qfrc[self._iv[1]] = ty
        for _ in range(n_steps):
            mujoco.mj_step(self.model, self.data)
            self._set_air()  # for the next step (and for _accel's forward pass)
        self._check("stepping")

    def _state(self):
        (ip, iy), (vp, vy) = self._iq, self._iv
        q, v = self._qpos.tolist(), self._qvel.tolist()
        x = (q[ip], q[iy], v[vp], v[vy])
        if not all(map(math.isfinite, x)):
            raise MujocoWarningError(f"MuJoCo state became non-finite at t = {self.data.time:.6g} s: {list(x)}")
        return np.array(x)

    def _pitch(self):
        return self._qpos[self._iq[0]]

    def export_state(self) -> dict:
        """:meth:`SimulatedPlant.export_state`, plus on the stand twin ``wprev``: the rotor speeds of the
        previous physics step (None right after a reset), which the next air forces extrapolate from."""
        out = super().export_state()
        if self.rotors is not None:
            out["wprev"] = None if self._wprev is None else tuple(float(w) for w in self._wprev)
        return out

    def import_state(self, state: dict) -> None:
        super().import_state(state)
        if self.rotors is not None and "wprev" in state:
            self._wprev = state["wprev"]

    def _accel(self):
        # The acceleration at the current state under the inputs still held in ctrl / qfrc_applied.
        mujoco.mj_forward(self.model, self.data)
        a = self._qacc.tolist()
        return np.array((a[self._iv[0]], a[self._iv[1]]))

    def _check(self, doing: str) -> None:
        if self._warnings.tobytes() != self._no_warnings:  # any counter non-zero (cheaper than .any())
            names = [name for name, w in mujoco.mjtWarning.__members__.items()
                     if int(w) < len(self._warnings) and self._warnings[int(w)]]
            raise MujocoWarningError(
                f"MuJoCo warned ({', '.join(names)}) while {doing} at t = {self.data.time:.6g} s; "
                f"the state is no longer the integral of the dynamics."
            )
