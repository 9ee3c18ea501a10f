"""Varied numbers of a parameter set: the ``NAME=P%`` syntax, reproducible uniform draws, validated sets.

``NAME=P%`` draws ``NAME`` uniformly in ``[1 - P/100, 1 + P/100]`` times its nominal value, independently
of the others (:class:`Variation`). The sweep (:mod:`twin.analysis.sweep_draws`, which adds the
scenario's and the controllers' fields and draws from a calibration) and the Gym environments'
domain randomization (``vary=``) both draw through this module, so that an episode's parameters are
drawn exactly as a sweep's.

Draws are reproducible per index: draw ``i`` is made from the generator of its block of :data:`BLOCK`
draws, ``numpy.random.default_rng([seed, stream, i // BLOCK])``, column after column within the block
(:func:`blocks`). A chunk of draws ``[a, b)`` is then the same whatever the chunks around it.
"""

from __future__ import annotations

import dataclasses
import math
import re
from dataclasses import dataclass
from typing import Callable

import numpy as np

from twin.core.errors import UserError
from twin.core.params import FLAT_UNITS as UNITS
from twin.core.params import ParamSet

VARY_PATTERN = re.compile(
    r"^\s*([A-Za-z_][A-Za-z0-9_]*(?:\.[A-Za-z_][A-Za-z0-9_]*)*(?:\[\d+\])?)\s*=\s*([^%\s]+)\s*%\s*$")
#: Draws per block of the generators: draw ``i`` comes from block ``i // BLOCK``.
BLOCK = 1024
#: The generators' streams: the uniform columns of ``NAME=P%``, the Gaussian ones of a calibration.
UNIFORM_STREAM, NORMAL_STREAM = 0, 1


@dataclass(frozen=True)
class Variation:
    """One varied number: ``name`` drawn uniformly within ``±fraction`` of its nominal value.

    Attributes
    ----------
    name : str
        A field of :class:`twin.core.params.ParamSet` (``Jp``; ``main.R`` on a rotor-fidelity set); a
        sweep also varies the scenario's and the controllers' numbers
        (:func:`twin.analysis.sweep_draws.is_scenario_field`).
    fraction : float
        Relative half-width, in (0, 1): ``0.2`` for ``20%``.
    """

    name: str
    fraction: float


def known_parameters() -> str:
    """The parameter-set numbers ``NAME=P%`` takes, in words (for a refusal)."""
    return (f"a parameter of the set ({', '.join(k for k in UNITS if '.' not in k)}, and for a rotor-fidelity "
            f"set main.R ... tail.kd_rev)")


def parse_vary(text: str, other: Callable[[str], bool] | None = None, known: str | None = None) -> Variation:
    """``"Jp=20%"`` -> ``Variation("Jp", 0.2)``.

    Parameters
    ----------
    text : str
        ``NAME=PERCENT%``.
    other : callable, optional
        ``other(name)`` is True for a name the caller varies besides the parameter set's numbers
        (a sweep's scenario and controller fields).
    known : str, optional
        What can be varied, in words, for the refusal of an unknown name (default: the set's numbers).

    Raises
    ------
    UserError
        For a malformed option, an unknown name (the sentence lists what can be varied) or a
        percentage outside (0, 100).
    """
    m = VARY_PATTERN.match(text)
    if not m:
        example = " or --vary pid.omega=20%" if other is not None else ""
        raise UserError(f"--vary '{text}' must be NAME=PERCENT%, e.g. --vary Jp=20%{example}.")
    name, pct = m.group(1), m.group(2)
    if name not in UNITS and not (other is not None and other(name)):
        what = "a parameter nor a controller's or the scenario's field" if other is not None else "a parameter"
        raise UserError(f"--vary '{text}': '{name}' is not {what} (known: {known or known_parameters()}).")
    try:
        value = float(pct)
    except ValueError:
        raise UserError(f"--vary '{text}': '{pct}' is not a number of percent.") from None
    if not (math.isfinite(value) and 0.0 < value < 100.0):
        raise UserError(f"--vary '{text}': the percentage must be above 0 and below 100, got {pct}.")
    return Variation(name, value / 100.0)


def set_nominal(v: Variation, nominal: ParamSet) -> float:
    """The nominal value (SI) of the parameter-set number ``v`` varies.

    Raises
    ------
    UserError
        For a number the set does not have (a rotor number on a paper-fidelity set).
    """
    if v.name not in nominal.flat_values():
        raise UserError(f"--vary {v.name}: the '{nominal.name}' set has no such number (it is of "
                        f"{nominal.fidelity} fidelity).")
    return nominal.flat_values()[v.name]


