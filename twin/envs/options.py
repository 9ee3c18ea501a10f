"""The options of ``AeroTwin-v0``, checked once: one sentence naming the option for anything wrong.

:func:`make_config` turns the keyword arguments of ``gymnasium.make("AeroTwin-v0", **options)``
(and of ``make_vec``) into an :class:`EnvConfig`; docs/gym.md has the table. A scenario (the paper's
``case1``-``case3`` or a TOML file) gives the defaults of the plant's parameters, the disturbance,
the sensors, the initial state and the episode's length; the options override them.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from controllers.observation import INTEGRAL_LIMIT
from twin.core import disturbance_file
from twin.core import params as paramsets
from twin.core.errors import UserError
from twin.core.params import ParamSet
from twin.core.units import rad
from twin.core.variation import draw_sets, draw_values, parse_vary
from twin.envs.references import DRAWN
from twin.envs.reward import DEFAULT_WEIGHTS, RewardWeights
from twin.plants.plant_base import Disturbance
from twin.plants.plant_registry import PLANT_KINDS
from twin.plants.sensors import Realism
from twin.sim import scenarios

ENV_ID = "AeroTwin-v0"
#: The physics step of every simulated environment, s (1 kHz, as the scenarios' runs).
PHYSICS_DT = 1e-3
DEFAULT_RATE_HZ = 100.0
DEFAULT_DRAWN_EPISODE_S = 10.0


@dataclass(frozen=True)
class EnvConfig:
    """Everything an environment needs, resolved and checked (SI units, radians).

    Attributes
    ----------
    scenario : str
        The ``scenario`` option as given (a scenario's name or file, ``steps`` or ``random``).
    reference_kind : {'scenario', 'steps', 'random'}
    fixed_reference : Reference or None
        The scenario's reference when ``reference_kind`` is ``scenario``.
    plant : str
        ``mujoco`` or ``analytic`` (``mavlink`` with ``connect``).
    params : ParamSet
        The nominal true parameters (each episode's draw varies them with ``vary``).
    realism : Realism
    disturbance : Disturbance
    initial_state : ndarray, shape (4,)
    control_rate_hz : float
    episode_steps : int
    vary : tuple of twin.core.variation.Variation
    reference_range : (float, float)
        rad, for ``steps`` and ``random``.
    omega_range : (float, float)
        rad/s, for ``random``.
    observe_true_state : bool
    integral_limit : float
        rad s.
    weights : RewardWeights
    connect : str or None
        MAVLink URL of a vehicle.
    signing_key : str or None
    render_size : (int, int)
    rest_rate : float
        rad/s: the stand is at rest when both |rates| stay below it (reset on real hardware).
    rest_s, rest_timeout_s : float
    """

    scenario: str
    reference_kind: str
    fixed_reference: object
    plant: str
    params: ParamSet
    realism: Realism
    disturbance: Disturbance
    initial_state: np.ndarray
    control_rate_hz: float
    episode_steps: int
    vary: tuple
    reference_range: tuple
    omega_range: tuple
    observe_true_state: bool
    integral_limit: float
    weights: RewardWeights
    connect: str | None = None
    signing_key: str | None = None
    render_size: tuple = (640, 480)
    rest_rate: float = rad(1.0)
    rest_s: float = 1.0
    rest_timeout_s: float = 60.0
    added_disturbances: tuple = ()

    @property
    def control_period(self) -> float:
        """Seconds an action is held."""
        return 1.0 / self.control_rate_hz

    @property
    def episode_s(self) -> float:
        return self.episode_steps * self.control_period

    def meta(self) -> dict:
        """What the environment ran with (JSON-ready), for the record: ``info`` at reset and docs."""
        return {"env": ENV_ID, "scenario": self.scenario, "reference_kind": self.reference_kind,
                "plant": self.plant, "params": self.params.name, "params_values": self.params.values(),
                "vary": [f"{v.name}={100 * v.fraction:g}%" for v in self.vary],
                "disturbance": dataclasses.asdict(self.disturbance),
                "realism": dataclasses.asdict(self.realism), "control_rate_hz": self.control_rate_hz,
                "physics_dt": PHYSICS_DT, "episode_s": self.episode_s,
                "observe_true_state": self.observe_true_state,
                "reward_weights": dataclasses.asdict(self.weights), "connect": self.connect,
                "added_disturbances": [e.to_dict() for e in self.added_disturbances]}


def _bad(option: str, text: str) -> UserError:
    return UserError(f"{ENV_ID} option '{option}': {text}")


def _number(option: str, value, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise _bad(option, f"must be a number, got {value!r}.")
    v = float(value)
    if not math.isfinite(v) or (positive and v <= 0):
        raise _bad(option, f"must be a {'positive' if positive else 'finite'} number, got {value!r}.")
    return v


def _pair(option: str, value, positive: bool = False) -> tuple[float, float]:
    if not (isinstance(value, (tuple, list, np.ndarray)) and len(value) == 2):
        raise _bad(option, f"must be two numbers (pitch, yaw), got {value!r}.")
    return tuple(_number(option, v, positive) for v in value)


def _params(value) -> ParamSet:
    if isinstance(value, ParamSet):
        return value
    if not isinstance(value, (str, Path)):
        raise _bad("params", f"must be a parameter set's name ({', '.join(paramsets.BUILTIN)}), a TOML file "
                             f"or a ParamSet, got {value!r}.")
    try:
        return paramsets.load(value)
    except UserError as exc:
        raise _bad("params", str(exc)) from None


def _realism(value, base: Realism, seed) -> Realism:
    if value is None:
        realism = base
    elif isinstance(value, Realism):
        realism = value
    elif value is True:
        realism = Realism.realistic(seed=base.seed, rotor_tau_s=base.rotor_tau_s) if base.ideal else base
    elif value is False:
        realism = Realism()
    else:
        raise _bad("realistic_sensors", f"must be True, False, None (the scenario's) or a Realism, got {value!r}.")
    if seed is not None:
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise _bad("sensor_seed", f"must be a non-negative integer, got {seed!r}.")
        realism = dataclasses.replace(realism, seed=int(seed))
    return realism


def _disturbance(value, base: Disturbance) -> Disturbance:
    if value is None:
        return base
    if value is False or value == "none":
        return Disturbance()
    if isinstance(value, Disturbance):
        return value
    if isinstance(value, dict):
        unknown = set(value) - {"kind", "pitch", "yaw", "start_s"}
        if unknown:
            raise _bad("disturbance", f"unknown field(s) {', '.join(sorted(unknown))} (known: kind, pitch, yaw, "
                                      "start_s).")
        try:
            return Disturbance(**{k: (float(v) if k != "kind" else v) for k, v in value.items()})
        except (UserError, TypeError, ValueError) as exc:
            raise _bad("disturbance", str(exc)) from None
    raise _bad("disturbance", f"must be None (the scenario's), 'none', a dict (kind, pitch, yaw, start_s) or a "
                              f"Disturbance, got {value!r}.")


def _added(value, base: tuple) -> tuple:
    """The option ``added_disturbances``: None (the scenario's), 'none', a disturbance file's path, or a
    sequence of Payload / AddedFriction or of their tables (:mod:`twin.core.disturbance_file`)."""
    if value is None:
        return tuple(base)
    if value is False or value == "none":
        return ()
    try:
        if isinstance(value, (str, Path)):
            return disturbance_file.load(value)
        if isinstance(value, (list, tuple)):
            return tuple(e if isinstance(e, (disturbance_file.Payload, disturbance_file.AddedFriction))
                         else disturbance_file.parse_entry(e, f"entry {i + 1}") for i, e in enumerate(value))
    except UserError as exc:
        raise _bad("added_disturbances", str(exc)) from None
    raise _bad("added_disturbances", f"must be None (the scenario's), 'none', a disturbance file or a list of "
                                     f"entries, got {value!r}.")


def _vary(value, nominal: ParamSet, plant: str) -> tuple:
    if value is None or value == "" or value == ():
        return ()
    items = value.split(",") if isinstance(value, str) else value
    if not all(isinstance(v, str) for v in items):
        raise _bad("vary", f"must be 'NAME=PERCENT%' strings (as sweep's --vary), e.g. 'Jp=20%,Kpp=10%', got {value!r}.")
    try:
        variations = tuple(parse_vary(v) for v in items)
        draw_values(nominal, list(variations), 1, 0)          # refuses repeats and zero nominal values
        # both ends of every range must be valid sets (a draw falls anywhere in between)
        nom = nominal.values()
        ends = np.array([[nom[v.name] * (1 + v.fraction * u) for v in variations] for u in (-1.0, 1.0)])
        draw_sets(nominal, list(variations), ends)
    except UserError as exc:
        raise _bad("vary", str(exc)) from None
    return variations


def make_config(scenario: str = "case1", plant: str | None = None, params=None, realistic_sensors=None,
                sensor_seed=None, disturbance=None, control_rate_hz=DEFAULT_RATE_HZ, episode_s=None, vary=None,
                reference_range_deg=(15.0, 60.0), omega_range_rad_s=(0.2, 1.5), observe_true_state: bool = False,
                integral_limit=INTEGRAL_LIMIT, reward_weights=None, connect: str | None = None,
                signing_key: str | None = None, render_size=(640, 480), rest_rate_deg_s=1.0, rest_s=1.0,
                rest_timeout_s=60.0, added_disturbances=None) -> EnvConfig:
    """Check the options and resolve them against the scenario (docs/gym.md has the table).

    Raises
    ------
    UserError
        One sentence naming the option that is wrong.
    """
    if not isinstance(scenario, (str, Path)):
        raise _bad("scenario", f"must be a scenario's name ({', '.join(scenarios.BUILTIN)}), a TOML file, "
                               f"'steps' or 'random', got {scenario!r}.")
    if str(scenario) in DRAWN:
        kind, sc = str(scenario), None
        base_params, base_realism, base_dist, x0 = "paper", Realism(), Disturbance(), np.zeros(4)
        base_added = ()
        default_episode = DEFAULT_DRAWN_EPISODE_S
    else:
        try:
            sc = scenarios.load(scenario)
        except UserError as exc:
            raise _bad("scenario", f"{str(exc).rstrip('.')}, nor steps or random.") from None
        if sc.excitation is not None:
            raise _bad("scenario", f"'{sc.name}' is an open-loop excitation, not something to track.")
        kind = "scenario"
        base_params, base_realism, base_dist, x0 = sc.params, sc.realism, sc.disturbance, sc.initial_state
        base_added = sc.added_disturbances
        default_episode = sc.duration_s
    if connect is not None:
        if not isinstance(connect, str) or ":" not in connect:
            raise _bad("connect", f"must be a MAVLink URL such as 'udpout:127.0.0.1:14560', got {connect!r}.")
        if plant not in (None, "mavlink"):
            raise _bad("plant", f"is the vehicle's with 'connect' (got {plant!r}); choose the plant when starting "
                                "'aero-twin vehicle'.")
        if params is not None:
            raise _bad("params", "is the vehicle's with 'connect'; give --params to 'aero-twin vehicle'.")
        if vary:
            raise _bad("vary", "cannot vary a vehicle's parameters over MAVLink; domain randomization is for the "
                               "simulated environment.")
        plant = "mavlink"
    else:
        plant = "mujoco" if plant is None else plant
        if plant not in PLANT_KINDS:
            raise _bad("plant", f"must be one of {', '.join(PLANT_KINDS)}, got {plant!r}.")
    p = _params(params if params is not None else base_params)
    rate = _number("control_rate_hz", control_rate_hz, positive=True)
    ratio = 1.0 / (rate * PHYSICS_DT)
    if abs(ratio - round(ratio)) > 1e-9 * ratio or round(ratio) < 1:
        raise _bad("control_rate_hz", f"{rate:g} Hz does not hold an action for a whole number of 1-ms physics "
                                      "steps (choose 1000 Hz divided by an integer: 1000, 500, 250, 100, 50, ...).")
    ep = _number("episode_s", default_episode if episode_s is None else episode_s, positive=True)
    steps = int(round(ep * rate))
    if steps < 1:
        raise _bad("episode_s", f"{ep:g} s is shorter than one control period ({1 / rate:g} s).")
    ranges = tuple(rad(v) for v in _pair("reference_range_deg", reference_range_deg, positive=True))
    omegas = _pair("omega_range_rad_s", omega_range_rad_s, positive=True)
    if omegas[0] > omegas[1]:
        raise _bad("omega_range_rad_s", f"must be (lowest, highest), got {omega_range_rad_s!r}.")
    if reward_weights is None:
        weights = DEFAULT_WEIGHTS
    elif isinstance(reward_weights, RewardWeights):
        weights = reward_weights
    elif isinstance(reward_weights, dict):
        unknown = set(reward_weights) - {"pitch", "yaw", "effort"}
        if unknown:
            raise _bad("reward_weights", f"unknown weight(s) {', '.join(sorted(unknown))} (known: pitch, yaw, effort).")
        vals = {k: _number("reward_weights", v) for k, v in reward_weights.items()}
        if any(v < 0 for v in vals.values()):
            raise _bad("reward_weights", f"weights must not be negative, got {reward_weights!r}.")
        weights = dataclasses.replace(DEFAULT_WEIGHTS, **vals)
    else:
        raise _bad("reward_weights", f"must be a dict with pitch, yaw and effort, got {reward_weights!r}.")
    if not isinstance(observe_true_state, bool):
        raise _bad("observe_true_state", f"must be True or False, got {observe_true_state!r}.")
    if observe_true_state and connect is not None:
        raise _bad("observe_true_state", "the stand does not know its true state; only a simulated environment "
                                         "observes it.")
    if not (isinstance(render_size, (tuple, list)) and len(render_size) == 2
            and all(isinstance(v, int) and 16 <= v <= 4096 for v in render_size)):
        raise _bad("render_size", f"must be (width, height) in pixels, 16 to 4096, got {render_size!r}.")
    if signing_key is not None and connect is None:
        raise _bad("signing_key", "only means something with 'connect'.")
    added = _added(added_disturbances, base_added)
    if added and plant != "mujoco":
        raise _bad("added_disturbances", f"a payload or added friction runs on the MuJoCo plant, not '{plant}' (with "
                                         f"'connect', give --disturbance to 'aero-twin vehicle').")
    return EnvConfig(
        scenario=str(scenario), reference_kind=kind, fixed_reference=None if sc is None else sc.reference,
        plant=plant, params=p, realism=_realism(realistic_sensors, base_realism, sensor_seed),
        disturbance=_disturbance(disturbance, base_dist), initial_state=np.asarray(x0, dtype=float).copy(),
        control_rate_hz=rate, episode_steps=steps, vary=_vary(vary, p, plant), reference_range=ranges,
        omega_range=omegas, observe_true_state=observe_true_state,
        integral_limit=_number("integral_limit", integral_limit, positive=True), weights=weights,
        connect=connect, signing_key=None if signing_key is None else str(signing_key),
        render_size=tuple(render_size), rest_rate=rad(_number("rest_rate_deg_s", rest_rate_deg_s, positive=True)),
        rest_s=_number("rest_s", rest_s, positive=True), added_disturbances=added,
        rest_timeout_s=_number("rest_timeout_s", rest_timeout_s, positive=True))
