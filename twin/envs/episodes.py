"""What changes from one episode to the next, drawn from the environment's own random generator.

The single and the vector environment draw an episode with this one function, in the same order
(the parameters first, then the reference), so sub-environment ``i`` of a vector environment seeded
with ``s`` draws what a single environment seeded with ``s + i`` draws.
"""

from __future__ import annotations

import numpy as np

from twin.core.params import ParamSet
from twin.core.reference import Reference
from twin.core.variation import draw_sets, draw_values
from twin.envs.options import EnvConfig
from twin.envs.references import draw_reference


def draw_episode(cfg: EnvConfig, rng: np.random.Generator) -> tuple[ParamSet, Reference]:
    """The true parameters and the reference of one episode.

    Parameters vary with ``cfg.vary`` exactly as ``aero-twin sweep --vary`` varies them
    (:func:`twin.core.variation.draw_values`, :func:`twin.core.variation.draw_sets`), from a seed drawn from ``rng``.
    """
    p = cfg.params
    if cfg.vary:
        values = draw_values(cfg.params, list(cfg.vary), 1, int(rng.integers(2**63 - 1)))
        p = draw_sets(cfg.params, list(cfg.vary), values)[0]
    if cfg.reference_kind == "scenario":
        ref = cfg.fixed_reference
    else:
        ref = draw_reference(cfg.reference_kind, rng, cfg.reference_range, cfg.omega_range)
    return p, ref
