"""Running a sweep's chunks of draws: one chunk as a batch or as compiled single runs (:func:`run_job`),
how the draws are cut into chunks (:class:`Layout`), and the executors that run chunks on a local
process pool or as Ray tasks, handing back their results in the chunks' order (:func:`execute`).

Chunks are made lazily, a few ahead of the workers (:data:`WINDOW_PER_WORKER` per worker), so a sweep
holds a bounded number of chunks' parameter sets, scenarios and figures whatever its ``--n``.
"""

from __future__ import annotations

import math
import multiprocessing
import os
import signal
import threading
import time
import warnings
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from typing import Callable, Iterable

import numpy as np

from controllers.registry import make_controller
from twin.core.errors import UserError
from twin.core.params import ParamSet
from twin.core.recording import MemoryRecorder
from twin.core.summary import summarize
from twin.plants.mujoco_plant import MujocoWarningError
from twin.plants.plant_registry import make_plant
from twin.sim.batch_loop import make_batch_controller, make_batch_plant, run_batch
from twin.sim.loop import run_loop
from twin.sim.scenarios import Scenario

#: The first chunk's draws per engine: it runs in the sweep's own process and is timed, for the
#: estimate of the sweep's wall time and memory (``aero-twin sweep`` prints it).
FIRST_CHUNK = {"batch": 64, "compiled": 16}
#: The most draws a chunk holds per engine: a batch amortizes its set-up over more rollouts; a compiled
#: chunk of single runs stays short enough for a live progress display and a small loss on a kill.
MAX_CHUNK = {"batch": 1000, "compiled": 250}
#: Chunks made ahead of their results, per worker: bounds what the parent holds.
WINDOW_PER_WORKER = 2


@dataclass(frozen=True)
class Layout:
    """How ``n`` draws are cut into chunks: the first of ``first`` draws, the others of ``size``.

    The layout is recorded with a sweep's output, so a resumed sweep runs the chunks it would have run.
    """

    n: int
    first: int
    size: int

    @property
    def count(self) -> int:
        """The number of chunks."""
        return 1 + math.ceil((self.n - self.first) / self.size)

    def chunk(self, k: int) -> range:
        """The draws of chunk ``k``."""
        if k == 0:
            return range(0, self.first)
        a = self.first + (k - 1) * self.size
        return range(a, min(self.n, a + self.size))

    def chunks_done(self, rows: int) -> int:
        """How many whole chunks the first ``rows`` draws are."""
        if rows < self.first:
            return 0
        return 1 + (rows - self.first) // self.size if rows < self.n else self.count

    def to_json(self) -> dict:
        """As ``sweep.json`` records it."""
        return {"n": self.n, "first": self.first, "size": self.size}


def layout(n: int, workers: int, engine: str) -> Layout:
    """The chunks of ``n`` draws on ``workers`` workers: a first, timed chunk of :data:`FIRST_CHUNK`, then
    about four chunks per worker (a live progress display), at most :data:`MAX_CHUNK` draws each."""
    first = min(n, FIRST_CHUNK[engine])
    rest = n - first
    size = max(1, min(MAX_CHUNK[engine], math.ceil(rest / max(1, 4 * workers)))) if rest else max(1, first)
    return Layout(n, first, size)


# -- one chunk -------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Job:
    """A chunk of draws to run as one batch (picklable: sent to a process or a Ray task)."""

    indices: tuple
    sets: tuple
    scenario: Scenario
    controller: str
    plant: str
    belief: ParamSet
    duration: float
    engine: str = "batch"
    #: Per draw, its own scenario (controller or scenario fields drawn); empty: ``scenario`` for every draw.
    scenarios: tuple = ()


