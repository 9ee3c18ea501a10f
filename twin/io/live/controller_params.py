"""The parameters of the controller flying the vehicle, as the vehicle's Foxglove parameters, over MAVLink.

The controller (``aero-twin fly``: component 1/191, its learning rates, desired gains, PID or LQR
design, :mod:`twin.io.mavlink.tunables`) is another process; its parameters live in its own
:class:`~twin.io.mavlink.param_protocol.ParamServer`. :class:`ControllerParams` lets
``vehicle --foxglove`` serve them as a ground station would reach them: from a MAVLink identity of
its own (Foxglove's, 255/25), through the vehicle's router, with the parameter protocol:

- **learning the list**: when a controller's HEARTBEAT is first heard on the control link, a
  PARAM_REQUEST_LIST goes to its (system, component); its PARAM_VALUE answers (broadcast, so the
  vehicle's ground stations see them too) fill a cache, and missing indices are asked again by
  PARAM_REQUEST_READ every :data:`LIST_RETRY_S`, as ground stations do.
- **names**: ``controller/`` + the MAVLink name (``controller/ALPHA_P1``, :data:`PREFIX`). The
  vehicle's own names are MAVLink names of upper-case letters, digits and underscores (``VOLT_MAX``),
  so a name with a ``/`` can never be one of them, whatever either side adds later; and the prefix
  says in Foxglove's Parameters panel whose parameter it is.
- **setting**: a set from Foxglove becomes a PARAM_SET to the controller, whose own
  :meth:`ParamServer.apply` does the checks. The answer is the controller's: its PARAM_VALUE echo
  (the new value when accepted, the old one when refused, preceded by its STATUSTEXT ``refused ...``,
  whose reason Foxglove gets). No answer within :data:`SET_TIMEOUT_S` (the PARAM_SET is sent again
  every :data:`RESEND_S`) is a refusal saying so.
- **changes made elsewhere** (a ground station's PARAM_SET to the controller, passing the vehicle's
  router) arrive as the controller's PARAM_VALUE broadcast and are published to Foxglove at once.
  Values the controller changes by itself (the learning law's gains and estimates in force) are read
  again, one parameter per :data:`REFRESH_S`, only while a Foxglove client subscribes to them.
- **a silent controller** (no HEARTBEAT for the vehicle's HB_TIMEOUT, the time after which the
  vehicle itself takes it as gone) stops being offered: its parameters leave what the server lists,
  a set is refused ("no controller"), and a warning status says so. Foxglove's Parameters panel
  drops them at its next full refresh (the app asks for every parameter every 15 s). The next
  controller heard is learned afresh.

Everything but :meth:`ControllerParams.set` and :meth:`ControllerParams.subscribed` runs in the
vehicle's thread (its frame handlers and its ``between_ticks`` hooks); those two are called by the
Foxglove SDK's threads and hand their work to the vehicle's thread through the :class:`Mailbox`.
"""

from __future__ import annotations

import threading
from typing import Callable

from pymavlink.dialects.v20 import common as mavlink

from twin.io.live.mailbox import Mailbox, MailboxClosed
from twin.io.mavlink import protocol as P
from twin.io.mavlink.frames import Frame
from twin.io.mavlink.param_protocol import PARAM_TYPE, f32, param_name

#: Foxglove name of a controller parameter: this prefix + its MAVLink name.
PREFIX = "controller/"
#: A set the controller has not answered within this long is refused, s.
SET_TIMEOUT_S = 2.0
#: An unanswered PARAM_SET is sent again this often, s.
RESEND_S = 0.5
#: Indices still missing from the list are asked for again this often, s.
LIST_RETRY_S = 1.0
#: One subscribed parameter is read again this often while a client subscribes, s.
REFRESH_S = 0.05
#: An echo that differs from the value set, with no STATUSTEXT about it, is taken as the refusal
#: only this long after the set (an older PARAM_VALUE may still be on its way), s.
SETTLE_S = 0.5
#: The vehicle's thread looks at deadlines (staleness, retries, refresh) at most this often, s.
TICK_S = 0.01


class _PendingSet:
    """A set sent to the controller and not yet answered; ``done`` is set with ``ok`` and ``why``."""

    __slots__ = ("name", "want", "sent", "resend", "text", "ok", "why", "done")

    def __init__(self, name: str, want: float, now: float):
        self.name = name
        self.want = want
        self.sent = now
        self.resend = now + RESEND_S
        self.text: str | None = None      # the controller's STATUSTEXT about it
        self.ok = False
        self.why = ""
        self.done = threading.Event()

    def finish(self, ok: bool, why: str = "") -> None:
        self.ok, self.why = ok, why
        self.done.set()


