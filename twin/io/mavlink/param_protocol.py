"""The MAVLink parameter protocol, and the parameter tables of the vehicle and of the controller.

Protocol (https://mavlink.io/en/services/parameter.html), as MAVProxy and QGroundControl expect:

- PARAM_REQUEST_LIST: every parameter as PARAM_VALUE, with ``param_count`` and ``param_index``;
- PARAM_REQUEST_READ: one parameter by name, or by index when ``param_index`` >= 0;
- PARAM_SET: the new value is checked, applied and echoed in PARAM_VALUE; a value that is not finite,
  out of its range, or not whole for a whole-number parameter is refused and the *old* value echoed,
  so the sender sees at once that nothing changed.

Every value is a float32 on the wire (MAV_PARAM_TYPE_REAL32, announced with the "C cast" encoding)
and is stored as the float32 it arrived as, so what a ground station reads back is exactly what is in
force. Names are at most 16 characters, upper case.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from twin.io.mavlink.frames import Frame

MAX_NAME_LEN = 16
PARAM_TYPE = mavlink.MAV_PARAM_TYPE_REAL32


def f32(x: float) -> float:
    """``x`` rounded to the nearest float32, as a Python float."""
    return float(np.float32(x))


@dataclass
class Param:
    """One parameter.

    Attributes
    ----------
    name : str
        At most 16 characters.
    lo, hi : float
        Accepted range, inclusive; ``lo == hi`` makes a read-only parameter.
    doc : str
        What it is, with its unit.
    get : callable
        ``get() -> float``, the value in force now.
    set : callable or None
        ``set(value)`` applies a checked value; it may raise ValueError to refuse (with the reason).
    integer : bool
        Only whole numbers are accepted.
    """

    name: str
    lo: float
    hi: float
    doc: str
    get: Callable[[], float]
    set: Callable[[float], None] | None = None
    integer: bool = False

    def __post_init__(self):
        if not (0 < len(self.name) <= MAX_NAME_LEN) or not self.name.isascii():
            raise ValueError(f"parameter name '{self.name}' must be 1-{MAX_NAME_LEN} ASCII characters")

    def check(self, value: float) -> str | None:
        """Why ``value`` is refused, or None if it is acceptable."""
        if not math.isfinite(value):
            return f"{self.name}: {value} is not a finite number"
        if self.set is None or self.lo == self.hi:
            return f"{self.name} is read-only"
        if not self.lo <= value <= self.hi:
            return f"{self.name}: {value:g} outside [{self.lo:g}, {self.hi:g}]"
        if self.integer and value != round(value):
            return f"{self.name}: {value:g} is not a whole number"
        return None


class ParamTable:
    """An ordered set of parameters (their order is their ``param_index``)."""

    def __init__(self, params):
        self.params = list(params)
        self._by_name = {p.name: p for p in self.params}
        if len(self._by_name) != len(self.params):
            raise ValueError("duplicate parameter names")

    def __len__(self) -> int:
        return len(self.params)

    def __contains__(self, name: str) -> bool:
        return name in self._by_name

    def names(self) -> list[str]:
        return [p.name for p in self.params]

    def value(self, name: str) -> float:
        """The value in force, as the float32 the wire carries."""
        return f32(self._by_name[name].get())

    def values(self) -> dict[str, float]:
        return {p.name: f32(p.get()) for p in self.params}

    def index(self, name: str) -> int:
        return self.params.index(self._by_name[name])

    def set(self, name: str, value: float) -> tuple[bool, str]:
        """Check and apply; returns ``(accepted, reason)`` (the reason is '' when accepted)."""
        p = self._by_name.get(name)
        if p is None:
            return False, f"no parameter {name}"
        value = f32(value)
        why = p.check(value)
        if why is None:
            try:
                p.set(value)
            except ValueError as exc:
                why = f"{name}: {exc}"
        return (why is None), (why or "")

    def value_message(self, name: str):
        """PARAM_VALUE for ``name``."""
        i = self.index(name)
        return mavlink.MAVLink_param_value_message(name.encode("ascii"), self.value(name), PARAM_TYPE,
                                                   len(self.params), i)


def param_name(raw) -> str:
    """A PARAM_* message's ``param_id`` as str (up to its first NUL; bytes or str as pymavlink gives it)."""
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", errors="replace")
    return str(raw).split("\x00", 1)[0]


class ParamServer:
    """Serves a :class:`ParamTable` as component ``own`` over the parameter protocol.

    Parameters
    ----------
    table : ParamTable
    own : (int, int)
        (system, component) it answers for.
    send : callable
        ``send(msg)`` broadcasts a message (PARAM_VALUE goes to every ground station).
    notify : callable, optional
        ``notify(severity, text)`` for a refused or accepted change (STATUSTEXT, a log event).
    """

    def __init__(self, table: ParamTable, own: tuple[int, int], send, notify=None):
        self.table = table
        self.own = own
        self.send = send
        self.notify = notify
        self.refused = 0
        self.changed = 0
        self.handlers = {
            mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_LIST: self._list,
            mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_READ: self._read,
            mavlink.MAVLINK_MSG_ID_PARAM_SET: self._set,
        }

    def _for_me(self, msg) -> bool:
        return msg.target_system in (0, self.own[0]) and msg.target_component in (0, self.own[1])

    def handle(self, frame: Frame) -> bool:
        """Act on a parameter message addressed to us; True if it was one."""
        h = self.handlers.get(frame.msgid)
        if h is None or not self._for_me(frame.msg):
            return False
        h(frame.msg)
        return True

    def _list(self, msg) -> None:
        for name in self.table.names():
            self.send(self.table.value_message(name))

    def _read(self, msg) -> None:
        if msg.param_index >= 0:
            if msg.param_index < len(self.table):
                self.send(self.table.value_message(self.table.names()[msg.param_index]))
            return
        name = param_name(msg.param_id)
        if name in self.table:
            self.send(self.table.value_message(name))

    def _set(self, msg) -> None:
        self.apply(param_name(msg.param_id), float(msg.param_value))

    def apply(self, name: str, value: float) -> tuple[bool, str]:
        """A PARAM_SET of ``name`` to ``value``, from whichever link (MAVLink, or Foxglove through
        :mod:`twin.io.live`): checked, applied or refused, told (``notify``) and echoed in PARAM_VALUE
        on every link, so every link sees what is in force.

        Returns
        -------
        (bool, str)
            Whether it was accepted, and why not ('' when accepted).
        """
        if name not in self.table:
            self.refused += 1
            if self.notify:
                self.notify(mavlink.MAV_SEVERITY_WARNING, f"no parameter {name}")
            return False, f"no parameter {name}"
        ok, why = self.table.set(name, float(value))
        if ok:
            self.changed += 1
            if self.notify:
                self.notify(mavlink.MAV_SEVERITY_INFO, f"{name} = {self.table.value(name):g}")
        else:
            self.refused += 1
            if self.notify:
                self.notify(mavlink.MAV_SEVERITY_WARNING, f"refused {why}")
        self.send(self.table.value_message(name))
        return ok, why
