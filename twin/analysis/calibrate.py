"""Calibrating the stand model from real logs by simulation error, with 95 % intervals.

What is fitted. The free parameters of the base set's fidelity (:mod:`twin.analysis.stand_models`;
``--free`` overrides), the rest held at the base set's values. What is minimised is the *simulation*
error: every experiment is simulated open loop over its whole window from its first measured state
under its logged voltages (clipped to the set's ``v_max``, as the amplifier does), and the predicted
angles, rates and rotor speeds are compared with the measured ones at every sample. A one-step-ahead
(equation) error would fit the accelerations and let errors grow unchecked over an experiment; the
simulation error is the figure a replay shows. A steady-state table (rotor speed and equilibrium
pitch per voltage) adds its residuals through the model's own steady state.

Closed-loop runs. A log given with the controller that ran it (``LOG@CONTROLLER`` on the command
line) is simulated in closed loop instead, as :mod:`twin.analysis.closed_loop_replay` runs it: the
controller (one instance per log, all the fit's parameter vectors at once as a batch) follows the
log's reference from its first state, seeing the model's state through the stand's state filter
(:data:`FIT_SENSORS`: without the encoders' rounding, which the replays keep), its commands clipped
at ``v_max``. Its residuals are the
estimates the twin's controller saw against the log's (the stand's estimates of the same kind) and
the twin's voltage commands against the logged ones: a closed-loop run's steady voltages are the
static torque maps' clearest evidence, which an open-loop replay of the same run cannot use (its yaw
walks off once it leaves the dry-friction band). The fit's step is then the log's sample period.

Weights. Each residual is divided by a scale per column (:data:`SCALES`: the target accuracy's
order, so that an error of one scale costs the same in every column) and by the square root of the
experiment's number of residuals, so every experiment (and the table) weighs the same whatever its
length. A closed-loop run adds the difference of its steady voltages (means over the last 10 s), twin
against stand, over 0.5 V (:data:`STEADY_VOLTS_SCALE`), weighing as one more experiment.

Which closed-loop runs to fit. A law with a discontinuous or non-Lipschitz integral action (the
thesis' robustified finite-time laws) makes the simulated run, and so the cost, jump under the
smallest change of a parameter (docs/real-stand.md has the figures): the Jacobian is then noise. Fit
runs of smooth laws (PD, PID, the continuous finite-time law) and hold the others out.

How. :func:`scipy.optimize.least_squares` (trust-region reflective, within the bounds), the Jacobian
by forward differences computed as one batch: the current point and one neighbour per free
parameter are simulated together for every experiment (``(n_free + 1) * n_experiments`` rollouts
of the model's vectorised step), which costs about as much as one rollout per experiment in numpy.

Intervals. ``cov = s^2 (J^T J)^-1`` at the optimum, with ``s^2`` the weighted residual variance
inflated by the residuals' correlation length (a time series' neighbouring residuals are not
independent: Bartlett's ``1 + 2 sum rho_k`` over the lags before the autocorrelation first turns
negative, averaged over the experiments), and 1.96 standard deviations either side. They say how
well the data fix each number *given the model*; they do not cover the model's own error.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from controllers.registry import make_controller
from twin.analysis.calibration_inputs import ClosedLoopLog, SteadyTable
from twin.analysis.closed_loop_replay import sample_period
from twin.analysis.stand_models import Free, adapter_for
from twin.analysis.step_response import STEADY_WINDOW_S
from twin.analysis.sweep_draws import uncertainty_comment
from twin.core import params as paramsets
from twin.core.errors import UserError
from twin.core.measurement import Measurement
from twin.core.params import ParamSet
from twin.io.reallogs.reallog import MEASURED, RealLog
from twin.plants.sensors import Realism, SensorModel

#: Residual scale per column: an error this large costs 1 (rad, rad/s).
SCALES = {"pitch_rad": 0.05, "yaw_rad": 0.1, "pitch_rate_rad_s": 0.1, "yaw_rate_rad_s": 0.1,
          "main_rotor_speed_rad_s": 5.0, "tail_rotor_speed_rad_s": 5.0, "v_main_V": 1.0, "v_tail_V": 1.0}
#: A closed-loop run's compared columns besides the measured ones: the controller's commands, V.
COMMAND_COLUMNS = ("v_main_V", "v_tail_V")
#: Scale of a closed-loop run's steady-voltage residual, V: the closed-loop target (:data:`twin.analysis.calibration_quality.TARGET_STEADY_VOLTS`).
STEADY_VOLTS_SCALE = 0.5
#: Steady-state table residual scales: rotor speed (rad/s) and equilibrium pitch (rad).
STEADY_SCALES = (5.0, 0.02)
#: Integration step of the fit's simulations, s (the twin's 1 ms is checked against it in the report).
DEFAULT_STEP_S = 2e-3
#: A residual where a rollout diverged (NaN): large, finite, so the optimizer backs off.
DIVERGED = 1e3
Z95 = 1.959963984540054


# -- simulating every experiment at once ---------------------------------------------------------------
#: The sensors of a closed-loop run in the fit: the stand's state filter on the exact angles. The encoders'
#: rounding is left out here (and kept in every replay that judges the fit): it makes the cost piecewise
#: constant in the parameters at the scale of a finite-difference step, which the Jacobian cannot follow.
FIT_SENSORS = Realism(estimator="lowpass2")


class _Loop:
    """One closed-loop log's controller and sensors, for ``nb`` parameter vectors at once."""

    def __init__(self, base: ParamSet, controller: str, nb: int, h: float):
        self.controller = make_controller(controller, base, h, n=nb)
        self.sensors = SensorModel(FIT_SENSORS, h)


