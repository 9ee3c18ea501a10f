"""The draws of a sweep: what ``--vary`` and ``--from-calibration`` name, and the numbers of each draw.

``--vary NAME=P%`` draws ``NAME`` uniformly in ``[1 - P/100, 1 + P/100]`` times its nominal value,
independently of the others (:class:`Variation`); ``--from-calibration FILE`` draws the parameters a
calibration fitted from a multivariate Gaussian with the fit's covariance, clipped to physical values
(:class:`CalibrationPrior`). Both together: the columns of ``--vary`` first, then the calibration's.

The parameter-set part (the syntax, the uniform draws, validated sets) is :mod:`twin.core.variation`,
which the Gym environments share. Draws are reproducible per index: draw ``i`` is made from the
generator of its block of :data:`~twin.core.variation.BLOCK` draws,
``numpy.random.default_rng([seed, stream, i // BLOCK])`` (one stream for the uniform columns, another
for the Gaussian ones), column after column within the block. A chunk of draws ``[a, b)`` is then the same whatever the chunks around it, the executor, the
number of workers, and whether the sweep ran at once or was resumed (:func:`draw_values` with ``start``).
"""

from __future__ import annotations

import copy
import math
import re
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np
import tomli_w

from controllers.registry import CONTROLLERS
from controllers.registry import NAMES as CONTROLLER_NAMES
from twin.core import params as paramsets
from twin.core import variation
from twin.core.errors import UserError
from twin.core.params import FLAT_UNITS as UNITS
from twin.core.params import ParamSet
from twin.core.variation import NORMAL_STREAM, Variation, blocks
from twin.sim.scenarios import Scenario, from_dict, to_dict

#: Scenario tables whose numbers ``--vary`` draws (besides the registered controllers' tables, by name).
SCENARIO_TABLES = ("reference", "initial_state", "disturbance")
#: The per-axis sub-tables a field named without one (``learning.alpha_1``) stands for, both.
AXES = ("pitch", "yaw")
#: The ``unit`` a summary gives a varied scenario or controller field: the scenario file's own.
SCENARIO_UNIT = "as in the scenario file"
#: 1.96: the half-width of a 95 % interval in standard deviations.
Z95 = 1.959963984540054
#: Numbers a parameter set must have positive (twin.core.params.validate): a draw below is clipped to
#: :data:`POSITIVE_FLOOR` times its calibrated value.
POSITIVE = ("Jp", "Jy", "m", "g", "r_p", "r_y", "v_max",
            *(f"{w}.{k}" for w in ("main", "tail") for k in ("R", "k_m", "i_max", "J")))
#: Numbers a parameter set must not have negative (frictions, stiffness, offsets, rotor drag): clipped at 0.
NON_NEGATIVE = ("l_cm", "Dp", "Dy", "Ksp", "h_cm", "Cp", "Cy",
                *(f"{w}.{k}" for w in ("main", "tail") for k in ("L", "b", "c", "kf_fwd", "kf_rev", "kd_fwd",
                                                                  "kd_rev")))
POSITIVE_FLOOR = 1e-3
#: The prefix of the lines of a calibrated set's file that hold the fit's covariance (TOML in comments:
#: a parameter set's file holds numbers and sources only), written by :func:`uncertainty_comment`.
UNCERTAINTY_PREFIX = "#@ "
_INTERVAL = re.compile(r"95 % interval \[([^,\]]+),\s*([^\]]+)\]")


def varied_tables() -> tuple[str, ...]:
    """The scenario's tables ``--vary TABLE.FIELD`` reaches: the controllers' and :data:`SCENARIO_TABLES`."""
    return (*CONTROLLER_NAMES, *SCENARIO_TABLES)


def is_scenario_field(name: str) -> bool:
    """True when ``name`` is a scenario's or a controller's field (``pid.omega``), not a parameter-set number."""
    return name.split(".", 1)[0].split("[", 1)[0] in varied_tables() and name not in UNITS


def varies(v: Variation) -> str:
    """``parameter set``, ``controller`` or ``scenario``: what the number ``v`` draws belongs to."""
    if not is_scenario_field(v.name):
        return "parameter set"
    return "scenario" if v.name.split(".", 1)[0] in SCENARIO_TABLES else "controller"


