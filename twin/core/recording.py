"""Recorders and recordings: every step of a closed-loop run, as named channels.

The loop declares its channels once (:func:`twin.sim.loop.channels`) and hands each recorder one row of
floats per control step (:meth:`Recorder.record`), or, from a loop that computes its steps in blocks,
a block of consecutive rows at once (:meth:`BlockRecorder.record_block`, optional; :func:`record_block`
falls back to one ``record`` per row). :class:`MemoryRecorder` keeps them as a numpy array; the MCAP recorder
(:mod:`twin.io.log`) writes them to a file. Summaries and figures are computed from a
:class:`Recording`, whichever recorder made it (an MCAP file reads back into one).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, Sequence

import numpy as np


class Recorder(Protocol):
    """Receives a run as it happens.

    A recorder may also have ``record_block(rows)`` (:class:`BlockRecorder`): a block of consecutive
    steps in one call, for a loop that computes its steps in blocks. It is optional; a loop hands
    blocks through :func:`record_block`, which calls ``record`` per row on a recorder without it.
    """

    def begin(self, channels: Sequence[str], meta: dict) -> None:
        """Called once before the first row: the channel names, in row order, and run metadata."""

    def record(self, row: np.ndarray) -> None:
        """One control step: floats in the order of ``channels`` (SI units, radians)."""

    def event(self, t: float, level: str, text: str) -> None:
        """Something worth a line in a log (a warning, a failsafe, a change of a parameter)."""

    def end(self, summary: dict | None = None) -> None:
        """Called once after the last row, also when the run stops on an error or a signal."""


class BlockRecorder(Recorder, Protocol):
    """A :class:`Recorder` that also takes consecutive steps a block at a time."""

    def record_block(self, rows: np.ndarray) -> None:
        """``k`` consecutive control steps: exactly ``record(rows[0])``, ..., ``record(rows[k - 1])``.

        Parameters
        ----------
        rows : ndarray, shape (k, n_channels), float64, C-contiguous
            Each row in the order of the channels given to ``begin`` (SI units, radians). The
            recorder copies what it keeps, so the caller may reuse the array. The data and the step
            indices are those of the ``k`` calls; only a wall-clock time taken on arrival is the
            block's, not each row's (a recorder that stamps rows with one says which it uses).
        """


def record_block(recorder: Recorder, rows: np.ndarray) -> None:
    """Hand ``rows`` (shape ``(k, n_channels)``) to ``recorder`` as ``k`` consecutive steps: its
    :meth:`BlockRecorder.record_block` if it has one, else one ``record(row)`` per row."""
    block = getattr(recorder, "record_block", None)
    if block is not None:
        block(rows)
        return
    for row in rows:
        recorder.record(row)


@dataclass
class Recording:
    """A finished (or interrupted) run.

    Attributes
    ----------
    channels : list of str
        Column names.
    data : ndarray, shape (n_steps, n_channels)
    meta : dict
        Scenario, controller, plant, parameters, control rate, ...
    events : list of (t, level, text)
    """

    channels: list
    data: np.ndarray
    meta: dict = field(default_factory=dict)
    events: list = field(default_factory=list)

    def __post_init__(self):
        self._index = {name: i for i, name in enumerate(self.channels)}

    def __contains__(self, name: str) -> bool:
        return name in self._index

    def __getitem__(self, name: str) -> np.ndarray:
        """One channel as a 1-D array (a view)."""
        return self.data[:, self._index[name]]

    def prefixed(self, prefix: str) -> dict[str, np.ndarray]:
        """Channels whose names start with ``prefix``, keyed by the rest of the name."""
        return {n[len(prefix):]: self.data[:, i] for n, i in self._index.items() if n.startswith(prefix)}

    @property
    def t(self) -> np.ndarray:
        """Time, s."""
        return self["t"]


class MemoryRecorder:
    """Keeps the run in memory; :attr:`recording` is valid after :meth:`end` (or at any time)."""

    def __init__(self, expected_steps: int = 1024):
        self._capacity = max(16, int(expected_steps))
        self._n = 0
        self._buf = None
        self._channels: list = []
        self._meta: dict = {}
        self._events: list = []

    def begin(self, channels, meta):
        self._channels = list(channels)
        self._meta = dict(meta)
        self._buf = np.empty((self._capacity, len(self._channels)))
        self._n = 0

    def record(self, row):
        if self._n == self._capacity:
            self._capacity *= 2
            grown = np.empty((self._capacity, self._buf.shape[1]))
            grown[: self._n] = self._buf[: self._n]
            self._buf = grown
        self._buf[self._n] = row
        self._n += 1

    def record_block(self, rows):
        """``len(rows)`` consecutive steps, as many :meth:`record` calls: one slice copy.

        Parameters
        ----------
        rows : ndarray, shape (k, n_channels)
            Consecutive rows in channel order; copied (the caller may reuse the array).

        Raises
        ------
        ValueError
            If ``rows`` is not 2-D with one column per channel.
        """
        rows = np.asarray(rows, dtype=float)
        if rows.ndim != 2 or rows.shape[1] != len(self._channels):
            raise ValueError(f"a block of rows must have shape (k, {len(self._channels)}), got {rows.shape}")
        k = rows.shape[0]
        if self._n + k > self._capacity:   # grow by doubling, as record() does, until the block fits
            while self._n + k > self._capacity:
                self._capacity *= 2
            grown = np.empty((self._capacity, self._buf.shape[1]))
            grown[: self._n] = self._buf[: self._n]
            self._buf = grown
        self._buf[self._n: self._n + k] = rows
        self._n += k

    def event(self, t, level, text):
        self._events.append((float(t), str(level), str(text)))

    def end(self, summary=None):
        if summary is not None:
            self._meta["summary"] = summary

    @property
    def recording(self) -> Recording:
        data = np.empty((0, len(self._channels))) if self._buf is None else self._buf[: self._n].copy()
        return Recording(self._channels, data, dict(self._meta), list(self._events))
