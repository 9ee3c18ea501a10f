"""The compiled loop's plant step, one control period a call: a simulated plant for the vehicle.

``aero-twin vehicle`` steps its plant once per command, so the compiled loop's blocks
(:class:`~twin.sim.kernel.compiled_loop.CompiledLoop`) do not apply; but the same C does one period as well
as a thousand. :class:`CompiledPlant` wraps a reset :class:`~twin.plants.mujoco_plant.MujocoPlant`
(or an ideal :class:`~twin.plants.analytic.AnalyticPlant`) and runs each :meth:`step` as a
one-row block of the compiled loop with the open-loop "controller" (the voltages handed in as its
excitation, as ``validate``'s profiles run): the plant's own model, disturbance, rotor lag, sensors
and noise generator, in C (``closed_loop.c``'s ``plant_step``, the code ``run`` uses). Per period it
costs one ``ctypes`` call where the Python plant costs a dozen NumPy and MuJoCo calls; the
measurements are the Python plant's bit for bit (tests/test_mavlink_vehicle.py).

Between steps the wrapped plant's Python state is stale (the C state runs ahead of it); every
:meth:`reset` starts both afresh from the Python plant's reset. Its MuJoCo model and data are the
C loop's own, so what reads them (rotor speeds, a render) sees the current state.
"""

from __future__ import annotations

import ctypes

import numpy as np

from twin.core.errors import UserError
from twin.core.measurement import Measurement
from twin.core.reference import AxisSignal, Reference
from twin.sim.excitation import OpenLoopController
from twin.sim.kernel import layout
from twin.sim.kernel.build import KernelUnavailable, load
from twin.sim.kernel.compiled_loop import ROW_BASE, CompiledLoop, why_not
from twin.sim.kernel.layout import State as _State

_ZERO = Reference(AxisSignal("constant", 0.0, 0.0), AxisSignal("constant", 0.0, 0.0))
#: The run of doubles of the C ``State`` from ``x`` to ``tau``: x[4], angles, rates, accel, volts, tau.
_FIRST, _LAST = _State.x.offset, _State.tau.offset + _State.tau.size
_N = (_LAST - _FIRST) // 8


class _Volts:
    """The open-loop 'controller' whose excitation is the voltages of the step (never evaluated)."""

    name = "openloop"

    def at(self, t):  # pragma: no cover - CompiledPlant hands the voltages in itself
        raise RuntimeError("CompiledPlant passes the voltages directly")


def why_not_plant(plant) -> str | None:
    """Why the compiled loop cannot step ``plant`` (one sentence), or None if it can."""
    return why_not(plant, OpenLoopController(_Volts()), _ZERO)


class CompiledPlant:
    """``plant`` stepped by the compiled loop (module docstring); the :class:`~twin.plants.plant_base.Plant` interface.

    Parameters
    ----------
    plant : MujocoPlant or AnalyticPlant
        Accepted by :func:`why_not_plant`; owned from now on (closed by :meth:`close`).

    Raises
    ------
    twin.sim.kernel.build.KernelUnavailable
        When the compiled loop cannot be built or loaded.
    """

    #: Who steps the plant (the vehicle's record names it).
    engine = "compiled"

    def __init__(self, plant):
        reason = why_not_plant(plant)
        if reason is not None:
            raise ValueError(f"the compiled loop cannot step this plant: {reason}")
        self.inner = plant
        self._loop = None
        self._volts = np.zeros(2)
        self._noise = None

    def __getattr__(self, name):
        # everything not stepped (name, params, control_period, v_max, realism, model, ...) is the plant's
        return getattr(self.__dict__["inner"], name)

    # -- settings the vehicle changes between steps ------------------------------------------------
    @property
    def disturbance(self):
        return self.inner.disturbance

    @disturbance.setter
    def disturbance(self, d) -> None:
        """In force from the next step, as on the Python plant."""
        self.inner.disturbance = d
        if self._loop is not None:
            c = self._loop._cfg
            c.dist_kind = layout.disturbance_code(d)
            c.dist[0], c.dist[1], c.dist_start = d.pitch, d.yaw, d.start_s

    @property
    def report_accel(self) -> bool:
        return self.inner.report_accel

    @report_accel.setter
    def report_accel(self, on: bool) -> None:
        self.inner.report_accel = bool(on)
        if self._loop is not None:
            self._loop._cfg.report_accel = int(bool(on))

    # -- the Plant interface -------------------------------------------------------------------------
    def reset(self, initial_state=None) -> Measurement:
        m = self.inner.reset(initial_state)
        loop = CompiledLoop(self.inner, OpenLoopController(_Volts()), _ZERO, m, ROW_BASE + 2)
        self._loop = loop
        self._lib = loop._lib
        self._cfg_ref = ctypes.byref(loop._cfg)
        self._state_ref = ctypes.byref(loop._state)
        self._status_ref = ctypes.byref(loop._status)
        self._rows = np.zeros((1, ROW_BASE + 2))
        self._rows_ptr = self._rows.ctypes.data
        self._volts = np.zeros(2)
        self._volts_ptr = self._volts.ctypes.data
        self._view = np.frombuffer(loop._state, dtype=np.float64, count=_N, offset=_FIRST)
        self._noise = bool(loop._cfg.noise)
        self._dt = self.inner.control_period
        return m

    def step(self, volts) -> Measurement:
        loop = self._loop
        if loop is None:
            raise RuntimeError("CompiledPlant.step called before reset")
        v = self._volts
        v[0], v[1] = volts[0], volts[1]
        noise_ptr = None
        if self._noise:
            noise = np.ascontiguousarray(self.inner.sensors.noise(1))   # the plant's own generator, as run draws
            noise_ptr = noise.ctypes.data
        done = self._lib.aero_run(self._cfg_ref, self._state_ref, 1, self._rows_ptr, ROW_BASE + 2, noise_ptr,
                                  self._volts_ptr, self._status_ref)
        if done != 1:
            raise loop.failure()
        s = self._view.copy()          # x[0:4] angles[4:6] rates[6:8] accel[8:10] volts[10:12] tau[12:14]
        accel = s[8:10] if loop._cfg.report_accel else None
        return Measurement(loop._state.k * self._dt, s[4:6], s[6:8], s[0:4], s[10:12], accel, s[12:14],
                           self.inner._rotor_speeds())

    def close(self) -> None:
        self._loop = None
        self.inner.close()


def compiled_or_python(plant, engine: str = "auto"):
    """``plant`` stepped by the compiled loop where it can be (``engine`` 'auto'), must be ('compiled'),
    or as it is ('python'); returns the plant to step (a :class:`CompiledPlant` or ``plant`` itself).

    Raises
    ------
    twin.core.errors.UserError
        ``engine='compiled'`` for a plant the compiled loop cannot step, or without a compiled loop.
    """
    if engine == "python":
        return plant
    reason = why_not_plant(plant)
    if reason is None:
        try:
            load()
            return CompiledPlant(plant)
        except KernelUnavailable as exc:
            reason = f"the compiled loop is unavailable ({exc})"
    if engine == "compiled":
        raise UserError(f"--engine compiled: {reason}.")
    return plant
