"""Foxglove well-known messages: the beam's frames, the scene that draws it, and log lines.

Schemas and message classes come from the ``foxglove-schemas-protobuf`` package (Foxglove's own
definitions); nothing here restates them.

Frames (a right-handed tree Foxglove's 3D panel draws):

``world``
    The base, z up.
``yoke``
    Child of ``world``: rotated by the yaw angle psi about z, at the top of the base.
``beam``
    Child of ``yoke``: rotated by the pitch angle theta about -y (so positive theta lifts the front,
    +x, rotor, as the paper's theta does), at the pitch pivot.

The offsets are the body positions of models/aero.xml (``yoke`` at 0.176 m above the base, ``beam``
0.15 m above the yoke); the drawing sizes are that file's visual geometry, used for the picture only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

from twin.io.log.schemas import descriptor_set

#: Height of the yaw joint (yoke frame) above the base, m: models/aero.xml, body "yoke" pos.
YOKE_HEIGHT_M = 0.176
#: Height of the pitch pivot (beam frame) above the yoke frame, m: models/aero.xml, body "beam" pos.
PIVOT_HEIGHT_M = 0.15
#: Rotor arm drawn when the run's parameters do not say, m: the AERO 2 manual thrust arm (r_p, r_y).
DEFAULT_ARM_M = 0.168

#: Well-known schemas: (schema name, message class).
FRAME_TRANSFORMS = ("foxglove.FrameTransforms", FrameTransforms)
LOG = ("foxglove.Log", Log)
SCENE_UPDATE = ("foxglove.SceneUpdate", SceneUpdate)


def schema_data(message_class) -> bytes:
    """The MCAP schema data (a FileDescriptorSet) of a Foxglove message class."""
    return descriptor_set(message_class.DESCRIPTOR)


#: Recorder event levels -> foxglove.Log levels.
LEVELS = {"debug": Log.DEBUG, "info": Log.INFO, "warning": Log.WARNING, "warn": Log.WARNING,
          "error": Log.ERROR, "fatal": Log.FATAL, "critical": Log.FATAL}
#: foxglove.Log levels -> the names :func:`twin.io.log.reader.read_recording` gives back.
LEVEL_NAMES = {Log.UNKNOWN: "unknown", Log.DEBUG: "debug", Log.INFO: "info", Log.WARNING: "warning",
               Log.ERROR: "error", Log.FATAL: "fatal"}


def frame_transforms(log_ns: np.ndarray, theta: np.ndarray, psi: np.ndarray) -> list[bytes]:
    """One serialized ``foxglove.FrameTransforms`` per step: ``world -> yoke -> beam``.

    The reference encoding, built by Foxglove's own message class; the recorder writes
    :func:`frame_transforms_block`, the same messages laid out a batch at a time, and the tests hold
    the two equal.

    Parameters
    ----------
    log_ns : ndarray of uint64
        Time of each step, ns (the transforms' timestamps, equal to the messages' log times).
    theta, psi : ndarray
        Pitch and yaw angles, rad (NaN draws the level, forward pose).
    """
    theta = np.nan_to_num(np.asarray(theta, dtype=float))
    psi = np.nan_to_num(np.asarray(psi, dtype=float))
    yz, yw = np.sin(psi / 2).tolist(), np.cos(psi / 2).tolist()
    by, bw = (-np.sin(theta / 2)).tolist(), np.cos(theta / 2).tolist()
    ns = np.asarray(log_ns, dtype=np.uint64)
    secs, nanos = (ns // 1_000_000_000).tolist(), (ns % 1_000_000_000).tolist()
    msg = FrameTransforms()
    yoke = msg.transforms.add(parent_frame_id="world", child_frame_id="yoke")
    yoke.translation.z = YOKE_HEIGHT_M
    beam = msg.transforms.add(parent_frame_id="yoke", child_frame_id="beam")
    beam.translation.z = PIVOT_HEIGHT_M
    out = []
    for i in range(len(secs)):
        yoke.timestamp.seconds = beam.timestamp.seconds = secs[i]
        yoke.timestamp.nanos = beam.timestamp.nanos = nanos[i]
        yoke.rotation.z, yoke.rotation.w = yz[i], yw[i]
        beam.rotation.y, beam.rotation.w = by[i], bw[i]
        out.append(msg.SerializeToString())
    return out


#: Bytes of the two varints of each FrameTransforms timestamp in :func:`frame_transforms_block`.
VARINT_WIDTH = 5


@dataclass(frozen=True)
class FixedPayload:
    """A message whose every instance has the same bytes except at a few fixed slots.

    What lets a whole batch of such messages be laid out by numpy: a copy of :attr:`template` per
    message, then one assignment per slot for the whole batch (:mod:`twin.io.log.chunks` lays them out
    inside its step records; :func:`frame_transforms_block` on their own).

    Attributes
    ----------
    template : bytes
        One serialized message with placeholder bytes at the slots.
    slots : tuple of (name, numpy format, offsets)
        Each slot's value is written, in the little-endian numpy format, at every one of its byte
        offsets into the payload (a value can appear more than once in a message).
    """

    template: bytes
    slots: tuple

    @property
    def size(self) -> int:
        """Bytes of one payload."""
        return len(self.template)

    def dtype(self) -> np.dtype:
        """A numpy record of one payload whose fields are the slots (``name_k`` for its k-th offset);
        the bytes between them are left alone (they keep the template)."""
        names, formats, offsets = [], [], []
        for name, fmt, where in self.slots:
            for k, at in enumerate(where):
                names.append(f"{name}_{k}")
                formats.append(fmt)
                offsets.append(at)
        return np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": self.size})


def _varint_parts(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Non-negative integers (< 2**35) as protobuf varints of exactly :data:`VARINT_WIDTH` (5) bytes,
    split as (the first four bytes as a little-endian uint32, the fifth byte as uint8).

    Protobuf parsers read a varint up to its first byte without the continuation bit, so a value
    padded with continuation bytes (``0x83 0x80 0x80 0x80 0x00`` for 3) decodes to the same number;
    the fixed width is what lets a whole batch be laid out at once. Five bytes hold 35 bits: any
    nanoseconds field (< 1e9) and the seconds of any uint64 log time (< 1.9e10 s).
    """
    v = np.asarray(values, dtype=np.uint64)
    m = np.uint64(0x7F)
    low = ((v & m) | ((v << np.uint64(1)) & (m << np.uint64(8))) | ((v << np.uint64(2)) & (m << np.uint64(16))) |
           ((v << np.uint64(3)) & (m << np.uint64(24))) | np.uint64(0x80808080))
    return low.astype(np.uint32), ((v >> np.uint64(28)) & m).astype(np.uint8)


