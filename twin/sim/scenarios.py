"""Scenarios: the paper's Cases I-III and users' own, as TOML files.

A scenario says what to fly (references, initial state, duration, control rate), on what (the
plant's true parameter set, the disturbance, the sensors' realism) and with which settings of the
controllers: one table per registered controller (:data:`controllers.registry.CONTROLLERS`), read
with that controller's configuration type: ``[learning]`` (initial gains, desired gains, learning
rates), ``[pid]`` (pole placement), ``[lqr]`` (weights), and the plant belief the controllers use.
A table left out means that controller's defaults. Angles in scenario files are in degrees;
:class:`Scenario` holds radians.

Built-in scenarios (``twin/sim/scenario_files/``):

``case1``
    Section 4.1: theta_d = 10 cos t deg, psi_d = 45 sin(t/4) deg, 60 s, disturbance 0.5 on both axes.
``case2``
    Section 4.2: the set point (-10, 45) deg, otherwise as Case I.
``case3``
    Section 4.3, the paper's experiment, on the twin: theta_d = 10 sin t deg, psi_d = 45 sin(t/4) deg,
    the experiment's gains, Quanser's published parameters as the stand-in for the hardware and the
    realistic sensors (encoder counts, differentiated rates) on.
``sysid``
    Open-loop-rich excitation for identification (used by ``aero-twin identify``).

The paper's "external torques equal to 0.5 N m" are read as the lumped acceleration disturbance
d = 0.5 rad/s^2 of Eq. (7): as a torque, 0.5 N m is more than ten times what the rotors can oppose
at ±24 V (0.043 N m on pitch, 0.118 N m on yaw), see docs/paper-notes.md §4. A scenario may
still impose a torque (``kind = "torque"``); the plant then warns with the authority.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import tomli_w

from controllers.learning import LearningConfig
from controllers.registry import CONTROLLERS, entry
from twin.core.disturbance_file import split
from twin.core.errors import UserError
from twin.core.reference import AxisSignal, Reference
from twin.core.tomlfiles import flag, integer, number, read_document, table, text
from twin.core.units import deg, rad
from twin.plants.plant_base import Disturbance
from twin.plants.sensors import Realism

BUILTIN = ("case1", "case2", "case3", "sysid")
_TOP = {"name", "description", "duration_s", "control_rate_hz", "params", "controller_params",
        "initial_state", "reference", "disturbance", "realism", "excitation", *CONTROLLERS}


@dataclass(frozen=True)
class Scenario:
    """One experiment to run.

    Attributes
    ----------
    name, description : str
    duration_s : float
        Seconds of plant time.
    control_rate_hz : float
        Control rate (1 kHz by default, the top of Quanser's usual 500 Hz - 1 kHz).
    params : str
        The plant's true parameter set (name or file).
    controller_params : str
        The set the controllers believe (``paper`` or ``estimated``, or a file).
    initial_state : ndarray, shape (4,)
        (theta, psi, theta_dot, psi_dot), rad and rad/s.
    reference : Reference
    disturbance : Disturbance
    realism : Realism
    controller_configs : dict of str to config
        The configuration of every registered controller, by name (``learning`` ->
        :class:`~controllers.learning_config.LearningConfig`, ``pid`` -> :class:`~controllers.pid.PidConfig`,
        ...), read from the scenario's ``[name]`` tables; :meth:`config_for` looks one up.
    excitation : dict or None
        For open-loop scenarios (``sysid``): the voltage profile, see :mod:`twin.sim.excitation`.
    added_disturbances : tuple of Payload or AddedFriction
        What the file's ``[[disturbance]]`` entries add to the stand (:mod:`twin.core.disturbance_file`);
        with them, ``disturbance`` is the entry of kind ``acceleration`` or ``torque``, if any.
    """

    name: str
    description: str
    duration_s: float
    control_rate_hz: float
    params: str
    controller_params: str
    initial_state: np.ndarray
    reference: Reference
    disturbance: Disturbance
    realism: Realism
    controller_configs: dict = field(default_factory=dict)
    excitation: dict | None = field(default=None)
    added_disturbances: tuple = field(default=())

    def __post_init__(self):
        configs = dict(self.controller_configs)
        for name, e in CONTROLLERS.items():
            c = configs.setdefault(name, e.config_type())
            if not isinstance(c, e.config_type):
                raise TypeError(f"scenario config of '{name}' must be a {e.config_type.__name__}, "
                                f"not {type(c).__name__}")
        object.__setattr__(self, "controller_configs", configs)

    def config_for(self, name: str):
        """The configuration the scenario gives controller ``name`` (its defaults if it has no table).

        Raises
        ------
        UserError
            For a name that is not a registered controller.
        """
        if name not in self.controller_configs:
            entry(name)                       # the one sentence for an unknown controller
        return self.controller_configs[name]

    @property
    def learning(self) -> LearningConfig:
        """The learning controller's configuration (``config_for('learning')``)."""
        return self.controller_configs["learning"]

    @property
    def control_period(self) -> float:
        """Seconds per control step."""
        return 1.0 / self.control_rate_hz

    def replace(self, **changes) -> "Scenario":
        """A copy with some fields changed; ``learning=``, ``pid=``, ... replace one controller's config."""
        import dataclasses
        configs = dict(changes.pop("controller_configs", self.controller_configs))
        for name in CONTROLLERS:
            if name in changes:
                configs[name] = changes.pop(name)
        return dataclasses.replace(self, controller_configs=configs, **changes)


# -- reading -------------------------------------------------------------------------------------

_SIGNAL = ("amplitude_deg", "kind", "offset_deg", "omega_rad_s", "phase_rad")


def _signal(d: dict, where: str) -> AxisSignal:
    table(d, where, _SIGNAL)
    kind = d.get("kind", "constant")
    if kind not in ("constant", "sin", "cos"):
        raise UserError(f"{where}: field 'kind' must be constant, sin or cos, got {kind!r}.")
    return AxisSignal(kind=kind, amplitude=rad(number(d, "amplitude_deg", where, 0.0)),
                      omega=number(d, "omega_rad_s", where, 0.0), phase=number(d, "phase_rad", where, 0.0),
                      offset=rad(number(d, "offset_deg", where, 0.0)))


def controller_configs(doc: dict, where: str) -> dict:
    """Every registered controller's configuration from the document's ``[name]`` tables.

    Each table is read by that controller's ``config_type.from_dict``, whose sentences name
    ``<where> [name].field``; a controller without a table gets its defaults.
    """
    return {name: e.config_type.from_dict(doc.get(name, {}), where=f"{where} [{name}]")
            for name, e in CONTROLLERS.items()}


def from_dict(doc: dict, where: str, name: str) -> Scenario:
    """Build and validate a scenario from a parsed TOML document (layout: see :func:`to_dict`)."""
    table(doc, where, sorted(_TOP), what="top-level key")
    for key in ("name", "description", "params", "controller_params"):
        text(doc, key, where)
    duration = number(doc, "duration_s", where, positive=True)
    rate = number(doc, "control_rate_hz", where, 1000.0, positive=True)
    state_keys = ("theta_deg", "psi_deg", "theta_dot_deg_s", "psi_dot_deg_s")
    ini = table(doc, where, sorted(state_keys), key="initial_state")
    x0 = rad(np.array([number(ini, k, f"{where} [initial_state]", 0.0) for k in state_keys]))
    ref = table(doc, where, ["pitch", "yaw"], key="reference")
    reference = Reference(_signal(ref.get("pitch", {}), f"{where} [reference.pitch]"),
                          _signal(ref.get("yaw", {}), f"{where} [reference.yaw]"))
    added = ()
    if isinstance(doc.get("disturbance"), list):       # [[disturbance]] entries: payload, friction, lumped
        lumped, added = split(doc["disturbance"], where)
        doc = {**doc, "disturbance": lumped or {}}
    dd = table(doc, where, ["kind", "pitch", "start_s", "yaw"], key="disturbance")
    kind = dd.get("kind", "acceleration")
    if kind not in ("acceleration", "torque"):
        raise UserError(f"{where}: field 'disturbance.kind' must be 'acceleration' (rad/s^2) or 'torque' (N m), "
                        f"got {kind!r}.")
    dist = Disturbance(kind=kind, pitch=number(dd, "pitch", f"{where} [disturbance]", 0.0),
                       yaw=number(dd, "yaw", f"{where} [disturbance]", 0.0),
                       start_s=number(dd, "start_s", f"{where} [disturbance]", 0.0))
    rr = table(doc, where, sorted(("encoder_counts", "rate_from_encoder", "rate_filter_hz", "noise_std_deg",
                                   "seed", "rotor_tau_s")), key="realism")
    counts = rr.get("encoder_counts", False)
    if counts is False:
        counts = None
    elif not (isinstance(counts, list) and len(counts) == 2 and all(isinstance(c, int) and c > 0 for c in counts)):
        raise UserError(f"{where}: field 'realism.encoder_counts' must be false or two positive integers "
                        f"(counts per revolution, pitch and yaw), got {counts!r}.")
    rfe = flag(rr, "rate_from_encoder", where, False, path="realism")
    seed = integer(rr, "seed", where, 0, minimum=0, path="realism")
    realism = Realism(encoder_counts=None if counts is None else tuple(counts), rate_from_encoder=rfe,
                      rate_filter_hz=number(rr, "rate_filter_hz", f"{where} [realism]", 50.0, positive=True),
                      noise_std_rad=rad(number(rr, "noise_std_deg", f"{where} [realism]", 0.0)),
                      seed=seed, rotor_tau_s=number(rr, "rotor_tau_s", f"{where} [realism]", 0.0))
    nyquist = rate / 2.0
    if ("rate_filter_hz" in rr or realism.rate_from_encoder) and not realism.rate_filter_hz < nyquist:
        raise UserError(f"{where}: field 'realism.rate_filter_hz' is {realism.rate_filter_hz:g} Hz, not below the "
                        f"Nyquist limit {nyquist:g} Hz of the control rate {rate:g} Hz (a discrete filter cannot "
                        "pass more); give a cut-off below it.")
    if realism.noise_std_rad < 0 or realism.rotor_tau_s < 0:
        raise UserError(f"{where}: realism noise and rotor lag must not be negative.")
    configs = controller_configs(doc, where)
    excitation = doc.get("excitation")
    if excitation is not None:
        table(doc, where, key="excitation")
    return Scenario(name=doc.get("name", name), description=doc.get("description", ""), duration_s=duration,
                    control_rate_hz=rate, params=doc.get("params", "paper"),
                    controller_params=doc.get("controller_params", "paper"), initial_state=x0,
                    reference=reference, disturbance=dist, realism=realism, controller_configs=configs,
                    excitation=excitation, added_disturbances=added)


def load(name_or_path: str | Path) -> Scenario:
    """A built-in scenario by name or a user's TOML file by path.

    Raises
    ------
    UserError
        Unknown name, unreadable file or invalid contents (the sentence names the file and field).
    """
    doc, where, name = read_document(name_or_path, BUILTIN, "sim/scenario_files", "scenario")
    return from_dict(doc, where=where, name=name)


# -- writing -------------------------------------------------------------------------------------

def _signal_dict(s: AxisSignal) -> dict:
    return {"kind": s.kind, "amplitude_deg": float(deg(s.amplitude)), "omega_rad_s": s.omega,
            "phase_rad": s.phase, "offset_deg": float(deg(s.offset))}


def to_dict(sc: Scenario) -> dict:
    """The scenario as a TOML-ready document that :func:`from_dict` reads back to an equal scenario."""
    x0 = deg(sc.initial_state)
    r = sc.realism
    doc = {
        "name": sc.name, "description": sc.description, "duration_s": sc.duration_s,
        "control_rate_hz": sc.control_rate_hz, "params": sc.params, "controller_params": sc.controller_params,
        "initial_state": {"theta_deg": float(x0[0]), "psi_deg": float(x0[1]),
                          "theta_dot_deg_s": float(x0[2]), "psi_dot_deg_s": float(x0[3])},
        "reference": {"pitch": _signal_dict(sc.reference.pitch), "yaw": _signal_dict(sc.reference.yaw)},
        "disturbance": {"kind": sc.disturbance.kind, "pitch": sc.disturbance.pitch, "yaw": sc.disturbance.yaw,
                        "start_s": sc.disturbance.start_s},
        "realism": {"encoder_counts": list(r.encoder_counts) if r.encoder_counts else False,
                    "rate_from_encoder": r.rate_from_encoder, "rate_filter_hz": r.rate_filter_hz,
                    "noise_std_deg": float(deg(r.noise_std_rad)), "seed": r.seed, "rotor_tau_s": r.rotor_tau_s},
    }
    for name, e in CONTROLLERS.items():
        table = sc.config_for(name).to_dict()
        if table or e.self_contained:       # an empty [policy] table says nothing
            doc[name] = table
    if sc.excitation is not None:
        doc["excitation"] = sc.excitation
    if sc.added_disturbances:
        doc["disturbance"] = [{"kind": sc.disturbance.kind, "pitch": sc.disturbance.pitch, "yaw": sc.disturbance.yaw,
                               "start_s": sc.disturbance.start_s}] + [e.to_dict() for e in sc.added_disturbances]
    return doc


def save(sc: Scenario, path: str | Path) -> None:
    """Write the scenario as TOML."""
    Path(path).write_text(tomli_w.dumps(to_dict(sc)))


def summary_meta(sc: Scenario) -> dict:
    """What a run's metadata records of its scenario (JSON-ready)."""
    return {"scenario": sc.name, "scenario_config": to_dict(sc),
            "disturbance": {"kind": sc.disturbance.kind, "pitch": sc.disturbance.pitch, "yaw": sc.disturbance.yaw,
                            "start_s": sc.disturbance.start_s}}


def with_added_disturbances(sc: Scenario, entries) -> Scenario:
    """``sc`` with ``entries`` (Payload, AddedFriction) added to its own added disturbances (a
    ``--disturbance FILE`` on the command line)."""
    import dataclasses
    if not entries:
        return sc
    return dataclasses.replace(sc, added_disturbances=tuple(sc.added_disturbances) + tuple(entries))
