"""The live view of a run: a :class:`twin.core.recording.Recorder` that publishes what the MCAP log writes.

Same topics, same schemas, same bytes: the row topics and their protobuf schemas come from
:func:`twin.io.log.schemas.row_topics`, the payloads of every step (row topics and ``/tf``) are laid
out by the log's own :class:`twin.io.log.chunks.StepLayout` and cut out of its records
(:meth:`~twin.io.log.chunks.StepLayout.payload_spans`), the 3D scene is :func:`twin.io.log.wellknown.scene_for`
(the body sizes of models/aero.xml) and events are ``foxglove.Log`` messages on ``/log``. So
docs/foxglove-layout.json shows a live run exactly as it shows its log; the log time of a message is
the step's time ``t``, as in the log.

Pacing (``speed``): a simulated run computes its steps far faster than real time, and the compiled
loop hands them over in blocks of hundreds of steps. The recorder releases each step when its time
has come: step ``t`` is published at ``t / speed`` seconds of wall clock after the first step, the
loop's thread sleeping in between (so the loop itself is paced: it computes the next block only
when this one has been shown). Steps due together are published together, every few milliseconds.
``speed = 0`` publishes as fast as the loop runs. A realtime loop (the vehicle, ``fly``) is paced
by its plant; its recorder has ``speed = 0`` and gathers steps for :data:`BATCH_S` before
publishing them, so the per-publish cost is shared by a few steps.

With no client connected, nothing is encoded (only the pacing and the scene's bookkeeping cost).
"""

from __future__ import annotations

import json
import math
import time

import numpy as np

from twin.core.recording import record_block
from twin.io.log import wellknown
from twin.io.log.chunks import StepLayout, log_times_ns
from twin.io.log.schemas import CHANNELS_KEY, row_topics

#: A realtime loop's steps are published this often, s (steps gathered in between).
BATCH_S = 0.005
#: After the run, the last step is published again this often, s, for clients that connect later.
REPEAT_S = 1.0
#: The scene (a few hundred kB with the MJCF's meshes) is published again this often, s.
SCENE_REPEAT_S = 5.0
#: Most steps gathered before publishing, whatever the time.
MAX_BATCH = 256