class Simulator:
    """Simulation of many logs with many parameter vectors in one batch: open loop on a log's voltages,
    or in closed loop with the controller that ran it.

    Parameters
    ----------
    adapter : stand model adapter
    base : ParamSet
        Also what a closed-loop log's model-based controller is designed on (the thesis' controllers
        carry their own model inversion).
    free : list of Free
    logs : list of RealLog
    step_s : float
        Integration step, s.
    controllers : list of str or None, optional
        Per log, the registered controller that ran it (closed loop) or None (open loop).

    Raises
    ------
    UserError
        A closed-loop log whose sample period is not the step: its controller runs at its own period.
    """

    def __init__(self, adapter, base: ParamSet, free, logs, step_s: float = DEFAULT_STEP_S, controllers=None):
        self.adapter, self.base, self.free, self.logs, self.h = adapter, base, list(free), list(logs), step_s
        self.controllers = list(controllers) if controllers is not None else [None] * len(self.logs)
        self.names = [f.name for f in self.free]
        n_steps = [int(math.ceil(log.duration / step_s - 1e-9)) for log in self.logs]
        self.n = max(n_steps) if n_steps else 0
        grid = np.arange(self.n) * step_s
        self.volts = np.empty((self.n, len(self.logs), 2))
        for e, log in enumerate(self.logs):
            k = np.searchsorted(log.t - log.t[0], grid + 1e-9, side="right") - 1
            self.volts[:, e] = np.clip(log.volts[np.clip(k, 0, len(log.t) - 1)], -base.v_max, base.v_max)
            if self.controllers[e] is not None:
                period = sample_period(log)
                if abs(period - step_s) > 1e-9 * step_s:
                    raise UserError(f"{log.source}: a closed-loop log sampled every {period * 1e3:g} ms is fitted at "
                                    f"its controller's own period; give --step-ms {period * 1e3:g} (not "
                                    f"{step_s * 1e3:g}).")
        self.positions = [(log.t - log.t[0]) / step_s for log in self.logs]
        self.steps = 0

    def columns(self, log: RealLog) -> list[str]:
        """Compared columns of ``log``: the measured ones the model predicts, and a closed-loop log's commands."""
        cols = [c for c in MEASURED if c in log.measured and MEASURED[c] < self.adapter.state_size]
        e = self._index(log)
        if e is not None and self.controllers[e] is not None:
            cols = [c for c in cols if MEASURED[c] < 4] + list(COMMAND_COLUMNS)
        return cols

    def _index(self, log) -> int | None:
        for e, x in enumerate(self.logs):
            if x is log:
                return e
        return None

    def run(self, values: np.ndarray) -> list[dict]:
        """Predictions for each log: column -> array (n_samples, n_points); ``values`` (n_points, n_free)."""
        values = np.atleast_2d(values)
        nb, E = values.shape[0], len(self.logs)
        p = self.adapter.batch(self.base, self.names, np.tile(values, (E, 1)))
        x = np.concatenate([np.repeat(self.adapter.initial_state(log, self.base)[None, :], nb, axis=0)
                            for log in self.logs])
        states = np.empty((self.n + 1,) + x.shape)
        states[0] = x
        closed = [(e, _Loop(self.base, name, nb, self.h)) for e, name in enumerate(self.controllers) if name is not None]
        seen = {e: np.full((self.n + 1, nb, 6), np.nan) for e, _ in closed}   # estimates (4) and commands (2)
        meas = {}
        for e, loop in closed:
            rows = slice(e * nb, (e + 1) * nb)
            loop.controller.reset()
            meas[e] = loop.sensors.reset(x[rows, :2], x[rows, 2:4])
        v_max = self.base.v_max
        with np.errstate(all="ignore"):
            for k in range(self.n + 1):
                v = np.repeat(self.volts[min(k, self.n - 1)], nb, axis=0)
                for e, loop in closed:
                    log = self.logs[e]
                    if k >= len(log.t):
                        continue
                    rows = slice(e * nb, (e + 1) * nb)
                    if k > 0:
                        meas[e] = loop.sensors.measure(x[rows, :2], x[rows, 2:4])
                    angles, rates = meas[e]
                    ref = np.broadcast_to(log.reference[k], (nb, 2))
                    zero = np.zeros((nb, 2))
                    cmd = np.asarray(loop.controller.update(k * self.h, Measurement(k * self.h, angles, rates),
                                                            (ref, zero, zero)), dtype=float)
                    seen[e][k] = np.concatenate([angles, rates, cmd], axis=1)
                    v[rows] = np.clip(np.where(np.isfinite(cmd), cmd, 0.0), -v_max, v_max)
                if k == self.n:
                    break
                x = self.adapter.step(p, x, v, self.h)
                states[k + 1] = x
        self.steps += self.n * x.shape[0]
        out = []
        for e, log in enumerate(self.logs):
            pos = self.positions[e]
            lo = np.clip(np.floor(pos).astype(int), 0, self.n)
            hi = np.clip(lo + 1, 0, self.n)
            w = (pos - lo)[:, None]
            rows = slice(e * nb, (e + 1) * nb)
            pred = {}
            for c in self.columns(log):
                if e in seen:
                    j = MEASURED[c] if c in MEASURED else 4 + COMMAND_COLUMNS.index(c)
                    a, b = seen[e][lo, :, j], seen[e][hi, :, j]
                else:
                    j = MEASURED[c]
                    a, b = states[lo, rows, j], states[hi, rows, j]
                pred[c] = (1.0 - w) * a + w * b
            out.append(pred)
        return out


