"""``shm:NAME``: a MAVLink link through shared memory, for a controller and a vehicle on one host.

A lockstep step over UDP costs four system calls (two ``sendto``, two ``recvfrom``) and, when a
side sleeps, a scheduler wake-up; on a VM with this era's speculation mitigations each system call
also leaves the Python that follows it running cold (docs/performance.md §4.1). This link carries
the same bytes, MAVLink 2 frames packed and parsed by :class:`~twin.io.mavlink.channel.Channel`
exactly as on UDP (signing, routing, ``--record`` and the frame counters are unchanged), through
two single-producer single-consumer rings in a file in ``/dev/shm``. A side that has a core to
itself busy-polls its ring and sees the peer's frame within a few hundred nanoseconds, with no
system call at all; a side that sleeps (:class:`~twin.io.mavlink.waits.SpinPolicy` chose it, or
there is nothing to do) is woken by a one-byte *doorbell*, a FIFO next to the segment, which the
producer rings only when the consumer said it is asleep.

Roles: the vehicle *serves* ``shm:NAME`` (``aero-twin vehicle --listen shm:NAME``): it creates the
segment and the doorbells (the segment made whole under a name of its own, then linked into place,
so a controller that sees its name finds it complete), removes them when it stops, and refuses a
name another live process serves. One controller at a time *attaches* (``aero-twin fly --connect shm:NAME``); a second one is
refused while the first lives. A ground station watching the vehicle is on a link of its own (UDP,
TCP, serial) and sees the standard messages it always did.

The segment (all integers little-endian)::

    0     magic b"AEROSHM1", u32 version, u32 slots, u32 slot size
    64    u64 server pid      128   u64 client pid
    192   ring 0, client -> server: u64 head (written by the client) at 192, u64 tail (the server) at
          256, u32 the server sleeps at 320
    384   ring 1, server -> client: head 384, tail 448, the client sleeps 512
    4096  ring 0's slots, then ring 1's: each slot u32 length and the bytes of one write

Each field shared by the two sides sits in a cache line of its own. Memory order: a producer stores
the slot, then the head (x86-64 keeps stores in order, and a consumer that loads the head first
and the slot after sees the slot complete; elsewhere a slot read while it is written fails its
MAVLink checksum and is dropped, which lockstep's resend covers). Going to sleep is a store
(the flag) followed by a load (the head) on one side and the reverse on the other, the one pair
x86 may reorder: a full fence (an uncontended lock, a locked instruction) sits between them on
both sides, so the doorbell is never missed on x86-64.
"""

from __future__ import annotations

import errno
import mmap
import os
import stat
import struct
import tempfile
import threading
import time

from twin.core.errors import UserError

MAGIC = b"AEROSHM1"
VERSION = 1
#: Writes each ring holds before a producer's write fails (as a full socket buffer drops a datagram).
SLOTS = 256
#: Bytes of one slot: a length and one write (a datagram's worth: the vehicle's heartbeat, status and
#: timing messages go as one write of a few hundred bytes; the longest is well under this).
SLOT_SIZE = 2048
_DATA = 4096
_SIZE = _DATA + 2 * SLOTS * SLOT_SIZE
_SERVER_PID, _CLIENT_PID = 64, 128
#: (head, tail, consumer asleep) offsets of ring 0 (client -> server) and ring 1 (server -> client).
_RINGS = ((192, 256, 320), (384, 448, 512))
_HEADER = struct.Struct("<8sIII")
_U64 = struct.Struct("<Q")
_U32 = struct.Struct("<I")
_LEN = struct.Struct("<I")


def _directory() -> str:
    """Where segments live: /dev/shm (memory) where it exists, else the temporary directory."""
    return "/dev/shm" if os.path.isdir("/dev/shm") else tempfile.gettempdir()


def segment_path(name: str) -> str:
    """The file of ``shm:NAME``."""
    return os.path.join(_directory(), f"aero-twin-{name}.mavlink")


