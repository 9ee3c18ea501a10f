"""MCAP logs of runs: recording (:class:`McapRecorder`), reading back (:func:`read_recording`),
recovery of a file cut short (:func:`recover`) and a summary for people (:func:`describe`).

The layout of a log (topics, schemas, metadata, attachments) is described in docs/logs.md.
"""

from twin.io.log.reader import LogContents, read_log, read_recording
from twin.io.log.recover import Recovered, recover
from twin.io.log.writer import McapRecorder

__all__ = ["McapRecorder", "read_recording", "read_log", "LogContents", "recover", "Recovered"]
