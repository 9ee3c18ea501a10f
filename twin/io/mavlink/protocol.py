"""The bridge's message set: what the vehicle publishes, what it accepts, and how each is encoded.

All messages are of the common dialect. Angles in rad, rates in rad/s, voltages in V, as the
dialect asks (docs/mavlink.md has the full table with rates and timing).

Published by the vehicle (system 1, component 1)
    HEARTBEAT (1 Hz): MAV_TYPE_HELICOPTER, MAV_AUTOPILOT_GENERIC, ``base_mode`` with
    MAV_MODE_FLAG_SAFETY_ARMED when armed, ``system_status`` STANDBY / ACTIVE / CRITICAL (failsafe
    latched until re-armed).
    SYS_STATUS (1 Hz): counters in ``errors_count1..4`` (rejected commands, rejected signatures,
    failsafes, malformed frames), ``load`` the loop's busy share.
    ATTITUDE (every control step): pitch = theta, yaw = psi (wrapped to +-pi), pitchspeed,
    yawspeed; the *measured* values.
    ACTUATOR_OUTPUT_STATUS (every control step): actuator[0] = V_p, actuator[1] = V_y, the applied
    volts.
    DEBUG_FLOAT_ARRAY named ``AERO_MEAS`` (every control step, control link): the whole
    measurement as exact doubles (:data:`MEAS_LAYOUT`), which ``fly`` uses.
    STATUSTEXT for events; COMMAND_ACK for commands; PARAM_VALUE for parameters.

Accepted by the vehicle
    SET_ACTUATOR_CONTROL_TARGET, group 0: controls[0] = V_p / V_max, controls[1] = V_y / V_max.
    controls[2], controls[3] may carry the float32 remainders of those two (:func:`split_double`)
    so that a double survives the trip; a standard sender leaves them 0. ``time_usec`` echoes the
    ``time_usec`` of the measurement the command answers (lockstep uses it to pair command and
    step; realtime to measure latency).
    COMMAND_LONG: MAV_CMD_COMPONENT_ARM_DISARM (param1 1 arm, 0 disarm), MAV_CMD_USER_1 "reset"
    (param1-4 the initial theta, psi, theta_dot, psi_dot as float32; param5, param6 the float32
    remainders of theta and psi), MAV_CMD_REQUEST_MESSAGE / MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES
    (AUTOPILOT_VERSION), MAV_CMD_SET_MESSAGE_INTERVAL (ATTITUDE and ACTUATOR_OUTPUT_STATUS on
    ground-station links).
    PARAM_REQUEST_LIST, PARAM_REQUEST_READ, PARAM_SET; HEARTBEAT (the controller's, watched);
    MISSION_REQUEST_LIST (answered with an empty mission so ground stations stop asking).
"""

from __future__ import annotations

import math
import struct
from operator import add as _add
from operator import sub as _sub

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from twin.core.measurement import Measurement
from twin.io.mavlink.frames import Prepacked, clamp_f32, join_double, split_double

#: The vehicle and the controller.
VEHICLE_ID = (1, mavlink.MAV_COMP_ID_AUTOPILOT1)
CONTROLLER_ID = (1, mavlink.MAV_COMP_ID_ONBOARD_COMPUTER)

#: Name of the DEBUG_FLOAT_ARRAY carrying the exact measurement (char[10] in the dialect).
MEAS_NAME = "AERO_MEAS"
#: Order of the doubles in AERO_MEAS; each takes two floats (hi, lo): data[2 i], data[2 i + 1].
MEAS_LAYOUT = ("step", "theta_m", "psi_m", "theta_dot_m", "psi_dot_m",
               "theta", "psi", "theta_dot", "psi_dot", "v_p", "v_y",
               "accel_p", "accel_y", "dist_p", "dist_y", "flags")
#: Bits of the ``flags`` entry.
FLAG_ARMED = 1
FLAG_FAILSAFE = 2
FLAG_STATE = 4      # the true state is known (a simulated plant)
FLAG_ACCEL = 8
FLAG_DIST = 16

#: The reset command (a user-defined command of the common dialect).
CMD_RESET = mavlink.MAV_CMD_USER_1
#: Force flag of MAV_CMD_COMPONENT_ARM_DISARM's param2 (the common dialect's magic number).
ARM_FORCE = 21196
#: Largest |controls[i]| the remainder fields may hold: float32 remainders are below 2^-24 * |u| <= 2^-24.
MAX_REMAINDER = 2.0 ** -23


class CommandRejected(ValueError):
    """A command that must not be applied; ``reason`` is a counter name."""

    def __init__(self, reason: str, text: str):
        super().__init__(text)
        self.reason = reason


def stamp_us(t: float) -> int:
    """``time_usec`` of a sample at ``t`` seconds: whole microseconds."""
    return int(round(t * 1e6))


