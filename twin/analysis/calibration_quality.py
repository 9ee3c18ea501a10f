"""How good a calibrated set is: its fit and held-out experiments replayed on each plant, against the targets.

:func:`evaluate` replays every experiment of a :class:`twin.analysis.calibrate.Calibration` with the
calibrated set (and with the sets compared against it) and measures the errors against
:data:`TARGET_RMS`, :data:`TARGET_CLOSED_RMS` and :data:`TARGET_STEADY_VOLTS`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from twin.analysis.calibrate import Calibration, Simulator
from twin.analysis.closed_loop_replay import closed_loop_replay
from twin.analysis.replay import replay
from twin.analysis.stand_models import adapter_for
from twin.core import params as paramsets
from twin.core.params import ParamSet
from twin.io.reallogs.reallog import RealLog

#: The stand twin's accuracy targets (report figures, not tests). Open loop, on held-out experiments:
#: RMS over at least MIN_TARGET_S seconds, rad; rotor speeds within this fraction of the measured
#: steady speeds.
TARGET_RMS = {"pitch_rad": 0.05, "yaw_rad": 1.0}
MIN_TARGET_S = 30.0
TARGET_ROTOR_FRACTION = 0.05
#: In closed loop, on every closed-loop run replayed with its controller: RMS from the reference's step to
#: the end, rad, and the steady voltages (the last 10 s) within this many volts of the stand's.
TARGET_CLOSED_RMS = {"pitch_rad": 0.02, "yaw_rad": 0.03}
TARGET_STEADY_VOLTS = 0.5


@dataclass
class Evaluation:
    """Replays of every experiment on the twin's plants, with the calibrated and the base set.

    Attributes
    ----------
    replays : dict
        ``(log name, label) -> ReplayResult``; labels are ``"<plant> / <set>"``.
    roles : dict
        Log name -> ``fit`` or ``held out``.
    steady : list of dict
        Per table, motor and voltage: measured and model rotor speed and equilibrium pitch.
    engine_vs_plant : dict
        Largest difference between the fit's own simulation (at ``step_s``) and the analytic plant's
        replay (1 ms), per column: the error of the fit's integration step.
    targets : dict
        The issue's targets, evaluated on the held-out experiments.
    """

    replays: dict
    roles: dict
    steady: list
    engine_vs_plant: dict
    targets: dict


def replay_as_fitted(cal: Calibration, log: RealLog, params: ParamSet, plant: str):
    """``log`` replayed as the calibration simulated it: in closed loop with its controller
    (:func:`twin.analysis.closed_loop_replay.closed_loop_replay`) if it has one, else open loop."""
    name = cal.controllers.get(log.name)
    if name is None:
        return replay(log, params, plant)
    return closed_loop_replay(log, name, params, plant)


def evaluate(cal: Calibration, plants=("analytic", "mujoco"), compare=("quanser",), progress=None) -> Evaluation:
    """Replay every fit and held-out experiment on ``plants`` with the calibrated set, and on the
    analytic plant with each set of ``compare`` (the starting point for comparison); closed-loop logs
    in closed loop with their controllers."""
    say = progress or (lambda text: None)
    replays, roles = {}, {}
    others = [paramsets.load(n) for n in compare]
    for role, logs in (("fit", cal.fit_logs), ("held out", cal.holdout_logs)):
        for log in logs:
            roles[log.name] = role
            how = f"closed loop, {cal.controllers[log.name]}" if log.name in cal.controllers else "open loop"
            for plant in plants:
                say(f"replay {log.name} ({role}, {how}) on {plant} with '{cal.params.name}'")
                res = replay_as_fitted(cal, log, cal.params, plant)
                replays[(log.name, f"{res.record['plant']} / {cal.params.name}")] = res
            for o in others:
                res = replay_as_fitted(cal, log, o, "analytic")
                replays[(log.name, f"{res.record['plant']} / {o.name}")] = res
    adapter = adapter_for(cal.params)
    steady = []
    for tab in cal.tables:
        for motor, rows in tab.rows.items():
            omega, theta = adapter.steady(adapter.batch(cal.params, [], np.zeros(0)), motor, rows[:, 0])
            for i, (v, w, th) in enumerate(rows):
                steady.append({"table": tab.name, "motor": motor, "voltage_V": float(v),
                               "speed_measured": float(w), "pitch_measured": float(th),
                               "speed_model": None if omega is None else float(np.broadcast_to(omega, rows[:, 0].shape)[i]),
                               "pitch_model": float(np.broadcast_to(theta, rows[:, 0].shape)[i])})
    # the fit's integration step against the plant's 1 ms
    engine = {}
    every = cal.fit_logs + cal.holdout_logs
    sim = Simulator(adapter, cal.params, [], every, cal.step_s, [cal.controllers.get(x.name) for x in every])
    preds = sim.run(np.zeros((1, 0)))
    for log, pred in zip(sim.logs, preds):
        key = (log.name, f"analytic / {cal.params.name}")
        if key not in replays:
            continue
        for c, y in pred.items():
            d = float(np.max(np.abs(y[:, 0] - replays[key].predicted[c])))
            engine[c] = max(engine.get(c, 0.0), d)
    return Evaluation(replays, roles, steady, engine, targets_of(cal, replays, steady))


def closed_loop_targets(res) -> dict:
    """A closed-loop replay against :data:`TARGET_CLOSED_RMS` and :data:`TARGET_STEADY_VOLTS`."""
    row = {}
    for col, lim in TARGET_CLOSED_RMS.items():
        e = res.errors.get(col)
        if e and e["window_rms"] is not None:
            row[col] = {"rms": e["window_rms"], "window_s": e["window_s"], "target": lim, "met": e["window_rms"] <= lim}
    st, tw = res.step_response["stand"]["steady_volts_V"], res.step_response["twin"]["steady_volts_V"]
    for m in ("main", "tail"):
        d = tw[m] - st[m]
        row[f"steady_{m}_V"] = {"twin": tw[m], "stand": st[m], "difference": d, "target": TARGET_STEADY_VOLTS,
                                "met": abs(d) <= TARGET_STEADY_VOLTS}
    return row


def targets_of(cal: Calibration, replays: dict, steady: list) -> dict:
    """The targets: open loop on held-out experiments of at least :data:`MIN_TARGET_S` seconds, closed
    loop on every closed-loop run (fit or held out) replayed with its controller."""
    out = {"experiments": [], "rotor_speeds": None, "closed_loop": []}
    for log in cal.fit_logs + cal.holdout_logs:
        if log.name not in cal.controllers:
            continue
        for (name, label), res in replays.items():
            if name == log.name and label.endswith(f"/ {cal.params.name}"):
                out["closed_loop"].append({"experiment": name, "controller": cal.controllers[name],
                                           "role": "held out" if log in cal.holdout_logs else "fit",
                                           "plant": res.record["plant"], **closed_loop_targets(res)})
    for log in cal.holdout_logs:
        if log.name in cal.controllers:
            continue
        for (name, label), res in replays.items():
            if name != log.name or not label.endswith(f"/ {cal.params.name}"):
                continue
            row = {"experiment": name, "plant": res.record["plant"], "duration_s": log.duration,
                   "long_enough": log.duration >= MIN_TARGET_S - 1e-6}
            for col, lim in TARGET_RMS.items():
                e = res.errors.get(col)
                if e and e["rms"] is not None:
                    row[col] = {"rms": e["rms"], "target": lim, "met": e["rms"] <= lim}
            out["experiments"].append(row)
    with_speed = [s for s in steady if s["speed_model"] is not None and s["speed_measured"] > 0]
    if with_speed:
        rel = [abs(s["speed_model"] - s["speed_measured"]) / s["speed_measured"] for s in with_speed]
        above2 = [r for r, s in zip(rel, with_speed) if s["voltage_V"] >= 3.0]
        out["rotor_speeds"] = {"max_relative_error": float(max(rel)),
                               "max_relative_error_from_3V": float(max(above2)) if above2 else None,
                               "target": TARGET_ROTOR_FRACTION, "points": len(rel),
                               "met": bool(max(rel) <= TARGET_ROTOR_FRACTION)}
    return out