def observed(log: RealLog, column: str) -> np.ndarray:
    """What ``log`` recorded in a compared column: a measured one, or a commanded voltage (V)."""
    if column in COMMAND_COLUMNS:
        return log.volts[:, COMMAND_COLUMNS.index(column)]
    return log.measured[column]


# -- the fit -------------------------------------------------------------------------------------------
@dataclass
class Calibration:
    """A finished calibration.

    Attributes
    ----------
    params : ParamSet
        The calibrated set (sources say the command, data and interval of each number).
    base : ParamSet
    free : list of Free
    value, std, lower95, upper95 : ndarray
        Per free parameter, SI.
    correlation : ndarray
        Correlation matrix of the estimates.
    controllers : dict
        Log name -> the controller it was simulated with in closed loop (the logs not named ran open loop).
    """

    params: ParamSet
    base: ParamSet
    free: list
    value: np.ndarray
    std: np.ndarray
    lower95: np.ndarray
    upper95: np.ndarray
    correlation: np.ndarray
    cost: float
    initial_cost: float
    iterations: int
    n_residuals: int
    inflation: float
    fit_logs: list
    holdout_logs: list
    tables: list
    step_s: float
    wall_time_s: float
    status: str
    record: dict = field(default_factory=dict)
    controllers: dict = field(default_factory=dict)

    def save(self, path: str | Path) -> Path:
        """Write the calibrated set to ``path`` (:func:`twin.core.params.save`'s TOML), followed by the fit's
        estimates, standard deviations and correlations (:func:`twin.analysis.sweep_draws.uncertainty_comment`:
        what ``aero-twin sweep --from-calibration`` draws from)."""
        path = Path(path)
        path.write_text(paramsets.to_toml(self.params)
                        + uncertainty_comment([f.name for f in self.free], self.value, self.std, self.correlation))
        return path

    def parameter_rows(self) -> list[dict]:
        """One row per free parameter: name, base value, fitted value, std, 95 % interval."""
        flat = self.base.flat_values()
        return [{"name": f.name, "base": flat[f.name], "value": float(v), "std": float(s),
                 "lower95": float(lo), "upper95": float(hi)}
                for f, v, s, lo, hi in zip(self.free, self.value, self.std, self.lower95, self.upper95)]


