"""Reading an aero-twin MCAP log back into a :class:`twin.core.recording.Recording`.

:func:`read_log` walks the file record by record with the ``mcap`` package's stream reader (chunks
are decompressed and CRC-checked), collects the row topics' messages (those whose channel metadata
lists recorder channels, :data:`twin.io.log.schemas.CHANNELS_KEY`), joins them into rows by sequence
number (the step index) and decodes the doubles. The values come back bit for bit as recorded.
Events come from ``/log`` (their times to the nanosecond), metadata from the ``aero-twin`` record.

It reads files written by :class:`twin.io.log.writer.McapRecorder` and files rewritten by
:func:`twin.io.log.recover.recover` (or any other writer that keeps the channels' metadata), whatever the
order of the records in the chunks.
"""

from __future__ import annotations

import json
import struct
import zlib
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path

import lz4.frame
import numpy as np
import zstandard
from foxglove_schemas_protobuf.Log_pb2 import Log
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Attachment, Channel, Chunk, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from twin.core.errors import UserError
from twin.core.recording import Recording
from twin.io.log.schemas import CHANNELS_KEY, tag_bytes
from twin.io.log.wellknown import LEVEL_NAMES

_MSG = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
MAGIC = b"\x89MCAP0\r\n"


class LogTruncated(Exception):
    """The file ends before its footer (a crash, a full disk, a copy cut short)."""


@dataclass
class LogContents:
    """Everything :func:`read_log` found.

    Attributes
    ----------
    recording : Recording
    end : dict
        The ``aero-twin.end`` metadata (``steps``, ``wall_time_s``, ``summary``) decoded, empty if the
        run did not end cleanly.
    attachments : dict
        Name -> bytes (``model.xml``: the MJCF of the run).
    metadata : dict
        Every metadata record, name -> its string map, as stored.
    complete : bool
        False if the file was cut short (only with ``allow_truncated``).
    """

    recording: Recording
    end: dict = field(default_factory=dict)
    attachments: dict = field(default_factory=dict)
    metadata: dict = field(default_factory=dict)
    complete: bool = True


def decompress(chunk: Chunk) -> bytes:
    """A chunk's records, decompressed and checked against its CRC.

    Raises
    ------
    ValueError
        If the chunk is damaged (bad compression, size or CRC) or uses an unknown compression.
    """
    try:
        if chunk.compression == "zstd":
            data = zstandard.ZstdDecompressor().decompress(chunk.data, max_output_size=chunk.uncompressed_size)
        elif chunk.compression == "lz4":
            data = lz4.frame.decompress(chunk.data)
        elif chunk.compression == "":
            data = bytes(chunk.data)
        else:
            raise ValueError(f"unknown chunk compression {chunk.compression!r}")
    except (zstandard.ZstdError, RuntimeError) as exc:
        raise ValueError(f"damaged chunk: {exc}") from exc
    if len(data) != chunk.uncompressed_size:
        raise ValueError("damaged chunk: wrong uncompressed size")
    if chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc:
        raise ValueError("damaged chunk: CRC mismatch")
    return data


def chunk_records(data: bytes):
    """The Schema, Channel and Message records inside a decompressed chunk, in order.

    Messages come as ``Message`` records whose ``data`` is a memoryview into ``data``.
    """
    view = memoryview(data)
    pos, end = 0, len(data)
    while pos + 9 <= end:
        opcode = data[pos]
        (length,) = struct.unpack_from("<Q", data, pos + 1)
        body = pos + 9
        if body + length > end:
            raise ValueError("damaged chunk: a record runs past its end")
        if opcode == Opcode.MESSAGE:
            cid, seq, log, pub = _MSG.unpack_from(data, body)
            yield Message(channel_id=cid, sequence=seq, log_time=log, publish_time=pub,
                          data=view[body + _MSG.size: body + length])
        elif opcode in (Opcode.SCHEMA, Opcode.CHANNEL):
            stream = ReadDataStream(BytesIO(data[body: body + length]))
            yield (Schema if opcode == Opcode.SCHEMA else Channel).read(stream)
        pos = body + length


