"""Replaying a real log on the twin: the logged voltages, open loop, from the log's first state.

:func:`replay` builds the plant a parameter set asks for (:func:`twin.plants.registry.make_plant`), drives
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

from twin.core.errors import UserError
from twin.sim.excitation import LoggedVoltages, OpenLoopController
from twin.io.reallogs.reallog import MEASURED, STATE_COLUMNS, RealLog
from twin.sim.loop import run_loop
from twin.core.params import ParamSet
from twin.plants.registry import make_plant
from twin.core.reference import AxisSignal, Reference

#: The twin's control period, s (the loop's; the plants integrate at it).
CONTROL_PERIOD_S = 1e-3
UNITS = {"pitch_rad": "rad", "yaw_rad": "rad", "pitch_rate_rad_s": "rad/s", "yaw_rate_rad_s": "rad/s",
         "main_rotor_speed_rad_s": "rad/s", "tail_rotor_speed_rad_s": "rad/s"}
#: Recording channels of the replayed state, in :data:`STATE_COLUMNS` order (rotor speeds where the plant has them).
CHANNELS = ("theta", "psi", "theta_dot", "psi_dot", "omega_main", "omega_tail")


def fidelity_of(p: ParamSet) -> str:
    """The model fidelity a set asks for: its own word if it has one, else ``paper`` (thrust K V, instantly)."""
    return str(getattr(p, "fidelity", "paper"))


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


def replay(log: RealLog, params: ParamSet, plant: str = "mujoco", progress=None) -> ReplayResult:
    """Run the twin open loop on ``log``'s voltages from its first state.

    Parameters
    ----------
    log : RealLog
    params : ParamSet
        The plant's parameters (its fidelity decides the model).
    plant : {'mujoco', 'analytic'}
    progress : callable, optional
        Fraction done, as :func:`twin.sim.loop.run_loop` calls it.

    Raises
    ------
    UserError
        Unknown plant, or a log shorter than one control period.
    """
    if log.duration < CONTROL_PERIOD_S:
        raise UserError(f"{log.source}: spans {log.duration:g} s, less than the twin's control period "
                        f"({CONTROL_PERIOD_S:g} s).")
    twin = make_plant(plant, params, control_period=CONTROL_PERIOD_S)
    x0 = log.initial_state()
    controller = OpenLoopController(LoggedVoltages(log.t, log.volts, log.source))
    n = int(math.floor(log.duration / CONTROL_PERIOD_S + 1e-9)) + 1
    result = run_loop(twin, controller, Reference(AxisSignal(), AxisSignal()), n * CONTROL_PERIOD_S, initial_state=x0, progress=progress,
                      meta={"source": "aero-twin replay", "log": log.source})
    rec = result.recording
    rel = log.t - log.t[0]
    predicted = {}
    for col, ch in zip(STATE_COLUMNS, CHANNELS):
        predicted[col] = np.interp(rel, rec.t, rec[ch]) if ch in rec else np.full(len(rel), np.nan)
    clipped = int(np.sum(np.abs(log.volts) > twin.v_max))
    record = {
        "log": log.source, "experiment": log.name, "description": log.description,
        "window_s": [float(log.t[0]), float(log.t[-1])], "samples": int(len(log.t)),
        "plant": getattr(twin, "name", plant), "params": params.name, "fidelity": fidelity_of(params),
        "loop_engine": rec.meta.get("loop_engine"), "control_period_s": CONTROL_PERIOD_S,
        "initial_state": dict(zip(STATE_COLUMNS[:4], map(float, x0))),
        "voltages": log.voltage_kind + (f"; {clipped} sample values beyond ±{twin.v_max:g} V clipped by the plant"
                                        if clipped else ""),
        "measured_columns": [c for c in STATE_COLUMNS if c in log.measured],
        "wall_time_s": result.wall_time_s,
    }
    twin.close()
    return ReplayResult(log, log.t.copy(), predicted, errors(log.t, predicted, log), record)


def check_measured_columns(log: RealLog) -> None:
    """Refuse a log with nothing measured to compare with (a replay would have no errors to report)."""
    if not any(c in log.measured for c in MEASURED):
        raise UserError(f"{log.source}: measures none of {', '.join(MEASURED)}; there is nothing to compare the "
                        f"replay with.")
