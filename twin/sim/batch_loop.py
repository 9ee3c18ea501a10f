"""The batch loop: the closed loop of :mod:`twin.sim.loop` over ``n`` rollouts at once.

A batch of ``n`` rollouts is the closed loop with batch parts plugged in: a batch plant
(:mod:`twin.plants.batch_plants`, state ``(n, 4)``), a registered controller made with ``n``
(:func:`make_batch_controller`: the same class and law as a single run, on ``(n, 2)`` arrays), one
reference shared by all. Row ``k`` means what it means in :func:`twin.sim.loop.run_loop`
(:mod:`twin.sim.rows`; on the stand twin, rotor-fidelity sets, with the rotor speeds after the
controller's internals), and each rollout equals the single run of its parameters
(``tests/test_batch.py``, to 1e-9; the stand twin's bit for bit, ``tests/test_rotor_batch.py``).
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from controllers.registry import make_controller
from controllers.stability import StabilityWarning
from twin.core.params import ParamSet
from twin.core.units import deg
from twin.plants.batch_plants import (  # noqa: F401
    PER_ROLLOUT,
    AnalyticBatchPlant,
    BatchMeasurement,
    MujocoBatchPlant,
    ParamArrays,
    make_batch_plant,
)
from twin.sim.loop import closed_loop_steps
from twin.sim.rows import BASE_CHANNELS, ROTOR_CHANNELS, base_row, channels


# -- controllers on a batch -------------------------------------------------------------------------
def make_batch_controller(name: str, belief: ParamSet, control_period: float, n: int, config=None, **by_name):
    """Controller ``name`` for ``n`` rollouts: the registry's own class with ``n`` (one law, arrays ``(n, 2)``).

    ``config`` / ``by_name`` as for :func:`controllers.registry.make_controller`. Eq. (24) is checked
    and reported by the single controller, so the batch one does not warn again.
    """
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", StabilityWarning)
        return make_controller(name, belief, control_period, config, n=n, **by_name)


# -- the batch loop ---------------------------------------------------------------------------------
@dataclass
class BatchResult:
    """What :func:`run_batch` returns.

    Attributes
    ----------
    metrics : dict of ndarray (n,)
        Per rollout, the figures of :func:`twin.core.summary.summarize` computed on the fly (degrees and
        volts, as there): ``rms_error_deg_pitch``/``_yaw`` (second half), ``max_abs_error_deg_pitch``/
        ``_yaw``, ``max_abs_voltage_pitch``/``_yaw``, ``saturation_fraction``, ``failed`` (0/1),
        ``fail_time_s`` (NaN if none), and ``final_<key>`` for each controller internal (its last row).
    recording : dict of ndarray (steps, n)
        The channels asked for in ``record`` (names of :func:`twin.sim.loop.channels`; with rotor-fidelity
        sets also ``rotor.omega_main`` and ``rotor.omega_tail``, rad/s).
    steps : int
    wall_time_s : float
    """

    metrics: dict
    recording: dict
    steps: int
    wall_time_s: float = 0.0
    channels: list = field(default_factory=list)


def run_batch(plant, controller, reference, duration: float, *, initial_state=None,
              record: Sequence[str] = (), progress: Callable[[float], None] | None = None) -> BatchResult:
    """Run ``controller`` (a batch form) on the batch ``plant`` for ``duration`` seconds.

    Parameters
    ----------
    plant : AnalyticBatchPlant or MujocoBatchPlant
    controller : a registered controller made with ``n`` rollouts (:func:`make_batch_controller`)
    reference : object with ``at(t) -> (r, r_dot, r_ddot)``, shared by every rollout
    duration : float
        Seconds of plant time; rounded to whole control periods.
    initial_state : array_like, (4,) or (n, 4), optional
    record : sequence of str
        Channels to keep in full (memory ``steps * n`` floats each): for tests and plots of few rollouts.
    progress : callable, optional
        ``progress(fraction)`` about a hundred times.
    """
    dt = plant.control_period
    steps = int(round(duration / dt))
    if steps < 1 or not math.isfinite(duration):
        raise ValueError(f"duration {duration} s is shorter than one control period ({dt} s)")
    n = plant.n
    plant.report_accel = bool(getattr(controller, "needs_accel", False))
    controller.reset()
    m = plant.reset(initial_state)
    names = channels(controller, rotors=m.rotor_speeds is not None)
    unknown = [c for c in record if c not in names]
    if unknown:
        raise ValueError(f"unknown channels {unknown}")
    rec = {c: np.full((steps, n), np.nan) for c in record}
    half = steps // 2
    v_lim = plant.v_max * (1 - 1e-12)
    sumsq = np.zeros((n, 2))
    max_err = np.zeros((n, 2))
    max_v = np.zeros((n, 2))
    sat = np.zeros(n)
    final = {}

    def accumulate(k, t, m, ref, v_cmd, internals, m_next):
        nonlocal max_err, max_v, sumsq, sat, final
        alive = ~plant.failed  # row k exists for a rollout whose step k went through
        err = ref[0] - m.state[:, :2]
        if alive.all():
            np.maximum(max_err, np.abs(err), out=max_err)
            if k >= half:
                sumsq += err * err
            np.maximum(max_v, np.abs(m_next.volts), out=max_v)
            sat += np.any(np.abs(v_cmd) >= v_lim[:, None], axis=1)
            final = internals
        else:
            live = alive[:, None]
            max_err = np.where(live, np.maximum(max_err, np.abs(err)), max_err)
            if k >= half:
                sumsq += np.where(live, err * err, 0.0)
            max_v = np.where(live, np.maximum(max_v, np.abs(m_next.volts)), max_v)
            sat += alive & np.any(np.abs(v_cmd) >= v_lim[:, None], axis=1)
            final = {key: np.where(alive, val, final.get(key, np.nan)) for key, val in internals.items()}
        if rec:
            _record(rec, k, t, m, ref, err, v_cmd, m_next, internals, alive)

    start = time.perf_counter()
    with np.errstate(all="ignore"):
        closed_loop_steps(plant, controller, _ArrayReference(reference), m, steps, accumulate, progress)
    wall = time.perf_counter() - start
    if progress is not None:
        progress(1.0)
    rows_half = np.where(plant.failed, np.nan, steps - half)
    metrics = {
        "rms_error_deg_pitch": deg(np.sqrt(sumsq[:, 0] / rows_half)),
        "rms_error_deg_yaw": deg(np.sqrt(sumsq[:, 1] / rows_half)),
        "max_abs_error_deg_pitch": deg(max_err[:, 0]),
        "max_abs_error_deg_yaw": deg(max_err[:, 1]),
        "max_abs_voltage_pitch": max_v[:, 0],
        "max_abs_voltage_yaw": max_v[:, 1],
        "saturation_fraction": np.where(plant.failed, np.nan, sat / steps),
        "failed": plant.failed.astype(float),
        "fail_time_s": plant.fail_time.copy(),
    }
    for key, val in final.items():
        metrics["final_" + key] = np.array(val, dtype=float)
    return BatchResult(metrics, rec, steps, wall, names)


class _ArrayReference:
    """``reference`` with its samples as float arrays, as the batch's controllers take them."""

    def __init__(self, reference):
        self._ref = reference

    def at(self, t):
        return tuple(np.asarray(a, dtype=float) for a in self._ref.at(t))


def _record(rec, k, t, m, ref, err, v_cmd, m_next, internals, alive) -> None:
    """Write row ``k`` of the channels in ``rec`` (NaN for failed rollouts), in the layout of :mod:`twin.sim.rows`."""
    n = len(alive)
    cols = lambda a: [a[:, i] for i in range(a.shape[1])]  # noqa: E731
    r = [[np.full(n, v) for v in np.asarray(a, dtype=float).tolist()] for a in ref]
    base = base_row(np.full(n, t), cols(m.state), cols(m.angles), cols(m.rates), r, cols(err), cols(v_cmd),
                    cols(m_next.volts), cols(m_next.disturbance))
    values = dict(zip(BASE_CHANNELS, base))
    for key, val in internals.items():
        values["ctrl." + key] = val
    if m.rotor_speeds is not None:
        values.update(zip(ROTOR_CHANNELS, cols(m.rotor_speeds)))
    for name, out in rec.items():
        out[k] = np.where(alive, values[name], np.nan)
