"""The closed-loop half of ``validate``'s real-stand section: each shipped closed-loop run against its twin.

Every shipped closed-loop run (``experiments.toml`` names the controller that ran it) is replayed in
closed loop with that controller (:func:`twin.analysis.closed_loop_replay.closed_loop_replay`) on

* the stand twin, MuJoCo, with the calibrated set (rotor fidelity),
* the analytic stand model with the same set, and
* Quanser's linear model (the ``quanser`` set, analytic plant),

and the analytic stand model again with each of its effects switched off in turn (rotor lag, thrust
in omega^2, dry friction, gyroscopic coupling): what an effect is worth in closed loop is the change of
the RMS errors and of the steady-voltage gaps when it is off.
"""

from __future__ import annotations

import dataclasses

from twin.analysis.closed_loop_replay import closed_loop_replay
from twin.analysis.realstand import EFFECTS
from twin.core import params as paramsets
from twin.core.rotor_equations import Effects
from twin.io.reallogs import shipped
from twin.io.reallogs.load import load_log
from twin.plants.analytic import AnalyticPlant
from twin.plants.sensors import Realism

#: (label, parameter set, plant) of the models compared; "stand" stands for the calibrated set asked for.
MODELS = (("stand twin, MuJoCo", "stand", "mujoco"),
          ("stand model, analytic", "stand", "analytic"),
          ("Quanser linear", "quanser", "analytic"))
#: Where an effect's worth is read: the analytic stand model's replay.
REFERENCE_MODEL = "stand model, analytic"
COLUMNS = ("pitch_rad", "yaw_rad")


def run(experiments=None, stand: str = "real-aero", progress=None) -> dict:
    """Replay every shipped closed-loop run (or those of ``experiments``) in closed loop on every model.

    Returns
    -------
    dict
        ``{"stand": name, "runs": {name: {"controller", "description", "log", "models": {label:
        ClosedLoopReplay}, "effects": {effect: ClosedLoopReplay}}}}``.
    """
    say = progress or (lambda text: None)
    runs = shipped.closed_loop_runs()
    names = [n for n in (experiments or runs) if n in runs]
    stand_set = paramsets.load(stand)
    sets = {"stand": stand_set, "quanser": paramsets.load("quanser")}
    out = {"stand": stand_set.name, "runs": {}}
    for name in names:
        ctrl = runs[name]
        log = load_log(shipped.PREFIX + name)
        say(f"real stand, closed loop: {name} with {ctrl} on {len(MODELS)} models and {len(EFFECTS)} effects off")
        models = {label: closed_loop_replay(log, ctrl, sets[s], plant, label=label) for label, s, plant in MODELS}
        effects = {}
        if stand_set.fidelity == "rotor":
            for eff in EFFECTS:
                res = models[REFERENCE_MODEL]
                twin = AnalyticPlant(stand_set, control_period=res.record["control_period_s"],
                                     physics_dt=res.record["physics_dt_s"],
                                     realism=Realism.stand(),
                                     effects=dataclasses.replace(Effects(), **{eff: False}))
                effects[eff] = closed_loop_replay(log, ctrl, stand_set, "analytic", plant_object=twin,
                                                  label=f"stand model without {eff}")
        out["runs"][name] = {"controller": ctrl, "description": log.description, "log": log,
                             "models": models, "effects": effects}
    return out


def _gaps(res) -> dict:
    st, tw = res.step_response["stand"]["steady_volts_V"], res.step_response["twin"]["steady_volts_V"]
    return {m: tw[m] - st[m] for m in ("main", "tail")}


def to_json(result: dict) -> dict:
    """The section's numbers (no arrays): per run and model the errors (RMS from the step on), the stand's
    and the twin's step-response figures, and what each effect is worth."""
    runs = {}
    for name, r in result["runs"].items():
        models = {}
        for label, res in r["models"].items():
            models[label] = {"plant": res.record["plant"], "params": res.record["params"],
                             "fidelity": res.record["fidelity"], "controller": res.record["controller"],
                             "errors": res.errors, "step_response": res.step_response, "steady_volts_gap_V": _gaps(res)}
        ref = r["models"].get(REFERENCE_MODEL)
        worth = {}
        for eff, res in r["effects"].items():
            worth[eff] = {c: res.errors[c]["window_rms"] - ref.errors[c]["window_rms"] for c in COLUMNS}
            worth[eff].update({f"|steady {m} gap| V": abs(g) - abs(_gaps(ref)[m]) for m, g in _gaps(res).items()})
        runs[name] = {"controller": r["controller"], "description": r["description"], "models": models,
                      "worse_when_off": worth}
    return {"stand": result["stand"], "runs": runs}
