"""Benchmarks of the MAVLink bridge (measured, never asserted by a test).

:func:`udp_floor`
    The floor under any bridge between two processes: a raw UDP ping-pong between this process and
    a bare echo process on loopback, with datagrams of the per-step frames' sizes (the command out,
    AERO_MEAS back), no MAVLink code on either side; blocking and busy-polling, median of thousands.
:func:`lockstep_realtime_factor`
    Seconds of plant time per second of wall clock for ``fly`` against a lockstep MuJoCo twin in its
    own process (target: 10 or more at 1 kHz), with the floor measured in the same call and the
    measured breakdown of a step (:func:`lockstep_breakdown`: per-phase ``CLOCK_MONOTONIC``
    timestamps in both processes, every step), so the bridge's cost is read against the floor.
:func:`realtime_latency`
    A realtime vehicle at the control rate: command latency (measurement sent -> the command
    answering it received, at the vehicle) and tick lateness, p50 / p99 (target: p99 under 2 ms at
    1 kHz on loopback). With ``foxglove=True`` the vehicle also serves Foxglove
    (``--foxglove``) and a Foxglove client in a third process (:mod:`twin.io.live.probe`)
    subscribes to every channel for the whole flight: the same figures with the live view at the
    full 1 kHz (the target: p99 still under 2 ms), and the rate the client received.

Each starts ``aero-twin vehicle`` (or the echo) as a subprocess on a free loopback port and stops it
afterwards. ``python -m twin.bench.mavlink_figures --help`` runs them from the command line (the same figures
as ``aero-twin bench --only mavlink``, one run each, as JSON).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import select
import socket
import statistics
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from twin.core.errors import UserError
from twin.core.measurement import Measurement
from twin.io.mavlink import protocol as P
from twin.io.mavlink import step_codec
from twin.io.mavlink.fly import fly_scenario
from twin.io.mavlink.remote_plant import VehicleStopped
from twin.io.mavlink.shm_link import wait_served
from twin.sim import scenarios
from twin.sim.experiment import run_scenario

#: Factor a lockstep step may cost over the floor, besides the plant's and the controller's compute (the target,
#: docs/performance.md §4.1).
FLOOR_BUDGET = 3.0
#: The lockstep target: plant seconds per wall second.
TARGET_FACTOR = 10.0

def _free_port(kind: int = socket.SOCK_DGRAM) -> int:
    """A loopback port nothing is bound to now: UDP (a vehicle's link) or, with ``socket.SOCK_STREAM``, TCP."""
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def vehicle_process(mode: str, *, backend: str = "twin", params: str = "paper", rate_hz: float = 1000.0,
                    stats_path: Path | None = None, limit_s: float = 600.0, extra=(), transport: str = "udp"):
    """``aero-twin vehicle`` in its own process; yields the URL to connect to.

    ``transport``: ``udp`` (a free loopback port) or ``shm`` (a shared-memory link of a fresh name,
    :mod:`twin.io.mavlink.shm_link`; yielded once the vehicle has created it).
    """
    if transport == "shm":
        name = f"bench-{os.getpid()}-{time.monotonic_ns() % 10**9}"
        listen = connect = f"shm:{name}"
    elif transport == "udp":
        port = _free_port()
        listen, connect = f"udpin:127.0.0.1:{port}", f"udpout:127.0.0.1:{port}"
    else:
        raise ValueError(f"transport must be 'udp' or 'shm', got {transport!r}")
    cmd = [sys.executable, "-m", "twin", "vehicle", "--backend", backend, "--mode", mode, "--params", params,
           "--rate", repr(rate_hz), "--listen", listen, "--no-gcs", "--no-log",
           "--duration", repr(limit_s), "--quiet"]
    if stats_path is not None:
        cmd += ["--stats-json", str(stats_path)]
    cmd += list(extra)
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        if transport == "shm":
            if not wait_served(name, 30.0, alive=lambda: proc.poll() is None):
                raise UserError(f"the benchmark's vehicle process did not create {connect}")
        yield connect
    finally:
        proc.terminate()
        try:
            _, err = proc.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            _, err = proc.communicate()
        if proc.returncode not in (0, -15):
            raise UserError(f"the benchmark's vehicle process failed: {err.strip().splitlines()[-1:]}")


# -- the floor: a raw round trip ----------------------------------------------------------------------
def per_step_frames() -> tuple[bytes, bytes]:
    """The two frames of a lockstep step as the bridge sends them: ``(command, AERO_MEAS)``.

    Their lengths set the floor's datagrams (what "MAVLink-sized" means here).
    """
    import numpy as np


    mav = mavlink.MAVLink(None, *P.CONTROLLER_ID)
    cmd = P.command_prepacked(1001, [3.1, -2.7], 24.0).pack(mav)
    m = Measurement(0.001, np.array([0.1, -0.2]), np.array([0.3, 0.4]), np.array([0.1, -0.2, 0.3, 0.4]),
                    np.array([3.1, -2.7]), None, np.zeros(2))
    meas = P.measurement_message(1, m, 1001, P.FLAG_ARMED).pack(mav)
    return cmd, meas


def _echo_main(mode: str, reply_len: int) -> None:  # pragma: no cover - runs in the echo process
    """The echo process: answer every datagram at once with ``reply_len`` bytes (stdlib only, no MAVLink).

    ``mode`` ``blocking`` sleeps in ``recvfrom``; ``spin`` polls a non-blocking socket, giving the
    core away every 0.1 ms as the bridge's busy-poll does. Stops on ``b"stop"`` or 20 s of silence.
    """
    import os as _os
    import socket as _socket
    import sys as _sys
    import time as _time

    sock = _socket.socket(_socket.AF_INET, _socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    _sys.stdout.write(f"{sock.getsockname()[1]}\n")
    _sys.stdout.flush()
    reply = b"\xfd" + bytes(reply_len - 1)
    if mode == "blocking":
        sock.settimeout(20.0)
        try:
            while True:
                data, addr = sock.recvfrom(4096)
                if data == b"stop":
                    return
                sock.sendto(reply, addr)
        except _socket.timeout:
            return
    sock.setblocking(False)
    recv, send, now, yield_ = sock.recvfrom, sock.sendto, _time.monotonic, _os.sched_yield
    last = next_yield = now()
    while True:
        try:
            data, addr = recv(4096)
        except BlockingIOError:
            t = now()
            if t >= next_yield:
                if t - last > 20.0:
                    return
                yield_()
                next_yield = t + 1e-4
            continue
        if data == b"stop":
            return
        send(reply, addr)
        last = next_yield = now()
        next_yield += 1e-4


def _ping_pong(sock, peer, request: bytes, n: int, mode: str) -> list:
    """``n`` round trips to the echo at ``peer``, in ns each (``time.monotonic_ns``)."""
    ns, yield_ = time.monotonic_ns, os.sched_yield
    out = []
    if mode == "blocking":
        sock.setblocking(True)
        sock.settimeout(5.0)
        recv = sock.recv
        for _ in range(n):
            t0 = ns()
            sock.sendto(request, peer)
            recv(4096)
            out.append(ns() - t0)
        return out
    sock.setblocking(False)
    recv = sock.recv
    for _ in range(n):
        t0 = ns()
        sock.sendto(request, peer)
        next_yield = t0 + 100_000
        while True:
            try:
                recv(4096)
                break
            except BlockingIOError:
                t = ns()
                if t >= next_yield:
                    if t - t0 > 5e9:
                        raise TimeoutError("the echo process stopped answering") from None
                    yield_()
                    next_yield = t + 100_000
        out.append(ns() - t0)
    return out


def _summary_us(samples_ns) -> dict:
    xs = sorted(samples_ns)
    q = lambda f: xs[min(len(xs) - 1, int(f * len(xs)))] / 1e3  # noqa: E731
    return {"p50_us": q(0.5), "p10_us": q(0.1), "p99_us": q(0.99), "mean_us": statistics.fmean(xs) / 1e3,
            "n": len(xs)}


def udp_floor(n: int = 5000, warmup: int = 500, modes=("blocking", "spin")) -> dict:
    """The raw two-process UDP round trip on loopback with the per-step frames' sizes.

    For each waiting mode a bare echo process (:func:`_echo_main`, no MAVLink code) answers ``n``
    datagrams of the command's length with one of AERO_MEAS's length, after ``warmup`` unmeasured
    ones. ``blocking``: both sides sleep in ``recv``; ``spin``: both busy-poll non-blocking
    sockets (yielding the core every 0.1 ms, as the bridge does).

    Returns
    -------
    dict
        ``floor_us``: the lower of the modes' median round trips (the cheapest a raw round trip
        is here), ``floor_mode``, and per mode ``p50_us``, ``p10_us``, ``p99_us``, ``mean_us``;
        ``request_bytes``, ``reply_bytes``, ``load_average``.
    """
    import inspect

    request, reply = per_step_frames()
    source = inspect.getsource(_echo_main)
    out = {"request_bytes": len(request), "reply_bytes": len(reply), "modes": {},
           "load_average": list(os.getloadavg())}
    for mode in modes:
        code = f"{source}\n_echo_main({mode!r}, {len(reply)})\n"
        proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        peer = None
        try:
            ready, _, _ = select.select([proc.stdout], [], [], 20.0)
            line = proc.stdout.readline() if ready else ""
            if not line.strip().isdigit():
                raise UserError("the floor's echo process did not start (no port on its output within 20 s).")
            peer = ("127.0.0.1", int(line))
            sock.bind(("127.0.0.1", 0))
            _ping_pong(sock, peer, request, warmup, mode)
            out["modes"][mode] = _summary_us(_ping_pong(sock, peer, request, n, mode))
        finally:
            if peer is not None:
                with contextlib.suppress(OSError):
                    sock.setblocking(True)
                    sock.sendto(b"stop", peer)
            sock.close()
            try:
                proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
    best = min(out["modes"], key=lambda m: out["modes"][m]["p50_us"])
    out["floor_us"] = out["modes"][best]["p50_us"]
    out["floor_mode"] = best
    return out


# -- the breakdown of a lockstep step -----------------------------------------------------------------
#: The phases of one lockstep step, in order; their sum is the step (command handed over to the next).
#: ``plant_step`` and ``controller_compute`` are the plant's and the controller's own compute (the
#: latter: the loop, the controller's update and the loop's recording); the rest is the bridge.
STEP_PHASES = ("command_encode", "command_send", "command_transit", "vehicle_receive_decode", "plant_step",
               "measurement_encode", "measurement_send", "measurement_transit", "controller_receive_decode",
               "controller_compute")
COMPUTE_PHASES = ("plant_step", "controller_compute")


def lockstep_breakdown(controller_rows, vehicle_rows, skip: int = 100) -> dict:
    """Per-phase durations of lockstep steps from the two processes' timestamps.

    Parameters
    ----------
    controller_rows : sequence of (step, *CONTROLLER_PHASES)
        ``RemotePlant.phases`` (``fly_scenario(..., trace_phases=True).phases``), ns.
    vehicle_rows : sequence of (step, *VEHICLE_PHASES)
        The vehicle's ``stats.phases`` (``aero-twin vehicle --trace-phases``), ns, same clock.
    skip : int
        Steps left out at the start (the first steps pay for caches and imports).

    Returns
    -------
    dict
        ``phases``: per :data:`STEP_PHASES` name ``p50_us`` and ``mean_us``; ``step``: the whole
        step (from one command handed over to the next); ``bridge``: per step, the step minus the
        plant's and the controller's compute; ``compute``: their sum; ``telemetry_off_path``: the
        vehicle's ATTITUDE/ACTUATOR_OUTPUT_STATUS after AERO_MEAS (overlaps the controller);
        ``steps``: how many steps went in.
    """
    import numpy as np

    ctrl = {int(r[0]): r for r in controller_rows}
    veh = {int(r[0]): r for r in vehicle_rows}
    cols = {name: [] for name in STEP_PHASES}
    telemetry = []
    for k in sorted(ctrl):
        if k < skip or k not in veh or k + 1 not in ctrl:
            continue
        _, called, encoded, written, m_rx, decoded = ctrl[k]
        _, c_rx, c_dec, stepped, m_enc, m_sent, tel = veh[k]
        nxt = ctrl[k + 1][1]
        if not (m_rx and c_rx):
            continue          # a resent command or a datagram without its receive stamp
        for name, d in zip(STEP_PHASES, (encoded - called, written - encoded, c_rx - written, c_dec - c_rx,
                                          stepped - c_dec, m_enc - stepped, m_sent - m_enc, m_rx - m_sent,
                                          decoded - m_rx, nxt - decoded)):
            cols[name].append(d)
        telemetry.append(tel - m_sent)
    if not telemetry:
        return {"steps": 0}
    a = {k: np.asarray(v, dtype=np.float64) / 1e3 for k, v in cols.items()}
    step = sum(a.values())
    compute = a["plant_step"] + a["controller_compute"]

    def stat(x):
        return {"p50_us": float(np.median(x)), "mean_us": float(np.mean(x))}
    return {"steps": int(step.size), "phases": {k: stat(v) for k, v in a.items()}, "step": stat(step),
            "bridge": stat(step - compute), "compute": stat(compute),
            "telemetry_off_path": stat(np.asarray(telemetry, dtype=np.float64) / 1e3)}


def floor_verdict(floor_us: float, breakdown: dict, realtime_factor: float, rate_hz: float) -> dict:
    """Both lockstep figures against their targets, and whether the floor itself rules 10x out.

    The least a bridged step can cost is one raw round trip plus the plant's and the controller's
    own compute; if that exceeds a tenth of the control period, no bridge reaches 10x on this
    machine, and the verdict says so with both numbers instead of a plain miss.
    """
    period_us = 1e6 / rate_hz
    bridge = breakdown["bridge"]["p50_us"]
    compute = breakdown["compute"]["p50_us"]
    least = floor_us + compute
    best_possible = period_us / least
    out = {"bridge_over_floor": bridge / floor_us, "budget_us": FLOOR_BUDGET * floor_us,
           "bridge_within_budget": bool(bridge <= FLOOR_BUDGET * floor_us),
           "factor_at_floor": best_possible, "factor_met": bool(realtime_factor >= TARGET_FACTOR)}
    if best_possible < TARGET_FACTOR:
        out["verdict"] = (f"{TARGET_FACTOR:g}x is impossible on this machine: a raw round trip costs {floor_us:.1f} us "
                          f"and the plant and controller {compute:.1f} us, {least:.1f} us a step at the least, "
                          f"which allows {best_possible:.1f}x at {rate_hz:g} Hz; measured {realtime_factor:.1f}x.")
    elif out["factor_met"]:
        within = "within" if out["bridge_within_budget"] else "over"
        out["verdict"] = (f"met: {realtime_factor:.1f}x; the bridge costs {bridge:.1f} us a step, "
                          f"{bridge / floor_us:.2f}x the floor of {floor_us:.1f} us ({within} the "
                          f"{FLOOR_BUDGET:g}x budget of {FLOOR_BUDGET * floor_us:.1f} us).")
    else:
        out["verdict"] = (f"missed: {realtime_factor:.1f}x although the floor ({floor_us:.1f} us) allows "
                          f"{best_possible:.1f}x; the bridge costs {bridge:.1f} us a step, "
                          f"{bridge / floor_us:.2f}x the floor.")
    return out


def _vehicle_counted(stats_path: Path) -> str:
    """What a stopped run's vehicle counted (its ``--stats-json``), for the error that ends the run."""
    try:
        doc = json.loads(stats_path.read_text())
    except (OSError, ValueError):
        return "The vehicle wrote no statistics."
    return (f"The vehicle counted {doc['steps']} steps, {doc['commands']} commands, {doc['duplicates']} "
            f"duplicates, rejected {doc['rejected'] or 'none'}, failsafes {doc['failsafes'] or 'none'}.")


def lockstep_realtime_factor(seconds: float = 10.0, *, scenario: str = "case1", controller: str = "learning",
                             rate_hz: float = 1000.0, floor_round_trips: int = 5000, transport: str = "shm") -> dict:
    """``fly`` of ``scenario`` against a lockstep MuJoCo twin, with the floor measured around it.

    The floor (:func:`udp_floor`) is measured just before and just after the run, and the lower
    one counts, so that the bridge and the floor are compared under the same load. Both processes
    time-stamp every step's phases (:func:`lockstep_breakdown`; the stamps cost about 1 us a step,
    included in the figures).

    Returns
    -------
    dict
        ``realtime_factor`` (fly), ``mavlink_lockstep_floor_us``, ``cpu_us_per_step`` of each process, ``bridge_us_per_step`` (the
        median step minus the plant's and the controller's compute, measured), ``breakdown``,
        ``verdict`` (:func:`floor_verdict`), ``in_process_realtime_factor`` (``run`` of the same
        with its default engine), ``over_in_process_us_per_step`` (fly's wall time per step minus
        that run's), round-trip percentiles, steps, load averages.
    """
    sc = scenarios.load(scenario).replace(control_rate_hz=float(rate_hz))
    load_before = list(os.getloadavg())
    floor_before = udp_floor(floor_round_trips)
    with tempfile.TemporaryDirectory() as tmp, warnings.catch_warnings():
        warnings.simplefilter("ignore")
        stats_path = Path(tmp) / "vehicle.json"
        try:
            with vehicle_process("lockstep", params=sc.params, rate_hz=rate_hz, stats_path=stats_path,
                                 extra=["--trace-phases"], transport=transport) as url:
                t0, cpu0 = time.perf_counter(), time.process_time()
                fly = fly_scenario(sc, controller, url, duration=seconds, trace_phases=True)
                fly_wall, fly_cpu = time.perf_counter() - t0, time.process_time() - cpu0
        except VehicleStopped as exc:
            raise VehicleStopped(f"{exc} {_vehicle_counted(stats_path)}") from None
        vehicle_doc = json.loads(stats_path.read_text())
        vehicle_rows = vehicle_doc["phases"]["rows"]
    floor_after = udp_floor(floor_round_trips)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        t0 = time.perf_counter()
        local = run_scenario(sc, controller, "mujoco", duration=seconds)
        local_wall = time.perf_counter() - t0
    steps = fly.summary["steps"]
    loop_wall = fly.summary["wall_time_s"]
    rt = fly.summary["link"]["round_trip"] or {}
    floor = min((floor_before, floor_after), key=lambda f: f["floor_us"])
    breakdown = lockstep_breakdown(fly.phases or [], vehicle_rows)
    factor = seconds / loop_wall
    out = {
        "scenario": sc.name, "controller": controller, "rate_hz": rate_hz, "steps": steps,
        "transport": transport, "control_link": url,
        # who packed and read the per-step frames in each process (twin/io/mavlink/step_codec.py)
        "frame_codec": {"controller": step_codec.ENGINE, "vehicle": vehicle_doc.get("frame_codec")},
        "realtime_factor": factor,
        "realtime_factor_with_setup": seconds / fly_wall,
        "mavlink_lockstep_floor_us": floor["floor_us"],
        "bridge_us_per_step": breakdown["bridge"]["p50_us"] if breakdown.get("steps") else None,
        "in_process_realtime_factor": seconds / local.summary["wall_time_s"],
        "in_process_with_setup": seconds / local_wall,
        "in_process_engine": local.recording.meta.get("loop_engine"),
        "over_in_process_us_per_step": (loop_wall - local.summary["wall_time_s"]) / steps * 1e6,
        "round_trip_p50_ms": rt.get("p50_ms"), "round_trip_p99_ms": rt.get("p99_ms"),
        "floor": {"before": floor_before, "after": floor_after},
        "breakdown": breakdown,
        # CPU time (user + system) per step of each process: unlike wall-clock phases, what the
        # other jobs on a shared machine cannot inflate (busy-polling counts as CPU time, though)
        "cpu_us_per_step": {"controller": fly_cpu / steps * 1e6, "vehicle": vehicle_doc.get("cpu_s", math.nan) / steps * 1e6},
        "load_average": {"before": load_before, "after": list(os.getloadavg())},
    }
    if breakdown.get("steps"):
        out.update(floor_verdict(floor["floor_us"], breakdown, factor, rate_hz))
    return out


@contextlib.contextmanager
def foxglove_client(port: int, seconds: float):
    """A Foxglove client (:mod:`twin.io.live.probe`) in its own process, subscribed to every channel of
    ``ws://127.0.0.1:port`` for ``seconds``; yields a dict that holds its report once it has left."""
    report: dict = {}
    cmd = [sys.executable, "-m", "twin.io.live.probe", f"ws://127.0.0.1:{port}", "--seconds", repr(seconds)]
    end = time.monotonic() + 10.0
    while True:      # the vehicle process needs a moment to listen
        try:
            socket.create_connection(("127.0.0.1", port), timeout=1.0).close()
            break
        except OSError:
            if time.monotonic() > end:
                raise UserError(f"the benchmark's vehicle did not serve Foxglove on port {port}")
            time.sleep(0.1)
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(1.0)    # connected and subscribed before the flight starts
    try:
        yield report
    finally:
        out, err = proc.communicate(timeout=seconds + 30)
        if proc.returncode != 0:
            raise UserError(f"the benchmark's Foxglove client failed: {err.strip().splitlines()[-1:]}")
        report.update(json.loads(out))


def realtime_latency(seconds: float = 10.0, *, scenario: str = "case1", controller: str = "learning",
                     rate_hz: float = 1000.0, foxglove: bool = False) -> dict:
    """A realtime MuJoCo twin at ``rate_hz`` flown for ``seconds``: latency and jitter, in ms.

    ``foxglove``: with the vehicle serving Foxglove and a client subscribed to everything (the
    result then also has ``foxglove_state_hz``, the rate of ``/aero/state`` the client received, and
    ``foxglove_messages``, per topic).

    Returns
    -------
    dict
        ``latency_p50_ms``, ``latency_p99_ms``, ``latency_max_ms`` (vehicle side: measurement sent
        -> command received), ``lateness_p50_ms``, ``lateness_p99_ms`` (tick start against its
        schedule), ``held_measurements`` (lost on the way), ``failsafes``, ``steps``.
    """
    sc = scenarios.load(scenario).replace(control_rate_hz=float(rate_hz))
    fox_port = _free_port(socket.SOCK_STREAM) if foxglove else None
    client: dict = {}
    with tempfile.TemporaryDirectory() as tmp:
        stats_path = Path(tmp) / "vehicle.json"
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            with vehicle_process("realtime", params=sc.params, rate_hz=rate_hz, stats_path=stats_path,
                                 extra=["--foxglove", str(fox_port)] if foxglove else ()) as url:
                if foxglove:
                    with foxglove_client(fox_port, seconds + 2.0) as client:
                        fly = fly_scenario(sc, controller, url, duration=seconds)
                else:
                    fly = fly_scenario(sc, controller, url, duration=seconds)
        doc = json.loads(stats_path.read_text())
    lat, late = doc.get("latency") or {}, doc.get("lateness") or {}
    extra = {}
    if foxglove:
        extra = {"foxglove_state_hz": client.get("rate_hz", {}).get("/aero/state"),
                 "foxglove_messages": client.get("messages", {}), "foxglove_client_seconds": client.get("seconds")}
    return {**extra,
        "scenario": sc.name, "controller": controller, "rate_hz": rate_hz, "steps": fly.summary["steps"],
        "latency_p50_ms": lat.get("p50_ms"), "latency_p99_ms": lat.get("p99_ms"), "latency_max_ms": lat.get("max_ms"),
        "lateness_p50_ms": late.get("p50_ms"), "lateness_p99_ms": late.get("p99_ms"),
        "held_measurements": fly.summary["link"]["held_measurements"], "failsafes": doc.get("failsafes", []),
        "controller_compute_p99_ms": (fly.summary["link"]["controller_compute"] or {}).get("p99_ms"),
    }


def summary_lines(doc: dict) -> list[str]:
    """The figures of :func:`main`'s document as a few lines of text."""
    lines = []
    ls = doc.get("lockstep")
    if ls:
        codec = ls.get("frame_codec") or {}
        lines.append(f"lockstep over {ls.get('transport', 'udp')} (frames in {codec.get('controller', '?')} / "
                     f"{codec.get('vehicle', '?')}): {ls['realtime_factor']:.2f}x real time at {ls['rate_hz']:g} Hz "
                     f"(target {TARGET_FACTOR:g}); floor {ls['mavlink_lockstep_floor_us']:.1f} us "
                     f"(raw UDP round trip, {ls['floor']['before']['floor_mode']}), bridge "
                     f"{ls['bridge_us_per_step']:.1f} us a step (budget {FLOOR_BUDGET:g}x the floor)")
        b = ls["breakdown"]
        if b.get("steps"):
            lines.append("  per step, median us: " + ", ".join(
                f"{k} {v['p50_us']:.1f}" for k, v in b["phases"].items()) + f"; step {b['step']['p50_us']:.1f}")
            lines.append("  " + ls["verdict"])
        lines.append(f"  load average before / after: {ls['load_average']['before'][0]:.2f} / "
                     f"{ls['load_average']['after'][0]:.2f}")
    fl = doc.get("floor")
    if fl:
        lines.append(f"floor: {fl['floor_us']:.1f} us (" + ", ".join(
            f"{m} p50 {v['p50_us']:.1f} mean {v['mean_us']:.1f}" for m, v in fl["modes"].items())
            + f"); load average {fl['load_average'][0]:.2f}")
    rt = doc.get("realtime")
    if rt:
        lines.append(f"realtime: command latency p50 {rt['latency_p50_ms']:.3f} ms, p99 {rt['latency_p99_ms']:.3f} ms "
                     f"(target 2), tick lateness p99 {rt['lateness_p99_ms']:.3f} ms, "
                     f"{rt['held_measurements']} held, {len(rt['failsafes'])} failsafe(s)")
    fx = doc.get("realtime_with_foxglove")
    if fx:
        lines.append(f"realtime with a Foxglove client: command latency p50 {fx['latency_p50_ms']:.3f} ms, p99 "
                     f"{fx['latency_p99_ms']:.3f} ms (target 2); the client got /aero/state at "
                     f"{fx['foxglove_state_hz'] or 0:.0f} Hz")
    return lines


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog=f"python -m {__spec__.name if __spec__ else __name__}",
        description="The MAVLink bridge's figures: the lockstep realtime factor with the raw UDP floor and the "
                    "measured breakdown of a step, and the realtime latency. Prints a summary on stderr and the "
                    "JSON on stdout. 'aero-twin bench --only mavlink' runs the same, best of 3.")
    parser.add_argument("seconds", nargs="?", type=float, default=10.0,
                        help="plant seconds of each run (default: %(default)s)")
    parser.add_argument("--transport", choices=("shm", "udp"), default="shm",
                        help="the lockstep run's control link: shared memory (the default for a controller on "
                             "the vehicle's host) or UDP on loopback (default: %(default)s)")
    parser.add_argument("--only", choices=("lockstep", "realtime", "floor", "foxglove"), default=None,
                        help="one figure only (floor: the raw round trip alone; foxglove: the realtime latency with "
                             "a Foxglove client)")
    args = parser.parse_args(argv)
    out = {}
    if args.only in (None, "lockstep"):
        out["lockstep"] = lockstep_realtime_factor(args.seconds, transport=args.transport)
    if args.only == "floor":
        out["floor"] = udp_floor()
    if args.only in (None, "realtime"):
        out["realtime"] = realtime_latency(args.seconds)
    if args.only in (None, "foxglove"):
        out["realtime_with_foxglove"] = realtime_latency(args.seconds, foxglove=True)
    for line in summary_lines(out):
        print(line, file=sys.stderr)
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
