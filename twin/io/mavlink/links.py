"""Links: one connection per URL, spelled as pymavlink spells them, and the channel over each.

URLs
----
``udpin:HOST:PORT`` (also ``udp:``)
    Listen on HOST:PORT; reply to whoever sent the last datagram (what the vehicle's control link
    and MAVProxy's ``--master=udpin:...`` do).
``udpout:HOST:PORT``
    Send to HOST:PORT from an ephemeral port and take replies there (the vehicle's stream to a
    ground station listening on 14550; ``fly --connect udpout:...`` to a vehicle's udpin).
``tcp:HOST:PORT``
    Connect to a TCP server.
``tcpin:HOST:PORT``
    Listen for TCP clients; every client gets everything.
``shm:NAME``
    Shared memory on this host (:mod:`twin.io.mavlink.shm_link`): the vehicle serves it, one
    controller attaches; the fastest lockstep there is between two processes (no system call a
    step while both sides have a core).
``/dev/ttyUSB0[,BAUD]`` or ``COM3[,BAUD]``
    A serial port, 57600 baud unless given: through pyserial where it is installed, else (Linux,
    macOS) the tty itself in raw mode.

A :class:`Channel` is a link plus what MAVLink keeps per link: a frame parser, a packer with its own
sequence numbers and source ids, optional signing (sign outgoing, require signatures on incoming)
and counters. Every receive is non-blocking; waiting is :func:`wait`, with a timeout always.
"""

from __future__ import annotations

import errno
import math
import os
import re
import select
import socket
import time
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from twin.core.errors import UserError
from twin.io.mavlink import signing
from twin.io.mavlink.frames import Frame, FrameParser, lone_payload

#: Datagrams read from one socket per receive call at most, so one flooding peer cannot starve the loop.
MAX_READS_PER_CALL = 256
#: The longest busy-poll of a lockstep wait, either side (:class:`SpinPolicy`): a reply on a quiet
#: machine comes within tens of microseconds (the peer's decode, plant or controller, encode).
LOCKSTEP_SPIN_S = 0.00015
#: While busy-polling, give the core away (``sched_yield``) at most once per this many seconds. A
#: yield with another job runnable on the core costs that job's whole time slice (yielding between
#: every poll made lockstep slower: docs/mavlink.md §8); a lockstep reply normally comes within
#: ~0.1 ms, so the first yield falls after it.
YIELD_EVERY_S = 0.0001
#: While busy-polling a shared-memory link, other links (sockets) are tried at most this often, s.
CHEAP_POLL_EVERY_S = 0.00005


@dataclass(frozen=True)
class LinkSpec:
    """A parsed link URL."""

    kind: str          # udpin, udpout, tcp, tcpin, shm, serial
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 57600

    @property
    def url(self) -> str:
        if self.kind == "serial":
            return f"{self.device},{self.baud}"
        if self.kind == "shm":
            return f"shm:{self.host}"
        return f"{self.kind}:{self.host}:{self.port}"


def parse_url(url: str) -> LinkSpec:
    """Parse a link URL (module docstring) or raise a UserError naming it."""
    s = str(url).strip()
    head, _, rest = s.partition(":")
    if head.lower() == "shm":
        if not _SHM_NAME.fullmatch(rest):
            raise UserError(f"link '{url}': expected shm:NAME with NAME of letters, digits, '.', '_' or '-' "
                            "(at most 64), e.g. shm:aero.")
        return LinkSpec("shm", rest)
    kind = {"udp": "udpin", "udpin": "udpin", "udpout": "udpout", "tcp": "tcp", "tcpin": "tcpin"}.get(head.lower())
    if kind is not None:
        host, sep, port = rest.rpartition(":")
        if not sep or not host:
            raise UserError(f"link '{url}': expected {head}:HOST:PORT, e.g. {head}:127.0.0.1:14550.")
        try:
            p = int(port)
        except ValueError:
            raise UserError(f"link '{url}': port '{port}' is not a number.") from None
        if not 0 <= p <= 65535:
            raise UserError(f"link '{url}': port {p} is outside 0-65535.")
        if p == 0 and kind not in ("udpin", "tcpin"):
            raise UserError(f"link '{url}': port 0 is only meaningful for a listening link.")
        return LinkSpec(kind, host, p)
    if s.startswith("/dev/") or s.upper().startswith("COM") or s.startswith("/"):
        dev, _, baud = s.partition(",")
        try:
            b = int(baud) if baud else 57600
        except ValueError:
            raise UserError(f"link '{url}': baud rate '{baud}' is not a number.") from None
        return LinkSpec("serial", device=dev, baud=b)
    raise UserError(f"link '{url}' is not a MAVLink URL (udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, "
                    "tcpin:HOST:PORT, shm:NAME or a serial device such as /dev/ttyUSB0,57600).")