def wait_served(name: str, timeout_s: float, alive=lambda: True) -> bool:
    """Wait until a vehicle serves ``shm:NAME`` (its segment exists): True, or False after
    ``timeout_s`` or as soon as ``alive()`` says the process expected to create it has ended."""
    path = segment_path(name)
    deadline = time.monotonic() + timeout_s
    while not os.path.exists(path):
        if not alive() or time.monotonic() > deadline:
            return False
        time.sleep(0.01)
    return True


def _alive(pid: int) -> bool:
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


_fence_lock = threading.Lock()


def fence() -> None:
    """A full memory barrier on x86-64 (an uncontended lock: a locked instruction each way)."""
    _fence_lock.acquire()
    _fence_lock.release()


class ShmLink:
    """One end of ``shm:NAME`` (module docstring); the link interface of :mod:`twin.io.mavlink.transports`.

    Parameters
    ----------
    spec : LinkSpec
        ``kind == "shm"``, ``host`` the name.
    serve : bool
        True on the vehicle (creates the segment), False on the controller (attaches to it).
    """

    stream = False
    #: Polling it costs no system call (:func:`twin.io.mavlink.waits.wait` polls it every turn of a spin).
    cheap_poll = True
    #: Only a controller attaches, one at a time: the vehicle sends no ground-station telemetry
    #: (ATTITUDE, ACTUATOR_OUTPUT_STATUS) on it, which a controller would only skip.
    controller_only = True

    def __init__(self, spec, serve: bool):
        self.spec = spec
        self.serving = serve
        self.name = spec.host
        self.path = segment_path(self.name)
        self._fds: list[int] = []
        self.stamp_rx = False
        self.rx_ns = 0
        self.mm = None
        try:
            if serve:
                self._create()
            else:
                self._attach()
        except BaseException:
            self._close_fds()
            if self.mm is not None:
                self.mm.close()
                self.mm = None
            raise
        # ring indices: what this side reads (rx) and writes (tx)
        rx, tx = (_RINGS[0], _RINGS[1]) if serve else (_RINGS[1], _RINGS[0])
        self._rx_head, self._rx_tail, self._rx_sleep = rx
        self._tx_head, self._tx_tail, self._tx_sleep = tx
        self._rx_base = _DATA + (0 if serve else SLOTS * SLOT_SIZE)
        self._tx_base = _DATA + (SLOTS * SLOT_SIZE if serve else 0)
        self._tail = _U64.unpack_from(self.mm, self._rx_tail)[0]
        self._head = _U64.unpack_from(self.mm, self._tx_head)[0]
        self._peer_tail = _U64.unpack_from(self.mm, self._tx_tail)[0]    # the consumer's, as last read
        if not serve:
            # Skip what the vehicle wrote while no controller was attached (as a datagram sent to
            # nobody is lost), then say who is attached.
            self._tail = _U64.unpack_from(self.mm, self._rx_head)[0]
            _U64.pack_into(self.mm, self._rx_tail, self._tail)
            _U64.pack_into(self.mm, _CLIENT_PID, os.getpid())

    # -- set-up ---------------------------------------------------------------------------------------
    def _doorbells(self) -> tuple[str, str]:
        return self.path + ".to-server", self.path + ".to-client"

    def _create(self) -> None:
        if os.path.exists(self.path):
            pid = self._read_pid(_SERVER_PID)
            if pid is not None and pid != os.getpid() and _alive(pid):
                raise UserError(f"link '{self.spec.url}': process {pid} already serves it "
                                f"({self.path}); stop it or pick another name.")
            self._unlink()
        for bell in self._doorbells():
            try:
                os.unlink(bell)
            except FileNotFoundError:
                pass
            try:
                os.mkfifo(bell, 0o600)
            except OSError as exc:
                raise UserError(f"link '{self.spec.url}': cannot create {bell} ({exc.strerror}).") from None
        # Made whole under a name of its own, then linked into place: a controller that sees the
        # segment's name (wait_served) finds its header and the server's pid already written.
        part = f"{self.path}.{os.getpid()}.part"
        try:
            try:
                os.unlink(part)
            except FileNotFoundError:
                pass
            fd = os.open(part, os.O_RDWR | os.O_CREAT | os.O_EXCL, 0o600)
            try:
                os.ftruncate(fd, _SIZE)
                self.mm = mmap.mmap(fd, _SIZE)
            finally:
                os.close(fd)
            _HEADER.pack_into(self.mm, 0, MAGIC, VERSION, SLOTS, SLOT_SIZE)
            _U64.pack_into(self.mm, _SERVER_PID, os.getpid())
            os.link(part, self.path)           # fails if another vehicle created it meanwhile
        except FileExistsError:
            raise UserError(f"link '{self.spec.url}': another process created {self.path} just now; "
                            "pick another name.") from None
        except OSError as exc:
            raise UserError(f"link '{self.spec.url}': cannot create {self.path} ({exc.strerror}).") from None
        finally:
            try:
                os.unlink(part)
            except FileNotFoundError:
                pass
        self._open_doorbells(own=0)

    def _read_pid(self, offset: int) -> int | None:
        try:
            with open(self.path, "rb") as f:
                head = f.read(offset + 8)
        except OSError:
            return None
        if len(head) < offset + 8 or head[:8] != MAGIC:
            return None
        return _U64.unpack_from(head, offset)[0]

    def _attach(self) -> None:
        url = self.spec.url
        try:
            fd = os.open(self.path, os.O_RDWR)
        except FileNotFoundError:
            raise UserError(f"link '{url}': no vehicle serves it ({self.path} does not exist; start "
                            f"'aero-twin vehicle --listen {url}' first).") from None
        except OSError as exc:
            raise UserError(f"link '{url}': cannot open {self.path} ({exc.strerror}).") from None
        try:
            if os.fstat(fd).st_size < _SIZE:
                raise UserError(f"link '{url}': {self.path} is not an aero-twin shared-memory link.")
            self.mm = mmap.mmap(fd, _SIZE)
        finally:
            os.close(fd)
        magic, version, slots, size = _HEADER.unpack_from(self.mm, 0)
        if magic != MAGIC or version != VERSION or slots != SLOTS or size != SLOT_SIZE:
            raise UserError(f"link '{url}': {self.path} is not an aero-twin shared-memory link of this version.")
        server = _U64.unpack_from(self.mm, _SERVER_PID)[0]
        if not _alive(server):
            raise UserError(f"link '{url}': the vehicle that served it (process {server}) has stopped.")
        client = _U64.unpack_from(self.mm, _CLIENT_PID)[0]
        if client != os.getpid() and _alive(client):
            raise UserError(f"link '{url}': process {client} is already attached as the controller; "
                            "one controller at a time.")
        self._open_doorbells(own=1)

    def _open_doorbells(self, own: int) -> None:
        bells = self._doorbells()
        for bell in bells:
            if not stat.S_ISFIFO(os.stat(bell).st_mode):
                raise UserError(f"link '{self.spec.url}': {bell} is not a FIFO.")
        # O_RDWR: a FIFO opened so never blocks on open and never reads as end-of-file (Linux).
        self._bell_in = os.open(bells[own], os.O_RDWR | os.O_NONBLOCK)
        self._fds.append(self._bell_in)
        self._bell_out = os.open(bells[1 - own], os.O_RDWR | os.O_NONBLOCK)
        self._fds.append(self._bell_out)

    @property
    def address(self) -> str:
        return self.path

    # -- the link interface ---------------------------------------------------------------------------
    def filenos(self) -> list[int]:
        """What a sleeper selects on: this side's doorbell."""
        return [self._bell_in]

    def pending(self) -> bool:
        """Something is waiting in the ring (one load of shared memory; no system call)."""
        return _U64.unpack_from(self.mm, self._rx_head)[0] != self._tail

    #: :func:`~twin.io.mavlink.waits.wait`'s busy-poll: whether a write is waiting (nothing is taken:
    #: unlike a socket's, looking costs no system call, so :meth:`read` takes it afterwards).
    try_read = pending

    def spin(self, until: float) -> bool:
        """Busy-poll the ring until something is in it (True) or the monotonic time ``until`` (False).

        The loop a lockstep side waits in when this is its only link (:func:`~twin.io.mavlink.waits.wait`):
        32 looks at the head between two looks at the clock.
        """
        unpack, mm, head, tail, clock = _U64.unpack_from, self.mm, self._rx_head, self._tail, time.monotonic
        while True:
            for _ in range(32):
                if unpack(mm, head)[0] != tail:
                    return True
            if clock() >= until:
                return False

    def read(self, limit: int = 256) -> list[tuple]:
        """Writes waiting, at most ``limit``, as ``(None, bytes)``, oldest first."""
        mm = self.mm
        head = _U64.unpack_from(mm, self._rx_head)[0]
        tail = self._tail
        if head == tail:
            return []
        out = []
        base = self._rx_base
        while tail != head and len(out) < limit:
            off = base + (tail % SLOTS) * SLOT_SIZE
            n = _LEN.unpack_from(mm, off)[0]
            if n <= SLOT_SIZE - 4:
                out.append((None, mm[off + 4:off + 4 + n]))
            tail += 1
        self._tail = tail
        _U64.pack_into(mm, self._rx_tail, tail)
        if self.stamp_rx:
            self.rx_ns = time.monotonic_ns()
        return out

    def write(self, data: bytes) -> bool:
        """Put one write in the peer's ring; False if it is full (the peer is not reading) or too long."""
        mm = self.mm
        n = len(data)
        head = self._head
        if n > SLOT_SIZE - 4:
            return False
        if head - self._peer_tail >= SLOTS:
            # full as last seen: look again (the consumer's line, written on the other core: read
            # only when needed, not on every write)
            self._peer_tail = _U64.unpack_from(mm, self._tx_tail)[0]
            if head - self._peer_tail >= SLOTS:
                return False
        off = self._tx_base + (head % SLOTS) * SLOT_SIZE
        _LEN.pack_into(mm, off, n)
        mm[off + 4:off + 4 + n] = data
        head += 1
        self._head = head
        _U64.pack_into(mm, self._tx_head, head)        # the slot first, then the head
        if _U32.unpack_from(mm, self._tx_sleep)[0]:
            self._ring()
        else:
            fence()
            if _U32.unpack_from(mm, self._tx_sleep)[0]:
                self._ring()
        return True

    def _ring(self) -> None:
        try:
            os.write(self._bell_out, b"\1")
        except BlockingIOError:
            pass            # the FIFO is full of rings already: the sleeper will wake
        except OSError as exc:
            if exc.errno not in (errno.EAGAIN, errno.EPIPE):
                raise

    # -- sleeping -------------------------------------------------------------------------------------
    def prepare_sleep(self) -> bool:
        """Say this side sleeps; False (and not asleep) if something came meanwhile."""
        _U32.pack_into(self.mm, self._rx_sleep, 1)
        fence()
        if self.pending():
            _U32.pack_into(self.mm, self._rx_sleep, 0)
            return False
        return True

    def end_sleep(self, rung: bool) -> None:
        """Awake again; ``rung``: the doorbell was readable, so empty it."""
        _U32.pack_into(self.mm, self._rx_sleep, 0)
        if rung:
            try:
                while os.read(self._bell_in, 4096):
                    pass
            except BlockingIOError:
                pass

    # -- closing --------------------------------------------------------------------------------------
    def _close_fds(self) -> None:
        for fd in self._fds:
            try:
                os.close(fd)
            except OSError:
                pass
        self._fds = []

    def _unlink(self) -> None:
        for p in (self.path, *self._doorbells()):
            try:
                os.unlink(p)
            except FileNotFoundError:
                pass

    def close(self) -> None:
        if self.mm is not None:
            if self.serving:
                _U64.pack_into(self.mm, _SERVER_PID, 0)
            elif _U64.unpack_from(self.mm, _CLIENT_PID)[0] == os.getpid():
                _U64.pack_into(self.mm, _CLIENT_PID, 0)
            self.mm.close()
            self.mm = None
        self._close_fds()
        if self.serving:
            self._unlink()