def run_job(job: Job) -> tuple[tuple, dict]:
    """Run one chunk; returns ``(indices, metrics)`` with the metrics of :func:`twin.sim.batch_loop.run_batch`.

    ``job.engine`` ``batch``: the chunk is one batch of :mod:`twin.sim.batch_loop`. ``compiled``: each draw is
    a single run of :func:`twin.sim.loop.run_loop` (the compiled loop where the worker can build it
    and it runs the controller, else the Python one) of the draw's scenario (``job.scenarios``), and its
    figures are computed from its recording by :func:`run_metrics`, with the batch's definitions; the
    two agree to round-off (``tests/test_sweep.py``).
    """
    if job.engine == "compiled":
        return job.indices, _single_runs(job)
    # imported here, not at the top: the batch engine imports mujoco, which must not happen when the
    # CLI starts (a bad MUJOCO_GL would then crash every command, not just a render)
    sc = job.scenario
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        plant = make_batch_plant(job.plant, list(job.sets), control_period=sc.control_period,
                                 disturbance=sc.disturbance, realism=sc.realism)
        ctrl = make_batch_controller(job.controller, job.belief, sc.control_period, len(job.sets),
                                     sc.config_for(job.controller))
        try:
            res = run_batch(plant, ctrl, sc.reference, job.duration, initial_state=sc.initial_state)
        finally:
            plant.close()
    m = res.metrics
    m["rms_error_deg_total"] = np.hypot(m["rms_error_deg_pitch"], m["rms_error_deg_yaw"])
    return job.indices, m


def _single_runs(job: Job) -> dict:
    """The figures of each draw of ``job``, one compiled single run each, stacked as the batch's."""
    per_draw = []
    for p, sc in zip(job.sets, job.scenarios or (job.scenario,) * len(job.sets)):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            plant = make_plant(job.plant, p, control_period=sc.control_period, disturbance=sc.disturbance,
                               realism=sc.realism, changes=sc.added_disturbances)
            ctrl = make_controller(job.controller, job.belief, sc.control_period, sc.config_for(job.controller))
        memory = MemoryRecorder()     # keeps the rows before a failure, which run_loop then raises
        failed = False
        try:
            run_loop(plant, ctrl, sc.reference, job.duration, initial_state=sc.initial_state, recorders=[memory],
                     meta={"v_max": plant.v_max})
        except (MujocoWarningError, ValueError):
            failed = True             # a diverging draw, as the batch marks one: figures of what ran
        finally:
            plant.close()
        keys = list(ctrl.internals())
        per_draw.append(run_metrics(memory.recording, sc.control_period, failed, keys))
    return {k: np.array([m[k] for m in per_draw]) for k in per_draw[0]}


def run_metrics(recording, control_period: float, failed: bool, internal_keys) -> dict:
    """A single run's figures under the names and definitions of :func:`twin.sim.batch_loop.run_batch` (floats).

    The figures of a completed run are :func:`twin.core.summary.summarize`'s (the ones ``aero-twin run``
    writes); a failed run keeps its maxima over the rows that ran, and its RMS error and saturation
    are NaN, as the batch reports a failed rollout.

    Parameters
    ----------
    recording : twin.core.recording.Recording
        The rows that ran (all of them, or those before the failure), with ``v_max`` in its metadata.
    control_period : float
        s; a failed run's ``fail_time_s`` is the time of its first missing row.
    failed : bool
        The run stopped at the step after its last row (non-finite voltages, a MuJoCo failure).
    internal_keys : sequence of str
        The controller's internals, reported as ``final_<key>`` (the last row's; NaN without rows).
    """
    rows = recording.data.shape[0]
    nan = math.nan
    s = summarize(recording, 0.0) if rows else {}

    def axes(key, ok=True):   # summarize's {'pitch', 'yaw'} (None where not finite) as two floats
        d = s.get(key) if ok else None
        return [nan if d is None or d.get(ax) is None else float(d[ax]) for ax in ("pitch", "yaw")]
    rms = axes("rms_error_deg", not failed)
    max_err = axes("max_abs_error_deg") if rows else [0.0, 0.0]
    max_v = axes("max_abs_voltage") if rows else [0.0, 0.0]
    sat = s.get("saturation_fraction") if not failed else None
    out = {"rms_error_deg_pitch": rms[0], "rms_error_deg_yaw": rms[1],
           "max_abs_error_deg_pitch": max_err[0], "max_abs_error_deg_yaw": max_err[1],
           "max_abs_voltage_pitch": max_v[0], "max_abs_voltage_yaw": max_v[1],
           "saturation_fraction": nan if sat is None else float(sat), "failed": float(failed),
           "fail_time_s": rows * control_period if failed else nan}
    for key in internal_keys:
        out["final_" + key] = float(recording["ctrl." + key][-1]) if rows else nan
    out["rms_error_deg_total"] = float(np.hypot(out["rms_error_deg_pitch"], out["rms_error_deg_yaw"]))
    return out