_SHM_NAME = re.compile(r"[A-Za-z0-9._-]{1,64}")


# -- links: bytes in, bytes out ------------------------------------------------------------------
class UdpLink:
    """A UDP socket: listening (``udpin``) or sending to a fixed address (``udpout``)."""

    stream = False

    def __init__(self, spec: LinkSpec):
        self.spec = spec
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        try:
            if spec.kind == "udpin":
                # No SO_REUSEADDR: on Linux it would let a second vehicle bind the same UDP port
                # silently and steal the first one's datagrams.
                self.sock.bind((spec.host, spec.port))
                self.peer = None
            else:
                self.peer = socket.getaddrinfo(spec.host, spec.port, socket.AF_INET, socket.SOCK_DGRAM)[0][4]
        except (OSError, socket.gaierror) as exc:
            self.sock.close()
            raise UserError(f"link '{spec.url}': cannot open it ({exc.strerror or exc}).") from None
        self.sock.setblocking(False)
        self.listening = spec.kind == "udpin"
        self._early: list[tuple] = []     # datagrams :meth:`try_read` took ahead of :meth:`read`
        #: Set True to have :attr:`rx_ns` stamped (``time.monotonic_ns()``) as each datagram is
        #: taken from the socket: the lockstep phase trace (``twin.io.mavlink.stats``).
        self.stamp_rx = False
        self.rx_ns = 0

    @property
    def address(self) -> tuple[str, int]:
        """The local (host, port), e.g. to learn an ephemeral port a test asked for with port 0."""
        return self.sock.getsockname()

    def filenos(self) -> list[int]:
        return [self.sock.fileno()]

    def read(self, limit: int = MAX_READS_PER_CALL) -> list[tuple]:
        """Datagrams waiting, at most ``limit``, as ``(None, bytes)``.

        ``limit=1`` spares a caller that waits again anyway the failing system call of trying for
        a datagram that is almost never there (2 us on a VM with this era's speculation
        mitigations, on the critical path of every lockstep step); its next wait finds the rest.
        """
        if self._early:
            # What the busy-poll took, at once: draining the socket behind it would cost one more
            # (failing) system call on the critical path of every lockstep step; the next
            # :func:`wait` tries the socket again first thing.
            out, self._early = self._early, []
            return out
        out = []
        for _ in range(MAX_READS_PER_CALL):
            try:
                data, addr = self.sock.recvfrom(4096)
            except (BlockingIOError, InterruptedError):
                break
            except ConnectionRefusedError:
                continue   # an ICMP "port unreachable" for an earlier send: nobody listening yet
            except OSError as exc:
                if exc.errno in (errno.EAGAIN, errno.EWOULDBLOCK):
                    break
                raise
            if self.stamp_rx:
                self.rx_ns = time.monotonic_ns()
            if self.listening:
                self.peer = addr
            out.append((None, data))
            if len(out) >= limit:
                break
        return out

    def pending(self) -> bool:
        """A datagram the busy-poll took is waiting for :meth:`read`."""
        return bool(self._early)

    def try_read(self) -> bool:
        """Take one datagram if there is one, for the next :meth:`read`; True if one was taken.

        A busy-poll (:func:`wait`) that tries the socket itself, rather than asking ``select``
        whether it is readable and reading afterwards, saves one system call per message.
        """
        if len(self._early) >= MAX_READS_PER_CALL:
            return True
        try:
            data, addr = self.sock.recvfrom(4096)
        except (BlockingIOError, InterruptedError, ConnectionRefusedError):
            return False
        except OSError as exc:
            if exc.errno in (errno.EAGAIN, errno.EWOULDBLOCK):
                return False
            raise
        if self.stamp_rx:
            self.rx_ns = time.monotonic_ns()
        if self.listening:
            self.peer = addr
        self._early.append((None, data))
        return True

    def write(self, data: bytes) -> bool:
        if self.peer is None:
            return False
        try:
            self.sock.sendto(data, self.peer)
            return True
        except (BlockingIOError, ConnectionRefusedError, InterruptedError):
            return False
        except OSError as exc:
            if exc.errno in (errno.ENOBUFS, errno.EAGAIN, errno.ECONNREFUSED, errno.EHOSTUNREACH, errno.ENETUNREACH):
                return False
            raise

    def close(self) -> None:
        self.sock.close()


