"""``aero-twin replay LOG --params NAME --out DIR``: a real log on the twin, open loop on its voltages or,
with ``--controller NAME``, in closed loop with the controller that ran it."""

from __future__ import annotations

import argparse
import json
import sys

from controllers.registry import NAMES as CONTROLLER_NAMES
from controllers.registry import entry
from twin.analysis.closed_loop_replay import check_reference, closed_loop_replay, sample_period
from twin.analysis.replay import check_measured_columns, replay
from twin.commands.common import PLANT_KINDS
from twin.core import disturbance_file
from twin.core import params as paramsets
from twin.core.errors import UserError
from twin.core.outputs import out_dir
from twin.io.reallogs.csvlog import write_csv
from twin.io.reallogs.load import load_log
from twin.present import closed_loop_plots
from twin.present.progress import Progress
from twin.present.realstand_plots import overlay
from twin.sim import scenarios


def register(sub) -> None:
    p = sub.add_parser(
        "replay", help="run the twin on a real log: open loop on its voltages, or in closed loop with --controller",
        description="Replay a log on the twin. Open loop (the default): the logged voltages, held between samples, "
                    "drive the plant from the log's first measured state (commands beyond the plant's voltage limit "
                    "are clipped, as the amplifier does). Closed loop (--controller NAME): the named controller runs "
                    "on the twin at the log's sample period, following the log's reference columns (ref_pitch_rad, "
                    "ref_yaw_rad) from its first state, seeing what the stand's controller saw (encoder counts "
                    "through the stand's second-order state filter), its commands clipped at the plant's limit; the "
                    "twin's estimates are compared with the log's. Writes DIR/replay.csv (the twin at the log's "
                    "sample times; closed loop: t_s, pitch_rad, yaw_rad, pitch_rate_rad_s, yaw_rate_rad_s, v_main_V, "
                    "v_tail_V, then the twin's true state), DIR/summary.json (RMS and largest error of every measured "
                    "column and what ran; closed loop also the steady-state errors and voltages, settling times and "
                    "overshoot of stand and twin side by side) and figures (open loop: replay.png; closed loop: "
                    "angles, control and phase portraits, stand and twin on the same axes). LOG is a CSV file "
                    "(columns t_s, v_main_V, v_tail_V or v_main_cmd_V, v_tail_cmd_V, and any of pitch_rad, yaw_rad, "
                    "pitch_rate_rad_s, yaw_rate_rad_s, main_rotor_speed_rad_s, tail_rotor_speed_rad_s, ref_pitch_rad, "
                    "ref_yaw_rad), an aero-twin MCAP log (of 'run' or of 'vehicle --backend quanser'), or "
                    "real-aero:NAME for a shipped measurement of a real AERO.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Shipped logs: real-aero:pitch_pulse, real-aero:yaw_pulse, real-aero:coupling_free_pitch,\n"
               "  real-aero:coupling_locked_pitch, and the five closed-loop runs of the thesis' controllers:\n"
               "  real-aero:closed_loop_pd (thesis-pd), _pid (thesis-pid), _continuous-finite-time (thesis-cft),\n"
               "  _robustified-finite-time (thesis-rft), _seeber-robustified-finite-time (thesis-srft).\n"
               "Examples:\n"
               "  aero-twin replay real-aero:yaw_pulse --params quanser --out out/replay-yaw\n"
               "  aero-twin replay real-aero:closed_loop_pd --controller thesis-pd --params real-aero --out out/pd\n"
               "  aero-twin replay mystand.csv --params real-aero --plant analytic --out out/mine\n"
               "  aero-twin replay flight.mcap --params real-aero --start 2 --end 32 --out out/flight",
    )
    p.add_argument("log", metavar="LOG", help="CSV or MCAP file, or real-aero:NAME")
    p.add_argument("--params", default="quanser", metavar="NAME|FILE",
                   help=f"the twin's parameters: {', '.join(paramsets.BUILTIN)} or a TOML file (default: %(default)s)")
    p.add_argument("--plant", default="mujoco", choices=PLANT_KINDS, help="the plant (default: %(default)s)")
    p.add_argument("--controller", default=None, metavar="NAME",
                   help=f"replay in closed loop with this controller ({', '.join(CONTROLLER_NAMES)}); "
                        "the log must have reference columns (default: open loop on the logged voltages)")
    p.add_argument("--controller-params", default=None, metavar="NAME|FILE",
                   help="with --controller: the parameter set a model-based controller is designed on "
                        "(default: --params; the thesis' controllers carry their own model inversion)")
    p.add_argument("--scenario", default=None, metavar="FILE",
                   help="with --controller: a scenario file whose table of that controller configures it "
                        "(only that table is used: the reference, plant and sensors are the log's and the stand's)")
    p.add_argument("--disturbance", default=None, metavar="FILE",
                   help="with --controller: a disturbance file ([[disturbance]] entries: payload, friction) added "
                        "to the twin, each at_s seconds after the log's first sample (docs/disturbances.md)")
    p.add_argument("--start", type=float, default=None, metavar="S",
                   help="begin at this log time, s (default: the first sample, or a shipped log's known-input window)")
    p.add_argument("--end", type=float, default=None, metavar="S", help="end at this log time, s (default: the last sample)")
    p.add_argument("--out", default="out/replay", metavar="DIR", help="output directory (default: %(default)s)")
    p.add_argument("--quiet", action="store_true", help="no progress display")
    p.set_defaults(func=main)


