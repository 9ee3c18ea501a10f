"""A chunked, indexed MCAP file written from pre-built chunks.

The ``mcap`` package's :class:`mcap.writer.Writer` builds a chunk one message at a time in Python,
which at seven topics a step would cost more than the whole budget of a logged step (docs/logs.md,
"Cost", has the figure). This writer takes a chunk's
records already laid out (:mod:`twin.io.log.chunks` builds a chunk of steps' records with a few numpy
operations) and does the rest of the file the way the MCAP specification lays it out: magic, header,
schemas and channels in the data section, chunks each followed by their message indexes, metadata and
attachments, then a summary section (schemas, channels, statistics, chunk, attachment and metadata
indexes, summary offsets) and the footer. Every record except the message index and the chunk's
header is serialized by the ``mcap`` package's own record classes (those two are laid out here, the
chunk's header field by field as ``mcap.records.Chunk.write`` does, so that the compressed data is
written once instead of copied twice).

A chunk is compressed with zstd at the settings of :data:`ZSTD_LEVEL` (chosen on measurements of a
real run's chunks) and checksummed with CRC-32 (``fastcrc``'s, the same checksum as ``zlib.crc32``
and faster, when it is installed, as pymavlink installs it).

Each :meth:`McapFile.write_chunk` ends with a flush of the file object, so a complete chunk is in the
operating system's hands (safe from a SIGKILL of this process, not from a power cut) the moment the
call returns; :mod:`twin.io.log.recover` rebuilds the index of a file cut anywhere after that.
"""

from __future__ import annotations

import struct
import zlib
from collections import defaultdict

import numpy as np
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)
from mcap.writer import MCAP0_MAGIC

try:  # faster than zlib's crc32, the same checksum (fastcrc comes with pymavlink; docs/logs.md, "Cost")
    from fastcrc.crc32 import iso_hdlc as crc32
except ImportError:  # pragma: no cover
    from zlib import crc32

_ZSTD = b"zstd"

#: zstd settings of the chunks: level 1 with a minimum match of 4 bytes (level 1's own is 7) and a
#: hash table of 2**13 entries (its own: 2**14). Chosen by measurement on a Case I run's chunks of
#: 2048 steps: faster than zstd's default level 3, with slightly smaller chunks than level 3 gives
#: (docs/logs.md, "Cost", has the figures). Why the short match pays on these records was not
#: analysed. Any zstd decoder reads the chunks (the settings change how the compressor searches,
#: not the format).
ZSTD_LEVEL = 1
ZSTD_MIN_MATCH = 4
ZSTD_HASH_LOG = 13


def message_index_record(channel_id: int, log_times: np.ndarray, offsets: np.ndarray) -> bytes:
    """One MessageIndex record (opcode 0x07), serialized with numpy instead of a Python loop.

    Parameters
    ----------
    channel_id : int
    log_times : ndarray of uint64
        Log time of each message of the channel in the chunk, ns.
    offsets : ndarray of uint64
        Offset of each of those messages in the chunk's uncompressed records, bytes.
    """
    pairs = np.empty((len(log_times), 2), dtype="<u8")
    pairs[:, 0] = log_times
    pairs[:, 1] = offsets
    body = pairs.tobytes()
    return struct.pack("<BQHI", Opcode.MESSAGE_INDEX, 2 + 4 + len(body), channel_id, len(body)) + body


