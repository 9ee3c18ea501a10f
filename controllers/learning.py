"""The simple learning controller of Reyhanoglu, Jafari and Rehan (Electronics 2022), Eqs. (3), (10), (13)-(16).

Per axis ``a`` in (pitch, yaw), with ``x = (angle, rate)`` the *measured* state and ``r`` the reference::

    e1 = r - x1,  e2 = r_dot - x2                                   Eqs. (8)-(9)
    u  = g(x)^-1 [ -f(x) + k1 e1 + k2 e2 + r_ddot - d_hat ]          Eq. (10)
    V  = K^-1 u                                                     Eq. (3)
    c  = e2_dot + k2des e2 + k1des e1                               Eq. (13)
    k_i_dot   =  alpha_i c e_i     (i = 1, 2)                       Eq. (15)
    d_hat_dot = -alpha_d c                                          Eq. (16)

``f`` and ``g`` come from :func:`twin.core.equations.f_g` evaluated with the controller's own *belief* of
the model (a :class:`~twin.core.params.ParamSet`, ``paper`` or ``estimated``), never the plant's; ``K``
is the belief's thrust-gain matrix.

Signs. With the plant ``x2_dot = f + g u + d`` (Eq. (7), ``d`` the lumped angular-acceleration
disturbance) and ``u`` of Eq. (10), ``e2_dot = r_ddot - x2_dot = -k1 e1 - k2 e2 + d_hat - d``
(Eq. (12)). Then ``c = (k1des - k1) e1 + (k2des - k2) e2 + (d_hat - d)``, so
``dC/dd_hat = c`` and ``dC/dk_i = -c e_i`` for ``C = c^2 / 2`` (Eq. (14)); gradient descent gives
Eqs. (15)-(16), and ``d_hat_dot = -alpha_d (d_hat - d + ...)`` drives ``d_hat`` to ``d``.

Discretization (stated, since the paper gives only the continuous law). At each control sample
``t_k``: the errors come from the measurement at ``t_k``; the control of this sample uses the gains
and estimate *held* at ``t_k`` (``k_i[k]``, ``d_hat[k]``); then the laws are integrated by explicit
(forward) Euler over one control period ``dt``::

    k_i[k+1]   = k_i[k]   + dt * alpha_i * c[k] * e_i[k]
    d_hat[k+1] = d_hat[k] - dt * alpha_d * c[k]

followed, when bounds are given, by projection (clipping) onto the box. ``internals()`` reports
the gains and estimate that produced this sample's voltages, with this sample's ``c``.

The acceleration error ``e2_dot`` (the paper does not say how it is obtained):

``filtered-difference`` (default)
    The finite difference of the measured rate error, ``(e2[k] - e2[k-1]) / dt``, through a
    first-order low-pass, ``y[k] = y[k-1] + beta (raw[k] - y[k-1])``,
    ``beta = 1 - exp(-2 pi f_c dt)``, default ``f_c = 10 Hz`` (time constant 16 ms). Why 10 Hz:
    ``c`` only drives integrators whose rates are of order 1/s, so the lag of ``e2_dot`` costs
    nothing measurable, while the differentiation noise that reaches ``c`` grows with ``f_c``
    (docs/controllers.md §2 has the measured comparison of 10 and 50 Hz). 10 Hz is still 30 times the desired error dynamics of Cases I
    and II (double pole at 2 rad/s) and above Case III's fastest desired pole (34.5 rad/s, 5.5 Hz).
    On the first sample there is no previous rate, so ``e2_dot = 0`` there. This is what a real
    stand can do: it measures angles (and rates from them), not accelerations.
    With ``filter_errors`` the ``e1``, ``e2`` of Eq. (13) and of the products in Eq. (15) pass
    through the same low-pass and are taken at the midpoint of the difference's interval,
    ``(ef[k] + ef[k-1]) / 2``; then the measurement noise in ``e2`` no longer correlates with
    ``e2_dot`` (``E[(y_k - y_(k-1)) (y_k + y_(k-1))] = 0`` for stationary noise), which is what
    makes the unfiltered law drift with noisy rates. Off by default: the paper's law as printed.
``true``
    ``r_ddot - measurement.accel``, the simulator's true acceleration at ``t_k`` (under the previous
    period's inputs). An optimistic controller for simulation only; a plant that does not report
    ``accel`` is refused with a :class:`~twin.core.errors.UserError`.

The per-step mathematics is written as numpy functions that broadcast over a leading batch
dimension (arrays of shape ``(..., 2)``, last axis (pitch, yaw)), so a batch engine can run ``n``
rollouts through the same law (:func:`learning_step`); :class:`LearningController` calls them with
``(2,)`` arrays.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from dataclasses import dataclass, field
from types import SimpleNamespace

import numpy as np

from controllers.stability import StabilityWarning, check_stability
from twin.core.equations import inertia_bias
from twin.core.lanes import FLOATS, lane_of
from twin.core.errors import UserError
from twin.core.params import ParamSet
from twin.core.tomlfiles import check_flag, check_number, number, pair, table, text

ACCEL_SOURCES = ("filtered-difference", "true")
AXES = ("pitch", "yaw")
_AXIS_FIELDS = ("k1_0", "k2_0", "k1_des", "k2_des", "alpha_1", "alpha_2", "alpha_d", "d_hat_0")
#: The keys of :meth:`LearningController.internals`, in recording order.
INTERNAL_KEYS = ("k_p1", "k_p2", "k_y1", "k_y2", "dhat_p", "dhat_y", "c_p", "c_y", "e2dot_p", "e2dot_y")


# -- configuration ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class AxisLearning:
    """Gains, desired gains, learning rates and initial estimate of one axis.

    The defaults are the paper's simulation values (Section 4, Cases I and II, both axes).

    Attributes
    ----------
    k1_0, k2_0 : float
        Initial gains ``k1(0)`` (1/s^2) and ``k2(0)`` (1/s); the paper asks ``k_i > 0``.
    k1_des, k2_des : float
        Desired error dynamics ``e_ddot + k2des e_dot + k1des e = 0`` (Eq. (13)), 1/s^2 and 1/s.
    alpha_1, alpha_2 : float
        Learning rates of ``k1`` and ``k2`` (Eq. (15)); 0 freezes the gain.
    alpha_d : float
        Learning rate of ``d_hat`` (Eq. (16)); 0 freezes the estimate.
    d_hat_0 : float
        Initial disturbance estimate, rad/s^2.
    """

    k1_0: float = 5.0       # paper Section 4: k_p1(0) = k_y1(0) = 5
    k2_0: float = 3.0       # paper Section 4: k_p2(0) = k_y2(0) = 3
    k1_des: float = 4.0     # paper Section 4: k_p1des = k_y1des = 4
    k2_des: float = 4.0     # paper Section 4: k_p2des = k_y2des = 4
    alpha_1: float = 1.0    # paper Section 4: alpha_p1 = alpha_y1 = 1
    alpha_2: float = 1.0    # paper Section 4: alpha_p2 = alpha_y2 = 1
    alpha_d: float = 1.0    # paper Section 4 (printed twice as alpha_dy; one is alpha_dp): 1
    d_hat_0: float = 0.0    # paper Section 4: d_hat_p(0) = d_hat_y(0) = 0

    def to_dict(self) -> dict:
        """The fields as a plain dict of floats."""
        return {k: float(getattr(self, k)) for k in _AXIS_FIELDS}


@dataclass(frozen=True)
class LearningBounds:
    """Projection box for the learned quantities, shared by both axes (off unless given).

    Attributes
    ----------
    k1 : (float, float)
        ``[min, max]`` of ``k1``, 1/s^2.
    k2 : (float, float)
        ``[min, max]`` of ``k2``, 1/s.
    d_max : float
        ``|d_hat| <= d_max``, rad/s^2.
    """

    k1: tuple[float, float] = (0.0, math.inf)
    k2: tuple[float, float] = (0.0, math.inf)
    d_max: float = math.inf

    def to_dict(self) -> dict:
        """TOML-ready dict (``inf`` is a valid TOML float)."""
        return {"k1": [float(v) for v in self.k1], "k2": [float(v) for v in self.k2], "d_max": float(self.d_max)}


@dataclass(frozen=True)
class LearningConfig:
    """Everything the learning controller needs besides the belief model and the control period.

    Attributes
    ----------
    pitch, yaw : AxisLearning
        Per-axis gains and rates; defaults are the paper's simulation values (Cases I and II).
    accel_source : {'filtered-difference', 'true'}
        Where the acceleration error ``e2_dot`` comes from (module docstring).
    accel_filter_hz : float
        Cut-off of the low-pass on the differenced rate error, Hz (``filtered-difference`` only).
    bounds : LearningBounds or None
        Projection of ``k_i`` and ``d_hat``; ``None`` (the paper's runs) for none.
    filter_errors : bool
        ``filtered-difference`` only: evaluate the cost (13) and the products ``c e_i`` of (15) on
        ``e1``, ``e2`` passed through the same low-pass as ``e2_dot`` and averaged over the last
        interval, so that the three terms of ``c`` refer to the same instant. Off by default (the
        paper's law as printed). It exists because with noisy measured rates the lagged
        ``e2_dot`` correlates with the current ``e2`` noise and Eq. (15) then winds ``k2`` up
        (docs/controllers.md, "Sensor noise").

    Raises
    ------
    UserError
        On construction, for a value that makes no sense, naming the field (``learning.pitch.k1_0``).
    """

    pitch: AxisLearning = field(default_factory=AxisLearning)
    yaw: AxisLearning = field(default_factory=AxisLearning)
    accel_source: str = "filtered-difference"
    accel_filter_hz: float = 10.0
    bounds: LearningBounds | None = None
    filter_errors: bool = False

    def __post_init__(self):
        _validate(self, "learning")

    @classmethod
    def paper_simulation(cls) -> "LearningConfig":
        """The paper's Cases I and II (Section 4): k_des = 4, k(0) = (5, 3), all rates 1, d_hat(0) = 0."""
        return cls()

    @classmethod
    def paper_experiment(cls) -> "LearningConfig":
        """The paper's Case III (Section 4.3): k1des = (550, 50), k2des = 50, k(0) = 8, all rates 1."""
        return cls(
            pitch=AxisLearning(k1_0=8.0, k2_0=8.0, k1_des=550.0, k2_des=50.0),  # paper Section 4.3
            yaw=AxisLearning(k1_0=8.0, k2_0=8.0, k1_des=50.0, k2_des=50.0),     # paper Section 4.3
        )

    def axis(self, name: str) -> AxisLearning:
        """The :class:`AxisLearning` of ``'pitch'`` or ``'yaw'``."""
        return {"pitch": self.pitch, "yaw": self.yaw}[name]

    def to_dict(self) -> dict:
        """A TOML-ready dict; :meth:`from_dict` reads it back to an equal config."""
        out = {"accel_source": self.accel_source, "accel_filter_hz": float(self.accel_filter_hz),
               "filter_errors": bool(self.filter_errors), "pitch": self.pitch.to_dict(), "yaw": self.yaw.to_dict()}
        if self.bounds is not None:
            out["bounds"] = self.bounds.to_dict()
        return out

    @classmethod
    def from_dict(cls, doc: dict, where: str = "learning") -> "LearningConfig":
        """Build from a parsed TOML table (e.g. a scenario's ``[learning]``).

        Keys left out take the defaults of this class (the paper's simulation values); a
        ``bounds`` table switches projection on, its own missing keys meaning "unbounded".

        Parameters
        ----------
        doc : dict
            ``accel_source``, ``accel_filter_hz``, ``filter_errors``, ``[pitch]``, ``[yaw]``,
            optional ``[bounds]``.
        where : str
            Prefix naming the table in error messages, e.g. ``"case1.toml: learning"``.

        Raises
        ------
        UserError
            For an unknown key, a wrong type or a bad value, naming ``where.field``.
        """
        table(doc, where, ("accel_source", "accel_filter_hz", "filter_errors", "pitch", "yaw", "bounds"), dotted=True)
        default = cls()
        kw = {}
        for ax in AXES:
            sub = table(doc.get(ax, {}), f"{where}.{ax}", _AXIS_FIELDS, dotted=True)
            base = default.axis(ax)
            kw[ax] = AxisLearning(**{k: number(sub, k, f"{where}.{ax}", getattr(base, k), finite=False, dotted=True)
                                     for k in _AXIS_FIELDS})
        kw["accel_source"] = text(doc, "accel_source", where, default.accel_source, choices=ACCEL_SOURCES, dotted=True)
        kw["accel_filter_hz"] = number(doc, "accel_filter_hz", where, default.accel_filter_hz, finite=False,
                                       dotted=True)
        kw["filter_errors"] = doc.get("filter_errors", default.filter_errors)
        if "bounds" in doc:
            bw = f"{where}.bounds"
            b = table(doc["bounds"], bw, ("k1", "k2", "d_max"), dotted=True)
            dflt = LearningBounds()
            kw["bounds"] = LearningBounds(k1=_pair(b, "k1", bw, dflt.k1), k2=_pair(b, "k2", bw, dflt.k2),
                                          d_max=number(b, "d_max", bw, dflt.d_max, finite=False, dotted=True))
        else:
            kw["bounds"] = None
        _validate(SimpleNamespace(**kw), where)  # the caller's prefix in messages, before the dataclass's own check
        return cls(**kw)


def _pair(doc: dict, key: str, where: str, default) -> tuple[float, float]:
    return pair(doc, key, where, tuple(default), "a pair of numbers [min, max]", finite=False, dotted=True)


def _validate(cfg, where: str) -> None:
    """Refuse meaningless values with one sentence naming ``where.field``."""
    for ax in AXES:
        a = getattr(cfg, ax)
        if not isinstance(a, AxisLearning):
            raise UserError(f"{where}.{ax} must be an AxisLearning, got {type(a).__name__}.")
        for k in _AXIS_FIELDS:
            check_number(getattr(a, k), f"{where}.{ax}.{k}", "a finite number")
        for k in ("k1_0", "k2_0", "k1_des", "k2_des"):
            if getattr(a, k) <= 0:
                raise UserError(f"{where}.{ax}.{k} must be positive (the paper takes k_i > 0), got {getattr(a, k)}.")
        for k in ("alpha_1", "alpha_2", "alpha_d"):
            if getattr(a, k) < 0:
                raise UserError(f"{where}.{ax}.{k} must not be negative (a learning rate), got {getattr(a, k)}.")
    if cfg.accel_source not in ACCEL_SOURCES:
        raise UserError(f"{where}.accel_source must be one of {', '.join(ACCEL_SOURCES)}, got {cfg.accel_source!r}.")
    check_number(cfg.accel_filter_hz, f"{where}.accel_filter_hz", "a positive finite number of Hz", positive=True)
    check_flag(cfg.filter_errors, f"{where}.filter_errors")
    if cfg.filter_errors and cfg.accel_source != "filtered-difference":
        raise UserError(f"{where}.filter_errors applies to accel_source 'filtered-difference' only, "
                        f"not {cfg.accel_source!r}.")
    b = cfg.bounds
    if b is None:
        return
    if not isinstance(b, LearningBounds):
        raise UserError(f"{where}.bounds must be a LearningBounds or absent, got {type(b).__name__}.")
    for key in ("k1", "k2"):
        lo, hi = getattr(b, key)
        if math.isnan(lo) or math.isnan(hi) or not lo < hi:
            raise UserError(f"{where}.bounds.{key} must be [min, max] with min < max, got [{lo}, {hi}].")
        for ax in AXES:
            k0 = getattr(getattr(cfg, ax), f"{key}_0")
            if not lo <= k0 <= hi:
                raise UserError(f"{where}.{ax}.{key}_0 = {k0} lies outside {where}.bounds.{key} = [{lo}, {hi}].")
    if math.isnan(b.d_max) or b.d_max <= 0:
        raise UserError(f"{where}.bounds.d_max must be positive, got {b.d_max}.")
    for ax in AXES:
        d0 = getattr(cfg, ax).d_hat_0
        if abs(d0) > b.d_max:
            raise UserError(f"{where}.{ax}.d_hat_0 = {d0} exceeds {where}.bounds.d_max = {b.d_max}.")


# -- the law, per step, batch-capable --------------------------------------------------------------
@dataclass(frozen=True)
class LawConstants:
    """The constants of the law at one control period, per axis as arrays of shape (2,) (pitch, yaw).

    Attributes
    ----------
    k1_des, k2_des, alpha_1, alpha_2, alpha_d : ndarray, shape (2,)
    dt : float
        Control period, s (the Euler step of Eqs. (15)-(16) and the difference step).
    beta : float
        Coefficient of the acceleration-error low-pass (:func:`filter_coefficient`).
    true_accel : bool
        ``e2_dot`` from the measured true acceleration instead of the filtered difference.
    filter_errors : bool
        Evaluate Eq. (13) and the products of Eq. (15) on low-passed errors (see :class:`LearningConfig`).
    k1_box, k2_box : (ndarray, ndarray) or None
        ``(lo, hi)`` of the projection, or None without bounds.
    d_max : ndarray or None
    """

    k1_des: np.ndarray
    k2_des: np.ndarray
    alpha_1: np.ndarray
    alpha_2: np.ndarray
    alpha_d: np.ndarray
    dt: float
    beta: float
    true_accel: bool = False
    filter_errors: bool = False
    k1_box: tuple | None = None
    k2_box: tuple | None = None
    d_max: np.ndarray | None = None

    def per_axis(self) -> tuple:
        """``(k1_des, k2_des, alpha, boxes)`` per axis as floats: ``k1_des[i]``, ``alpha[i] = (alpha_1,
        alpha_2, alpha_d)``, ``boxes[i] = ((k1 lo, hi), (k2 lo, hi), d_max)`` or None; computed once."""
        cached = self.__dict__.get("_per_axis")
        if cached is None:
            fl = lambda a: np.asarray(a, dtype=float).tolist()  # noqa: E731
            a1, a2, ad = fl(self.alpha_1), fl(self.alpha_2), fl(self.alpha_d)
            if self.d_max is None:
                boxes = (None, None)
            else:
                (lo1, hi1), (lo2, hi2), dm = map(fl, self.k1_box), map(fl, self.k2_box), fl(self.d_max)
                boxes = tuple(((lo1[i], hi1[i]), (lo2[i], hi2[i]), dm[i]) for i in (0, 1))
            cached = (fl(self.k1_des), fl(self.k2_des), ((a1[0], a2[0], ad[0]), (a1[1], a2[1], ad[1])), boxes)
            object.__setattr__(self, "_per_axis", cached)   # frozen: a cache of derived values only
        return cached

    @classmethod
    def from_config(cls, cfg: LearningConfig, dt: float) -> "LawConstants":
        """Stack the two axes of ``cfg`` for a control period of ``dt`` seconds."""
        def both(k):
            return np.array([getattr(cfg.pitch, k), getattr(cfg.yaw, k)], dtype=float)
        kw = {k: both(k) for k in ("k1_des", "k2_des", "alpha_1", "alpha_2", "alpha_d")}
        if cfg.bounds is not None:
            b = cfg.bounds
            kw["k1_box"] = (np.full(2, b.k1[0]), np.full(2, b.k1[1]))
            kw["k2_box"] = (np.full(2, b.k2[0]), np.full(2, b.k2[1]))
            kw["d_max"] = np.full(2, b.d_max)
        return cls(dt=float(dt), beta=filter_coefficient(cfg.accel_filter_hz, dt),
                   true_accel=cfg.accel_source == "true", filter_errors=cfg.filter_errors, **kw)


def tracking_errors(r, r_dot, angles, rates):
    """Eqs. (8)-(9): ``e1 = r - x1`` (rad) and ``e2 = r_dot - x2`` (rad/s); shapes ``(..., 2)``."""
    return r - angles, r_dot - rates


def control_input(f, g, e1, e2, r_ddot, k1, k2, d_hat):
    """Eq. (10): the transformed input ``u = g^-1 (-f + k1 e1 + k2 e2 + r_ddot - d_hat)``, N m.

    ``f`` (rad/s^2) and ``g`` (1/(kg m^2)) are those of :func:`twin.core.equations.f_g`.
    """
    return (-f + k1 * e1 + k2 * e2 + r_ddot - d_hat) / g


def volts_from_input(K_inv, u):
    """Eq. (3) inverted: ``V = K^-1 u``, volts; ``u`` of shape ``(..., 2)``, ``K_inv`` (2, 2).

    Written out per row rather than as ``u @ K_inv.T``: a BLAS product may or may not fuse the
    multiply and add depending on the batch shape, so a batch differed from the same rollouts one
    by one in the last bit; the written-out form rounds the same way for one rollout and a batch
    (:func:`learning_step` writes it out the same way).
    """
    u0, u1 = u[..., 0], u[..., 1]
    return np.stack([K_inv[0, 0] * u0 + K_inv[0, 1] * u1, K_inv[1, 0] * u0 + K_inv[1, 1] * u1], axis=-1)


def cost(e2dot, e1, e2, k1_des, k2_des):
    """Eq. (13): ``c = e2_dot + k2des e2 + k1des e1``, rad/s^2."""
    return e2dot + k2_des * e2 + k1_des * e1


def learning_rates(c, e1, e2, alpha_1, alpha_2, alpha_d):
    """Eqs. (15)-(16): ``(k1_dot, k2_dot, d_hat_dot) = (alpha_1 c e1, alpha_2 c e2, -alpha_d c)``."""
    return alpha_1 * c * e1, alpha_2 * c * e2, -alpha_d * c


def euler_step(k1, k2, d_hat, c, e1, e2, alpha_1, alpha_2, alpha_d, dt: float, box=None, clip=np.clip):
    """One forward-Euler step of Eqs. (15)-(16) over ``dt`` (s), then the projection if ``box`` is given.

    Works on one axis's floats or on arrays alike. ``box = ((k1_lo, k1_hi), (k2_lo, k2_hi), d_max)``;
    ``clip(x, lo, hi)`` limits (:attr:`twin.core.lanes.FLOATS.clip` for floats).

    Returns
    -------
    k1, k2, d_hat
        The new values.
    """
    k1_dot, k2_dot, d_dot = learning_rates(c, e1, e2, alpha_1, alpha_2, alpha_d)
    k1 = k1 + dt * k1_dot
    k2 = k2 + dt * k2_dot
    d_hat = d_hat + dt * d_dot
    if box is not None:
        (lo1, hi1), (lo2, hi2), d_max = box
        k1, k2, d_hat = clip(k1, lo1, hi1), clip(k2, lo2, hi2), clip(d_hat, -d_max, d_max)
    return k1, k2, d_hat


def euler_update(k1, k2, d_hat, c, e1, e2, law: LawConstants):
    """:func:`euler_step` of both axes as arrays of shape ``(..., 2)`` with the constants of ``law``."""
    box = None if law.d_max is None else (law.k1_box, law.k2_box, law.d_max)
    return euler_step(k1, k2, d_hat, c, e1, e2, law.alpha_1, law.alpha_2, law.alpha_d, law.dt, box, np.clip)


def filter_coefficient(cutoff_hz: float, dt: float) -> float:
    """``beta = 1 - exp(-2 pi f_c dt)``: a first-order low-pass at ``f_c`` Hz sampled every ``dt`` s."""
    return 1.0 - math.exp(-2.0 * math.pi * cutoff_hz * dt)


def low_pass(x, y_prev, beta: float):
    """One step of the first-order low-pass: ``y_prev + beta (x - y_prev)``."""
    return y_prev + beta * (x - y_prev)


def filtered_difference(e2, e2_prev, y_prev, dt: float, beta: float):
    """Low-passed finite difference of the rate error, ``low_pass((e2 - e2_prev)/dt, y_prev)``, rad/s^2."""
    return y_prev + beta * ((e2 - e2_prev) / dt - y_prev)


@dataclass
class LearningState:
    """What the law carries from one sample to the next; arrays of shape ``(..., 2)``.

    Attributes
    ----------
    k1, k2, d_hat : ndarray
        Gains and estimate to be used at the next sample.
    e2_prev : ndarray
        Rate error of the previous sample, rad/s (meaningless until ``primed``).
    e2dot : ndarray
        Last acceleration-error value (filter output), rad/s^2.
    e1f, e2f : ndarray
        Low-passed errors (used with ``filter_errors`` only).
    primed : bool
        False until the first sample has been seen.
    """

    k1: np.ndarray
    k2: np.ndarray
    d_hat: np.ndarray
    e2_prev: np.ndarray
    e2dot: np.ndarray
    e1f: np.ndarray
    e2f: np.ndarray
    primed: bool = False

    @classmethod
    def initial(cls, cfg: LearningConfig, batch_shape: tuple = ()) -> "LearningState":
        """Initial gains and estimate of ``cfg``, broadcast to ``batch_shape + (2,)``."""
        shape = tuple(batch_shape) + (2,)

        def both(k):
            return np.broadcast_to(np.array([getattr(cfg.pitch, k), getattr(cfg.yaw, k)], dtype=float), shape).copy()
        return cls(k1=both("k1_0"), k2=both("k2_0"), d_hat=both("d_hat_0"), e2_prev=np.zeros(shape),
                   e2dot=np.zeros(shape), e1f=np.zeros(shape), e2f=np.zeros(shape))


@dataclass
class StepResult:
    """One sample of the law: the voltages and what produced them (all shapes ``(..., 2)``)."""

    volts: np.ndarray
    u: np.ndarray
    k1: np.ndarray
    k2: np.ndarray
    d_hat: np.ndarray
    c: np.ndarray
    e2dot: np.ndarray


def _axis_step(law: LawConstants, i: int, x1, x2, r, r_dot, r_ddot, acc, prev, f, g, k1, k2, d_hat,
               k1_des, k2_des, alpha_1, alpha_2, alpha_d, box, clip, zero):
    """One axis of :func:`learning_step` (floats or arrays): ``(u, c, e2, e2dot, e1f, e2f, k1, k2, d_hat)``."""
    e1, e2 = tracking_errors(r, r_dot, x1, x2)                                   # Eqs. (8)-(9)
    if acc is not None:
        e2dot = r_ddot - acc
    elif prev is not None:
        e2dot = filtered_difference(e2, prev[0], prev[1], law.dt, law.beta)
    else:
        e2dot = zero
    ce1, ce2, e1f, e2f = e1, e2, None, None
    if law.filter_errors:
        if prev is not None:   # the cost on low-passed errors, centred where the difference is
            e1f, e2f = low_pass(e1, prev[2], law.beta), low_pass(e2, prev[3], law.beta)
            ce1, ce2 = 0.5 * (e1f + prev[2]), 0.5 * (e2f + prev[3])
        else:
            e1f, e2f = e1, e2
    c = cost(e2dot, ce1, ce2, k1_des, k2_des)                                    # Eq. (13)
    u = control_input(f, g, e1, e2, r_ddot, k1, k2, d_hat)                       # Eq. (10)
    k1n, k2n, dhn = euler_step(k1, k2, d_hat, c, ce1, ce2, alpha_1, alpha_2, alpha_d, law.dt, box, clip)  # (15)-(16)
    return u, c, e2, e2dot, e1f, e2f, k1n, k2n, dhn


def learning_step(state: LearningState, law: LawConstants, belief: ParamSet, K_inv: np.ndarray,
                  angles, rates, r, r_dot, r_ddot, accel=None) -> StepResult:
    """One control sample of the learning law; advances ``state`` in place.

    The law is written once, on per-axis quantities, and evaluated on floats for one rollout
    (arrays of shape ``(2,)``) or on arrays for a batch (``(n, 2)``): :mod:`twin.core.lanes`.

    Parameters
    ----------
    state : LearningState
    law : LawConstants
    belief : ParamSet
        The controller's model (for ``f``, ``g``); ``K_inv`` is its ``inv(K)``.
    angles, rates : ndarray, shape (..., 2)
        Measured (theta, psi) and their rates, rad and rad/s.
    r, r_dot, r_ddot : ndarray, shape (..., 2) or (2,)
        Reference and its derivatives.
    accel : ndarray or None
        True acceleration (rad/s^2), needed when ``law.true_accel``: ``e2_dot = r_ddot - accel``.

    Returns
    -------
    StepResult
        Voltages of this sample and the gains, estimate, cost and ``e2_dot`` that produced them.
    """
    lane = lane_of(angles, rates, state.k1)
    sp = lane.split
    x1, x2 = sp(angles), sp(rates)
    r, r_dot, r_ddot = sp(r), sp(r_dot), sp(r_ddot)
    acc = sp(accel) if law.true_accel else None
    primed = state.primed
    if primed:
        e2_prev, e2dot_prev, e1f_prev, e2f_prev = sp(state.e2_prev), sp(state.e2dot), sp(state.e1f), sp(state.e2f)
    k1, k2, d_hat = sp(state.k1), sp(state.k2), sp(state.d_hat)
    k1_des, k2_des, alpha, boxes = law.per_axis()
    a1, b1, a2, b2 = inertia_bias(belief, x1[0], x2[0], x2[1], lane)             # Eq. (7), the belief's
    f, g = (a2 / a1, b2 / b1), (1.0 / a1, 1.0 / b1)
    zero = 0.0 if lane is FLOATS else np.zeros_like(x1[0])
    axes = []
    for i in (0, 1):                                                             # pitch, yaw
        prev = (e2_prev[i], e2dot_prev[i], e1f_prev[i], e2f_prev[i]) if primed else None
        axes.append(_axis_step(law, i, x1[i], x2[i], r[i], r_dot[i], r_ddot[i], acc[i] if acc else None, prev,
                               f[i], g[i], k1[i], k2[i], d_hat[i], k1_des[i], k2_des[i], *alpha[i], boxes[i],
                               lane.clip, zero))
    (up, cp, e2p, e2dp, n1p, n2p, nk1p, nk2p, ndhp), (uy, cy, e2y, e2dy, n1y, n2y, nk1y, nk2y, ndhy) = axes
    (m00, m01), (m10, m11) = K_inv.tolist()
    vp, vy = m00 * up + m01 * uy, m10 * up + m11 * uy                            # Eq. (3) inverted
    if law.filter_errors:
        state.e1f, state.e2f = lane.join(n1p, n1y), lane.join(n2p, n2y)
    res = StepResult(lane.join(vp, vy), lane.join(up, uy), state.k1, state.k2, state.d_hat,
                     lane.join(cp, cy), lane.join(e2dp, e2dy))
    state.k1, state.k2, state.d_hat = lane.join(nk1p, nk1y), lane.join(nk2p, nk2y), lane.join(ndhp, ndhy)
    state.e2_prev = lane.join(e2p, e2y)
    state.e2dot = res.e2dot
    state.primed = True
    return res


# -- the Controller ----------------------------------------------------------------------------------
class LearningController:
    """The paper's simple learning controller behind the :class:`controllers.base.Controller` interface.

    Parameters
    ----------
    belief : ParamSet
        The controller's model of the helicopter (``paper`` or ``estimated``), for ``f``, ``g`` and
        ``K`` of Eqs. (3) and (10).
    control_period : float
        Seconds between updates (the Euler step of Eqs. (15)-(16) and the difference step).
    config : LearningConfig, optional
        Defaults to the paper's simulation values.
    n : int, optional
        Rollouts of the batch engine: the law then runs on arrays with a leading axis of ``n``
        (measurements, references broadcast) and :meth:`internals` gives arrays of shape ``(n,)``.
        None (default) for one run.

    Attributes
    ----------
    stability : controllers.stability.StabilityReport
        Eq. (24) for this configuration; a :class:`~controllers.stability.StabilityWarning` is
        issued on construction when a margin is not positive.

    Raises
    ------
    UserError
        For a bad control period, or (at the first update) for ``accel_source='true'`` on a plant
        that gives no acceleration.
    """

    name = "learning"

    def __init__(self, belief: ParamSet, control_period: float, config: LearningConfig | None = None,
                 n: int | None = None):
        if not (isinstance(control_period, (int, float)) and math.isfinite(control_period) and control_period > 0):
            raise UserError(f"learning controller: control period must be a positive number of seconds, got {control_period!r}.")
        self.n = n
        self.belief = belief
        self.control_period = float(control_period)
        self.config = config if config is not None else LearningConfig()
        self._law = LawConstants.from_config(self.config, self.control_period)
        self._K_inv = np.linalg.inv(belief.K)
        self.stability = check_stability(self.config, warn=False)
        if not self.stability.satisfied:
            warnings.warn(self.stability.message(), StabilityWarning, stacklevel=2)
        self.reset()

    def set_config(self, config: LearningConfig) -> None:
        """Change the configuration mid-run (a live tuning), keeping the learned gains and estimate.

        The law's constants (desired gains, rates, filter, bounds) are rebuilt; ``k_i`` and
        ``d_hat`` go on from their present values (projected onto new bounds, if any). The
        initial values of the new config take effect at the next :meth:`reset`.
        """
        self.config = config
        self._law = LawConstants.from_config(config, self.control_period)
        self.stability = check_stability(config, warn=False)
        s = self._state
        if self._law.d_max is not None:
            s.k1 = np.clip(s.k1, *self._law.k1_box)
            s.k2 = np.clip(s.k2, *self._law.k2_box)
            s.d_hat = np.clip(s.d_hat, -self._law.d_max, self._law.d_max)

    @property
    def needs_accel(self) -> bool:
        """True for ``accel_source = 'true'``: :meth:`update` reads ``measurement.accel``."""
        return self._law.true_accel

    @property
    def law(self) -> LawConstants:
        """The law's constants at this control period (rebuilt by :meth:`set_config`)."""
        return self._law

    def export_state(self) -> dict:
        """What the law carries from one sample to the next (:class:`LearningState`'s fields), copies."""
        s = self._state
        out = {f: np.array(getattr(s, f), dtype=float) for f in ("k1", "k2", "d_hat", "e2_prev", "e2dot", "e1f", "e2f")}
        out["primed"] = s.primed
        return out

    def import_state(self, state: dict) -> None:
        """Go on from ``state``: the keys of :meth:`export_state`, and optionally the last sample as
        recorded (``internals``: the :meth:`internals` dict, ``v_cmd``: its voltages, ``u``: Eq. (10)'s
        input), so that :meth:`internals` reports it."""
        s = self._state
        for f in ("k1", "k2", "d_hat", "e2_prev", "e2dot", "e1f", "e2f"):
            if f in state:
                setattr(s, f, np.array(state[f], dtype=float))
        if "primed" in state:
            s.primed = bool(state["primed"])
        i = state.get("internals")
        if i:
            a = np.array
            self._last = StepResult(a(state["v_cmd"], dtype=float), a(state["u"], dtype=float),
                                    a((i["k_p1"], i["k_y1"])), a((i["k_p2"], i["k_y2"])), a((i["dhat_p"], i["dhat_y"])),
                                    a((i["c_p"], i["c_y"])), a((i["e2dot_p"], i["e2dot_y"])))

    def set_learned(self, quantity: str, axis: str, value: float) -> None:
        """Overwrite one learned quantity mid-run (a live tuning from a ground station).

        Parameters
        ----------
        quantity : {'k1', 'k2', 'd_hat'}
        axis : {'pitch', 'yaw'}
        value : float
            1/s^2, 1/s or rad/s^2; projected onto the bounds when they are on. The law goes on
            learning from it at the next sample.
        """
        if quantity not in ("k1", "k2", "d_hat") or axis not in AXES:
            raise ValueError(f"no learned quantity {quantity!r} on axis {axis!r}")
        if not math.isfinite(value):
            raise ValueError(f"learned {quantity} must be finite, got {value}")
        i = AXES.index(axis)
        if self._law.d_max is not None:
            lo, hi = {"k1": self._law.k1_box, "k2": self._law.k2_box,
                      "d_hat": (-self._law.d_max, self._law.d_max)}[quantity]
            value = float(np.clip(value, np.broadcast_to(lo, (2,))[i], np.broadcast_to(hi, (2,))[i]))
        getattr(self._state, quantity)[i] = float(value)

    def tunables(self) -> dict[str, tuple[float, float, float, str]]:
        """The live parameters: ``{name: (value, lo, hi, doc)}`` (names at most 16 characters).

        Per axis (``P`` pitch, ``Y`` yaw): the gains and estimate in force now (``K_P1``, ``K_P2``,
        ``DHAT_P``: setting one changes the learned state itself), the desired gains of Eq. (13)
        (``KDES_P1``, ``KDES_P2``) and the learning rates of Eqs. (15)-(16) (``ALPHA_P1``,
        ``ALPHA_P2``, ``ALPHA_PD``: setting one changes the law from then on). ``fly`` and the vehicle
        serve them over the MAVLink parameter protocol.
        """
        g, out = self.gains(), {}
        for tag, axis in (("P", "pitch"), ("Y", "yaw")):
            low, ax = tag.lower(), getattr(self.config, axis)
            out[f"K_{tag}1"] = (g[f"k_{low}1"], 0.0, 1e5, f"{axis} gain k1 in force, 1/s^2")
            out[f"K_{tag}2"] = (g[f"k_{low}2"], 0.0, 1e5, f"{axis} gain k2 in force, 1/s")
            out[f"DHAT_{tag}"] = (g[f"dhat_{low}"], -1e3, 1e3, f"{axis} disturbance estimate in force, rad/s^2")
            out[f"KDES_{tag}1"] = (float(ax.k1_des), 1e-6, 1e5, f"{axis} desired gain k1_des, 1/s^2")
            out[f"KDES_{tag}2"] = (float(ax.k2_des), 1e-6, 1e5, f"{axis} desired gain k2_des, 1/s")
            for attr, name in (("alpha_1", f"ALPHA_{tag}1"), ("alpha_2", f"ALPHA_{tag}2"), ("alpha_d", f"ALPHA_{tag}D")):
                out[name] = (float(getattr(ax, attr)), 0.0, 1e4, f"{axis} learning rate {attr}")
        return out

    def tune(self, name: str, value: float) -> None:
        """Set one live parameter of :meth:`tunables` from the next update on.

        Raises
        ------
        ValueError
            For an unknown name or a value the configuration refuses.
        """
        kinds = {"K": {"1": "k1", "2": "k2"}, "DHAT": None}
        head, _, rest = name.partition("_")
        if not rest or rest[0] not in "PY":
            raise ValueError(f"the learning controller has no parameter {name!r}")
        axis, suffix = ("pitch" if rest[0] == "P" else "yaw"), rest[1:]
        if head in kinds and (head == "DHAT" and suffix == "" or head == "K" and suffix in ("1", "2")):
            self.set_learned("d_hat" if head == "DHAT" else kinds["K"][suffix], axis, float(value))
            return
        attr = {("KDES", "1"): "k1_des", ("KDES", "2"): "k2_des", ("ALPHA", "1"): "alpha_1",
                ("ALPHA", "2"): "alpha_2", ("ALPHA", "D"): "alpha_d"}.get((head, suffix))
        if attr is None:
            raise ValueError(f"the learning controller has no parameter {name!r}")
        try:
            ax = dataclasses.replace(getattr(self.config, axis), **{attr: float(value)})
            self.set_config(dataclasses.replace(self.config, **{axis: ax}))
        except UserError as exc:
            raise ValueError(str(exc)) from None

    def reset(self) -> None:
        """Back to the initial gains and estimate; forget the previous rate error."""
        shape = () if self.n is None else (self.n,)
        self._state = LearningState.initial(self.config, shape)
        z = np.zeros(shape + (2,))
        self._last = StepResult(z, z, self._state.k1.copy(), self._state.k2.copy(), self._state.d_hat.copy(), z, z)

    def update(self, t: float, measurement, reference) -> np.ndarray:
        """Voltages (V_p, V_y) of Eqs. (10) and (3) for this sample; then Eqs. (15)-(16) advance."""
        r, r_dot, r_ddot = reference
        accel = None
        if self._law.true_accel:
            accel = getattr(measurement, "accel", None)
            if accel is None:
                raise UserError("the learning controller's accel_source 'true' needs the plant's true acceleration, "
                                "which this plant does not report; use accel_source 'filtered-difference'.")
        res = learning_step(self._state, self._law, self.belief, self._K_inv,
                            measurement.angles, measurement.rates, r, r_dot, r_ddot, accel)
        self._last = res
        return res.volts

    def internals(self) -> dict[str, float]:
        """Gains, estimates, cost and acceleration error of the last sample (keys :data:`INTERNAL_KEYS`).

        ``k_*`` and ``dhat_*`` are the values that produced the last voltages; ``c_*`` (rad/s^2) is
        that sample's cost and ``e2dot_*`` (rad/s^2) its acceleration error.
        """
        s = self._last
        if self.n is None:
            k1, k2, d, c, e = s.k1.tolist(), s.k2.tolist(), s.d_hat.tolist(), s.c.tolist(), s.e2dot.tolist()
        else:
            k1, k2, d, c, e = (a.T for a in (s.k1, s.k2, s.d_hat, s.c, s.e2dot))
        return {"k_p1": k1[0], "k_p2": k2[0], "k_y1": k1[1], "k_y2": k2[1], "dhat_p": d[0], "dhat_y": d[1],
                "c_p": c[0], "c_y": c[1], "e2dot_p": e[0], "e2dot_y": e[1]}

    def gains(self) -> dict[str, float]:
        """The gains and estimate to be used at the next sample (after the last update)."""
        s = self._state
        return {"k_p1": float(s.k1[0]), "k_p2": float(s.k2[0]), "k_y1": float(s.k1[1]), "k_y2": float(s.k2[1]),
                "dhat_p": float(s.d_hat[0]), "dhat_y": float(s.d_hat[1])}

    def config_dict(self) -> dict:
        """Run metadata: the configuration, the belief's name, the period and the Eq. (24) margins."""
        return {"controller": self.name, "belief": self.belief.name, "control_period_s": self.control_period,
                "learning": self.config.to_dict(),
                "stability_margin": {ax: getattr(self.stability, ax).margin for ax in AXES}}
