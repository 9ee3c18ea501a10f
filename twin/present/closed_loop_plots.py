"""Figures of a closed-loop replay: the stand and its twin under the same controller, on the same axes.

Like the source thesis' figures of its real runs: the angles against the reference, the control
voltages, and the phase portraits (error against its rate) per axis. Angles in degrees (an edge).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from twin.core.units import deg  # noqa: E402

STAND = {"color": "black", "linewidth": 1.1}
TWIN = {"color": "tab:orange", "linewidth": 1.0, "linestyle": "--"}
REF = {"color": "tab:gray", "linewidth": 0.8, "linestyle": ":"}
AXES = (("pitch", "pitch_rad", "pitch_rate_rad_s", 0), ("yaw", "yaw_rad", "yaw_rate_rad_s", 1))


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return Path(path)


def angles(res, path: Path, title: str, twin_label: str = "twin") -> Path:
    """Pitch and yaw of the stand and of the twin against the reference, deg."""
    log, t = res.log, res.t
    fig, axs = plt.subplots(2, 1, figsize=(9, 5.6), sharex=True)
    for ax, (name, col, _, j) in zip(axs, AXES):
        ax.plot(t, deg(log.reference[:, j]), label="reference", **REF)
        ax.plot(t, deg(log.measured[col]), label="stand", **STAND)
        ax.plot(t, deg(res.predicted[col]), label=twin_label, **TWIN)
        ax.set_ylabel(f"{name} [deg]")
        ax.grid(alpha=0.3)
    axs[0].legend(loc="best", fontsize=8)
    axs[-1].set_xlabel("log time [s]")
    fig.suptitle(title, fontsize=10)
    return _save(fig, path)


def control(res, path: Path, title: str, twin_label: str = "twin") -> Path:
    """The voltages the stand's and the twin's controllers commanded, V (the amplifier clips at the plant's limit)."""
    log, t = res.log, res.t
    fig, axs = plt.subplots(2, 1, figsize=(9, 5.6), sharex=True)
    for ax, (name, col, j) in zip(axs, (("main rotor", "v_main_V", 0), ("tail rotor", "v_tail_V", 1))):
        ax.plot(t, log.volts[:, j], label="stand", **STAND)
        ax.plot(t, res.predicted[col], label=twin_label, **TWIN)
        ax.set_ylabel(f"{name} [V]")
        ax.grid(alpha=0.3)
    axs[0].legend(loc="best", fontsize=8)
    axs[-1].set_xlabel("log time [s]")
    fig.suptitle(title, fontsize=10)
    return _save(fig, path)


def phase(res, path: Path, title: str, twin_label: str = "twin") -> Path:
    """Phase portraits per axis: the error ``angle - reference`` (deg) against its rate (deg/s)."""
    log = res.log
    fig, axs = plt.subplots(1, 2, figsize=(10, 4.4))
    for ax, (name, col, rcol, j) in zip(axs, AXES):
        ref = log.reference[:, j]
        ax.plot(deg(log.measured[col] - ref), deg(log.measured[rcol]), label="stand", **STAND)
        ax.plot(deg(res.predicted[col] - ref), deg(res.predicted[rcol]), label=twin_label, **TWIN)
        ax.axhline(0.0, color="gray", linewidth=0.5)
        ax.axvline(0.0, color="gray", linewidth=0.5)
        ax.set_xlabel(f"{name} error [deg]")
        ax.set_ylabel(f"{name} rate [deg/s]")
        ax.set_title(name, fontsize=9)
        ax.grid(alpha=0.3)
    axs[0].legend(loc="best", fontsize=8)
    fig.suptitle(title, fontsize=10)
    return _save(fig, path)


def all_figures(res, out: Path, stem: str, title: str, twin_label: str = "twin") -> list[Path]:
    """The three figures as ``{stem}-angles.png``, ``{stem}-control.png``, ``{stem}-phase.png`` in ``out``."""
    out = Path(out)
    return [angles(res, out / f"{stem}-angles.png", title, twin_label),
            control(res, out / f"{stem}-control.png", title, twin_label),
            phase(res, out / f"{stem}-phase.png", title, twin_label)]

