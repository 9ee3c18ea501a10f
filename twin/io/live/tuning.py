"""MAVLink parameters as Foxglove parameters: one table, one set of checks, both links told.

:class:`ParamBridge` is the Foxglove server's listener for parameters. It serves the
:class:`~twin.io.mavlink.param_protocol.ParamTable` behind a :class:`~twin.io.mavlink.param_protocol.ParamServer` (the
vehicle's, or ``fly``'s controller's) under the same names (``VOLT_MAX``, ``ALPHA_P1``, ...). A set
from Foxglove's Parameters panel is carried out in the owner's thread (:class:`Mailbox`) by
:meth:`ParamServer.apply`, the very function a MAVLink PARAM_SET goes through: the same range,
finiteness and whole-number checks and setters' refusals, the same STATUSTEXT, and PARAM_VALUE
echoed on every MAVLink link. Foxglove gets back the value in force (the old one when refused) and a
warning status with the reason. A change made over MAVLink reaches Foxglove clients within
:data:`POLL_S` (:meth:`ParamBridge.poll_changes`, called by the owner).

Values are float64 in Foxglove and float32 in force (what MAVLink carries): a value set from
Foxglove reads back rounded to float32, exactly as over MAVLink.
"""

from __future__ import annotations

import math
import time

from twin.io.live.mailbox import Mailbox, MailboxClosed

#: How often the owner looks for parameters changed elsewhere (MAVLink), s.
POLL_S = 0.1


def _listener_base():
    from foxglove.websocket import ServerListener
    return ServerListener


class ParamBridge(_listener_base()):
    """Foxglove's parameter requests on a :class:`~twin.io.mavlink.param_protocol.ParamServer`.

    Parameters
    ----------
    server : twin.io.mavlink.param_protocol.ParamServer
    mailbox : Mailbox
        Run by the owner of ``server`` (the vehicle's thread, the loop's thread).
    """

    def __init__(self, server, mailbox: Mailbox):
        from twin.io.mavlink.param_protocol import ParamTable
        self.params = None
        self.table = ParamTable([])
        self.mailbox = mailbox
        self.live = None            # the LiveServer, for status and published values (set by its owner)
        self.refusals: list[str] = []
        self._known: dict = {}
        self._next_poll = 0.0
        if server is not None:
            self.bind(server)

    def bind(self, server) -> None:
        """Serve ``server``'s table from now on (``fly`` binds its controller's once the link is up).
        Clients that asked before got no parameters; the values are published on binding."""
        self.params = server
        self.table = server.table
        self._known = self.table.values()
        if self.live is not None and len(self.table):
            self.live.publish_parameters([self._parameter(n, v) for n, v in self._known.items()])

    # -- called by the owner -----------------------------------------------------------------------
    def poll_changes(self) -> None:
        """Publish to Foxglove the parameters whose value changed since the last look (at most every
        :data:`POLL_S`; the owner's thread)."""
        now = time.monotonic()
        if now < self._next_poll:
            return
        self._next_poll = now + POLL_S
        values = self.table.values()
        changed = [n for n, v in values.items() if self._known.get(n) != v]
        self._known = values
        if changed and self.live is not None:
            self.live.publish_parameters([self._parameter(n, values[n]) for n in changed])

    # -- the SDK's ServerListener (its threads) ----------------------------------------------------
    def on_get_parameters(self, client, param_names, request_id=None):
        if self.params is None:
            return []          # not bound yet (fly before its link is up)
        names = [n for n in param_names if n in self.table] if param_names else self.table.names()
        values = self._read()
        return [self._parameter(n, values[n]) for n in names]

    def on_set_parameters(self, client, parameters, request_id=None):
        answered = []
        for p in parameters:
            name = p.name
            value = p.get_value()
            if self.params is None or name not in self.table:
                self._refused(f"no parameter {name}")
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                self._refused(f"{name}: {value!r} is not a number")
            else:
                try:
                    ok, why = self.mailbox.call(lambda n=name, v=float(value): self.params.apply(n, v))
                except MailboxClosed as exc:
                    ok, why = False, f"{name} not set: {exc}"
                if not ok:
                    self._refused(why)
            answered.append(name)
        values = self._read()
        self._known.update({n: values[n] for n in answered})
        return [self._parameter(n, values[n]) for n in answered]

    # -- internals ---------------------------------------------------------------------------------
    def _read(self) -> dict[str, float]:
        try:
            return self.mailbox.call(self.table.values, timeout_s=0.5)
        except MailboxClosed:
            return self.table.values()      # the owner has stopped: nothing changes any more

    def _refused(self, why: str) -> None:
        self.refusals.append(why)
        if self.live is not None:
            self.live.status(f"refused {why}", "warning")

    @staticmethod
    def _parameter(name: str, value: float):
        from foxglove import Parameter, ParameterType
        value = float(value)
        return Parameter(name, value=value if math.isfinite(value) else float("nan"), type=ParameterType.Float64)