# -- the measurement -------------------------------------------------------------------------------
_MEAS_HEAD = struct.Struct("<QH10s")
_MEAS_NAME = MEAS_NAME.encode()
_NAN4 = (math.nan,) * 4
_NAN2 = (math.nan,) * 2


#: How many doubles AERO_MEAS carries.
MEAS_N = len(MEAS_LAYOUT)
_MEAS_HI = struct.Struct(f"<{MEAS_N}f")          # the values rounded to float32, and back
_MEAS_PAIRS = struct.Struct(f"<{2 * MEAS_N}f")   # (hi, lo) per value, in MEAS_LAYOUT order
_MEAS_PAD = b"\0" * (_MEAS_HEAD.size + _MEAS_PAIRS.size)
_MEAS_LEN = len(_MEAS_PAD)
_MEAS_NAME_FIELD = _MEAS_NAME.ljust(10, b"\0")       # char[10] as it is on the wire


def measurement_message(step: int, m: Measurement, time_usec: int, flags: int) -> Prepacked:
    """DEBUG_FLOAT_ARRAY ``AERO_MEAS`` carrying ``m`` (and its step index) as exact doubles.

    Each value goes as :func:`split_double` splits it (``hi`` its float32 rounding, ``lo`` the
    float32 of the remainder), done with :mod:`struct` on Python floats: this is built every control
    period, and a NumPy round trip for 16 numbers costs twice as long.
    """
    state, volts, accel, dist = m.state, m.volts, m.accel, m.disturbance
    values = [float(step)]
    values += m.angles.tolist()
    values += m.rates.tolist()
    values += state.tolist() if state is not None else _NAN4
    values += volts.tolist() if volts is not None else _NAN2
    values += accel.tolist() if accel is not None else _NAN2
    values += dist.tolist() if dist is not None else _NAN2
    values.append(float(flags | (FLAG_STATE if state is not None else 0) | (FLAG_ACCEL if accel is not None else 0)
                        | (FLAG_DIST if dist is not None else 0)))
    pairs = [0.0] * (2 * MEAS_N)
    try:
        pairs[0::2] = hi = _MEAS_HI.unpack(_MEAS_HI.pack(*values))
    except OverflowError:      # a finite value beyond float32: split_double makes it +-inf (and lo NaN)
        h, lo = split_double(np.array(values))
        pairs[0::2], pairs[1::2] = h.tolist(), lo.tolist()
    else:
        pairs[1::2] = map(_sub, values, hi)      # exact in double; packing rounds it to float32
    return Prepacked(mavlink.MAVLink_debug_float_array_message,
                     _MEAS_HEAD.pack(time_usec, step & 0xFFFF, _MEAS_NAME) + _MEAS_PAIRS.pack(*pairs))


def read_measurement(msg, control_period: float) -> tuple[int, Measurement, int]:
    """``(step, Measurement, flags)`` from an AERO_MEAS message; ``t = step * control_period``."""
    raw = getattr(msg, "payload_v2", None)    # set by twin.io.mavlink.frames' decoder: the payload bytes
    if raw is not None and len(raw) >= _MEAS_HEAD.size:
        return _measurement_of(_meas_pairs(raw), control_period)
    return _measurement_of([float(x) for x in msg.data[:2 * MEAS_N]], control_period)


def measurement_payload(payload: bytes) -> tuple[int, tuple] | None:
    """``(time_usec, pairs)`` of a DEBUG_FLOAT_ARRAY payload named AERO_MEAS, else None (another array).

    For :func:`read_measurement_pairs`; the lockstep controller reads its measurement so
    (:func:`twin.io.mavlink.frames.lone_payload`), the same bytes :func:`read_measurement` reads.
    """
    payload = _meas_padded(payload)
    time_usec, _, name = _MEAS_HEAD.unpack_from(payload)
    if name != _MEAS_NAME_FIELD:
        return None
    return time_usec, _MEAS_PAIRS.unpack_from(payload, _MEAS_HEAD.size)


def read_measurement_pairs(pairs, control_period: float) -> tuple[int, Measurement, int]:
    """:func:`read_measurement` of the (hi, lo) floats :func:`measurement_payload` gave."""
    return _measurement_of(pairs, control_period)


def _meas_padded(raw) -> bytes:
    """An AERO_MEAS payload zero-extended to its full length (MAVLink 2 trims trailing zeros)."""
    return raw if len(raw) >= _MEAS_LEN else bytes(raw) + _MEAS_PAD[len(raw):]


def _meas_pairs(raw) -> tuple:
    # straight from the payload bytes
    return _MEAS_PAIRS.unpack_from(_meas_padded(raw), _MEAS_HEAD.size)


