"""Figures of the real-stand work: a log's measurements overlaid with one or more predictions.

Used by ``replay`` (one prediction), ``calibrate`` (fit and held-out experiments) and the
real-stand section of ``validate`` (several models side by side). Angles and body rates are shown
in degrees and deg/s (an edge); rotor speeds in rad/s.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from twin.core.units import deg  # noqa: E402
from twin.io.reallogs.reallog import STATE_COLUMNS  # noqa: E402

LABELS = {"pitch_rad": ("pitch", "deg", deg), "yaw_rad": ("yaw", "deg", deg),
          "pitch_rate_rad_s": ("pitch rate", "deg/s", deg), "yaw_rate_rad_s": ("yaw rate", "deg/s", deg),
          "main_rotor_speed_rad_s": ("main rotor speed", "rad/s", lambda x: x),
          "tail_rotor_speed_rad_s": ("tail rotor speed", "rad/s", lambda x: x)}
STYLES = ({"color": "tab:blue"}, {"color": "tab:orange", "linestyle": "--"}, {"color": "tab:green", "linestyle": "-."},
          {"color": "tab:red", "linestyle": ":"}, {"color": "tab:purple"}, {"color": "tab:brown", "linestyle": "--"})


def overlay(log, predictions: dict, path: Path, title: str) -> Path:
    """One panel per measured column plus the voltages: measured in black, each prediction in colour.

    Parameters
    ----------
    log : twin.io.reallogs.reallog.RealLog
    predictions : dict of str to dict
        Label -> {column: array at ``log.t``} (as :attr:`twin.analysis.replay.ReplayResult.predicted`).
    path : Path
        PNG to write.
    title : str
    """
    cols = [c for c in STATE_COLUMNS if c in log.measured]
    n = len(cols) + 1
    fig, axes = plt.subplots(n, 1, figsize=(9, 1.9 * n + 0.6), sharex=True, squeeze=False)
    axes = axes[:, 0]
    for ax, col in zip(axes, cols):
        name, unit, conv = LABELS[col]
        ax.plot(log.t, conv(log.measured[col]), color="black", linewidth=1.1, label="measured")
        for (label, pred), style in zip(predictions.items(), STYLES):
            y = np.asarray(pred.get(col, np.full(len(log.t), np.nan)))
            if np.isfinite(y).any():
                ax.plot(log.t, conv(y), linewidth=1.0, label=label, **style)
        ax.set_ylabel(f"{name} [{unit}]")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="best", fontsize=8)
    ax = axes[-1]
    ax.plot(log.t, log.volts[:, 0], label="main", color="tab:gray")
    ax.plot(log.t, log.volts[:, 1], label="tail", color="tab:olive", linestyle="--")
    ax.set_ylabel(f"volts ({log.voltage_kind}) [V]")
    ax.set_xlabel("log time [s]")
    ax.legend(loc="best", fontsize=8)
    ax.grid(alpha=0.3)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return Path(path)
