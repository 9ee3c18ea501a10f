"""Parameter sets of the AERO: the paper's, the controller's estimate, Quanser's; TOML load and save.

A :class:`ParamSet` holds every number the analytic model and the MuJoCo model need, in SI units,
each with the source it came from. Three sets ship with the project (``twin/core/paramsets/*.toml``):

``paper``
    Table 1 of Reyhanoglu, Jafari and Rehan (Electronics 2022, 11, 2075) as printed, with the decimal
    points the text extraction lost restored (Dp = 0.0071, Dy = 0.022 N m s/rad).
``estimated``
    Table 1 with the thrust gains replaced by Table 2 (what the paper's controller believes).
``quanser``
    Quanser's published linear AERO model, including the pitch stiffness Ksp the paper omits.

A user's TOML file has the same layout (see :func:`to_toml`); :func:`load` refuses a bad file with
a :class:`~twin.core.errors.UserError` naming the file and the field.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import tomli_w

from twin.core.errors import UserError
from twin.core.tomlfiles import number, read_document, table, text

#: Parameter names in file order, with their SI units.
UNITS: dict[str, str] = {
    "Jp": "kg m^2",
    "Jy": "kg m^2",
    "m": "kg",
    "l_cm": "m",
    "g": "m/s^2",
    "Dp": "N m s/rad",
    "Dy": "N m s/rad",
    "Ksp": "N m/rad",
    "Kpp": "N m/V",
    "Kpy": "N m/V",
    "Kyp": "N m/V",
    "Kyy": "N m/V",
    "r_p": "m",
    "r_y": "m",
    "v_max": "V",
}

#: One line on what each parameter means.
MEANING: dict[str, str] = {
    "Jp": "pitch moment of inertia about the centre of mass",
    "Jy": "yaw moment of inertia (body and yoke) excluding the m*l_cm^2*cos^2(theta) term",
    "m": "moving mass",
    "l_cm": "centre-of-mass offset from the pivot, along the beam",
    "g": "gravitational acceleration",
    "Dp": "pitch viscous friction",
    "Dy": "yaw viscous friction",
    "Ksp": "pitch restoring stiffness (0 in the paper's model)",
    "Kpp": "pitch torque per volt of the pitch rotor",
    "Kpy": "pitch torque per volt of the yaw rotor",
    "Kyp": "yaw torque per volt of the pitch rotor",
    "Kyy": "yaw torque per volt of the yaw rotor",
    "r_p": "thrust arm of the pitch (front) rotor",
    "r_y": "thrust arm of the yaw (tail) rotor",
    "v_max": "drive voltage limit, symmetric",
}

FIELDS: tuple[str, ...] = tuple(UNITS)
_POSITIVE = ("Jp", "Jy", "m", "g", "r_p", "r_y", "v_max")
_NON_NEGATIVE = ("l_cm", "Dp", "Dy", "Ksp")
BUILTIN = ("paper", "estimated", "quanser")


@dataclass(frozen=True)
class ParamSet:
    """Physical parameters of one AERO, in SI units and radians.

    Attributes
    ----------
    name : str
        Short name (``paper``, ``quanser``, a file stem, ...).
    Jp, Jy : float
        Pitch and yaw inertias, kg m^2 (the paper's J_p, J_y; ``a1 = Jp + m l_cm^2``).
    m : float
        Moving mass, kg.
    l_cm : float
        Centre-of-mass offset along the beam from the pivot, m.
    g : float
        Gravity, m/s^2.
    Dp, Dy : float
        Viscous friction, N m s/rad.
    Ksp : float
        Pitch stiffness, N m/rad; Quanser's model has it, the paper's does not.
    Kpp, Kpy, Kyp, Kyy : float
        Thrust torque gains at zero pitch, N m/V (Eq. (3)).
    r_p, r_y : float
        Thrust arms of the front (pitch) and tail (yaw) rotors, m. They only shape the MuJoCo model:
        at zero pitch the twin's torques equal ``K @ V`` whatever the arms are.
    v_max : float
        Drive voltage limit, V; inputs are clamped to ``[-v_max, v_max]``.
    description : str
        Where the set comes from, in a sentence.
    sources : dict
        Source of each number, by field name.
    """

    name: str
    Jp: float
    Jy: float
    m: float
    l_cm: float
    g: float
    Dp: float
    Dy: float
    Ksp: float
    Kpp: float
    Kpy: float
    Kyp: float
    Kyy: float
    r_p: float
    r_y: float
    v_max: float
    description: str = ""
    sources: dict = field(default_factory=dict, compare=False, hash=False)

    @property
    def K(self) -> np.ndarray:
        """Thrust-gain matrix of Eq. (3), rows (pitch, yaw), columns (V_p, V_y), N m/V."""
        return np.array([[self.Kpp, self.Kpy], [self.Kyp, self.Kyy]])

    @property
    def authority(self) -> np.ndarray:
        """Largest generalized torque the rotors can make on (pitch, yaw) within ±v_max, N m."""
        return self.v_max * np.abs(self.K).sum(axis=1)

    def values(self) -> dict[str, float]:
        """The numeric fields as a plain dict, in file order."""
        return {k: float(getattr(self, k)) for k in FIELDS}

    def replace(self, **changes) -> "ParamSet":
        """A copy with some fields changed; the changed fields' sources say so."""
        sources = dict(self.sources)
        for k in changes:
            if k in FIELDS:
                sources[k] = "changed from " + str(self.sources.get(k, self.name))
        out = dataclasses.replace(self, sources=sources, **changes)
        validate(out, where=f"parameter set '{self.name}'")
        return out


def validate(p: ParamSet, where: str) -> None:
    """Refuse a physically meaningless set with one sentence naming ``where`` and the field.

    Raises
    ------
    UserError
        On a non-finite value, a non-positive mass, inertia, gravity, arm or voltage limit, a
        negative friction, stiffness or offset, or a singular thrust-gain matrix.
    """
    for k in FIELDS:
        v = getattr(p, k)
        if not math.isfinite(v):
            raise UserError(f"{where}: field '{k}' is {v}, not a finite number.")
    for k in _POSITIVE:
        if getattr(p, k) <= 0:
            raise UserError(f"{where}: field '{k}' must be positive ({UNITS[k]}), got {getattr(p, k)}.")
    for k in _NON_NEGATIVE:
        if getattr(p, k) < 0:
            raise UserError(f"{where}: field '{k}' must not be negative ({UNITS[k]}), got {getattr(p, k)}.")
    det = p.Kpp * p.Kyy - p.Kpy * p.Kyp
    scale = max(abs(p.Kpp * p.Kyy), abs(p.Kpy * p.Kyp), 1e-300)
    if abs(det) <= 1e-9 * scale:
        raise UserError(
            f"{where}: the thrust-gain matrix [[Kpp, Kpy], [Kyp, Kyy]] is singular "
            f"(determinant {det:.3g}), so no voltage can be found for a torque."
        )


def from_dict(doc: dict, where: str, name: str) -> ParamSet:
    """Build and validate a set from a parsed TOML document.

    The document has a ``[values]`` table with every field of :data:`FIELDS`, optional top-level
    ``name`` and ``description`` strings, and an optional ``[sources]`` table of strings.
    """
    table(doc, where, ("name", "description", "values", "sources"), what="top-level key",
          listing="expected name, description, [values], [sources]")
    values = table(doc, where, FIELDS, key="values", required=f"with the parameters {', '.join(FIELDS)}")
    kwargs = {k: number(values, k, where, finite=False, unit=UNITS[k], hint=f"{MEANING[k]}, {UNITS[k]}",
                        path="values") for k in FIELDS}
    for key in ("name", "description"):
        text(doc, key, where)
    sources = doc.get("sources", {})
    if not isinstance(sources, dict) or any(not isinstance(s, str) for s in sources.values()):
        raise UserError(f"{where}: [sources] must be a table of strings, one per field.")
    table(doc, where, FIELDS, key="sources")
    src = {k: sources.get(k, f"user file {where}") for k in FIELDS}
    p = ParamSet(name=doc.get("name", name), description=doc.get("description", ""), sources=src, **kwargs)
    validate(p, where)
    return p


def load(name_or_path: str | Path) -> ParamSet:
    """Load a built-in set by name or a user's TOML file by path.

    Parameters
    ----------
    name_or_path : str or Path
        ``paper``, ``estimated``, ``quanser``, or a path to a ``.toml`` file.

    Raises
    ------
    UserError
        If the name is unknown, the file is missing or unreadable, or its contents are invalid.
    """
    doc, where, name = read_document(name_or_path, BUILTIN, "core/paramsets", "parameter set")
    return from_dict(doc, where=where, name=name)


def to_toml(p: ParamSet) -> str:
    """The set as TOML text that :func:`load` reads back to an equal set."""
    doc = {
        "name": p.name,
        "description": p.description,
        "values": p.values(),
        "sources": {k: str(p.sources.get(k, "")) for k in FIELDS},
    }
    return tomli_w.dumps(doc)


def save(p: ParamSet, path: str | Path) -> None:
    """Write the set to ``path`` as TOML (see :func:`to_toml`)."""
    Path(path).write_text(to_toml(p))


def describe(p: ParamSet) -> str:
    """A human-readable table of the set: name, value, unit, source."""
    lines = [f"parameter set '{p.name}': {p.description}".rstrip(": "), ""]
    w = max(len(k) for k in FIELDS)
    for k in FIELDS:
        lines.append(f"  {k:<{w}}  {getattr(p, k):>12.6g}  {UNITS[k]:<10}  {p.sources.get(k, '')}")
    a = p.authority
    lines.append("")
    lines.append(f"  actuator authority at ±{p.v_max:g} V: pitch {a[0]:.4g} N m, yaw {a[1]:.4g} N m")
    return "\n".join(lines)