def blocks(seed: int, stream: int, start: int, n: int, width: int, gen) -> np.ndarray:
    """Rows ``start`` ... ``start + n - 1`` of the ``(., width)`` numbers ``gen(rng, (width, BLOCK))`` makes per block."""
    out = np.empty((n, width))
    if n == 0 or width == 0:
        return out
    for b in range(start // BLOCK, (start + n - 1) // BLOCK + 1):
        block = gen(np.random.default_rng([int(seed), stream, b]), (width, BLOCK)).T     # column after column
        lo, hi = max(start, b * BLOCK), min(start + n, (b + 1) * BLOCK)
        out[lo - start:hi - start] = block[lo - b * BLOCK:hi - b * BLOCK]
    return out


def draw_values(nominal: ParamSet, variations: list, n: int, seed: int, start: int = 0,
                nominal_of: Callable[[Variation], tuple[float, str] | None] | None = None,
                also: tuple = (), also_by: str = "") -> np.ndarray:
    """The drawn values of draws ``start`` ... ``start + n - 1``, shape ``(n, len(variations))``.

    Column ``j`` is ``nominal_j * (1 + f_j * u)`` with ``u`` uniform on [-1, 1] from the uniform stream
    (:func:`blocks`); each draw's numbers depend on ``seed`` and its index only.

    Parameters
    ----------
    nominal : ParamSet
        The set whose numbers are varied (:func:`set_nominal`).
    nominal_of : callable, optional
        ``nominal_of(v)``: ``(value, where)`` for a number the caller resolves itself (a sweep's
        scenario fields, in the scenario file's units), or None for a parameter-set number.
    also, also_by : tuple of str, str
        Names other columns draw (by ``also_by``, for the sentence): a variation naming one is a repeat.

    Raises
    ------
    UserError
        For a number whose nominal value is 0 (a percentage of it varies nothing), a repeat, or one
        the set does not have.
    """
    names = [v.name for v in variations] + list(also)
    nominals = []
    for v in variations:
        if names.count(v.name) > 1:
            extra = f" (and {also_by} draws it)" if v.name in also else ""
            raise UserError(f"--vary names '{v.name}' more than once{extra}.")
        resolved = nominal_of(v) if nominal_of is not None else None
        x, where = resolved if resolved is not None else (set_nominal(v, nominal), f"the '{nominal.name}' set")
        if x == 0.0:
            raise UserError(f"--vary {v.name}: its nominal value in {where} is 0, "
                            f"so a percentage of it varies nothing.")
        nominals.append(x)
    u = blocks(seed, UNIFORM_STREAM, start, n, len(variations), lambda rng, shape: rng.uniform(-1.0, 1.0, shape))
    return np.asarray(nominals) * (1.0 + np.asarray([v.fraction for v in variations]) * u)


def draw_sets(nominal: ParamSet, variations: list, values: np.ndarray, indices=None,
              skip: Callable[[str], bool] | None = None) -> list[ParamSet]:
    """One validated :class:`ParamSet` per row of ``values`` (named ``<nominal>-draw<i>``; the nominal set
    itself where no parameter of the set is varied).

    Parameters
    ----------
    variations : list
        The columns of ``values`` (objects with a ``name``: :class:`Variation`, a calibration's normals).
    indices : sequence of int, optional
        The draws' numbers (default ``0 ... len(values) - 1``).
    skip : callable, optional
        ``skip(name)`` is True for a column that is not the set's (a sweep's scenario fields).

    Raises
    ------
    UserError
        If a draw is not a valid set (:func:`twin.core.params.validate`, inertias included, which the
        MuJoCo plant's rigid beam needs too).
    """
    sets = []
    own = [j for j, v in enumerate(variations) if skip is None or not skip(v.name)]
    for i, row in zip(range(len(values)) if indices is None else indices, values):
        if not own:
            sets.append(nominal)
            continue
        changes = {variations[j].name: float(row[j]) for j in own}
        try:
            p = nominal.replace_flat(changes)
        except UserError as exc:
            raise UserError(f"draw {i} ({', '.join(f'{k}={x:.6g}' for k, x in changes.items())}) is not a valid "
                            f"parameter set: {exc}") from None
        sets.append(dataclasses.replace(p, name=f"{nominal.name}-draw{i}"))
    return sets