class TcpClientLink:
    """A TCP connection to a server (``tcp:``)."""

    stream = True

    def __init__(self, spec: LinkSpec, timeout_s: float = 5.0):
        self.spec = spec
        try:
            self.sock = socket.create_connection((spec.host, spec.port), timeout=timeout_s)
        except OSError as exc:
            raise UserError(f"link '{spec.url}': cannot connect ({exc.strerror or exc}).") from None
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.sock.setblocking(False)

    def filenos(self) -> list[int]:
        return [self.sock.fileno()] if self.sock.fileno() >= 0 else []

    def read(self, limit: int = MAX_READS_PER_CALL) -> list[tuple]:
        try:
            data = self.sock.recv(65536)
        except (BlockingIOError, InterruptedError):
            return []
        except OSError:
            return []
        return [(0, data)] if data else []

    def write(self, data: bytes) -> bool:
        try:
            self.sock.sendall(data)
            return True
        except (BlockingIOError, InterruptedError):
            return False
        except OSError:
            return False

    def close(self) -> None:
        self.sock.close()


class TcpServerLink:
    """A TCP listener (``tcpin:``); each accepted client gets every frame written."""

    stream = True

    def __init__(self, spec: LinkSpec):
        self.spec = spec
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self.sock.bind((spec.host, spec.port))
            self.sock.listen(4)
        except OSError as exc:
            self.sock.close()
            raise UserError(f"link '{spec.url}': cannot listen ({exc.strerror or exc}).") from None
        self.sock.setblocking(False)
        self.clients: list[socket.socket] = []

    @property
    def address(self) -> tuple[str, int]:
        return self.sock.getsockname()

    def filenos(self) -> list[int]:
        return [self.sock.fileno()] + [c.fileno() for c in self.clients]

    def read(self, limit: int = MAX_READS_PER_CALL) -> list[tuple]:
        try:
            while True:
                c, _ = self.sock.accept()
                c.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                c.setblocking(False)
                self.clients.append(c)
        except (BlockingIOError, InterruptedError):
            pass
        out = []
        for c in list(self.clients):
            try:
                data = c.recv(65536)
            except (BlockingIOError, InterruptedError):
                continue
            except OSError:
                data = b""
            if data:
                out.append((c.fileno(), data))   # each client is its own byte stream
            else:
                self.clients.remove(c)
                c.close()
        return out

    def write(self, data: bytes) -> bool:
        ok = False
        for c in list(self.clients):
            try:
                c.sendall(data)
                ok = True
            except (BlockingIOError, InterruptedError):
                pass
            except OSError:
                self.clients.remove(c)
                c.close()
        return ok

    def close(self) -> None:
        for c in self.clients:
            c.close()
        self.sock.close()


