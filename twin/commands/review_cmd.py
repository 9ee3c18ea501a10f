"""``aero-twin review FILE.mcap --out DIR``: summary.json and the paper's figures from a log alone;
``aero-twin review A B --out DIR``: two logs side by side and their differences."""

from __future__ import annotations

import argparse

from twin.analysis.review import compare_logs
from twin.commands.run_outputs import clear_stale
from twin.core.outputs import out_dir
from twin.present.log_pair import FILES as PAIR_FILES
from twin.present.log_pair import table_text, write_pair
from twin.present.log_review import review_log


def register(sub) -> None:
    p = sub.add_parser(
        "review", help="redraw a run's figures and summary.json from its MCAP log, or compare two logs",
        description="With one log: read an MCAP log (from 'run', 'compare', 'reproduce', 'fly', the vehicle or the "
                    "hardware), recompute DIR/summary.json and redraw the paper-style figures from it alone. "
                    "With two logs A and B (MCAP, CSV or real-aero:NAME, in any pairing): draw both on the same "
                    "axes (DIR/log_pair.png, DIR/log_pair_differences.png) and write per channel the RMS of "
                    "A - B, its largest magnitude and when (DIR/differences.json, DIR/differences.md), over the "
                    "overlap of their time spans on A's sample times, B interpolated onto them where the two "
                    "were sampled apart.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Examples:\n  aero-twin review out/case1/run.mcap --out out/case1-review\n"
               "  aero-twin log recover crashed.mcap -o fixed.mcap && aero-twin review fixed.mcap --out out/crash\n"
               "  aero-twin review out/pid/run.mcap out/lqr/run.mcap --out out/pid-vs-lqr\n"
               "  aero-twin review out/fly-twin/run.mcap out/fly-stand/run.mcap --out out/twin-vs-stand\n"
               "  aero-twin review out/run/run.mcap mystand.csv --out out/run-vs-csv",
    )
    p.add_argument("file", metavar="A", help="the log to review (FILE.mcap), or log A of a pair")
    p.add_argument("other", nargs="?", default=None, metavar="B",
                   help="a second log (FILE.mcap, FILE.csv or real-aero:NAME): compare A with it")
    p.add_argument("--out", default="out/review", metavar="DIR", help="output directory (default: %(default)s)")
    p.set_defaults(func=main)


def main(args) -> int:

    out_dir(args.out, owner="review")
    if args.other is not None:
        return main_pair(args)
    result = review_log(args.file, args.out)
    s = result.summary
    rms = s.get("rms_error_deg") or {}
    fmt = lambda v: "n/a" if v is None else f"{v:.4f}"  # noqa: E731
    if s.get("source") == "aero-twin vehicle":
        ang = s.get("max_abs_angle_deg") or {}
        print(f"{args.file}: a vehicle's log ({s.get('plant')}, {s.get('params') or 'no parameter set'}): "
              f"{s.get('steps', 0)} steps, {s.get('armed_steps', 0)} armed; max |angle| pitch "
              f"{fmt(ang.get('pitch'))} deg, yaw {fmt(ang.get('yaw'))} deg; {len(s['failsafes'])} failsafe(s)")
    else:
        print(f"{args.file}: {s.get('steps', 0)} steps; RMS error (2nd half) pitch {fmt(rms.get('pitch'))} deg, "
              f"yaw {fmt(rms.get('yaw'))} deg")
    if result.stored_summary is not None:
        same = "equals" if result.matches_stored else "DIFFERS from"
        print(f"the recomputed summary {same} the one the run stored in the log")
    print(f"wrote {result.summary_path} and {len(result.figures)} figures in {result.out_dir}")
    clear_stale(result.out_dir, [result.summary_path, *result.figures], ("summary.json", *PAIR_FILES))
    return 0


def main_pair(args) -> int:
    """``review A B``: the two logs compared (:func:`twin.analysis.review.compare_logs`), drawn and written."""
    from pathlib import Path


    pair = compare_logs(args.file, args.other)
    files = write_pair(pair, args.out)
    print(f"A: {pair.a.label}")
    print(f"B: {pair.b.label}")
    print(f"compared on {pair.time_basis()}:")
    print(table_text(pair))
    print(f"wrote {', '.join(files)} in {Path(args.out)}")
    clear_stale(Path(args.out), list(files.values()), ("summary.json", *PAIR_FILES))
    return 0
