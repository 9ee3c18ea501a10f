"""One scenario, one controller, one plant: assembling the closed loop and summarizing it.

``run``, ``compare`` and ``reproduce`` are this function called with different choices; the
MAVLink ``fly`` command assembles the same loop with a remote plant.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, replace

from controllers.registry import NAMES, make_controller
from controllers.stability import check_stability
from twin import __version__
from twin.core import params as paramsets
from twin.core.errors import UserError
from twin.sim.loop import run_loop
from twin.plants.registry import make_plant
from twin.core.recording import Recording
from twin.sim.scenarios import Scenario, summary_meta
from twin.plants.sensors import Realism

#: The registered controllers, in order (what ``compare`` and ``reproduce`` run).
CONTROLLERS = NAMES


@dataclass
class RunResult:
    """A finished run: its recording and its summary (the dict written as summary.json)."""

    recording: Recording
    summary: dict


def controller_for(sc: Scenario, name: str, belief, control_period: float, policy=None,
                   policy_rate_hz: float | None = None):
    """The controller ``name`` configured as the scenario says (with its known excitation added, if any).

    ``policy`` (``module:function`` or a callable) and ``policy_rate_hz`` make the ``policy`` controller
    (:class:`controllers.policy.PolicyController`): a learned policy, not a registered law, so no
    scenario table configures it.
    """
    if name == "policy":
        if policy is None:
            raise UserError("the policy controller needs a policy: --policy MODULE:FUNCTION (e.g. --policy mymod:act).")
        from controllers.policy import PolicyController
        controller = PolicyController(policy, belief, control_period, policy_rate_hz=policy_rate_hz)
    else:
        controller = make_controller(name, belief, control_period, sc.config_for(name))
    if sc.excitation is not None:
        from twin.sim.excitation import excite
        controller = excite(controller, sc.excitation, where=f"scenario '{sc.name}' [excitation]")
    return controller


def margins_dict(sc: Scenario) -> dict:
    """Eq. (24) margins of the scenario's learning configuration, per axis (warns when not positive)."""
    return {k: float(v) for k, v in check_stability(sc.learning).margins.items()}


def effective_realism(sc: Scenario, realistic: bool | None, seed: int | None) -> Realism:
    """The sensor realism a run of ``sc`` uses.

    ``realistic=True`` turns the AERO's sensors on where the scenario has none (keeping its rotor
    lag), ``False`` turns every imperfection off, ``None`` keeps the scenario's; ``seed`` replaces
    the noise seed.
    """
    realism = sc.realism
    if realistic is True:
        realism = Realism.realistic(seed=realism.seed, rotor_tau_s=realism.rotor_tau_s) if realism.ideal else realism
    elif realistic is False:
        realism = Realism()
    if seed is not None:
        realism = replace(realism, seed=int(seed))
    return realism


def realism_meta(realism: Realism) -> dict:
    """What a recording's metadata says of the sensors (JSON-ready)."""
    return {"encoder_counts": list(realism.encoder_counts) if realism.encoder_counts else None,
            "rate_from_encoder": realism.rate_from_encoder, "rate_filter_hz": realism.rate_filter_hz,
            "noise_std_rad": realism.noise_std_rad, "seed": realism.seed, "rotor_tau_s": realism.rotor_tau_s}


def run_meta(sc: Scenario, controller, plant_kind: str, true_params, belief) -> dict:
    """Metadata every recording of a run carries (JSON-ready)."""
    meta = summary_meta(sc)
    meta.update({
        "controller": controller.name,
        "plant": plant_kind,
        "params": true_params.name,
        "params_values": true_params.values(),
        "controller_params": belief.name,
        "controller_params_values": belief.values(),
        "controller_config": controller.config_dict(),
        "v_max": true_params.v_max,
        "aero_twin_version": __version__,
    })
    if controller.name == "learning":
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            meta["stability_margin"] = margins_dict(sc)
    return meta


def run_scenario(sc: Scenario, controller_name: str, plant_kind: str = "mujoco", *,
                 params: str | None = None, controller_params: str | None = None,
                 duration: float | None = None, seed: int | None = None, realistic: bool | None = None,
                 recorders=(), progress=None, make_recorders=None, engine: str = "auto", policy=None,
                 policy_rate_hz: float | None = None) -> RunResult:
    """Run one controller on one plant through a scenario.

    Parameters
    ----------
    sc : Scenario
    controller_name : {'learning', 'pid', 'lqr', 'policy'}
    plant_kind : {'mujoco', 'analytic'}
    params, controller_params : str, optional
        Override the scenario's true and believed parameter sets (name or TOML path).
    duration : float, optional
        Override the scenario's duration, s.
    seed : int, optional
        Seed of the sensor noise (the only randomness of a simulated run).
    realistic : bool, optional
        Force the realistic sensors on (True) or off (False) instead of the scenario's choice.
    recorders : sequence of Recorder
        Extra recorders (an MCAP log).
    make_recorders : callable, optional
        ``make_recorders(true_params) -> list`` for recorders that need the model (e.g. an MCAP log
        with the MJCF attached); called after the parameters are resolved.
    progress : callable, optional
        ``progress(fraction)``.
    engine : {'auto', 'compiled', 'python'}
        Who runs the steps (:func:`twin.sim.loop.run_loop`).
    policy, policy_rate_hz : optional
        The learned policy of the ``policy`` controller (``module:function`` or a callable) and its rate.
    """
    true_params = paramsets.load(params or sc.params)
    belief = paramsets.load(controller_params or sc.controller_params)
    realism = effective_realism(sc, realistic, seed)
    plant = make_plant(plant_kind, true_params, control_period=sc.control_period,
                       disturbance=sc.disturbance, realism=realism)
    controller = controller_for(sc, controller_name, belief, sc.control_period, policy, policy_rate_hz)
    meta = run_meta(sc, controller, plant_kind, true_params, belief)
    meta["realism"] = realism_meta(realism)
    extra = list(recorders) + (list(make_recorders(true_params)) if make_recorders else [])
    try:
        result = run_loop(plant, controller, sc.reference, duration or sc.duration_s,
                          initial_state=sc.initial_state, recorders=extra, meta=meta, progress=progress,
                          engine=engine)
    finally:
        plant.close()
    return RunResult(result.recording, result.summary)