def _known() -> str:
    """What ``--vary`` takes, in words (for a refusal)."""
    return (f"{variation.known_parameters()}, a controller's field as CONTROLLER.FIELD ({', '.join(CONTROLLER_NAMES)}: "
            f"e.g. pid.omega, pid.omega[0], learning.alpha_1, learning.pitch.alpha_1) or a scenario field as "
            f"{', '.join(t + '.FIELD' for t in SCENARIO_TABLES)} (e.g. reference.amplitude_deg)")


def parse_vary(text: str) -> Variation:
    """``"Jp=20%"`` -> ``Variation("Jp", 0.2)``; ``"pid.omega=20%"`` -> ``Variation("pid.omega", 0.2)``.

    :func:`twin.core.variation.parse_vary` with the scenario's and the controllers' fields; a scenario
    field is resolved against the scenario by :func:`expand_variations`.

    Raises
    ------
    UserError
        For a malformed option, an unknown name (the sentence lists what can be varied) or a
        percentage outside (0, 100).
    """
    return variation.parse_vary(text, other=is_scenario_field, known=_known())


# -- the scenario's numbers, by the names its file gives them --------------------------------------------
def _numbers(doc, prefix: str) -> dict:
    """Every number (not a flag) of a scenario table, by path: ``a.b`` for a field, ``a.b[i]`` for a list's."""
    out = {}
    for key, v in doc.items():
        path = f"{prefix}.{key}"
        if isinstance(v, dict):
            out.update(_numbers(v, path))
        elif isinstance(v, list):
            out.update({f"{path}[{i}]": float(x) for i, x in enumerate(v)
                        if isinstance(x, (int, float)) and not isinstance(x, bool)})
        elif isinstance(v, (int, float)) and not isinstance(v, bool):
            out[path] = float(v)
    return out


def scenario_numbers(sc: Scenario, table: str) -> dict:
    """The numbers of the scenario's table ``table`` (one of :func:`varied_tables`), by path, as its file has them."""
    doc = to_dict(sc).get(table)
    if doc is None:                       # a controller table the file leaves out: its configuration's
        doc = sc.config_for(table).to_dict()
    return _numbers(doc, table)


def expand_variations(variations: list[Variation], sc: Scenario, controller: str) -> list[Variation]:
    """Resolve each scenario or controller variation to the numbers it draws (parameters pass through).

    ``TABLE.FIELD`` naming a number draws it; naming a list (``pid.omega``) draws each element
    (``pid.omega[0]``, ``pid.omega[1]``); naming a field of both per-axis sub-tables
    (``learning.alpha_1``, ``reference.amplitude_deg``) draws it on each axis (``learning.pitch.alpha_1``,
    ``learning.yaw.alpha_1``). Each drawn number is independent of the others, with the same percentage.

    Raises
    ------
    UserError
        For a controller's table the sweep's controller does not read, or a field the scenario's
        table does not have (listing the numbers it has).
    """
    out = []
    for v in variations:
        if not is_scenario_field(v.name):
            out.append(v)
            continue
        table = v.name.split(".", 1)[0].split("[", 1)[0]
        if table not in SCENARIO_TABLES and table != controller:
            raise UserError(f"--vary {v.name}: the sweep runs the {controller} controller, which does not read the "
                            f"[{table}] table; vary {controller}.FIELD, or sweep --controller {table}.")
        numbers = scenario_numbers(sc, table)
        field = v.name.split(".", 1)[1] if "." in v.name else ""
        if v.name in numbers:
            names = [v.name]
        elif f"{v.name}[0]" in numbers:
            names = [k for k in numbers if re.fullmatch(re.escape(v.name) + r"\[\d+\]", k)]
        elif field and all(f"{table}.{ax}.{field}" in numbers for ax in AXES):
            names = [f"{table}.{ax}.{field}" for ax in AXES]
        else:
            have = sorted({re.sub(r"\[\d+\]$", "", k) for k in numbers} | set(numbers))
            raise UserError(f"--vary {v.name}: scenario '{sc.name}' has no number {v.name} (its [{table}] numbers: "
                            f"{', '.join(have) or 'none'}).")
        out.extend(Variation(name, v.fraction) for name in names)
    return out


