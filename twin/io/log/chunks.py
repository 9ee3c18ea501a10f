"""Laying out a batch of recorder rows as MCAP Message records, a whole batch at a time.

Each step becomes one Message record per row topic (:mod:`twin.io.log.schemas`) and one ``/tf``
message (a payload of fixed layout, :data:`twin.io.log.wellknown.FRAME_TRANSFORMS_PAYLOAD`), and every
step's records have the same size, so a batch of ``n`` steps is an ``n``-element numpy structured
array whose fields are what changes per step: the records' sequence numbers, log and publish times,
the doubles of the row topics and the slots of ``/tf``. The bytes that never change (opcodes,
lengths, channel ids, protobuf tags, the ``/tf`` template) are written once into a buffer that is
kept from batch to batch. Filling a batch takes one numpy assignment per header field and one per
topic for its doubles (they are evenly spaced), and the chunk is compressed straight from that
buffer, without copies (see docs/logs.md for measurements).

Record layout (MCAP Message, opcode 0x05)::

    opcode u8 | record length u64 | channel_id u16 | sequence u32 | log_time u64 | publish_time u64 | payload

all little-endian; a row topic's payload is ``(tag, float64) * fields`` (see :mod:`twin.io.log.schemas`).
A step's records are in topic order, ``/tf`` last; the messages of a chunk are thus in log-time
order.
"""

from __future__ import annotations

import struct

import numpy as np
from mcap.opcode import Opcode

from twin.io.log.schemas import RowTopic, tag_bytes

#: Bytes of a Message record before its payload: opcode, length, channel id, sequence, two times.
MESSAGE_HEADER = 1 + 8 + 2 + 4 + 8 + 8


def message_record(channel_id: int, sequence: int, log_time: int, publish_time: int, payload: bytes) -> bytes:
    """One Message record (for the few messages not laid out by :class:`StepLayout`)."""
    return struct.pack("<BQHIQQ", Opcode.MESSAGE, MESSAGE_HEADER - 9 + len(payload), channel_id,
                       sequence & 0xFFFFFFFF, log_time, publish_time) + payload


def log_times_ns(t: np.ndarray) -> np.ndarray:
    """Simulation times (s) as MCAP log times (ns, uint64); NaN or negative times become 0."""
    t = np.nan_to_num(np.asarray(t, dtype=float), nan=0.0, posinf=0.0, neginf=0.0)
    return np.rint(np.clip(t, 0.0, 1.8e10) * 1e9).astype(np.uint64)


