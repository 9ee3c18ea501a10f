"""The files of ``aero-twin sweep``: ``draws.csv`` written chunk by chunk (:class:`DrawsTable`), the
record a resumed sweep continues from (``sweep.json``), ``summary.json`` and the figures.

``draws.csv`` has one row per draw: ``draw``, the numbers it ran with (a column per drawn number: the
parameter set's in SI, the scenario's and the controller's in its file's units, ``pid.omega[0]``),
then :data:`twin.analysis.sweep.FIGURES` and the controller's ``final_*``. Rows are appended a chunk
at a time, in the draws' order, and flushed: a killed sweep leaves every finished chunk's rows, and at
worst a part of the chunk being written, which ``--resume`` cuts off (:func:`finished_rows`).

The figures draw the draws the statistics keep (every draw up to
:data:`twin.analysis.sweep_stats.KEEP`, else every ``s``-th): the error distribution, the error
against each drawn number (at most :data:`SCATTER_MAX` points a panel) and the worst draws' errors
over time, each re-run alone.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import warnings
from pathlib import Path

import numpy as np

from twin.analysis.sweep import FIGURES, SweepPlan, SweepResult, controller_label
from twin.analysis.sweep_draws import Normal, draw_scenarios, draw_sets, is_scenario_field
from twin.analysis.sweep_stats import SweepStats
from twin.core.errors import UserError
from twin.core.params import FLAT_UNITS as UNITS
from twin.core.params import ParamSet
from twin.core.units import deg
from twin.plants.plant_registry import make_plant
from twin.sim.experiment import controller_for
from twin.sim.loop import run_loop
from twin.sim.scenarios import Scenario

#: The record of a sweep in its ``--out``: what it runs, its chunks, its nominal rollout, whether it finished.
STATE = "sweep.json"
#: The table a sweep in which every draw failed leaves its rows in (``draws.csv`` would look like a result).
FAILED_TABLE = "draws-failed.csv"
#: The most points a panel of the error-against-parameter figure draws.
SCATTER_MAX = 20_000


def figure_names(metrics) -> list[str]:
    """The figures' columns of ``draws.csv``, in order: :data:`FIGURES`, then ``final_*``."""
    return [k for k in FIGURES if k in metrics] + [k for k in metrics if k.startswith("final_")]


def header(columns: list, figures: list[str]) -> list[str]:
    """The header row of ``draws.csv``."""
    return ["draw"] + [c.name for c in columns] + list(figures)


def rows_text(draws, values: np.ndarray, metrics: dict, figures: list[str]) -> str:
    """Rows of ``draws.csv`` as text (numbers as ``repr`` writes them: read back exactly)."""
    buf = io.StringIO()
    w = csv.writer(buf)
    cols = [np.asarray(metrics[k], dtype=float) for k in figures]
    for r, i in enumerate(draws):
        w.writerow([int(i)] + [repr(float(x)) for x in values[r]] + [repr(float(c[r])) for c in cols])
    return buf.getvalue()


class DrawsTable:
    """``draws.csv``, appended a chunk at a time and flushed after each.

    Parameters
    ----------
    path : Path
    head : list of str
        The header (:func:`header`), written unless ``append``.
    append : bool
        Continue an existing table (:func:`finished_rows` has cut it to whole chunks).
    """

    def __init__(self, path: Path, head: list[str], append: bool = False):
        self.path = Path(path)
        self.figures = head[head.index("rms_error_deg_total"):] if "rms_error_deg_total" in head else []
        self._fh = open(self.path, "a" if append else "w", newline="")
        if not append:
            csv.writer(self._fh).writerow(head)
            self._fh.flush()

    def write(self, draws, values: np.ndarray, metrics: dict) -> int:
        """Append the rows of a chunk and flush them; returns the bytes written."""
        text = rows_text(draws, values, metrics, self.figures)
        self._fh.write(text)
        self._fh.flush()
        return len(text)

    def close(self) -> None:
        """Close the file (its rows are already flushed)."""
        self._fh.close()


def write_table(path: Path, variations: list, values: np.ndarray, metrics: dict) -> Path:
    """``draws.csv`` of a sweep held in memory, at once: ``draw``, the drawn numbers (``variations``: the
    columns of ``values``), then :data:`FIGURES` and ``final_*``."""
    figures = figure_names(metrics)
    table = DrawsTable(path, header(variations, figures))
    table.write(range(values.shape[0]), values, metrics)
    table.close()
    return Path(path)


# -- resuming --------------------------------------------------------------------------------------------
def read_state(out: Path) -> dict | None:
    """The record :data:`STATE` of the sweep in ``out`` (None if there is none).

    Raises
    ------
    UserError
        If it cannot be read.
    """
    path = Path(out) / STATE
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise UserError(f"{path} cannot be read ({exc}); it is not the record of a sweep.") from None