class SerialLink:
    """A serial port: through pyserial where it is installed, else (POSIX) the tty directly, raw mode."""

    stream = True

    def __init__(self, spec: LinkSpec):
        self.spec = spec
        self.port = None
        self.fd = None
        try:
            import serial  # pyserial, optional
        except ImportError:
            serial = None
        if serial is not None:
            try:
                self.port = serial.Serial(spec.device, spec.baud, timeout=0, write_timeout=0)
            except (serial.SerialException, OSError, ValueError) as exc:
                raise UserError(f"link '{spec.url}': cannot open the serial port ({exc}).") from None
            return
        if os.name != "posix":
            raise UserError(f"link '{spec.url}': serial links need pyserial here (pip install pyserial).")
        self._open_posix(spec)

    def _open_posix(self, spec: LinkSpec) -> None:
        import termios
        import tty
        speed = getattr(termios, f"B{spec.baud}", None)
        if speed is None:
            raise UserError(f"link '{spec.url}': {spec.baud} is not a baud rate this system knows.")
        try:
            self.fd = os.open(spec.device, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        except OSError as exc:
            raise UserError(f"link '{spec.url}': cannot open the serial port ({exc.strerror or exc}).") from None
        try:
            tty.setraw(self.fd)
            attrs = termios.tcgetattr(self.fd)
            attrs[4] = attrs[5] = speed
            termios.tcsetattr(self.fd, termios.TCSANOW, attrs)
        except termios.error as exc:
            os.close(self.fd)
            raise UserError(f"link '{spec.url}': cannot configure the serial port ({exc}).") from None

    def filenos(self) -> list[int]:
        return [self.port.fileno()] if self.port is not None else [self.fd]

    def read(self, limit: int = MAX_READS_PER_CALL) -> list[tuple]:
        if self.port is not None:
            data = self.port.read(4096)
        else:
            try:
                data = os.read(self.fd, 4096)
            except (BlockingIOError, InterruptedError):
                data = b""
            except OSError:
                data = b""          # the other end went away (a pty closed): nothing to read
        return [(0, data)] if data else []

    def write(self, data: bytes) -> bool:
        try:
            if self.port is not None:
                self.port.write(data)
            else:
                os.write(self.fd, data)
            return True
        except Exception:  # noqa: BLE001 - pyserial raises its own SerialTimeoutException; a full tty, OSError
            return False

    def close(self) -> None:
        if self.port is not None:
            self.port.close()
        elif self.fd is not None:
            os.close(self.fd)
            self.fd = None


def open_link(url: str, serve: bool = False):
    """Open the link a URL names; ``serve``: this side serves a ``shm:`` link (the vehicle)."""
    spec = parse_url(url)
    if spec.kind == "shm":
        from twin.io.mavlink.shm_link import ShmLink
        return ShmLink(spec, serve)
    if spec.kind in ("udpin", "udpout"):
        return UdpLink(spec)
    if spec.kind == "tcp":
        return TcpClientLink(spec)
    if spec.kind == "tcpin":
        return TcpServerLink(spec)
    return SerialLink(spec)


# -- channels: MAVLink over a link ---------------------------------------------------------------
@dataclass
class ChannelCounters:
    """Per-channel traffic."""

    sent: int = 0
    received: int = 0
    send_failed: int = 0


class Channel:
    """MAVLink over one link: parse, check signatures, pack with our ids, forward.

    Parameters
    ----------
    link : UdpLink, TcpClientLink, TcpServerLink or SerialLink
    name : str
        For messages and counters ("control", "gcs0", ...).
    sysid, compid : int
        Source ids of what this side sends.
    key : bytes, optional
        Signing key: outgoing frames are signed and incoming ones must be signed with it.
    link_id : int
        Signing link id of this channel.
    """

    def __init__(self, link, name: str, sysid: int, compid: int, key: bytes | None = None, link_id: int = 0,
                 skip_ids=()):
        self.link = link
        self.name = name
        self.skip_ids = tuple(skip_ids)
        self.parser = FrameParser(stream=False, skip_ids=skip_ids)  # datagrams; streams: one parser per source
        self._stream_parsers: dict = {}
        self.mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.key = key
        self.verifier = signing.Verifier(key) if key is not None else None
        if key is not None:
            signing.enable_outgoing(self.mav, key, link_id)
        self.counters = ChannelCounters()
        self.last_receive = None   # monotonic time of the last accepted frame

    @property
    def signed(self) -> bool:
        return self.key is not None

    def filenos(self) -> list[int]:
        return self.link.filenos()

    def receive(self, limit: int = MAX_READS_PER_CALL) -> list[Frame]:
        """Frames that arrived since the last call (non-blocking); unsigned ones dropped on a signed link.

        ``limit``: datagrams read at most (:meth:`UdpLink.read`); a stream link reads what is there.
        """
        out = []
        for source, chunk in self.link.read(limit):
            out += self._frames(source, chunk)
        return self._counted(out)

    def _frames(self, source, chunk) -> list[Frame]:
        """The frames of one read, those a signed link does not accept dropped."""
        parser = self.parser if source is None else self._stream_parser(source)
        verifier = self.verifier
        return [f for f in parser.feed(chunk) if verifier is None or verifier.accept(f)]

    def _counted(self, frames: list) -> list:
        if frames:
            self.counters.received += len(frames)
            self.last_receive = time.monotonic()
        return frames

    def receive_one(self, msgid: int, handler, fast=None) -> list[Frame]:
        """At most one datagram; if it is exactly one unsigned frame of ``msgid`` (:func:`frames.lone_payload`)
        and ``handler(payload, sysid, compid)`` returns True, it has been handled: nothing is returned.

        The lockstep sides' per-step read (the command, AERO_MEAS): the same checks and counters as
        :meth:`receive`, without a Frame or a message object. Anything else (another message, a
        signed link, what the handler declines) comes back as :meth:`receive` would return it.
        ``fast(datagram)``, if given, is tried first on an unsigned link
        (:mod:`twin.io.mavlink.step_codec`): True when it has handled the datagram, False to go on as
        above.
        """
        got = self.link.read(1)
        if not got:
            return []
        source, chunk = got[0]
        if source is None and self.verifier is None:
            handled = fast is not None and fast(chunk)
            if not handled:
                payload = lone_payload(chunk, msgid)
                handled = payload is not None and handler(payload, chunk[5], chunk[6])
            if handled:
                self.parser.counters.frames += 1
                self._counted([None])
                return []
        return self._counted(self._frames(source, chunk))

    def _stream_parser(self, source) -> FrameParser:
        p = self._stream_parsers.get(source)
        if p is None:
            p = self._stream_parsers[source] = FrameParser(stream=True, skip_ids=self.skip_ids)
            p.counters = self.parser.counters     # one set of counters per channel
        return p

    def pack(self, msg) -> bytes:
        """``msg`` packed with this channel's ids, next sequence number and signature."""
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) & 0xFF
        return buf

    def send(self, *msgs) -> bool:
        """Send messages, packed into one write (one datagram on UDP)."""
        if len(msgs) == 1:
            return self.write(self.pack(msgs[0]), 1)
        return self.write(b"".join([self.pack(m) for m in msgs]), len(msgs))

    def write(self, data: bytes, count: int = 1) -> bool:
        ok = self.link.write(data)
        if ok:
            self.counters.sent += count
        else:
            self.counters.send_failed += count
        return ok

    def forward(self, frame: Frame) -> bool:
        """Send a frame received elsewhere, unchanged (re-signed with our key on a signed link)."""
        raw = frame.raw
        if self.key is not None:
            raw = signing.sign_frame(raw, self.key, self.mav.signing.link_id, self.mav.signing.timestamp)
            self.mav.signing.timestamp += 1
            if raw is None:
                return False
        return self.write(raw)

    def close(self) -> None:
        self.link.close()


