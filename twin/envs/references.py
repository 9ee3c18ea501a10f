"""The references of the environments: drawn per episode, evaluated for many helicopters at once.

Each episode's reference is a :class:`twin.core.reference.Reference` (one per-axis signal, the kind a
scenario file holds): the scenario's own (``case1``, a file), a set point drawn per episode
(``steps``) or a sine drawn per episode (``random``). :class:`ReferenceBank` evaluates ``n`` of them
at once on arrays (the vector environment's thousand helicopters each follow their own); it is the
formula of :meth:`twin.core.reference.AxisSignal.at` on arrays, checked against it in tests/test_envs.py.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from twin.core.reference import AxisSignal, Reference

#: The kinds of reference the ``scenario`` option names besides a scenario (name or file).
DRAWN = ("steps", "random")
_KIND_CODE = {"constant": 0, "sin": 1, "cos": 2}


def draw_reference(kind: str, rng: np.random.Generator, ranges: tuple[float, float],
                   omegas: tuple[float, float]) -> Reference:
    """A reference for one episode, drawn from ``rng``.

    Parameters
    ----------
    kind : {'steps', 'random'}
        ``steps``: a set point per axis, uniform in ``[-range, range]`` (the helicopter starts at
        rest, so the episode is a step to it, as the paper's Case II). ``random``: per axis
        ``A sin(w t + phi)`` with ``A`` uniform in ``[0.2, 1] range``, ``w`` uniform in ``omegas``,
        ``phi`` uniform in ``[0, 2 pi)``.
    ranges : (float, float)
        Largest |reference| of (pitch, yaw), rad.
    omegas : (float, float)
        Lowest and highest angular frequency, rad/s.
    """
    if kind == "steps":
        p, y = (rng.uniform(-r, r) for r in ranges)
        return Reference(AxisSignal("constant", offset=float(p)), AxisSignal("constant", offset=float(y)))
    axes = []
    for r in ranges:
        a = rng.uniform(0.2, 1.0) * r
        w = rng.uniform(*omegas)
        phi = rng.uniform(0.0, 2.0 * math.pi)
        axes.append(AxisSignal("sin", amplitude=float(a), omega=float(w), phase=float(phi)))
    return Reference(*axes)


class ReferenceBank:
    """``n`` references evaluated together: :meth:`at` gives ``(r, r_dot, r_ddot)``, each ``(n, 2)``.

    Parameters
    ----------
    references : sequence of Reference
    """

    def __init__(self, references: Sequence[Reference]):
        sig = [(ref.pitch, ref.yaw) for ref in references]
        self.n = len(sig)
        field = lambda name: np.array([[getattr(s, name) for s in pair] for pair in sig], dtype=float)  # noqa: E731
        kind = np.array([[_KIND_CODE[s.kind] for s in pair] for pair in sig])
        self._const = kind == 0
        self._cos = kind == 2
        self._a = np.where(self._const, 0.0, field("amplitude"))
        self._w = np.where(self._const, 0.0, field("omega"))
        self._phase = field("phase")
        self._offset = field("offset")

    def at(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Value (rad), rate (rad/s) and acceleration (rad/s^2) of every reference at ``t`` seconds."""
        arg = self._w * t + self._phase
        s, c = np.sin(arg), np.cos(arg)
        # sin: (s, c); cos: (c, -s): the wave and its derivative's shape; constants have a = w = 0.
        wave = np.where(self._cos, c, s)
        slope = np.where(self._cos, -s, c)
        a, w = self._a, self._w
        r = self._offset + a * wave
        return r, a * w * slope, -a * w * w * wave
