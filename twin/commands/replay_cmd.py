"""``aero-twin replay LOG --params NAME --out DIR``: a real log's voltages on the twin, open loop."""

from __future__ import annotations

import argparse
import json
import sys

from twin.core import params as paramsets
from twin.commands.common import PLANT_KINDS
from twin.core.outputs import out_dir


def register(sub) -> None:
    p = sub.add_parser(
        "replay", help="run the twin open loop on a real log's voltages; replay.csv, summary.json, overlays",
        description="Replay a log on the twin: the logged voltages, held between samples, drive the plant open loop "
                    "from the log's first measured state (commands beyond the plant's voltage limit are clipped, as "
                    "the amplifier does). Writes DIR/replay.csv (the predicted state at the log's sample times), "
                    "DIR/summary.json (RMS and largest error of every measured column, and what ran) and "
                    "DIR/replay.png (measured against predicted). LOG is a CSV file (columns t_s, v_main_V, v_tail_V "
                    "or v_main_cmd_V, v_tail_cmd_V, and any of pitch_rad, yaw_rad, pitch_rate_rad_s, yaw_rate_rad_s, "
                    "main_rotor_speed_rad_s, tail_rotor_speed_rad_s), an aero-twin MCAP log (of 'run' or of "
                    "'vehicle --backend quanser'), or real-aero:NAME for a shipped measurement of a real AERO.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Shipped logs: real-aero:pitch_pulse, real-aero:yaw_pulse, real-aero:coupling_free_pitch,\n"
               "  real-aero:coupling_locked_pitch, real-aero:closed_loop_pd (and _pid, _continuous-finite-time, ...).\n"
               "Examples:\n"
               "  aero-twin replay real-aero:yaw_pulse --params quanser --out out/replay-yaw\n"
               "  aero-twin replay mystand.csv --params real-aero --plant analytic --out out/mine\n"
               "  aero-twin replay flight.mcap --params real-aero --start 2 --end 32 --out out/flight",
    )
    p.add_argument("log", metavar="LOG", help="CSV or MCAP file, or real-aero:NAME")
    p.add_argument("--params", default="quanser", metavar="NAME|FILE",
                   help=f"the twin's parameters: {', '.join(paramsets.BUILTIN)} or a TOML file (default: %(default)s)")
    p.add_argument("--plant", default="mujoco", choices=PLANT_KINDS, help="the plant (default: %(default)s)")
    p.add_argument("--start", type=float, default=None, metavar="S",
                   help="begin at this log time, s (default: the first sample, or a shipped log's known-input window)")
    p.add_argument("--end", type=float, default=None, metavar="S", help="end at this log time, s (default: the last sample)")
    p.add_argument("--out", default="out/replay", metavar="DIR", help="output directory (default: %(default)s)")
    p.add_argument("--quiet", action="store_true", help="no progress display")
    p.set_defaults(func=main)


def main(args) -> int:
    from twin.analysis.replay import check_measured_columns, replay
    from twin.io.reallogs.csvlog import write_csv
    from twin.io.reallogs.load import load_log
    from twin.present.progress import Progress

    log = load_log(args.log, args.start, args.end)
    check_measured_columns(log)
    p = paramsets.load(args.params)
    out = out_dir(args.out)
    bar = Progress(1.0, f"replay {log.name}", enabled=not args.quiet)
    try:
        res = replay(log, p, args.plant, progress=bar.update)
    finally:
        bar.close()
    write_csv(out / "replay.csv", res.t, res.predicted)
    summary = res.summary()
    from twin.present.realstand_plots import overlay
    fig = overlay(log, {f"{summary['plant']} / {p.name}": res.predicted}, out / "replay.png",
                  f"{log.name}: {summary['plant']} twin, '{p.name}' ({summary['fidelity']} fidelity), open loop")
    summary["figures"] = [fig.name]
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    parts = [f"{c} RMS {e['rms']:.3g} {e['unit']} (max {e['max']:.3g})" for c, e in res.errors.items()
             if e["rms"] is not None]
    print(f"replayed {log.name} ({summary['samples']} samples, {log.duration:.1f} s) on {summary['plant']} with "
          f"'{p.name}': " + "; ".join(parts))
    if "note" in summary:
        print(f"aero-twin: warning: {summary['note']}", file=sys.stderr)
    print(f"wrote {out / 'replay.csv'}, {out / 'summary.json'}, {out / fig.name}", file=sys.stdout)
    return 0
