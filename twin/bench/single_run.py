"""The single-run figures: a Case I run on the MuJoCo twin (ideal and stand fidelity) against a bare
``mj_step`` loop of the same compiled model, and the machine the figures were taken on
(:mod:`twin.bench.suite` defines the keys)."""

from __future__ import annotations

import os
import platform
import tempfile
import time
import warnings
from pathlib import Path

import mujoco
import numpy as np

from twin.core import params as paramsets
from twin.io.log import mcap_log
from twin.plants.mujoco_plant import dynamics_model
from twin.plants.plant_registry import make_plant
from twin.sim import scenarios
from twin.sim.experiment import controller_for
from twin.sim.loop import run_loop


def machine() -> dict:
    """What the figures were measured on."""
    cpu = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    import control

    return {"nproc": os.cpu_count(), "cpu": cpu, "python": platform.python_version(), "numpy": np.__version__,
            "mujoco": mujoco.__version__, "python_control": control.__version__, "platform": platform.platform(),
            "load_average_at_start": list(os.getloadavg()) if hasattr(os, "getloadavg") else None}


def case1_scenario():
    sc = scenarios.load("case1")
    return sc, paramsets.load(sc.params), paramsets.load(sc.controller_params)


#: The rotor-fidelity set of ``stand_single_run_ratio``.
STAND_SET = "real-aero"


def loop_time(plant_kind: str, seconds: float, recorders=(), engine: str = "auto",
               truth=None) -> tuple[float, object]:
    """Wall seconds of :func:`run_loop` (call to return) for Case I with the learning controller.

    ``engine`` as in :func:`run_loop`; ``auto``, what ``aero-twin run`` uses, is the compiled loop
    wherever it can be built (the loop's ``loop_engine`` metadata says which ran). ``truth``: the
    plant's parameter set instead of Case I's (the stand twin's figure).
    """

    sc, case_truth, belief = case1_scenario()
    truth = case_truth if truth is None else truth
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        plant = make_plant(plant_kind, truth, control_period=sc.control_period, disturbance=sc.disturbance,
                           realism=sc.realism)
        ctrl = controller_for(sc, "learning", belief, sc.control_period)
    try:
        start = time.perf_counter()
        res = run_loop(plant, ctrl, sc.reference, seconds, initial_state=sc.initial_state, recorders=recorders,
                       engine=engine)
        return time.perf_counter() - start, res
    finally:
        plant.close()


def _bare_mj_step(seconds: float, in_c: bool = False, truth=None) -> float:
    """Wall seconds of ``mj_step`` on the model the MuJoCo plant steps, for the same step count.

    ``in_c=False``: a Python loop of ``mj_step`` calls (the baseline of ``single_run_ratio``). ``in_c=True``: one
    ``mj_step(model, data, nstep)`` call, MuJoCo's own C loop, the physics with no Python between
    steps (a detail beside the baseline).
    """

    if truth is None:
        _, truth, _ = case1_scenario()
    model = dynamics_model(truth, 1e-3)  # what MujocoPlant steps (no visual elements), so the ratio is fair
    data = mujoco.MjData(model)
    steps = int(round(seconds / 1e-3))
    step = mujoco.mj_step
    start = time.perf_counter()
    if in_c:
        step(model, data, steps)
    else:
        for _ in range(steps):
            step(model, data)
    return time.perf_counter() - start


def single_run(seconds: float, repeats: int) -> dict:
    """``single_run_ratio`` and ``logging_overhead``: bare loop, run, logged run, interleaved."""

    _, truth, _ = case1_scenario()
    bare, bare_c, plain, logged, python = [], [], [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.mcap"
        for _ in range(repeats):
            bare.append(_bare_mj_step(seconds))
            bare_c.append(_bare_mj_step(seconds, in_c=True))
            wall, res = loop_time("mujoco", seconds)
            plain.append(wall)
            logged.append(loop_time("mujoco", seconds, mcap_log(path)(truth))[0])  # as `run` logs
            python.append(loop_time("mujoco", seconds, engine="python")[0])
        size = path.stat().st_size
    b, c, p, g, py = min(bare), min(bare_c), min(plain), min(logged), min(python)
    steps = int(round(seconds / 1e-3))
    us = steps / 1e6
    return {"seconds": seconds, "steps": steps, "engine": res.recording.meta["loop_engine"],
            "bare_mj_step_s": b, "bare_mj_step_in_c_s": c, "run_s": p, "logged_run_s": g, "python_loop_run_s": py,
            "bare_us_per_step": b / us, "bare_in_c_us_per_step": c / us, "run_us_per_step": p / us,
            "logged_us_per_step": g / us, "python_loop_us_per_step": py / us, "log_bytes": size,
            "single_run_ratio": p / b, "ratio_to_mujoco_c_loop": p / c, "python_loop_ratio": py / b,
            "logging_overhead": (g - p) / p}


def stand_single_run(seconds: float, repeats: int) -> dict:
    """``stand_single_run_ratio``: the Case I run on the stand twin over bare mj_step of its model."""
    truth = paramsets.load(STAND_SET)
    bare, bare_c, plain, python = [], [], [], []
    for _ in range(repeats):
        bare.append(_bare_mj_step(seconds, truth=truth))
        bare_c.append(_bare_mj_step(seconds, in_c=True, truth=truth))
        wall, res = loop_time("mujoco", seconds, truth=truth)
        plain.append(wall)
        python.append(loop_time("mujoco", seconds, engine="python", truth=truth)[0])
    b, c, p, py = min(bare), min(bare_c), min(plain), min(python)
    us = int(round(seconds / 1e-3)) / 1e6
    return {"seconds": seconds, "params": truth.name, "fidelity": truth.fidelity,
            "engine": res.recording.meta["loop_engine"], "completed": res.completed,
            "bare_mj_step_s": b, "bare_mj_step_in_c_s": c, "run_s": p, "python_loop_run_s": py,
            "bare_us_per_step": b / us, "run_us_per_step": p / us, "python_loop_us_per_step": py / us,
            "stand_single_run_ratio": p / b, "ratio_to_mujoco_c_loop": p / c, "python_loop_ratio": py / b}