def _scenario_nominal(v: Variation, sc: Scenario | None) -> tuple[float, str] | None:
    """``(value, where)`` of a scenario or controller field as the scenario's file has it; None for a set's number."""
    if not is_scenario_field(v.name):
        return None
    if sc is None:
        raise UserError(f"--vary {v.name}: '{v.name}' is a controller's or the scenario's field; only the "
                        f"parameter set's numbers can be varied here.")
    numbers = scenario_numbers(sc, v.name.split(".", 1)[0])
    if v.name not in numbers:
        raise UserError(f"--vary {v.name}: scenario '{sc.name}' has no number {v.name} (its numbers there: "
                        f"{', '.join(numbers) or 'none'}).")
    return numbers[v.name], f"scenario '{sc.name}'"


def nominal_value(v: Variation, nominal: ParamSet, sc: Scenario | None = None) -> float:
    """The nominal value of ``v``'s number: the parameter set's (SI), or the scenario's as its file has it.

    Raises
    ------
    UserError
        For a number the set (or the scenario) does not have.
    """
    resolved = _scenario_nominal(v, sc)
    return variation.set_nominal(v, nominal) if resolved is None else resolved[0]


def unit_of(v: Variation) -> str:
    """The unit of ``v``'s drawn values: the parameter's SI unit, or the scenario file's (:data:`SCENARIO_UNIT`)."""
    return SCENARIO_UNIT if is_scenario_field(v.name) else UNITS[v.name]


def draw_values(nominal: ParamSet, variations: list, n: int, seed: int, scenario: Scenario | None = None,
                start: int = 0, prior: "CalibrationPrior | None" = None) -> np.ndarray:
    """The drawn values of draws ``start`` ... ``start + n - 1``, shape ``(n, len(variations) + len(prior))``:
    SI units for the parameter set's numbers, the scenario file's units for its fields
    (``reference.pitch.amplitude_deg`` in degrees).

    The columns of ``variations``: :func:`twin.core.variation.draw_values`, scenario fields taken from
    ``scenario`` (their variations expanded by :func:`expand_variations`); the columns of ``prior``
    follow (:meth:`CalibrationPrior.draw`), from the Gaussian stream. Each draw's numbers depend on
    ``seed`` and its index only (the module's docstring).

    Raises
    ------
    UserError
        For a number whose nominal value is 0 (a percentage of it varies nothing), a repeat, or one
        the set or the scenario does not have.
    """
    out = variation.draw_values(nominal, variations, n, seed, start,
                                nominal_of=lambda v: _scenario_nominal(v, scenario),
                                also=tuple(prior.names) if prior is not None else (), also_by="--from-calibration")
    if prior is None:
        return out
    z = blocks(seed, NORMAL_STREAM, start, n, len(prior.names), lambda rng, shape: rng.standard_normal(shape))
    return np.hstack([out, prior.draw(z)[0]])


def draw_sets(nominal: ParamSet, variations: list, values: np.ndarray, indices=None) -> list[ParamSet]:
    """One validated :class:`ParamSet` per row of ``values``: :func:`twin.core.variation.draw_sets`, the
    scenario and controller fields left to :func:`draw_scenarios`."""
    return variation.draw_sets(nominal, variations, values, indices, skip=is_scenario_field)


def draw_scenarios(sc: Scenario, variations: list, values: np.ndarray, indices=None) -> list[Scenario] | None:
    """One validated scenario per row of ``values`` with its scenario and controller fields drawn, or None
    when the variations draw none (every draw then runs ``sc``); ``indices`` as :func:`draw_sets`'.

    Each draw's scenario is ``sc`` with the varied tables replaced by those read back
    (:func:`twin.sim.scenarios.from_dict`) from the scenario's document with the drawn numbers in it,
    so a draw is exactly the scenario file a user would write with those numbers.

    Raises
    ------
    UserError
        If a draw is not a valid scenario (naming the draw, its values and the field).
    """

    own = [j for j, v in enumerate(variations) if is_scenario_field(v.name)]
    if not own:
        return None
    tables = sorted({variations[j].name.split(".", 1)[0] for j in own})
    doc = to_dict(sc)
    for t in tables:
        doc.setdefault(t, sc.config_for(t).to_dict() if t in CONTROLLERS else {})
    out = []
    for i, row in zip(range(len(values)) if indices is None else indices, values):
        d = copy.deepcopy(doc)
        changes = {variations[j].name: float(row[j]) for j in own}
        for path, x in changes.items():
            _set(d, path, x)
        try:
            drawn = from_dict(d, where=f"draw {i}", name=sc.name)
        except UserError as exc:
            raise UserError(f"draw {i} ({', '.join(f'{k}={x:.6g}' for k, x in changes.items())}) is not a valid "
                            f"scenario: {exc}") from None
        out.append(sc.replace(**{t: drawn.config_for(t) if t in CONTROLLERS else getattr(drawn, t) for t in tables}))
    return out