def main(args) -> int:

    for opt in ("controller_params", "scenario", "disturbance"):
        if getattr(args, opt) is not None and args.controller is None:
            raise UserError(f"--{opt.replace('_', '-')} goes with --controller (a closed-loop replay).")
    log = load_log(args.log, args.start, args.end)
    if args.controller is not None:
        return _closed_loop(args, log)
    return _open_loop(args, log)


def _open_loop(args, log) -> int:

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


def _closed_loop(args, log) -> int:

    e = entry(args.controller)
    check_reference(log)
    sample_period(log)
    p = paramsets.load(args.params)
    belief = paramsets.load(args.controller_params) if args.controller_params else None
    config = None
    if args.scenario is not None:
        config = scenarios.load(args.scenario).config_for(e.name)
    changes = ()
    if args.disturbance is not None:
        changes = disturbance_file.load(args.disturbance)
    out = out_dir(args.out)
    bar = Progress(1.0, f"replay {log.name} with {e.name}", enabled=not args.quiet)
    try:
        res = closed_loop_replay(log, e.name, p, args.plant, config=config, belief=belief, progress=bar.update,
                                 changes=changes)
    finally:
        bar.close()
    write_csv(out / "replay.csv", res.t, res.predicted)
    summary = res.summary()
    title = (f"{log.name}: stand against the {summary['plant']} twin ('{p.name}', {summary['fidelity']} fidelity), "
             f"closed loop with {e.name}")
    figs = closed_loop_plots.all_figures(res, out, "replay", title, twin_label=f"twin ({summary['plant']}, {p.name})")
    summary["figures"] = [f.name for f in figs]
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    parts = [f"{c} RMS {er['window_rms']:.3g} {er['unit']} over {er['window_s'][0]:g}-{er['window_s'][1]:g} s"
             for c, er in res.errors.items() if er["window_rms"] is not None and c in ("pitch_rad", "yaw_rad")]
    st, tw = res.step_response["stand"], res.step_response["twin"]
    volts = ", ".join(f"{m} {tw['steady_volts_V'][m]:.2f} V (stand {st['steady_volts_V'][m]:.2f} V)"
                      for m in ("main", "tail"))
    print(f"replayed {log.name} in closed loop with {e.name} on {summary['plant']} with '{p.name}': "
          + "; ".join(parts) + f"; steady voltages {volts}")
    print(f"wrote {out / 'replay.csv'}, {out / 'summary.json'}, " + ", ".join(str(out / f.name) for f in figs))
    return 0
