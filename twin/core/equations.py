"""The paper's analytic model, Eqs. (1)-(2), and a fixed-step RK4 integrator.

State ``x = (theta, psi, theta_dot, psi_dot)`` in rad and rad/s; inputs ``V = (V_p, V_y)`` in volts.
Every function works on one state (shape ``(4,)``) or a batch (shape ``(..., 4)``). The formulas are
written once, on per-axis quantities (:func:`inertia_bias`, :func:`accel_lanes`, :func:`rk4_lanes`),
and evaluated on Python floats for one state or on arrays for a batch (:mod:`twin.core.lanes`).

The model, as implemented::

    a1 * theta_ddot = Kpp V_p + Kpy V_y + a2 + tau_p
    b1 * psi_ddot   = Kyp V_p + Kyy V_y + b2 + tau_y

    a1 = Jp + m l_cm^2
    a2 = -m g l_cm cos(theta) - Ksp theta - Dp theta_dot - m l_cm^2 psi_dot^2 sin(theta) cos(theta)
    b1 = Jy + m l_cm^2 cos^2(theta)
    b2 = -Dy psi_dot + 2 m l_cm^2 psi_dot theta_dot sin(theta) cos(theta)

Two decisions differ from the equations as printed (see docs/paper-notes.md §2):

* **The m*l_cm^2 correction.** The paper prints the centrifugal term of ``a2`` as
  ``m l_cm psi_dot^2 sin cos``, which has units of N, not N m. The Lagrangian whose inertias are
  ``a1`` and ``b1`` gives ``m l_cm^2 psi_dot^2 sin(theta) cos(theta)``, consistent with ``b2``; that
  is what this module uses.
* **Stiffness.** ``- Ksp theta`` is Quanser's linear restoring stiffness; ``Ksp = 0`` in the paper's
  sets, so for them the model is exactly Eqs. (1)-(2).

``tau = (tau_p, tau_y)`` is an external generalized torque, N m (a disturbance). The paper's lumped
disturbance ``d`` of Eq. (7) is an angular acceleration; a plant turns it into
``tau = (a1 d_p, b1 d_y)``.

**Pitch stops.** The beam of the real AERO meets mechanical stops at ``|theta| = PITCH_STOP`` (62 deg).
Beyond a stop the pitch acceleration is that of MuJoCo's soft joint limit, which models/aero.xml gives the
pitch hinge with the same numbers (:func:`stop_lanes`), so the analytic model and the MuJoCo twin meet the
stop alike; within the stops nothing is computed and the model is exactly Eqs. (1)-(2).

Integration: classical RK4 with the input held over the step (:func:`rk4_step`), fourth order; at
the twin's 1 ms step its error is at round-off (docs/validation.md, "Integrator error of the
analytic model", has the figures and the command; ``tests/test_analytic.py`` checks the order).
"""

from __future__ import annotations

import math

import numpy as np

from twin.core.lanes import ARRAYS, FLOATS, lane_of
from twin.core.params import ParamSet

# -- the pitch stops ---------------------------------------------------------------------------------
#: Pitch of the beam's mechanical stops, rad: ±62 deg (Quanser AERO User Manual, "the beam stops near ±62 deg";
#: the shipped real logs' free swings reach -53.8 and +44.1 deg without touching them, docs/stand-model.md).
PITCH_STOP = math.radians(62.0)
#: The stop's contact is MuJoCo's soft joint limit (models/aero.xml: ``solreflimit = (STOP_TIMECONST,
#: STOP_DAMPRATIO)``, ``solimplimit = (STOP_IMPEDANCE, STOP_IMPEDANCE, ...)``): time constant, s, of the
#: stop's spring-damper (a beam meeting it at 2 rad/s sinks 0.4 deg into it, a rubber bumper's give),
STOP_TIMECONST = 0.01
#: its damping ratio (critical: the beam leaves the stop at e^-2 = 0.14 of the speed it met it with, whatever
#: that speed, keeping 2 % of its kinetic energy: a damping rubber bumper's little rebound; docs/stand-model.md),
STOP_DAMPRATIO = 1.0
#: and its impedance, constant (the fraction of the torque into the stop that the stop takes: 1 % leaks,
#: so a beam pressed onto it rests 1e-6 rad beyond the stop angle per rad/s^2 of push).
STOP_IMPEDANCE = 0.99
#: MuJoCo's reference acceleration of the limit, ``a_ref = -B v - K d r`` (``r`` the penetration, ``v`` its
#: rate): ``B = 2 / (d timeconst)``, 1/s, and ``K d = d / (d^2 timeconst^2 dampratio^2)``, 1/s^2.
STOP_B = 2.0 / (STOP_IMPEDANCE * STOP_TIMECONST)
STOP_KD = STOP_IMPEDANCE / (STOP_IMPEDANCE**2 * STOP_TIMECONST**2 * STOP_DAMPRATIO**2)


