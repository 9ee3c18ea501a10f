"""The benchmark: every performance figure of the project, measured side by side in one run (a benchmark, not a test).

Each ratio is taken between two measurements made back to back in the same process, the best of a
few interleaved repeats of each, so the load of a shared machine cancels as far as it can. Keys of
the JSON (:func:`run_bench`), with their targets:

``single_run_ratio`` (<= 1.5)
    A 60-s Case I run (MuJoCo twin, learning controller, paper set, no logging: :func:`run_loop`
    from call to return, with its default engine, the compiled loop where it builds, as ``aero-twin
    run`` has it) over a bare ``mj_step`` loop in Python of the same compiled model for the same
    number of steps. Beside it in ``details.single_run``: the same run on the Python loop
    (``python_loop_ratio``) and the steps as one ``mj_step(m, d, nstep)`` call, MuJoCo's own C loop
    (``ratio_to_mujoco_c_loop``), so the figure can be read against both limits.
``stand_single_run_ratio`` (<= 1.5)
    The same, on the stand twin: the Case I run with the MuJoCo plant of the rotor-fidelity set
    ``real-aero`` (models/rotor.xml attached, the air forces set every physics step), over a bare
    ``mj_step`` loop in Python of that same compiled model. Beside it in ``details.stand_single_run``
    the Python loop's ratio and the ratio to MuJoCo's C loop.
``logging_overhead`` (<= 0.5)
    The same run with a full-rate MCAP log (:class:`twin.io.log.McapRecorder`, closing included):
    ``(with - without) / without``.
``peer_speedup`` (>= 50)
    The same closed loop on the analytic plant written as a python-control discrete-time nonlinear
    system (``control.nlsys``, ``dt`` = 1 ms, numpy in its update function) and simulated by
    ``control.input_output_response`` over the 1-ms grid, against the project's analytic run
    (:class:`twin.plants.analytic.AnalyticPlant` in :func:`run_loop`). The peer integrates the same
    discretization, so its trajectory equals the project's to round-off
    (``details.peer.max_abs_state_diff``).
``batch_efficiency`` (>= 0.7)
    Closed-loop batch throughput at n = 1000 (:func:`twin.sim.batch_loop.run_batch`, MuJoCo, learning) over
    bare stepping of the same engine: the plant's own ``mujoco.batch.Batch`` (same models, same
    threads) stepped one control period per ``step()`` call in a loop with nothing else, controls
    held at zero; both on one thread.
``batch_rollout_seconds_per_s``
    Simulated rollout-seconds per wall second of the closed-loop batch for n = 1, 100, 1000.
``rotor_batch_efficiency`` (>= 0.7)
    The same ratio on the stand twin: the closed-loop batch (learning) of n = 1000 distinct
    rotor-fidelity sets drawn around ``real-aero`` (Cy, h_cm, main.J, tail.kf_fwd within ±20 %), whose
    plant makes one ``Batch.step`` per physics step and sets the air forces between them, over bare
    stepping of a ``mujoco.batch.Batch`` of the plant's compiled model with its expanded fields (the
    same n and physics steps, one call per control period, nothing between calls, from the closed
    loop's states with their controls held); both on one thread, the bare steps interleaved with the
    closed loop's (a hundred slices of each), so the load of a shared machine falls on both alike. Rollout-seconds per wall second in ``details.rotor_batch``.
``rotor_vector_env_efficiency`` (>= 0.7)
    The Gymnasium vector environment on ``real-aero`` (n = 1000, Case I, 100 Hz: ten physics steps an
    environment step) over bare stepping of a ``mujoco.batch.Batch`` of the same compiled model, the
    same n and physics steps (:func:`twin.envs.throughput.measure_rotor`, handed in by ``aero-twin bench``
    for the batch section).
``controller_update_us``
    Microseconds per ``update()`` of each controller, replaying the measurements of a Case I run.
``mavlink_lockstep_realtime_factor`` (>= 10), ``mavlink_realtime_p99_latency_ms`` (<= 2)
    From :mod:`twin.bench.mavlink_figures` (a vehicle process on loopback).
``mavlink_lockstep_floor_us``, ``mavlink_bridge_us_per_step``, ``mavlink_bridge_over_floor`` (<= 3)
    From the same lockstep run as the factor: the raw two-process UDP round trip measured around
    it, the bridge's measured cost per step (the step minus the plant's and the controller's
    compute), their ratio; ``mavlink_lockstep_verdict`` says in a sentence whether 10x is met,
    missed, or ruled out by the floor itself (with both numbers).
``foxglove_realtime_p99_latency_ms`` (<= 2)
    The realtime vehicle's p99 command latency again, with the vehicle serving Foxglove and one
    Foxglove client (another process) subscribed to every channel at the full 1 kHz
    (:func:`twin.bench.mavlink_figures.realtime_latency` with ``foxglove=True``; the rate it
    received is in the details).
``render_fps`` (>= 60)
    From :func:`twin.bench.render_rate.measure_render_fps` (640x480, the fast quality, H.264 encoding included).
``env_steps_per_s[n]``, ``single_env_steps_per_s``, ``vector_env_efficiency`` (>= 0.7)
    The Gymnasium environments' stepping (:mod:`twin.envs.throughput`, handed in by ``aero-twin
    bench`` as an extra measurement, since the environments are a front end above this layer).

``stand_closed_loop_worst_pitch_rms_rad`` (<= 0.02), ``stand_closed_loop_worst_yaw_rms_rad`` (<= 0.03),
``stand_closed_loop_worst_steady_volts_gap_V`` (<= 0.5)
    Not a speed: the stand twin's fidelity under feedback (section ``fidelity``). Every shipped
    closed-loop run of the real AERO replayed on the MuJoCo stand twin (``real-aero``) in closed loop
    with the controller that ran it (:func:`twin.analysis.closed_loop_replay.closed_loop_replay`): the
    largest over the runs of the RMS from the reference's step to the end, and of the gap between the
    twin's and the stand's steady voltages (the last 10 s). Per run in ``stand_closed_loop``.

A figure that cannot be measured here is ``null`` with the reason in ``unavailable``.
"""