class ControllerParams:
    """The parameters of the controller on the vehicle's control link (see the module docstring).

    Parameters
    ----------
    vehicle : twin.io.mavlink.vehicle.Vehicle
    mailbox : Mailbox
        Run by the vehicle's thread.
    own : (int, int)
        The (system, component) the requests come from.
    publish : callable
        ``publish({foxglove_name: value})``: values to Foxglove's subscribed clients.
    status : callable
        ``status(text, level)``: a status message to every Foxglove client.
    """

    prefix = PREFIX

    def __init__(self, vehicle, mailbox: Mailbox, own: tuple[int, int], publish: Callable, status: Callable):
        self.vehicle = vehicle
        self.mailbox = mailbox
        self.own = own
        self.publish = publish
        self.status = status
        self.clock = vehicle.clock
        self._mav = mavlink.MAVLink(None, srcSystem=own[0], srcComponent=own[1])
        #: (system, component) of the controller served, or None.
        self.controller: tuple[int, int] | None = None
        self._forget()
        self._subscribed: list[str] = []     # MAVLink names Foxglove clients subscribe to
        self._refresh_i = 0
        self._next_tick = 0.0

    def _forget(self) -> None:
        self._heard = 0.0
        self._count: int | None = None
        self._names: dict[int, str] = {}        # param_index -> name
        self._values: dict[str, float] = {}
        self._complete = False
        self._next_list = 0.0
        self._next_refresh = 0.0
        self._pending: dict[str, _PendingSet] = {}

    # -- MAVLink out -------------------------------------------------------------------------------
    def _send(self, msg) -> None:
        """``msg`` from :attr:`own`, out where the vehicle's router sends a frame for its target."""
        raw = bytes(msg.pack(self._mav))
        self._mav.seq = (self._mav.seq + 1) & 0xFF
        frame = Frame(raw=raw, msg=msg, msgid=msg.get_msgId(), sysid=self.own[0], compid=self.own[1], seq=0,
                      signed=False, version=2)
        for ch in self.vehicle.router.destinations(None, frame):
            ch.forward(frame)

    def _ask_list(self, now: float) -> None:
        self._next_list = now + LIST_RETRY_S
        if self._count is None:
            self._send(mavlink.MAVLink_param_request_list_message(*self.controller))
            return
        for i in range(self._count):          # only what is missing, by index
            if i not in self._names:
                self._send(mavlink.MAVLink_param_request_read_message(*self.controller, b"", i))

    # -- MAVLink in (the vehicle's frame handlers) -------------------------------------------------
    def on_heartbeat(self, ch, frame: Frame) -> None:
        """A HEARTBEAT: the controller on the control link is alive (or a new one has come)."""
        if ch is not self.vehicle.control:
            return
        who = (frame.sysid, frame.compid)
        if who == P.VEHICLE_ID:
            return
        now = self.clock()
        if self.controller is None:
            self.controller = who
            self._heard = now
            self._ask_list(now)
        elif who == self.controller:
            self._heard = now

    def on_param_value(self, ch, frame: Frame) -> None:
        """A PARAM_VALUE of the controller's: into the cache, to Foxglove, the answer to a set."""
        if (frame.sysid, frame.compid) != self.controller:
            return
        msg = frame.msg
        name, value = param_name(msg.param_id), float(msg.param_value)
        count, index = int(msg.param_count), int(msg.param_index)
        if self._count is not None and (count != self._count or self._names.get(index, name) != name):
            # another table behind the same ids (a new fly, another controller): learn it afresh
            pending, controller = self._pending, self.controller
            self._forget()
            self.controller, self._pending, self._heard = controller, pending, self.clock()
        self._count = count
        if 0 <= index < count:
            self._names[index] = name
        old = self._values.get(name)
        self._values[name] = value
        if not self._complete and len(self._names) >= count:
            self._complete = True
            self.status(f"controller {self.controller[0]}/{self.controller[1]}: {count} parameters, "
                        f"as {PREFIX}NAME", "info")
            self.vehicle.log("info", f"Foxglove: the controller's {count} parameters served as {PREFIX}NAME")
        if old != value:
            self.publish({PREFIX + name: value})
        pending = self._pending.get(name)
        if pending is not None:
            self._answer(pending, value)

    def on_statustext(self, ch, frame: Frame) -> None:
        """The controller's STATUSTEXT: what its parameter server said about a set (the reason of a refusal)."""
        if (frame.sysid, frame.compid) != self.controller or not self._pending:
            return
        text = P.text_of(frame.msg)
        for name, pending in self._pending.items():
            if text.startswith((f"refused {name}", f"{name} = ", f"no parameter {name}")):
                pending.text = text

    def _answer(self, pending: _PendingSet, value: float) -> None:
        """The echo of a pending set: the controller's STATUSTEXT (sent just before it) says which it
        was; without one, the value set coming back means accepted."""
        text = pending.text
        if text is not None and not text.startswith(f"{pending.name} = "):
            reason = text.removeprefix("refused ")
            self._close(pending, False, PREFIX + reason if reason.startswith(pending.name) else
                        f"{PREFIX}{pending.name}: the controller said '{reason}'")
        elif text is not None or value == pending.want:
            self._close(pending, True)
        elif self.clock() - pending.sent > SETTLE_S:
            self._close(pending, False, f"{PREFIX}{pending.name}: the controller kept {value:g}")

    def _close(self, pending: _PendingSet, ok: bool, why: str = "") -> None:
        self._pending.pop(pending.name, None)
        pending.finish(ok, why)

    # -- the vehicle's thread, between ticks ---------------------------------------------------------
    def tick(self) -> None:
        """Deadlines: a silent controller, sets to resend or give up, the list, the refresh."""
        if self.controller is None:
            return
        now = self.clock()
        if now < self._next_tick:
            return
        self._next_tick = now + TICK_S
        timeout = self.vehicle.heartbeat.timeout_s
        if now - self._heard > timeout:
            self._drop(f"controller {self.controller[0]}/{self.controller[1]} silent for {timeout:g} s: "
                       "its parameters are no longer offered")
            return
        for pending in list(self._pending.values()):
            if now - pending.sent > SET_TIMEOUT_S:
                self._close(pending, False, f"{PREFIX}{pending.name} not set: the controller "
                                            f"{self.controller[0]}/{self.controller[1]} did not answer within "
                                            f"{SET_TIMEOUT_S:g} s")
            elif now >= pending.resend:
                pending.resend = now + RESEND_S
                self._send(self._set_message(pending.name, pending.want))
        if not self._complete:
            if now >= self._next_list:
                self._ask_list(now)
        elif self._subscribed and now >= self._next_refresh:
            self._next_refresh = now + REFRESH_S
            self._refresh_i = (self._refresh_i + 1) % len(self._subscribed)
            name = self._subscribed[self._refresh_i]
            self._send(mavlink.MAVLink_param_request_read_message(*self.controller, name.encode("ascii"), -1))

    def _drop(self, why: str) -> None:
        for pending in list(self._pending.values()):
            self._close(pending, False, f"{PREFIX}{pending.name} not set: {why}")
        self.controller = None
        self._forget()
        self.status(why, "warning")
        self.vehicle.log("warning", f"Foxglove: {why}")

    def close(self, why: str = "the vehicle has stopped") -> None:
        """Answer every set still waiting (the vehicle's thread has ended)."""
        for pending in list(self._pending.values()):
            self._close(pending, False, f"{PREFIX}{pending.name} not set: {why}")

    # -- asked by ParamBridge, in the vehicle's thread ---------------------------------------------
    def values(self) -> dict[str, float]:
        """``{foxglove_name: value}`` of the controller's parameters learned so far, in its order."""
        order = [self._names[i] for i in sorted(self._names)]
        return {PREFIX + n: self._values[n] for n in order if n in self._values}

    def _set_message(self, name: str, value: float):
        return mavlink.MAVLink_param_set_message(*self.controller, name.encode("ascii"), value, PARAM_TYPE)

    def _begin_set(self, fox_name: str, value: float) -> _PendingSet:
        name = fox_name.removeprefix(PREFIX)
        pending = _PendingSet(name, f32(value), self.clock())
        if self.controller is None:
            pending.finish(False, f"{fox_name} not set: no controller is connected to the vehicle")
            return pending
        if name not in self._values:
            pending.finish(False, f"no parameter {fox_name}")
            return pending
        older = self._pending.get(name)
        if older is not None:
            self._close(older, False, f"{fox_name}: replaced by a newer set")
        self._pending[name] = pending
        self._send(self._set_message(name, value))
        return pending

    def _subscribe(self, fox_names, on: bool) -> None:
        names = {n.removeprefix(PREFIX) for n in fox_names if n.startswith(PREFIX)}
        now = set(self._subscribed)
        self._subscribed = sorted(now | names if on else now - names)

    # -- asked by the Foxglove SDK's threads ---------------------------------------------------------
    def set(self, fox_name: str, value: float) -> tuple[bool, str]:
        """Set ``fox_name`` on the controller and wait for its answer: ``(accepted, why not)``.

        Blocks the calling (SDK) thread up to :data:`SET_TIMEOUT_S` and a little more; never the vehicle.
        """
        try:
            pending = self.mailbox.call(lambda: self._begin_set(fox_name, float(value)))
        except MailboxClosed as exc:
            return False, f"{fox_name} not set: {exc}"
        if not pending.done.wait(SET_TIMEOUT_S + 1.0):
            return False, f"{fox_name} not set: the vehicle did not carry the answer over"
        return pending.ok, pending.why

    def subscribed(self, fox_names, on: bool) -> None:
        """Foxglove clients (un)subscribe to these names: the controller's among them are refreshed.

        Posted, not waited for: the SDK calls this holding a lock that the vehicle's thread needs to
        publish parameter values, so waiting here stalled the vehicle (and lost the subscription) for
        the mailbox's 2-s timeout whenever the controller's values were being published."""
        if any(n.startswith(PREFIX) for n in fox_names):
            names = list(fox_names)
            self.mailbox.post(lambda: self._subscribe(names, on))
