"""Plants of many rollouts at once (the batch engine's): the analytic model and the MuJoCo twin for ``n`` parameter sets.

A batch plant is :class:`twin.plants.plant_base.SimulatedPlant` for ``n`` rollouts: state ``(n, 4)``,
each rollout with its own true parameter set, and the same clamp, disturbance
(:func:`~twin.plants.plant_base.disturbance_torque`), rotor lag (:class:`~twin.plants.sensors.RotorLag`)
and sensor model (:class:`~twin.plants.sensors.SensorModel`) as a single plant, on arrays. The batch
loop that drives them is :mod:`twin.sim.batch_loop`; each rollout equals the single run of its parameters
(``tests/test_batch.py``).

MuJoCo side. :class:`MujocoBatchPlant` steps a :class:`mujoco.batch.Batch`: ``n`` simulations
of one model whose state rows (``mjSTATE_INTEGRATION``: time, qpos, qvel, ctrl, qfrc_applied, ...)
the plant reads and writes in place, and one ``Batch.step`` per control period (per physics step
with rotor lag or rotor fidelity) advances all of them in C, on ``threads`` threads. The controller
runs between two calls as one vectorized numpy evaluation on ``(n, 2)`` arrays. Each rollout equals a
loop over one ``MjData`` bit for bit (MuJoCo's guarantee, and ``tests/test_batch.py`` checks it against
the single runs). It replaced one ``mujoco.rollout`` call per control step (state in, state out), which
costs as much with one model shared by all rollouts and more with distinct parameter sets
(docs/performance.md §2 has the figures and how they were taken).

Each rollout's parameter set compiles its own :func:`twin.plants.mujoco_plant.dynamics_model` (models/aero.xml
with the visual elements removed, as :class:`twin.plants.mujoco_plant.MujocoPlant` steps it: geoms, meshes,
materials and sensors carry no dynamics there, and without them a step is cheaper, with the same
trajectory bit for bit: docs/performance.md §2). The batch runs on the first model with every model field in which
the rollouts' models differ *expanded* to their values (``Batch.expand``: masses, inertias, gears,
damping and what the compiler derives from them; 7 small arrays when Jp and Kpp vary), which steps
as fast as one shared model; ``per_rollout = 'models'`` gives the batch the compiled models themselves
(``Batch.set_models``), the same bits but 10 kB of model per rollout to walk through at every call,
which at n = 1000 no longer fits the cache (slower: docs/performance.md §2). A difference that expansion cannot
carry (a field MuJoCo keeps as shared asset data, or ``MjModel.stat`` of a model with constraints,
whose solver it scales) falls back to ``set_models``.

As in :class:`twin.plants.mujoco_plant.MujocoPlant`:

* an ``acceleration`` disturbance ``d`` becomes the torque ``M(q) d`` with the analytic mass
  matrix (:func:`twin.core.equations.inertia`), not MuJoCo's ``mj_mulM`` (which needs a forward pass per
  rollout per step); the two matrices agree to round-off (docs/performance.md §2);
* the true acceleration (``Measurement.accel``) is computed only when the controller asks for it
  (the learning law with ``accel_source = 'true'``), by ``Batch.forward`` (``mj_forward`` in each
  rollout, under the inputs of the step just made).

Parameter sets of rotor fidelity (the stand model, docs/stand-model.md) run as the stand twin
(:mod:`twin.plants.rotor_model`), as in :class:`twin.plants.mujoco_plant.MujocoPlant`: the voltages go to
the DC motors, the rotors start at rest, and the batch makes one ``Batch.step`` per physics step, after
which the air's thrust (N) and drag torque (N m) of every rollout's two rotors are set for the next step
from the rotor speeds extrapolated to mid-step (:func:`twin.plants.rotor_model.midstep_speed`,
:func:`twin.plants.rotor_model.air_controls` on the ``ARRAYS`` lane of :mod:`twin.core.lanes`: the single
plant's law on ``(n, 2)`` arrays, whose operations, a product, an absolute value, a comparison and a
choice, give the same bits in both lanes). An acceleration disturbance becomes the stand model's
``M(q) d`` (:func:`twin.plants.plant_base.disturbance_torque` on arrays). ``BatchMeasurement.rotor_speeds``
carries the (main, tail) rotor speeds, rad/s. One batch holds sets of one fidelity, and the analytic
batch plant integrates the paper-fidelity model only (:func:`batch_refusal` says so in one clause).

Sensors: the realism of a batch is shared by its rollouts (one noise seed, so every rollout sees the
noise sequence its single run would see). A rollout whose voltages or state stop being finite, whose
MuJoCo warning counters rise (MuJoCo then resets it to the model's defaults, where the single plant
raises :class:`twin.plants.mujoco_plant.MujocoWarningError`) or in which MuJoCo raises an error
(:class:`mujoco.batch.SimulationError`, which keeps its state from before the call) is marked
failed at that step and frozen at its last good state; the others go on.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Sequence

import mujoco
import mujoco.batch as mjbatch
import numpy as np

from twin.core import equations as analytic
from twin.core.errors import UserError
from twin.core.lanes import ARRAYS
from twin.core.params import FIELDS, ParamSet
from twin.plants.mujoco_plant import AxisMap, dynamics_model
from twin.plants.plant_base import (
    Disturbance,
    DisturbanceAuthorityWarning,
    advance_held,
    check_authority,
    check_periods,
    check_rotor_lag,
    disturbance_torque,
)
from twin.plants.plant_registry import entry
from twin.plants.rotor_model import RotorMap, air_coefficients, air_controls, midstep_speed
from twin.plants.sensors import Realism, RotorLag, SensorModel

#: How :class:`MujocoBatchPlant` gives each rollout its parameters (module docstring).
PER_ROLLOUT = ("fields", "models")


# -- parameters of many rollouts -------------------------------------------------------------------
@dataclass(frozen=True)
class ParamArrays:
    """The numeric fields of ``n`` parameter sets as arrays of shape ``(n,)``, by the same names.

    :mod:`twin.core.equations`'s functions read only these attributes, so they evaluate a batch of
    states, each with its own parameters, by broadcasting. ``h_cm`` (m, the centre of mass below the
    pitch axis) and ``fidelity`` (the sets', one for all) are what
    :func:`twin.plants.plant_base.disturbance_torque` reads of a rotor-fidelity batch.
    """

    Jp: np.ndarray
    Jy: np.ndarray
    m: np.ndarray
    l_cm: np.ndarray
    g: np.ndarray
    Dp: np.ndarray
    Dy: np.ndarray
    Ksp: np.ndarray
    Kpp: np.ndarray
    Kpy: np.ndarray
    Kyp: np.ndarray
    Kyy: np.ndarray
    r_p: np.ndarray
    r_y: np.ndarray
    v_max: np.ndarray
    h_cm: np.ndarray | None = None
    fidelity: str = "ideal"

    @classmethod
    def stack(cls, sets: Sequence[ParamSet]) -> "ParamArrays":
        """Stack the fields of ``sets`` (in order; of one fidelity, :func:`batch_refusal`)."""
        return cls(**{k: np.array([getattr(p, k) for p in sets], dtype=float) for k in FIELDS},
                   h_cm=np.array([p.h_cm for p in sets], dtype=float), fidelity=sets[0].fidelity)


def batch_refusal(param_sets: Sequence[ParamSet], kind: str = "mujoco") -> str | None:
    """Why the batch plant ``kind`` cannot run these sets together (a clause), or None.

    A batch holds sets of one fidelity (the stand twin's model has rotors the paper's has not), and
    the analytic batch plant integrates the paper-fidelity model only (module docstring); whoever
    builds a batch later (the vector environment, at ``make``; a sweep, before its draws) asks here
    first.
    """
    by_fidelity = {p.fidelity: p.name for p in param_sets}
    if len(by_fidelity) > 1:
        return (f"its parameter sets mix fidelities ('{by_fidelity['ideal']}' ideal, '{by_fidelity['rotor']}' "
                f"rotor), whose models differ in their rotors")
    if "rotor" in by_fidelity and kind != "mujoco":
        return (f"parameter set '{by_fidelity['rotor']}' is of rotor fidelity (the stand model), which the {kind} "
                f"batch plant does not integrate (the MuJoCo one does)")
    return None


# -- what a batch plant returns ---------------------------------------------------------------------
@dataclass
class BatchMeasurement:
    """:class:`twin.plants.plant_base.Measurement` of ``n`` rollouts: every array has a leading axis of ``n``.

    ``t`` is shared (s); ``angles``, ``rates`` (n, 2) rad and rad/s; ``state`` (n, 4); ``volts``
    (n, 2) applied, V; ``accel`` (n, 2) rad/s^2 or None when not asked for; ``disturbance`` (n, 2) N m;
    ``rotor_speeds`` (n, 2) rad/s, the (main, tail) rotor speeds of a rotor-fidelity batch, else None.
    """

    t: float
    angles: np.ndarray
    rates: np.ndarray
    state: np.ndarray
    volts: np.ndarray
    accel: np.ndarray | None
    disturbance: np.ndarray
    rotor_speeds: np.ndarray | None = None


class _BatchPlant:
    """Shared machinery of the batch plants, as :class:`twin.plants.plant_base.SimulatedPlant` for one.

    Parameters
    ----------
    param_sets : sequence of ParamSet
        True parameters, one per rollout.
    control_period, physics_dt : float
        Seconds; the control period must be a whole number of physics steps.
    disturbance : Disturbance, optional
        Shared by all rollouts.
    realism : Realism, optional
        Shared by all rollouts.

    Attributes
    ----------
    n : int
    failed : ndarray of bool, shape (n,)
        Rollouts stopped by non-finite voltages or a diverged state.
    fail_time : ndarray, shape (n,)
        Time of the control sample at which each failed, s (NaN while alive).
    report_accel : bool
        Compute ``BatchMeasurement.accel`` (set by :func:`run_batch` from the controller).
    """

    name = "batch"

    def __init__(self, param_sets: Sequence[ParamSet], control_period: float = 1e-3, physics_dt: float | None = None,
                 disturbance: Disturbance | None = None, realism: Realism | None = None, threads: int = 1):
        if len(param_sets) < 1:
            raise ValueError("a batch needs at least one parameter set")
        reason = batch_refusal(param_sets, self.name)
        if reason is not None:
            raise UserError(f"the batch engine cannot run this: {reason}; run it as single runs (aero-twin run, "
                            f"or sweep --engine compiled).")
        physics_dt, n_substeps = check_periods(control_period, physics_dt)
        check_rotor_lag(param_sets[0], realism)
        self.param_sets = list(param_sets)
        self.n = len(self.param_sets)
        self.params = ParamArrays.stack(self.param_sets)
        self.control_period = float(control_period)
        self.physics_dt = physics_dt
        self.n_substeps = n_substeps
        self.v_max = self.params.v_max
        self.disturbance = disturbance or Disturbance()
        self.realism = realism or Realism()
        self.report_accel = False
        messages = {check_authority(p, self.disturbance) for p in self.param_sets} - {None}
        for msg in sorted(messages)[:1]:
            warnings.warn(msg, DisturbanceAuthorityWarning, stacklevel=2)
        self._sensors = SensorModel(self.realism, self.control_period)
        self._lag = RotorLag(self.realism.rotor_tau_s, self.physics_dt, shape=(self.n, 2))
        self._step_index = 0
        self.failed = np.zeros(self.n, dtype=bool)
        self.fail_time = np.full(self.n, np.nan)

    @property
    def t(self) -> float:
        """Simulation time, s."""
        return self._step_index * self.control_period

    def reset(self, initial_state=None) -> BatchMeasurement:
        """All rollouts at ``initial_state`` ((4,) shared or (n, 4)), t = 0."""
        x0 = np.zeros(4) if initial_state is None else np.asarray(initial_state, dtype=float)
        x0 = np.broadcast_to(x0, (self.n, 4)).copy()
        if not np.all(np.isfinite(x0)):
            raise UserError("initial states must be finite numbers.")
        self._step_index = 0
        self.failed[:] = False
        self.fail_time[:] = np.nan
        self._lag.reset()
        self._volts = np.zeros((self.n, 2))
        self._tau = np.zeros((self.n, 2))
        self._set_state(x0)
        angles, rates = self._sensors.reset(x0[:, :2], x0[:, 2:])
        return BatchMeasurement(0.0, angles, rates, x0, self._volts.copy(), self._accel_if(), self._tau.copy(),
                                self._rotor_speeds())

    def step(self, volts) -> BatchMeasurement:
        """Apply ``volts`` (n, 2) for one control period; a rollout with non-finite voltages fails here."""
        v = np.array(volts, dtype=float).reshape(self.n, 2)
        bad = ~np.isfinite(v).all(axis=1) & ~self.failed
        self._fail(bad)
        v[self.failed] = 0.0
        lim = self.v_max[:, None]
        v = np.minimum(np.maximum(v, -lim), lim)
        tau = disturbance_torque(self.disturbance, self.t, self.params, lambda: self._x_now()[:, 0],
                                 np.zeros((self.n, 2)))
        x_before = self._x_now()
        applied = advance_held(v, tau, self._lag, self.n_substeps, self._advance)
        self._step_index += 1
        x = self._state()
        diverged = ~np.isfinite(x).all(axis=1) | self._was_reset()
        newly = diverged & ~self.failed
        self._fail(newly, self.t - self.control_period)
        if self.failed.any():  # frozen at their last finite state, at 0 V
            x[self.failed] = x_before[self.failed]
            self._set_rows(self.failed, x_before[self.failed])
        self._volts, self._tau = applied, tau
        angles, rates = self._sensors.measure(x[:, :2], x[:, 2:])
        return BatchMeasurement(self.t, angles, rates, x, applied.copy(), self._accel_if(), tau,
                                self._rotor_speeds())

    def close(self) -> None:
        pass

    def _fail(self, rows: np.ndarray, t: float | None = None) -> None:
        new = rows & ~self.failed
        self.failed |= new
        self.fail_time[new] = self.t if t is None else t

    def _accel_if(self):
        return self._accel() if self.report_accel else None

    # -- what a subclass provides ------------------------------------------------------------------
    def _set_state(self, x0: np.ndarray) -> None:
        raise NotImplementedError

    def _set_rows(self, rows: np.ndarray, x: np.ndarray) -> None:
        raise NotImplementedError

    def _advance(self, volts: np.ndarray, tau: np.ndarray, n_steps: int) -> None:
        raise NotImplementedError

    def _state(self) -> np.ndarray:
        raise NotImplementedError

    def _x_now(self) -> np.ndarray:
        raise NotImplementedError

    def _was_reset(self) -> np.ndarray:
        return np.zeros(self.n, dtype=bool)

    def _accel(self) -> np.ndarray:
        raise NotImplementedError

    def _rotor_speeds(self) -> np.ndarray | None:
        return None


class AnalyticBatchPlant(_BatchPlant):
    """Eqs. (1)-(2) by RK4 (:func:`twin.core.equations.rk4_step`) on ``(n, 4)`` states, per-rollout parameters."""

    name = "analytic"

    def _set_state(self, x0):
        self._x = x0.copy()

    def _set_rows(self, rows, x):
        self._x[rows] = x

    def _advance(self, volts, tau, n_steps):
        with np.errstate(all="ignore"):  # divergence is detected (and reported) by the caller
            for _ in range(n_steps):
                self._x = analytic.rk4_step(self.params, self._x, volts, tau, self.physics_dt)

    def _state(self):
        return self._x.copy()

    def _x_now(self):
        return self._x

    def _accel(self):
        with np.errstate(all="ignore"):
            return analytic.accel(self.params, self._x, self._volts, self._tau)


class MujocoBatchPlant(_BatchPlant):
    """The MuJoCo twin for ``n`` rollouts on one :class:`mujoco.batch.Batch` (module docstring).

    Parameters
    ----------
    param_sets, control_period, physics_dt, disturbance, realism
        As for the other batch plants; ``physics_dt`` becomes MuJoCo's time step (s).
    threads : int
        Threads of the batch, the calling thread included (1: the calling thread alone). A sweep
        runs one batch per core in processes and leaves this at 1.
    per_rollout : {'fields', 'models'}
        How the rollouts get their own parameters: ``fields`` expands the model fields in which
        their compiled models differ (the fast way), ``models`` runs each rollout on its compiled
        model (``Batch.set_models``). Both give the same bits. With rotor-fidelity sets the air
        coefficients, which are the plant's and not the model's, are per-rollout arrays either way.

    Attributes
    ----------
    batch : mujoco.batch.Batch
        The ``n`` simulations; row ``i`` of ``batch.state`` is rollout ``i``'s MuJoCo state.
    models : list of mujoco.MjModel
        The compiled model of each rollout (identical parameter sets share one).
    per_rollout : str
        What was used: ``fields``, ``models``, or ``shared`` when every rollout has the same model.
    expanded : tuple of str
        The model fields given per-rollout values (``Batch.expand`` names) with ``fields``.
    rotors : RotorMap or None
        The stand twin's rotor addresses (:class:`twin.plants.rotor_model.RotorMap`) with rotor-fidelity
        sets, else None.
    """

    name = "mujoco"

    def __init__(self, param_sets, control_period=1e-3, physics_dt=None, disturbance=None, realism=None, threads=1,
                 per_rollout="fields"):
        super().__init__(param_sets, control_period, physics_dt, disturbance, realism, threads)
        if per_rollout not in PER_ROLLOUT:
            raise ValueError(f"per_rollout must be one of {PER_ROLLOUT}, not {per_rollout!r}")
        cache: dict = {}
        self.models = []
        for p in self.param_sets:
            key = tuple(p.flat_values().values())   # every number: a stand set's rotors and h_cm too
            if key not in cache:
                cache[key] = dynamics_model(p, self.physics_dt)
            self.models.append(cache[key])
        m0 = self.models[0]
        self.axes = AxisMap.of(m0)
        self.threads = max(1, int(threads))
        self.batch = b = mjbatch.Batch(m0, self.n, nthread=self.threads)
        fields = None
        if len(cache) == 1:
            self.per_rollout = "shared"
        elif per_rollout == "fields" and (fields := _differing_fields(self.models)) is not None:
            for name, values in fields.items():
                b.expand(name)[...] = values
            self.per_rollout = "fields"
        else:
            b.set_models(self.models)
            self.per_rollout = "models"
        self.expanded = tuple(fields or ())
        # Views of the state rows: writes are each simulation's state at its next call.
        S = self._S = b.state
        col = lambda view: (view.ctypes.data - S.ctypes.data) // S.itemsize  # noqa: E731
        self._cols = np.concatenate([col(b.bind("qpos")) + self.axes.qpos, col(b.bind("qvel")) + self.axes.dof])
        self._ctrl = b.bind("ctrl")  # actuator order (pitch_rotor, yaw_rotor) = (V_p, V_y)
        self._qfrc = b.bind("qfrc_applied")
        self._time = b.bind("time")
        self._dof = self.axes.dof
        self._warnings = b.warning  # (n, mjNWARNING, 2) live counters: [..., 1] is the count
        self._no_warnings = bytes(self._warnings.nbytes)
        self._raised = np.zeros(self.n, dtype=bool)
        self._ids = None  # the rollouts a call steps: None for all, else the live ones (int32)
        self._t_expected = 0.0
        self.rotors = None
        if self.params.fidelity == "rotor":
            # the stand twin: columns of the state rows for the rotor speeds and the motor, thrust and
            # drag controls; per rollout and rotor the air coefficients (kf_fwd, kf_rev, kd_fwd, kd_rev, spin)
            r = self.rotors = RotorMap.of(m0)
            qvel, ctrl = col(b.bind("qvel")), col(self._ctrl)
            self._rotor_cols = qvel + np.array(r.dof)
            self._motor_cols = ctrl + np.array(r.motor)
            self._thrust_cols = ctrl + np.array(r.thrust)
            self._drag_cols = ctrl + np.array(r.drag)
            coef = np.array([air_coefficients(p) for p in self.param_sets], dtype=float)   # (n, rotor, 5)
            self._air = tuple(np.ascontiguousarray(coef[:, :, j]) for j in range(coef.shape[2]))
            self._wprev = None

    def close(self) -> None:
        """Release the batch (its state rows and threads)."""
        self.batch = self._S = self._ctrl = self._qfrc = self._time = self._warnings = None

    def _set_state(self, x0):
        self.batch.reset(stage=mujoco.mjtStage.mjSTAGE_NONE.value)  # the defaults: zero ctrl and forces
        self._S[:, self._cols] = x0
        self._warnings[...] = 0
        self._raised[:] = False
        self._ids = None
        self._t_expected = 0.0
        if self.rotors is not None:  # the rotors at rest: no air forces yet
            self._wprev = None
            self._set_air()

    def _set_rows(self, rows, x):
        idx = np.flatnonzero(rows)
        self._S[np.ix_(idx, self._cols)] = x
        self._time[idx] = self._t_expected
        live = np.flatnonzero(~self.failed).astype(np.int32)
        self._ids = None if len(live) == self.n else live

    def _advance(self, volts, tau, n_steps):
        self._qfrc[:, self._dof] = tau
        if self.rotors is not None:
            self._S[:, self._motor_cols] = volts
            for _ in range(n_steps):  # the air forces are set between physics steps
                self._step(1)
                self._set_air()
        else:
            self._ctrl[...] = volts
            self._step(n_steps)
        self._t_expected += n_steps * self.physics_dt

    def _step(self, n_steps: int) -> None:
        try:
            self.batch.step(self._ids, nstep=n_steps)
        except mjbatch.SimulationError as e:  # those rollouts kept their state; the others ran on
            self._raised[e.ids] = True

    def _set_air(self) -> None:
        """Thrust and drag controls of every rollout's rotors for the next physics step (held over it), from
        the rotor speeds extrapolated to mid-step: :meth:`twin.plants.mujoco_plant.MujocoPlant._set_air`'s
        law on ``(n, 2)`` arrays."""
        S = self._S
        now = S[:, self._rotor_cols]
        thrust, drag = air_controls(self._air, midstep_speed(now, self._wprev), ARRAYS)
        S[:, self._thrust_cols] = thrust
        S[:, self._drag_cols] = drag
        self._wprev = now

    def _rotor_speeds(self):
        return None if self.rotors is None else self._S[:, self._rotor_cols]

    def _state(self):
        return self._S[:, self._cols]

    def _x_now(self):
        return self._S[:, self._cols]

    def _was_reset(self):
        bad = self._raised.copy()
        self._raised[:] = False
        if self._warnings.tobytes() != self._no_warnings:  # any counter non-zero (cheaper than .any())
            warned = self._warnings[..., 1].any(axis=1)
            self._warnings[warned] = 0
            bad |= warned
        return bad

    def _accel(self):
        # The acceleration at the current state under the inputs still held in ctrl / qfrc_applied.
        qacc = self.batch.bind("qacc")  # bound before the call: a field bound after it reads zero until the next
        try:
            self.batch.forward()
        except mjbatch.SimulationError as e:  # those rollouts fail at their next step
            self._raised[e.ids] = True
        return qacc[:, self._dof]


def _model_field(model: mujoco.MjModel, name: str) -> np.ndarray:
    """MjModel array ``name``, or MjOption field ``opt.<name>`` as an array (Batch.expand's naming)."""
    return np.asarray(getattr(model.opt, name[4:])) if name.startswith("opt.") else getattr(model, name)


def _has_constraints(model: mujoco.MjModel) -> bool:
    """Whether ``model`` can make constraints (limits, contacts, equalities, tendons, friction loss)."""
    return bool(model.jnt_limited.any() or model.neq or model.ngeom or model.ntendon or model.nflex
                or (model.dof_frictionloss > 0).any())


def _stat_scales_solver() -> bool:
    """Whether this MuJoCo's constraint solver reads ``MjModel.stat`` (its tolerance was scaled by
    ``stat.meaninertia``). MuJoCo 4.1 deprecates the attribute as one that "does not affect simulation"
    (its compiler's warning; a run onto the pitch stops is the same bit for bit with meaninertia 1e-3
    and 1e3, tests/test_batch.py); older releases are taken to read it."""
    major, minor = (int(v) for v in mujoco.__version__.split(".")[:2])
    return (major, minor) < (4, 1)


def _differing_fields(models: Sequence[mujoco.MjModel]) -> dict[str, np.ndarray] | None:
    """The model fields in which ``models`` differ, each as its per-rollout values ``(n, ...)``.

    Every array of an ``MjModel`` and every ``MjOption`` field is compared across the distinct
    models, so a batch with these fields expanded runs each rollout on exactly its own model.
    Returns None if the models differ in something ``Batch.expand`` cannot carry: an array MuJoCo
    shares as asset data, or, on a MuJoCo whose solver reads it (:func:`_stat_scales_solver`), ``stat``
    (mean inertia and sizes) of a model that has constraints (models/aero.xml's pitch stops are one).
    """
    distinct = list({id(m): m for m in models}.values())
    index = {id(m): i for i, m in enumerate(distinct)}
    rows = np.array([index[id(m)] for m in models])
    m0 = distinct[0]
    names = [k for k in dir(m0) if not k.startswith("_") and isinstance(getattr(m0, k, None), np.ndarray)]
    names += ["opt." + k for k in dir(m0.opt) if not k.startswith("_") and not callable(getattr(m0.opt, k))]
    out = {}
    for name in names:
        ref = _model_field(m0, name)
        if not isinstance(ref, np.ndarray) or ref.size == 0:
            continue
        values = np.stack([_model_field(m, name) for m in distinct])
        raw = values.reshape(len(distinct), -1).view(np.uint8)  # bits: NaN equals NaN, -0 is not 0
        if (raw == raw[0]).all():
            continue
        if name not in mjbatch.MODEL_FIELDS:
            return None
        out[name] = values[rows]
    stats = [(s.meaninertia, s.meanmass, s.meansize, s.extent, tuple(s.center)) for s in (m.stat for m in distinct)]
    if len(set(stats)) > 1 and _stat_scales_solver() and any(_has_constraints(m) for m in distinct):
        return None
    return out


def make_batch_plant(kind: str, param_sets: Sequence[ParamSet], *, control_period: float = 1e-3,
                     physics_dt: float | None = None, disturbance: Disturbance | None = None,
                     realism: Realism | None = None, threads: int = 1):
    """A batch plant of ``kind`` (a name of :data:`twin.plants.plant_registry.PLANTS`), one rollout per parameter set.

    ``threads`` is the MuJoCo batch's (:class:`MujocoBatchPlant`); the analytic batch runs on one.
    """
    return entry(kind).batch_class()(param_sets, control_period=control_period, physics_dt=physics_dt,
                                     disturbance=disturbance, realism=realism, threads=threads)