def stop_lanes(th, thd, a, lane=FLOATS):
    """The pitch acceleration ``a`` (rad/s^2, of every other torque on the beam) with the stops' contact.

    Beyond a stop (penetration ``r = th -+ PITCH_STOP``) MuJoCo's soft limit makes the acceleration
    ``a - d s`` with ``s = a + B th' + K d r``, while the contact pushes (``s`` of the sign of ``r``; it
    cannot pull the beam onto the stop); elsewhere ``a`` unchanged, the very same float. ``th`` in rad,
    ``thd`` in rad/s. On :data:`~twin.core.lanes.FLOATS` a pitch within the stops costs two comparisons.
    """
    if lane is FLOATS and -PITCH_STOP <= th <= PITCH_STOP:
        return a
    pen = th - lane.clip(th, -PITCH_STOP, PITCH_STOP)
    s = a + STOP_B * thd + STOP_KD * pen
    held = a - STOP_IMPEDANCE * s
    if lane is FLOATS:
        return held if pen * s > 0.0 else a
    return np.where(pen * s > 0.0, held, a)


# -- the formulas, once: per-axis quantities on floats (one state) or arrays (a batch) -------------
def inertia_bias(p: ParamSet, th, thd, psd, lane=FLOATS):
    """``(a1, b1, a2, b2)`` of Eqs. (1)-(2) at pitch ``th`` (rad), rates ``thd``, ``psd`` (rad/s).

    ``a1``, ``b1`` are the mass matrix's diagonal (kg m^2); ``a2``, ``b2`` gravity, stiffness,
    friction and velocity-product torques (N m). ``lane`` says what the quantities are
    (:data:`twin.core.lanes.FLOATS` or :data:`~twin.core.lanes.ARRAYS`); the parameters may be
    arrays too (per-rollout parameters of the batch engine).
    """
    s, c = lane.sin(th), lane.cos(th)
    ml2 = p.m * p.l_cm**2
    a1 = p.Jp + ml2
    b1 = p.Jy + ml2 * c * c
    a2 = -p.m * p.g * p.l_cm * c - p.Ksp * th - p.Dp * thd - ml2 * psd * psd * s * c
    b2 = -p.Dy * psd + 2.0 * ml2 * psd * thd * s * c
    return a1, b1, a2, b2


def torques(p: ParamSet, vp, vy, tau_p=0.0, tau_y=0.0):
    """Generalized torques ``K @ V + tau`` of Eq. (3), N m, for voltages ``vp``, ``vy`` (V).

    Written out per row rather than as a matrix product: a BLAS product may fuse the multiply and
    add (FMA) or not depending on the batch shape; the written-out form rounds the same way for one
    state and a batch.
    """
    return vp * p.Kpp + vy * p.Kpy + tau_p, vp * p.Kyp + vy * p.Kyy + tau_y


def accel_lanes(p: ParamSet, th, thd, psd, up, uy, lane=FLOATS):
    """``(theta_ddot, psi_ddot)`` under the generalized torques ``(up, uy)`` (N m), rad/s^2, the pitch
    stops included (:func:`stop_lanes`)."""
    a1, b1, a2, b2 = inertia_bias(p, th, thd, psd, lane)
    return stop_lanes(th, thd, (up + a2) / a1, lane), (uy + b2) / b1


def rk4_lanes(p: ParamSet, x, up, uy, dt: float, lane=FLOATS, accel=accel_lanes):
    """One classical Runge-Kutta step of ``x = (theta, psi, theta_dot, psi_dot)`` with the torques held.

    ``(up, uy)`` is ``K @ V + tau``, N m; ``dt`` in s. Returns the new four quantities. The
    dynamics do not depend on psi, so its intermediate stages are not formed. ``accel`` (the
    signature of :func:`accel_lanes`) is the model; a variant of it (the validation's rotor geometry)
    is integrated by the same steps.
    """
    th, ps, thd, psd = x
    h = 0.5 * dt
    a1p, a1y = accel(p, th, thd, psd, up, uy, lane)
    t2, td2, pd2 = th + h * thd, thd + h * a1p, psd + h * a1y
    a2p, a2y = accel(p, t2, td2, pd2, up, uy, lane)
    t3, td3, pd3 = th + h * td2, thd + h * a2p, psd + h * a2y
    a3p, a3y = accel(p, t3, td3, pd3, up, uy, lane)
    t4, td4, pd4 = th + dt * td3, thd + dt * a3p, psd + dt * a3y
    a4p, a4y = accel(p, t4, td4, pd4, up, uy, lane)
    w = dt / 6.0
    return (th + w * (thd + 2.0 * td2 + 2.0 * td3 + td4),
            ps + w * (psd + 2.0 * pd2 + 2.0 * pd3 + pd4),
            thd + w * (a1p + 2.0 * a2p + 2.0 * a3p + a4p),
            psd + w * (a1y + 2.0 * a2y + 2.0 * a3y + a4y))


# -- the same formulas on arrays of states ---------------------------------------------------------
def _split_tau(lane, tau):
    if np.ndim(tau) == 0:
        t = float(tau)
        return t, t
    return lane.split(tau)


