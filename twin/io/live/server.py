"""A Foxglove WebSocket server (the ``foxglove-sdk`` package) for one process: a run or the vehicle.

Each :class:`LiveServer` has its own SDK context, so its channels go to its own clients only (a
process may also write an MCAP log with its own writer). What it publishes is decided elsewhere:
:class:`twin.io.live.recorder.LiveRecorder` publishes a run's topics, :mod:`twin.io.live.tuning`
serves parameters, :mod:`twin.io.live.vehicle_link` the vehicle's services.

Slow clients: the SDK keeps at most ``backlog`` outgoing data messages per client and drops the
oldest when that fills, so a client that cannot keep up sees the newest messages with gaps, and
the process never queues without bound (:data:`BACKLOG`). A client that stopped reading also holds
up the SDK's closing handshake (its ``stop`` waited about 50 s on one in a test), so :meth:`LiveServer.stop`
waits at most :data:`STOP_WAIT_S` for it and leaves the rest to the process' exit.
"""

from __future__ import annotations

import ipaddress
import threading
import time

from twin.core.errors import UserError

#: Default host: loopback only (the server has no authentication; docs/live.md).
DEFAULT_HOST = "127.0.0.1"
#: Outgoing data messages kept per client before the oldest are dropped: at a 1-kHz run's ~6
#: messages a step, about 0.3 s of data.
BACKLOG = 2048
#: How long :meth:`LiveServer.stop` waits for the SDK to close every connection, s: a client that reads
#: closes in milliseconds; one that stopped reading would hold the process for its closing timeout.
STOP_WAIT_S = 2.0


def _subscriptions_seen(inner, event: threading.Event):
    """A ServerListener that sets ``event`` at the first subscription and forwards every call to ``inner``."""
    import foxglove

    class Forwarding(foxglove.ServerListener):
        def on_subscribe(self, *args):
            event.set()
            if inner is not None and hasattr(inner, "on_subscribe"):
                return inner.on_subscribe(*args)

    def forward(name):
        def method(self, *args):
            return getattr(inner, name)(*args)
        return method

    for name in dir(foxglove.ServerListener):
        if name.startswith("on_") and name != "on_subscribe" and inner is not None and hasattr(inner, name) \
                and getattr(type(inner), name, None) is not getattr(foxglove.ServerListener, name, None):
            setattr(Forwarding, name, forward(name))
    return Forwarding()


def require_live(option: str = "--live") -> None:
    """Check that the ``live`` extra (Foxglove's SDK, ``foxglove-sdk``) is installed, for ``option``.

    Raises
    ------
    UserError
        One sentence naming the extra and the command that installs it, if it is not.
    """
    try:
        import foxglove  # noqa: F401
    except ImportError:
        raise UserError(f"{option} needs the live extra (Foxglove's SDK, foxglove-sdk), which is not installed; "
                        f"install it with scripts/setup live or pip install 'aero-twin[live]'.") from None


def parse_address(text: str, option: str = "--live") -> tuple[str, int]:
    """``[HOST:]PORT`` of a live option (``--live``, ``--foxglove``) as ``(host, port)``; the host is 127.0.0.1
    unless given. Every such option passes here first, before anything is opened, so this is also where the
    extra it needs is checked (:func:`require_live`).

    Raises
    ------
    UserError
        If the live extra is not installed, the port is not a number in 0-65535 or the host is not an IP
        address or a name.
    """
    require_live(option)
    text = str(text).strip()
    host, sep, port = text.rpartition(":")
    if not sep:
        host = DEFAULT_HOST
    host = host.strip("[]") or DEFAULT_HOST
    try:
        number = int(port)
    except ValueError:
        raise UserError(f"{option} {text}: the port must be a number ([HOST:]PORT, e.g. 8765 or 0.0.0.0:8765).") from None
    if not 0 <= number <= 65535:
        raise UserError(f"{option} {text}: the port must be in 0-65535.")
    try:
        ipaddress.ip_address(host)
    except ValueError:
        if not host.replace("-", "").replace(".", "").isalnum():
            raise UserError(f"{option} {text}: '{host}' is neither an IP address nor a host name.") from None
    return host, number


class LiveServer:
    """A running Foxglove WebSocket server.

    Parameters
    ----------
    host : str
    port : int
        0 picks a free port (:attr:`port` says which).
    name : str
        Shown by Foxglove as the data source's name.
    listener : object, optional
        The SDK's ``ServerListener`` (parameters: :class:`twin.io.live.tuning.ParamBridge`); its
        presence announces the ``parameters`` capability.
    services : list of foxglove.Service, optional
        Announces the ``services`` capability.
    backlog : int, optional
        Outgoing data messages kept per client (see the module docstring).

    Raises
    ------
    UserError
        If the port cannot be served (in use, not permitted).
    """

    def __init__(self, host: str = DEFAULT_HOST, port: int = 8765, *, name: str = "aero-twin", listener=None,
                 services=None, backlog: int = BACKLOG):
        import foxglove
        from foxglove.websocket import Capability

        self.context = foxglove.Context()
        #: Set when a client first subscribes to a channel (``--wait-client``).
        self.subscribed = threading.Event()
        caps = []
        if listener is not None:
            caps.append(Capability.Parameters)
        if services:
            caps.append(Capability.Services)
        try:
            self._server = foxglove.start_server(
                name=name, host=host, port=port, context=self.context, capabilities=caps,
                server_listener=_subscriptions_seen(listener, self.subscribed), services=list(services or []) or None,
                supported_encodings=["json"] if services else None, message_backlog_size=int(backlog))
        except Exception as exc:   # the SDK raises its own error types for bind failures
            raise UserError(f"cannot serve Foxglove on {host}:{port}: {exc}.") from None
        self.host = host
        self.port = self._server.port
        self._stopped = False
        self._last_status = ("", -1.0)

    @property
    def url(self) -> str:
        """``ws://host:port`` for Foxglove's "Open connection" dialog."""
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"ws://{host}:{self.port}"

    def status(self, text: str, level: str = "info") -> None:
        """A status message to every client (Foxglove shows warnings and errors in its problems list)."""
        from foxglove import StatusLevel
        lv = {"warning": StatusLevel.Warning, "warn": StatusLevel.Warning, "error": StatusLevel.Error,
              "fatal": StatusLevel.Error, "critical": StatusLevel.Error}.get(str(level).lower(), StatusLevel.Info)
        now = time.monotonic()
        if self._stopped or (text == self._last_status[0] and now - self._last_status[1] < 0.5):
            return        # the same text from two paths at once (a refusal told by the vehicle and the bridge)
        self._last_status = (text, now)
        self._server.publish_status(str(text), lv)

    def publish_parameters(self, parameters: list) -> None:
        """Parameter values to the clients subscribed to them."""
        if not self._stopped and parameters:
            self._server.publish_parameter_values(parameters)

    def new_session(self) -> None:
        """Tell clients that what follows is a new run (they drop what they had: time starts again)."""
        if not self._stopped:
            self._server.clear_session()

    def stop(self) -> None:
        """Close every connection and the listening socket, waiting at most :data:`STOP_WAIT_S`."""
        if not self._stopped:
            self._stopped = True
            closing = threading.Thread(target=self._server.stop, name="foxglove-stop", daemon=True)
            closing.start()
            closing.join(STOP_WAIT_S)