from __future__ import annotations

import time
from typing import Callable

from twin.analysis.calibration_quality import closed_loop_targets
from twin.analysis.closed_loop_replay import closed_loop_replay
from twin.bench import mavlink_figures as mb
from twin.bench.batch_engine import batch, rotor_batch
from twin.bench.controller_cost import controller_updates
from twin.bench.peer import peer
from twin.bench.single_run import STAND_SET, machine, single_run, stand_single_run
from twin.core import params as paramsets
from twin.core.errors import UserError
from twin.io.reallogs import shipped
from twin.io.reallogs.load import load_log

TARGETS = {
    "single_run_ratio": ("<=", 1.5), "stand_single_run_ratio": ("<=", 1.5), "logging_overhead": ("<=", 0.5), "peer_speedup": (">=", 50.0),
    "batch_efficiency": (">=", 0.7), "rotor_batch_efficiency": (">=", 0.7), "rotor_vector_env_efficiency": (">=", 0.7),
    "mavlink_lockstep_realtime_factor": (">=", 10.0),
    "mavlink_realtime_p99_latency_ms": ("<=", 2.0), "foxglove_realtime_p99_latency_ms": ("<=", 2.0),
    "render_fps": (">=", 60.0),
    "mavlink_bridge_over_floor": ("<=", 3.0),
    "vector_env_efficiency": (">=", 0.7),
    "stand_closed_loop_worst_pitch_rms_rad": ("<=", 0.02), "stand_closed_loop_worst_yaw_rms_rad": ("<=", 0.03),
    "stand_closed_loop_worst_steady_volts_gap_V": ("<=", 0.5),
}
#: The parts of the benchmark, for ``run_bench(only=...)`` (``aero-twin bench --only``).
SECTIONS = ("single", "peer", "batch", "controllers", "mavlink", "render", "gym", "fidelity")



