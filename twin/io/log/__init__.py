"""MCAP logs of runs: recording (:class:`McapRecorder`), reading back (:func:`read_recording`),
recovery of a file cut short (:func:`recover`) and a summary for people (:func:`describe`).

The layout of a log (topics, schemas, metadata, attachments) is described in docs/logs.md.
"""

from __future__ import annotations

from pathlib import Path

from twin.io.log.reader import LogContents, read_log, read_recording
from twin.io.log.recover import Recovered, recover
from twin.io.log.writer import McapRecorder
from twin.plants.mujoco_plant import model_xml


def mcap_log(path: str | Path, command: str | None = None):
    """A ``make_recorders`` for :func:`run_scenario` that logs the run to the MCAP file ``path``
    with the MJCF of the run's parameter set attached."""
    def make(true_params):
        extra = {"command": command} if command else None
        # a simulated run: the loop writes its own chunks (twin.io.log.writer explains why it is faster)
        return [McapRecorder(path, model_xml=model_xml(true_params), extra_meta=extra, writes_in_loop=True)]
    return make


__all__ = ["McapRecorder", "mcap_log", "read_recording", "read_log", "LogContents", "recover", "Recovered"]
