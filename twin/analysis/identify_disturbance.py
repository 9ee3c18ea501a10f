"""Identify an added disturbance (a payload, extra friction) from one closed-loop run.

The run is simulated as it ran (:func:`twin.analysis.closed_loop_replay.closed_loop_replay`: its controller
against its reference, through the stand's sensors, on the MuJoCo twin with the disturbance in it), and the
disturbance's numbers are fitted by closed-loop simulation error, as :mod:`twin.analysis.calibrate` fits a
stand: the twin's estimates against the stand's and the twin's voltage commands against the logged ones,
each column over its scale (:data:`twin.analysis.calibrate.SCALES`).

- ``payload``: its mass, its place along the beam (x; on the beam's axis, y = z = 0) and its onset. The onset
  is first found on a grid (the cost is flat in it between samples), then refined with the others; a
  forward difference of 20 ms in it.
- ``friction``: the Coulomb and viscous parts on one axis (given, or the axis whose estimates the nominal twin
  misses the most, each over its scale), from the run's start.

The fit's runs see the twin through the stand's state filter without the encoders' rounding (as the
calibration's, :data:`twin.analysis.calibrate.FIT_SENSORS`); the RMS figures it reports are of runs with
the stand's own sensors. The 95 % intervals come from the Jacobian at the optimum, the residual variance inflated by the residuals'
correlation length (Bartlett's ``1 + 2 sum rho_k``), as the calibration's; they assume the model is right.
The use: one run of one controller on a loaded stand tells the load; the twin then predicts every other
controller on it (``replay LOG --controller NAME --disturbance FILE``).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from twin.analysis import step_response
from twin.analysis.calibrate import FIT_SENSORS, SCALES, Z95, observed
from twin.analysis.closed_loop_replay import COMPARED, VOLTS, closed_loop_replay
from twin.core.disturbance_file import ADDED_KINDS, AXES, AddedFriction, Payload
from twin.core.errors import UserError
from twin.core.params import ParamSet

#: The compared columns: the twin's estimates and its voltage commands, against the log's.
COLUMNS = tuple(COMPARED) + tuple(VOLTS)
#: Start of a payload's mass, kg, and of its place along the beam, m (the fit moves from here).
PAYLOAD_START = (0.02, 0.1)
#: Onsets tried on the grid before the fit (evenly spaced over the log after its step).
ONSET_GRID = 12
#: The onset's forward difference, s.
ONSET_STEP_S = 0.02


@dataclass
class Identified:
    """An identified disturbance, its intervals and how well it explains the run.

    Attributes
    ----------
    entry : Payload or AddedFriction
    names : list of str
        The fitted numbers, in the order of ``value``.
    value, std, lower95, upper95 : ndarray
    cost, initial_cost : float
        Half the sum of squared weighted residuals at the optimum and without the disturbance.
    rms : dict
        Column -> RMS of twin minus stand with the disturbance, and ``rms_nominal`` without it.
    record : dict
        What ran (log, controller, parameter set, plant, evaluations, wall time).
    """

    entry: object
    names: list
    value: np.ndarray
    std: np.ndarray
    lower95: np.ndarray
    upper95: np.ndarray
    cost: float
    initial_cost: float
    rms: dict = field(default_factory=dict)
    rms_nominal: dict = field(default_factory=dict)
    record: dict = field(default_factory=dict)

    def comments(self) -> list[str]:
        """Lines for the disturbance file: each number's 95 % interval, and what made it."""
        lines = [f"identified by {self.record.get('command', 'aero-twin calibrate --disturbance')}"]
        for n, v, lo, hi in zip(self.names, self.value, self.lower95, self.upper95):
            lines.append(f"{n} = {v:.5g}, 95 % interval [{lo:.4g}, {hi:.4g}]")
        return lines

    def to_json(self) -> dict:
        return {"entry": self.entry.to_dict(), "fitted": [
            {"name": n, "value": float(v), "std": float(s), "lower95": float(lo), "upper95": float(hi)}
            for n, v, s, lo, hi in zip(self.names, self.value, self.std, self.lower95, self.upper95)],
            "cost": self.cost, "cost_without": self.initial_cost, "rms": self.rms, "rms_without": self.rms_nominal,
            "record": self.record}


