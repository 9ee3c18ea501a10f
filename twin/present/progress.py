"""A progress display on stderr for long work: a bar on a terminal, sparse lines elsewhere."""

from __future__ import annotations

import sys
import time


class Progress:
    """Reports the fraction done of ``total`` units of work.

    On a terminal it redraws one line; in a log (CI, a pipe) it prints a line every 10 %, so long
    runs show life without flooding the output.

    Parameters
    ----------
    total : float
        Units of work (runs, seconds of simulation, draws).
    label : str
        What is being done.
    stream : file, optional
        Default ``sys.stderr``.
    enabled : bool
        False silences it (``--quiet``).
    """

    def __init__(self, total: float, label: str, stream=None, enabled: bool = True):
        self.total = max(float(total), 1e-12)
        self.label = label
        self.stream = stream or sys.stderr
        self.enabled = enabled
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.start = time.monotonic()
        self._last_decile = -1
        self._done = 0.0
        self.note = ""

    def update(self, done: float, note: str = "") -> None:
        """Set the units done so far (and a short note, e.g. the current run)."""
        self._done = min(float(done), self.total)
        if note:
            self.note = note
        if not self.enabled:
            return
        frac = self._done / self.total
        elapsed = time.monotonic() - self.start
        eta = elapsed / frac - elapsed if frac > 1e-6 else float("nan")
        if self.tty:
            width = 28
            filled = int(round(frac * width))
            bar = "#" * filled + "-" * (width - filled)
            eta_s = f"{eta:5.0f}s left" if eta == eta else "        "
            self.stream.write(f"\r{self.label} [{bar}] {100 * frac:5.1f}% {eta_s} {self.note[:40]:<40}")
            self.stream.flush()
        else:
            decile = int(frac * 10)
            if decile > self._last_decile:
                self._last_decile = decile
                self.stream.write(f"{self.label}: {100 * frac:3.0f}% after {elapsed:.1f}s {self.note}\n")
                self.stream.flush()

    def close(self) -> None:
        """Finish the display (a newline on a terminal)."""
        if self.enabled and self.tty:
            self.stream.write("\n")
            self.stream.flush()
