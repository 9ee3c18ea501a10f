"""The Plant interface every helicopter implements, and what they share.

A plant is anything that takes voltages for one control period and returns a :class:`Measurement`:
the analytic model (:class:`twin.plants.analytic.AnalyticPlant`), the MuJoCo twin
(:class:`twin.plants.mujoco_plant.MujocoPlant`), a remote vehicle over MAVLink, or the real stand. The closed loop
(:mod:`twin.sim.loop`) only knows this interface, which is what makes "the same controller drives the
twin or the hardware" true by construction.

:class:`SimulatedPlant` holds what the two simulated plants share, so they cannot drift apart:
voltage clamping, the disturbance, rotor lag and the sensor model. A subclass only advances its
physics.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from twin.core.errors import UserError
from twin.core.measurement import Measurement
from twin.core.params import ParamSet
from twin.plants.sensors import Realism, RotorLag, SensorModel


@runtime_checkable
class Plant(Protocol):
    """A helicopter advanced one control period at a time.

    Attributes
    ----------
    control_period : float
        Seconds advanced by each :meth:`step`.
    v_max : float
        Voltage limit, V; commands beyond it are clamped.
    """

    control_period: float
    v_max: float

    def reset(self, initial_state=None) -> Measurement:
        """Put the helicopter in ``initial_state`` (theta, psi, theta_dot, psi_dot; rad, rad/s) at t = 0."""

    def step(self, volts) -> Measurement:
        """Apply ``volts`` (V_p, V_y) for one control period and return the new measurement."""

    def close(self) -> None:
        """Release the plant; a real one leaves its outputs at 0 V."""


@dataclass(frozen=True)
class Disturbance:
    """A constant disturbance on both axes, from ``start_s`` on.

    Attributes
    ----------
    kind : {'acceleration', 'torque'}
        ``acceleration``: the lumped ``d`` of Eq. (7), rad/s^2 (the default reading of the paper's
        "0.5", see NOTES.md); the plant applies the torque ``M(q) d``. ``torque``: an external
        torque, N m, applied as is.
    pitch, yaw : float
        Magnitude on each axis, in the unit of ``kind``.
    start_s : float
        Time it switches on, s.
    """

    kind: str = "acceleration"
    pitch: float = 0.0
    yaw: float = 0.0
    start_s: float = 0.0

    def __post_init__(self):
        if self.kind not in ("acceleration", "torque"):
            raise UserError(f"disturbance kind must be 'acceleration' or 'torque', got '{self.kind}'.")
        for name in ("pitch", "yaw", "start_s"):
            if not math.isfinite(getattr(self, name)):
                raise UserError(f"disturbance field '{name}' must be a finite number, got {getattr(self, name)}.")

    @property
    def vector(self) -> np.ndarray:
        """(pitch, yaw) magnitude."""
        return np.array([self.pitch, self.yaw], dtype=float)

    @property
    def active(self) -> bool:
        """True if it is ever non-zero."""
        return self.pitch != 0.0 or self.yaw != 0.0


class DisturbanceAuthorityWarning(UserWarning):
    """A disturbance torque larger than the rotors can oppose at the voltage limit."""


def check_authority(p: ParamSet, dist: Disturbance) -> str | None:
    """A warning sentence if a torque disturbance exceeds what the rotors can oppose, else None.

    The authority on each axis is ``v_max * (|K_a1| + |K_a2|)`` N m (both rotors at the limit, with
    the best signs). An acceleration-kind disturbance is converted with the inertias at zero pitch.
    """
    if not dist.active:
        return None
    auth = p.authority
    if dist.kind == "torque":
        torque = np.abs(dist.vector)
    else:
        ml2 = p.m * p.l_cm**2
        torque = np.abs(dist.vector) * np.array([p.Jp + ml2, p.Jy + ml2])
    over = [(ax, t, a) for ax, t, a in zip(("pitch", "yaw"), torque, auth) if t > a]
    if not over:
        return None
    parts = "; ".join(f"{ax} {t:.3g} N m against an authority of {a:.3g} N m" for ax, t, a in over)
    return (f"the disturbance exceeds what the rotors can oppose at ±{p.v_max:g} V ({parts}); "
            f"the run goes ahead but cannot reject it (NOTES.md: the paper's '0.5 N m' read as a torque).")


class SimulatedPlant:
    """Shared machinery of the simulated plants: clamp, lag, disturbance, sensors, time.

    Subclasses implement :meth:`_set_state`, :meth:`_advance`, :meth:`_state`,
    :meth:`_accel_to_torque` and :meth:`_accel`.

    The true acceleration (``Measurement.accel``) is computed only while :attr:`report_accel` is
    true. It is true for a new plant, so a plant used on its own reports it as it always did;
    :func:`twin.sim.loop.run_loop` sets it from the controller's ``needs_accel`` (only the learning law
    with ``accel_source = 'true'`` reads it), since on the MuJoCo twin it costs a whole forward
    pass per step. A plant not reporting it gives ``accel = None``.

    Parameters
    ----------
    params : ParamSet
        The helicopter's true parameters.
    control_period : float
        Seconds per :meth:`step` (default 1 ms, 1 kHz).
    physics_dt : float, optional
        Integration step, s; ``control_period`` must be a whole number of them (default equal).
    disturbance : Disturbance, optional
    realism : Realism, optional
    """

    def __init__(self, params: ParamSet, control_period: float = 1e-3, physics_dt: float | None = None,
                 disturbance: Disturbance | None = None, realism: Realism | None = None):
        if not (math.isfinite(control_period) and control_period > 0):
            raise UserError(f"control period must be a positive number of seconds, got {control_period}.")
        physics_dt = control_period if physics_dt is None else physics_dt
        if not (math.isfinite(physics_dt) and physics_dt > 0):
            raise UserError(f"physics time step must be a positive number of seconds, got {physics_dt}.")
        n = control_period / physics_dt
        if abs(n - round(n)) > 1e-9 * max(1.0, n) or round(n) < 1:
            raise UserError(
                f"the control period {control_period:g} s is not a whole number of physics steps of {physics_dt:g} s."
            )
        self.params = params
        self.control_period = float(control_period)
        self.physics_dt = float(physics_dt)
        self.n_substeps = int(round(n))
        self.v_max = params.v_max
        self.disturbance = disturbance or Disturbance()
        self.realism = realism or Realism()
        msg = check_authority(params, self.disturbance)
        if msg:
            warnings.warn(msg, DisturbanceAuthorityWarning, stacklevel=2)
        self._sensors = SensorModel(self.realism, self.control_period)
        self._lag = RotorLag(self.realism.rotor_tau_s, self.physics_dt)
        self._step_index = 0
        self._volts = np.zeros(2)
        self._tau = np.zeros(2)
        #: Compute ``Measurement.accel`` (class docstring); None in the measurement while false.
        self.report_accel = True

    # -- the Plant interface -------------------------------------------------------------------
    @property
    def t(self) -> float:
        """Simulation time, s."""
        return self._step_index * self.control_period

    def reset(self, initial_state=None) -> Measurement:
        x0 = np.zeros(4) if initial_state is None else np.array(initial_state, dtype=float).reshape(4)
        if not np.all(np.isfinite(x0)):
            raise UserError(f"initial state must be four finite numbers, got {x0.tolist()}.")
        self._step_index = 0
        self._lag.reset()
        self._volts = np.zeros(2)
        self._tau = np.zeros(2)
        self._set_state(x0)
        angles, rates = self._sensors.reset(x0[:2], x0[2:])
        accel = self._accel() if self.report_accel else None
        return Measurement(0.0, angles, rates, x0.copy(), self._volts.copy(), accel, self._tau.copy())

    def step(self, volts) -> Measurement:
        # The two voltages are checked and clamped as floats: numpy's per-call overhead on 2-vectors
        # (isfinite, clip) costs microseconds a step. min/max on finite floats is exactly np.clip.
        vp, vy = np.asarray(volts, dtype=float).reshape(2).tolist()
        if not (math.isfinite(vp) and math.isfinite(vy)):
            raise ValueError(f"plant received non-finite voltages {[vp, vy]}")
        lim = self.v_max
        v = np.array((min(max(vp, -lim), lim), min(max(vy, -lim), lim)))
        t0 = self.t
        d = self.disturbance
        if d.active and t0 >= d.start_s:
            tau = d.vector if d.kind == "torque" else self._accel_to_torque(d.vector)
        else:
            tau = np.zeros(2)
        if self.realism.rotor_tau_s > 0.0:
            for _ in range(self.n_substeps):
                applied = self._lag.step(v)
                self._advance(applied, tau, 1)
            applied = applied.copy()
        else:
            applied = v
            self._advance(applied, tau, self.n_substeps)
        self._step_index += 1
        self._volts = applied
        self._tau = tau
        x = self._state()
        angles, rates = self._sensors.measure(x[:2], x[2:])
        return Measurement(self.t, angles, rates, x, applied.copy(), self._accel() if self.report_accel else None, tau)

    def close(self) -> None:
        pass

    # -- what a subclass provides --------------------------------------------------------------
    def _set_state(self, x0: np.ndarray) -> None:
        raise NotImplementedError

    def _advance(self, volts: np.ndarray, tau: np.ndarray, n_steps: int) -> None:
        """Integrate ``n_steps`` physics steps with ``volts`` (V) and ``tau`` (N m) held."""
        raise NotImplementedError

    def _state(self) -> np.ndarray:
        """True (theta, psi, theta_dot, psi_dot) now, a fresh array."""
        raise NotImplementedError

    def _accel_to_torque(self, d: np.ndarray) -> np.ndarray:
        """Generalized torque ``M(q) d`` that produces the angular acceleration ``d`` now."""
        raise NotImplementedError

    def _accel(self) -> np.ndarray | None:
        """True angular acceleration at the current state under the last inputs, rad/s^2."""
        return None
