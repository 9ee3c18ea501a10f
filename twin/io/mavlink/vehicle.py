"""The vehicle: any Plant served as MAVLink system 1, component 1.

One :class:`Vehicle` owns a plant (the MuJoCo twin, the analytic model, or the real AERO through
:mod:`twin.plants.hardware.quanser`), a *control link* on which a controller sends commands, and any number
of *ground-station links*. It routes frames between all of them like a MAVLink router, serves its
parameters, and keeps the stand safe:

- it starts disarmed at 0 V and applies nothing until armed; a simulated vehicle's disturbance (DIST_*) acts
  only while it is armed, so a disarmed twin at 0 V comes to rest as the unpowered stand does;
- realtime: a command watchdog (CMD_TIMEOUT, 50 ms by default) drops to 0 V, disarms, says so in
  STATUSTEXT and in HEARTBEAT's system status (CRITICAL), and needs an explicit re-arm;
- it disarms when the controller that armed it stops sending HEARTBEAT (HB_TIMEOUT, 3 s);
- a non-finite or out-of-range command is rejected, counted and never applied; what is applied is
  always clamped to +-VOLT_MAX;
- with signing, frames on the control link must be signed with the key (:mod:`twin.io.mavlink.signing`),
  and only the control link may arm;
- stopping for any reason (SIGINT, SIGTERM, an error) leaves 0 V: the plant is closed last.

Timing
------
``lockstep``: the plant advances one control period per accepted command, no faster and no slower,
so a run is deterministic and as fast as the two processes can exchange datagrams. The command
watchdog is off (the plant's time stands still between commands, so nothing is ever applied for
longer than one period); the heartbeat monitor still runs.

``realtime``: the plant advances on the monotonic clock at the control rate; each tick applies the
latest accepted command (zero-order hold), then publishes the new measurement. Loop lateness
(jitter) and command latency (measurement sent to the command answering it received) are measured.
"""

from __future__ import annotations

import collections
import math
import time
from typing import Callable

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from twin.core.errors import UserError
from twin.io.mavlink import protocol as P
from twin.io.mavlink import step_codec
from twin.io.mavlink.channel import Channel
from twin.io.mavlink.param_protocol import ParamServer
from twin.io.mavlink.router import Router
from twin.io.mavlink.settings import vehicle_table
from twin.io.mavlink.stats import LOG_CHANNELS, TickTrace, VehicleStats
from twin.io.mavlink.vehicle_safety import SafetyMixin
from twin.io.mavlink.vehicle_services import ServicesMixin
from twin.io.mavlink.vehicle_session import SessionMixin
from twin.io.mavlink.vehicle_stepping import SteppingMixin
from twin.io.mavlink.waits import lockstep_policy
from twin.io.mavlink.watchdog import (
    DEFAULT_COMMAND_TIMEOUT_S,
    DEFAULT_HEARTBEAT_TIMEOUT_S,
    CommandWatchdog,
    HeartbeatMonitor,
)
from twin.plants.plant_base import Disturbance
from twin.plants.sensors import Realism

MODES = ("lockstep", "realtime")


