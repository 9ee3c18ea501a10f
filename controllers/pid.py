"""PID baseline as a user of Quanser's AERO material would build it.

Structure (docs/controllers.md says why). Per axis a PID on the angle error makes a generalized
torque demand; the two demands are decoupled through the belief's thrust-gain matrix (Eq. (3))::

    tau_a = Kp_a e_a + I_a - Kd_a x2_a          e_a = r_a - x1_a (measured), derivative on the rate
    V     = K_b^-1 tau                          volts, (V_p, V_y)

so each loop sees its own axis only, ``J_a x1_ddot = -Ks_a x1 - D_a x1_dot + tau_a`` (the
linearized belief at level: ``J = (Jp + m l_cm^2, Jy + m l_cm^2)``, ``D = (Dp, Dy)``,
``Ks = (Ksp, 0)``). Without the decoupling the pitch rotor's yaw torque (``Kyp = -0.0027 N m/V``,
larger than its pitch torque ``Kpp = 0.0011``) would act on the yaw loop as a large disturbance.

Gains by pole placement on that model: the closed loop ``J s^3 + (D + Kd) s^2 + (Ks + Kp) s + Ki``
is given the poles ``(s + w)(s^2 + 2 zeta w s + w^2)``::

    Kd = J w (1 + 2 zeta) - D,    Kp = J w^2 (1 + 2 zeta) - Ks,    Ki = J w^3

Integral with anti-windup against the voltage limit by back-calculation in torque space: with
``V_sat = clip(V, -v_max, v_max)`` and ``tau_sat = K_b V_sat`` the torque the rotors can really make,
``I_dot = Ki e + (tau_sat - tau) / T_t``, ``T_t = sqrt(Ti Td) = sqrt(Kd / Ki)`` by default
(Astrom and Hagglund's rule, ``Ti = Kp/Ki``, ``Td = Kd/Kp``). ``I`` is integrated by forward Euler at
the control period. The voltages returned are the unclamped ``V``; the plant clamps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controllers.base import tunable_values, with_tuned
from twin.core.equations import inertia
from twin.core.errors import UserError
from twin.core.lanes import lane_of
from twin.core.params import ParamSet
from twin.core.tomlfiles import check_number, numbers, table

#: Keys of :meth:`PidController.internals`.
INTERNAL_KEYS = ("integ_p", "integ_y")


@dataclass(frozen=True)
class PidConfig:
    """Pole-placement specification of the PID baseline, per axis (pitch, yaw).

    Attributes
    ----------
    omega : (float, float)
        Closed-loop pole frequency ``w``, rad/s. The default 3 rad/s on both axes sits between the
        natural frequencies of the LQR's closed-loop poles on the paper's model (3.1 and 3.7 rad/s),
        so the two baselines have the same speed.
    zeta : (float, float)
        Damping ratio of the complex pair; 0.7 (the LQR's poles have 0.71).
    tracking_time_s : float or None
        Anti-windup tracking time constant ``T_t``, s; None for ``sqrt(Kd/Ki)`` per axis.

    Raises
    ------
    UserError
        For non-positive or non-finite values, naming the field.
    """

    omega: tuple[float, float] = (3.0, 3.0)
    zeta: tuple[float, float] = (0.7, 0.7)
    tracking_time_s: float | None = None

    def __post_init__(self):
        _validate(self.omega, self.zeta, self.tracking_time_s, "pid")

    def to_dict(self) -> dict:
        """TOML-ready dict (``tracking_time_s`` left out when automatic)."""
        out = {"omega": [float(v) for v in self.omega], "zeta": [float(v) for v in self.zeta]}
        if self.tracking_time_s is not None:
            out["tracking_time_s"] = float(self.tracking_time_s)
        return out

    @classmethod
    def from_dict(cls, doc: dict, where: str = "pid") -> "PidConfig":
        """Build from a parsed TOML table; keys left out take the defaults.

        Raises
        ------
        UserError
            For an unknown key or a bad value, naming ``where.field``.
        """
        table(doc, where, ("omega", "zeta", "tracking_time_s"), dotted=True)
        d = cls()
        omega, zeta = doc.get("omega", list(d.omega)), doc.get("zeta", list(d.zeta))
        tt = doc.get("tracking_time_s", None)
        _validate(omega, zeta, tt, where)
        return cls(omega=tuple(float(v) for v in omega), zeta=tuple(float(v) for v in zeta),
                   tracking_time_s=None if tt is None else float(tt))


def _validate(omega, zeta, tracking_time_s, where: str) -> None:
    numbers(omega, 2, f"{where}.omega", "two positive finite numbers (pitch, yaw) in rad/s", positive=True)
    numbers(zeta, 2, f"{where}.zeta", "two positive finite damping ratios (pitch, yaw)", positive=True)
    if tracking_time_s is not None:
        check_number(tracking_time_s, f"{where}.tracking_time_s", "a positive number of seconds", positive=True)


@dataclass(frozen=True)
class PidGains:
    """Per-axis gains, arrays of shape (2,) (pitch, yaw), in torque units.

    Attributes
    ----------
    kp : ndarray
        N m/rad.
    ki : ndarray
        N m/(rad s).
    kd : ndarray
        N m s/rad.
    tracking_time_s : ndarray
        Anti-windup time constants, s.
    inertia, damping, stiffness : ndarray
        The axis models the gains were placed on: kg m^2, N m s/rad, N m/rad.
    """

    kp: np.ndarray
    ki: np.ndarray
    kd: np.ndarray
    tracking_time_s: np.ndarray
    inertia: np.ndarray
    damping: np.ndarray
    stiffness: np.ndarray

    def to_dict(self) -> dict:
        """Plain lists, for run metadata."""
        return {k: getattr(self, k).tolist() for k in
                ("kp", "ki", "kd", "tracking_time_s", "inertia", "damping", "stiffness")}


#: Live-tunable parameters of the PID (``PidController.tunables``): name -> (config field, axis
#: index, lo, hi, doc). Names follow MAVLink's 16-character limit; ``P`` pitch, ``Y`` yaw.
TUNABLES = {
    "PID_W_P": ("omega", 0, 0.01, 100.0, "pitch closed-loop pole frequency, rad/s"),
    "PID_W_Y": ("omega", 1, 0.01, 100.0, "yaw closed-loop pole frequency, rad/s"),
    "PID_Z_P": ("zeta", 0, 0.05, 10.0, "pitch damping ratio of the complex pole pair"),
    "PID_Z_Y": ("zeta", 1, 0.05, 10.0, "yaw damping ratio of the complex pole pair"),
}


def design_pid(belief: ParamSet, config: PidConfig | None = None) -> PidGains:
    """Pole-placement gains on the decoupled, linearized belief model (module docstring).

    Raises
    ------
    UserError
        If the requested poles are so slow that a gain comes out negative (the model's own
        friction or stiffness is already faster).
    """
    config = config or PidConfig()
    a1, b1 = (float(v) for v in inertia(belief, 0.0))
    J = np.array([a1, b1])
    D = np.array([belief.Dp, belief.Dy])
    Ks = np.array([belief.Ksp, 0.0])
    w = np.asarray(config.omega, dtype=float)
    z = np.asarray(config.zeta, dtype=float)
    kd = J * w * (1.0 + 2.0 * z) - D
    kp = J * w**2 * (1.0 + 2.0 * z) - Ks
    ki = J * w**3
    for name, v in (("kd", kd), ("kp", kp)):
        for ax, x in zip(("pitch", "yaw"), v):
            if x <= 0:
                raise UserError(f"pid.omega = {list(config.omega)} rad/s is too slow for the '{belief.name}' model: "
                                f"the {ax} {name} comes out {x:.3g} (not positive).")
    if config.tracking_time_s is None:
        tt = np.sqrt(kd / ki)
    else:
        tt = np.full(2, float(config.tracking_time_s))
    return PidGains(kp=kp, ki=ki, kd=kd, tracking_time_s=tt, inertia=J, damping=D, stiffness=Ks)


def pid_step(gains: PidGains, K, K_inv, v_max: float, dt: float, aw, r, angles, rates, integ):
    """One sample of the PID law, for one rollout (arrays of shape ``(2,)``) or a batch (``(n, 2)``).

    Written once on per-axis quantities, evaluated on floats or arrays (:mod:`twin.core.lanes`).

    Parameters
    ----------
    gains : PidGains
    K, K_inv : ndarray, shape (2, 2)
        The belief's thrust-gain matrix and its inverse.
    v_max : float
        Voltage limit of the anti-windup, V.
    dt : float
        Control period, s (the Euler step of the integral).
    aw : ndarray, shape (2,)
        ``1 / T_t``, 1/s.
    r, angles, rates : ndarray, shape (..., 2)
        Reference angle, measured angles and rates; rad and rad/s.
    integ : ndarray, shape (..., 2)
        Integral terms used at this sample, N m.

    Returns
    -------
    volts, integ_next : ndarray, shape (..., 2)
        Unclamped voltages of this sample and the integral for the next one.

    The 2x2 products are written out (not ``@``) so one rollout and a batch round alike.
    """
    lane = lane_of(angles, integ)
    sp = lane.split
    (r0, r1), (a0, a1), (w0, w1), (i0, i1) = sp(r), sp(angles), sp(rates), sp(integ)
    (kp0, kp1), (ki0, ki1), (kd0, kd1), (aw0, aw1) = sp(gains.kp), sp(gains.ki), sp(gains.kd), sp(aw)
    (m00, m01), (m10, m11) = np.asarray(K_inv, dtype=float).tolist()
    (k00, k01), (k10, k11) = np.asarray(K, dtype=float).tolist()
    e0, e1 = r0 - a0, r1 - a1
    t0, t1 = kp0 * e0 + i0 - kd0 * w0, kp1 * e1 + i1 - kd1 * w1          # decoupled torques, N m
    v0, v1 = m00 * t0 + m01 * t1, m10 * t0 + m11 * t1
    s0, s1 = lane.clip(v0, -v_max, v_max), lane.clip(v1, -v_max, v_max)
    ts0, ts1 = k00 * s0 + k01 * s1, k10 * s0 + k11 * s1                  # what the saturated volts give
    integ_next = lane.join(i0 + dt * (ki0 * e0 + aw0 * (ts0 - t0)), i1 + dt * (ki1 * e1 + aw1 * (ts1 - t1)))
    return lane.join(v0, v1), integ_next


class PidController:
    """Per-axis PID with torque decoupling and back-calculation anti-windup (module docstring).

    Parameters
    ----------
    belief : ParamSet
        Model for the gains, the decoupling ``K_b`` and the voltage limit ``v_max``.
    control_period : float
        Seconds between updates (the integration step of the integral).
    config : PidConfig, optional
    n : int, optional
        Rollouts of the batch engine (arrays with a leading axis of ``n``); None for one run.
    """

    name = "pid"
    needs_accel = False   # feedback of angles and rates only

    def __init__(self, belief: ParamSet, control_period: float, config: PidConfig | None = None,
                 n: int | None = None):
        if not (isinstance(control_period, (int, float)) and math.isfinite(control_period) and control_period > 0):
            raise UserError(f"PID controller: control period must be a positive number of seconds, got {control_period!r}.")
        self.n = n
        self.belief = belief
        self.control_period = float(control_period)
        self.config = config or PidConfig()
        self.gains = design_pid(belief, self.config)
        self._K = belief.K
        self._K_inv = np.linalg.inv(belief.K)
        self._v_max = belief.v_max
        self._aw = 1.0 / self.gains.tracking_time_s
        self.reset()

    def reset(self) -> None:
        """Integral terms back to zero."""
        shape = (2,) if self.n is None else (self.n, 2)
        self._integ = np.zeros(shape)
        self._integ_used = np.zeros(shape)

    def update(self, t: float, measurement, reference) -> np.ndarray:
        """Voltages for this sample (:func:`pid_step`); the integral then advances one period."""
        integ = self._integ
        volts, self._integ = pid_step(self.gains, self._K, self._K_inv, self._v_max, self.control_period,
                                      self._aw, reference[0], measurement.angles, measurement.rates, integ)
        self._integ_used = integ
        return volts

    def export_state(self) -> dict:
        """The integral for the next sample (``integ``) and the one the last sample used (``integ_used``), N m."""
        return {"integ": self._integ.copy(), "integ_used": self._integ_used.copy()}

    def import_state(self, state: dict) -> None:
        """Go on from ``state`` (keys of :meth:`export_state`; ``integ_used`` only after a recorded sample)."""
        if "integ" in state:
            self._integ = np.array(state["integ"], dtype=float)
        if state.get("internals") is not None and "integ_used" in state:
            self._integ_used = np.array(state["integ_used"], dtype=float)

    def tunables(self) -> dict[str, tuple[float, float, float, str]]:
        """The pole-placement specification as live parameters: ``{name: (value, lo, hi, doc)}``.

        ``fly`` serves them over the MAVLink parameter protocol (:data:`TUNABLES` has the names);
        a ground station tunes the PID in its own terms, pole frequency and damping, not raw gains.
        """
        return tunable_values(self.config, TUNABLES)

    def tune(self, name: str, value: float) -> None:
        """Re-place one axis' poles from the next update on; the integral state is kept.

        Raises
        ------
        ValueError
            For an unknown name, or a specification the belief model cannot meet (a gain would not
            be positive); the gains in force then stay as they were.
        """
        try:
            config = with_tuned(self.config, TUNABLES, name, value, "PID")
            gains = design_pid(self.belief, config)
        except UserError as exc:
            raise ValueError(str(exc)) from None
        self.config, self.gains, self._aw = config, gains, 1.0 / gains.tracking_time_s

    def internals(self) -> dict[str, float]:
        """Integral terms (N m) that went into the last voltages: ``integ_p``, ``integ_y``."""
        i = self._integ_used.tolist() if self.n is None else self._integ_used.T
        return {"integ_p": i[0], "integ_y": i[1]}

    def config_dict(self) -> dict:
        """Run metadata: the specification and the resulting gains."""
        return {"controller": self.name, "belief": self.belief.name, "control_period_s": self.control_period,
                "pid": self.config.to_dict(), "gains": self.gains.to_dict()}
