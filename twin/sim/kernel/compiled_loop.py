"""The compiled closed loop behind :func:`twin.sim.loop.run_loop`: which runs it can take, and running them.

:func:`twin.sim.loop.run_loop` is the project's one closed loop; on a simulated plant with a shipped
controller and a scenario reference, nearly all of its time was Python around MuJoCo's step
(docs/performance.md §1 has the figures). This module lets the same loop run its steps in C
(``closed_loop.c``), in blocks, while everything else stays where it was: the plant and controller objects are built,
reset and left in their final state by their own Python code, the recorders receive the same rows
(a block at a time, :meth:`twin.core.recording.Recorder.record_block` where they have it), the progress
callback and Ctrl-C work between blocks, and the summary is computed from the same recording.

The compiled loop takes a run when every part is one it reproduces exactly (:func:`why_not`):

* plant: :class:`twin.plants.mujoco_plant.MujocoPlant` (the paper-equivalent twin, or the stand twin of a
  rotor-fidelity set, whose air forces the C loop sets before every physics step as the plant does) or
  :class:`twin.plants.analytic.AnalyticPlant` of an ideal set (the analytic stand model runs in Python);
  any disturbance, rotor lag, encoder counts, differentiated rates, noise (the noise is drawn from the
  plant's own generator, two values per step, as :class:`twin.plants.sensors.SensorModel` draws it);
* controller: :class:`controllers.learning.LearningController`,
  :class:`controllers.pid.PidController`, :class:`controllers.lqr.LqrController`, alone or with a
  known excitation added (:class:`twin.sim.excitation.ExcitedController`, the ``sysid`` scenario), and
  the open-loop excitation (:class:`twin.sim.excitation.OpenLoopController`, ``validate``'s profiles);
  the excitation's own ``at(t)`` is evaluated in Python for each step of a block and handed in;
* reference: :class:`twin.core.reference.Reference` of two :class:`~twin.core.reference.AxisSignal`.

Anything else (a remote plant, a batch plant, another controller) runs in Python, unchanged.
The two paths give the same rows bit for bit on this machine (``tests/test_kernel.py`` holds them
to 1e-12 so that another compiler's libm may differ in a last bit and still pass).
"""

from __future__ import annotations

import ctypes

import numpy as np

from controllers.registry import entry_of as controller_entry_of
from twin.core.equations import PITCH_STOP, STOP_B, STOP_IMPEDANCE, STOP_KD
from twin.core.reference import AxisSignal, Reference
from twin.plants.mujoco_plant import MujocoWarningError
from twin.plants.plant_registry import entry_of as plant_entry_of
from twin.plants.rotor_model import air_coefficients
from twin.sim.excitation import ExcitedController, OpenLoopController
from twin.sim.kernel import layout
from twin.sim.kernel.build import KernelUnavailable, load
from twin.sim.kernel.layout import Config as _Config
from twin.sim.kernel.layout import Model as _Model
from twin.sim.kernel.layout import State as _State
from twin.sim.rows import N_BASE as ROW_BASE
from twin.sim.rows import V_CMD as _V_CMD

ENGINES = ("auto", "compiled", "python")

_d2 = ctypes.c_double * 2
_i2 = ctypes.c_int32 * 2

#: The compiled loop's codes (:mod:`twin.sim.kernel.layout`: the registry entries' ``kernel_code``) of the
#: controllers and plants this module fills the structures for, and of the open-loop excitation.
_CTRL_LEARNING, _CTRL_PID, _CTRL_LQR = (layout.CONTROLLER_CODES[k] for k in ("CTRL_LEARNING", "CTRL_PID", "CTRL_LQR"))
_CTRL_OPEN_LOOP = layout.OPEN_LOOP
_PLANT_ANALYTIC, _PLANT_MUJOCO = layout.PLANT_CODES["PLANT_ANALYTIC"], layout.PLANT_CODES["PLANT_MUJOCO"]
_REF_KINDS = layout.REFERENCE_CODES
_ERR_VOLTS, _ERR_WARNING, _ERR_STATE = layout.ERR_VOLTS, layout.ERR_MUJOCO_WARNING, layout.ERR_STATE


def _plant_code(plant) -> int | None:
    """The plant's compiled-loop code from its registry entry (:func:`twin.plants.plant_registry.entry_of`), or None.

    Only the entry of the plant's own name is consulted, so a run whose plant is not the MuJoCo
    twin never imports mujoco here (``fly`` arms a vehicle before its loop starts, and a second's
    import would trip the vehicle's command watchdog).
    """
    e = plant_entry_of(plant)
    return None if e is None else e.kernel_code


