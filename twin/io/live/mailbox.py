"""Requests from the Foxglove server's threads, carried out in the thread that owns the state.

The Foxglove SDK calls parameter and service handlers on its own threads, while the vehicle (or a
run's loop) changes its parameters, arms and resets only in its own thread, between control steps,
where the MAVLink handlers run too. A :class:`Mailbox` joins the two: :meth:`Mailbox.call` (an SDK
thread) queues a function and waits for its result, :meth:`Mailbox.post` queues one without waiting;
:meth:`Mailbox.run_pending` (the owner, once a tick) runs what waits. So a change from Foxglove and one
from MAVLink never interleave, and both go through the same code.
"""

from __future__ import annotations

import collections
import threading
from typing import Callable

#: How long an SDK thread waits for the owner to carry out a request, s (a realtime vehicle answers
#: within a control period, a lockstep one within its 50-ms poll).
CALL_TIMEOUT_S = 2.0


class MailboxClosed(RuntimeError):
    """The owner no longer carries out requests (the run has ended, the vehicle has stopped)."""


class _Request:
    __slots__ = ("fn", "posted", "done", "value", "error", "cancelled", "lock")

    def __init__(self, fn, posted: bool = False):
        self.fn = fn
        self.posted = posted        # nobody waits for it: its exception is the owner's to raise
        self.done = threading.Event()
        self.value = None
        self.error: BaseException | None = None
        self.cancelled = False
        self.lock = threading.Lock()


class Mailbox:
    """A queue of calls from other threads, run by the owner's thread."""

    def __init__(self):
        self._queue: collections.deque = collections.deque()
        self._closed: str | None = None

    def call(self, fn: Callable, timeout_s: float = CALL_TIMEOUT_S):
        """Run ``fn()`` in the owner's thread and return its result (or raise its exception).

        Raises
        ------
        MailboxClosed
            The owner has stopped, or did not take the request within ``timeout_s`` (it is then
            cancelled: it will not run later).
        """
        if self._closed is not None:
            raise MailboxClosed(self._closed)
        req = _Request(fn)
        self._queue.append(req)
        if not req.done.wait(timeout_s):
            with req.lock:
                if not req.done.is_set():
                    req.cancelled = True
                    raise MailboxClosed(f"no answer within {timeout_s:g} s (is the loop running?)")
        if req.error is not None:
            raise req.error
        return req.value

    def post(self, fn: Callable) -> None:
        """Queue ``fn()`` for the owner's thread without waiting for it (nothing to answer).

        For an SDK callback that must not block: the SDK may hold a lock of its own while it calls
        one (a parameter subscription does), which the owner needs to publish, so waiting for the
        owner there stalls both until :meth:`call`'s timeout. Requests still run in order, so a later
        :meth:`call` from the same client sees ``fn`` done. After :meth:`close` it is dropped.
        Nobody is there to be handed an exception of ``fn``'s, so it is raised in the owner's thread
        by :meth:`run_pending` (an internal fault, not lost).
        """
        if self._closed is None:
            self._queue.append(_Request(fn, posted=True))

    def run_pending(self) -> int:
        """Carry out every waiting request (the owner's thread); returns how many ran.

        Raises
        ------
        Exception
            What a posted request raised (a called one's exception goes to its caller instead).
        """
        n = 0
        while self._queue:
            req = self._queue.popleft()
            if req.posted:
                req.fn()
                n += 1
                continue
            with req.lock:
                if req.cancelled:
                    continue
                try:
                    req.value = req.fn()
                except Exception as exc:   # handed to the caller's thread
                    req.error = exc
                finally:
                    req.done.set()
            n += 1
        return n

    def close(self, reason: str) -> None:
        """Refuse new requests with ``reason``, and answer the waiting ones with it."""
        self._closed = reason
        while self._queue:
            req = self._queue.popleft()
            with req.lock:
                if not req.cancelled:
                    req.error = MailboxClosed(reason)
                    req.done.set()
