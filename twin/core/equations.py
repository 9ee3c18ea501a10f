"""The paper's analytic model, Eqs. (1)-(2), and a fixed-step RK4 integrator.

State ``x = (theta, psi, theta_dot, psi_dot)`` in rad and rad/s; inputs ``V = (V_p, V_y)`` in volts.
Every function works on one state (shape ``(4,)``) or a batch (shape ``(..., 4)``) by broadcasting.

The model, as implemented::

    a1 * theta_ddot = Kpp V_p + Kpy V_y + a2 + tau_p
    b1 * psi_ddot   = Kyp V_p + Kyy V_y + b2 + tau_y

    a1 = Jp + m l_cm^2
    a2 = -m g l_cm cos(theta) - Ksp theta - Dp theta_dot - m l_cm^2 psi_dot^2 sin(theta) cos(theta)
    b1 = Jy + m l_cm^2 cos^2(theta)
    b2 = -Dy psi_dot + 2 m l_cm^2 psi_dot theta_dot sin(theta) cos(theta)

Two decisions differ from the equations as printed (see ``../shared/paper/NOTES.md``):

* **The m*l_cm^2 correction.** The paper prints the centrifugal term of ``a2`` as
  ``m l_cm psi_dot^2 sin cos``, which has units of N, not N m. The Lagrangian whose inertias are
  ``a1`` and ``b1`` gives ``m l_cm^2 psi_dot^2 sin(theta) cos(theta)``, consistent with ``b2``; that
  is what this module uses.
* **Stiffness.** ``- Ksp theta`` is Quanser's linear restoring stiffness; ``Ksp = 0`` in the paper's
  sets, so for them the model is exactly Eqs. (1)-(2).

``tau = (tau_p, tau_y)`` is an external generalized torque, N m (a disturbance). The paper's lumped
disturbance ``d`` of Eq. (7) is an angular acceleration; a plant turns it into
``tau = (a1 d_p, b1 d_y)``.

Integrator error (measured, ``tests/test_analytic.py``): over 10 s of a chirp-driven motion with the
input held for 40 ms, RK4 against SciPy's DOP853 at rtol 1e-12 is off by 1.1e-8 at a 40 ms step,
6.8e-10 at 20 ms, 4.2e-11 at 10 ms and 6.9e-14 (round-off) at the twin's 1 ms: fourth order, a ratio
of 16 per halving.
"""

from __future__ import annotations

import math

import numpy as np

from twin.core.params import ParamSet


def inertia(p: ParamSet, theta):
    """Diagonal of the mass matrix, ``(a1, b1)``, kg m^2; same shape as ``theta`` on each."""
    ml2 = p.m * p.l_cm**2
    c = np.cos(theta)
    a1 = np.full_like(np.asarray(theta, dtype=float), p.Jp + ml2)
    b1 = p.Jy + ml2 * c * c
    return a1, b1


def bias(p: ParamSet, x):
    """The paper's ``(a2, b2)``: gravity, stiffness, friction and velocity-product torques, N m."""
    x = np.asarray(x, dtype=float)
    th, thd, psd = x[..., 0], x[..., 2], x[..., 3]
    s, c = np.sin(th), np.cos(th)
    ml2 = p.m * p.l_cm**2
    a2 = -p.m * p.g * p.l_cm * c - p.Ksp * th - p.Dp * thd - ml2 * psd * psd * s * c
    b2 = -p.Dy * psd + 2.0 * ml2 * psd * thd * s * c
    return a2, b2


def input_torque(p: ParamSet, volts):
    """Generalized torque of the rotors, ``K @ V`` (Eq. (3)), N m; shape ``(..., 2)``.

    Written out per row (``Kpp V_p + Kpy V_y``, ``Kyp V_p + Kyy V_y``) rather than as ``V @ K.T``:
    a BLAS matrix product may fuse the multiply and add (FMA) or not depending on the batch shape,
    which made a batch of states differ from the same states one by one in the last bit; the
    written-out form rounds the same way for one state, a batch, and the scalar fast path below.
    It also broadcasts over per-rollout parameter arrays (:mod:`twin.sim.batch`).
    """
    v = np.asarray(volts, dtype=float)
    vp, vy = v[..., 0], v[..., 1]
    return np.stack([vp * p.Kpp + vy * p.Kpy, vp * p.Kyp + vy * p.Kyy], axis=-1)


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
    if x.shape == (4,):
        th, _, thd, psd = x.tolist()
        a1, b1, a2, b2 = scalar_inertia_bias(p, th, thd, psd)
        return np.array((a2 / a1, b2 / b1)), np.array((1.0 / a1, 1.0 / b1))
    a1, b1 = inertia(p, x[..., 0])
    a2, b2 = bias(p, x)
    f = np.stack([a2 / a1, b2 / b1], axis=-1)
    g = np.stack([1.0 / a1, 1.0 / b1], axis=-1)
    return f, g


def accel(p: ParamSet, x, volts, tau=0.0):
    """Angular accelerations ``(theta_ddot, psi_ddot)``, rad/s^2, of Eqs. (1)-(2) plus ``tau``."""
    x = np.asarray(x, dtype=float)
    if x.shape == (4,):
        v = np.asarray(volts, dtype=float)
        t = np.asarray(tau, dtype=float)
        if v.shape == (2,) and t.shape in ((), (2,)):
            th, _, thd, psd = x.tolist()
            up, uy = _torques(p, v.tolist(), t.tolist())
            return np.array(_accel_scalar(p, th, thd, psd, up, uy))
    a1, b1 = inertia(p, x[..., 0])
    a2, b2 = bias(p, x)
    u = input_torque(p, volts) + tau
    return np.stack([(u[..., 0] + a2) / a1, (u[..., 1] + b2) / b1], axis=-1)


