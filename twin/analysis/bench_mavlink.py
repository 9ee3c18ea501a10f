"""Benchmarks of the MAVLink bridge (measured, never asserted by a test).

:func:`lockstep_realtime_factor`
    Seconds of plant time per second of wall clock for ``fly`` against a lockstep MuJoCo twin in its
    own process (target: 10 or more at 1 kHz), beside the same run in process, so the bridge's share
    is visible.
:func:`realtime_latency`
    A realtime vehicle at the control rate: command latency (measurement sent -> the command
    answering it received, at the vehicle) and tick lateness, p50 / p99 (target: p99 under 2 ms at
    1 kHz on loopback).

Both start ``aero-twin vehicle`` as a subprocess on a free loopback port and stop it afterwards.
``python -m twin.analysis.bench_mavlink [SECONDS]`` prints both as JSON.
"""

from __future__ import annotations

import contextlib
import json
import socket
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

from twin.sim import scenarios
from twin.core.errors import UserError
from twin.sim.experiment import run_scenario
from twin.io.mavlink.fly import fly_scenario


def _free_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


@contextlib.contextmanager
def vehicle_process(mode: str, *, backend: str = "twin", params: str = "paper", rate_hz: float = 1000.0,
                    stats_path: Path | None = None, limit_s: float = 600.0):
    """``aero-twin vehicle`` in its own process on a free loopback port; yields the URL to connect to."""
    port = _free_port()
    cmd = [sys.executable, "-m", "twin", "vehicle", "--backend", backend, "--mode", mode, "--params", params,
           "--rate", repr(rate_hz), "--listen", f"udpin:127.0.0.1:{port}", "--no-gcs", "--no-log",
           "--duration", repr(limit_s), "--quiet"]
    if stats_path is not None:
        cmd += ["--stats-json", str(stats_path)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        yield f"udpout:127.0.0.1:{port}"
    finally:
        proc.terminate()
        try:
            _, err = proc.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            _, err = proc.communicate()
        if proc.returncode not in (0, -15):
            raise UserError(f"the benchmark's vehicle process failed: {err.strip().splitlines()[-1:]}")


def lockstep_realtime_factor(seconds: float = 10.0, *, scenario: str = "case1", controller: str = "learning",
                             rate_hz: float = 1000.0) -> dict:
    """``fly`` of ``scenario`` against a lockstep MuJoCo twin: plant seconds per wall second.

    Returns
    -------
    dict
        ``realtime_factor`` (fly), ``in_process_realtime_factor`` (``run`` of the same),
        ``bridge_us_per_step`` (the difference per step, microseconds), round-trip percentiles, steps.
    """
    sc = scenarios.load(scenario).replace(control_rate_hz=float(rate_hz))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with vehicle_process("lockstep", params=sc.params, rate_hz=rate_hz) as url:
            t0 = time.perf_counter()
            fly = fly_scenario(sc, controller, url, duration=seconds)
            fly_wall = time.perf_counter() - t0
        t0 = time.perf_counter()
        local = run_scenario(sc, controller, "mujoco", duration=seconds)
        local_wall = time.perf_counter() - t0
    steps = fly.summary["steps"]
    loop_wall = fly.summary["wall_time_s"]
    rt = fly.summary["link"]["round_trip"] or {}
    return {
        "scenario": sc.name, "controller": controller, "rate_hz": rate_hz, "steps": steps,
        "realtime_factor": seconds / loop_wall,
        "realtime_factor_with_setup": seconds / fly_wall,
        "in_process_realtime_factor": seconds / local.summary["wall_time_s"],
        "in_process_with_setup": seconds / local_wall,
        "bridge_us_per_step": (loop_wall - local.summary["wall_time_s"]) / steps * 1e6,
        "round_trip_p50_ms": rt.get("p50_ms"), "round_trip_p99_ms": rt.get("p99_ms"),
    }


def realtime_latency(seconds: float = 10.0, *, scenario: str = "case1", controller: str = "learning",
                     rate_hz: float = 1000.0) -> dict:
    """A realtime MuJoCo twin at ``rate_hz`` flown for ``seconds``: latency and jitter, in ms.

    Returns
    -------
    dict
        ``latency_p50_ms``, ``latency_p99_ms``, ``latency_max_ms`` (vehicle side: measurement sent
        -> command received), ``lateness_p50_ms``, ``lateness_p99_ms`` (tick start against its
        schedule), ``held_measurements`` (lost on the way), ``failsafes``, ``steps``.
    """
    sc = scenarios.load(scenario).replace(control_rate_hz=float(rate_hz))
    with tempfile.TemporaryDirectory() as tmp:
        stats_path = Path(tmp) / "vehicle.json"
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            with vehicle_process("realtime", params=sc.params, rate_hz=rate_hz, stats_path=stats_path) as url:
                fly = fly_scenario(sc, controller, url, duration=seconds)
        doc = json.loads(stats_path.read_text())
    lat, late = doc.get("latency") or {}, doc.get("lateness") or {}
    return {
        "scenario": sc.name, "controller": controller, "rate_hz": rate_hz, "steps": fly.summary["steps"],
        "latency_p50_ms": lat.get("p50_ms"), "latency_p99_ms": lat.get("p99_ms"), "latency_max_ms": lat.get("max_ms"),
        "lateness_p50_ms": late.get("p50_ms"), "lateness_p99_ms": late.get("p99_ms"),
        "held_measurements": fly.summary["link"]["held_measurements"], "failsafes": doc.get("failsafes", []),
        "controller_compute_p99_ms": (fly.summary["link"]["controller_compute"] or {}).get("p99_ms"),
    }


def main(argv=None) -> int:
    args = sys.argv[1:] if argv is None else argv
    seconds = float(args[0]) if args else 10.0
    out = {"lockstep": lockstep_realtime_factor(seconds), "realtime": realtime_latency(seconds)}
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