def _unwrap(controller):
    """(the controller whose law runs, the excitation signal or None, its compiled-loop code or None)."""
    if type(controller) is OpenLoopController:
        return controller, controller.signal, _CTRL_OPEN_LOOP
    signal = None
    if type(controller) is ExcitedController:
        controller, signal = controller.base, controller.signal
    e = controller_entry_of(controller)
    return controller, signal, None if e is None else e.kernel_code


def why_not(plant, controller, reference) -> str | None:
    """Why the compiled loop cannot run this closed loop (one sentence), or None if it can."""
    code = _plant_code(plant)
    if code is None:
        return f"the plant is {type(plant).__name__}, not the MuJoCo twin or the analytic model"
    base, _, ctrl_code = _unwrap(controller)
    if ctrl_code is None:
        return (f"the controller is {type(base).__name__}, not the shipped learning, PID or LQR controller "
                f"(or one of them with a known excitation)")
    if type(reference) is not Reference or type(reference.pitch) is not AxisSignal or type(reference.yaw) is not AxisSignal:
        return f"the reference is {type(reference).__name__}, not a scenario's per-axis signal"
    if getattr(plant, "changes", ()):
        return "added disturbances (a payload, added friction) run in the Python loop only"
    if plant.realism.estimator != "difference":
        return f"the sensors' {plant.realism.estimator} state filter runs in the Python loop only"
    rotor = getattr(plant.params, "fidelity", "ideal") == "rotor"
    if code == _PLANT_ANALYTIC and rotor:
        return "the analytic stand model (a rotor-fidelity set) runs in Python only"
    if code == _PLANT_MUJOCO and not rotor and plant.model.nu != 2:
        return f"the MuJoCo model has {plant.model.nu} actuators, not the AERO's two rotors"
    if code == _PLANT_MUJOCO and rotor and plant.model.nu != 6:
        return f"the stand twin's model has {plant.model.nu} actuators, not two motors with thrust and drag each"
    return None


def _model(p) -> _Model:
    ml2 = p.m * p.l_cm**2          # as twin.core.equations.inertia_bias computes it
    return _Model(p.m, p.g, p.l_cm, ml2, p.Jp, p.Jy, p.Ksp, p.Dp, p.Dy, p.Kpp, p.Kpy, p.Kyp, p.Kyy,
                  PITCH_STOP, STOP_B, STOP_KD, STOP_IMPEDANCE)


def _pair(a) -> _d2:
    v = np.broadcast_to(np.asarray(a, dtype=float), (2,)).tolist()
    return _d2(*v)


