"""``aero-twin reproduce``: the paper's Cases I-III with all three controllers, and report.md."""

from __future__ import annotations

import argparse
import os
import time
import warnings
from concurrent.futures import ProcessPoolExecutor, as_completed

from controllers.registry import PAPER_CONTROLLERS
from controllers.stability import StabilityWarning, check_stability
from twin.commands.common import PLANT_KINDS, add_engine_option
from twin.commands.run_outputs import clear_stale, write_video
from twin.core.errors import UserError
from twin.core.outputs import out_dir
from twin.core.summary import write_summary
from twin.io.log import mcap_log
from twin.present.plots import comparison_figures
from twin.present.progress import Progress
from twin.present.report import write_report
from twin.sim import scenarios
from twin.sim.experiment import check_run, margins_dict, run_scenario

CASES = ("case1", "case2", "case3")
#: Case III once more on the calibrated stand twin (rotor fidelity), the controllers still believing
#: Table 1: (output folder, scenario, true parameter set).
STAND_CASE = ("case3_stand", "case3", "real-aero")


def register(sub) -> None:
    p = sub.add_parser(
        "reproduce", help="the paper's Cases I-III on the twin, with report.md",
        description="Reproduce the simulations (Cases I and II) and the experiment (Case III) of Reyhanoglu, Jafari "
                    "and Rehan (2022) on the MuJoCo twin with the learning controller, PID and LQR. Writes "
                    "DIR/report.md with every figure of the paper (2-11, 13-17), the error table, the Eq. (24) "
                    "margins and where the reproduction differs; DIR/<case>/summary.json per case and a full-rate MCAP log "
                    "of every run, DIR/<case>/<controller>.mcap.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Example:\n  aero-twin reproduce --out out/reproduce\n  aero-twin reproduce --duration 10 --out /tmp/quick",
    )
    p.add_argument("--out", default="out/reproduce", metavar="DIR", help="output directory (default: %(default)s)")
    p.add_argument("--plant", default="mujoco", choices=PLANT_KINDS,
                   help="the plant the cases run on (default: %(default)s)")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="shorten every run (default: the paper's 60 s)")
    p.add_argument("--jobs", type=int, default=min(3, os.cpu_count() or 1), metavar="N",
                   help="runs in parallel processes (default: %(default)s)")
    p.add_argument("--quiet", action="store_true", help="no progress display")
    p.add_argument("--video", action="store_true",
                   help="also replay each case's learning-controller run as DIR/<case>/learning.mp4 (offscreen H.264)")
    p.add_argument("--no-log", action="store_true", help="do not write DIR/<case>/<controller>.mcap logs")
    p.add_argument("--no-stand", action="store_true",
                   help="skip Case III on the calibrated stand twin (the real-aero set), DIR/case3_stand/")
    add_engine_option(p)
    p.set_defaults(func=main)


def _one(case: str, controller: str, plant: str, duration, log_dir, engine: str = "auto"):
    key, scenario, params = STAND_CASE if case == STAND_CASE[0] else (case, case, None)
    sc = scenarios.load(scenario)
    logger = None if log_dir is None else mcap_log(out_dir(log_dir) / f"{controller}.mcap", f"aero-twin reproduce ({key})")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", StabilityWarning)     # said once per case by main, not once per worker
        return case, controller, run_scenario(sc, controller, plant, params=params, duration=duration,
                                              make_recorders=logger, engine=engine)


def _warn_eq24(cases) -> None:
    """One StabilityWarning per scenario whose learning gains fail Eq. (24), naming it (the runs, each in a
    worker of its own, and the report's margins would say it once each)."""
    for name in dict.fromkeys(cases):
        report = check_stability(scenarios.load(name).learning, warn=False)
        if not report.satisfied:
            warnings.warn(f"{name}: {report.message()}", StabilityWarning, stacklevel=2)


