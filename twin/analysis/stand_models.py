"""The models a calibration can fit, one adapter per fidelity, each a thin view of the model's own law.

A calibration (:mod:`twin.analysis.calibrate`) simulates many rollouts at once: every experiment,
each with the parameters of the current point and of its finite-difference neighbours. An adapter
gives it, for one fidelity,

* ``state_size`` and the initial state of a log (the model's state may carry rotor speeds);
* ``step(p, x, volts, h)``: one integration step of the model's own function on a batch (``p`` holds
  arrays of shape ``(rows,)`` where parameters vary per rollout, floats elsewhere);
* ``steady(p, motor, volts)``: the steady rotor speed (or None when the model has no rotors) and
  equilibrium pitch with one motor at ``volts``;
* ``free``: the parameters a fit of the real stand frees by default, with bounds.

The laws themselves live in the model modules (:mod:`twin.core.equations` for the paper's Eqs. (1)-(2));
nothing here restates them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from twin.core import equations as analytic
from twin.core.errors import UserError
from twin.core.params import ParamSet


@dataclass(frozen=True)
class Free:
    """A fitted parameter: its name, bounds (SI) and the scale the optimizer works in."""

    name: str
    lower: float = -math.inf
    upper: float = math.inf
    scale: float = 1.0


class PaperModel:
    """Eqs. (1)-(2): thrust ``K V`` instantly, viscous friction, stiffness ``Ksp`` (fidelity ``paper``)."""

    fidelity = "paper"
    state_size = 4
    #: The stand's torque gains, frictions and stiffness; inertias and mass stay as the base set has
    #: them (the open-loop data fix only ratios of torques to inertias).
    free = (Free("Kpp", -0.05, 0.05, 1e-3), Free("Kpy", -0.05, 0.05, 1e-3), Free("Kyp", -0.05, 0.05, 1e-3),
            Free("Kyy", -0.05, 0.05, 1e-3), Free("Dp", 0.0, 1.0, 1e-2), Free("Dy", 0.0, 1.0, 1e-2),
            Free("Ksp", 0.0, 2.0, 1e-2))

    def initial_state(self, log, p) -> np.ndarray:
        return log.initial_state()

    def step(self, p, x, volts, h):
        return analytic.rk4_step(p, x, volts, 0.0, h)

    def steady(self, p, motor: str, volts):
        """(None, equilibrium pitch) with ``volts`` on one motor: ``K_pitch V = m g l cos(theta) + Ksp theta``."""
        v = np.asarray(volts, dtype=float)
        col = p.Kpp if motor == "main" else p.Kpy
        u = col * v
        th = np.zeros(np.broadcast(u, p.Ksp, p.l_cm).shape)
        mgl = p.m * p.g * p.l_cm
        for _ in range(30):   # Newton on f(th) = u - mgl cos th - Ksp th
            f = u - mgl * np.cos(th) - p.Ksp * th
            df = mgl * np.sin(th) - p.Ksp
            with np.errstate(all="ignore"):
                th = np.where(np.abs(df) > 1e-12, th - f / df, np.nan)
        return None, th


ADAPTERS = {"paper": PaperModel}


def adapter_for(p: ParamSet):
    """The adapter of the set's fidelity.

    Raises
    ------
    UserError
        If no calibration adapter knows the fidelity.
    """
    fid = str(getattr(p, "fidelity", "paper"))
    if fid not in ADAPTERS:
        raise UserError(f"parameter set '{p.name}' has fidelity '{fid}', which the calibration cannot fit "
                        f"(it knows {', '.join(ADAPTERS)}).")
    return ADAPTERS[fid]()