class StepLayout:
    """The fixed record layout of one step's messages, and the buffer a batch is laid out in.

    A step is one Message record per row topic, then one per *fixed-payload* topic (``/tf``: a
    payload of :class:`twin.io.log.wellknown.FixedPayload` layout), back to back; every step has the
    same size (:attr:`step_size`), so a batch is a numpy structured array of steps.

    The buffer is kept from batch to batch and its bytes that never change (opcodes, lengths,
    channel ids, protobuf tags, the fixed payloads' templates) are written once, at construction:
    :meth:`encode` writes only what changes per step (sequence, log and publish times, the values),
    with one numpy assignment per field (per topic for the doubles) for the whole batch, and hands
    back a view of the buffer instead of a copy (the old encoding copied a chunk's records three
    times on their way to the compressor; docs/logs.md has the measurements).

    Parameters
    ----------
    topics : list of RowTopic
    channel_ids : list of int
        The MCAP channel id of each topic.
    fixed : list of (int, FixedPayload), optional
        Per-step messages of fixed layout: their channel id and payload layout.
    capacity : int, optional
        Most steps a batch may have (the recorder's chunk cap); a bigger batch grows the buffer.
    """

    def __init__(self, topics: list[RowTopic], channel_ids: list[int], fixed=(), capacity: int = 1024):
        names, formats, offsets = [], [], []
        # The doubles of a topic are evenly spaced (tag + 8 bytes: 9 bytes for fields 1-15, 10 after),
        # so each such run of fields is one 2-D strided view, filled by one assignment from its
        # columns of the rows: (byte offset of the first double, spacing, row columns).
        self._runs: list[tuple[int, int, object]] = []
        self._times: list[str] = []                # the seq/log/pub fields' suffix per message
        self._fixed_slots: list[list[tuple[str, str]]] = []   # per fixed topic: (field, slot name)
        self.topic_offsets: list[int] = []         # of each message of a step, row topics then fixed
        self.channel_ids = list(channel_ids) + [cid for cid, _ in fixed]
        template = bytearray()

        def add(name, fmt, at):
            names.append(name)
            formats.append(fmt)
            offsets.append(at)

        def header(j, cid, payload_size):
            pos = len(template)
            self.topic_offsets.append(pos)
            template.extend(struct.pack("<BQH", Opcode.MESSAGE, MESSAGE_HEADER - 9 + payload_size, cid))
            add(f"seq{j}", "<u4", pos + 11)
            add(f"log{j}", "<u8", pos + 15)
            add(f"pub{j}", "<u8", pos + 23)
            template.extend(bytes(MESSAGE_HEADER - 11))
            self._times.append(str(j))

        for j, (topic, cid) in enumerate(zip(topics, channel_ids)):
            tags = [tag_bytes(i + 1) for i in range(len(topic.fields))]
            header(j, cid, sum(len(t) + 8 for t in tags))
            run: list = []
            for i, (column, tag) in enumerate(zip(topic.columns, tags)):
                if i and len(tag) != len(tags[i - 1]):
                    self._add_run(run)
                    run = []
                template.extend(tag)
                run.append((len(template), len(tag) + 8, column))
                template.extend(bytes(8))
            self._add_run(run)
        for k, (cid, payload) in enumerate(fixed):
            j = len(topics) + k
            header(j, cid, payload.size)
            base = len(template)
            template.extend(payload.template)
            slots = []
            for name, fmt, where in payload.slots:
                for m, at in enumerate(where):
                    add(f"fx{j}_{name}_{m}", fmt, base + at)
                    slots.append((f"fx{j}_{name}_{m}", name))
            self._fixed_slots.append(slots)
        self.step_size = len(template)
        self.dtype = np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": self.step_size})
        self._template = np.frombuffer(bytes(template), dtype=np.uint8)
        self._capacity = 0
        self._grow(max(1, int(capacity)))

    def _add_run(self, run: list) -> None:
        """Record a run of evenly spaced doubles ``[(offset, spacing, column), ...]``."""
        if not run:
            return
        columns = [c for _, _, c in run]
        first = columns[0]
        contiguous = columns == list(range(first, first + len(columns)))
        self._runs.append((run[0][0], run[0][1], slice(first, first + len(columns)) if contiguous else columns))

    def _grow(self, capacity: int) -> None:
        raw = np.tile(self._template, capacity)
        self._raw = raw
        self._block = raw.view(self.dtype)
        self._run_views = [(np.ndarray((capacity, _width(cols)), dtype="<f8", buffer=raw, offset=at,
                                       strides=(self.step_size, spacing)), cols)
                           for at, spacing, cols in self._runs]
        self._capacity = capacity

    def encode(self, rows: np.ndarray, first_sequence: int, log_ns: np.ndarray, publish_ns: np.ndarray,
               fixed_values=()) -> memoryview:
        """The records of ``len(rows)`` steps, step after step.

        Parameters
        ----------
        rows : ndarray, shape (n, n_channels)
        first_sequence : int
            Step index of ``rows[0]`` (the messages' sequence numbers).
        log_ns, publish_ns : ndarray of uint64, shape (n,)
        fixed_values : sequence of dict
            Per fixed-payload topic (in the order given to the constructor): slot name -> values,
            shape (n,).

        Returns
        -------
        memoryview
            ``n * step_size`` bytes. A view of the layout's own buffer: valid until the next call
            (compress or copy it before encoding the next batch).
        """
        n = len(rows)
        if n > self._capacity:
            self._grow(max(n, 2 * self._capacity))
        block = self._block[:n]
        seq = np.arange(first_sequence, first_sequence + n, dtype=np.uint64).astype(np.uint32)  # wraps at 2**32
        for j in self._times:
            block[f"seq{j}"] = seq
            block[f"log{j}"] = log_ns
            block[f"pub{j}"] = publish_ns
        for view, columns in self._run_views:
            view[:n] = rows[:, columns]
        for slots, values in zip(self._fixed_slots, fixed_values):
            for name, slot in slots:
                block[name] = values[slot]
        return memoryview(self._raw)[: n * self.step_size]

    def index(self, base: int, n: int, log_ns: np.ndarray) -> dict[int, tuple[np.ndarray, np.ndarray]]:
        """Message-index entries of a batch encoded at offset ``base`` of a chunk: ``channel -> (times, offsets)``."""
        starts = base + np.arange(n, dtype=np.uint64) * np.uint64(self.step_size)
        return {cid: (log_ns, starts + np.uint64(off)) for cid, off in zip(self.channel_ids, self.topic_offsets)}


def _width(columns) -> int:
    """How many columns a run takes (a slice or a list of column indices)."""
    return columns.stop - columns.start if isinstance(columns, slice) else len(columns)
