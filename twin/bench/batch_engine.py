"""The batch engine's figures: rollout-seconds per second at several n, its efficiency against bare
``mujoco.batch`` stepping, on the paper's sets and on rotor-fidelity sets (:mod:`twin.bench.suite`)."""

from __future__ import annotations

import math
import time
import warnings

import numpy as np

from twin.bench.single_run import STAND_SET, case1_scenario
from twin.core import params as paramsets
from twin.sim.batch_loop import make_batch_controller, make_batch_plant, run_batch


def batch(steps_by_n: dict[int, int], repeats: int = 1) -> dict:
    """Closed-loop batch throughput for each n, and bare stepping of the same batch at the largest.

    Parameters
    ----------
    steps_by_n : dict
        Control steps (1 ms each) to run for each batch size n.
    repeats : int
        Interleaved repeats of each measurement; the best (shortest) counts.

    Returns
    -------
    dict
        ``per_n[str(n)]``: steps, closed-loop wall time (s), rollout-seconds per second and us per
        rollout-step; at the largest n also the bare stepping's time and us per rollout-step (the
        plant's :class:`mujoco.batch.Batch` stepped ``n_substeps`` physics steps per call, one call
        per control period, nothing else). ``batch_efficiency`` = bare time / closed-loop time.
    """

    sc, truth, belief = case1_scenario()
    out = {"per_n": {}}
    largest = max(steps_by_n)
    for n, steps in steps_by_n.items():
        seconds = steps * sc.control_period
        plant = make_batch_plant("mujoco", [truth] * n, control_period=sc.control_period, disturbance=sc.disturbance,
                                 realism=sc.realism)
        ctrl = make_batch_controller("learning", belief, sc.control_period, n, learning=sc.learning)
        closed = bare = math.inf
        try:
            for _ in range(max(1, repeats)):
                res = run_batch(plant, ctrl, sc.reference, seconds, initial_state=sc.initial_state)
                closed = min(closed, res.wall_time_s)
                if n == largest:
                    plant.reset(sc.initial_state)  # controls and disturbance torque zero
                    step, nstep = plant.batch.step, plant.n_substeps
                    start = time.perf_counter()
                    for _ in range(steps):
                        step(nstep=nstep)
                    bare = min(bare, time.perf_counter() - start)
            engine = {"engine": "mujoco.batch", "per_rollout": plant.per_rollout, "threads": plant.threads}
        finally:
            plant.close()
        entry = {"steps": steps, "wall_s": closed, "rollout_seconds_per_s": n * seconds / closed,
                 "us_per_rollout_step": closed / (n * steps) * 1e6, **engine}
        if n == largest:
            entry["bare_s"] = bare
            entry["bare_us_per_rollout_step"] = bare / (n * steps) * 1e6
            out["batch_efficiency"] = bare / closed
            out["efficiency_n"] = n
        out["per_n"][str(n)] = entry
    return out


#: What the stand sets of ``rotor_batch_efficiency`` vary around :data:`STAND_SET`, ±20 % each.
ROTOR_BATCH_VARY = ("Cy", "h_cm", "main.J", "tail.kf_fwd")


def stand_draws(n: int, seed: int = 1) -> list:
    """``n`` rotor-fidelity sets around :data:`STAND_SET`, each of :data:`ROTOR_BATCH_VARY` uniform within ±20 %."""
    base = paramsets.load(STAND_SET)
    nominal = base.flat_values()
    u = np.random.default_rng(seed).uniform(-0.2, 0.2, (n, len(ROTOR_BATCH_VARY)))
    return [base.replace_flat({k: nominal[k] * (1.0 + f) for k, f in zip(ROTOR_BATCH_VARY, row)}) for row in u]


def rotor_batch(n: int, steps: int, repeats: int = 1) -> dict:
    """Closed-loop batch throughput on the stand twin and bare stepping of the same batch (``rotor_batch_efficiency``).

    Parameters
    ----------
    n : int
        Rollouts, each its own set (:func:`stand_draws`).
    steps : int
        Control steps (1 ms each, one physics step each).
    repeats : int
        Interleaved repeats; the best (shortest) of each side counts.

    Returns
    -------
    dict
        Steps, closed-loop and bare wall times (s), rollout-seconds per second, us per rollout-step,
        what the plant ran (``per_rollout``, ``expanded``, threads) and ``rotor_batch_efficiency`` =
        bare time / closed-loop time.

    The bare batch is a second ``mujoco.batch.Batch`` of the plant's first model with the plant's
    expanded fields copied (its rollouts' models, without compiling them again). At each of the closed
    loop's progress calls it takes the closed loop's state rows (controls included) and steps on
    with them held, up to the closed loop's step count, so both sides step the same states (MuJoCo's
    constraint solver costs more on a moving, spinning stand than at rest); that time, the copy
    not included, is taken out of the closed loop's.
    """
    from mujoco.batch import Batch


    sc, _, belief = case1_scenario()
    seconds = steps * sc.control_period
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        plant = make_batch_plant("mujoco", stand_draws(n), control_period=sc.control_period,
                                 disturbance=sc.disturbance, realism=sc.realism)
        ctrl = make_batch_controller("learning", belief, sc.control_period, n, learning=sc.learning)
    other = Batch(plant.models[0], n, nthread=plant.threads)
    for name in plant.expanded:
        other.expand(name)[...] = plant.batch.expanded(name)
    step, nstep = other.step, plant.n_substeps
    closed = bare = math.inf
    try:
        for _ in range(max(1, repeats)):
            other.reset()
            done, inside, after = [0], [0.0], [0.0]

            def interleave(fraction):           # the bare steps up to the closed loop's, timed apart
                target = min(steps, round(fraction * steps))
                other.state[...] = plant.batch.state  # from the closed loop's state, its controls held
                start = time.perf_counter()
                for _ in range(target - done[0]):
                    step(nstep=nstep)
                done[0] = max(done[0], target)
                # run_batch's last call (1.0) comes after its wall time was taken
                (after if fraction >= 1.0 else inside)[0] += time.perf_counter() - start

            res = run_batch(plant, ctrl, sc.reference, seconds, initial_state=sc.initial_state, progress=interleave)
            closed = min(closed, res.wall_time_s - inside[0])
            bare = min(bare, inside[0] + after[0])
        engine = {"engine": "mujoco.batch", "per_rollout": plant.per_rollout, "expanded": list(plant.expanded),
                  "threads": plant.threads, "params": f"{STAND_SET}, {', '.join(ROTOR_BATCH_VARY)} within ±20 %",
                  "controller": "learning", "failed": int(res.metrics["failed"].sum())}
    finally:
        plant.close()
    return {"n": n, "steps": steps, "wall_s": closed, "bare_s": bare, "rollout_seconds_per_s": n * seconds / closed,
            "us_per_rollout_step": closed / (n * steps) * 1e6, "bare_us_per_rollout_step": bare / (n * steps) * 1e6,
            "rotor_batch_efficiency": bare / closed, **engine}