def derivative(p: ParamSet, x, volts, tau=0.0):
    """State derivative ``x_dot = (theta_dot, psi_dot, theta_ddot, psi_ddot)``."""
    x = np.asarray(x, dtype=float)
    return np.concatenate([x[..., 2:4], accel(p, x, volts, tau)], axis=-1)


def rk4_step(p: ParamSet, x, volts, tau, dt: float):
    """One classical Runge-Kutta step of length ``dt`` (s) with inputs held over the step.

    One state (shape ``(4,)``) with one input takes a scalar fast path (:func:`rk4_scalar`) that
    performs the same floating-point operations in the same order as the array code below, so the
    two give the same bits (``tests/test_analytic.py``); the array code is the reference and the
    path for batches.
    """
    x = np.asarray(x, dtype=float)
    if x.shape == (4,):
        v = np.asarray(volts, dtype=float)
        t = np.asarray(tau, dtype=float)
        if v.shape == (2,) and t.shape in ((), (2,)):
            up, uy = _torques(p, v.tolist(), t.tolist())
            return np.array(rk4_scalar(p, tuple(x.tolist()), up, uy, dt))
    k1 = derivative(p, x, volts, tau)
    k2 = derivative(p, x + 0.5 * dt * k1, volts, tau)
    k3 = derivative(p, x + 0.5 * dt * k2, volts, tau)
    k4 = derivative(p, x + dt * k3, volts, tau)
    return x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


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


# -- scalar fast path: one state as Python floats --------------------------------------------------
# The closed loop advances one state at a time, where numpy's per-call overhead on 4-vectors costs
# about 10x the arithmetic. These functions repeat the array formulas above operation for operation
# (same operands, same order, IEEE double throughout, sin/cos from the C library as numpy's), so
# they give the same bits; tests/test_analytic.py checks them against the array code.

def scalar_inertia_bias(p: ParamSet, th: float, thd: float, psd: float) -> tuple[float, float, float, float]:
    """``(a1, b1, a2, b2)`` of :func:`inertia` and :func:`bias` for one state given as floats.

    ``th`` = theta (rad), ``thd``, ``psd`` = theta_dot, psi_dot (rad/s); kg m^2 and N m, the same bits
    as the array functions.
    """
    s, c = math.sin(th), math.cos(th)
    ml2 = p.m * p.l_cm**2
    a1 = p.Jp + ml2
    b1 = p.Jy + ml2 * c * c
    a2 = -p.m * p.g * p.l_cm * c - p.Ksp * th - p.Dp * thd - ml2 * psd * psd * s * c
    b2 = -p.Dy * psd + 2.0 * ml2 * psd * thd * s * c
    return a1, b1, a2, b2


def _torques(p: ParamSet, volts, tau) -> tuple[float, float]:
    """``K @ V + tau`` for one input (a pair of floats) and ``tau`` (a float or a pair), N m."""
    vp, vy = volts
    up = vp * p.Kpp + vy * p.Kpy
    uy = vp * p.Kyp + vy * p.Kyy
    if isinstance(tau, float):
        return up + tau, uy + tau
    return up + tau[0], uy + tau[1]


def _accel_scalar(p: ParamSet, th: float, thd: float, psd: float, up: float, uy: float) -> tuple[float, float]:
    """``(theta_ddot, psi_ddot)`` for one state under the generalized torques ``(up, uy)``, rad/s^2."""
    a1, b1, a2, b2 = scalar_inertia_bias(p, th, thd, psd)
    return (up + a2) / a1, (uy + b2) / b1


def rk4_scalar(p: ParamSet, x: tuple, up: float, uy: float, dt: float) -> tuple[float, float, float, float]:
    """One RK4 step of one state ``x = (theta, psi, theta_dot, psi_dot)`` (floats) with the torques held.

    ``(up, uy)`` is ``K @ V + tau``, N m. Returns the new state as a tuple of floats; equal bit for
    bit to :func:`rk4_step` on the same state as an array.
    """
    th, ps, thd, psd = x
    h = 0.5 * dt
    # The dynamics do not depend on psi, so its intermediate stages are not formed.
    a1p, a1y = _accel_scalar(p, th, thd, psd, up, uy)
    t2, td2, pd2 = th + h * thd, thd + h * a1p, psd + h * a1y
    a2p, a2y = _accel_scalar(p, t2, td2, pd2, up, uy)
    t3, td3, pd3 = th + h * td2, thd + h * a2p, psd + h * a2y
    a3p, a3y = _accel_scalar(p, t3, td3, pd3, up, uy)
    t4, td4, pd4 = th + dt * td3, thd + dt * a3p, psd + dt * a3y
    a4p, a4y = _accel_scalar(p, t4, td4, pd4, up, uy)
    w = dt / 6.0
    return (th + w * (thd + 2.0 * td2 + 2.0 * td3 + td4),
            ps + w * (psd + 2.0 * pd2 + 2.0 * pd3 + pd4),
            thd + w * (a1p + 2.0 * a2p + 2.0 * a3p + a4p),
            psd + w * (a1y + 2.0 * a2y + 2.0 * a3y + a4y))
