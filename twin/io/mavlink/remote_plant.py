"""The Plant a controller uses to drive a vehicle over MAVLink.

:class:`RemotePlant` implements :class:`twin.plants.plant_base.Plant` on top of one MAVLink channel, so
:func:`twin.sim.loop.run_loop` runs unchanged against a remote twin or the real stand. It is also the
controller's MAVLink component (system 1, MAV_COMP_ID_ONBOARD_COMPUTER): it sends HEARTBEAT at 1 Hz
and serves the controller's parameters while the loop runs, between control steps, in the loop's
own thread (so a change lands between two updates, never inside one).

Per step
--------
``lockstep``
    Send the command answering the last measurement; wait for the measurement of the next step.
    If the reply does not come within ``resend_s`` the same command is sent again (the vehicle
    answers a repeated command by repeating its measurement, never by stepping twice).
``realtime``
    Send the command; wait for the next tick's measurement. When a later tick's measurement arrives
    first, the one in between was lost on the way: the last measurement is held in its place
    (zero-order hold, counted as ``held``), as a sampled controller with a missed sample does, and
    the loop stays on the vehicle's clock.

Either way, a vehicle that disarms (failsafe, a ground station's disarm) ends the run with
:class:`VehicleStopped`, and :meth:`close` disarms and leaves 0 V.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from twin.core.errors import UserError
from twin.core.measurement import Measurement
from twin.io.mavlink import protocol as P
from twin.io.mavlink import step_codec
from twin.io.mavlink.channel import Channel
from twin.io.mavlink.param_protocol import ParamServer, ParamTable
from twin.io.mavlink.transports import MAX_READS_PER_CALL
from twin.io.mavlink.waits import lockstep_policy, wait

#: Messages a controller does not need to decode (telemetry meant for ground stations).
_MEASUREMENT_ID = mavlink.MAVLINK_MSG_ID_DEBUG_FLOAT_ARRAY
_read_measurement = step_codec.read_measurement
SKIP_IDS = (mavlink.MAVLINK_MSG_ID_ATTITUDE, mavlink.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS,
            mavlink.MAVLINK_MSG_ID_SYS_STATUS)


class VehicleStopped(UserError):
    """The vehicle disarmed or stopped answering during a run (the reason is in the message)."""

    def __init__(self, message: str):
        super().__init__(message, exit_code=3)


@dataclass
class LinkStats:
    """What the remote plant saw of the link (reported by ``fly``)."""

    steps: int = 0
    resent: int = 0
    held: int = 0
    stale: int = 0
    round_trip_s: list = field(default_factory=list)     # lockstep: command sent -> measurement received
    compute_s: list = field(default_factory=list)        # measurement received -> command sent
    vehicle_latency_ms: dict = field(default_factory=dict)

    def summary(self) -> dict:
        def pct(xs):
            if not xs:
                return None
            a = np.asarray(xs) * 1e3
            return {"p50_ms": float(np.percentile(a, 50)), "p99_ms": float(np.percentile(a, 99)),
                    "max_ms": float(a.max())}
        return {"steps": self.steps, "resent": self.resent, "held_measurements": self.held,
                "stale_measurements": self.stale, "round_trip": pct(self.round_trip_s),
                "controller_compute": pct(self.compute_s), "vehicle_reported": dict(self.vehicle_latency_ms)}


class RemotePlant:
    """A vehicle behind a MAVLink channel, as a Plant.

    Parameters
    ----------
    channel : Channel
        The control link, with this component's ids (1, 191) and the signing key if any.
    tunables : ParamTable, optional
        The controller's parameters, served as this component.
    connect_timeout_s : float
        How long to wait for the vehicle's heartbeat and parameters.
    resend_s : float
        Lockstep: resend a command whose reply has not come in this long.
    give_up_s : float
        A vehicle silent this long during a run has stopped answering.
    log : callable, optional
        ``log(level, text)`` for the vehicle's STATUSTEXT and the link's events.
    trace_phases : bool
        Lockstep: keep per-step timestamps of :data:`~twin.io.mavlink.stats.CONTROLLER_PHASES` in
        :attr:`phases` (the benchmark's breakdown of a step).
    """

    def __init__(self, channel: Channel, *, tunables: ParamTable | None = None, connect_timeout_s: float = 5.0,
                 resend_s: float = 0.02, give_up_s: float = 2.0, log=None, clock=time.monotonic,
                 trace_phases: bool = False):
        self.channel = channel
        self.clock = clock
        self.log = log or (lambda level, text: None)
        self.resend_s = resend_s
        self.give_up_s = give_up_s
        self.own = (channel.mav.srcSystem, channel.mav.srcComponent)
        self.vehicle = P.VEHICLE_ID
        self.server = ParamServer(tunables or ParamTable([]), self.own, self._send, self._notify)
        self.stats = LinkStats()
        #: Rows of ``(step, *CONTROLLER_PHASES)`` (``time.monotonic_ns()``) when tracing, else None.
        self.phases: list | None = [] if trace_phases else None
        self._meas_rx: dict[int, int] = {}
        self._spin = lockstep_policy(channel)
        #: AERO_MEAS read in C where it applies (:mod:`step_codec`), else None.
        self._fast_measurement = self._on_measurement_frame if _read_measurement is not None else None
        if trace_phases and hasattr(channel.link, "stamp_rx"):
            channel.link.stamp_rx = True
        self.vehicle_params: dict[str, float] = {}
        self.vehicle_armed = False
        self.vehicle_failsafe = False
        self.last_text = ""
        self._acks: dict[int, int] = {}
        self._meas: dict[int, tuple[Measurement, int, int, float]] = {}   # step -> (m, flags, stamp, arrival)
        self._echo: dict[str, float] = {}
        self._echoes: dict[str, int] = {}     # PARAM_VALUEs received per name (set_vehicle_param counts answers)
        self._next_heartbeat = 0.0
        self._expect_armed = False
        self._disarmed_beats = 0       # disarmed heartbeats since the arming (_on_heartbeat)
        self._k = 0
        self._last: tuple[Measurement, int, float] | None = None   # (m, stamp, arrival)
        self._sending = None        # (command, sent at, trace stamps) between send_step and receive_step
        #: The newest measurement received, armed or not, and its arrival time (s, ``clock``): what
        #: a caller watching a disarmed stand come to rest reads (:mod:`twin.envs.vehicle_plant`).
        self.newest: tuple[Measurement, float] | None = None
        self._max_stamp = -1
        self._min_stamp = 0
        self._param_count = None
        self._param_indices: set[int] = set()
        self._handlers = {
            mavlink.MAVLINK_MSG_ID_DEBUG_FLOAT_ARRAY: self._on_measurement,
            mavlink.MAVLINK_MSG_ID_COMMAND_ACK: self._on_ack,
            mavlink.MAVLINK_MSG_ID_PARAM_VALUE: self._on_param_value,
            mavlink.MAVLINK_MSG_ID_HEARTBEAT: self._on_heartbeat,
            mavlink.MAVLINK_MSG_ID_STATUSTEXT: self._on_text,
            mavlink.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT: self._on_named_value,
        }
        self.control_period = math.nan
        self.v_max = math.nan
        self.mode = "unknown"
        self._connect(connect_timeout_s)

    # -- plumbing ----------------------------------------------------------------------------------
    def _send(self, *msgs) -> None:
        self.channel.send(*msgs)

    def _notify(self, severity: int, text: str) -> None:
        self._send(P.statustext_message(severity, text))
        self.log("info" if severity > mavlink.MAV_SEVERITY_WARNING else "warning", text)

    def _heartbeat(self, now: float) -> None:
        if now >= self._next_heartbeat:
            self._next_heartbeat = now + 1.0
            self._send(mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                                                         mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                                         mavlink.MAV_STATE_ACTIVE, 3))

    def poll(self) -> None:
        """Handle what has arrived: measurements are kept, parameters served, events logged."""
        # Lockstep: one datagram a poll (every loop here waits again first, and a lockstep vehicle
        # sends only when stepped, so there is no backlog to drain); otherwise (connecting, the
        # realtime stream of two datagrams a tick) everything waiting.
        vs, vc = self.vehicle
        if self.mode == "lockstep":
            frames = self.channel.receive_one(_MEASUREMENT_ID, self._on_measurement_payload, self._fast_measurement)
        else:
            frames = self.channel.receive(MAX_READS_PER_CALL)
        for frame in frames:
            if self.server.handle(frame):
                continue
            if frame.sysid != vs or frame.compid != vc:
                continue
            h = self._handlers.get(frame.msgid)
            if h is not None:
                h(frame.msg)
        self._heartbeat(self.clock())

    def _on_measurement(self, msg) -> None:
        if not P.is_measurement(msg):
            return
        stamp = int(msg.time_usec)
        if self._fresh(stamp):
            self._keep(stamp, *P.read_measurement(msg, self._period_for_t()))

    def _on_measurement_payload(self, payload, sysid: int, compid: int) -> bool:
        """The lockstep read of AERO_MEAS (:meth:`~twin.io.mavlink.channel.Channel.receive_one`); False
        for anything else (another sender, another array), which then takes the general path."""
        if sysid != self.vehicle[0] or compid != self.vehicle[1]:
            return False
        got = P.measurement_payload(payload)
        if got is None:
            return False
        stamp, pairs = got
        if self._fresh(stamp):
            self._keep(stamp, *P.read_measurement_pairs(pairs, self._period_for_t()))
        return True

    def _on_measurement_frame(self, frame) -> bool:
        """:meth:`_on_measurement_payload` for a plain AERO_MEAS read in C (:data:`step_codec.read_measurement`):
        False for anything else, which then takes the Python path."""
        v = np.empty(P.MEAS_N)
        got = _read_measurement(frame, self.vehicle[0], self.vehicle[1], v)
        if got is None:
            return False
        stamp, step, flags = got
        if self._fresh(stamp):
            self._keep(stamp, step, P.measurement_of_values(v, step, flags, self._period_for_t()), flags)
        return True

    def _period_for_t(self) -> float:
        """The control period that a measurement's ``t = step * period`` uses: 0 until connected (it is NaN)."""
        period = self.control_period
        return period if period == period else 0.0

    def _fresh(self, stamp: int) -> bool:
        """Note a measurement's stamp; False (counted stale) if it is from before the last reset."""
        if stamp > self._max_stamp:
            self._max_stamp = stamp
        if stamp < self._min_stamp:
            self.stats.stale += 1
            return False
        return True

    def _keep(self, stamp: int, step: int, m: Measurement, flags: int) -> None:
        arrival = self.clock()
        self._meas[step] = (m, flags, stamp, arrival)
        if stamp >= self._max_stamp:
            self.newest = (m, arrival)
        if self.phases is not None:
            self._meas_rx[step] = self.channel.link.rx_ns
        if len(self._meas) > 64:
            for k in sorted(self._meas)[:-32]:
                del self._meas[k]

    def _on_ack(self, msg) -> None:
        self._acks[msg.command] = msg.result

    def _on_param_value(self, msg) -> None:
        name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode("ascii", "replace")
        self.vehicle_params[name] = float(msg.param_value)
        self._echo[name] = float(msg.param_value)
        self._echoes[name] = self._echoes.get(name, 0) + 1
        self._param_count = int(msg.param_count)
        if 0 <= msg.param_index < 0xFFFF:
            self._param_indices.add(int(msg.param_index))

    def _on_heartbeat(self, msg) -> None:
        self.vehicle_armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        self.vehicle_failsafe = msg.system_status == mavlink.MAV_STATE_CRITICAL
        # Lockstep: one disarmed heartbeat handled after the arming may be the reset's own disarm's (seen
        # in a loaded parallel test run over shared memory), and a lockstep vehicle answers every step,
        # its measurement's flags saying at once whether it is armed (receive_step): a second disarmed
        # heartbeat ends the run. Realtime: the first, since a disarmed realtime stand may stop streaming.
        self._disarmed_beats = 0 if self.vehicle_armed or not self._expect_armed else self._disarmed_beats + 1
        if self._disarmed_beats >= (2 if self.mode == "lockstep" else 1):
            raise VehicleStopped(f"the vehicle disarmed during the run ({self.last_text or 'no reason given'}).")

    def _on_text(self, msg) -> None:
        self.last_text = P.text_of(msg)
        self.log("warning" if msg.severity <= mavlink.MAV_SEVERITY_WARNING else "info", f"vehicle: {self.last_text}")

    def _on_named_value(self, msg) -> None:
        name = msg.name if isinstance(msg.name, str) else msg.name.decode("ascii", "replace")
        self.stats.vehicle_latency_ms[name] = float(msg.value)

    def _await(self, done, timeout_s: float, what: str, resend=None, first_wait: bool = False):
        """Poll until ``done()`` is true, resending with ``resend()`` every ``resend_s``.

        ``first_wait`` skips the poll before the first wait (a reply cannot be there yet).
        """
        start = self.clock()
        next_resend = start + self.resend_s
        if first_wait:
            wait([self.channel], min(self.resend_s, 0.05), self._spin)
        while True:
            self.poll()
            r = done()
            if r:
                return r
            now = self.clock()
            if now - start > timeout_s:
                raise VehicleStopped(f"no {what} from the vehicle on {self.channel.link.spec.url} "
                                     f"within {timeout_s:g} s.")
            if resend is not None and now >= next_resend:
                resend()
                next_resend = now + self.resend_s
            wait([self.channel], min(self.resend_s, 0.05), self._spin)

    # -- connecting and parameters -------------------------------------------------------------------
    def _connect(self, timeout_s: float) -> None:
        """Wait for the vehicle's whole parameter list (its settings say what kind of vehicle it is)."""
        self._heartbeat(self.clock())
        request = mavlink.MAVLink_param_request_list_message(*self.vehicle)
        self._send(request)

        def complete():
            return self._param_count is not None and len(self._param_indices) >= self._param_count

        def ask_again():
            if self._param_count is None:
                self._send(request)
                return
            for i in range(self._param_count):        # only what is missing, by index
                if i not in self._param_indices:
                    self._send(mavlink.MAVLink_param_request_read_message(*self.vehicle, b"", i))
        try:
            self._await(complete, timeout_s, "heartbeat and parameters", resend=ask_again)
        except VehicleStopped:
            raise UserError(f"no vehicle answered on {self.channel.link.spec.url} within {timeout_s:g} s "
                            "(is 'aero-twin vehicle' running, with the same link and signing key?).") from None
        missing = {"CTRL_RATE", "VOLT_MAX", "LOCKSTEP"} - self.vehicle_params.keys()
        if missing:
            raise UserError(f"the MAVLink system on {self.channel.link.spec.url} is not an aero-twin vehicle "
                            f"(it has no {', '.join(sorted(missing))} parameter).")
        self.control_period = 1.0 / self.vehicle_params["CTRL_RATE"]
        self.v_max = self.vehicle_params["VOLT_MAX"]
        self.mode = "lockstep" if self.vehicle_params["LOCKSTEP"] == 1.0 else "realtime"

    def set_vehicle_param(self, name: str, value: float, timeout_s: float = 2.0) -> float:
        """Set a vehicle parameter; returns the value the vehicle echoed (the old one if it refused).

        An echo of the new value settles it at once; any other value is taken as the refusal only
        after two resend intervals and three answers with it (the vehicle answers every resend), so
        a PARAM_VALUE still in flight from the parameter list cannot pass for the answer, however
        slowly a loaded vehicle replies.
        """
        self._echo.pop(name, None)
        before = self._echoes.get(name, 0)
        want = float(np.float32(value)) if math.isfinite(value) else value
        msg = mavlink.MAVLink_param_set_message(self.vehicle[0], self.vehicle[1], name.encode("ascii"),
                                                float(value), mavlink.MAV_PARAM_TYPE_REAL32)
        self._send(msg)
        sent = self.clock()

        def answered():
            got = self._echo.get(name)
            refused = self.clock() - sent > 2 * self.resend_s and self._echoes.get(name, 0) - before >= 3
            return got is not None and (got == want or refused)
        self._await(answered, timeout_s, f"echo of {name}", resend=lambda: self._send(msg))
        if name == "VOLT_MAX":
            self.v_max = self._echo[name]
        return self._echo[name]

    def _send_command(self, msg):
        """Send a COMMAND_LONG afresh (its old ACK forgotten); returns the function that retransmits it.

        Each retransmission increments ``confirmation``, so the vehicle knows a repeat from a new
        command and acknowledges it again without acting twice.
        """
        self._acks.pop(msg.command, None)
        msg.confirmation = 0
        self._send(msg)

        def resend():
            msg.confirmation = min(255, msg.confirmation + 1)
            self._send(msg)
        return resend

    def _command(self, msg, timeout_s: float = 2.0, done=None) -> int:
        """Send a COMMAND_LONG until its ACK (and ``done()``, if given) arrive; returns the result."""
        resend = self._send_command(msg)

        def finished():
            result = self._acks.get(msg.command)
            if result is None:
                return None
            if result == mavlink.MAV_RESULT_ACCEPTED and done is not None and not done():
                return None
            return (result,)
        return self._await(finished, timeout_s, f"COMMAND_ACK for command {msg.command}", resend=resend)[0]

    def arm(self, arm: bool = True) -> bool:
        """Arm (or disarm) the vehicle; True if it accepted."""
        result = self._command(P.arm_message(arm, self.vehicle))
        return result == mavlink.MAV_RESULT_ACCEPTED

    # -- the Plant interface ------------------------------------------------------------------------
    def reset(self, initial_state=None) -> Measurement:
        """Disarm, reset the vehicle to ``initial_state``, arm it, and return the first measurement."""
        self._expect_armed = False
        self.arm(False)            # whatever state it is in (a previous controller may have left it armed)
        self._meas.clear()
        msg = P.reset_message(initial_state, self.vehicle)
        msg.param7 = 1.0                       # arm right after the reset: the first tick is ours
        self._min_stamp = self._max_stamp + 1  # what was measured so far is from before the reset
        resend = self._send_command(msg)

        def finished():
            result = self._acks.get(msg.command)
            if result is not None and result != mavlink.MAV_RESULT_ACCEPTED:
                return (result,)
            first = self._first_measurement()
            # In realtime an armed measurement proves the reset even if its ACK was lost; waiting
            # for a resent ACK would let the command watchdog expire before the first command.
            if first is not None and (result is not None or self.mode == "realtime"):
                return (mavlink.MAV_RESULT_ACCEPTED,)
            return None
        result = self._await(finished, self.give_up_s, "reset acknowledgement and first measurement",
                             resend=resend)[0]
        if result != mavlink.MAV_RESULT_ACCEPTED:
            raise VehicleStopped(f"the vehicle refused the reset ({self.last_text or f'result {result}'}).")
        step = self._first_measurement()
        m, flags, stamp, arrival = self._meas.pop(step)
        self._k = step
        self._min_stamp = stamp + 1     # anything older is from before the reset, whatever its step number
        for k in [k for k, v in self._meas.items() if v[2] < stamp]:
            del self._meas[k]
        if not flags & P.FLAG_ARMED:
            raise VehicleStopped(f"the vehicle did not arm after the reset ({self.last_text or 'no reason given'}).")
        self.vehicle_armed = True
        self._expect_armed = True
        self._disarmed_beats = 0
        self._last = (m, stamp, arrival)
        return m

    def _first_measurement(self) -> int | None:
        """Step of the first measurement after the reset: 0 in lockstep; in realtime the earliest that
        arrived (step 0 may have been lost; the loop then runs a constant few periods behind the
        vehicle's count, which only shifts when a DIST_START falls)."""
        if self.mode == "lockstep":
            return 0 if 0 in self._meas else None
        armed = [k for k, v in self._meas.items() if v[1] & P.FLAG_ARMED]
        return min(armed) if armed else None

    def step(self, volts) -> Measurement:
        self.send_step(volts)
        return self.receive_step()

    def send_step(self, volts) -> None:
        """The first half of :meth:`step`: send the command answering the last measurement.

        :func:`twin.sim.loop.closed_loop_steps` calls the two halves itself and records the
        previous step in between, while the vehicle steps (the record is off the critical path of a
        lockstep step); :meth:`receive_step` must follow before the next send.
        """
        if self._last is None:
            raise RuntimeError("RemotePlant.step called before reset")
        m_prev, stamp, arrival = self._last
        trace = self.phases
        if trace is not None:
            called = time.monotonic_ns()
        v = volts.tolist() if isinstance(volts, np.ndarray) else (volts[0], volts[1])   # a copy to resend
        buf = step_codec.pack_command(self.channel, stamp, v, self.v_max, self.vehicle)
        sent = self.clock()
        if trace is None:
            self.channel.write(buf)
            stamps = None
        else:
            encoded = time.monotonic_ns()
            self.channel.write(buf)
            stamps = (called, encoded, time.monotonic_ns())
        self._sending = ((stamp, v), sent, stamps)
        self.stats.compute_s.append(sent - arrival)        # after the send: off the critical path

    def receive_step(self) -> Measurement:
        """The second half of :meth:`step`: the measurement of the next step (see :meth:`send_step`)."""
        cmd, sent, stamps = self._sending
        self._sending = None
        want = self._k + 1
        if self.mode == "lockstep":
            got = self._meas.get(want)
            if got is None:
                got = self._await_measurement(want, cmd)
            self.stats.round_trip_s.append(got[3] - sent)      # its arrival (clock) minus the send
        else:
            stamps = None
            got = self._realtime_wait(want, self._last[2])
        m, flags, new_stamp, new_arrival = got
        self._meas.pop(want, None)
        if not flags & P.FLAG_ARMED:
            self._expect_armed = False
            self.vehicle_failsafe = bool(flags & P.FLAG_FAILSAFE)
            why = "its failsafe" if self.vehicle_failsafe else (self.last_text or "no reason given")
            raise VehicleStopped(f"the vehicle disarmed during the run ({why}).")
        self._k = want
        self._last = (m, new_stamp, new_arrival)
        self.stats.steps += 1
        if stamps is not None:       # lockstep, traced: the measurement handed to the loop now
            self.phases.append((want, *stamps, self._meas_rx.pop(want, 0), time.monotonic_ns()))
            if len(self._meas_rx) > 64:
                self._meas_rx.clear()
        return m

    def _await_measurement(self, want: int, cmd):
        """Lockstep: wait for the measurement of step ``want``, resending ``cmd`` (its ``(time_usec, volts)``)
        every ``resend_s``.

        :meth:`_await` with its arguments fixed, written out because it runs once a step: building
        ``_await``'s condition, resender and message text every step costs the lockstep factor
        measurably (docs/performance.md §4.2).
        """
        clock, meas, channels, spin = self.clock, self._meas, [self.channel], self._spin
        start = clock()
        next_resend = start + self.resend_s
        nap = min(self.resend_s, 0.05)
        wait(channels, nap, spin)
        while True:
            self.poll()
            got = meas.get(want)
            if got is not None:
                return got
            now = clock()
            if now - start > self.give_up_s:
                raise VehicleStopped(f"no measurement of step {want} from the vehicle on "
                                     f"{self.channel.link.spec.url} within {self.give_up_s:g} s.")
            if now >= next_resend:
                self.stats.resent += 1
                self.channel.write(step_codec.pack_command(self.channel, cmd[0], cmd[1], self.v_max, self.vehicle))
                next_resend = now + self.resend_s
            wait(channels, nap, spin)

    def _realtime_wait(self, want: int, prev_arrival: float):
        """The measurement of step ``want``; if a later one arrives first, ``want`` was lost: hold the last."""
        while True:
            self.poll()
            got = self._meas.get(want)
            if got is not None:
                return got
            now = self.clock()
            if any(k > want for k in self._meas):
                self.stats.held += 1
                m_prev, stamp, _ = self._last
                held = Measurement(want * self.control_period, m_prev.angles, m_prev.rates, m_prev.state,
                                   m_prev.volts, m_prev.accel, m_prev.disturbance)
                return held, P.FLAG_ARMED, stamp + P.stamp_us(self.control_period), now
            if now - prev_arrival > self.give_up_s:
                raise VehicleStopped(f"no measurement from the vehicle for {self.give_up_s:g} s.")
            wait([self.channel], min(0.05, self.give_up_s))

    def close(self) -> None:
        """Disarm the vehicle, which then applies 0 V."""
        self._expect_armed = False
        try:
            self.arm(False)
        except VehicleStopped:
            pass
