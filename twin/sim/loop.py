"""The closed loop: plant, controller, reference and recorders, one control period at a time.

This is the only place that knows all four seams. ``run``, ``compare``, ``reproduce``, ``fly`` (a
remote plant), the vehicle's onboard mode and the batch engine are all this loop with different
parts plugged in. Data flows one way each step::

    plant -> measurement -> controller -> volts -> plant      (recorders listening)

Row ``k`` of a recording is the sample at ``t_k = k * control_period`` (:mod:`twin.sim.rows` has
the layout).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from twin.core.errors import UserError
from twin.core.recording import MemoryRecorder, Recording, record_block
from twin.core.summary import summarize
from twin.sim.kernel import CompiledLoop, KernelUnavailable
from twin.sim.kernel.compiled_loop import ENGINES, block_steps, why_not
from twin.sim.rows import BASE_CHANNELS, ROTOR_CHANNELS, base_row, channels  # noqa: F401  (re-exported)


@dataclass
class LoopResult:
    """What :func:`run_loop` returns.

    Attributes
    ----------
    recording : Recording
        Every step, from the in-memory recorder.
    wall_time_s : float
        Wall-clock seconds the loop took (monotonic clock).
    completed : bool
        False if the loop stopped early (interrupted or failed); the recording holds what ran.
    summary : dict
        :func:`twin.core.summary.summarize` of the recording, also handed to every recorder's ``end``.
    """

    recording: Recording
    wall_time_s: float
    completed: bool
    summary: dict | None = None


def step_count(duration: float, control_period: float) -> int:
    """How many control steps a run of ``duration`` seconds takes (the one rounding every caller uses)."""
    return int(round(duration / control_period))


def run_loop(plant, controller, reference, duration: float, *, initial_state=None,
             recorders: Sequence = (), meta: dict | None = None,
             progress: Callable[[float], None] | None = None, engine: str = "auto") -> LoopResult:
    """Run ``controller`` on ``plant`` following ``reference`` for ``duration`` seconds.

    Parameters
    ----------
    plant : twin.plants.plant_base.Plant
        If it has ``report_accel`` (a simulated plant) and the controller says whether it reads
        ``Measurement.accel`` (``needs_accel``), the plant is told: it computes the true
        acceleration only for a controller that reads it.
    controller : controllers.base.Controller
    reference : object with ``at(t) -> (r, r_dot, r_ddot)``
    duration : float
        Seconds of plant time; rounded to whole control periods.
    initial_state : array_like, optional
        (theta, psi, theta_dot, psi_dot), rad and rad/s; zeros by default.
    recorders : sequence of Recorder
        Extra recorders (an MCAP file, a live link); an in-memory one is always added.
    meta : dict, optional
        Run metadata handed to every recorder.
    progress : callable, optional
        Called with the fraction done, about a hundred times a run.
    engine : {'auto', 'compiled', 'python'}
        Who runs the steps. ``python``: this function, one step at a time. ``compiled``: the
        compiled loop (:mod:`twin.sim.kernel`), which reproduces the Python steps bit for bit for the
        simulated plants, shipped controllers and scenario references (:func:`twin.sim.kernel.why_not`)
        and is refused with a :class:`~twin.core.errors.UserError` saying why for anything else.
        ``auto`` (default): compiled where it can, else Python. The recording's metadata says
        which ran (``loop_engine``).

    Returns
    -------
    LoopResult
        Even when interrupted (KeyboardInterrupt is re-raised after the recorders are closed and
        the plant has been told to stop).
    """
    dt = plant.control_period
    n = step_count(duration, dt) if math.isfinite(duration) else 0
    if n < 1:
        raise ValueError(f"duration {duration} s is shorter than one control period ({dt} s)")
    memory = MemoryRecorder(expected_steps=n)
    all_rec = [memory, *recorders]
    meta = dict(meta or {})
    meta.setdefault("control_rate_hz", 1.0 / dt)
    meta.setdefault("duration_s", n * dt)
    needs_accel = getattr(controller, "needs_accel", None)
    if needs_accel is not None and hasattr(plant, "report_accel"):
        plant.report_accel = bool(needs_accel)   # the twin's true acceleration costs a forward pass a step
    reason = _why_not_compiled(engine, plant, controller, reference)
    controller.reset()
    m = plant.reset(initial_state)
    names = channels(controller, rotors=m.rotor_speeds is not None)
    compiled = None if reason else _compiled_loop(engine, plant, controller, reference, m, len(names))
    meta["loop_engine"] = "compiled" if compiled is not None else "python"
    for r in all_rec:
        r.begin(names, meta)
    completed = False
    start = time.perf_counter()
    try:
        if compiled is not None:
            _run_compiled(compiled, n, all_rec, progress)
        else:
            _run_python(plant, controller, reference, m, n, len(names), all_rec, progress)
        completed = True
    finally:
        wall = time.perf_counter() - start
        recording = memory.recording
        recording.meta["wall_time_s"] = wall
        recording.meta["completed"] = completed
        summary = summarize(recording, wall) if completed else None
        for r in all_rec:
            r.end(summary)
    if progress is not None:
        progress(1.0)
    return LoopResult(recording, wall, completed, summary)


def _why_not_compiled(engine: str, plant, controller, reference) -> str | None:
    """Before the plant is reset: why the Python loop runs (``engine`` as in :func:`run_loop`), or None.

    Cheap and import-free for a plant the compiled loop does not know (a remote vehicle is armed by
    its reset and must get its first command within the watchdog's 50 ms).
    """
    if engine not in ENGINES:
        raise UserError(f"loop engine must be one of {', '.join(ENGINES)}, got {engine!r}.")
    if engine == "python":
        return "the Python loop was asked for"
    reason = why_not(plant, controller, reference)
    if reason is not None and engine == "compiled":
        raise UserError(f"the compiled loop cannot run this: {reason}; use the Python loop (engine 'python').")
    return reason


def _compiled_loop(engine: str, plant, controller, reference, measurement, n_columns: int):
    """The compiled loop for this run (after the resets), or None if it cannot be loaded and ``engine`` is auto."""
    try:
        return CompiledLoop(plant, controller, reference, measurement, n_columns)
    except KernelUnavailable as exc:
        if engine == "compiled":
            raise UserError(f"the compiled loop cannot run this: {str(exc).rstrip('.')}; "
                            f"use the Python loop (engine 'python').") from exc
        return None


def _run_compiled(compiled, n: int, recorders, progress) -> None:
    """Run ``n`` steps in compiled blocks, handing each block to every recorder, then sync the objects."""
    size = block_steps(n)
    rows = np.empty((size, compiled.n_columns))
    last = None
    k = 0
    try:
        while k < n:
            block = rows[: min(size, n - k)]
            done = compiled.run(block)
            if done:
                written = block[:done]
                for r in recorders:
                    record_block(r, written)
                last = written[-1].copy()
                k += done
            error = compiled.failure()
            if error is not None:
                raise error
            if progress is not None:
                progress(k / n)
    finally:
        compiled.sync(last)


def closed_loop_steps(plant, controller, reference, m, n: int, on_step, progress=None) -> None:
    """The closed loop itself: ``n`` control periods from the measurement ``m``, one at a time.

    Each period: the reference at ``t``, the controller's voltages and internals, the plant's step;
    then ``on_step(k, t, m, ref, v_cmd, internals, m_next)`` records it. One run (:func:`run_loop`'s
    Python path, whose ``on_step`` writes a row) and a batch of rollouts
    (:func:`twin.sim.batch_loop.run_batch`, whose ``on_step`` accumulates per-rollout figures) are this
    loop with different parts plugged in; the compiled loop is its checked copy in C.
    """
    dt = plant.control_period
    every = max(1, n // 100)
    if hasattr(plant, "send_step"):
        _split_steps(plant, controller, reference, m, n, on_step, progress, dt, every)
        return
    for k in range(n):
        t = k * dt
        ref = reference.at(t)
        v_cmd = np.asarray(controller.update(t, m, ref), dtype=float)
        internals = controller.internals()
        m_next = plant.step(v_cmd)
        on_step(k, t, m, ref, v_cmd, internals, m_next)
        m = m_next
        if progress is not None and k % every == 0:
            progress(k / n)


def _split_steps(plant, controller, reference, m, n, on_step, progress, dt, every) -> None:
    """:func:`closed_loop_steps` for a plant whose step is sent and received in two halves (a vehicle
    over MAVLink, :meth:`~twin.io.mavlink.remote_plant.RemotePlant.send_step`): the same periods and
    the same calls of ``on_step``, in the same order, but each period's ``on_step`` (and the next
    period's reference) runs while the plant computes the next one, off a lockstep step's
    critical path (as is reading the controller's internals). A period whose step fails is not
    recorded, as in the plain loop; the one before it is.
    """
    previous = None
    ref = reference.at(0.0)
    for k in range(n):
        t = k * dt
        v = np.asarray(controller.update(t, m, ref), dtype=float)
        plant.send_step(v)
        v_cmd = v.copy()                              # recorded a period later: the controller may reuse v
        internals = dict(controller.internals())      # the report of the update above, read after the send
        if previous is not None:
            on_step(*previous)
        ref_next = reference.at((k + 1) * dt)
        m_next = plant.receive_step()
        previous = (k, t, m, ref, v_cmd, internals, m_next)
        m, ref = m_next, ref_next
        if progress is not None and k % every == 0:
            progress(k / n)
    if previous is not None:
        on_step(*previous)


def _run_python(plant, controller, reference, m, n: int, n_columns: int, recorders, progress) -> None:
    """Run ``n`` steps one at a time in Python from the measurement ``m`` (the reference path)."""
    row = np.empty(n_columns)
    nan4 = [math.nan] * 4
    nan2 = [math.nan] * 2
    v_max = plant.v_max

    def record(k, t, m, ref, v_cmd, internals, m_next):
        # The row is assembled as one list of floats and written in one assignment: a dozen
        # slice assignments of 2-vectors cost twice as much. Same values, same order.
        r0, r1, r2 = (np.asarray(a, dtype=float).tolist() for a in ref)
        if m.state is not None:
            state = m.state.tolist()
            err = (r0[0] - state[0], r0[1] - state[1])
        else:
            state = nan4
            ang = m.angles.tolist()
            err = (r0[0] - ang[0], r0[1] - ang[1])
        vc = v_cmd.tolist()
        if m_next.volts is not None:
            applied = m_next.volts.tolist()
        else:
            applied = [min(max(v, -v_max), v_max) for v in vc]
        dist = m_next.disturbance.tolist() if m_next.disturbance is not None else nan2
        row[:] = base_row(t, state, m.angles.tolist(), m.rates.tolist(), (r0, r1, r2), err, vc, applied, dist) \
            + list(internals.values()) + ([] if m.rotor_speeds is None else m.rotor_speeds.tolist())
        for r in recorders:
            r.record(row)

    closed_loop_steps(plant, controller, reference, m, n, record, progress)
