"""MAVLink 2 message signing on the control link.

The MAVLink 2 signature (https://mavlink.io/en/guide/message_signing.html) is the first 6 bytes of
``SHA-256(secret_key + header + payload + CRC + link_id + timestamp)``, with a 48-bit timestamp in
units of 10 microseconds since 2015-01-01 00:00 UTC that must grow, per stream
``(link_id, system, component)``, from one accepted frame to the next.

Outgoing frames are signed by pymavlink's packer (its ``MAVLinkSigning`` state). Incoming frames are
checked here, not by pymavlink's parser, because that parser records a stream's timestamp *before* it
checks the signature: one forged frame with a far-future timestamp would then lock out every genuine
frame of that stream. :class:`Verifier` checks the signature first and only then the timestamp.

A key file holds the 32-byte secret as 32 raw bytes, as 64 hexadecimal characters, or as a
passphrase on one line, whose SHA-256 is the key (MAVProxy's ``signing setup PASSPHRASE``
convention, so the same file works with MAVProxy).
"""

from __future__ import annotations

import hashlib
import hmac
import struct
import time
from dataclasses import dataclass, field
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from twin.core.errors import UserError
from twin.io.mavlink.frames import IFLAG_SIGNED, SIGNATURE_LEN, STX_V2, crc_extra

#: Seconds between the Unix epoch and the MAVLink signing epoch (2015-01-01 00:00:00 UTC).
SIGNING_EPOCH_UNIX_S = 1420070400
#: A new stream is accepted if its timestamp is at most this far behind ours (one minute, as the spec says).
NEW_STREAM_WINDOW = 60 * 100_000


def timestamp_now() -> int:
    """The signing timestamp of this instant, in 10-us units since 2015-01-01 UTC.

    Wall-clock time on purpose: the spec ties signing timestamps to real time so a peer that
    restarts cannot replay old frames. It is never used to measure an interval.
    """
    return int((time.time() - SIGNING_EPOCH_UNIX_S) * 100_000)


def load_key(path: str | Path) -> bytes:
    """The 32-byte secret key in ``path`` (raw, hex, or a passphrase; see the module docstring).

    Raises
    ------
    UserError
        If the file cannot be read or is empty.
    """
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise UserError(f"signing key file '{p}' cannot be read ({exc.strerror or exc}).") from None
    if len(data) == 32:
        return data
    text = data.decode("utf-8", errors="replace").strip()
    if not text:
        raise UserError(f"signing key file '{p}' is empty; put a passphrase or 64 hex characters in it.")
    if len(text) == 64:
        try:
            return bytes.fromhex(text)
        except ValueError:
            pass
    return hashlib.sha256(text.encode("utf-8")).digest()


def enable_outgoing(mav, key: bytes, link_id: int) -> None:
    """Make pymavlink's packer ``mav`` sign every frame with ``key`` on ``link_id``."""
    mav.signing.secret_key = key
    mav.signing.link_id = int(link_id) & 0xFF
    mav.signing.sign_outgoing = True
    mav.signing.timestamp = max(mav.signing.timestamp, timestamp_now())


def signature(key: bytes, signed_part: bytes) -> bytes:
    """The 6-byte signature of ``signed_part`` (everything up to and including the timestamp)."""
    return hashlib.sha256(key + signed_part).digest()[:6]


def sign_frame(raw: bytes, key: bytes, link_id: int, timestamp: int) -> bytes | None:
    """``raw`` (a MAVLink 2 frame, signed or not) re-signed with ``key`` for forwarding into a signed link.

    The signed flag is part of the header and so of the checksum: the CRC is recomputed. MAVLink 1
    frames cannot carry a signature; None is returned for them.
    """
    if not raw or raw[0] != STX_V2:
        return None
    plen = raw[1]
    body = bytearray(raw[:10 + plen])
    body[2] |= IFLAG_SIGNED
    msgid = body[7] | (body[8] << 8) | (body[9] << 16)
    crc = mavlink.x25crc(bytes(body[1:]))
    crc.accumulate(bytes([crc_extra(msgid)]))
    body += struct.pack("<H", crc.crc)
    body += struct.pack("<BQ", link_id & 0xFF, timestamp)[:7]
    body += signature(key, bytes(body))
    return bytes(body)


@dataclass
class SigningCounters:
    """What the verifier saw on its link."""

    good: int = 0
    unsigned: int = 0
    bad_signature: int = 0
    replayed: int = 0        # a valid signature with a timestamp that did not grow

    @property
    def rejected(self) -> int:
        return self.unsigned + self.bad_signature + self.replayed


@dataclass
class Verifier:
    """Checks the signatures of frames arriving on one link.

    Parameters
    ----------
    key : bytes
        The shared 32-byte secret.
    """

    key: bytes
    counters: SigningCounters = field(default_factory=SigningCounters)
    _streams: dict = field(default_factory=dict)
    _latest: int = field(default_factory=timestamp_now)

    def accept(self, frame) -> bool:
        """True if ``frame`` (a :class:`~twin.io.mavlink.frames.Frame`) is signed with the key and new."""
        raw = frame.raw
        c = self.counters
        if not frame.signed or len(raw) < SIGNATURE_LEN + 12:
            c.unsigned += 1
            return False
        if not hmac.compare_digest(signature(self.key, raw[:-6]), raw[-6:]):
            c.bad_signature += 1
            return False
        link_id = raw[-13]
        ts = int.from_bytes(raw[-12:-6], "little")
        stream = (link_id, frame.sysid, frame.compid)
        last = self._streams.get(stream)
        if last is None:
            if ts + NEW_STREAM_WINDOW < self._latest:
                c.replayed += 1
                return False
        elif ts <= last:
            c.replayed += 1
            return False
        self._streams[stream] = ts
        self._latest = max(self._latest, ts)
        c.good += 1
        return True
