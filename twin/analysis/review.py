"""Offline review: a run's summary and paper-style figures recomputed from its MCAP log alone.

The summary is :func:`twin.core.summary.summarize` of the recording the log holds, so it equals the run's
own ``summary.json`` wherever that is a function of the recorded steps and metadata. Two entries are
facts about the run rather than its steps; they are taken from the log as follows:

``wall_time_s``
    from the summary the run stored at its end (``aero-twin.end``) if it stored one; else the
    recorder's own measure from ``begin`` to ``end`` (close to, not equal to, the loop's figure).
``completed``
    from the stored summary if any; else true exactly when the log ended cleanly with as many steps
    as the metadata's ``duration_s * control_rate_hz`` (what :func:`twin.sim.loop.run_loop` runs).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from twin.io.log.reader import read_log


@dataclass
class ReviewResult:
    """What :func:`review_log` wrote and found."""

    summary: dict
    summary_path: Path
    figures: list
    out_dir: Path
    stored_summary: dict | None
    matches_stored: bool | None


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


def review_log(path, out_dir) -> ReviewResult:
    """Write ``out_dir/summary.json`` and the paper's figures from the log at ``path``.

    Raises
    ------
    UserError
        If the log cannot be read (missing, not MCAP, cut short, not an aero-twin recording).
    """
    from twin.present.plots import paper_figures
    from twin.core.summary import is_vehicle_log, summarize, summarize_vehicle, write_summary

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
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    summary_path = out / "summary.json"
    write_summary(summary, summary_path)
    meta = rec.meta
    if vehicle:
        title = f"{Path(path).stem}: vehicle {meta.get('plant', '')} ({meta.get('params') or 'no parameter set'})"
    else:
        title = f"{meta.get('scenario', Path(path).stem)}, {meta.get('controller', 'run')} ({meta.get('plant', 'log')})"
    figures = list(paper_figures(rec, out, title).values()) if rec.data.shape[0] else []
    return ReviewResult(summary, summary_path, figures, out, stored,
                        None if stored is None else _same(summary, stored))


def _same(a: dict, b: dict) -> bool:
    """Equality of two summaries as JSON would store them (tuples and lists alike)."""
    import json
    return json.loads(json.dumps(a)) == json.loads(json.dumps(b))