# -- the other engineers' figures -----------------------------------------------------------------------
def mavlink(seconds: float, repeats: int = 1) -> tuple[dict, dict]:
    """The MAVLink figures from :mod:`twin.bench.mavlink_figures`, best of ``repeats`` runs each (highest
    lockstep factor, lowest p99 latency), as for the other figures; ``(figures, unavailable reasons)``.

    Every run is kept in the details; a run that fails (a failsafe on a loaded machine, say) is
    listed with its reason and the figure comes from the others.
    """
    figures, missing, details = {}, {}, {}
    for key, fn, field_name, best, kw in (
            ("mavlink_lockstep_realtime_factor", "lockstep_realtime_factor", "realtime_factor", max, {}),
            ("mavlink_realtime_p99_latency_ms", "realtime_latency", "latency_p99_ms", min, {}),
            ("foxglove_realtime_p99_latency_ms", "realtime_latency", "latency_p99_ms", min, {"foxglove": True})):
        if not hasattr(mb, fn):
            missing[key] = f"twin.bench.mavlink_figures has no {fn}()"
            continue
        if kw.get("foxglove"):
            try:
                import foxglove  # noqa: F401  (the live extra)
                import websockets  # noqa: F401
            except ImportError as exc:
                figures[key] = None
                missing[key] = f"the live extra is not installed ({exc})"
                continue
        runs, failures = [], []
        for _ in range(repeats):
            try:
                doc = getattr(mb, fn)(seconds, **kw)
            except (UserError, RuntimeError, OSError, TimeoutError, ValueError) as exc:
                failures.append(f"{fn}() failed: {exc}")
                continue
            if doc.get(field_name) is None:
                failures.append(f"{fn}() returned no {field_name}")
                continue
            runs.append(doc)
        if runs:
            chosen = best(runs, key=lambda d: d[field_name])
            figures[key] = chosen[field_name]
            details[fn + ("_foxglove" if kw else "")] = dict(chosen, runs=[d[field_name] for d in runs],
                                                              failed_runs=failures)
            if fn == "lockstep_realtime_factor":
                # the floor and the bridge of the chosen run: measured in the same run, so their ratio holds
                figures["mavlink_lockstep_floor_us"] = chosen.get("mavlink_lockstep_floor_us")
                figures["mavlink_bridge_us_per_step"] = chosen.get("bridge_us_per_step")
                figures["mavlink_bridge_over_floor"] = chosen.get("bridge_over_floor")
                figures["mavlink_lockstep_verdict"] = chosen.get("verdict")
        else:
            figures[key] = None
            missing[key] = "; ".join(failures) or f"{fn}() did not run"
    figures["_details"] = details
    return figures, missing


def fidelity(quick: bool = False) -> dict:
    """The stand twin against every shipped closed-loop run, each with its own controller, in closed loop.

    ``quick`` replays the first run only (a smoke run).
    """
    runs = shipped.closed_loop_runs()
    p = paramsets.load(STAND_SET)
    per = {}
    for name in list(runs)[:1] if quick else runs:
        res = closed_loop_replay(load_log(shipped.PREFIX + name), runs[name], p, "mujoco")
        row = closed_loop_targets(res)
        per[name] = {"controller": runs[name], "plant": res.record["plant"], "params": res.record["params"],
                     "pitch_rms_rad": row["pitch_rad"]["rms"], "yaw_rms_rad": row["yaw_rad"]["rms"],
                     "steady_volts_gap_V": {m: row[f"steady_{m}_V"]["difference"] for m in ("main", "tail")}}
    return {"stand_closed_loop": per,
            "stand_closed_loop_worst_pitch_rms_rad": max(r["pitch_rms_rad"] for r in per.values()),
            "stand_closed_loop_worst_yaw_rms_rad": max(r["yaw_rms_rad"] for r in per.values()),
            "stand_closed_loop_worst_steady_volts_gap_V": max(abs(g) for r in per.values()
                                                              for g in r["steady_volts_gap_V"].values())}


def render(seconds: float) -> tuple[float | None, dict, str | None]:
    """``render_fps`` from :func:`twin.bench.render_rate.measure_render_fps`; ``(fps, details, reason if null)``."""
    try:
        from twin.bench import render_rate as rd  # GL and MuJoCo's renderer: only the render figure needs them
    except ImportError as exc:
        return None, {}, f"twin.bench.render_rate is not importable ({exc})"
    try:
        b = rd.measure_render_fps(seconds=seconds)
    except (UserError, RuntimeError, OSError, ImportError) as exc:
        return None, {}, f"measure_render_fps() failed: {exc}"
    return float(b.fps), {"frames": b.frames, "wall_s": b.wall_s, "backend": b.backend, "size": list(b.size),
                          "quality": b.quality, "seconds_of_video": seconds}, None


