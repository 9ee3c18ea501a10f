"""The paper's analytic model (:mod:`twin.core.equations`) as a Plant: Eqs. (1)-(2) integrated by RK4."""

from __future__ import annotations

import math

import numpy as np

from twin.core.equations import _accel_scalar, _torques, rk4_scalar
from twin.plants.base import SimulatedPlant

class AnalyticPlant(SimulatedPlant):
    """Eqs. (1)-(2) integrated by RK4, behind the Plant interface.

    Parameters are those of :class:`twin.plants.base.SimulatedPlant`.
    """

    name = "analytic"

    def _set_state(self, x0):
        self._x = np.array(x0, dtype=float)

    def _advance(self, volts, tau, n_steps):
        # Integrated as four floats (rk4_scalar: the same bits as rk4_step on the array).
        p, dt = self.params, self.physics_dt
        up, uy = _torques(p, volts.tolist(), tau.tolist())
        x = tuple(self._x.tolist())
        for _ in range(n_steps):
            x = rk4_scalar(p, x, up, uy, dt)
        self._x = np.array(x)

    def _state(self):
        return self._x.copy()

    def _accel_to_torque(self, d):
        p = self.params
        ml2 = p.m * p.l_cm**2
        c = math.cos(float(self._x[0]))
        return np.array([(p.Jp + ml2) * d[0], (p.Jy + ml2 * c * c) * d[1]])

    def _accel(self):
        th, _, thd, psd = self._x.tolist()
        up, uy = _torques(self.params, self._volts.tolist(), self._tau.tolist())
        return np.array(_accel_scalar(self.params, th, thd, psd, up, uy))