def _steady_residuals(adapter, base, names, values, tables) -> np.ndarray:
    """Residuals of the steady-state tables, shape (n_points, n)."""
    out = []
    for tab in tables:
        parts, count = [], 0
        for motor, rows in tab.rows.items():
            p = adapter.batch(base, names, values[:, None, :])
            with np.errstate(all="ignore"):
                omega, theta = adapter.steady(p, motor, rows[None, :, 0])
            theta = np.broadcast_to(theta, (values.shape[0], len(rows)))
            parts.append((theta - rows[None, :, 2]) / STEADY_SCALES[1])
            count += len(rows)
            if omega is not None:
                omega = np.broadcast_to(omega, (values.shape[0], len(rows)))
                parts.append((omega - rows[None, :, 1]) / STEADY_SCALES[0])
                count += len(rows)
        out.append(np.concatenate(parts, axis=1) / math.sqrt(count))
    return np.concatenate(out, axis=1) if out else np.zeros((values.shape[0], 0))


def residuals_of(sim: Simulator, preds: list[dict]) -> np.ndarray:
    """Weighted simulation residuals, shape (n_points, n).

    A closed-loop run adds its steady voltages (:func:`steady_window`): the means of the twin's and the
    stand's commands there, their difference over :data:`STEADY_VOLTS_SCALE`, the two together weighing
    as one experiment. The time series of the commands carry them too, but under the transient of the
    step (commands of 36 V, clipped) and a controller's chatter they weigh little.
    """
    parts = []
    for e, (log, pred) in enumerate(zip(sim.logs, preds)):
        cols = sim.columns(log)
        count = sum(len(log.t) for _ in cols)
        for c in cols:
            parts.append((pred[c] - observed(log, c)[:, None]).T / SCALES[c] / math.sqrt(count))
        if sim.controllers[e] is not None:
            w = steady_window(log)
            for c in COMMAND_COLUMNS:
                d = pred[c][w].mean(axis=0) - observed(log, c)[w].mean()
                parts.append((d / STEADY_VOLTS_SCALE / math.sqrt(len(COMMAND_COLUMNS)))[:, None])
    r = np.concatenate(parts, axis=1) if parts else np.zeros((1, 0))
    return np.where(np.isfinite(r), r, DIVERGED)


def steady_window(log: RealLog) -> np.ndarray:
    """The samples of a closed-loop run's steady state: its last
    :data:`twin.analysis.step_response.STEADY_WINDOW_S` (where the step-response figures take their means)."""
    return log.t >= log.t[-1] - STEADY_WINDOW_S


