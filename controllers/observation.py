"""What a learned policy sees: the observation vector, built in one place for training and for flying.

The Gymnasium environments (:mod:`twin.envs`) and the policy controller (:mod:`controllers.policy`)
both build their observations with :class:`Observer`, so a policy trained on the twin sees, on the
stand, the same numbers in the same order computed by the same code. Everything is what a controller
may know: the measured angles and rates, the reference and its two derivatives, the tracking errors
and their integral. The true state is appended only when asked for (a simulated plant knows it, the
stand does not).

Layout (:data:`NAMES`, SI units, radians; ``err = reference - measured``)::

    theta, psi, theta_dot, psi_dot                      measured angles (rad) and rates (rad/s)
    ref_theta, ref_psi, ref_theta_dot, ref_psi_dot,     reference (rad, rad/s, rad/s^2)
    ref_theta_ddot, ref_psi_ddot
    err_theta, err_psi, err_theta_dot, err_psi_dot      errors of angle and rate
    int_err_theta, int_err_psi                          integral of the angle error, rad s, clipped
    [true_theta, true_psi, true_theta_dot, true_psi_dot]   only with ``true_state=True``

The error integral is the one memory a feed-forward policy needs to reject a constant disturbance
(what the learning law's ``d_hat`` does); it is a rectangle sum at the policy's own period,
``I_k = clip(I_(k-1) + T * err_k, -limit, limit)``, reset with the episode.
"""

from __future__ import annotations

import numpy as np

NAMES = ("theta", "psi", "theta_dot", "psi_dot",
         "ref_theta", "ref_psi", "ref_theta_dot", "ref_psi_dot", "ref_theta_ddot", "ref_psi_ddot",
         "err_theta", "err_psi", "err_theta_dot", "err_psi_dot", "int_err_theta", "int_err_psi")
TRUE_STATE_NAMES = ("true_theta", "true_psi", "true_theta_dot", "true_psi_dot")
#: Default clip of the error integral, rad s (a 10-degree error held for 5.7 s).
INTEGRAL_LIMIT = 1.0


def names(true_state: bool = False) -> tuple[str, ...]:
    """The observation's entries in order."""
    return NAMES + (TRUE_STATE_NAMES if true_state else ())


class Observer:
    """Builds observations of ``n`` helicopters at once (``n = 1`` for a single one).

    Parameters
    ----------
    period : float
        Seconds between two observations (the policy's control period): the integral's step.
    n : int
        How many helicopters; every array has this leading axis.
    true_state : bool
        Append the true state (theta, psi, theta_dot, psi_dot).
    integral_limit : float
        Clip of the error integral, rad s.
    """

    def __init__(self, period: float, n: int = 1, true_state: bool = False, integral_limit: float = INTEGRAL_LIMIT):
        if not (np.isfinite(period) and period > 0):
            raise ValueError(f"the observer's period must be a positive number of seconds, got {period}")
        self.period = float(period)
        self.n = int(n)
        self.true_state = bool(true_state)
        self.integral_limit = float(integral_limit)
        self.size = len(names(self.true_state))
        self.reset()

    def reset(self, rows=None) -> None:
        """Forget the error integral (of all helicopters, or of the boolean ``rows``)."""
        if rows is None:
            self.integral = np.zeros((self.n, 2))
        else:
            self.integral[rows] = 0.0

    def observe(self, angles, rates, reference, state=None) -> np.ndarray:
        """The observations, shape ``(n, size)``, float64.

        Parameters
        ----------
        angles, rates : array_like, shape (n, 2)
            Measured (theta, psi) in rad and their rates in rad/s.
        reference : tuple of array_like
            ``(r, r_dot, r_ddot)``, each of shape (n, 2) or (2,), rad, rad/s, rad/s^2.
        state : array_like, shape (n, 4), optional
            True state; required when the observer appends it.
        """
        angles = np.asarray(angles, dtype=float).reshape(self.n, 2)
        rates = np.asarray(rates, dtype=float).reshape(self.n, 2)
        r, r_dot, r_ddot = (np.broadcast_to(np.asarray(a, dtype=float), (self.n, 2)) for a in reference)
        err = r - angles
        err_dot = r_dot - rates
        lim = self.integral_limit
        self.integral = np.clip(self.integral + self.period * err, -lim, lim)
        parts = [angles, rates, r, r_dot, r_ddot, err, err_dot, self.integral]
        if self.true_state:
            if state is None:
                raise ValueError("the observation asks for the true state, which this plant does not report")
            parts.append(np.asarray(state, dtype=float).reshape(self.n, 4))
        return np.concatenate(parts, axis=1)