def open_channel(url: str, name: str, sysid: int, compid: int, key: bytes | None = None,
                 link_id: int = 0, skip_ids=(), serve: bool = False) -> Channel:
    """Open ``url`` and wrap it in a :class:`Channel` (``serve``: as :func:`open_link`)."""
    return Channel(open_link(url, serve), name, sysid, compid, key=key, link_id=link_id, skip_ids=skip_ids)


def _fds(channels) -> list[int]:
    if len(channels) == 1:
        return channels[0].filenos()
    return [fd for ch in channels for fd in ch.filenos()]


def _pending(ch) -> bool:
    """Something on ``ch`` a read would return without a system call (a busy-poll took a datagram,
    or a shared-memory ring holds a write)."""
    p = getattr(ch.link, "pending", None)
    return p is not None and p()


def _taken(channels) -> bool:
    """True if one of ``channels`` has something to read that costs no system call to find."""
    return any(_pending(ch) for ch in channels)


class SpinPolicy:
    """Whether a waiter busy-polls before it sleeps: whichever of the two has been answered sooner.

    Busy-polling pays when the peer runs on a core of its own: the reply is caught the moment it
    lands, with no scheduler wake-up (on loopback most of a round trip) and no context switch
    (on a VM that flushes branch predictors on every switch, the next microseconds of Python run
    cold). It costs when the cores are shared with other jobs or the peer sits on the same core:
    the spinner then keeps the core from the peer that computes the reply, and a sleeper woken by
    the datagram would have been answered sooner. Yielding the core while spinning is no way out
    on a loaded machine: the yield hands it to other jobs for whole time slices (measured 1.7 ms a
    ``sched_yield`` at load average 7 on 2 cores).

    So each wait either spins for at most ``window_s`` without yielding (then sleeps in ``select``)
    or sleeps at once, and the policy keeps a moving average of how long the waits of each kind
    took; it picks the kind with the shorter average, and every ``explore_every``-th wait tries the
    other one, so a machine that becomes quiet (or loaded) is noticed within a few hundred steps.
    Measured on a 2-core VM at load average 6-7: spinning always (with yields) 0.64-0.84x real time,
    sleeping always 0.99-1.40x (docs/performance.md §4.1).

    Parameters
    ----------
    window_s : float
        The longest spin, s (0: never spin).
    smoothing : float
        Weight of the newest wait in its kind's average.
    explore_every : int
        One wait in this many is of the kind not chosen.
    """

    __slots__ = ("window_s", "smoothing", "explore_every", "typical_s", "_count", "_spinning")

    def __init__(self, window_s: float, smoothing: float = 0.2, explore_every: int = 64):
        self.window_s = float(window_s)
        self.smoothing = float(smoothing)
        self.explore_every = int(explore_every)
        #: Moving average of the waits that spun (``True``) and of those that slept (``False``), s;
        #: None until one of that kind was seen.
        self.typical_s: dict = {True: None, False: None}
        self._count = 0
        self._spinning = True

    @property
    def spinning(self) -> bool:
        """Whether the waits spin now (the kind with the shorter average; spinning while unknown)."""
        spin, sleep = self.typical_s[True], self.typical_s[False]
        return self.window_s > 0.0 and (spin is None or sleep is None or spin <= sleep)

    def next_spin_s(self) -> float:
        """The spin of the next wait, s: the chosen kind's, or the other's on an exploring wait."""
        self._count += 1
        spin = self.spinning
        if self.window_s > 0.0 and self._count % self.explore_every == 0:
            spin = not spin
        self._spinning = spin
        return self.window_s if spin else 0.0

    def observe(self, waited_s: float) -> None:
        """Fold in how long the last wait took (one that got something), s."""
        kind = self._spinning
        old = self.typical_s[kind]
        if old is None:
            self.typical_s[kind] = waited_s
            return
        # An outlier (the peer's once-a-second housekeeping, a page fault) moves the average by at
        # most as much as a wait of twice the average: otherwise a single one, landing on the kind
        # chosen 63 times in 64, would hand the choice to the kind sampled once in 64.
        self.typical_s[kind] = old + self.smoothing * (min(waited_s, 2.0 * old) - old)


