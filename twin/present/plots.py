"""Paper-style figures from recordings (PNG, headless).

The paper's figures: tracking (Figs. 2, 7, 13), pitch gains (3, 8, 14), yaw gains (4, 9, 15),
disturbance estimates (5, 10, 16) and input voltages (6, 11, 17). Tracking overlays use the paper's
styles: desired black dashed, learning green solid, LQR magenta dotted, PID cyan dash-dot.
Angles in degrees (an edge).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from twin.core.recording import Recording  # noqa: E402
from twin.core.units import deg  # noqa: E402

#: Line style per controller, as in the paper's tracking figures.
STYLE = {
    "desired": dict(color="black", linestyle="--", linewidth=1.2, label="desired"),
    "learning": dict(color="green", linestyle="-", linewidth=1.4, label="learning"),
    "lqr": dict(color="magenta", linestyle=":", linewidth=1.6, label="LQR"),
    "pid": dict(color="cyan", linestyle="-.", linewidth=1.4, label="PID"),
}

#: The five figure kinds, in the paper's order, with the file stem each is saved under.
KINDS = ("tracking", "gains_pitch", "gains_yaw", "disturbance", "voltage")


def _style(name: str) -> dict:
    return STYLE.get(name, dict(linestyle="-", label=name))


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def tracking_figure(recs: dict[str, Recording], path: Path, title: str) -> Path:
    """Pitch and yaw against their references for one or more controllers."""
    fig, axes = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True)
    first = next(iter(recs.values()))
    for ax, ch, ref, label in ((axes[0], "theta", "ref_theta", "pitch θ [deg]"),
                               (axes[1], "psi", "ref_psi", "yaw ψ [deg]")):
        for name, rec in recs.items():
            y = rec["meas_" + ch] if np.isnan(rec[ch][0]) else rec[ch]
            ax.plot(rec.t, deg(y), **_style(name))
        if ref in first:                    # a vehicle's own log has no reference
            ax.plot(first.t, deg(first[ref]), **STYLE["desired"])
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8, ncol=4)
    axes[1].set_xlabel("time [s]")
    axes[0].set_title(title)
    return _save(fig, path)


def gains_figure(rec: Recording, axis: str, path: Path, title: str) -> Path | None:
    """The learned gains k1, k2 of one axis ('p' or 'y'); None if the run has none."""
    c = rec.prefixed("ctrl.")
    k1, k2 = c.get(f"k_{axis}1"), c.get(f"k_{axis}2")
    if k1 is None or k2 is None:
        return None
    fig, ax = plt.subplots(figsize=(8, 3.5))
    ax.plot(rec.t, k1, color="tab:blue", label=f"k_{axis}1")
    ax.plot(rec.t, k2, color="tab:red", linestyle="--", label=f"k_{axis}2")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("gain")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title)
    return _save(fig, path)


def disturbance_figure(rec: Recording, path: Path, title: str) -> Path | None:
    """The disturbance estimates d_hat (rad/s^2) with the imposed acceleration disturbance."""
    c = rec.prefixed("ctrl.")
    if "dhat_p" not in c:
        return None
    fig, ax = plt.subplots(figsize=(8, 3.5))
    ax.plot(rec.t, c["dhat_p"], color="tab:blue", label="d̂ pitch")
    ax.plot(rec.t, c["dhat_y"], color="tab:red", linestyle="--", label="d̂ yaw")
    d = rec.meta.get("disturbance") or {}
    if d.get("kind") == "acceleration" and (d.get("pitch") or d.get("yaw")):
        for val, col in ((d.get("pitch", 0.0), "tab:blue"), (d.get("yaw", 0.0), "tab:red")):
            ax.axhline(val, color=col, linewidth=0.8, alpha=0.5, linestyle=":")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("estimate [rad/s²]")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title)
    return _save(fig, path)


def voltage_figure(recs: dict[str, Recording], path: Path, title: str) -> Path:
    """Applied input voltages V_p, V_y."""
    fig, axes = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    for ax, ch, label in ((axes[0], "v_p", "V_p [V]"), (axes[1], "v_y", "V_y [V]")):
        for name, rec in recs.items():
            ax.plot(rec.t, rec[ch], **_style(name))
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8, ncol=3)
    axes[1].set_xlabel("time [s]")
    axes[0].set_title(title)
    return _save(fig, path)


def paper_figures(rec: Recording, out_dir: Path, title: str, prefix: str = "") -> dict[str, Path]:
    """The paper's five figures for one run, as PNG files in ``out_dir``; keyed by :data:`KINDS`."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    name = rec.meta.get("controller", "run")
    figs = {
        "tracking": tracking_figure({name: rec}, out_dir / f"{prefix}tracking.png", f"{title}: trajectory tracking"),
        "gains_pitch": gains_figure(rec, "p", out_dir / f"{prefix}gains_pitch.png", f"{title}: pitch gains"),
        "gains_yaw": gains_figure(rec, "y", out_dir / f"{prefix}gains_yaw.png", f"{title}: yaw gains"),
        "disturbance": disturbance_figure(rec, out_dir / f"{prefix}disturbance.png",
                                          f"{title}: estimated disturbances"),
        "voltage": voltage_figure({name: rec}, out_dir / f"{prefix}voltage.png", f"{title}: input voltages"),
    }
    return {k: v for k, v in figs.items() if v is not None}


def comparison_figures(recs: dict[str, Recording], out_dir: Path, title: str, prefix: str = "") -> dict[str, Path]:
    """The paper's figures for several controllers on one scenario: overlays, and the learning
    controller's gains and estimates where it is among them."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    figs = {
        "tracking": tracking_figure(recs, out_dir / f"{prefix}tracking.png", f"{title}: trajectory tracking"),
        "voltage": voltage_figure(recs, out_dir / f"{prefix}voltage.png", f"{title}: input voltages"),
    }
    if "learning" in recs:
        lr = recs["learning"]
        figs["gains_pitch"] = gains_figure(lr, "p", out_dir / f"{prefix}gains_pitch.png", f"{title}: pitch gains")
        figs["gains_yaw"] = gains_figure(lr, "y", out_dir / f"{prefix}gains_yaw.png", f"{title}: yaw gains")
        figs["disturbance"] = disturbance_figure(lr, out_dir / f"{prefix}disturbance.png",
                                                 f"{title}: estimated disturbances")
    return {k: figs[k] for k in KINDS if figs.get(k) is not None}
