"""``aero-twin bench``: every speed figure of the project, measured side by side in one run."""

from __future__ import annotations

import argparse
import sys

from twin.bench.suite import run_bench
from twin.core.outputs import out_file
from twin.present.bench_table import table, write_json


def register(sub) -> None:
    p = sub.add_parser(
        "bench", help="measure the speed figures (single run, logging, python-control peer, batch, controllers, "
                      "MAVLink, render, Gymnasium environments)",
        description="Measure, side by side in one run, the single-run ratio over bare mj_step, the MCAP logging "
                    "overhead, the speed-up over a python-control model of the same closed loop, the batch "
                    "efficiency and throughput, the controllers' update time, the MAVLink lockstep and realtime "
                    "figures, the render rate and the Gymnasium environments' steps per second; print a table "
                    "and write them as JSON. A full run takes a few minutes; --quick shortens everything for a smoke "
                    "run (rough figures).",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Examples:\n  aero-twin bench --json out/bench.json\n  aero-twin bench --quick --json /tmp/bench.json\n"
               "  aero-twin bench --only mavlink --json out/bench-mavlink.json",
    )
    p.add_argument("--quick", action="store_true", help="short measurements (a smoke run)")
    p.add_argument("--only", action="append", default=None, metavar="SECTION",
                   help="measure only this part, repeatable: single, peer, batch, controllers, mavlink, render, gym, fidelity "
                        "(default: all; --only mavlink: the lockstep factor with its floor and breakdown, and "
                        "the realtime latency, also with a Foxglove client connected, best of 3, in a minute or two)")
    p.add_argument("--json", default="out/bench.json", metavar="FILE", help="JSON output (default: %(default)s)")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=main)


def _gym_throughput(quick: bool, say) -> dict:
    """The Gymnasium environments' figures (twin/envs/throughput.py); ImportError without the rl extra."""
    from twin.envs.throughput import measure  # gymnasium: the rl extra
    steps_by_n = {1: 200, 100: 20, 1000: 5} if quick else {1: 2000, 100: 200, 1000: 50}
    return measure(steps_by_n, repeats=1 if quick else 3, say=say)


def _gym_rotor_throughput(quick: bool, say) -> dict:
    """The vector environment on the stand twin against bare batch stepping, for the batch section
    (twin/envs/throughput.py); ImportError without the rl extra."""
    from twin.envs.throughput import measure_rotor  # gymnasium: the rl extra
    return measure_rotor(100 if quick else 1000, 5 if quick else 100, repeats=1 if quick else 3, say=say)


def main(args) -> int:

    def say(text: str) -> None:
        if not args.quiet:
            print(f"bench: {text}", file=sys.stderr, flush=True)


    out_file(args.json)                   # before minutes of measuring
    extras = [("gym", _gym_throughput), ("batch", _gym_rotor_throughput)]
    doc = run_bench(quick=args.quick, progress=say, only=args.only, extras=extras)
    path = write_json(doc, args.json)
    print(table(doc))
    print(f"wrote {path}")
    return 0