def main(args) -> int:
    if args.jobs < 1:
        raise UserError(f"--jobs must be at least 1, got {args.jobs}.")
    runs = CASES if args.no_stand else (STAND_CASE[0],) + CASES
    sets = {}                                   # the true set of each case, for the progress lines
    for c in runs:
        key, scenario, params = STAND_CASE if c == STAND_CASE[0] else (c, c, None)
        sets[c] = check_run(scenarios.load(scenario), params=params, duration=args.duration,
                            plant_kind=args.plant).true_params.name
    out = out_dir(args.out, owner="reproduce")
    _warn_eq24(CASES if args.no_stand else (STAND_CASE[1],) + CASES)
    start = time.monotonic()
    # the stand twin's runs first: they are the longest (about twice a Case III run), so the pool ends together
    jobs = [(c, k) for c in runs for k in PAPER_CONTROLLERS]
    bar = Progress(len(jobs), f"reproduce on {args.plant}", enabled=not args.quiet)
    bar.update(0, "starting")
    results: dict = {c: {} for c in runs}
    wall = None
    try:
        if args.jobs == 1:
            for i, (c, k) in enumerate(jobs):
                results[c][k] = _one(c, k, args.plant, args.duration, None if args.no_log else out / c, args.engine)[2]
                bar.update(i + 1, f"{c} ('{sets[c]}') {k}")
        else:
            with ProcessPoolExecutor(max_workers=args.jobs) as pool:
                futures = [pool.submit(_one, c, k, args.plant, args.duration, None if args.no_log else out / c,
                                       args.engine)
                           for c, k in jobs]
                for i, fut in enumerate(as_completed(futures)):
                    c, k, res = fut.result()
                    results[c][k] = res
                    bar.update(i + 1, f"{c} ('{sets[c]}') {k} done")
        bar.update(len(jobs), "figures and report")
        summaries = {c: {k: results[c][k].summary for k in PAPER_CONTROLLERS} for c in CASES}
        recordings = {c: {k: results[c][k].recording for k in PAPER_CONTROLLERS} for c in CASES}
        figures, margins, texts = {}, {}, {}
        for c in CASES:
            sc = scenarios.load(c)
            d = out_dir(out / c)
            write_summary(summaries[c], d / "summary.json")
            figures[c] = comparison_figures(recordings[c], d, c)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", StabilityWarning)     # said before the runs (_warn_eq24)
                margins[c] = margins_dict(sc)
            texts[c] = sc.description
        if args.video:
            for c in CASES:
                write_video(recordings[c]["learning"], out / c / "learning.mp4", args.quiet)
        stand = None if args.no_stand else _stand(out, results, args.plant, comparison_figures)
        wall = time.monotonic() - start         # the one wall time: the report and the last line state it
        report = write_report(out, summaries, recordings, figures, margins, wall, texts, stand)
    finally:
        bar.close(wall)
    print(f"wrote {report}: {len(jobs)} runs, {wall:.1f} s wall-clock")
    for c in CASES:
        d = out / c
        written = [d / "summary.json", *figures[c].values()] + ([] if args.no_log else
                                                                [d / f"{k}.mcap" for k in PAPER_CONTROLLERS]) \
            + ([d / "learning.mp4"] if args.video else [])
        clear_stale(d, written, ("summary.json", "learning.mp4") + tuple(f"{k}.mcap" for k in PAPER_CONTROLLERS))
    return 0


def _stand(out, results, plant, comparison_figures) -> dict:
    """DIR/case3_stand/summary.json and figures; what the report's stand section needs."""
    key = STAND_CASE[0]
    stand = {k: results[key][k].summary for k in PAPER_CONTROLLERS}
    d = out_dir(out / key)
    write_summary(stand, d / "summary.json")
    recs = {k: results[key][k].recording for k in PAPER_CONTROLLERS}
    name = str(recs["learning"].meta.get("params", STAND_CASE[2]))   # what ran, from the run's record
    figs = comparison_figures(recs, d, "case3 on the stand twin")
    return {"summaries": stand, "figures": figs, "params": name, "plant": plant}