def _fixed_varints(values: np.ndarray, width: int = VARINT_WIDTH) -> np.ndarray:
    """Non-negative integers as protobuf varints of exactly ``width`` bytes, shape ``(n, width)``
    (the byte-by-byte definition; :func:`_varint_parts` computes the same bytes for width 5)."""
    v = np.asarray(values, dtype=np.uint64)
    out = np.empty((v.shape[0], width), dtype=np.uint8)
    for k in range(width):
        byte = (v >> np.uint64(7 * k)) & np.uint64(0x7F)
        out[:, k] = byte | np.uint64(0x80) if k < width - 1 else byte
    return out


def _frame_transforms_payload() -> FixedPayload:
    """One ``world -> yoke -> beam`` FrameTransforms payload with every field present, and the slots
    of what changes per step: the stamp's seconds and nanos varints (in both transforms), the yoke's
    rotation z and w, the beam's rotation y and w."""
    def field(number, wire, body=b""):
        return bytes([(number << 3) | wire]) + body

    def length(body):
        assert len(body) < 128
        return bytes([len(body)]) + body

    def double(number, x=0.0):
        return field(number, 1, np.float64(x).tobytes())

    pad = b"\x80" * (VARINT_WIDTH - 1) + b"\x00"
    out, marks = b"", []
    for parent, child, z in (("world", "yoke", YOKE_HEIGHT_M), ("yoke", "beam", PIVOT_HEIGHT_M)):
        stamp = field(1, 0, pad) + field(2, 0, pad)
        translation = double(1) + double(2) + double(3, z)
        rotation = double(1) + double(2) + double(3) + double(4, 1.0)
        body = (field(1, 2, length(stamp)) + field(2, 2, length(parent.encode())) +
                field(3, 2, length(child.encode())) + field(4, 2, length(translation)) +
                field(5, 2, length(rotation)))
        start = len(out) + 2                      # after this transform's own tag and length
        rot = start + body.index(field(5, 2, length(rotation))) + 2
        marks.append((start + 3, start + 4 + VARINT_WIDTH, rot))
        out += field(1, 2, length(body))
    (sec0, nanos0, yoke_rot), (sec1, nanos1, beam_rot) = marks
    # Both transforms carry the same stamp; the yoke turns about z (x, y, z, w: z and w change), the
    # beam about -y (y and w change). Offsets are of the 8 bytes of each double after its tag.
    return FixedPayload(out, (
        ("sec_lo", "<u4", (sec0, sec1)), ("sec_hi", "u1", (sec0 + 4, sec1 + 4)),
        ("nsec_lo", "<u4", (nanos0, nanos1)), ("nsec_hi", "u1", (nanos0 + 4, nanos1 + 4)),
        ("yoke_z", "<f8", (yoke_rot + 2 * 9 + 1,)), ("yoke_w", "<f8", (yoke_rot + 3 * 9 + 1,)),
        ("beam_y", "<f8", (beam_rot + 1 * 9 + 1,)), ("beam_w", "<f8", (beam_rot + 3 * 9 + 1,))))