def iter_records(path, *, stop_on_damage: bool = False):
    """Every record of an MCAP file, chunks opened up: Header, Schema, Channel, Message, Metadata,
    Attachment, ..., Footer.

    Parameters
    ----------
    path : str or Path
    stop_on_damage : bool
        If true, end quietly at the first truncated or damaged record (what ``recover`` wants);
        else raise :class:`LogTruncated` there.

    Raises
    ------
    UserError
        If the file is missing or is not an MCAP file.
    LogTruncated
        If the file ends (or is damaged) before its footer and ``stop_on_damage`` is false.
    """
    path = Path(path)
    try:
        f = open(path, "rb")
    except OSError as exc:
        raise UserError(f"cannot read the log {path}: {exc.strerror or exc}") from exc
    with f:
        if f.read(8) != MAGIC:
            raise UserError(f"{path} is not an MCAP file (it does not start with the MCAP magic)")
        f.seek(0)
        reader = StreamReader(f, emit_chunks=True, record_size_limit=1 << 32)
        records = reader.records
        while True:
            try:
                record = next(records)
            except StopIteration:
                return
            except (McapError, EOFError, struct.error, ValueError, UnicodeDecodeError, MemoryError) as exc:
                if stop_on_damage:
                    return
                raise LogTruncated(f"{path} is cut short or damaged (a record near byte {f.tell()} of "
                                   f"{path.stat().st_size} is incomplete)") from exc
            if isinstance(record, Chunk):
                try:
                    records_in_chunk = list(chunk_records(decompress(record)))
                except ValueError as exc:
                    if stop_on_damage:
                        return
                    raise LogTruncated(f"{path}: {exc}") from exc
                yield from records_in_chunk
            elif isinstance(record, Footer):
                if f.read(8) != MAGIC:  # the closing magic is part of a complete file
                    if stop_on_damage:
                        return
                    raise LogTruncated(f"{path} is cut short (its closing magic is missing)")
                yield record
                return
            else:
                yield record


def _decode_doubles(payloads: list, n_fields: int, schema: Schema | None, message_name: str) -> np.ndarray:
    """Values of a row topic's messages as an array (n_messages, n_fields)."""
    tags = [tag_bytes(i + 1) for i in range(n_fields)]
    size = sum(len(t) + 8 for t in tags)
    if payloads and all(len(p) == size for p in payloads):
        dt = np.dtype({"names": [f"t{i}" for i in range(n_fields)] + [f"v{i}" for i in range(n_fields)],
                       "formats": ["u1" if len(t) == 1 else "<u2" for t in tags] + ["<f8"] * n_fields,
                       "offsets": _tag_offsets(tags) + _value_offsets(tags), "itemsize": size})
        arr = np.frombuffer(b"".join(payloads), dtype=dt)
        if all(np.all(arr[f"t{i}"] == int.from_bytes(tags[i], "little")) for i in range(n_fields)):
            return np.stack([arr[f"v{i}"] for i in range(n_fields)], axis=1) if n_fields else \
                np.empty((len(payloads), 0))
    return _decode_generic(payloads, n_fields, schema, message_name)


def _tag_offsets(tags):
    out, pos = [], 0
    for t in tags:
        out.append(pos)
        pos += len(t) + 8
    return out


def _value_offsets(tags):
    return [o + len(t) for o, t in zip(_tag_offsets(tags), tags)]


def _decode_generic(payloads, n_fields, schema, message_name) -> np.ndarray:
    """Decode with the protobuf runtime from the file's own schema (any valid encoding)."""
    if schema is None or schema.encoding != "protobuf":
        raise UserError(f"the log's topic of {message_name} has no protobuf schema to decode it with")
    pool = descriptor_pool.DescriptorPool()
    fds = descriptor_pb2.FileDescriptorSet.FromString(schema.data)
    for fdp in fds.file:
        pool.Add(fdp)
    cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))
    fields = sorted(cls.DESCRIPTOR.fields, key=lambda f: f.number)[:n_fields]
    out = np.empty((len(payloads), n_fields))
    for k, p in enumerate(payloads):
        msg = cls.FromString(bytes(p))
        out[k] = [getattr(msg, f.name) for f in fields]
    return out


