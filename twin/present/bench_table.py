"""The benchmark's document as a plain-text table (what ``aero-twin bench`` prints), and as JSON."""

from __future__ import annotations

import json
from pathlib import Path


def table(doc: dict) -> str:
    """The figures as a plain-text table (what ``aero-twin bench`` prints and the README shows)."""
    rows = [("figure", "measured", "target", "")]

    def fmt(x):
        return "null" if x is None else f"{x:.3g}"

    for key in ("single_run_ratio", "stand_single_run_ratio", "logging_overhead", "peer_speedup",
                "batch_efficiency", "rotor_batch_efficiency", "rotor_vector_env_efficiency"):
        if key in doc:
            rows.append((key, fmt(doc.get(key)), doc["targets"].get(key, ""), _mark(doc["met"].get(key))))
    for n, v in doc.get("batch_rollout_seconds_per_s", {}).items():
        rows.append((f"batch_rollout_seconds_per_s[n={n}]", fmt(v), "", ""))
    for name, v in doc.get("controller_update_us", {}).items():
        rows.append((f"controller_update_us[{name}]", fmt(v), "", ""))
    for key in ("mavlink_lockstep_realtime_factor", "mavlink_lockstep_floor_us", "mavlink_bridge_us_per_step",
                "mavlink_bridge_over_floor", "mavlink_realtime_p99_latency_ms", "foxglove_realtime_p99_latency_ms",
                "render_fps"):
        if key in doc:
            rows.append((key, fmt(doc.get(key)), doc["targets"].get(key, ""), _mark(doc["met"].get(key))))
    for n, v in doc.get("env_steps_per_s", {}).items():
        rows.append((f"env_steps_per_s[{n}]", fmt(v), "", ""))
    if "single_env_steps_per_s" in doc:
        rows.append(("single_env_steps_per_s", fmt(doc["single_env_steps_per_s"]), "", ""))
    if "vector_env_efficiency" in doc or "gym" in doc.get("unavailable", {}):
        key = "vector_env_efficiency"
        rows.append((key, fmt(doc.get(key)), doc["targets"].get(key, ""), _mark(doc["met"].get(key))))
    for name, r in doc.get("stand_closed_loop", {}).items():
        rows.append((f"stand_closed_loop[{r['controller']}] pitch/yaw RMS rad", f"{r['pitch_rms_rad']:.3g}/"
                     f"{r['yaw_rms_rad']:.3g}", "", ""))
    for key in ("stand_closed_loop_worst_pitch_rms_rad", "stand_closed_loop_worst_yaw_rms_rad",
                "stand_closed_loop_worst_steady_volts_gap_V"):
        if key in doc:
            rows.append((key, fmt(doc.get(key)), doc["targets"].get(key, ""), _mark(doc["met"].get(key))))
    w = [max(len(r[i]) for r in rows) for i in range(4)]
    lines = ["  ".join(r[i].ljust(w[i]) for i in range(4)).rstrip() for r in rows]
    lines.insert(1, "  ".join("-" * w[i] for i in range(3)))
    m = doc["machine"]
    lines.append("")
    lines.append(f"machine: {m['cpu']}, {m['nproc']} cores, Python {m['python']}, numpy {m['numpy']}, "
                 f"MuJoCo {m['mujoco']}, python-control {m['python_control']}"
                 + (" (quick run: rough figures)" if doc.get("quick") else ""))
    if doc.get("mavlink_lockstep_verdict"):
        lines.append(f"mavlink lockstep: {doc['mavlink_lockstep_verdict']}")
    for key, why in doc.get("unavailable", {}).items():
        lines.append(f"{key}: null, {why}")
    return "\n".join(lines)


def _mark(met) -> str:
    return "" if met is None else ("met" if met else "missed")


def write_json(doc: dict, path: Path) -> Path:
    """Write ``doc`` as indented JSON (atomic)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(doc, indent=2, default=float) + "\n")
    tmp.replace(path)
    return path