def _entry(kind: str, names: list, x: np.ndarray, axis: str | None, held: dict | None = None):
    v = {**(held or {}), **dict(zip(names, map(float, x)))}
    if kind == "payload":
        return Payload(max(v["mass_kg"], 1e-6), (v["x_m"], 0.0, 0.0), max(v["at_s"], 0.0))
    return AddedFriction(axis, max(v["coulomb_N_m"], 0.0), max(v["viscous_N_m_s"], 0.0), 0.0)


def _residuals(log, res) -> np.ndarray:
    parts = []
    for c in COLUMNS:
        if c in COMPARED and c not in log.measured:
            continue
        d = res.predicted[c] - observed(log, c)
        parts.append(np.where(np.isfinite(d), d, 1e3) / SCALES[c])
    r = np.concatenate(parts)
    return r / math.sqrt(len(r))


def _inflation(r: np.ndarray, n_cols: int) -> float:
    """Bartlett's ``1 + 2 sum rho_k`` up to the first negative lag, the mean over the columns' series."""
    out = []
    for s in np.array_split(r, n_cols):
        s = s - s.mean()
        den = float(s @ s)
        if den <= 0 or len(s) < 4:
            continue
        ac = np.correlate(s, s, mode="full")[len(s) - 1:] / den
        neg = np.nonzero(ac[1:] <= 0)[0]
        k = int(neg[0]) if len(neg) else len(ac) - 1
        out.append(1.0 + 2.0 * float(ac[1:k + 1].sum()))
    return max(1.0, float(np.mean(out))) if out else 1.0


def _make_fun(log, run, kind, axis, say, start, n_eval, held=None):
    """The weighted residuals of the run with the disturbance of ``x`` (cached by ``x``)."""
    cache = {}

    def fun(x, names):
        key = (x.tobytes(), tuple(names))
        if key not in cache:
            r = _residuals(log, run(_entry(kind, names, x, axis, held)))
            cache[key] = r
            say(f"evaluation {n_eval[0]}: {', '.join(f'{n} {v:.4g}' for n, v in zip(names, x))}: "
                f"cost {0.5 * float(r @ r):.5g}, {time.monotonic() - start:.0f} s")
        return cache[key]
    return fun


def _fit(fun, names, x0, lo, hi, steps, max_evaluations, least_squares):
    """least_squares on ``fun`` with forward differences of ``steps``; (solution, std, residuals)."""
    x0 = np.clip(x0, lo, hi)

    def jac(x):
        r = fun(x, names)
        cols = []
        for i, h in enumerate(steps):
            y = x.copy()
            h = h if y[i] + h <= hi[i] else -h
            y[i] += h
            cols.append((fun(y, names) - r) / h)
        return np.stack(cols, axis=1)

    sol = least_squares(lambda x: fun(x, names), x0, jac=jac, bounds=(lo, hi), method="trf",
                        max_nfev=max_evaluations, x_scale=np.maximum(steps * 10.0, np.abs(x0)), xtol=1e-6, ftol=1e-8)
    r = fun(sol.x, names)
    J = jac(sol.x)
    m, n = J.shape
    s2 = float(r @ r) / max(1, m - n) * _inflation(r * math.sqrt(len(r)), len(COLUMNS))
    try:
        std = np.sqrt(np.maximum(np.diag(np.linalg.inv(J.T @ J) * s2), 0.0))
    except np.linalg.LinAlgError:
        std = np.full(n, np.inf)
    return sol, std, r