def _measurement_of(d, control_period: float) -> tuple[int, Measurement, int]:
    # float32 values summed in double (join_double), on Python floats: a NumPy round trip for 16
    # numbers costs more than the sums.
    s = list(map(_add, d[0::2], d[1::2]))
    last = s[15]
    step = int(round(s[0]))
    flags = int(round(last)) if math.isfinite(last) else 0
    return step, measurement_of_values(np.array(s), step, flags, control_period), flags


def measurement_of_values(v: np.ndarray, step: int, flags: int, control_period: float) -> Measurement:
    """The :class:`Measurement` of AERO_MEAS's 16 doubles ``v`` (:data:`MEAS_LAYOUT`, each ``hi + lo``)
    of step ``step`` with ``flags``; its arrays are views of ``v``. ``t = step * control_period``."""
    return Measurement(step * control_period, v[1:3], v[3:5], v[5:9] if flags & FLAG_STATE else None, v[9:11],
                       v[11:13] if flags & FLAG_ACCEL else None, v[13:15] if flags & FLAG_DIST else None)


def is_measurement(msg) -> bool:
    """True for a DEBUG_FLOAT_ARRAY named AERO_MEAS."""
    name = msg.name
    if isinstance(name, bytes):
        name = name.decode("ascii", errors="replace")
    return name == MEAS_NAME