class CompiledLoop:
    """One run's compiled loop, between a reset plant and controller and their final state.

    Parameters
    ----------
    plant, controller, reference
        Accepted by :func:`why_not`; ``plant.reset`` and ``controller.reset`` have been called and
        ``measurement`` is what the reset returned.
    measurement : twin.plants.plant_base.Measurement
    n_columns : int
        Columns of a row (``len(twin.sim.loop.channels(controller))``).

    Raises
    ------
    KernelUnavailable
        When the library cannot be built or loaded.
    """

    def __init__(self, plant, controller, reference, measurement, n_columns: int):
        self._lib = load()
        if self._lib.aero_sizeof_config() != ctypes.sizeof(_Config) or \
                self._lib.aero_sizeof_state() != ctypes.sizeof(_State) or self._lib.aero_row_base() != ROW_BASE:
            raise KernelUnavailable("the compiled loop's structures do not match twin/sim/kernel/compiled_loop.py; rebuild it.")
        self.plant, self.controller = plant, controller
        # the registered controller itself, its excitation, its code
        self._law, self._signal, self._ctrl_code = _unwrap(controller)
        self.n_columns = int(n_columns)
        self._cfg = self._config(plant, reference)
        self._state = self._initial_state(plant, measurement)
        self._status = ctypes.c_int32(0)
        self._dt = plant.control_period

    # -- building the structures -------------------------------------------------------------
    def _config(self, plant, reference) -> _Config:
        c = _Config()
        kind = _plant_code(plant)
        c.plant = kind
        controller = self._law
        c.controller = self._ctrl_code
        if self._signal is not None:
            c.excited = 1
            c.exc_col = ROW_BASE + (len(controller.internals()) if c.controller != _CTRL_OPEN_LOOP else 0)
        if kind == _PLANT_MUJOCO:
            c.mj_model, c.mj_data = plant.model._address, plant.data._address
            c.iq = _i2(*(int(i) for i in plant.axes.qpos))
            c.iv = _i2(*(int(i) for i in plant.axes.dof))
            if plant.rotors is not None:
                r, p = plant.rotors, plant.params
                c.rotor = 1
                c.r_dof, c.r_motor, c.r_thrust, c.r_drag = (_i2(*x) for x in (r.dof, r.motor, r.thrust, r.drag))
                c.air = (ctypes.c_double * 10)(*[float(v) for coef in air_coefficients(p) for v in coef])
                c.stand_a1, c.stand_h = p.Jp + p.m * (p.l_cm ** 2 + p.h_cm ** 2), p.h_cm
        c.n_substeps = plant.n_substeps
        c.report_accel = int(bool(plant.report_accel))
        c.control_period, c.physics_dt, c.v_max = plant.control_period, plant.physics_dt, plant.v_max
        c.plant_model = _model(plant.params)
        d = plant.disturbance
        c.dist_kind = layout.disturbance_code(d)
        c.dist, c.dist_start = _d2(d.pitch, d.yaw), d.start_s
        c.lag, c.lag_beta = int(plant.lag.active), plant.lag.beta
        sens = plant.sensors
        c.quantize = int(sens.resolution is not None)
        if c.quantize:
            c.resolution = _pair(sens.resolution)
        c.rate_from_encoder, c.rate_alpha = int(bool(plant.realism.rate_from_encoder)), sens.alpha
        c.noise = int(plant.realism.noise_std_rad > 0.0)
        for i, sig in enumerate((reference.pitch, reference.yaw)):
            c.ref_kind[i] = _REF_KINDS[sig.kind]
            c.ref_amp[i], c.ref_omega[i], c.ref_phase[i], c.ref_offset[i] = sig.amplitude, sig.omega, sig.phase, sig.offset
        if c.controller == _CTRL_LEARNING:
            law = controller.law
            c.belief = _model(controller.belief)
            c.K_inv = (ctypes.c_double * 4)(*np.linalg.inv(controller.belief.K).ravel().tolist())
            for f in ("k1_des", "k2_des", "alpha_1", "alpha_2", "alpha_d"):
                setattr(c, f, _pair(getattr(law, f)))
            c.law_dt, c.beta = law.dt, law.beta
            c.true_accel, c.filter_errors = int(law.true_accel), int(law.filter_errors)
            c.bounded = int(law.d_max is not None)
            if c.bounded:
                c.k1_lo, c.k1_hi = _pair(law.k1_box[0]), _pair(law.k1_box[1])
                c.k2_lo, c.k2_hi = _pair(law.k2_box[0]), _pair(law.k2_box[1])
                c.d_max = _pair(law.d_max)
            if law.true_accel and not plant.report_accel:
                raise RuntimeError("the learning law reads the true acceleration but the plant does not report it")
        elif c.controller == _CTRL_PID:
            g, belief = controller.gains, controller.belief
            c.kp, c.ki, c.kd, c.aw = _pair(g.kp), _pair(g.ki), _pair(g.kd), _pair(1.0 / g.tracking_time_s)
            c.K_inv = (ctypes.c_double * 4)(*np.linalg.inv(belief.K).ravel().tolist())
            c.K = (ctypes.c_double * 4)(*np.asarray(belief.K, dtype=float).ravel().tolist())
            c.pid_v_max, c.pid_dt = belief.v_max, controller.control_period
        elif c.controller == _CTRL_LQR:
            c.K_lqr = (ctypes.c_double * 8)(*np.asarray(controller.design.K, dtype=float).ravel().tolist())
            c.reference_rate = int(bool(controller.config.reference_rate))
        return c

    def _initial_state(self, plant, m) -> _State:
        s = _State()
        ps = plant.export_state()
        s.k = ps["step_index"]
        s.x = (ctypes.c_double * 4)(*np.asarray(m.state, dtype=float).tolist())
        s.angles, s.rates = _pair(m.angles), _pair(m.rates)
        if m.accel is not None:
            s.accel = _pair(m.accel)
        s.volts, s.tau, s.lag_v = _pair(ps["volts"]), _pair(ps["tau"]), _pair(ps["lag_v"])
        s.prev_angles, s.rate_f = _pair(ps["prev_angles"]), _pair(ps["rate"])
        if self._cfg.rotor:
            s.has_prev = int(ps["wprev"] is not None)
            if ps["wprev"] is not None:
                s.wprev = _pair(ps["wprev"])
        cs = self._law.export_state() if self._cfg.controller != _CTRL_OPEN_LOOP else {}
        if self._cfg.controller == _CTRL_LEARNING:
            for f in _LEARNING_STATE:
                setattr(s, f, _pair(cs[f]))
            s.primed = int(cs["primed"])
        elif self._cfg.controller == _CTRL_PID:
            s.integ, s.integ_used = _pair(cs["integ"]), _pair(cs["integ_used"])
        return s

    # -- running ------------------------------------------------------------------------------
    def run(self, rows: np.ndarray) -> int:
        """Fill ``rows`` (shape (k, n_columns), C-contiguous float64) with the next k steps.

        Returns the number of rows written. A step that fails (non-finite voltages, a MuJoCo
        warning, a non-finite state) ends the block there; the plant and controller are synced and
        the error the Python plant would raise is raised, after the caller has recorded the rows
        written (see :meth:`failure`).
        """
        k = rows.shape[0]
        assert rows.flags.c_contiguous and rows.dtype == np.float64 and rows.shape[1] == self.n_columns
        noise = exc = None
        if self._cfg.noise:
            noise = np.ascontiguousarray(self.plant.sensors.noise(k))
        if self._signal is not None:   # the signal's own at(t), step by step: the Python loop's values
            k0, dt, at = int(self._state.k), self._dt, self._signal.at
            exc = np.array([np.asarray(at((k0 + j) * dt), dtype=float) for j in range(k)]).reshape(k, 2)
        done = self._lib.aero_run(ctypes.byref(self._cfg), ctypes.byref(self._state), k, rows.ctypes.data,
                                  self.n_columns, None if noise is None else noise.ctypes.data,
                                  None if exc is None else exc.ctypes.data, ctypes.byref(self._status))
        return int(done)

    def failure(self) -> BaseException | None:
        """The exception of the step that ended the last block early, or None."""
        code = self._status.value
        s = self._state
        if code == _ERR_VOLTS:
            return ValueError(f"plant received non-finite voltages {[s.bad[0], s.bad[1]]}")
        if code in (_ERR_WARNING, _ERR_STATE):
            import mujoco  # a MuJoCo plant failed: loaded already (imported here so that analytic runs never load it)
            if code == _ERR_STATE:
                return MujocoWarningError(f"MuJoCo state became non-finite at t = {s.fail_time:.6g} s: {list(s.bad)}")
            names = [name for name, w in mujoco.mjtWarning.__members__.items()
                     if int(w) < 31 and s.warnings & (1 << int(w))]
            return MujocoWarningError(
                f"MuJoCo warned ({', '.join(names)}) while stepping at t = {s.fail_time:.6g} s; "
                f"the state is no longer the integral of the dynamics.")
        return None

    def sync(self, last_row: np.ndarray | None) -> None:
        """Leave the plant and the controller as the Python loop would have (state, filters, gains).

        Through their declared ``import_state``; ``last_row`` is the last row recorded (None if
        none was): the controllers' report of their last sample (``internals()``) is rebuilt from it.
        """
        s, arr = self._state, np.array
        plant_state = {"step_index": int(s.k), "x": arr(s.x[:]), "volts": arr(s.volts[:]),
                       "tau": arr(s.tau[:]), "lag_v": arr(s.lag_v[:]),
                       "prev_angles": arr(s.prev_angles[:]), "rate": arr(s.rate_f[:])}
        if self._cfg.rotor:
            plant_state["wprev"] = tuple(s.wprev[:]) if s.has_prev else None
        self.plant.import_state(plant_state)
        state: dict = {}
        if self._cfg.controller == _CTRL_LEARNING:
            state = {f: arr(getattr(s, f)[:]) for f in _LEARNING_STATE}
            state["primed"] = bool(s.primed)
            state["u"] = arr(s.u[:])
        elif self._cfg.controller == _CTRL_PID:
            state = {"integ": arr(s.integ[:]), "integ_used": arr(s.integ_used[:])}
        if last_row is not None:
            state["v_cmd"] = arr(last_row[_V_CMD])
            state["internals"] = dict(zip(self.controller.internals(), last_row[ROW_BASE:].tolist()))
        self.controller.import_state(state)


#: The learning law's state carried between samples (``LearningController.export_state`` keys).
_LEARNING_STATE = ("k1", "k2", "d_hat", "e2_prev", "e2dot", "e1f", "e2f")


def block_steps(n: int) -> int:
    """Steps per compiled block for a run of ``n``: about 1 % of the run (the progress callback's
    rhythm), at least 256 and at most 4096 (4096 rows of 33 doubles: 1 MB, a few ms of wall time)."""
    return max(256, min(4096, n // 100))