def identify(log, controller: str, kind: str, params: ParamSet, *, axis: str | None = None, plant: str = "mujoco",
             position_m: float = PAYLOAD_START[1], max_evaluations: int = 40, progress=None,
             command: str = "aero-twin calibrate --disturbance") -> Identified:
    """Fit a ``kind`` disturbance to the closed-loop ``log`` of ``controller`` on the twin of ``params``.

    Raises
    ------
    UserError
        An unknown kind or axis, a log without a reference, SciPy missing.
    """
    try:
        from scipy.optimize import least_squares
    except ImportError:
        raise UserError("calibrate needs SciPy (its least_squares); install it with "
                        "pip install 'aero-twin[fit]'.") from None
    if kind not in ADDED_KINDS:
        raise UserError(f"--disturbance must be one of {', '.join(ADDED_KINDS)}, got {kind!r}.")
    if axis is not None and axis not in AXES:
        raise UserError(f"--axis must be 'pitch' or 'yaw', got {axis!r}.")
    say = progress or (lambda text: None)
    start = time.monotonic()
    n_eval = [0]

    def run(entry, realism=FIT_SENSORS):
        # the fit's runs see the model through the stand's filter without the encoders' rounding, which
        # would make the cost piecewise constant (the calibration's choice); the result is judged with it
        n_eval[0] += 1
        return closed_loop_replay(log, controller, params, plant, changes=[] if entry is None else [entry],
                                  realism=realism)

    nominal = run(None)
    r0 = _residuals(log, nominal)
    initial_cost = 0.5 * float(r0 @ r0)
    span = float(log.t[-1] - log.t[0])
    if kind == "payload":
        names = ["mass_kg", "x_m", "at_s"]
        t_step = step_response.step_time(log.t, log.reference)
        first = (t_step - log.t[0] + 1.0) if t_step is not None else 0.0
        grid = np.linspace(first, span - 1.0, ONSET_GRID)
        costs = []
        for at in grid:
            r = _residuals(log, run(Payload(PAYLOAD_START[0], (PAYLOAD_START[1], 0.0, 0.0), float(at))))
            costs.append(0.5 * float(r @ r))
            say(f"onset {at:.2f} s: cost {costs[-1]:.5g}")
        x0 = np.array([PAYLOAD_START[0], PAYLOAD_START[1], float(grid[int(np.argmin(costs))])])
        lo, hi = np.array([1e-5, -0.25, 0.0]), np.array([2.0, 0.25, span])
        steps = np.array([1e-3, 1e-3, ONSET_STEP_S])
    else:
        if axis is None:       # the axis whose estimates the nominal twin misses the most, over their scales
            miss = {a: sum((nominal.errors[c]["rms"] or 0.0) / SCALES[c] for c in COMPARED if c.startswith(a))
                    for a in AXES}
            axis = max(miss, key=miss.get)
            say(f"friction on the {axis} axis (nominal misses: pitch {miss['pitch']:.3g}, yaw {miss['yaw']:.3g})")
        names = ["coulomb_N_m", "viscous_N_m_s"]
        x0 = np.array([1e-3, 1e-3])
        lo, hi = np.array([0.0, 0.0]), np.array([0.5, 0.5])
        steps = np.array([1e-5, 1e-5])
    held = {}
    sol, std, r = _fit(_make_fun(log, run, kind, axis, say, start, n_eval), names, x0, lo, hi, steps,
                       max_evaluations, least_squares)
    if kind == "payload" and not (std[1] < 0.5 * abs(sol.x[1])):
        # the log fixes the load's torque (mass times lever) but not the two apart: hold the place
        held = {"x_m": float(position_m)}
        say(f"the place along the beam is not fixed by this log (x = {sol.x[1]:.3g} +- {Z95 * std[1]:.2g} m); "
            f"fitting the mass and onset with x held at {position_m:g} m")
        names = ["mass_kg", "at_s"]
        sol, std, r = _fit(_make_fun(log, run, kind, axis, say, start, n_eval, held), names,
                           np.array([sol.x[0] * sol.x[1] / position_m if position_m else sol.x[0], sol.x[2]]),
                           lo[[0, 2]], hi[[0, 2]], steps[[0, 2]], max_evaluations, least_squares)
    best, nominal = run(_entry(kind, names, sol.x, axis, held), None), run(None, None)   # with the stand's sensors
    entry = _entry(kind, names, sol.x, axis, held)
    rms = {c: best.errors[c]["rms"] for c in COMPARED if c in best.errors}
    rms_nominal = {c: nominal.errors[c]["rms"] for c in COMPARED if c in nominal.errors}
    record = {"log": log.source, "controller": controller, "params": params.name, "plant": plant, "kind": kind,
              "axis": axis, "held": held, "evaluations": n_eval[0], "wall_time_s": time.monotonic() - start,
              "status": str(sol.message), "command": command}
    return Identified(entry, names, sol.x.copy(), std, sol.x - Z95 * std, sol.x + Z95 * std,
                      0.5 * float(r @ r), initial_cost, rms, rms_nominal, record)