class LiveRecorder:
    """Publishes a run on a :class:`twin.io.live.server.LiveServer`.

    Parameters
    ----------
    server : LiveServer
    speed : float, optional
        Pace: simulated seconds per wall-clock second (1 real time, 0 as fast as the loop goes).
    mailbox : twin.io.live.mailbox.Mailbox, optional
        Requests (parameter changes) to carry out in the loop's thread at every step.
    batch_s : float, optional
        Without pacing, steps are gathered this long before publishing, s.
    model_xml : str, optional
        The run's MJCF: the 3D scene is drawn from its geometry (as the log draws it from the model
        it attaches); may be set until :meth:`begin`.
    """

    def __init__(self, server, *, speed: float = 0.0, mailbox=None, batch_s: float = BATCH_S,
                 model_xml: str | None = None, wait_client_s: float = 0.0):
        if not (speed >= 0 and math.isfinite(speed)):
            raise ValueError(f"speed must be a finite number >= 0, got {speed}")
        self.server = server
        #: Seconds :meth:`begin` waits, its channels advertised, for a client to subscribe (first run only).
        self.wait_client_s = float(wait_client_s)
        self.speed = float(speed)
        self.mailbox = mailbox
        self.model_xml = model_xml
        self._batch_ns = int(batch_s * 1e9)
        self.published_steps = 0
        self._last = None
        self._begun = False

    # -- Recorder protocol -------------------------------------------------------------------------
    def begin(self, channels, meta: dict) -> None:
        """Advertise the run's channels (row topics, ``/tf``, ``/aero/scene``, ``/log``) and the scene."""
        from foxglove import Channel, Schema

        self._channels = list(channels)
        if "t" not in self._channels:
            raise ValueError("a live run needs a time channel 't'")
        self._t_col = self._channels.index("t")
        topics = row_topics(self._channels)
        self._previous = getattr(self, "_open", {})
        self._open = {}
        out = []
        for topic in topics:
            out.append(self._channel(Channel, Schema, topic.topic, topic.message, topic.schema_data(),
                                     {CHANNELS_KEY: json.dumps(list(topic.channels))}))
        self._pose = wellknown.pose_columns(self._channels)
        fixed = []
        if self._pose is not None:
            name, cls = wellknown.FRAME_TRANSFORMS
            out.append(self._channel(Channel, Schema, "/tf", name, wellknown.schema_data(cls)))
            fixed = [(len(topics) + 1, wellknown.FRAME_TRANSFORMS_PAYLOAD)]
            name, cls = wellknown.SCENE_UPDATE
            self._scene_ch = self._channel(Channel, Schema, "/aero/scene", name, wellknown.schema_data(cls))
            self._scene = wellknown.scene_for(meta, self.model_xml)
        else:
            self._scene_ch = self._scene = None
        name, cls = wellknown.LOG
        self._log_ch = self._channel(Channel, Schema, "/log", name, wellknown.schema_data(cls))
        for key, ch in self._previous.items():   # a previous run's channels this run does not have
            if key not in self._open:
                ch.close()
        self._previous = {}
        self._out = [ch.base for ch in out]
        self._layout = StepLayout(topics, list(range(1, len(topics) + 1)), fixed, capacity=MAX_BATCH)
        self._spans = self._layout.payload_spans()
        self._step = self._layout.step_size
        self._buf = np.empty((MAX_BATCH, len(self._channels)))
        self._n = 0
        self._since = 0
        self._seq = 0
        self._t0 = None          # (first step's t, its wall clock) for pacing
        self._next_scene = 0.0
        self._last = None
        self._begun = True
        if self.wait_client_s > 0:                 # --wait-client: the channels exist now; wait for a subscriber
            self.server.subscribed.wait(self.wait_client_s)
            self.wait_client_s = 0.0
        self._publish_scene(0)

    def record(self, row) -> None:
        """One step: paced, gathered, published (see the module docstring)."""
        if self.mailbox is not None:
            self.mailbox.run_pending()
        t = float(row[self._t_col])
        if self.speed > 0:
            self._pace(t)
        now = time.perf_counter_ns()
        if self._n == 0:
            self._since = now
        self._buf[self._n] = row
        self._n += 1
        if self.speed > 0 or self._n == MAX_BATCH or now - self._since >= self._batch_ns:
            self._flush()

    def record_block(self, rows) -> None:
        """``len(rows)`` consecutive steps; with pacing, each group of steps when its time has come."""
        if self.mailbox is not None:
            self.mailbox.run_pending()
        self._flush()
        rows = np.asarray(rows, dtype=float)
        n = len(rows)
        if self.speed <= 0:
            for i in range(0, n, MAX_BATCH):
                self._publish(rows[i: i + MAX_BATCH])
            return
        t = rows[:, self._t_col]
        i = 0
        while i < n:
            self._pace(float(t[i]))
            t0, w0 = self._t0
            reached = t0 + (time.perf_counter() - w0) * self.speed
            j = i + max(1, int(np.searchsorted(t[i:], reached, side="right")))
            self._publish(rows[i: min(j, i + MAX_BATCH)])
            i = min(j, i + MAX_BATCH)

    def event(self, t: float, level: str, text: str) -> None:
        """A ``foxglove.Log`` on ``/log``; warnings and errors also as the server's status."""
        if not self._begun:
            return
        t_ns = int(log_times_ns(np.array([t]))[0])
        self._log_ch.base.log(wellknown.log_message(t_ns, level, text), t_ns)
        if str(level).lower() in ("warning", "warn", "error", "fatal", "critical"):
            self.server.status(text, level)

    def end(self, summary: dict | None = None) -> None:
        """Publish what is gathered and the scene once more; parameter requests are refused from now."""
        if not self._begun:
            return
        self._flush()
        self._publish_scene(self._seq)
        if self.mailbox is not None:
            self.mailbox.run_pending()
            self.mailbox.close("the run has ended")

    # -- after the run -----------------------------------------------------------------------------
    def repeat_last(self) -> None:
        """Publish the run's last step again, and the scene when due (for a client that connects
        after the run)."""
        if self._last is not None:
            self._publish(self._last, remember=False)

    # -- internals ---------------------------------------------------------------------------------
    def _channel(self, Channel, Schema, topic, schema_name, data, metadata=None):
        key = (topic, schema_name, data, json.dumps(metadata, sort_keys=True))
        ch = self._previous.get(key)
        if ch is None:       # a second run (compare) on the same server reuses identical channels
            ch = Channel(topic, schema=Schema(name=schema_name, encoding="protobuf", data=data),
                         message_encoding="protobuf", context=self.server.context, metadata=metadata)
        self._open[key] = ch
        return ch

    def _pace(self, t: float) -> None:
        """Sleep until step ``t`` is due (the first step sets the origin)."""
        if self._t0 is None:
            self._t0 = (t, time.perf_counter())
            return
        t0, w0 = self._t0
        wait = w0 + (t - t0) / self.speed - time.perf_counter()
        if wait > 0:
            time.sleep(wait)

    def _flush(self) -> None:
        if self._n:
            n, self._n = self._n, 0
            self._publish(self._buf[:n])

    def _publish_scene(self, seq: int) -> None:
        if self._scene_ch is not None:
            t_ns = int(log_times_ns(np.array([self._last[-1, self._t_col]]))[0]) if self._last is not None else 0
            self._scene_ch.base.log(self._scene, t_ns)
            self._next_scene = time.perf_counter() + SCENE_REPEAT_S

    def _publish(self, rows: np.ndarray, remember: bool = True) -> None:
        """Encode ``rows`` with the log's step layout and publish every message of every step."""
        n = len(rows)
        if not n:
            return
        if remember:
            self._last = rows[-1:].copy()
            self.published_steps += n
        if time.perf_counter() >= self._next_scene:
            self._publish_scene(self._seq)
        out = self._out
        if not any(ch.has_sinks() for ch in out):
            self._seq += n
            return
        log_ns = log_times_ns(rows[:, self._t_col])
        fixed = ()
        if self._pose is not None:
            fixed = (wellknown.frame_transforms_slots(log_ns, *wellknown.pose_angles(rows, self._pose)),)
        pub = np.zeros(n, dtype=np.uint64)
        raw = bytes(self._layout.encode(rows, self._seq, log_ns, pub, fixed))
        self._seq += n
        spans = list(zip(out, self._spans))
        step = self._step
        for i, t_ns in enumerate(log_ns.tolist()):
            base = i * step
            for ch, (at, size) in spans:
                ch.log(raw[base + at: base + at + size], t_ns)


class TeeRecorder:
    """Hands everything to several recorders, in order (the vehicle's one recorder slot, for a log
    and the live view)."""

    def __init__(self, *recorders):
        self.recorders = [r for r in recorders if r is not None]

    def begin(self, channels, meta):
        for r in self.recorders:
            r.begin(channels, meta)

    def record(self, row):
        for r in self.recorders:
            r.record(row)

    def record_block(self, rows):
        for r in self.recorders:
            record_block(r, rows)

    def event(self, t, level, text):
        for r in self.recorders:
            r.event(t, level, text)

    def end(self, summary=None):
        error = None
        for r in self.recorders:
            try:
                r.end(summary)
            except BaseException as exc:   # every recorder is closed; the first failure is raised
                error = error or exc
        if error is not None:
            raise error