def read_log(path, *, allow_truncated: bool = False) -> LogContents:
    """Read an aero-twin MCAP log.

    Parameters
    ----------
    path : str or Path
    allow_truncated : bool
        Read what a cut-short file holds instead of refusing it.

    Raises
    ------
    UserError
        If the file is missing, not MCAP, cut short (unless ``allow_truncated``; the sentence names
        ``aero-twin log recover``), or holds no aero-twin recording.
    """
    path = Path(path)
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    per_channel: dict[int, tuple[list, list]] = {}
    log_events = []
    metadata: dict[str, dict] = {}
    attachments: dict[str, bytes] = {}
    complete = False
    try:
        for rec in iter_records(path, stop_on_damage=allow_truncated):
            if isinstance(rec, Message):
                ch = channels.get(rec.channel_id)
                if ch is None:
                    continue
                if CHANNELS_KEY in ch.metadata:
                    seqs, payloads = per_channel.setdefault(rec.channel_id, ([], []))
                    seqs.append(rec.sequence)
                    payloads.append(rec.data)
                elif ch.topic == "/log" and schemas.get(ch.schema_id, None) and \
                        schemas[ch.schema_id].name == "foxglove.Log":
                    msg = Log.FromString(bytes(rec.data))
                    t = msg.timestamp.seconds + msg.timestamp.nanos * 1e-9
                    log_events.append((t, LEVEL_NAMES.get(msg.level, "unknown"), msg.message))
            elif isinstance(rec, Channel):
                channels[rec.id] = rec
            elif isinstance(rec, Schema):
                schemas[rec.id] = rec
            elif isinstance(rec, Metadata):
                metadata[rec.name] = dict(rec.metadata)
            elif isinstance(rec, Attachment):
                attachments[rec.name] = bytes(rec.data)
            elif isinstance(rec, Footer):
                complete = True
    except LogTruncated as exc:
        raise UserError(f"{exc}; 'aero-twin log recover {path} -o FIXED.mcap' keeps what survived") from exc
    if not allow_truncated and not complete:
        raise UserError(f"{path} ends before its footer; 'aero-twin log recover {path} -o FIXED.mcap' "
                        "keeps what survived")
    layout = metadata.get("aero-twin.recording", {})
    row_channels = {cid: json.loads(ch.metadata[CHANNELS_KEY]) for cid, ch in channels.items()
                    if CHANNELS_KEY in ch.metadata}
    if not row_channels:
        raise UserError(f"{path} holds no aero-twin recording (no channel carries '{CHANNELS_KEY}' metadata)")
    names = json.loads(layout["channels"]) if "channels" in layout else \
        [n for cid in sorted(row_channels) for n in row_channels[cid]]
    col = {n: i for i, n in enumerate(names)}
    all_seqs = [np.asarray(per_channel[c][0], dtype=np.int64) for c in per_channel]
    steps = np.unique(np.concatenate(all_seqs)) if all_seqs else np.empty(0, dtype=np.int64)
    data = np.full((len(steps), len(names)), np.nan)
    for cid, (seqs, payloads) in per_channel.items():
        ch = channels[cid]
        chan_names = row_channels[cid]
        values = _decode_doubles(payloads, len(chan_names), schemas.get(ch.schema_id), ch.topic)
        rows = np.searchsorted(steps, np.asarray(seqs, dtype=np.int64))
        cols = [col[n] for n in chan_names]
        data[np.ix_(rows, cols)] = values
    meta = {k: json.loads(v) for k, v in metadata.get("aero-twin", {}).items()}
    end = {}
    if "aero-twin.end" in metadata:
        raw = metadata["aero-twin.end"]
        end = {"steps": int(raw.get("steps", len(steps))),
               "wall_time_s": float(raw["wall_time_s"]) if "wall_time_s" in raw else None}
        if "summary" in raw:
            end["summary"] = json.loads(raw["summary"])
            meta["summary"] = end["summary"]
    log_events.sort(key=lambda e: e[0])
    rec = Recording(list(names), data, meta, log_events)
    return LogContents(rec, end, attachments, metadata, complete)


def read_recording(path) -> Recording:
    """The recording an aero-twin MCAP log holds (see :func:`read_log`)."""
    return read_log(path).recording
