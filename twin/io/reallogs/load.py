"""One entry point for every kind of real log: a CSV file, an MCAP file or a shipped experiment."""

from __future__ import annotations

from pathlib import Path

from twin.core.errors import UserError
from twin.io.reallogs import shipped
from twin.io.reallogs.csvlog import read_csv
from twin.io.reallogs.mcaplog import read_mcap
from twin.io.reallogs.reallog import RealLog


def load_log(spec: str, start_s: float | None = None, end_s: float | None = None) -> RealLog:
    """The log ``spec`` names, cut to ``[start_s, end_s]`` (log time, s).

    Parameters
    ----------
    spec : str
        ``real-aero:NAME`` (a shipped experiment; its known-input window is the default), or a path
        to a ``.csv`` or ``.mcap`` file.
    start_s, end_s : float, optional
        Window; defaults are the shipped experiment's window, or the whole file.

    Raises
    ------
    UserError
        Unknown experiment, missing file, an extension that is neither, or a bad log.
    """
    spec = str(spec)
    if spec.startswith(shipped.PREFIX):
        e = shipped.experiment(spec[len(shipped.PREFIX):])
        log = read_csv(f"{e.name}.csv", name=e.name, source=e.source, description=e.description, text=e.text)
        start_s = e.start_s if start_s is None else start_s
        end_s = e.end_s if end_s is None else end_s
    else:
        path = Path(spec)
        suffix = path.suffix.lower()
        if suffix == ".csv":
            log = read_csv(path)
        elif suffix == ".mcap":
            log = read_mcap(path)
        else:
            raise UserError(f"log '{spec}' is neither a .csv nor a .mcap file nor a shipped experiment "
                            f"({shipped.PREFIX}NAME; names: {', '.join(shipped.names())}).")
    if start_s is None and end_s is None:
        return log
    return log.window(start_s, end_s)