class McapFile:
    """An MCAP file being written; call :meth:`start`, then the ``add_*``/``write_chunk`` methods, then
    :meth:`finish`.

    Parameters
    ----------
    stream : binary file object
        Opened for writing; :meth:`finish` does not close it.
    library : str
        The header's library string.
    """

    def __init__(self, stream, library: str):
        self._stream = stream
        self._library = library
        self._schemas: list[Schema] = []
        self._channels: list[Channel] = []
        self._chunk_indexes: list[ChunkIndex] = []
        self._attachment_indexes: list[AttachmentIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._counts: dict[int, int] = defaultdict(int)
        self._message_count = 0
        self._start_time: int | None = None
        self._end_time = 0
        self._compressor = zstandard.ZstdCompressor(compression_params=zstandard.ZstdCompressionParameters.from_level(
            ZSTD_LEVEL, min_match=ZSTD_MIN_MATCH, hash_log=ZSTD_HASH_LOG))

    # -- records in the data section -------------------------------------------------------------
    def _write_records(self, *records) -> int:
        """Serialize records back to back at the current position; return where they start."""
        builder = RecordBuilder()
        for r in records:
            r.write(builder)
        offset = self._stream.tell()
        self._stream.write(builder.end())
        return offset

    def start(self, profile: str = "") -> None:
        """Magic and header."""
        self._stream.write(MCAP0_MAGIC)
        self._write_records(Header(profile=profile, library=self._library))

    def add_schema(self, name: str, encoding: str, data: bytes) -> int:
        """Register a schema (written at once, outside any chunk); returns its id (1, 2, ...)."""
        schema = Schema(id=len(self._schemas) + 1, name=name, encoding=encoding, data=data)
        self._schemas.append(schema)
        self._write_records(schema)
        return schema.id

    def add_channel(self, topic: str, message_encoding: str, schema_id: int, metadata: dict | None = None) -> int:
        """Register a channel (written at once, outside any chunk); returns its id (1, 2, ...)."""
        channel = Channel(id=len(self._channels) + 1, topic=topic, message_encoding=message_encoding,
                          schema_id=schema_id, metadata=dict(metadata or {}))
        self._channels.append(channel)
        self._write_records(channel)
        return channel.id

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """A Metadata record (string keys and values), indexed."""
        builder = RecordBuilder()
        Metadata(name=name, metadata=data).write(builder)
        raw = builder.end()
        offset = self._stream.tell()
        self._stream.write(raw)
        self._metadata_indexes.append(MetadataIndex(offset=offset, length=len(raw), name=name))

    def add_attachment(self, name: str, media_type: str, data: bytes, *, log_time: int = 0,
                       create_time: int = 0) -> None:
        """An Attachment record, indexed."""
        builder = RecordBuilder()
        Attachment(create_time=create_time, log_time=log_time, name=name, media_type=media_type,
                   data=data).write(builder)
        raw = builder.end()
        offset = self._stream.tell()
        self._stream.write(raw)
        self._attachment_indexes.append(AttachmentIndex(offset=offset, length=len(raw), log_time=log_time,
                                                        create_time=create_time, data_size=len(data),
                                                        name=name, media_type=media_type))

    def flush(self) -> None:
        """Hand everything written so far to the operating system."""
        self._stream.flush()

    def write_chunk(self, records, index: dict[int, tuple[np.ndarray, np.ndarray]]) -> None:
        """Compress and write one chunk, its message indexes, and flush.

        Parameters
        ----------
        records : bytes-like
            The chunk's uncompressed records (Message records only, here); read, not kept (a
            view of a buffer the caller reuses is fine).
        index : dict
            ``channel_id -> (log_times, offsets)``, uint64 arrays, for every channel with messages in
            the chunk; offsets into ``records``.
        """
        if not index:
            return
        starts = [int(t.min()) for t, _ in index.values() if len(t)]
        ends = [int(t.max()) for t, _ in index.values() if len(t)]
        if not starts:
            return
        start, end = min(starts), max(ends)
        size = memoryview(records).nbytes
        crc = crc32(records)
        compressed = self._compressor.compress(records)
        # The Chunk record, as mcap.records.Chunk.write lays it out, without copying the data twice.
        head = struct.pack("<BQQQQI", Opcode.CHUNK, 8 + 8 + 8 + 4 + 4 + len(_ZSTD) + 8 + len(compressed),
                           start, end, size, crc) + struct.pack("<I", len(_ZSTD)) + _ZSTD + \
            struct.pack("<Q", len(compressed))
        chunk_offset = self._stream.tell()
        self._stream.write(head)
        self._stream.write(compressed)
        index_start = chunk_offset + len(head) + len(compressed)
        offsets: dict[int, int] = {}
        pieces = []
        pos = index_start
        for channel_id, (times, offs) in index.items():
            raw = message_index_record(channel_id, times, offs)
            offsets[channel_id] = pos
            pos += len(raw)
            pieces.append(raw)
            self._counts[channel_id] += len(times)
            self._message_count += len(times)
        self._stream.write(b"".join(pieces))
        self._chunk_indexes.append(ChunkIndex(
            message_start_time=start, message_end_time=end, chunk_start_offset=chunk_offset,
            chunk_length=index_start - chunk_offset, message_index_offsets=offsets,
            message_index_length=pos - index_start, compression="zstd", compressed_size=len(compressed),
            uncompressed_size=size))
        self._start_time = start if self._start_time is None else min(self._start_time, start)
        self._end_time = max(self._end_time, end)
        self._stream.flush()

    # -- the summary -------------------------------------------------------------------------------
    def finish(self) -> None:
        """Data end, the summary section, footer and closing magic; flushes (does not close)."""
        self._write_records(DataEnd(data_section_crc=0))
        summary_start = self._stream.tell()
        builder = RecordBuilder()
        offsets = []

        def group(opcode, records):
            if not records:
                return
            begin = builder.count
            for r in records:
                r.write(builder)
            offsets.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + begin,
                                         group_length=builder.count - begin))

        stats = Statistics(message_count=self._message_count, schema_count=len(self._schemas),
                           channel_count=len(self._channels), attachment_count=len(self._attachment_indexes),
                           metadata_count=len(self._metadata_indexes), chunk_count=len(self._chunk_indexes),
                           message_start_time=self._start_time or 0, message_end_time=self._end_time,
                           channel_message_counts=dict(self._counts))
        group(Opcode.SCHEMA, self._schemas)
        group(Opcode.CHANNEL, self._channels)
        group(Opcode.STATISTICS, [stats])
        group(Opcode.CHUNK_INDEX, self._chunk_indexes)
        group(Opcode.ATTACHMENT_INDEX, self._attachment_indexes)
        group(Opcode.METADATA_INDEX, self._metadata_indexes)
        summary_offset_start = summary_start + builder.count
        for o in offsets:
            o.write(builder)
        summary = builder.end()
        crc = zlib.crc32(summary)
        crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 8 + 8 + 4, summary_start, summary_offset_start), crc)
        self._stream.write(summary)
        self._write_records(Footer(summary_start=summary_start, summary_offset_start=summary_offset_start,
                                   summary_crc=crc))
        self._stream.write(MCAP0_MAGIC)
        self._stream.flush()
