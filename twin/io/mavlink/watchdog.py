"""Two timeouts a test stand needs, on the monotonic clock.

:class:`CommandWatchdog`
    While armed, a valid command must arrive at least every ``timeout_s`` (default 50 ms); the first
    control tick later than that finds it expired, and the vehicle drops to 0 V, disarms and latches
    the failsafe until an explicit re-arm.
:class:`HeartbeatMonitor`
    The component that armed the vehicle (and, once commands flow, the one sending them) must keep
    sending HEARTBEAT; when none has been heard for ``timeout_s`` (default 3 s, three missed 1-Hz
    heartbeats) the vehicle disarms.

Both take the current time as an argument, so they can be driven by any clock and tested without
sleeping.
"""

from __future__ import annotations

from dataclasses import dataclass

DEFAULT_COMMAND_TIMEOUT_S = 0.05
DEFAULT_HEARTBEAT_TIMEOUT_S = 3.0


@dataclass
class CommandWatchdog:
    """Time since the last valid command, against a timeout.

    Attributes
    ----------
    timeout_s : float
        Longest accepted gap between valid commands while armed, s.
    """

    timeout_s: float = DEFAULT_COMMAND_TIMEOUT_S
    last_feed: float | None = None

    def start(self, now: float) -> None:
        """Arming counts as a command: the first real one is due within the timeout."""
        self.last_feed = now

    def feed(self, now: float) -> None:
        """A valid command arrived at ``now``."""
        self.last_feed = now

    def expired(self, now: float) -> bool:
        """True when more than ``timeout_s`` has passed since the last command (or the start)."""
        return self.last_feed is not None and (now - self.last_feed) > self.timeout_s

    def stop(self) -> None:
        self.last_feed = None


@dataclass
class HeartbeatMonitor:
    """Whether the controller that armed the vehicle is still alive.

    Attributes
    ----------
    timeout_s : float
        Longest accepted gap between the watched component's heartbeats, s.
    watched : (int, int) or None
        (system, component) of the controller; None watches nobody.
    """

    timeout_s: float = DEFAULT_HEARTBEAT_TIMEOUT_S
    watched: tuple[int, int] | None = None
    last_seen: float | None = None

    def watch(self, who: tuple[int, int], now: float) -> None:
        """Start watching ``who``; it has ``timeout_s`` from ``now`` to be heard (again)."""
        self.watched = who
        self.last_seen = now

    def heard(self, who: tuple[int, int], now: float) -> None:
        """A HEARTBEAT from ``who`` arrived."""
        if who == self.watched:
            self.last_seen = now

    def lost(self, now: float) -> bool:
        """True when the watched component has been silent for longer than the timeout."""
        return self.watched is not None and self.last_seen is not None and (now - self.last_seen) > self.timeout_s

    def stop(self) -> None:
        self.watched = None
        self.last_seen = None