# -- executors -------------------------------------------------------------------------------------------
def execute(jobs: Iterable[Job], done: Callable[[tuple, dict], None], *, executor: str = "local", workers: int = 1,
            ray_address: str | None = None) -> None:
    """Run ``jobs`` (made lazily, a bounded number ahead) and call ``done(indices, metrics)`` for each, in
    the jobs' order whatever order they finish in.

    ``local``: in this process for one worker, else on a pool of ``workers`` spawned processes (which
    leave SIGINT to this one: Ctrl-C stops the sweep here, and the pool's processes are ended).
    ``ray``: as Ray tasks, on the cluster at ``ray_address`` (or ``RAY_ADDRESS``), else on a local
    instance started here and stopped at the end.

    Raises
    ------
    UserError
        If Ray is missing or its cluster cannot be reached.
    """
    if executor == "ray":
        _execute_ray(jobs, ray_address, done, workers)
    elif workers <= 1:
        for job in jobs:
            done(*run_job(job))
    else:
        _execute_local(jobs, workers, done)


def _in_order(jobs: Iterable[Job], window: int, submit, wait_one, done) -> None:
    """Keep at most ``window`` jobs submitted or finished-but-not-handed-back, handing results back in order."""
    it = iter(jobs)
    pending: dict = {}
    finished: dict = {}
    made = handed = 0
    while True:
        while len(pending) + len(finished) < window:
            job = next(it, None)
            if job is None:
                break
            pending[submit(job)] = made
            made += 1
        if not pending:
            break
        handle, result = wait_one(list(pending))
        finished[pending.pop(handle)] = result
        while handed in finished:
            done(*finished.pop(handed))
            handed += 1


def _worker_start(parent: int) -> None:
    """A pool worker's start: SIGINT (a terminal's Ctrl-C reaches the whole group) is the parent's to handle,
    and the worker ends itself when its parent is gone (killed: nothing else would end it)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    threading.Thread(target=_watch_parent, args=(parent,), daemon=True).start()


def _watch_parent(parent: int) -> None:
    while os.getppid() == parent:
        time.sleep(1.0)
    os._exit(1)


def _execute_local(jobs: Iterable[Job], workers: int, done: Callable[[tuple, dict], None]) -> None:
    # spawn, not fork: MuJoCo and numpy may hold threads in the parent.
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"),
                               initializer=_worker_start, initargs=(os.getpid(),))

    def wait_one(futures):
        ready, _ = wait(futures, return_when=FIRST_COMPLETED)
        fut = next(iter(ready))
        return fut, fut.result()

    try:
        _in_order(jobs, WINDOW_PER_WORKER * workers, lambda job: pool.submit(run_job, job), wait_one, done)
    except BaseException:
        # an interrupt or a failed chunk: end this pool's processes now rather than wait for their chunks
        for proc in list(getattr(pool, "_processes", {}).values()):
            proc.terminate()
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    pool.shutdown()


def _execute_ray(jobs: Iterable[Job], address: str | None, done: Callable[[tuple, dict], None], workers: int) -> None:
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")  # no usage report leaves the machine
    address = address or os.environ.get("RAY_ADDRESS") or None
    if address is None:
        # A local instance: Ray then takes the loopback address as the node's and binds its servers
        # there, instead of the machine's outward address (read when ray is first imported).
        os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
    try:
        import ray
    except ImportError:
        raise UserError("--executor ray needs Ray, the optional extra 'ray': pip install 'aero-twin[ray]'.") from None
    started = not ray.is_initialized()
    if started:
        try:
            if address:
                ray.init(address=address, log_to_driver=False)
            else:
                ray.init(_node_ip_address="127.0.0.1", include_dashboard=False, log_to_driver=False)
        except (ConnectionError, RuntimeError, ValueError) as exc:
            raise UserError(f"--executor ray: cannot reach the Ray cluster at {address or 'a local instance'} "
                            f"({exc}).") from None
    try:
        task = ray.remote(run_job)
        cpus = int(ray.cluster_resources().get("CPU", workers) or workers)

        def wait_one(refs):
            ready, _ = ray.wait(refs, num_returns=1)
            return ready[0], ray.get(ready[0])

        _in_order(jobs, WINDOW_PER_WORKER * max(1, cpus), task.remote, wait_one, done)
    finally:
        if started:
            ray.shutdown()
