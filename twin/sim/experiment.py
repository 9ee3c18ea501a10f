"""One scenario, one controller, one plant: assembling the closed loop and summarizing it.

``run``, ``compare`` and ``reproduce`` are this function called with different choices; the
MAVLink ``fly`` command assembles the same loop with a remote plant.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, replace

from controllers.registry import make_controller
from controllers.stability import check_stability
from twin import __version__
from twin.core import params as paramsets
from twin.core.disturbance_file import describe
from twin.core.errors import UserError
from twin.core.recording import Recording
from twin.plants.plant_registry import make_plant
from twin.plants.sensors import Realism
from twin.sim.excitation import excite
from twin.sim.loop import run_loop, step_count
from twin.sim.scenarios import Scenario, summary_meta


@dataclass
class RunResult:
    """A finished run: its recording and its summary (the dict written as summary.json)."""

    recording: Recording
    summary: dict


def controller_for(sc: Scenario, name: str, belief, control_period: float, policy=None,
                   policy_rate_hz: float | None = None):
    """The controller ``name`` configured as the scenario says (with its known excitation added, if any).

    ``policy`` (``module:function`` or a callable) and ``policy_rate_hz`` override the scenario's
    ``[policy]`` table for the ``policy`` controller (:class:`controllers.policy.PolicyController`),
    as ``--policy`` and ``--policy-rate`` do on the command line.
    """
    config = sc.config_for(name)
    if name == "policy" and (policy is not None or policy_rate_hz is not None):
        config = replace(config, **({"policy": policy} if policy is not None else {}),
                         **({"rate_hz": policy_rate_hz} if policy_rate_hz is not None else {}))
    controller = make_controller(name, belief, control_period, config)
    if sc.excitation is not None:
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


def run_meta(sc: Scenario, controller, plant_kind: str, true_params, belief, params_name: str | None = None) -> dict:
    """Metadata every recording of a run carries (JSON-ready).

    ``true_params`` is None when no parameter set describes the plant (the real stand); ``params_name``
    is then what the record names instead.
    """
    meta = summary_meta(sc)
    meta.update({
        "controller": controller.name,
        "plant": plant_kind,
        "params": true_params.name if true_params is not None else params_name,
        "params_values": None if true_params is None else (
            true_params.values() if true_params.fidelity == "ideal" else true_params.flat_values()),
        "params_fidelity": None if true_params is None else true_params.fidelity,
        "controller_params": belief.name,
        "controller_params_values": belief.values(),
        "controller_config": controller.config_dict(),
        "v_max": true_params.v_max if true_params is not None else None,
        "aero_twin_version": __version__,
    })
    if controller.name == "learning":
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            meta["stability_margin"] = margins_dict(sc)
    return meta


#: The longest run a command accepts, s (a guard against a typo like 1e9, not a physical limit).
MAX_DURATION_S = 1e6


def check_duration(duration: float | None, sc: Scenario, where: str = "--duration") -> None:
    """Refuse a run length that is not a positive number of seconds of at least one control period.

    Raises
    ------
    UserError
        Naming ``where`` and, for a run shorter than a step, the scenario's control period.
    """
    if duration is None:
        return
    if not (math.isfinite(duration) and 0 < duration < MAX_DURATION_S):
        raise UserError(f"{where} must be a positive number of seconds below {MAX_DURATION_S:g}, got {duration:g}.")
    if step_count(duration, sc.control_period) < 1:
        raise UserError(f"{where} {duration:g} s is shorter than one control period of scenario '{sc.name}' "
                        f"({sc.control_period:g} s at {sc.control_rate_hz:g} Hz); give at least "
                        f"{sc.control_period:g} s.")


def _load_set(given: str | None, option: str, sc: Scenario, field: str):
    """The parameter set ``given`` on the command line, else the scenario's ``field``; a refusal names which."""
    try:
        return paramsets.load(given or getattr(sc, field))
    except UserError as exc:
        where = option if given else f"scenario '{sc.name}', field '{field}'"
        raise UserError(f"{where}: {str(exc)[0].lower()}{str(exc)[1:]}") from None


@dataclass
class CheckedRun:
    """What :func:`check_run` resolved: the true and believed parameter sets."""

    true_params: object
    belief: object


def check_run(sc: Scenario, *, params: str | None = None, controller_params: str | None = None,
              duration: float | None = None, controllers=(), plant_kind: str | None = None) -> CheckedRun:
    """Everything a run of ``sc`` checks before it starts, in one place (``run``, ``compare``,
    ``reproduce``, ``fly``, ``sweep`` and ``scenario check`` call it).

    Loads the true and believed parameter sets, checks the duration, builds each controller of
    ``controllers`` as the scenario configures it (its excitation included) and, given ``plant_kind``,
    the plant with the scenario's disturbance and sensors.

    Raises
    ------
    UserError
        The first thing that a run would refuse, in one sentence naming it.
    """
    true_params = _load_set(params, "--params", sc, "params")
    belief = _load_set(controller_params, "--controller-params", sc, "controller_params")
    check_duration(duration, sc)
    for name in controllers:
        controller_for(sc, name, belief, sc.control_period)
    if plant_kind is not None:
        make_plant(plant_kind, true_params, control_period=sc.control_period, disturbance=sc.disturbance,
                   realism=sc.realism, changes=sc.added_disturbances).close()
    return CheckedRun(true_params, belief)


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
    checked = check_run(sc, params=params, controller_params=controller_params, duration=duration)
    true_params, belief = checked.true_params, checked.belief
    realism = effective_realism(sc, realistic, seed)
    plant = make_plant(plant_kind, true_params, control_period=sc.control_period,
                       disturbance=sc.disturbance, realism=realism, changes=sc.added_disturbances)
    controller = controller_for(sc, controller_name, belief, sc.control_period, policy, policy_rate_hz)
    meta = run_meta(sc, controller, plant_kind, true_params, belief)
    meta["realism"] = realism_meta(realism)
    meta["added_disturbances"] = describe(getattr(plant, "changes", ()))     # what the plant ran
    extra = list(recorders) + (list(make_recorders(true_params)) if make_recorders else [])
    try:
        result = run_loop(plant, controller, sc.reference, duration or sc.duration_s,
                          initial_state=sc.initial_state, recorders=extra, meta=meta, progress=progress,
                          engine=engine)
    finally:
        plant.close()
    return RunResult(result.recording, result.summary)