#: The layout of :func:`frame_transforms_block`'s payloads.
FRAME_TRANSFORMS_PAYLOAD = _frame_transforms_payload()


def frame_transforms_slots(log_ns: np.ndarray, theta: np.ndarray, psi: np.ndarray) -> dict[str, np.ndarray]:
    """The slot values of :data:`FRAME_TRANSFORMS_PAYLOAD` for a batch of steps, slot name -> array.

    Parameters
    ----------
    log_ns : ndarray of uint64
        Time of each step, ns (the transforms' timestamps, equal to the messages' log times).
    theta, psi : ndarray
        Pitch and yaw angles, rad (NaN draws the level, forward pose).
    """
    theta = np.nan_to_num(np.asarray(theta, dtype=float)) * 0.5
    psi = np.nan_to_num(np.asarray(psi, dtype=float)) * 0.5
    ns = np.asarray(log_ns, dtype=np.uint64)
    secs = ns // np.uint64(1_000_000_000)
    sec_lo, sec_hi = _varint_parts(secs)
    nsec_lo, nsec_hi = _varint_parts(ns - secs * np.uint64(1_000_000_000))
    return {"sec_lo": sec_lo, "sec_hi": sec_hi, "nsec_lo": nsec_lo, "nsec_hi": nsec_hi,
            "yoke_z": np.sin(psi), "yoke_w": np.cos(psi), "beam_y": -np.sin(theta), "beam_w": np.cos(theta)}


def frame_transforms_block(log_ns: np.ndarray, theta: np.ndarray, psi: np.ndarray) -> np.ndarray:
    """The payloads of :func:`frame_transforms` for a whole batch at once, shape ``(n, size)``, uint8.

    The same ``foxglove.FrameTransforms`` messages (tests/test_log.py parses both and compares them),
    encoded with every field present and the timestamps as fixed-width varints, so that every step
    has the same layout (:data:`FRAME_TRANSFORMS_PAYLOAD`) and a batch is filled slot by slot in
    numpy instead of building one protobuf object per step (which cost the logger's thread more than
    the rest of a step's logging; docs/logs.md, "Cost"). The recorder lays the same payloads out
    inside its chunk's step records (:class:`twin.io.log.chunks.StepLayout`).
    """
    layout = FRAME_TRANSFORMS_PAYLOAD
    n = np.asarray(log_ns).shape[0]
    block = np.tile(np.frombuffer(layout.template, dtype=np.uint8), (n, 1))
    view = block.view(layout.dtype()).reshape(n)
    values = frame_transforms_slots(log_ns, theta, psi)
    for name, _, where in layout.slots:
        for k in range(len(where)):
            view[f"{name}_{k}"] = values[name]
    return block


