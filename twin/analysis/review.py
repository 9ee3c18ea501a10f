"""Offline review: a run's summary recomputed from its MCAP log alone (:mod:`twin.present.log_review` writes it
with the paper-style figures).

The summary (:func:`review`) is :func:`twin.core.summary.summarize` of the recording the log holds, so it equals the run's
own ``summary.json`` wherever that is a function of the recorded steps and metadata. Two entries are
facts about the run rather than its steps; they are taken from the log as follows:

``wall_time_s``
    from the summary the run stored at its end (``aero-twin.end``) if it stored one; else the
    recorder's own measure from ``begin`` to ``end`` (close to, not equal to, the loop's figure).
``completed``
    from the stored summary if any; else true exactly when the log ended cleanly with as many steps
    as the metadata's ``duration_s * control_rate_hz`` (what :func:`twin.sim.loop.run_loop` runs).

Two logs side by side (``aero-twin review A B``, :func:`compare_logs`): any pairing of the project's
MCAP logs, CSV logs and the shipped real-AERO logs (``real-aero:NAME``), compared on every channel both
have (:data:`PAIR_CHANNELS`: the measured angles and rates, the reference, the applied or commanded
voltages, rotor speeds) over the overlap of their time spans, on A's sample times, B interpolated onto
them where the two were sampled apart. The result (:class:`LogPair`) is drawn and written by
:mod:`twin.present.log_pair`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from twin.core.errors import UserError
from twin.core.summary import is_vehicle_log, summarize, summarize_vehicle
from twin.io.log.reader import read_log
from twin.io.reallogs.csvlog import APPLIED, COMMANDED
from twin.io.reallogs.load import load_log
from twin.io.reallogs.mcaplog import MEASURED_CHANNELS, read_mcap
from twin.io.reallogs.reallog import REFERENCE_COLUMNS, VIRTUAL_COLUMNS
from twin.io.reallogs.shipped import PREFIX


def run_facts(contents) -> tuple[float | None, bool]:
    """``(wall_time_s, completed)`` of the run a log holds (see the module docstring)."""
    stored = contents.end.get("summary")
    meta = contents.recording.meta
    if isinstance(stored, dict) and "wall_time_s" in stored and "completed" in stored:
        return stored["wall_time_s"], bool(stored["completed"])
    steps = contents.recording.data.shape[0]
    expected = None
    if meta.get("duration_s") is not None and meta.get("control_rate_hz") is not None:
        expected = int(round(float(meta["duration_s"]) * float(meta["control_rate_hz"])))
    completed = bool(contents.end) and (expected is None or steps == expected)
    return contents.end.get("wall_time_s"), completed


@dataclass
class LogReview:
    """A log's summary recomputed from its steps, beside what the run stored (:func:`review`).

    Attributes
    ----------
    summary : dict
        :func:`twin.core.summary.summarize` of the log's recording (or ``summarize_vehicle`` of a
        vehicle's log).
    recording : twin.core.recording.Recording
        The steps and metadata the log holds.
    title : str
        What the run was, for figure titles: scenario, controller and plant (or the vehicle's plant and set).
    stored_summary : dict or None
        The summary the run stored at its end, if any (a vehicle's log stores counters: None).
    matches_stored : bool or None
        Whether ``summary`` equals ``stored_summary`` as JSON would store them (None without one).
    """

    summary: dict
    recording: object
    title: str
    stored_summary: dict | None
    matches_stored: bool | None


def review(path) -> LogReview:
    """A run's summary from the log at ``path`` alone (the module docstring says how).

    Raises
    ------
    UserError
        If the log cannot be read (missing, not MCAP, cut short, not an aero-twin recording).
    """
    contents = read_log(path)
    rec = contents.recording
    stored = contents.end.get("summary")
    stored = stored if isinstance(stored, dict) else None
    vehicle = is_vehicle_log(rec)
    if vehicle:
        # the vehicle's side of a session: no reference, no controller; what it stored at its end
        # are its counters, not a run's summary, so there is nothing to compare with
        summary = summarize_vehicle(rec, counters=stored)
        stored = None
    else:
        wall, completed = run_facts(contents)
        rec.meta.setdefault("completed", completed)
        summary = summarize(rec, wall_time_s=wall)
    meta = rec.meta
    if vehicle:
        title = f"{Path(path).stem}: vehicle {meta.get('plant', '')} ({meta.get('params') or 'no parameter set'})"
    else:
        title = f"{meta.get('scenario', Path(path).stem)}, {meta.get('controller', 'run')} ({meta.get('plant', 'log')})"
    return LogReview(summary, rec, title, stored, None if stored is None else _same(summary, stored))


def _same(a: dict, b: dict) -> bool:
    """Equality of two summaries as JSON would store them (tuples and lists alike)."""
    return json.loads(json.dumps(a)) == json.loads(json.dumps(b))


# -- two logs side by side ------------------------------------------------------------------------------
# ``aero-twin review A B``: what two logs have in common, on A's time base, and how far apart they are.
# Channels are named as the real-log CSV columns name them (twin.io.reallogs): SI units, the unit in the name.

@dataclass(frozen=True)
class PairChannel:
    """One quantity two logs can share.

    Attributes
    ----------
    name : str
        The real-log column name (:mod:`twin.io.reallogs.csvlog`), SI unit in its suffix.
    label : str
        What it is, for tables and figure axes.
    unit : str
        Its SI unit.
    hold : bool
        A zero-order-hold signal (a voltage, held from its sample to the next): B is sampled at A's
        times as the value it held there, not interpolated between samples.
    """

    name: str
    label: str
    unit: str
    hold: bool = False


def _pair_channels() -> tuple[PairChannel, ...]:
    return (
        PairChannel("pitch_rad", "pitch (measured)", "rad"),
        PairChannel("yaw_rad", "yaw (measured)", "rad"),
        PairChannel("pitch_rate_rad_s", "pitch rate (measured)", "rad/s"),
        PairChannel("yaw_rate_rad_s", "yaw rate (measured)", "rad/s"),
        PairChannel(REFERENCE_COLUMNS[0], "pitch reference", "rad"),
        PairChannel(REFERENCE_COLUMNS[1], "yaw reference", "rad"),
        PairChannel(APPLIED[0], "main (pitch) rotor voltage, applied", "V", hold=True),
        PairChannel(APPLIED[1], "tail (yaw) rotor voltage, applied", "V", hold=True),
        PairChannel(COMMANDED[0], "main (pitch) rotor voltage, commanded", "V", hold=True),
        PairChannel(COMMANDED[1], "tail (yaw) rotor voltage, commanded", "V", hold=True),
        PairChannel("main_rotor_speed_rad_s", "main rotor speed", "rad/s"),
        PairChannel("tail_rotor_speed_rad_s", "tail rotor speed", "rad/s"),
        PairChannel(VIRTUAL_COLUMNS[0], "pitch virtual input", "rad/s^2", hold=True),
        PairChannel(VIRTUAL_COLUMNS[1], "yaw virtual input", "rad/s^2", hold=True),
    )


#: The quantities two logs are compared on, in table and figure order, by name.
PAIR_CHANNELS: dict[str, PairChannel] = {c.name: c for c in _pair_channels()}

#: A run log's channel (:mod:`twin.sim.rows`) behind each pair channel besides the measurements
#: (:data:`twin.io.reallogs.mcaplog.MEASURED_CHANNELS`): the applied and commanded voltages, the reference
#: and the rotor speeds of a rotor-fidelity plant.
_RUN_EXTRA = {"v_cmd_p": "v_main_cmd_V", "v_cmd_y": "v_tail_cmd_V", "ref_theta": "ref_pitch_rad",
              "ref_psi": "ref_yaw_rad", "v_p": "v_main_V", "v_y": "v_tail_V",
              "rotor.omega_main": "main_rotor_speed_rad_s", "rotor.omega_tail": "tail_rotor_speed_rad_s"}
#: Seconds within which two sample times are the same instant.
TIME_TOL_S = 1e-9


@dataclass
class LogSeries:
    """One log as the pair review reads it: its samples by pair channel and what it says it was.

    Attributes
    ----------
    spec : str
        As given (a path or ``real-aero:NAME``).
    kind : str
        ``aero-twin run log``, ``aero-twin vehicle log``, ``CSV log`` or ``shipped real-AERO log``.
    t : ndarray (n,)
        Sample times, s, as the log has them.
    channels : dict of str to ndarray (n,)
        By :data:`PAIR_CHANNELS` name, SI units.
    plant, params, controller, scenario : str or None
        What the log records of its run (None where it records nothing).
    description : str
    """

    spec: str
    kind: str
    t: np.ndarray
    channels: dict
    plant: str | None = None
    params: str | None = None
    controller: str | None = None
    scenario: str | None = None
    description: str = ""

    @property
    def label(self) -> str:
        """One line naming the log and what ran: its plant, parameter set and controller where recorded."""
        if self.plant is None and self.params is None and self.controller is None:
            what = f": {self.description}" if self.description else "; no plant, parameter set or controller recorded"
            return f"{self.spec} ({self.kind}{what})"
        scenario = f"{self.scenario}: " if self.scenario else ""
        return (f"{self.spec} ({scenario}{self.controller or 'no controller'} on {self.plant or 'an unnamed plant'}, "
                f"parameter set {self.params or 'not recorded'})")

    def facts(self) -> dict:
        """JSON-ready: what the log is and covers."""
        return {"log": self.spec, "kind": self.kind, "plant": self.plant, "params": self.params,
                "controller": self.controller, "scenario": self.scenario, "description": self.description,
                "t_start_s": float(self.t[0]), "t_end_s": float(self.t[-1]), "samples": int(self.t.size),
                "channels": [c for c in PAIR_CHANNELS if c in self.channels]}


def _controller_label(meta: dict) -> str | None:
    """The controller a run's metadata names; a learned policy with the callable it ran."""
    name = meta.get("controller")
    config = meta.get("controller_config")
    policy = config.get("policy") if isinstance(config, dict) else None
    return f"{name} ({policy})" if name and policy else name


def load_series(spec) -> LogSeries:
    """Read the log ``spec`` for a pair review.

    An ``.mcap`` file is read with :func:`twin.io.log.reader.read_log` (a run's log maps its measured
    angles and rates, applied and commanded voltages, reference and rotor speeds; a vehicle's log is
    read as :func:`twin.io.reallogs.mcaplog.read_mcap` reads it, its voltages moved to the rows they
    were applied from); anything else through :func:`twin.io.reallogs.load.load_log` (a CSV file or
    ``real-aero:NAME``, the shipped experiment's window).

    Raises
    ------
    UserError
        A missing or unreadable file, or one that is not a log (the sentence names it).
    """

    spec = str(spec)
    if spec.lower().endswith(".mcap") and not spec.startswith(PREFIX):
        rec = read_log(spec).recording
        meta = rec.meta
        facts = dict(plant=meta.get("plant", meta.get("backend")), params=meta.get("params"),
                     scenario=meta.get("scenario"))
        if is_vehicle_log(rec):
            log = read_mcap(spec)
            return LogSeries(spec, "aero-twin vehicle log", log.t, _reallog_channels(log), **facts,
                             description=log.description)
        mapping = {**MEASURED_CHANNELS, **_RUN_EXTRA}
        channels = {col: rec[ch].copy() for ch, col in mapping.items()
                    if ch in rec and np.isfinite(rec[ch]).any()}
        return LogSeries(spec, "aero-twin run log", rec.t.copy(), channels, controller=_controller_label(meta),
                         **facts)
    log = load_log(spec)
    kind = "shipped real-AERO log" if spec.startswith(PREFIX) else "CSV log"
    return LogSeries(spec, kind, log.t, _reallog_channels(log), description=log.description)


def _reallog_channels(log) -> dict:
    """A :class:`twin.io.reallogs.reallog.RealLog`'s columns by pair channel name."""
    volts = APPLIED if log.voltage_kind == "applied" else COMMANDED
    out = {volts[0]: log.volts[:, 0], volts[1]: log.volts[:, 1], **log.measured}
    for names, values in ((REFERENCE_COLUMNS, log.reference), (VIRTUAL_COLUMNS, log.virtual)):
        if values is not None:
            out.update({c: values[:, j] for j, c in enumerate(names)})
    return {k: np.asarray(v, dtype=float) for k, v in out.items() if k in PAIR_CHANNELS}


@dataclass(frozen=True)
class ChannelDifference:
    """How far apart A and B are on one channel, over the overlap.

    Attributes
    ----------
    channel : str
    unit : str
        SI, the unit of ``rms`` and ``max_abs``.
    rms : float or None
        ``sqrt(mean((A - B)^2))`` over A's samples in the overlap where both are finite.
    max_abs : float or None
        ``max |A - B|`` there, reached at ``t_max_abs_s`` (s, log time).
    t_max_abs_s : float or None
    samples : int
        The samples both had finite values at.
    resampled : str
        How B was put on A's times: ``none`` (same times), ``linear`` or ``hold`` (zero-order hold).
    """

    channel: str
    unit: str
    rms: float | None
    max_abs: float | None
    t_max_abs_s: float | None
    samples: int
    resampled: str

    def to_json(self) -> dict:
        return {"unit": self.unit, "rms": self.rms, "max_abs": self.max_abs, "t_max_abs_s": self.t_max_abs_s,
                "samples": self.samples, "resampled": self.resampled}


@dataclass
class LogPair:
    """Two logs compared: A, B, B on A's times over the overlap, and the differences per channel.

    Attributes
    ----------
    a, b : LogSeries
    t : ndarray (m,)
        A's sample times within the overlap of the two logs' spans, s.
    a_values, b_values : dict of str to ndarray (m,)
        A's samples there and B's put on them, per common channel, SI units.
    same_times : bool
        B was sampled at A's times exactly (no resampling).
    differences : dict of str to ChannelDifference
        Per common channel, in :data:`PAIR_CHANNELS` order.
    """

    a: LogSeries
    b: LogSeries
    t: np.ndarray
    a_values: dict
    b_values: dict
    same_times: bool
    differences: dict

    @property
    def overlap(self) -> tuple[float, float]:
        """First and last of A's sample times in the overlap, s."""
        return float(self.t[0]), float(self.t[-1])

    def time_basis(self) -> str:
        """In words: on which times the two were compared."""
        lo, hi = self.overlap
        if self.same_times:
            return (f"A's sample times over the overlap {lo:g}..{hi:g} s, which B shares: no interpolation")
        return (f"A's sample times over the overlap {lo:g}..{hi:g} s, B interpolated onto them (linearly; "
                f"voltages and virtual inputs as the value B held at each time, zero-order hold)")

    def to_json(self) -> dict:
        """What ``differences.json`` holds (SI units; each channel names its unit)."""
        lo, hi = self.overlap
        return {"a": self.a.facts(), "b": self.b.facts(), "overlap_s": [lo, hi], "samples": int(self.t.size),
                "time_basis": self.time_basis(), "interpolated": not self.same_times,
                "difference": "A - B",
                "channels": {k: d.to_json() for k, d in self.differences.items()},
                "only_in_a": [c for c in PAIR_CHANNELS if c in self.a.channels and c not in self.b.channels],
                "only_in_b": [c for c in PAIR_CHANNELS if c in self.b.channels and c not in self.a.channels]}


def _on_times(t_from: np.ndarray, y: np.ndarray, t: np.ndarray, hold: bool) -> np.ndarray:
    """``y`` sampled at ``t_from`` put on the times ``t`` (inside its span): linear, or zero-order hold."""
    if hold:
        i = np.searchsorted(t_from, t + TIME_TOL_S, side="right") - 1
        return y[np.clip(i, 0, t_from.size - 1)]
    return np.interp(t, t_from, y)


def compare_logs(spec_a, spec_b) -> LogPair:
    """Compare the logs ``spec_a`` (A) and ``spec_b`` (B) on every channel both have.

    The comparison runs over the overlap of the two time spans (log time as each log has it), on A's
    sample times there; B is put on them by linear interpolation, voltages (held signals) by the value
    held at each time; where the two share their sample times nothing is interpolated.

    Raises
    ------
    UserError
        A log that cannot be read, two logs with no channel in common or whose times do not overlap.
    """
    a, b = load_series(spec_a), load_series(spec_b)
    common = [c for c in PAIR_CHANNELS if c in a.channels and c in b.channels]
    if not common:
        raise UserError(f"'{a.spec}' ({', '.join(c for c in PAIR_CHANNELS if c in a.channels) or 'nothing'}) and "
                        f"'{b.spec}' ({', '.join(c for c in PAIR_CHANNELS if c in b.channels) or 'nothing'}) have "
                        f"no channel in common to compare.")
    lo, hi = max(a.t[0], b.t[0]), min(a.t[-1], b.t[-1])
    sel = (a.t >= lo - TIME_TOL_S) & (a.t <= hi + TIME_TOL_S)
    if hi < lo or sel.sum() < 2:
        raise UserError(f"'{a.spec}' covers {a.t[0]:g}..{a.t[-1]:g} s and '{b.spec}' {b.t[0]:g}..{b.t[-1]:g} s: "
                        f"their times do not overlap by two samples of '{a.spec}', so there is nothing to compare.")
    t = a.t[sel]
    b_sel = (b.t >= lo - TIME_TOL_S) & (b.t <= hi + TIME_TOL_S)
    same = bool(b_sel.sum() == t.size and np.all(np.abs(b.t[b_sel] - t) <= TIME_TOL_S))
    a_values, b_values, diffs = {}, {}, {}
    for name in common:
        ch = PAIR_CHANNELS[name]
        ya = a.channels[name][sel]
        yb = b.channels[name][b_sel] if same else _on_times(b.t, b.channels[name], t, ch.hold)
        a_values[name], b_values[name] = ya, yb
        diffs[name] = _difference(ch, t, ya - yb, "none" if same else ("hold" if ch.hold else "linear"))
    return LogPair(a, b, t, a_values, b_values, same, diffs)


def _difference(ch: PairChannel, t: np.ndarray, d: np.ndarray, resampled: str) -> ChannelDifference:
    ok = np.isfinite(d)
    if not ok.any():
        return ChannelDifference(ch.name, ch.unit, None, None, None, 0, resampled)
    dd = np.abs(d[ok])
    i = int(np.argmax(dd))
    return ChannelDifference(ch.name, ch.unit, float(np.sqrt(np.mean(dd * dd))), float(dd[i]), float(t[ok][i]),
                             int(ok.sum()), resampled)