def correlation_inflation(sim: Simulator, preds: list[dict]) -> float:
    """Bartlett's ``1 + 2 sum rho_k`` of the residual series (up to the first negative lag), mean over columns."""
    factors = []
    for log, pred in zip(sim.logs, preds):
        for c in sim.columns(log):
            r = pred[c][:, 0] - observed(log, c)
            r = r - r.mean()
            denom = float(np.dot(r, r))
            if denom <= 0 or len(r) < 4:
                continue
            ac = np.correlate(r, r, mode="full")[len(r) - 1:] / denom
            neg = np.nonzero(ac[1:] <= 0)[0]
            k = int(neg[0]) if len(neg) else len(ac) - 1
            factors.append(1.0 + 2.0 * float(ac[1:k + 1].sum()))
    return float(np.mean(factors)) if factors else 1.0


def calibrate(base: ParamSet, fit_inputs: list, holdout: list, free: list | None = None,
              step_s: float = DEFAULT_STEP_S, max_evaluations: int = 60, progress=None,
              command: str = "aero-twin calibrate") -> Calibration:
    """Fit the free parameters of ``base``'s fidelity to ``fit_inputs`` by simulation error.

    Parameters
    ----------
    base : ParamSet
        Start point and the values of everything not fitted.
    fit_inputs : list of RealLog, ClosedLoopLog or SteadyTable
    holdout : list of RealLog or ClosedLoopLog
        Not fitted; carried in the result for the report (at least one).
    free : list of Free or of str, optional
        Default: the adapter's.
    step_s : float
        Integration step of the fit's simulations, s.
    max_evaluations : int
        Largest number of residual evaluations (each Jacobian is one more).
    progress : callable, optional
        ``progress(text)`` once per evaluation.
    command : str
        The command line, written into every fitted number's source.

    Raises
    ------
    UserError
        No held-out experiment, nothing to fit, an unknown free parameter, or a fit that cannot start.
    """
    try:
        from scipy.optimize import least_squares
    except ImportError:
        raise UserError("calibrate needs SciPy (its least_squares); install it with "
                        "pip install 'aero-twin[calibrate]' (or scripts/setup test).") from None

    say = progress or (lambda text: None)
    if not holdout:
        raise UserError("calibrate needs at least one held-out experiment (--holdout LOG): its errors are the "
                        "honest figure of the fit.")
    adapter = adapter_for(base)
    controllers = {x.name: x.controller for x in [*fit_inputs, *holdout] if isinstance(x, ClosedLoopLog)}
    logs = [x.log if isinstance(x, ClosedLoopLog) else x for x in fit_inputs if isinstance(x, (RealLog, ClosedLoopLog))]
    holdout = [x.log if isinstance(x, ClosedLoopLog) else x for x in holdout]
    tables = [x for x in fit_inputs if isinstance(x, SteadyTable)]
    if not logs:
        raise UserError("calibrate needs at least one time series to fit (a steady-state table alone cannot "
                        "fix frictions and inertia ratios).")
    known = {f.name: f for f in adapter.free}
    if free is None:
        free = list(adapter.free)
    else:
        chosen = []
        for f in free:
            if isinstance(f, Free):
                chosen.append(f)
                continue
            if f in known:
                chosen.append(known[f])
            elif f in base.flat_values():
                chosen.append(Free(f, 0.0, math.inf, max(abs(base.flat_values()[f]), 1e-6)))
            else:
                raise UserError(f"--free: '{f}' is not a parameter of set '{base.name}' (fidelity "
                                f"{adapter.fidelity}); the adapter frees {', '.join(known)} by default.")
        free = chosen
    names = [f.name for f in free]
    scale = np.array([f.scale for f in free])
    flat = base.flat_values()
    x0 = np.array([flat[n] for n in names]) / scale
    lo = np.array([f.lower for f in free]) / scale
    hi = np.array([f.upper for f in free]) / scale
    x0 = np.clip(x0, lo + 1e-12 * np.maximum(1, abs(lo)), hi - 1e-12 * np.maximum(1, abs(hi)))
    sim = Simulator(adapter, base, free, logs, step_s, [controllers.get(x.name) for x in logs])
    start = time.monotonic()
    n_eval = [0]
    cache: dict = {}

    def residual_batch(xs: np.ndarray) -> np.ndarray:
        vals = xs * scale
        r = residuals_of(sim, sim.run(vals))
        return np.concatenate([r, _steady_residuals(adapter, base, names, vals, tables)], axis=1)

    def fun(x):
        key = x.tobytes()
        if key not in cache:                 # the start point is evaluated once, before and by the solver
            cache.clear()
            cache[key] = residual_batch(x[None, :])[0]
            n_eval[0] += 1
            r = cache[key]
            say(f"evaluation {n_eval[0]} of at most {max_evaluations}: cost {0.5 * float(r @ r):.5g}, "
                f"{time.monotonic() - start:.0f} s")
        return cache[key]

    def jac(x):
        h = 1e-4 * np.maximum(1.0, np.abs(x))
        step = np.where(x + h <= hi, h, -h)
        pts = np.vstack([x[None, :], x[None, :] + np.diag(step)])
        r = residual_batch(pts)
        say(f"jacobian ({len(x)} neighbours at once), {time.monotonic() - start:.0f} s")
        return ((r[1:] - r[0]) / step[:, None]).T

    r0 = fun(x0)
    initial_cost = 0.5 * float(r0 @ r0)
    sol = least_squares(fun, x0, jac=jac, bounds=(lo, hi), method="trf", x_scale="jac",
                        max_nfev=max_evaluations, ftol=1e-8, xtol=1e-8, gtol=1e-10)
    value = sol.x * scale
    preds = sim.run(value[None, :])
    inflation = max(1.0, correlation_inflation(sim, preds))
    J = sol.jac * scale[None, :] ** -1   # d r / d value
    m, n = J.shape
    s2 = 2.0 * sol.cost / max(m - n, 1) * inflation
    try:
        cov = s2 * np.linalg.pinv(J.T @ J)
    except np.linalg.LinAlgError:
        cov = np.full((n, n), np.nan)
    std = np.sqrt(np.clip(np.diag(cov), 0, None))
    with np.errstate(all="ignore"):
        corr = cov / np.outer(std, std)
    lower, upper = value - Z95 * std, value + Z95 * std
    wall = time.monotonic() - start
    data = ", ".join([*(x.name + (f" (closed loop, {controllers[x.name]})" if x.name in controllers else "")
                        for x in logs), *(t.name for t in tables)])
    held = ", ".join(x.name for x in holdout)
    sources = dict(base.sources)
    for k in flat:
        if k not in names:
            src = base.sources.get(k, "")
            # a number the base set already says is held keeps its sentence (a refit does not nest them)
            sources[k] = src if src.startswith(("held", "not fitted")) else \
                f"held at the base set '{base.name}': {src}".rstrip(": ")
    for k, v, s in zip(names, value, std):
        sources[k] = (f"'aero-twin calibrate' (the command is in the description): fit by simulation error to "
                      f"{data} (held out: {held}); 95 % interval [{v - Z95 * s:.4g}, {v + Z95 * s:.4g}]")
    fitted = base.replace_flat({k: float(v) for k, v in zip(names, value)})
    fitted = dataclasses.replace(fitted, sources=sources)
    return Calibration(params=fitted, base=base, free=free, value=value, std=std, lower95=lower, upper95=upper,
                       correlation=corr, cost=float(sol.cost), initial_cost=initial_cost, iterations=int(sol.nfev),
                       n_residuals=int(m), inflation=float(inflation), fit_logs=logs, holdout_logs=list(holdout),
                       tables=tables, step_s=step_s, wall_time_s=wall, status=str(sol.message),
                       record={"fidelity": adapter.fidelity, "evaluations": n_eval[0], "jacobians": int(sol.njev or 0),
                               "rollout_steps": sim.steps}, controllers=controllers)
