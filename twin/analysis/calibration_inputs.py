"""What a calibration reads: real logs (``LOG`` or ``LOG@CONTROLLER`` for a closed-loop run) and steady-state tables.

The inputs of :func:`twin.analysis.calibrate.calibrate`; the units are SI, the tables' columns as
:func:`read_steady_table` names them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from controllers.registry import entry
from twin.analysis.closed_loop_replay import check_reference
from twin.core.errors import UserError
from twin.io.reallogs import shipped
from twin.io.reallogs.load import load_log
from twin.io.reallogs.reallog import RealLog


@dataclass(frozen=True)
class SteadyTable:
    """A steady-state table: per motor, rows of (voltage V, rotor speed rad/s, equilibrium pitch rad)."""

    name: str
    source: str
    rows: dict


def read_steady_table(text: str, source: str, name: str) -> SteadyTable:
    """Parse a CSV with columns ``motor, voltage_V, rotor_speed_rad_s, equilibrium_pitch_rad``.

    Raises
    ------
    UserError
        Bad header, an unknown motor, or a cell that is not a finite number.
    """
    lines = [ln for ln in text.splitlines() if ln.strip()]
    want = ["motor", "voltage_V", "rotor_speed_rad_s", "equilibrium_pitch_rad"]
    if not lines or [h.strip() for h in lines[0].split(",")] != want:
        raise UserError(f"{source}: a steady-state table has the header {', '.join(want)}.")
    rows: dict = {}
    for i, ln in enumerate(lines[1:], start=1):
        cells = [c.strip() for c in ln.split(",")]
        if len(cells) != 4 or cells[0] not in ("main", "tail"):
            raise UserError(f"{source}: row {i} must be 'main' or 'tail' and three numbers, got {ln!r}.")
        try:
            vals = [float(c) for c in cells[1:]]
        except ValueError:
            raise UserError(f"{source}: row {i} holds a cell that is not a number ({ln!r}).") from None
        if not all(math.isfinite(v) for v in vals):
            raise UserError(f"{source}: row {i} holds a value that is not finite ({ln!r}).")
        rows.setdefault(cells[0], []).append(vals)
    return SteadyTable(name, source, {k: np.array(v) for k, v in rows.items()})


@dataclass(frozen=True)
class ClosedLoopLog:
    """A closed-loop run to fit or hold out in closed loop: the log and the registered controller that ran it."""

    log: RealLog
    controller: str

    @property
    def name(self) -> str:
        return self.log.name


def split_controller(spec: str) -> tuple[str, str | None]:
    """``LOG@CONTROLLER`` -> ``(LOG, CONTROLLER)``; a spec without ``@`` -> ``(spec, None)``."""
    spec = str(spec)
    if "@" in spec:
        head, _, name = spec.rpartition("@")
        if head and name and "/" not in name:
            return head, name
    return spec, None


def load_input(spec: str, controller: str | None = None):
    """A log (:func:`twin.io.reallogs.load.load_log`), a closed-loop log (``LOG@CONTROLLER``, or any log
    with reference columns when ``controller`` names the controller that ran it: :class:`ClosedLoopLog`),
    or a steady-state table (``real-aero:steady_state`` or a CSV whose header starts with ``motor``).

    Raises
    ------
    UserError
        An unknown controller, or a controller named for a log without reference columns.
    """
    spec, named = split_controller(spec)
    if named is not None or controller is not None:
        name = entry(named or controller).name
        log = load_log(spec)
        if log.reference is None:
            if named is None:
                return log            # --controller applies to the closed-loop logs only
            raise UserError(f"{spec}@{name}: {log.source} has no reference columns (ref_pitch_rad, ref_yaw_rad), so "
                            f"it cannot be simulated in closed loop; give it without @{name} for an open-loop fit.")
        check_reference(log)
        return ClosedLoopLog(log, name)
    if spec == shipped.PREFIX + "steady_state":
        text = shipped._file("steady_state.csv").read_text()
        return read_steady_table(text, "shipped real-aero data 'steady_state'", "steady_state")
    path = Path(spec)
    if path.suffix.lower() == ".csv" and path.is_file():
        try:
            head = path.read_text().split("\n", 1)[0]
        except (OSError, UnicodeDecodeError) as exc:
            raise UserError(f"{path}: cannot be read ({exc}).") from None
        if head.strip().startswith("motor"):
            return read_steady_table(path.read_text(), str(path), path.stem)
    return load_log(spec)