class Vehicle(SessionMixin, SafetyMixin, ServicesMixin, SteppingMixin):
    """A plant served over MAVLink: its links (:class:`~twin.io.mavlink.vehicle_session.SessionMixin`), its
    safety (:class:`~twin.io.mavlink.vehicle_safety.SafetyMixin`), the commands it answers
    (:class:`~twin.io.mavlink.vehicle_services.ServicesMixin`) and its plant and loops
    (:class:`~twin.io.mavlink.vehicle_stepping.SteppingMixin`), over the state this constructor sets up.

    Parameters
    ----------
    plant_factory : callable
        ``plant_factory(disturbance, realism) -> Plant``; called at start and at every reset of a
        simulated plant (so every run starts from a fresh plant, exactly as an in-process run does).
        For hardware it returns the one open plant and ignores its arguments.
    control : Channel
        The control link.
    gcs : sequence of Channel
        Ground-station links.
    mode : {'lockstep', 'realtime'}
    simulated : bool
        The plant is a simulation (disturbance and realism are its parameters; reset may set any state).
    disturbance, realism : optional
        Initial settings of a simulated plant.
    command_timeout_s, heartbeat_timeout_s : float
    trace : bool
        Keep a :class:`TickTrace` per realtime tick (for tests).
    trace_phases : bool
        Lockstep: keep per-step timestamps of :data:`~twin.io.mavlink.stats.VEHICLE_PHASES` in
        ``stats.phases`` (the benchmark's breakdown of a step; about 0.3 us a step).
    clock : callable
        Monotonic clock, s.
    log : callable, optional
        ``log(level, text)`` for events (the CLI prints them).
    recorder : Recorder, optional
        Receives one row of :data:`LOG_CHANNELS` per control step and every event (an MCAP log).
    """

    def __init__(self, plant_factory: Callable, control: Channel, gcs=(), *, mode: str = "lockstep",
                 simulated: bool = True, disturbance: Disturbance | None = None, realism: Realism | None = None,
                 command_timeout_s: float = DEFAULT_COMMAND_TIMEOUT_S,
                 heartbeat_timeout_s: float = DEFAULT_HEARTBEAT_TIMEOUT_S, trace: bool = False,
                 trace_phases: bool = False,
                 clock: Callable[[], float] = time.monotonic, log: Callable | None = None, recorder=None):
        if mode not in MODES:
            raise UserError(f"vehicle mode must be one of {', '.join(MODES)}, got '{mode}'.")
        self.mode = mode
        self.simulated = simulated
        self.clock = clock
        self.log = log or (lambda level, text: None)
        self.recorder = recorder
        self._row = np.full(len(LOG_CHANNELS), np.nan)
        self._last_latency = math.nan
        self._last_lateness = math.nan
        self._factory = plant_factory
        self.disturbance = disturbance or Disturbance()
        self.realism = realism or Realism()
        self.report_accel = True     # MEAS_ACCEL: a simulated plant computes the true acceleration
        self.armed = False
        self.plant = plant_factory(self.disturbance_in_force(), self.realism)
        self.control_period = float(self.plant.control_period)
        self.v_limit = float(self.plant.v_max)          # what the hardware (or the twin's set) allows
        self.volt_max = self.v_limit                    # VOLT_MAX: the limit in force, <= v_limit
        self.paced = bool(getattr(self.plant, "paced", False))
        self.control = control
        self.gcs = list(gcs)
        self.channels = [control, *self.gcs]
        self.router = Router(self.channels, P.VEHICLE_ID)
        #: Where ATTITUDE and ACTUATOR_OUTPUT_STATUS go: every link a ground station may read.
        self._telemetry = [ch for ch in self.channels if not getattr(ch.link, "controller_only", False)]
        self.watchdog = CommandWatchdog(command_timeout_s)
        self.heartbeat = HeartbeatMonitor(heartbeat_timeout_s)
        self.gcs_rate_hz = 1.0 / self.control_period
        self.stats = VehicleStats()
        self.trace: list[TickTrace] | None = [] if trace else None
        if trace_phases:
            self.stats.phases = []
            if hasattr(control.link, "stamp_rx"):
                control.link.stamp_rx = True
        self._phase_head = None      # (step, received, decoded) of the step being traced
        self._spin = lockstep_policy(control)
        #: The control link's command read in C where it applies (:mod:`step_codec`), else None.
        self._fast_command = self._on_command_frame if step_codec.read_command is not None else None
        self.armed = False
        self.failsafe: str | None = None
        self.controller_id: tuple[int, int] | None = None
        self._u = np.zeros(2)
        self._cmd_stamp = -1
        self._running = False
        self._sent_at: collections.OrderedDict = collections.OrderedDict()
        self._next_housekeeping = 0.0
        self._last_reject_text = -math.inf
        self._last_gcs_telemetry = -math.inf
        self._busy_s = 0.0
        self._busy_since = None
        self._load_permille = 0
        self._window_lat: list = []      # the last second's samples, for NAMED_VALUE_FLOAT
        self._window_late: list = []
        self._boot = clock()
        self._boot_steps = 0
        self.table = vehicle_table(self)
        self.params = ParamServer(self.table, P.VEHICLE_ID, self.broadcast, self.notify)
        #: Called with no arguments in the vehicle's thread between ticks (every realtime tick, every
        #: lockstep poll): where another front end (Foxglove, twin.io.live.vehicle_link) acts on it.
        self.between_ticks: list[Callable[[], None]] = []
        self._handlers = {
            mavlink.MAVLINK_MSG_ID_SET_ACTUATOR_CONTROL_TARGET: self._on_command,
            mavlink.MAVLINK_MSG_ID_COMMAND_LONG: self._on_command_long,
            mavlink.MAVLINK_MSG_ID_HEARTBEAT: self._on_heartbeat,
            mavlink.MAVLINK_MSG_ID_MISSION_REQUEST_LIST: self._on_mission_list,
        }
        self._reset_plant(None, rebuild=False)