def write_state(out: Path, state: dict) -> Path:
    """Write the record :data:`STATE` (whole, then renamed: a kill leaves the old one or the new one)."""
    path = Path(out) / STATE
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(state, indent=2) + "\n")
    os.replace(tmp, path)
    return path


def finished_rows(path: Path, head: list[str], layout) -> int:
    """The draws of the whole chunks in a killed sweep's ``draws.csv``; what follows them (a chunk cut
    short, half a row) is cut off the file, so appending continues it.

    Raises
    ------
    UserError
        If the table's header is not ``head`` or its rows are not the draws in order.
    """
    path = Path(path)
    if not path.is_file():
        return 0
    with open(path, "rb+") as fh:
        first = fh.readline()
        if next(csv.reader([first.decode(errors="replace")]), None) != head or not first.endswith(b"\n"):
            raise UserError(f"{path}: its header is not the one this sweep writes; it is not this sweep's table.")
        ends = [fh.tell()]                     # ends[i]: the offset after row i - 1
        for line in fh:
            if not line.endswith(b"\n"):
                break
            cells = line.split(b",")
            if len(cells) != len(head) or cells[0] != str(len(ends) - 1).encode():
                break
            ends.append(ends[-1] + len(line))
        rows = len(ends) - 1
        done = layout.chunks_done(rows)
        keep = layout.chunk(done - 1).stop if done else 0
        fh.truncate(ends[keep])
    return keep


def read_rows(path: Path, ncols: int, figures: list[str], block: int = 4096):
    """The rows of ``draws.csv`` in blocks: ``(draws, values, metrics)`` as :meth:`SweepStats.add` takes them."""
    with open(path, newline="") as fh:
        reader = csv.reader(fh)
        next(reader)
        buf: list = []
        for row in reader:
            buf.append(row)
            if len(buf) == block:
                yield _parse(buf, ncols, figures)
                buf = []
        if buf:
            yield _parse(buf, ncols, figures)


def _parse(rows: list, ncols: int, figures: list[str]):
    a = np.array([[float(x) for x in r] for r in rows])
    return (a[:, 0].astype(int), a[:, 1:1 + ncols], {k: a[:, 1 + ncols + j] for j, k in enumerate(figures)})


# -- the summary and the figures -------------------------------------------------------------------------
def write_report(plan: SweepPlan, stats: SweepStats, summary: dict, nominal: dict, out: Path, files: dict) -> dict:
    """Write the figures and ``summary.json`` of a sweep to ``out``; ``files`` (the table's path by kind) gains
    theirs, and is returned."""
    out = Path(out)
    sc = plan.scenario
    title = (f"{sc.name}, {controller_label(sc, plan.controller)} on {plan.plant}, parameter set "
             f"{plan.nominal.name}, {plan.n} draws")
    idx, values, metrics = stats.kept()
    note = "" if stats.exact else f" (every {stats.stride}th draw)"
    files["error_distribution"] = distribution_figure(metrics, nominal, out / "error_distribution.png", title + note)
    files["error_vs_parameters"] = parameter_figure(plan.columns, values, metrics, out / "error_vs_parameters.png",
                                                    title + note)
    worst = [int(i) for i in stats.top_idx]
    sets = draw_sets(plan.nominal, plan.columns, stats.top_values, indices=worst)
    scens = draw_scenarios(sc, plan.columns, stats.top_values, indices=worst) or [sc] * len(worst)
    files["worst_draws"] = worst_figure(scens, plan.controller, plan.plant, plan.belief, sets, worst, plan.duration,
                                        out / "worst_draws.png", title)
    summary["files"] = {k: Path(p).name for k, p in files.items()}
    path = out / "summary.json"
    path.write_text(json.dumps(summary, indent=2) + "\n")
    files["summary"] = path
    return files