def _set(doc: dict, path: str, value: float) -> None:
    """Put ``value`` at ``path`` (``a.b`` or ``a.b[i]``) of a scenario document."""
    keys = path.split(".")
    m = re.fullmatch(r"(.*)\[(\d+)\]", keys[-1])
    for k in keys[:-1]:
        doc = doc[k]
    if m:
        doc[m.group(1)][int(m.group(2))] = value
    else:
        doc[keys[-1]] = value




# -- draws from a calibration --------------------------------------------------------------------------
@dataclass(frozen=True)
class Normal:
    """One parameter of the set drawn from a calibration: a column of :class:`CalibrationPrior`.

    Attributes
    ----------
    name : str
        A number of the set (``Dp``, ``main.J``), SI units.
    mean, std : float
        The calibrated value and its standard deviation.
    floor : float or None
        The smallest value a draw keeps (0 for a friction, a small fraction of ``mean`` for an inertia,
        None for a signed number); a draw below is clipped to it.
    """

    name: str
    mean: float
    std: float
    floor: float | None

    def label(self) -> str:
        """The column as a figure's axis names it."""
        return f"{self.name} [{UNITS[self.name]}] (calibration)"


@dataclass(frozen=True, eq=False)
class CalibrationPrior:
    """The uncertainty of a calibrated set: the fitted parameters as a multivariate Gaussian.

    Attributes
    ----------
    path : str
        The set's file.
    normals : tuple of Normal
        One per fitted parameter, in the file's order: the columns it draws.
    correlation : ndarray (k, k)
        The estimates' correlation matrix (the identity where the file records none).
    origin : str
        Where the covariance comes from, in words (the summary says it).
    correlated : bool
        False when only the 95 % intervals were recorded: the draws are then independent.
    """

    path: str
    normals: tuple
    correlation: np.ndarray
    origin: str
    correlated: bool

    @property
    def names(self) -> tuple:
        """The drawn parameters, in column order."""
        return tuple(v.name for v in self.normals)

    @property
    def covariance(self) -> np.ndarray:
        """``corr * outer(std, std)``, SI units."""
        std = np.array([v.std for v in self.normals])
        return self.correlation * np.outer(std, std)

    def draw(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Values from standard normal numbers ``z`` (n, k): ``mean + L z`` with ``L L^T`` the covariance,
        clipped at each parameter's floor; returns ``(values, clipped)``, ``clipped`` a boolean (n, k)."""
        cov = self.covariance
        w, vecs = np.linalg.eigh(cov)                 # a square root that a singular covariance has too
        root = vecs * np.sqrt(np.clip(w, 0.0, None))
        x = np.array([v.mean for v in self.normals]) + z @ root.T
        floors = np.array([-np.inf if v.floor is None else v.floor for v in self.normals])
        clipped = x < floors
        return np.where(clipped, floors, x), clipped

    def to_json(self) -> dict:
        """The ``from_calibration`` entry of ``summary.json`` (without the drawn ranges)."""
        return {"file": self.path, "origin": self.origin, "correlated": self.correlated,
                "parameters": {v.name: {"distribution": "normal", "mean": v.mean, "std": v.std, "unit": UNITS[v.name],
                                        "clipped_below": v.floor} for v in self.normals},
                "correlation": [[float(x) for x in row] for row in self.correlation]}


def _floor(name: str, mean: float) -> float | None:
    if name in POSITIVE:
        return POSITIVE_FLOOR * abs(mean)
    if name in NON_NEGATIVE:
        return 0.0
    return None


def uncertainty_comment(names, value, std, correlation) -> str:
    """The lines a calibrated set's file ends with: the fit's estimates, standard deviations and
    correlations as TOML behind :data:`UNCERTAINTY_PREFIX` (read back by :func:`load_calibration`)."""
    corr = [[float(x) if math.isfinite(x) else 0.0 for x in row] for row in np.asarray(correlation, dtype=float)]
    doc = {"calibration": {"names": list(names), "value": [float(x) for x in value],
                           "std": [float(x) for x in std], "correlation": corr}}
    lines = tomli_w.dumps(doc).strip().splitlines()
    return ("\n# The fitted parameters' estimates, standard deviations and correlation matrix (SI units), as "
            "'aero-twin calibrate' found them;\n# 'aero-twin sweep --from-calibration' draws from them (TOML in "
            "comments: a parameter set's file holds numbers and sources only).\n"
            + "".join(f"{UNCERTAINTY_PREFIX}{line}\n" for line in lines))


def load_calibration(path: str | Path) -> tuple[ParamSet, CalibrationPrior]:
    """A calibrated set and its uncertainty, from a file ``aero-twin calibrate`` wrote.

    The covariance is the one :func:`uncertainty_comment` recorded; a file without it (a set calibrated
    before it was recorded, e.g. the shipped ``real-aero``) gives a diagonal one from the 95 % intervals
    its sources state (sd = half-width / 1.96), the correlations then absent.

    Raises
    ------
    UserError
        If the set cannot be read, or records neither a covariance nor any 95 % interval.
    """
    p = paramsets.load(path)
    where = f"--from-calibration {path}"
    file = Path(path)
    text = file.read_text() if file.is_file() else ""
    if not text:                                     # a shipped set named by its name
        shipped = resources.files("twin").joinpath("core", "paramsets", f"{p.name}.toml")
        text = shipped.read_text() if shipped.is_file() else ""
    block = "\n".join(line[len(UNCERTAINTY_PREFIX):] for line in text.splitlines()
                      if line.startswith(UNCERTAINTY_PREFIX))
    flat = p.flat_values()
    if block:
        try:
            doc = tomllib.loads(block)["calibration"]
            names, std = list(doc["names"]), [float(s) for s in doc["std"]]
            corr = np.array(doc["correlation"], dtype=float).reshape(len(names), len(names))
        except (tomllib.TOMLDecodeError, KeyError, TypeError, ValueError) as exc:
            raise UserError(f"{where}: its recorded covariance ({UNCERTAINTY_PREFIX.strip()} lines) cannot be "
                            f"read ({exc}).") from None
        origin = "the covariance 'aero-twin calibrate' recorded in the file"
        correlated = True
    else:
        names, std = [], []
        for k, src in p.sources.items():
            m = _INTERVAL.search(src)
            if m and k in flat:
                lo, hi = float(m.group(1)), float(m.group(2))
                names.append(k)
                std.append((hi - lo) / (2.0 * Z95))
        if not names:
            raise UserError(f"{where}: the set '{p.name}' records neither a covariance nor a 95 % interval of any "
                            f"parameter; give a set written by 'aero-twin calibrate'.")
        corr = np.eye(len(names))
        origin = ("a diagonal covariance from the 95 % intervals in the set's sources (the file records no "
                  "covariance: the correlations are absent and the parameters drawn independently)")
        correlated = False
    unknown = [k for k in names if k not in flat]
    if unknown:
        raise UserError(f"{where}: the covariance names {unknown[0]}, which the set '{p.name}' does not have.")
    bad = [k for k, s in zip(names, std) if not (math.isfinite(s) and s >= 0)]
    if bad:
        raise UserError(f"{where}: the standard deviation of {bad[0]} is not a non-negative number.")
    normals = tuple(Normal(k, float(flat[k]), float(s), _floor(k, flat[k])) for k, s in zip(names, std))
    corr = np.where(np.isfinite(corr), corr, 0.0)
    np.fill_diagonal(corr, 1.0)
    return p, CalibrationPrior(str(path), normals, corr, origin, correlated)
