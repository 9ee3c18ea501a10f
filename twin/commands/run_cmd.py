"""``aero-twin run``: one controller, one plant, one scenario; summary.json and the paper's figures."""

from __future__ import annotations

import argparse

from twin.commands.common import (
    WITH_POLICY,
    add_disturbance_file,
    add_plant,
    add_policy_options,
    add_run_options,
    add_scenario,
    add_video_option,
    check_policy,
    command_line,
    load_scenario,
)
from twin.commands.live_options import LiveSession, add_live_options
from twin.commands.run_outputs import clear_stale, write_video
from twin.core.outputs import out_dir
from twin.core.summary import write_summary
from twin.io.log import mcap_log
from twin.present.plots import paper_figures
from twin.present.progress import Progress
from twin.sim.experiment import check_run, run_scenario

#: The files 'run' writes in its --out directory besides the figures.
RUN_FILES = ("summary.json", "run.mcap", "video.mp4")


def register(sub) -> None:
    p = sub.add_parser(
        "run", help="run one controller on the twin through a scenario",
        description="Run one controller on the MuJoCo twin (or the analytic model) through a scenario and write "
                    "DIR/summary.json (RMS error over the second half, maximum error, voltages, saturation, the "
                    "learning controller's final gains, disturbance estimates and Eq. (24) margins), the paper's "
                    "figures as PNG and DIR/run.mcap, the full-rate log (open it in Foxglove; 'aero-twin review' "
                    "redraws everything from it).",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Examples:\n"
               "  aero-twin run --scenario case1 --out out/case1\n"
               "  aero-twin run --scenario case2 --controller lqr --plant analytic --duration 20 --out out/lqr\n"
               "  aero-twin run --scenario my-scenario.toml --params my-params.toml --controller-params estimated --out out/mine\n"
               "  aero-twin run --scenario case1 --live 8765      watch it in Foxglove at ws://127.0.0.1:8765\n"
               "  aero-twin run --scenario case1 --controller policy --policy mymod:act --out out/policy",
    )
    add_scenario(p)
    add_disturbance_file(p)
    p.add_argument("--controller", default="learning", choices=WITH_POLICY,
                   help="the paper's simple learning controller, the PID / LQR baselines, a learned policy "
                        "(--policy), or one of the thesis family (thesis-pd, ...; docs/controllers.md) "
                        "(default: %(default)s)")
    add_policy_options(p)
    add_plant(p)
    add_run_options(p)
    add_video_option(p, "the run")
    p.add_argument("--out", default="out/run", metavar="DIR", help="output directory (default: %(default)s)")
    add_live_options(p)
    p.set_defaults(func=main)


def main(args) -> int:
    check_policy([args.controller], args)
    sc = load_scenario(args)
    checked = check_run(sc, params=args.params, controller_params=args.controller_params, duration=args.duration,
                        plant_kind=args.plant)
    out = out_dir(args.out, owner="run")
    live = LiveSession(args, f"aero-twin run {sc.name} {args.controller}", quiet=args.quiet)
    try:
        _run(args, sc, out, live, paper_figures, checked.true_params.name)
        live.linger()
    finally:
        live.close()
    return 0


def _run(args, sc, out, live, paper_figures, params_name: str) -> None:
    what = f"{sc.name} {args.controller} on {args.plant} with '{params_name}'"
    bar = Progress(1.0, what, enabled=not args.quiet)
    try:
        res = run_scenario(sc, args.controller, args.plant, params=args.params,
                           controller_params=args.controller_params, duration=args.duration, seed=args.seed,
                           realistic=True if args.realistic_sensors else None, progress=bar.update,
                           engine=args.engine, policy=args.policy, policy_rate_hz=args.policy_rate,
                           make_recorders=live.make_recorders(None if args.no_log else
                                                              mcap_log(out / "run.mcap", command_line())))
    finally:
        bar.close()
    write_summary(res.summary, out / "summary.json")
    figs = paper_figures(res.recording, out, sc.name)
    s = res.summary
    print(f"{what}: RMS error (2nd half) pitch {s['rms_error_deg']['pitch']:.4f} deg, "
          f"yaw {s['rms_error_deg']['yaw']:.4f} deg; max |V| pitch {s['max_abs_voltage']['pitch']:.2f} V, "
          f"yaw {s['max_abs_voltage']['yaw']:.2f} V; {s['wall_time_s']:.2f} s wall ({res.recording.meta['loop_engine']} loop)")
    if args.video:
        write_video(res.recording, out / "video.mp4", args.quiet)
    logged = "" if args.no_log else f", the log {out / 'run.mcap'}"
    print(f"wrote {out / 'summary.json'}{logged} and {len(figs)} figures{' and video.mp4' if args.video else ''} in {out}",
          flush=True)
    written = [out / "summary.json", *figs.values()] + ([] if args.no_log else [out / "run.mcap"]) \
        + ([out / "video.mp4"] if args.video else [])
    clear_stale(out, written, RUN_FILES)
