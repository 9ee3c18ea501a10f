"""References: what the helicopter should do, per axis, as ``at(t) -> (r, r_dot, r_ddot)``.

Angles in rad inside; scenario files and the CLI speak degrees and convert at the edge.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from twin.core.errors import UserError

KINDS = ("constant", "sin", "cos")


@dataclass(frozen=True)
class AxisSignal:
    """``offset + amplitude * wave(omega * t + phase)`` on one axis.

    Attributes
    ----------
    kind : {'constant', 'sin', 'cos'}
        ``constant`` ignores amplitude, omega and phase.
    amplitude : float
        rad.
    omega : float
        rad/s.
    phase : float
        rad.
    offset : float
        rad.
    """

    kind: str = "constant"
    amplitude: float = 0.0
    omega: float = 0.0
    phase: float = 0.0
    offset: float = 0.0

    def __post_init__(self):
        if self.kind not in KINDS:
            raise UserError(f"reference kind must be one of {', '.join(KINDS)}, got '{self.kind}'.")
        for name in ("amplitude", "omega", "phase", "offset"):
            if not math.isfinite(getattr(self, name)):
                raise UserError(f"reference field '{name}' must be a finite number, got {getattr(self, name)}.")

    def at(self, t: float) -> tuple[float, float, float]:
        """Value (rad), rate (rad/s) and acceleration (rad/s^2) at ``t`` seconds."""
        if self.kind == "constant":
            return self.offset, 0.0, 0.0
        a, w = self.amplitude, self.omega
        arg = w * t + self.phase
        s, c = math.sin(arg), math.cos(arg)
        if self.kind == "sin":
            return self.offset + a * s, a * w * c, -a * w * w * s
        return self.offset + a * c, -a * w * s, -a * w * w * c


@dataclass(frozen=True)
class Reference:
    """A reference for (pitch, yaw)."""

    pitch: AxisSignal
    yaw: AxisSignal

    def at(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(r, r_dot, r_ddot)``, each of shape (2,) in (pitch, yaw) order; rad, rad/s, rad/s^2."""
        p0, p1, p2 = self.pitch.at(t)
        y0, y1, y2 = self.yaw.at(t)
        return np.array((p0, y0)), np.array((p1, y1)), np.array((p2, y2))