#: How often a lockstep wait on a shared-memory link tries the kind not chosen (:class:`SpinPolicy`):
#: there a trial sleep costs the peer a doorbell (a system call) and this side a wake-up, 50-80 us
#: on a 2-core VM; one in 256 still notices a change of load within ~30 ms at 8x real time.
SHM_EXPLORE_EVERY = 256


def lockstep_policy(channel) -> SpinPolicy:
    """The waiting policy of a lockstep side whose peer answers on ``channel``."""
    shm = getattr(channel.link, "cheap_poll", False)
    return SpinPolicy(LOCKSTEP_SPIN_S, explore_every=SHM_EXPLORE_EVERY if shm else 64)


def wait(channels, timeout: float, spin_s: float | SpinPolicy = 0.0, ready: list | None = None) -> bool:
    """Block until one of ``channels`` has something to read, or ``timeout`` seconds pass.

    For the first ``spin_s`` seconds the sockets are polled in a busy loop rather than slept on: a
    reply expected within tens of microseconds (lockstep) then costs no scheduler wake-up, which on
    loopback is most of a round trip. The spin is bounded by ``spin_s`` and yields the core every
    :data:`YIELD_EVERY_S`; after it the call sleeps in ``select`` for the rest of ``timeout``.
    ``spin_s`` may be a :class:`SpinPolicy`, which chooses whether to spin (then without yielding)
    and learns from the wait. Returns True if something may be readable; ``ready``, if given, is
    filled with the channels that may be (so that a caller reads those and not every link: each
    empty UDP socket tried costs a failing system call).
    """
    if _taken(channels):
        if ready is not None:
            ready.extend(ch for ch in channels if _pending(ch))
        return True
    if isinstance(spin_s, SpinPolicy):
        policy = spin_s
        start = time.monotonic()
        got = _wait(channels, timeout, policy.next_spin_s(), math.inf, ready)
        if got:
            policy.observe(time.monotonic() - start)
        return got
    return _wait(channels, timeout, spin_s, YIELD_EVERY_S, ready)


