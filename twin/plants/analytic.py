"""The paper's analytic model (:mod:`twin.core.equations`) as a Plant: Eqs. (1)-(2) integrated by RK4."""

from __future__ import annotations

import numpy as np

from twin.core.equations import accel_lanes, rk4_lanes, torques
from twin.plants.base import SimulatedPlant


class AnalyticPlant(SimulatedPlant):
    """Eqs. (1)-(2) integrated by RK4, behind the Plant interface.

    Parameters are those of :class:`twin.plants.base.SimulatedPlant`.
    """

    name = "analytic"

    def _set_state(self, x0):
        self._x = np.array(x0, dtype=float)

    def _advance(self, volts, tau, n_steps):
        # Integrated as four floats (twin.core.lanes.FLOATS): numpy's overhead on a 4-vector would
        # cost several times the arithmetic.
        p, dt = self.params, self.physics_dt
        up, uy = torques(p, *volts.tolist(), *tau.tolist())
        x = tuple(self._x.tolist())
        for _ in range(n_steps):
            x = rk4_lanes(p, x, up, uy, dt)
        self._x = np.array(x)

    def _import_x(self, x):
        self._x = x.copy()

    def _pitch(self):
        return float(self._x[0])

    def _state(self):
        return self._x.copy()

    def _accel(self):
        th, _, thd, psd = self._x.tolist()
        up, uy = torques(self.params, *self._volts.tolist(), *self._tau.tolist())
        return np.array(accel_lanes(self.params, th, thd, psd, up, uy))
