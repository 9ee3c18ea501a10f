"""``aero-twin compare``: the three controllers on one scenario, paper-style overlays and a table."""

from __future__ import annotations

import argparse

from twin.commands.common import (
    CONTROLLER_CHOICES,
    WITH_POLICY,
    add_disturbance_file,
    add_plant,
    add_policy_options,
    add_run_options,
    add_scenario,
    check_policy,
    command_line,
    load_scenario,
)
from twin.commands.live_options import LiveSession, add_live_options
from twin.commands.run_outputs import clear_stale
from twin.core.errors import UserError
from twin.core.outputs import out_dir
from twin.core.summary import write_summary
from twin.io.log import mcap_log
from twin.present.error_tables import error_table
from twin.present.plots import comparison_figures
from twin.present.progress import Progress
from twin.sim.experiment import check_run, run_scenario


def register(sub) -> None:
    p = sub.add_parser(
        "compare", help="learning vs PID vs LQR on one scenario",
        description="Run the learning controller, PID and LQR on one scenario and plant, and write the paper-style "
                    "overlay figures (desired black dashed, learning green solid, LQR magenta dotted, PID cyan "
                    "dash-dot), DIR/table.md, DIR/summary.json with one entry per controller and DIR/<controller>.mcap logs.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Example:\n  aero-twin compare --scenario case1 --plant mujoco --out out/compare-case1",
    )
    add_scenario(p)
    add_disturbance_file(p)
    add_plant(p)
    add_run_options(p)
    p.add_argument("--controllers", default=",".join(CONTROLLER_CHOICES), metavar="LIST",
                   help="comma-separated controllers to compare, 'policy' among them with --policy "
                        "(default: %(default)s)")
    add_policy_options(p)
    p.add_argument("--out", default="out/compare", metavar="DIR", help="output directory (default: %(default)s)")
    add_live_options(p)
    p.set_defaults(func=main)


def main(args) -> int:
    names = [c.strip() for c in args.controllers.split(",") if c.strip()]
    bad = [c for c in names if c not in WITH_POLICY]
    if bad or not names:
        raise UserError(f"--controllers: unknown controller(s) {', '.join(bad) or '(none given)'}; "
                        f"choose from {', '.join(WITH_POLICY)}.")
    check_policy(names, args)
    sc = load_scenario(args)
    checked = check_run(sc, params=args.params, controller_params=args.controller_params, duration=args.duration,
                        plant_kind=args.plant)
    out = out_dir(args.out, owner="compare")
    live = LiveSession(args, f"aero-twin compare {sc.name}", quiet=args.quiet)
    try:
        _compare(args, sc, names, out, live, comparison_figures, error_table, checked.true_params.name)
        live.linger()
    finally:
        live.close()
    return 0


def _compare(args, sc, names, out, live, comparison_figures, error_table, params_name: str) -> None:
    bar = Progress(len(names), f"compare {sc.name} on {args.plant} with '{params_name}'", enabled=not args.quiet)
    results = {}
    try:
        for i, name in enumerate(names):
            results[name] = run_scenario(
                sc, name, args.plant, params=args.params, controller_params=args.controller_params,
                duration=args.duration, seed=args.seed, realistic=True if args.realistic_sensors else None,
                progress=lambda f, i=i, name=name: bar.update(i + f, name), engine=args.engine,
                policy=args.policy, policy_rate_hz=args.policy_rate,
                make_recorders=live.make_recorders(None if args.no_log else
                                                   mcap_log(out / f"{name}.mcap", command_line())))
    finally:
        bar.close()
    summaries = {n: r.summary for n, r in results.items()}
    write_summary(summaries, out / "summary.json")
    figs = comparison_figures({n: r.recording for n, r in results.items()}, out, sc.name)
    table = error_table({sc.name: summaries})
    (out / "table.md").write_text(table + "\n")
    print(table)
    print(f"wrote figures, table.md and summary.json in {out}", flush=True)
    written = [out / "summary.json", out / "table.md", *figs.values()] \
        + ([] if args.no_log else [out / f"{n}.mcap" for n in names])
    clear_stale(out, written, ("summary.json", "table.md") + tuple(f"{c}.mcap" for c in WITH_POLICY))