def log_message(log_ns: int, level: str, text: str) -> bytes:
    """A serialized ``foxglove.Log`` for one recorder event."""
    msg = Log(level=LEVELS.get(str(level).lower(), Log.UNKNOWN), message=str(text), name="aero-twin")
    msg.timestamp.seconds, msg.timestamp.nanos = divmod(int(log_ns), 1_000_000_000)
    return msg.SerializeToString()


def scene_update(arm_pitch_m: float = DEFAULT_ARM_M, arm_yaw_m: float = DEFAULT_ARM_M) -> bytes:
    """A serialized ``foxglove.SceneUpdate`` drawing the AERO: base, yoke post, beam and two rotors.

    The entities are frame-locked with no lifetime, so one message at the start of the log draws the
    helicopter for the whole run and the beam follows the ``beam`` frame. Sizes are those of the
    visual geometry of models/aero.xml (picture only).
    """
    msg = SceneUpdate()

    def entity(frame, ident):
        return msg.entities.add(frame_id=frame, id=ident, frame_locked=True)

    base = entity("world", "base")
    c = base.cylinders.add()
    c.pose.position.z = YOKE_HEIGHT_M / 2
    c.pose.orientation.w = 1.0
    c.size.x, c.size.y, c.size.z = 0.13, 0.13, YOKE_HEIGHT_M  # housing diameter 2 x 0.065 m
    c.bottom_scale = c.top_scale = 1.0
    c.color.r, c.color.g, c.color.b, c.color.a = 0.3, 0.3, 0.3, 1.0

    yoke = entity("yoke", "yoke")
    post = yoke.cubes.add()
    post.pose.position.z = PIVOT_HEIGHT_M / 2
    post.pose.orientation.w = 1.0
    post.size.x, post.size.y, post.size.z = 0.04, 0.1, PIVOT_HEIGHT_M
    post.color.r, post.color.g, post.color.b, post.color.a = 0.75, 0.75, 0.78, 1.0

    beam = entity("beam", "beam")
    tube = beam.cubes.add()
    tube.pose.position.x = (arm_pitch_m - arm_yaw_m) / 2
    tube.pose.orientation.w = 1.0
    tube.size.x, tube.size.y, tube.size.z = arm_pitch_m + arm_yaw_m, 0.022, 0.022
    tube.color.r, tube.color.g, tube.color.b, tube.color.a = 0.1, 0.1, 0.1, 1.0
    front = beam.cylinders.add()  # pitch rotor: disc in the beam's x-y plane, at +x
    front.pose.position.x = arm_pitch_m
    front.pose.orientation.w = 1.0
    front.size.x, front.size.y, front.size.z = 0.14, 0.14, 0.01
    front.bottom_scale = front.top_scale = 1.0
    front.color.r, front.color.g, front.color.b, front.color.a = 1.0, 0.45, 0.0, 0.9
    tail = beam.cylinders.add()  # yaw rotor: disc facing -y, at -x (quaternion: 90 deg about x)
    tail.pose.position.x = -arm_yaw_m
    tail.pose.orientation.x = tail.pose.orientation.w = float(np.sqrt(0.5))
    tail.size.x, tail.size.y, tail.size.z = 0.14, 0.14, 0.01
    tail.bottom_scale = tail.top_scale = 1.0
    tail.color.r, tail.color.g, tail.color.b, tail.color.a = 0.1, 0.35, 1.0, 0.9
    return msg.SerializeToString()
