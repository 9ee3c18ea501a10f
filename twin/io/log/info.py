"""A summary of an MCAP log for people: topics, message counts, time range, metadata, attachments.

An indexed file is described from its summary section alone (fast, whatever its size); a file cut
short is scanned record by record and said to be unindexed, with the command that repairs it.
"""

from __future__ import annotations

import json
import struct
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Attachment, Channel, Footer, Header, Message, Metadata, Schema

from twin.io.log.reader import iter_records
from twin.io.log.schemas import CHANNELS_KEY

#: Metadata values longer than this are shortened in the listing.
VALUE_WIDTH = 70


@dataclass
class LogInfo:
    """What :func:`inspect` found in a file."""

    path: Path
    size: int
    library: str = ""
    indexed: bool = False
    chunks: int | None = None
    compression: set = field(default_factory=set)
    topics: dict = field(default_factory=dict)        # topic -> [schema name, count, channel metadata]
    start_ns: int | None = None
    end_ns: int | None = None
    metadata: dict = field(default_factory=dict)      # name -> {key: value}
    attachments: list = field(default_factory=list)   # (name, media type, bytes)


def inspect(path) -> LogInfo:
    """Read the summary of ``path`` (or scan it when it has none).

    Raises
    ------
    UserError
        If the file is missing or not an MCAP file.
    """
    path = Path(path)
    next(iter_records(path, stop_on_damage=True), None)  # a missing or non-MCAP file is a UserError
    info = LogInfo(path, path.stat().st_size)
    summary = None
    try:
        with open(path, "rb") as f:
            reader = make_reader(f)
            info.library = reader.get_header().library
            summary = reader.get_summary()
            if summary is not None:
                info.metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
                info.attachments = [(a.name, a.media_type, len(a.data)) for a in reader.iter_attachments()]
    except (McapError, OSError, ValueError, EOFError, struct.error):  # no usable summary: scan instead
        summary = None
        info.metadata, info.attachments = {}, []
    if summary is not None and summary.statistics is not None:
        info.indexed = True
        st = summary.statistics
        info.chunks = st.chunk_count
        info.compression = {c.compression or "none" for c in summary.chunk_indexes}
        for cid, ch in summary.channels.items():
            schema = summary.schemas.get(ch.schema_id)
            info.topics[ch.topic] = [schema.name if schema else "", st.channel_message_counts.get(cid, 0),
                                     dict(ch.metadata)]
        if st.message_count:
            info.start_ns, info.end_ns = st.message_start_time, st.message_end_time
        return info
    return _scan(info)


def _scan(info: LogInfo) -> LogInfo:
    """Describe an unindexed file by reading every record that survived."""
    schemas, channels, counts = {}, {}, Counter()
    for rec in iter_records(info.path, stop_on_damage=True):
        if isinstance(rec, Message):
            counts[rec.channel_id] += 1
            info.start_ns = rec.log_time if info.start_ns is None else min(info.start_ns, rec.log_time)
            info.end_ns = rec.log_time if info.end_ns is None else max(info.end_ns, rec.log_time)
        elif isinstance(rec, Schema):
            schemas[rec.id] = rec.name
        elif isinstance(rec, Channel):
            channels[rec.id] = rec
        elif isinstance(rec, Metadata):
            info.metadata[rec.name] = dict(rec.metadata)
        elif isinstance(rec, Attachment):
            info.attachments.append((rec.name, rec.media_type, len(rec.data)))
        elif isinstance(rec, Header):
            info.library = rec.library
        elif isinstance(rec, Footer):
            info.indexed = True  # complete but without statistics: still a valid file
    for cid, ch in channels.items():
        info.topics[ch.topic] = [schemas.get(ch.schema_id, ""), counts[cid], dict(ch.metadata)]
    return info


def _short(value: str) -> str:
    return value if len(value) <= VALUE_WIDTH else value[: VALUE_WIDTH - 3] + "..."


def describe(path) -> str:
    """The text ``aero-twin log info`` prints."""
    info = inspect(path)
    lines = [f"{info.path}: {info.size / 1e6:.2f} MB, written by {info.library or 'an unknown library'}"]
    if info.indexed:
        chunks = f", {info.chunks} chunks ({', '.join(sorted(info.compression)) or 'none'})" \
            if info.chunks is not None else ""
        lines.append(f"indexed{chunks}")
    else:
        lines.append(f"NOT indexed: the file ends before its summary (cut short?); "
                     f"'aero-twin log recover {info.path} -o FIXED.mcap' writes an indexed copy of what survived")
    if info.start_ns is not None:
        lines.append(f"time range: {info.start_ns / 1e9:.3f} s to {info.end_ns / 1e9:.3f} s of log time "
                     f"({(info.end_ns - info.start_ns) / 1e9:.3f} s; log time is the simulation time)")
    lines.append("topics:")
    width = max((len(t) for t in info.topics), default=0)
    swidth = max((len(v[0]) for v in info.topics.values()), default=0)
    for topic in sorted(info.topics):
        schema, count, meta = info.topics[topic]
        fields = ""
        if CHANNELS_KEY in meta:
            names = json.loads(meta[CHANNELS_KEY])
            fields = "  [" + _short(", ".join(names)) + "]"
        lines.append(f"  {topic:<{width}}  {schema:<{swidth}}  {count:>8} messages{fields}")
    lines.append("metadata:")
    if not info.metadata:
        lines.append("  (none)")
    for name, values in info.metadata.items():
        lines.append(f"  {name}:")
        for k, v in values.items():
            lines.append(f"    {k} = {_short(v)}")
    lines.append("attachments:")
    if not info.attachments:
        lines.append("  (none)")
    for name, media, size in info.attachments:
        lines.append(f"  {name}  {media}  {size} bytes")
    return "\n".join(lines)
