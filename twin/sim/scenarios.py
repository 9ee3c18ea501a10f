"""Scenarios: the paper's Cases I-III and users' own, as TOML files.

A scenario says what to fly (references, initial state, duration, control rate), on what (the
plant's true parameter set, the disturbance, the sensors' realism) and with which settings of the
controllers (the learning controller's initial gains, desired gains and learning rates; the plant
belief the controllers use). Angles in scenario files are in degrees; :class:`Scenario` holds radians.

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
at ±24 V (0.043 N m on pitch, 0.118 N m on yaw), see ``../shared/paper/NOTES.md``. A scenario may
still impose a torque (``kind = "torque"``); the plant then warns with the authority.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import tomli_w

from controllers.learning import LearningConfig
from twin.core.errors import UserError
from twin.core.tomlfiles import number, read_document
from twin.plants.base import Disturbance
from twin.core.reference import AxisSignal, Reference
from twin.plants.sensors import Realism
from twin.core.units import deg, rad

BUILTIN = ("case1", "case2", "case3", "sysid")
_TOP = {"name", "description", "duration_s", "control_rate_hz", "params", "controller_params",
        "initial_state", "reference", "disturbance", "realism", "learning", "excitation"}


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
    learning : LearningConfig
    excitation : dict or None
        For open-loop scenarios (``sysid``): the voltage profile, see :mod:`twin.sim.excitation`.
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
    learning: LearningConfig
    excitation: dict | None = field(default=None)

    @property
    def control_period(self) -> float:
        """Seconds per control step."""
        return 1.0 / self.control_rate_hz

    def replace(self, **changes) -> "Scenario":
        """A copy with some fields changed."""
        import dataclasses
        return dataclasses.replace(self, **changes)


# -- reading -------------------------------------------------------------------------------------

def _table(doc: dict, key: str, where: str, allowed: set, required=False) -> dict:
    t = doc.get(key, {})
    if key not in doc and required:
        raise UserError(f"{where}: missing table [{key}].")
    if not isinstance(t, dict):
        raise UserError(f"{where}: '{key}' must be a table.")
    for k in t:
        if k not in allowed:
            raise UserError(f"{where}: unknown field '{key}.{k}' (known: {', '.join(sorted(allowed))}).")
    return t


def _signal(d: dict, where: str) -> AxisSignal:
    allowed = {"kind", "amplitude_deg", "omega_rad_s", "phase_rad", "offset_deg"}
    for k in d:
        if k not in allowed:
            raise UserError(f"{where}: unknown field '{k}' (known: {', '.join(sorted(allowed))}).")
    kind = d.get("kind", "constant")
    if kind not in ("constant", "sin", "cos"):
        raise UserError(f"{where}: field 'kind' must be constant, sin or cos, got {kind!r}.")
    return AxisSignal(kind=kind, amplitude=rad(number(d, "amplitude_deg", where, 0.0)),
                      omega=number(d, "omega_rad_s", where, 0.0), phase=number(d, "phase_rad", where, 0.0),
                      offset=rad(number(d, "offset_deg", where, 0.0)))


def from_dict(doc: dict, where: str, name: str) -> Scenario:
    """Build and validate a scenario from a parsed TOML document (layout: see :func:`to_dict`)."""
    for k in doc:
        if k not in _TOP:
            raise UserError(f"{where}: unknown top-level key '{k}' (known: {', '.join(sorted(_TOP))}).")
    for key in ("name", "description", "params", "controller_params"):
        if key in doc and not isinstance(doc[key], str):
            raise UserError(f"{where}: field '{key}' must be a string.")
    duration = number(doc, "duration_s", where, positive=True)
    rate = number(doc, "control_rate_hz", where, 1000.0, positive=True)
    ini = _table(doc, "initial_state", where, {"theta_deg", "psi_deg", "theta_dot_deg_s", "psi_dot_deg_s"})
    x0 = rad(np.array([number(ini, k, f"{where} [initial_state]", 0.0)
                       for k in ("theta_deg", "psi_deg", "theta_dot_deg_s", "psi_dot_deg_s")]))
    ref = _table(doc, "reference", where, {"pitch", "yaw"})
    reference = Reference(_signal(ref.get("pitch", {}), f"{where} [reference.pitch]"),
                          _signal(ref.get("yaw", {}), f"{where} [reference.yaw]"))
    dd = _table(doc, "disturbance", where, {"kind", "pitch", "yaw", "start_s"})
    kind = dd.get("kind", "acceleration")
    if kind not in ("acceleration", "torque"):
        raise UserError(f"{where}: field 'disturbance.kind' must be 'acceleration' (rad/s^2) or 'torque' (N m), "
                        f"got {kind!r}.")
    dist = Disturbance(kind=kind, pitch=number(dd, "pitch", f"{where} [disturbance]", 0.0),
                       yaw=number(dd, "yaw", f"{where} [disturbance]", 0.0),
                       start_s=number(dd, "start_s", f"{where} [disturbance]", 0.0))
    rr = _table(doc, "realism", where, {"encoder_counts", "rate_from_encoder", "rate_filter_hz", "noise_std_deg",
                                        "seed", "rotor_tau_s"})
    counts = rr.get("encoder_counts", False)
    if counts is False:
        counts = None
    elif not (isinstance(counts, list) and len(counts) == 2 and all(isinstance(c, int) and c > 0 for c in counts)):
        raise UserError(f"{where}: field 'realism.encoder_counts' must be false or two positive integers "
                        f"(counts per revolution, pitch and yaw), got {counts!r}.")
    rfe = rr.get("rate_from_encoder", False)
    if not isinstance(rfe, bool):
        raise UserError(f"{where}: field 'realism.rate_from_encoder' must be true or false.")
    seed = rr.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise UserError(f"{where}: field 'realism.seed' must be a non-negative integer, got {seed!r}.")
    realism = Realism(encoder_counts=None if counts is None else tuple(counts), rate_from_encoder=rfe,
                      rate_filter_hz=number(rr, "rate_filter_hz", f"{where} [realism]", 50.0, positive=True),
                      noise_std_rad=rad(number(rr, "noise_std_deg", f"{where} [realism]", 0.0)),
                      seed=seed, rotor_tau_s=number(rr, "rotor_tau_s", f"{where} [realism]", 0.0))
    if realism.noise_std_rad < 0 or realism.rotor_tau_s < 0:
        raise UserError(f"{where}: realism noise and rotor lag must not be negative.")
    learning = LearningConfig.from_dict(doc.get("learning", {}), where=f"{where} [learning]")
    excitation = doc.get("excitation")
    if excitation is not None and not isinstance(excitation, dict):
        raise UserError(f"{where}: 'excitation' must be a table.")
    return Scenario(name=doc.get("name", name), description=doc.get("description", ""), duration_s=duration,
                    control_rate_hz=rate, params=doc.get("params", "paper"),
                    controller_params=doc.get("controller_params", "paper"), initial_state=x0,
                    reference=reference, disturbance=dist, realism=realism, learning=learning,
                    excitation=excitation)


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
        "learning": sc.learning.to_dict(),
    }
    if sc.excitation is not None:
        doc["excitation"] = sc.excitation
    return doc


def save(sc: Scenario, path: str | Path) -> None:
    """Write the scenario as TOML."""
    Path(path).write_text(tomli_w.dumps(to_dict(sc)))


def summary_meta(sc: Scenario) -> dict:
    """What a run's metadata records of its scenario (JSON-ready)."""
    return {"scenario": sc.name, "scenario_config": to_dict(sc),
            "disturbance": {"kind": sc.disturbance.kind, "pitch": sc.disturbance.pitch, "yaw": sc.disturbance.yaw,
                            "start_s": sc.disturbance.start_s}}
