"""Replaying a real closed-loop run on the twin: the same controller, the same reference, in closed loop.

An open-loop replay drives the twin with the logged voltages; a closed-loop run's yaw then walks off
as soon as it leaves the dry-friction band, because nothing corrects it. :func:`closed_loop_replay`
instead runs the run as it ran: the named controller (a registered one, e.g. ``thesis-pd``) on the
twin, following the log's reference columns from the log's first state, at the log's own sample
period, seeing what the stand's controller saw (encoder counts through the stand's state filter,
:meth:`twin.plants.sensors.Realism.stand`), its commands clipped at the plant's ``v_max`` as the
amplifier clips them. What it predicts is compared with what the stand did, sample for sample.

The compared columns are the twin's *estimates* (the filter's angles and rates, what its controller
acted on) against the log's columns, which are the stand's estimates of the same kind: like against
like. The twin's true state is kept beside them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from controllers.registry import entry, make_controller
from twin.analysis import step_response
from twin.analysis.replay import UNITS, RotorSpeedTap, initial_rotor_speeds
from twin.core.equations import PITCH_STOP
from twin.core.errors import UserError
from twin.core.params import ParamSet
from twin.core.reference import SampledReference
from twin.io.reallogs.reallog import RealLog
from twin.plants.plant_registry import make_plant
from twin.plants.sensors import Realism
from twin.sim.loop import run_loop

#: The twin's physics step under a closed-loop replay, s: the stand model's usual step (the control
#: period, the log's sample period, must be a whole number of it; else the control period is used).
PHYSICS_DT_S = 1e-3
#: The stand's pitch range, rad: the beam's mechanical stops (:data:`twin.core.equations.PITCH_STOP`); a
#: reference at or beyond them cannot be followed.
STAND_PITCH_RANGE_RAD = PITCH_STOP
#: Columns compared, twin's estimate against the stand's, and the recording channels they come from.
COMPARED = {"pitch_rad": "meas_theta", "yaw_rad": "meas_psi", "pitch_rate_rad_s": "meas_theta_dot",
            "yaw_rate_rad_s": "meas_psi_dot"}
#: The twin's true state beside them.
TRUE = {"true_pitch_rad": "theta", "true_yaw_rad": "psi", "true_pitch_rate_rad_s": "theta_dot",
        "true_yaw_rate_rad_s": "psi_dot"}
#: The voltages the twin's controller commanded (before the amplifier's clip), V.
VOLTS = {"v_main_V": "v_cmd_p", "v_tail_V": "v_cmd_y"}


def sample_period(log: RealLog) -> float:
    """The log's sample period, s, which the replay's controller runs at.

    Raises
    ------
    UserError
        If the samples are not evenly spaced (within 1 %): a controller with integrators and
        filters is defined at one period.
    """
    dt = np.diff(log.t)
    period = float(np.median(dt))
    if np.max(np.abs(dt - period)) > 0.01 * period:
        k = int(np.argmax(np.abs(dt - period)))
        raise UserError(f"{log.source}: samples are not evenly spaced (the interval after t = {log.t[k]:g} s is "
                        f"{dt[k]:g} s, the median {period:g} s); a closed-loop replay runs its controller at one "
                        f"sample period.")
    return period


def check_reference(log: RealLog) -> None:
    """Refuse a log a controller cannot be replayed on: no reference, or one the stand cannot reach.

    Raises
    ------
    UserError
        No ``ref_pitch_rad``/``ref_yaw_rad`` columns, or a pitch reference beyond the stand's range.
    """
    if log.reference is None:
        raise UserError(f"{log.source}: has no reference columns (ref_pitch_rad, ref_yaw_rad); a closed-loop "
                        f"replay (--controller) makes the controller follow the log's reference. Without "
                        f"--controller the replay is open loop on the logged voltages.")
    i = int(np.argmax(np.abs(log.reference[:, 0])))
    if abs(log.reference[i, 0]) >= STAND_PITCH_RANGE_RAD:
        raise UserError(f"{log.source}: the pitch reference reaches {log.reference[i, 0]:g} rad at t = "
                        f"{log.t[i]:g} s, beyond the stand's pitch range (|pitch| < {STAND_PITCH_RANGE_RAD:.3g} rad, "
                        f"the stops).")


def _rms(d: np.ndarray) -> float | None:
    d = d[np.isfinite(d)]
    return float(math.sqrt(np.mean(d ** 2))) if d.size else None


@dataclass
class ClosedLoopReplay:
    """A closed-loop replay, the stand's run beside it.

    Attributes
    ----------
    log : RealLog
    t : ndarray, shape (n,)
        The log's sample times, s.
    predicted : dict of str to ndarray
        At those times: :data:`COMPARED` (the twin's estimates), :data:`VOLTS` (its commands) and
        :data:`TRUE` (its true state).
    errors : dict
        Compared column -> RMS and largest |twin - stand| over the whole log and over the window from
        the reference's step to the end (``window``), with their units.
    step_response : dict
        ``{"stand": ..., "twin": ...}``: :func:`twin.analysis.step_response.figures` of each.
    record : dict
        What ran: plant, parameter set and fidelity, controller and its configuration, sensors,
        periods, loop engine, initial state, clipped commands.
    """

    log: RealLog
    t: np.ndarray
    predicted: dict
    errors: dict
    step_response: dict
    record: dict = field(default_factory=dict)

    def summary(self) -> dict:
        """JSON-ready: what ran, the errors, the stand's and the twin's figures side by side."""
        return {**self.record, "errors": self.errors, "step_response": self.step_response}

    def stand_volts(self) -> np.ndarray:
        """The stand's logged commands, (n, 2), V."""
        return self.log.volts


def closed_loop_replay(log: RealLog, controller: str, params: ParamSet, plant: str = "mujoco", *,
                       config=None, belief: ParamSet | None = None, realism: Realism | None = None,
                       plant_object=None, label: str | None = None, progress=None, changes=()) -> ClosedLoopReplay:
    """Run ``controller`` on the twin against ``log``'s reference from its first state; compare.

    Parameters
    ----------
    log : RealLog
        With reference columns (:func:`check_reference`) and evenly spaced samples.
    controller : str
        A registered controller's name.
    params : ParamSet
        The plant's true parameters.
    plant : {'mujoco', 'analytic'}
    config : optional
        The controller's configuration (its entry's defaults when None).
    belief : ParamSet, optional
        What a model-based controller is designed on; ``params`` when None. (The thesis' controllers
        carry their own inversion and do not use it.)
    realism : Realism, optional
        The twin's sensors; the stand's (:meth:`Realism.stand`) when None.
    plant_object : Plant, optional
        A plant built by the caller (an analytic plant with effects switched off); ``plant`` is then
        only its name.
    label : str, optional
        What the record calls the model.
    progress : callable, optional
        Fraction done.
    changes : sequence of Payload or AddedFriction, optional
        Disturbances added to the twin (:mod:`twin.core.disturbance_file`), each ``at_s`` seconds after the
        log's first sample.

    Raises
    ------
    UserError
        Unknown controller or plant, a log without a reference, a reference beyond the stand's range,
        unevenly spaced samples.
    """
    e = entry(controller)
    check_reference(log)
    dt = sample_period(log)
    realism = Realism.stand() if realism is None else realism
    physics_dt = PHYSICS_DT_S if abs(dt / PHYSICS_DT_S - round(dt / PHYSICS_DT_S)) < 1e-9 else dt
    if plant_object is None:
        plant_object = make_plant(plant, params, control_period=dt, physics_dt=physics_dt, realism=realism,
                                  changes=changes)
    for c in getattr(plant_object, "changes", ()):
        if c.at_s > log.t[-1] - log.t[0]:
            raise UserError(f"{log.source}: a {c.kind} disturbance at_s = {c.at_s:g} s comes after the log's end "
                            f"({log.t[-1] - log.t[0]:g} s after its first sample).")
    twin = RotorSpeedTap(plant_object, initial_rotor_speeds(log, params))
    ctrl = make_controller(e.name, belief or params, dt, config)
    x0 = log.initial_state()
    reference = SampledReference(log.t, log.reference, log.source)
    n = len(log.t)
    result = run_loop(twin, ctrl, reference, n * dt, initial_state=x0, progress=progress,
                      meta={"source": "aero-twin replay --controller", "log": log.source})
    rec = result.recording
    rel = log.t - log.t[0]
    predicted = {col: np.interp(rel, rec.t, rec[ch]) for col, ch in {**COMPARED, **VOLTS, **TRUE}.items()}
    t_step = step_response.step_time(log.t, log.reference)
    window = log.t >= (t_step if t_step is not None else log.t[0])
    errors = {}
    for col in COMPARED:
        if col not in log.measured:
            continue
        d = predicted[col] - log.measured[col]
        errors[col] = {"rms": _rms(d), "max": float(np.nanmax(np.abs(d))), "unit": UNITS[col],
                       "window_rms": _rms(d[window]), "window_s": [float(log.t[window][0]), float(log.t[-1])]}
    stand_angles = np.stack([log.measured.get("pitch_rad", np.full(n, np.nan)),
                             log.measured.get("yaw_rad", np.full(n, np.nan))], axis=1)
    twin_angles = np.stack([predicted["pitch_rad"], predicted["yaw_rad"]], axis=1)
    twin_volts = np.stack([predicted["v_main_V"], predicted["v_tail_V"]], axis=1)
    response = {"stand": step_response.figures(log.t, stand_angles, log.reference, log.volts),
                "twin": step_response.figures(log.t, twin_angles, log.reference, twin_volts)}
    clipped = int(np.sum(np.abs(rec["v_cmd_p"]) > twin.v_max) + np.sum(np.abs(rec["v_cmd_y"]) > twin.v_max))
    describe = getattr(ctrl, "config_dict", None)
    record = {
        "log": log.source, "experiment": log.name, "description": log.description,
        "window_s": [float(log.t[0]), float(log.t[-1])], "samples": int(n),
        "mode": "closed loop", "plant": twin.name, "params": params.name, "fidelity": params.fidelity,
        "model": label or twin.name, "controller": ctrl.name,
        "controller_config": describe() if callable(describe) else {"controller": ctrl.name},
        "belief": (belief or params).name,
        "sensors": {"encoder_counts": None if realism.encoder_counts is None else list(realism.encoder_counts),
                    "estimator": realism.estimator,
                    **({"lowpass_omega_rad_s": realism.lowpass_omega_rad_s, "lowpass_zeta": realism.lowpass_zeta}
                       if realism.estimator == "lowpass2" else {})},
        "control_period_s": dt, "physics_dt_s": physics_dt, "loop_engine": rec.meta.get("loop_engine"),
        "initial_state": dict(zip(COMPARED, map(float, x0))),
        "voltages": (f"the twin's controller's commands; {clipped} sample values beyond ±{twin.v_max:g} V clipped by "
                     f"the plant" if clipped else "the twin's controller's commands"),
        "stand_voltages": f"the log's {log.voltage_kind} voltages",
        "added_disturbances": [c.to_dict() for c in getattr(twin.plant, "changes", ())],
        "wall_time_s": result.wall_time_s,
    }
    effects = getattr(twin.plant, "effects", None)
    if effects is not None:
        record["effects"] = {k: getattr(effects, k) for k in ("lag", "square", "dry_friction", "gyro")}
    twin.close()
    return ClosedLoopReplay(log, log.t.copy(), predicted, errors, response, record)
