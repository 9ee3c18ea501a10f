"""Rebuilding a valid, indexed MCAP file from one that was cut short.

A run killed with SIGKILL (or a full disk, or a copy interrupted) leaves a file without its summary
and footer, possibly ending inside a chunk. :func:`recover` reads it record by record, keeps every
schema, channel, metadata record, attachment and every message of every complete chunk whose CRC
checks, stops at the first truncated or damaged record, and writes everything it kept to a new file
with the ``mcap`` package's own writer (zstd chunks, every index and the summary).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from mcap.records import Attachment, Channel, Footer, Header, Message, Metadata, Schema
from mcap.writer import CompressionType, Writer

from twin import __version__
from twin.core.errors import UserError
from twin.io.log.reader import iter_records


@dataclass
class Recovered:
    """What :func:`recover` kept.

    Attributes
    ----------
    messages : int
    last_log_time_ns : int or None
        The latest log time among the kept messages (simulation time, ns).
    had_footer : bool
        True if the input was complete after all (it is rewritten the same).
    bytes_total : int
        Size of the input file.
    """

    messages: int
    last_log_time_ns: int | None
    had_footer: bool
    bytes_total: int


def recover(broken, fixed) -> Recovered:
    """Write to ``fixed`` a valid, indexed MCAP file of everything that survived in ``broken``.

    Parameters
    ----------
    broken, fixed : str or Path
        Input and output files (they must differ).

    Raises
    ------
    UserError
        If ``broken`` is missing or not an MCAP file, ``fixed`` is the same file, or ``fixed`` cannot
        be written.
    """
    broken, fixed = Path(broken), Path(fixed)
    if fixed.exists() and broken.exists() and fixed.resolve() == broken.resolve():
        raise UserError(f"recover writes a new file: give an output other than {broken}")
    records = iter_records(broken, stop_on_damage=True)
    first = next(records, None)  # raises UserError for a missing or non-MCAP file
    try:
        fixed.parent.mkdir(parents=True, exist_ok=True)
        out = open(fixed, "wb")
    except OSError as exc:
        raise UserError(f"cannot write {fixed}: {exc.strerror or exc}") from exc
    schema_ids: dict[int, int] = {}
    channel_ids: dict[int, int] = {}
    count, last, footer = 0, None, False
    with out:
        writer = Writer(out, compression=CompressionType.ZSTD)
        profile = first.profile if isinstance(first, Header) else ""
        library = first.library if isinstance(first, Header) else ""
        writer.start(profile=profile, library=f"{library} (recovered by aero-twin {__version__})".strip())
        for rec in records:
            if isinstance(rec, Message):
                cid = channel_ids.get(rec.channel_id)
                if cid is None:
                    continue  # a message whose channel never appeared cannot be decoded: drop it
                writer.add_message(cid, rec.log_time, bytes(rec.data), rec.publish_time, rec.sequence)
                count += 1
                last = rec.log_time if last is None else max(last, rec.log_time)
            elif isinstance(rec, Schema):
                if rec.id not in schema_ids:
                    schema_ids[rec.id] = writer.register_schema(rec.name, rec.encoding, rec.data)
            elif isinstance(rec, Channel):
                if rec.id not in channel_ids:
                    channel_ids[rec.id] = writer.register_channel(rec.topic, rec.message_encoding,
                                                                  schema_ids.get(rec.schema_id, 0),
                                                                  dict(rec.metadata))
            elif isinstance(rec, Metadata):
                writer.add_metadata(rec.name, dict(rec.metadata))
            elif isinstance(rec, Attachment):
                writer.add_attachment(rec.create_time, rec.log_time, rec.name, rec.media_type, bytes(rec.data))
            elif isinstance(rec, Footer):
                footer = True
        writer.finish()
    return Recovered(count, last, footer, broken.stat().st_size)

