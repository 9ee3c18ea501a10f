"""What a vehicle counts and logs while it serves: counters, timing samples, the per-step log layout."""

from __future__ import annotations

import collections
from dataclasses import dataclass, field

import numpy as np

#: Latency and lateness samples kept for the final percentiles (about 16 minutes at 1 kHz).
MAX_SAMPLES = 1_000_000
#: Channels of the vehicle's own log, one row per control step (``t`` is time since the vehicle
#: started: plant time in lockstep, wall-clock time in realtime; it keeps growing across resets).
LOG_CHANNELS = ("t", "theta", "psi", "theta_dot", "psi_dot",
                "meas_theta", "meas_psi", "meas_theta_dot", "meas_psi_dot", "v_p", "v_y", "dist_p", "dist_y",
                "link.step", "link.armed", "link.failsafe", "link.latency_s", "link.lateness_s")
#: Per-step timestamps a lockstep vehicle keeps when asked (``Vehicle(trace_phases=True)``), in
#: order, as ``time.monotonic_ns()`` (CLOCK_MONOTONIC: comparable with the controller's on one host).
#: Each row is ``(step, *stamps)``: the command datagram returned by ``recvfrom``, the command decoded
#: and accepted, the plant stepped, AERO_MEAS framed, AERO_MEAS sent, the ground-station telemetry sent.
VEHICLE_PHASES = ("command_received", "command_decoded", "plant_stepped", "measurement_encoded",
                  "measurement_sent", "telemetry_sent")
#: The controller's side (``RemotePlant(trace_phases=True)``), one row per lockstep step ``(step, *stamps)``:
#: the loop hands its command over (``step`` called), the command framed, the command sent, the
#: measurement datagram returned by ``recvfrom``, the measurement decoded.
CONTROLLER_PHASES = ("step_called", "command_encoded", "command_sent", "measurement_received",
                     "measurement_decoded")


@dataclass
class VehicleStats:
    """What a vehicle counted while serving.

    Attributes
    ----------
    steps : int
        Control periods the plant advanced.
    rejected : Counter
        Commands refused, by reason (``non_finite``, ``out_of_range``, ``bad_group``, ``disarmed``,
        ``stale``, ``not_control_link``, ...). None of them was applied.
    failsafes : list of (float, str)
        Monotonic time and reason of each failsafe (watchdog, lost heartbeat).
    latency_s : list of float
        Realtime: measurement sent -> command answering it received, s.
    lateness_s : list of float
        Realtime: how late each tick started against its schedule, s.
    """

    steps: int = 0
    commands: int = 0
    duplicates: int = 0
    rejected: collections.Counter = field(default_factory=collections.Counter)
    failsafes: list = field(default_factory=list)
    latency_s: list = field(default_factory=list)
    lateness_s: list = field(default_factory=list)
    overruns: int = 0
    phases: list | None = None     # rows of (step, *VEHICLE_PHASES) when tracing, else None
    cpu_s: float = 0.0             # CPU time (user + system) of the process while serving, s

    def percentiles(self) -> dict:
        """p50 / p99 / max of latency and lateness, in ms (None where nothing was measured)."""
        out = {}
        for name, xs in (("latency", self.latency_s), ("lateness", self.lateness_s)):
            if xs:
                a = np.asarray(xs) * 1e3
                out[name] = {"p50_ms": float(np.percentile(a, 50)), "p99_ms": float(np.percentile(a, 99)),
                             "max_ms": float(a.max()), "n": int(a.size)}
            else:
                out[name] = None
        return out


@dataclass
class TickTrace:
    """One realtime tick, kept when tracing is on (tests check the failsafe from these)."""

    time: float
    armed: bool
    volts: np.ndarray
    last_command: float | None