def wrap_pi(a: float) -> float:
    """Angle wrapped to [-pi, pi) (ATTITUDE's yaw range)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


_ATTITUDE = mavlink.MAVLink_attitude_message.unpacker
_ACTUATOR = struct.Struct("<QI2f")     # the first two of actuator[32]; the other 30 are zeros, trimmed


def attitude_message(time_boot_ms: int, m: Measurement) -> Prepacked:
    """ATTITUDE with pitch = measured theta, yaw = measured psi (wrapped), and their rates."""
    th, ps = float(m.angles[0]), float(m.angles[1])
    yaw = clamp_f32(wrap_pi(ps)) if math.isfinite(ps) else ps
    return Prepacked(mavlink.MAVLink_attitude_message, _ATTITUDE.pack(
        time_boot_ms & 0xFFFFFFFF, 0.0, clamp_f32(th), yaw, 0.0, clamp_f32(float(m.rates[0])),
        clamp_f32(float(m.rates[1]))))


def actuator_message(time_usec: int, volts) -> Prepacked:
    """ACTUATOR_OUTPUT_STATUS with actuator[0] = V_p, actuator[1] = V_y (applied volts), active = 0b11."""
    return Prepacked(mavlink.MAVLink_actuator_output_status_message,
                     _ACTUATOR.pack(time_usec, 0b11, clamp_f32(float(volts[0])), clamp_f32(float(volts[1]))))


# -- the command -----------------------------------------------------------------------------------
_F32 = struct.Struct("<f")


def _f32(x: float) -> float:
    return _F32.unpack(_F32.pack(x))[0]


_F32X2 = struct.Struct("<2f")


def _controls(volts, v_max: float) -> list:
    # ndarray.tolist() and plain comparisons: this runs every control step, and indexing a NumPy
    # array twice, math.isfinite and min/max cost twice as much
    v0, v1 = volts.tolist() if isinstance(volts, np.ndarray) else (volts[0], volts[1])
    u0, u1 = float(v0) / v_max, float(v1) / v_max
    if u0 - u0 == 0.0 and u1 - u1 == 0.0:      # both finite (inf - inf and nan - nan are nan): the per-step case
        u0 = 1.0 if u0 > 1.0 else -1.0 if u0 < -1.0 else u0
        u1 = 1.0 if u1 > 1.0 else -1.0 if u1 < -1.0 else u1
        h0, h1 = _F32X2.unpack(_F32X2.pack(u0, u1))
        r0, r1 = _F32X2.unpack(_F32X2.pack(u0 - h0, u1 - h1))
        return [h0, h1, r0, r1, 0.0, 0.0, 0.0, 0.0]
    controls = [0.0] * 8
    for i in (0, 1):
        u = float(volts[i]) / v_max
        if not math.isfinite(u):
            controls[i] = controls[i + 2] = math.nan
            continue
        u = min(1.0, max(-1.0, u))
        hi = _f32(u)
        controls[i] = hi
        controls[i + 2] = _f32(u - hi)
    return controls


def command_message(time_usec: int, volts, v_max: float, target=VEHICLE_ID):
    """SET_ACTUATOR_CONTROL_TARGET for ``volts`` (clamped to +-v_max first), exact to ~2^-48.

    The clamp is the sender's: a controller asking for more than the limit gets the limit, as a
    local plant would clamp it, and the vehicle can refuse anything beyond +-1 as out of range.
    A non-finite voltage is sent as NaN, for the vehicle to refuse.
    """
    return mavlink.MAVLink_set_actuator_control_target_message(time_usec, 0, target[0], target[1],
                                                               _controls(volts, v_max))


_COMMAND = mavlink.MAVLink_set_actuator_control_target_message.unpacker


def command_prepacked(time_usec: int, volts, v_max: float, target=VEHICLE_ID) -> Prepacked:
    """:func:`command_message` with its payload packed at once (the controller's per-step message)."""
    return Prepacked(mavlink.MAVLink_set_actuator_control_target_message,
                     _COMMAND.pack(time_usec, *_controls(volts, v_max), 0, target[0], target[1]))


def read_command(msg) -> np.ndarray:
    """The normalized command ``u`` (shape (2,), in [-1, 1]) of a SET_ACTUATOR_CONTROL_TARGET.

    Raises
    ------
    CommandRejected
        For a group other than 0, any non-finite control, ``|u| > 1``, remainders too large to be
        remainders, or anything in controls[4..7].
    """
    return read_controls(msg.group_mlx, msg.controls)


def read_controls(group: int, c) -> np.ndarray:
    """:func:`read_command` of a command's group and eight controls (the lockstep vehicle reads
    them straight from the payload, :func:`command_payload`)."""
    if group != 0:
        raise CommandRejected("bad_group", f"actuator control group {group} (only group 0 drives the rotors)")
    # A sum of eight float32 values cannot overflow a double, so it is finite exactly when all of them are.
    if not math.isfinite(sum(c)):
        raise CommandRejected("non_finite", "a non-finite actuator control")
    if abs(c[2]) > MAX_REMAINDER or abs(c[3]) > MAX_REMAINDER or any(c[4:]):
        raise CommandRejected("out_of_range", "actuator controls beyond 0 and 1 must be 0 (or float32 remainders)")
    u0, u1 = c[0] + c[2], c[1] + c[3]       # float32 values, summed in double: the sender's double to ~2^-48
    if abs(u0) > 1.0 or abs(u1) > 1.0:
        raise CommandRejected("out_of_range", f"actuator controls [{u0:g}, {u1:g}] outside [-1, 1]")
    return np.array([u0, u1])


_COMMAND_PAD = bytes(_COMMAND.size)


def command_payload(payload: bytes) -> tuple:
    """``(time_usec, controls[8], group_mlx, target_system, target_component)`` of a
    SET_ACTUATOR_CONTROL_TARGET payload (zero-extended as MAVLink 2 trims trailing zeros)."""
    if len(payload) < _COMMAND.size:
        payload = bytes(payload) + _COMMAND_PAD[len(payload):]
    t = _COMMAND.unpack(payload)
    return t[0], t[1:9], t[9], t[10], t[11]


# -- commands (COMMAND_LONG) ---------------------------------------------------------------------
def reset_message(initial_state, target=VEHICLE_ID):
    """COMMAND_LONG MAV_CMD_USER_1 asking the vehicle to reset to ``initial_state``."""
    x = np.zeros(4) if initial_state is None else np.asarray(initial_state, dtype=np.float64).reshape(4)
    hi, lo = split_double(x)
    return mavlink.MAVLink_command_long_message(target[0], target[1], CMD_RESET, 0,
                                                float(hi[0]), float(hi[1]), float(hi[2]), float(hi[3]),
                                                float(lo[0]), float(lo[1]), 0.0)


def read_reset(msg) -> np.ndarray:
    """The initial state a reset command asks for (rates to float32 precision, angles to ~2^-48)."""
    x = np.array([msg.param1, msg.param2, msg.param3, msg.param4], dtype=np.float64)
    rem = np.array([msg.param5, msg.param6], dtype=np.float64)
    if np.all(np.isfinite(rem)) and np.all(np.abs(rem) <= MAX_REMAINDER * np.maximum(1.0, np.abs(x[:2]))):
        x[:2] = join_double(np.float32(x[:2]), np.float32(rem))
    return x


def arm_message(arm: bool, target=VEHICLE_ID, force: bool = False):
    """COMMAND_LONG MAV_CMD_COMPONENT_ARM_DISARM."""
    return mavlink.MAVLink_command_long_message(target[0], target[1], mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                                1.0 if arm else 0.0, float(ARM_FORCE) if force else 0.0,
                                                0.0, 0.0, 0.0, 0.0, 0.0)


def statustext_message(severity: int, text: str):
    """STATUSTEXT (the text cut to the dialect's 50 characters)."""
    return mavlink.MAVLink_statustext_message(severity, text.encode("ascii", errors="replace")[:50])


def text_of(msg) -> str:
    """A STATUSTEXT's text as str."""
    t = msg.text
    return t.decode("ascii", errors="replace") if isinstance(t, bytes) else str(t)
