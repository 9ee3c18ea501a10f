"""Choosing a plant by name: the one place the CLI and the scenarios turn a word into a Plant."""

from __future__ import annotations

from twin.core.errors import UserError
from twin.core.params import ParamSet
from twin.plants.base import Disturbance
from twin.plants.sensors import Realism

KINDS = ("mujoco", "analytic")


def make_plant(kind: str, params: ParamSet, *, control_period: float = 1e-3, physics_dt: float | None = None,
               disturbance: Disturbance | None = None, realism: Realism | None = None):
    """A simulated plant of ``kind`` (``mujoco`` or ``analytic``) with the given true parameters.

    Raises
    ------
    UserError
        For an unknown kind or an inconsistent timing.
    """
    kw = dict(control_period=control_period, physics_dt=physics_dt, disturbance=disturbance, realism=realism)
    if kind == "analytic":
        from twin.plants.analytic import AnalyticPlant
        return AnalyticPlant(params, **kw)
    if kind == "mujoco":
        from twin.plants.mujoco_plant import MujocoPlant
        return MujocoPlant(params, **kw)
    raise UserError(f"unknown plant '{kind}' (choose from {', '.join(KINDS)}).")
