"""Replaying a real log on the twin: the logged voltages, open loop, from the log's first state.

:func:`replay` builds the plant a parameter set asks for (:func:`twin.plants.plant_registry.make_plant`), drives
it with :class:`twin.sim.excitation.OpenLoopController` on :class:`twin.sim.excitation.LoggedVoltages`
through the ordinary closed loop (:func:`twin.sim.loop.run_loop`, at the twin's 1 ms control period),
and samples the true state at the log's sample times. A commanded voltage beyond the plant's
``v_max`` is clamped there, as the AERO's amplifier clips it.

Errors are predicted minus measured, for every measured column the log has: RMS and largest
magnitude over the log's samples. They are open-loop prediction errors: nothing of the measurement
but the first state enters the run.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from twin.core import rotor_equations
from twin.core.errors import UserError
from twin.core.params import ParamSet
from twin.core.reference import AxisSignal, Reference
from twin.io.reallogs.reallog import MEASURED, STATE_COLUMNS, RealLog
from twin.plants.plant_registry import make_plant
from twin.sim.excitation import LoggedVoltages, OpenLoopController
from twin.sim.loop import run_loop

#: The twin's control period, s (the loop's; the plants integrate at it).
CONTROL_PERIOD_S = 1e-3
UNITS = {"pitch_rad": "rad", "yaw_rad": "rad", "pitch_rate_rad_s": "rad/s", "yaw_rate_rad_s": "rad/s",
         "main_rotor_speed_rad_s": "rad/s", "tail_rotor_speed_rad_s": "rad/s"}
#: Recording channels of the body's state, in :data:`STATE_COLUMNS` order (rotor speeds come from the plant).
CHANNELS = ("theta", "psi", "theta_dot", "psi_dot")


class RotorSpeedTap:
    """A plant passed through unchanged, keeping the rotor speeds of every measurement it returns.

    The loop's recording has the body's state only; a plant with rotor dynamics reports the rotor
    speeds in :attr:`twin.core.measurement.Measurement.rotor_speeds`, which this keeps per step (and
    whose presence says which fidelity actually ran). ``initial_rotor_speeds`` (rad/s), if given, are
    set after each reset on a plant that can take them.
    """

    def __init__(self, plant, initial_rotor_speeds=None):
        self.plant = plant
        self.control_period = plant.control_period
        self.v_max = plant.v_max
        self.name = getattr(plant, "name", type(plant).__name__)
        self.initial = initial_rotor_speeds
        self.speeds: list = []

    @property
    def report_accel(self):
        return getattr(self.plant, "report_accel", True)

    @report_accel.setter
    def report_accel(self, value):
        if hasattr(self.plant, "report_accel"):
            self.plant.report_accel = value

    def reset(self, initial_state=None):
        m = self.plant.reset(initial_state)
        if self.initial is not None and m.rotor_speeds is not None and hasattr(self.plant, "set_rotor_speeds"):
            self.plant.set_rotor_speeds(self.initial)
            m.rotor_speeds = np.asarray(self.initial, dtype=float).copy()
        self.speeds = [m.rotor_speeds]
        return m

    def step(self, volts):
        m = self.plant.step(volts)
        self.speeds.append(m.rotor_speeds)
        return m

    def close(self):
        self.plant.close()

    @property
    def has_rotors(self) -> bool:
        return bool(self.speeds) and self.speeds[0] is not None


def initial_rotor_speeds(log: RealLog, params: ParamSet):
    """Rotor speeds to start a replay from, rad/s: the log's if measured; for a rotor-fidelity set
    otherwise the steady speeds for the first sample's voltages (the rotors had time to settle, as
    every shipped log starts at rest at 0 V); None for an ideal set."""
    measured = log.initial_rotor_speeds()
    if measured is not None or params.fidelity != "rotor":
        return measured
    M = rotor_equations.StandModel.of(params)
    v = np.clip(log.volts[0], -params.v_max, params.v_max)
    return np.array([float(rotor_equations.steady_speed(M, v[0], "main")),
                     float(rotor_equations.steady_speed(M, v[1], "tail"))])


@dataclass
class ReplayResult:
    """A replay and its errors.

    Attributes
    ----------
    log : RealLog
    t : ndarray, shape (n,)
        The log's sample times, s.
    predicted : dict of str to ndarray
        Every column of :data:`STATE_COLUMNS` at those times (NaN for rotor speeds a plant does not have).
    errors : dict
        Column -> ``{"rms", "max", "unit"}`` for each measured column.
    record : dict
        What ran: plant, parameter set, fidelity, loop engine, control period, initial state, voltages.
    """

    log: RealLog
    t: np.ndarray
    predicted: dict
    errors: dict
    record: dict = field(default_factory=dict)

    def summary(self) -> dict:
        """JSON-ready: the record and the errors."""
        return {**self.record, "errors": self.errors}


def errors(t, predicted: dict, log: RealLog) -> dict:
    """RMS and largest |predicted - measured| of each measured column, over the samples where both are finite."""
    out = {}
    for col in STATE_COLUMNS:
        if col not in log.measured:
            continue
        d = np.asarray(predicted[col]) - log.measured[col]
        ok = np.isfinite(d)
        if not ok.any():
            out[col] = {"rms": None, "max": None, "unit": UNITS[col], "note": "not predicted by this plant"}
            continue
        out[col] = {"rms": float(math.sqrt(np.mean(d[ok] ** 2))), "max": float(np.max(np.abs(d[ok]))),
                    "unit": UNITS[col], "samples": int(ok.sum())}
    return out


def replay(log: RealLog, params: ParamSet, plant: str = "mujoco", progress=None, plant_object=None,
           label: str | None = None) -> ReplayResult:
    """Run the twin open loop on ``log``'s voltages from its first state.

    Parameters
    ----------
    log : RealLog
    params : ParamSet
        The plant's parameters (its fidelity decides the model).
    plant : {'mujoco', 'analytic'}
    progress : callable, optional
        Fraction done, as :func:`twin.sim.loop.run_loop` calls it.
    plant_object : Plant, optional
        A plant built by the caller (e.g. an analytic plant with effects switched off) instead of
        ``make_plant(plant, params)``; ``plant`` is then only its name.
    label : str, optional
        What the record calls the model (default: the plant's name).

    Raises
    ------
    UserError
        Unknown plant, or a log shorter than one control period.
    """
    if log.duration < CONTROL_PERIOD_S:
        raise UserError(f"{log.source}: spans {log.duration:g} s, less than the twin's control period "
                        f"({CONTROL_PERIOD_S:g} s).")
    twin = RotorSpeedTap(make_plant(plant, params, control_period=CONTROL_PERIOD_S) if plant_object is None
                         else plant_object, initial_rotor_speeds(log, params))
    x0 = log.initial_state()
    controller = OpenLoopController(LoggedVoltages(log.t, log.volts, log.source))
    n = int(math.floor(log.duration / CONTROL_PERIOD_S + 1e-9)) + 1
    result = run_loop(twin, controller, Reference(AxisSignal(), AxisSignal()), n * CONTROL_PERIOD_S, initial_state=x0, progress=progress,
                      meta={"source": "aero-twin replay", "log": log.source})
    rec = result.recording
    rel = log.t - log.t[0]
    predicted = {}
    for col, ch in zip(STATE_COLUMNS[:4], CHANNELS[:4]):
        predicted[col] = np.interp(rel, rec.t, rec[ch])
    if twin.has_rotors:
        speeds = np.array(twin.speeds[:len(rec.t)])
        for j, col in enumerate(STATE_COLUMNS[4:]):
            predicted[col] = np.interp(rel, rec.t, speeds[:, j])
    else:
        for col in STATE_COLUMNS[4:]:
            predicted[col] = np.full(len(rel), np.nan)
    ran = "rotor" if twin.has_rotors else "ideal"
    clipped = int(np.sum(np.abs(log.volts) > twin.v_max))
    record = {
        "log": log.source, "experiment": log.name, "description": log.description,
        "window_s": [float(log.t[0]), float(log.t[-1])], "samples": int(len(log.t)),
        "plant": twin.name, "params": params.name, "fidelity": ran,
        "model": label or twin.name,
        "loop_engine": rec.meta.get("loop_engine"), "control_period_s": CONTROL_PERIOD_S,
        "initial_state": dict(zip(STATE_COLUMNS[:4], map(float, x0))),
        "voltages": log.voltage_kind + (f"; {clipped} sample values beyond ±{twin.v_max:g} V clipped by the plant"
                                        if clipped else ""),
        "measured_columns": [c for c in STATE_COLUMNS if c in log.measured],
        "wall_time_s": result.wall_time_s,
    }
    if ran != params.fidelity:
        record["note"] = (f"parameter set '{params.name}' is of {params.fidelity} fidelity, but the {twin.name} plant "
                          f"ran the {ran} model (it has no {params.fidelity}-fidelity model yet)")
    effects = getattr(twin.plant, "effects", None)
    if effects is not None:
        record["effects"] = {k: getattr(effects, k) for k in ("lag", "square", "dry_friction", "gyro")}
    twin.close()
    return ReplayResult(log, log.t.copy(), predicted, errors(log.t, predicted, log), record)


def check_measured_columns(log: RealLog) -> None:
    """Refuse a log with nothing measured to compare with (a replay would have no errors to report)."""
    if not any(c in log.measured for c in MEASURED):
        raise UserError(f"{log.source}: measures none of {', '.join(MEASURED)}; there is nothing to compare the "
                        f"replay with.")