# -- the whole benchmark -----------------------------------------------------------------------------
def run_bench(quick: bool = False, progress: Callable[[str], None] | None = None, only=None, extras=()) -> dict:
    """Measure every figure; ``quick`` shortens each (a smoke run: the figures are then rough).

    ``only``: a sequence of :data:`SECTIONS` to measure (default: all); the others are left out of
    the document.

    ``extras``: ``(section, measure)`` pairs of measurements from layers above this one (``gym``: the
    Gymnasium environments); ``measure(quick, say)`` returns figures (with their raw times under
    ``details``), or raises ImportError when what it measures is not installed (the figures are then null).

    Returns
    -------
    dict
        The keys of the module docstring, ``targets``, ``unavailable`` (reasons for nulls),
        ``details`` (the raw times) and ``machine``.
    """
    say = progress or (lambda text: None)
    seconds = 2.0 if quick else 60.0
    repeats = 1 if quick else 3
    out: dict = {"quick": quick, "machine": machine()}
    unavailable: dict = {}
    details: dict = {}
    start = time.perf_counter()

    want = set(SECTIONS if only is None else only)
    unknown = want - set(SECTIONS)
    if unknown:
        raise UserError(f"bench: no section {', '.join(sorted(unknown))}; the sections are {', '.join(SECTIONS)}.")
    if "single" in want:
        say(f"single run: {seconds:g} s of Case I on MuJoCo, bare / plain / logged, {repeats}x")
        s = single_run(seconds, repeats)
        details["single_run"] = s
        out["single_run_ratio"] = s["single_run_ratio"]
        out["logging_overhead"] = s["logging_overhead"]

    if "single" in want:
        say(f"stand twin: {seconds:g} s of Case I on the MuJoCo stand twin ({STAND_SET}), bare / plain, {repeats}x")
        st = stand_single_run(seconds, repeats)
        details["stand_single_run"] = st
        out["stand_single_run_ratio"] = st["stand_single_run_ratio"]

    if "peer" in want:
        say(f"peer: python-control against the analytic run, {seconds:g} s, {repeats}x")
        p = peer(seconds, repeats)
        details["peer"] = p
        out["peer_speedup"] = p["peer_speedup"]

    if "batch" in want:
        steps_by_n = {1: 200, 100: 50, 1000: 20} if quick else {1: 5000, 100: 1000, 1000: 1000}
        say(f"batch: n = {', '.join(map(str, steps_by_n))} on MuJoCo, closed loop and bare stepping, {repeats}x")
        b = batch(steps_by_n, repeats)
        details["batch"] = b
        out["batch_efficiency"] = b["batch_efficiency"]
        out["batch_rollout_seconds_per_s"] = {n: e["rollout_seconds_per_s"] for n, e in b["per_n"].items()}
        n_rotor, steps_rotor = (100, 20) if quick else (1000, 1000)
        say(f"batch: the stand twin ({STAND_SET} and draws around it), n = {n_rotor}, closed loop and bare "
            f"stepping, {repeats}x")
        rb = rotor_batch(n_rotor, steps_rotor, repeats)
        details["rotor_batch"] = rb
        out["rotor_batch_efficiency"] = rb["rotor_batch_efficiency"]

    if "controllers" in want:
        say("controllers: update() over a Case I run")
        out["controller_update_us"] = controller_updates(min(seconds, 10.0), repeats)

    if "mavlink" in want:
        say(f"MAVLink: lockstep and realtime vehicle processes on loopback (realtime also with a Foxglove client), "
            f"{repeats}x")
        mv, missing = mavlink(2.0 if quick else 10.0, repeats)
        details["mavlink"] = mv.pop("_details", {})
        out["mavlink_lockstep_realtime_factor"] = mv.get("mavlink_lockstep_realtime_factor")
        out["mavlink_realtime_p99_latency_ms"] = mv.get("mavlink_realtime_p99_latency_ms")
        out["foxglove_realtime_p99_latency_ms"] = mv.get("foxglove_realtime_p99_latency_ms")
        for key in ("mavlink_lockstep_floor_us", "mavlink_bridge_us_per_step", "mavlink_bridge_over_floor",
                    "mavlink_lockstep_verdict"):
            out[key] = mv.get(key)
        unavailable.update(missing)

    if "render" in want:
        say("render: offscreen frames and H.264")
        fps, rdet, reason = render(2.0 if quick else 10.0)
        out["render_fps"] = fps
        details["render"] = rdet
        if reason:
            unavailable["render_fps"] = reason

    if "fidelity" in want:
        say(f"fidelity: the shipped closed-loop runs of a real AERO on the MuJoCo stand twin ({STAND_SET}), "
            f"each with its own controller")
        out.update(fidelity(quick))

    for name, measure_extra in extras:
        if name not in want:
            continue
        try:
            figures = dict(measure_extra(quick, say))
        except ImportError as exc:
            unavailable[name] = f"not installed here ({exc})"
            continue
        details.setdefault(name, {}).update(figures.pop("details", {}))
        out.update(figures)

    out["targets"] = {k: f"{op} {v:g}" for k, (op, v) in TARGETS.items()}
    out["met"] = {k: _met(out.get(k), op, v) for k, (op, v) in TARGETS.items() if k in out}
    out["unavailable"] = unavailable
    out["details"] = details
    out["bench_wall_s"] = time.perf_counter() - start
    return out


def _met(value, op: str, target: float):
    if value is None:
        return None
    return bool(value <= target) if op == "<=" else bool(value >= target)