def _wait(channels, timeout: float, spin_s: float, yield_every_s: float, ready: list | None) -> bool:
    """:func:`wait` with a plain spin, yielding the core every ``yield_every_s`` while it spins."""
    fds = _fds(channels)
    now = time.monotonic()
    end = now + max(0.0, timeout)
    if not fds:
        if timeout > 0:
            time.sleep(timeout)
        return False
    try:
        if spin_s > 0.0:
            spin_end = min(end, now + spin_s)
            next_yield = now + yield_every_s
            readers = [getattr(ch.link, "try_read", None) for ch in channels]
            if None not in readers:
                # Links whose poll is a system call (UDP) are tried every turn unless a link
                # polled in memory (shared memory) is among them: then every CHEAP_POLL_EVERY_S,
                # so that a ground-station socket does not cost the control link a failing
                # system call (and the cold Python after it) every turn.
                cheap = [(ch, took) for ch, took in zip(channels, readers) if getattr(ch.link, "cheap_poll", False)]
                dear = [(ch, took) for ch, took in zip(channels, readers) if not getattr(ch.link, "cheap_poll", False)]
                if not cheap:
                    cheap, dear = dear, []
                elif len(cheap) == 1 and not dear and yield_every_s == math.inf:
                    # one shared-memory link alone (a lockstep side): its own tight loop
                    if cheap[0][0].link.spin(spin_end):
                        if ready is not None:
                            ready.append(cheap[0][0])
                        return True
                    cheap = []
                next_dear = now
                while True:
                    for ch, took in cheap:
                        if took():
                            if ready is not None:
                                ready.append(ch)
                            return True
                    t = time.monotonic()
                    if dear and t >= next_dear:
                        next_dear = t + CHEAP_POLL_EVERY_S
                        for ch, took in dear:
                            if took():
                                if ready is not None:
                                    ready.append(ch)
                                return True
                    if t >= spin_end:
                        break
                    if t >= next_yield:
                        os.sched_yield()    # a spinning process must not keep a shared core from its peer
                        next_yield = t + yield_every_s
            else:                               # a stream link: ask select
                while True:
                    if select.select(fds, [], [], 0.0)[0]:
                        break
                    if time.monotonic() >= spin_end:
                        break
        r = _sleep(channels, fds, max(0.0, end - time.monotonic()))
    except InterruptedError:
        if ready is not None:
            ready.extend(channels)
        return True
    if r and ready is not None:
        ready.extend(ch for ch in channels if _pending(ch) or not set(ch.filenos()).isdisjoint(r))
    return bool(r)


def _sleep(channels, fds, timeout: float) -> list:
    """``select`` on ``fds`` for at most ``timeout`` s, telling shared-memory links that this side
    sleeps (so their producer rings the doorbell); the readable fds, or a marker list when a ring
    already holds something."""
    sleepers = [ch.link for ch in channels if hasattr(ch.link, "prepare_sleep")]
    if not sleepers:
        return select.select(fds, [], [], timeout)[0]
    asleep = []
    for link in sleepers:
        if not link.prepare_sleep():
            for other in asleep:
                other.end_sleep(False)
            return [None]
        asleep.append(link)
    r = None
    try:
        r = select.select(fds, [], [], timeout)[0]
    finally:
        for link in asleep:      # interrupted (r None): empty the doorbell anyway
            link.end_sleep(r is None or not set(link.filenos()).isdisjoint(r))
    return r or ([None] if any(link.pending() for link in asleep) else [])


def wait_until(channels, deadline: float, spin_s: float = 0.0) -> bool:
    """Like :func:`wait` up to the monotonic time ``deadline``, spinning only in its last ``spin_s``.

    Sleeping in ``select`` overshoots by tens of microseconds or more; spinning the final stretch
    lets a periodic loop start its tick on time.
    """
    if _taken(channels):
        return True
    fds = _fds(channels)
    try:
        while True:
            now = time.monotonic()
            left = deadline - now
            if left <= 0.0:
                return bool(fds) and bool(select.select(fds, [], [], 0.0)[0])
            if left > spin_s:
                if _sleep(channels, fds, left - spin_s) if fds else time.sleep(left - spin_s):
                    return True
            else:
                if _taken(channels) or (fds and select.select(fds, [], [], 0.0)[0]):
                    return True
    except InterruptedError:
        return True
