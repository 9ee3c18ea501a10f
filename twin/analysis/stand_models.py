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

The laws themselves live in the model modules (:mod:`twin.core.equations` for the paper's Eqs. (1)-(2),
:mod:`twin.core.rotor_equations` for the stand model);
nothing here restates them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from twin.analysis.replay import initial_rotor_speeds
from twin.core import equations as analytic
from twin.core import rotor_equations
from twin.core.errors import UserError
from twin.core.params import ParamSet


@dataclass(frozen=True)
class Free:
    """A fitted parameter: its name, bounds (SI) and the scale the optimizer works in."""

    name: str
    lower: float = -math.inf
    upper: float = math.inf
    scale: float = 1.0


class BatchParams:
    """The base set's fields as floats, the free ones as arrays (one value per rollout): what the
    paper model's functions read."""

    def __init__(self, base: ParamSet, names, values: np.ndarray):
        for k, v in base.values().items():
            setattr(self, k, v)
        for i, k in enumerate(names):
            setattr(self, k, values[..., i])
        self.name = base.name


class PaperModel:
    """Eqs. (1)-(2): thrust ``K V`` instantly, viscous friction, stiffness ``Ksp`` (fidelity ``ideal``)."""

    fidelity = "ideal"
    state_size = 4

    def batch(self, base: ParamSet, names, values: np.ndarray):
        """The model's parameters with ``names`` set to ``values[..., i]`` (arrays broadcast per rollout)."""
        return BatchParams(base, names, values)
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


def stand_name(flat: str) -> str:
    """A flat parameter name (``Cy``, ``main.kf_fwd``) as :class:`twin.core.rotor_equations.StandModel` spells it."""
    if "." not in flat:
        return flat
    which, f = flat.split(".", 1)
    return f"{'k' if f == 'k_m' else f}_{'m' if which == 'main' else 't'}"


class RotorModel:
    """The stand model of :mod:`twin.core.rotor_equations` (fidelity ``rotor``): rotor speeds in the state."""

    fidelity = "rotor"
    state_size = 6
    #: What the real stand's experiments fix: gravity's lever (with Jp, the pitch period), dry and viscous
    #: friction of both axes, each rotor's thrust and drag coefficients, viscous and dry friction and spin
    #: inertia (its lag). Held: the motor constants (the AERO 2 manual), the arms, the body inertias and
    #: mass (the data fix only ratios of torques to them), the tail's reverse coefficients (its voltage is
    #: seldom negative in the data).
    free = (Free("h_cm", 1e-4, 0.05, 1e-3), Free("Cp", 0.0, 0.05, 1e-3), Free("Cy", 0.0, 0.05, 1e-3),
            Free("Dp", 0.0, 0.1, 1e-3), Free("Dy", 0.0, 0.1, 1e-3),
            Free("main.kf_fwd", 0.0, 1e-4, 1e-6), Free("main.kf_rev", 0.0, 1e-4, 1e-6),
            Free("main.kd_fwd", 0.0, 1e-5, 1e-7), Free("main.b", 0.0, 1e-3, 1e-5), Free("main.c", 0.0, 0.01, 1e-3),
            Free("main.J", 1e-6, 1e-3, 1e-5),
            Free("tail.kf_fwd", 0.0, 1e-4, 1e-6), Free("tail.kd_fwd", 0.0, 1e-5, 1e-7),
            Free("tail.b", 0.0, 1e-3, 1e-5), Free("tail.c", 0.0, 0.01, 1e-3), Free("tail.J", 1e-6, 1e-3, 1e-5))

    def __init__(self, effects=None):
        self.eq = rotor_equations
        self.effects = effects or rotor_equations.ALL_ON

    def batch(self, base: ParamSet, names, values: np.ndarray):
        import dataclasses
        M = self.eq.StandModel.of(base)
        return dataclasses.replace(M, **{stand_name(k): values[..., i] for i, k in enumerate(names)})

    def initial_state(self, log, p) -> np.ndarray:
        return np.concatenate([log.initial_state(), initial_rotor_speeds(log, p)])

    def step(self, M, x, volts, h):
        return self.eq.rk4_step(M, x, volts, 0.0, h, self.effects)

    def steady(self, M, motor: str, volts):
        """Steady speed of the driven rotor and the pitch where the model's pitch acceleration vanishes.

        The pitch balance is the model's own (``derivative`` at rest with the rotors at their steady
        speeds, the other rotor stopped), found by bisection on [-1.5, 1.5] rad.
        """
        v = np.asarray(volts, dtype=float)
        w = self.eq.steady_speed(M, v, motor, self.effects)
        shape = np.broadcast(w, np.asarray(M.h_cm)).shape
        w = np.broadcast_to(w, shape)
        zero = np.zeros(shape)
        wm, wt = (w, zero) if motor == "main" else (zero, w)
        vm, vt = (np.broadcast_to(v, shape), zero) if motor == "main" else (zero, np.broadcast_to(v, shape))
        volts2 = np.stack([vm, vt], axis=-1)
        lo, hi = np.full(shape, -1.5), np.full(shape, 1.5)

        def thdd(th):
            x = np.stack([th, zero, zero, zero, wm, wt], axis=-1)
            return self.eq.derivative(M, x, volts2, 0.0, self.effects)[..., 2]

        f_lo = thdd(lo)
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            f = thdd(mid)
            same = np.sign(f) == np.sign(f_lo)
            lo, f_lo = np.where(same, mid, lo), np.where(same, f, f_lo)
            hi = np.where(same, hi, mid)
        return w, 0.5 * (lo + hi)


ADAPTERS = {"ideal": PaperModel, "rotor": RotorModel}


def adapter_for(p: ParamSet):
    """The adapter of the set's fidelity.

    Raises
    ------
    UserError
        If no calibration adapter knows the fidelity.
    """
    fid = p.fidelity
    if fid not in ADAPTERS:
        raise UserError(f"parameter set '{p.name}' has fidelity '{fid}', which the calibration cannot fit "
                        f"(it knows {', '.join(ADAPTERS)}).")
    return ADAPTERS[fid]()