def write_outputs(result: SweepResult, sc: Scenario, controller: str, plant: str, variations: list,
                  out: Path, params: str | None = None, controller_params: str | None = None) -> dict:
    """Write a sweep held in memory (:func:`twin.analysis.sweep.run_sweep`): the table, the summary and the
    figures to ``out``; returns the paths by kind.

    ``result`` carries what it ran (its plan: the draws' columns, the scenario as swept, the sets);
    ``sc``, ``controller``, ``plant``, ``variations``, ``params`` and ``controller_params`` are the
    caller's words for the same and are not needed by a result of :func:`run_sweep`.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    plan = result.plan
    files = {"table": write_table(out / "draws.csv", plan.columns, result.values, result.metrics)}
    result.files = write_report(plan, result.stats, result.summary, result.nominal, out, files)
    return result.files


# -- figures (degrees: an edge) -------------------------------------------------------------------------
def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    _plt().close(fig)
    return path


def distribution_figure(metrics: dict, nominal: dict, path: Path, title: str) -> Path:
    """Histograms of the RMS tracking error (second half) on pitch and yaw, the nominal draw marked."""
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6))
    for ax, key, label in ((axes[0], "rms_error_deg_pitch", "pitch"), (axes[1], "rms_error_deg_yaw", "yaw")):
        x = metrics[key][np.isfinite(metrics[key])]
        if x.size:
            ax.hist(x, bins=min(50, max(5, int(np.sqrt(x.size)))), color="tab:blue", alpha=0.8)
        if nominal.get(key) is not None and math.isfinite(nominal[key]):
            ax.axvline(nominal[key], color="black", linestyle="--", linewidth=1.2, label="nominal")
            ax.legend(fontsize=8)
        ax.ticklabel_format(axis="x", useOffset=False)
        ax.set_xlabel(f"RMS {label} error, 2nd half [deg]")
        ax.set_ylabel("draws")
        ax.grid(True, alpha=0.3)
    fig.suptitle(f"{title}: error distribution", fontsize=10)
    return _save(fig, path)


def parameter_figure(variations: list, values: np.ndarray, metrics: dict, path: Path, title: str) -> Path:
    """The RMS errors of the draws against each drawn number (one panel per column of ``values``:
    ``variations``, a :class:`twin.analysis.sweep_draws.Variation` or ``Normal`` each), at most
    :data:`SCATTER_MAX` draws."""
    plt = _plt()
    from matplotlib.ticker import MaxNLocator, ScalarFormatter
    step = max(1, math.ceil(values.shape[0] / SCATTER_MAX))
    values = values[::step]
    pitch, yaw = metrics["rms_error_deg_pitch"][::step], metrics["rms_error_deg_yaw"][::step]
    k = len(variations)
    cols = min(3, k)
    rows = math.ceil(k / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.3 * rows), squeeze=False)
    for j, v in enumerate(variations):
        ax = axes[j // cols][j % cols]
        ax.scatter(values[:, j], pitch, s=6, color="tab:blue", alpha=0.6, label="pitch")
        ax.scatter(values[:, j], yaw, s=6, color="tab:red", alpha=0.6, label="yaw")
        if isinstance(v, Normal):
            ax.set_xlabel(v.label())
        else:
            unit = "" if is_scenario_field(v.name) else f" [{UNITS[v.name]}]"
            ax.set_xlabel(f"{v.name}{unit} (±{100 * v.fraction:g} %)")
        ax.set_ylabel("RMS error, 2nd half [deg]")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
        # a few ticks, small numbers in powers of ten (h_cm's 0.00355 ... labels ran into each other)
        ax.xaxis.set_major_locator(MaxNLocator(nbins=4))
        fmt = ScalarFormatter(useMathText=True)
        fmt.set_powerlimits((-2, 3))
        ax.xaxis.set_major_formatter(fmt)
    for j in range(k, rows * cols):
        axes[j // cols][j % cols].set_visible(False)
    shown = "" if step == 1 else f" (every {step}th drawn)"
    fig.suptitle(f"{title}: error against each varied number{shown}", fontsize=10)
    return _save(fig, path)


def worst_figure(scens: list[Scenario], controller: str, plant: str, belief: ParamSet, sets: list[ParamSet],
                 draws: list[int], duration: float, path: Path, title: str) -> Path:
    """Tracking errors over time of the worst draws, each re-run alone through :func:`twin.sim.loop.run_loop`
    (draw ``draws[k]``: the parameter set ``sets[k]`` in the scenario ``scens[k]``)."""

    plt = _plt()
    fig, axes = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True)
    for p, sc, i in zip(sets, scens, draws):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            single = make_plant(plant, p, control_period=sc.control_period, disturbance=sc.disturbance,
                                realism=sc.realism, changes=sc.added_disturbances)
            try:
                rec = run_loop(single, controller_for(sc, controller, belief, sc.control_period), sc.reference,
                               duration, initial_state=sc.initial_state).recording
            except (ValueError, RuntimeError):  # a draw that fails alone too: nothing to draw
                continue
            finally:
                single.close()
        axes[0].plot(rec.t, deg(rec["err_theta"]), linewidth=1.0, label=f"draw {i}")
        axes[1].plot(rec.t, deg(rec["err_psi"]), linewidth=1.0, label=f"draw {i}")
    axes[0].set_ylabel("pitch error [deg]")
    axes[1].set_ylabel("yaw error [deg]")
    axes[1].set_xlabel("time [s]")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize=7, ncol=5, loc="upper right")
    axes[0].set_title(f"{title}: worst draws", fontsize=10)
    return _save(fig, path)