def _full(a, like):
    """``a`` (a number or an array) as an array of the shape of ``like``."""
    return np.broadcast_to(np.asarray(a, dtype=float), np.shape(like)).copy()


def inertia(p: ParamSet, theta):
    """Diagonal of the mass matrix, ``(a1, b1)``, kg m^2; same shape as ``theta`` on each."""
    th = np.asarray(theta, dtype=float)
    a1, b1, _, _ = inertia_bias(p, th, 0.0, 0.0, ARRAYS)
    b1 = np.asarray(b1, dtype=float)
    shape = np.broadcast_shapes(np.shape(a1), b1.shape)
    return _full(a1, np.empty(shape)), _full(b1, np.empty(shape))


def bias(p: ParamSet, x):
    """The paper's ``(a2, b2)``: gravity, stiffness, friction and velocity-product torques, N m."""
    x = np.asarray(x, dtype=float)
    _, _, a2, b2 = inertia_bias(p, x[..., 0], x[..., 2], x[..., 3], ARRAYS)
    return a2, b2


def input_torque(p: ParamSet, volts):
    """Generalized torque of the rotors, ``K @ V`` (Eq. (3)), N m; shape ``(..., 2)`` (:func:`torques`)."""
    v = np.asarray(volts, dtype=float)
    return np.stack(torques(p, v[..., 0], v[..., 1]), axis=-1)


def f_g(p: ParamSet, x):
    """Per-axis ``f(x)`` and ``g(x)`` of Eq. (7), in the form ``x2_dot = f + g u``.

    Returns
    -------
    f : ndarray, shape (..., 2)
        ``(a2/a1, b2/b1)``, rad/s^2.
    g : ndarray, shape (..., 2)
        ``(1/a1, 1/b1)``, 1/(kg m^2); ``u = K @ V`` is the transformed input of Eq. (3).
    """
    x = np.asarray(x, dtype=float)
    lane = lane_of(x)
    th, _, thd, psd = lane.split(x)
    a1, b1, a2, b2 = inertia_bias(p, th, thd, psd, lane)
    return lane.join(a2 / a1, b2 / b1), lane.join(1.0 / a1, 1.0 / b1)


def accel(p: ParamSet, x, volts, tau=0.0):
    """Angular accelerations ``(theta_ddot, psi_ddot)``, rad/s^2, of Eqs. (1)-(2) plus ``tau`` (N m)."""
    x = np.asarray(x, dtype=float)
    lane = lane_of(x, np.asarray(volts), np.asarray(tau) if np.ndim(tau) else None)
    th, _, thd, psd = lane.split(x)
    vp, vy = lane.split(volts)
    up, uy = torques(p, vp, vy, *_split_tau(lane, tau))
    return lane.join(*accel_lanes(p, th, thd, psd, up, uy, lane))


def derivative(p: ParamSet, x, volts, tau=0.0):
    """State derivative ``x_dot = (theta_dot, psi_dot, theta_ddot, psi_ddot)``."""
    x = np.asarray(x, dtype=float)
    return np.concatenate([x[..., 2:4], accel(p, x, volts, tau)], axis=-1)


def rk4_step(p: ParamSet, x, volts, tau, dt: float):
    """One RK4 step (:func:`rk4_lanes`) of length ``dt`` (s) with the inputs held: one state or a batch."""
    x = np.asarray(x, dtype=float)
    lane = lane_of(x, np.asarray(volts), np.asarray(tau) if np.ndim(tau) else None)
    vp, vy = lane.split(volts)
    up, uy = torques(p, vp, vy, *_split_tau(lane, tau))
    return lane.join(*rk4_lanes(p, lane.split(x), up, uy, dt, lane))


def simulate(p: ParamSet, x0, volts_fn, duration: float, dt: float = 1e-3, tau_fn=None):
    """Open-loop simulation with inputs held over each step (zero-order hold).

    Parameters
    ----------
    p : ParamSet
    x0 : array_like, shape (4,) or (n, 4)
        Initial state(s).
    volts_fn : callable
        ``volts_fn(t) -> (V_p, V_y)`` (or a batch), sampled at the start of each step.
    duration, dt : float
        Seconds.
    tau_fn : callable, optional
        ``tau_fn(t, x) -> (tau_p, tau_y)``, N m, sampled at the start of each step.

    Returns
    -------
    t : ndarray, shape (n_steps + 1,)
    x : ndarray, shape (n_steps + 1, ...)
    """
    n = int(round(duration / dt))
    x = np.array(x0, dtype=float)
    out = np.empty((n + 1,) + x.shape)
    out[0] = x
    for i in range(n):
        t = i * dt
        tau = 0.0 if tau_fn is None else tau_fn(t, x)
        x = rk4_step(p, x, np.asarray(volts_fn(t), dtype=float), tau, dt)
        out[i + 1] = x
    return np.arange(n + 1) * dt, out
