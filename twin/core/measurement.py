"""What a plant returns each control period: :class:`Measurement` (the seam between plant and controller)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(slots=True)
class Measurement:
    """One sample of the helicopter, at the end of a control period.

    Attributes
    ----------
    t : float
        Time, s (simulation time, or seconds since the run began on hardware).
    angles : ndarray, shape (2,)
        Measured (theta, psi), rad: what the sensors give, not necessarily the truth.
    rates : ndarray, shape (2,)
        Measured (theta_dot, psi_dot), rad/s.
    state : ndarray, shape (4,), or None
        True (theta, psi, theta_dot, psi_dot) where the plant knows it.
    volts : ndarray, shape (2,), or None
        Voltages applied over the last period (after clamping and rotor lag), V.
    accel : ndarray, shape (2,), or None
        True angular acceleration, rad/s^2, where the plant knows it.
    disturbance : ndarray, shape (2,), or None
        Generalized disturbance torque applied over the last period, N m, where known.
    rotor_speeds : ndarray, shape (2,), or None
        True (main, tail) rotor shaft speeds relative to the beam, rad/s, on a plant that has rotor
        dynamics (a rotor-fidelity parameter set); None elsewhere.
    """

    t: float
    angles: np.ndarray
    rates: np.ndarray
    state: np.ndarray | None = None
    volts: np.ndarray | None = None
    accel: np.ndarray | None = None
    disturbance: np.ndarray | None = None
    rotor_speeds: np.ndarray | None = None
