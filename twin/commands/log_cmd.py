"""``aero-twin log info FILE`` and ``aero-twin log recover BROKEN.mcap -o FIXED.mcap``."""

from __future__ import annotations

import argparse

from twin.io.log.info import describe
from twin.io.log.recover import recover


def register(sub) -> None:
    p = sub.add_parser(
        "log", help="inspect or repair an MCAP run log",
        description="Inspect an MCAP log of a run (topics, message counts, time range, metadata, attachments) "
                    "or rebuild a valid, indexed file from one cut short by a crash or a kill. "
                    "docs/logs.md says what a log holds and how to open it in Foxglove.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Examples:\n  aero-twin log info out/case1/run.mcap\n"
               "  aero-twin log recover out/case1/run.mcap -o out/case1/run-fixed.mcap",
    )
    ps = p.add_subparsers(dest="log_command", metavar="ACTION", required=True)
    info = ps.add_parser("info", help="topics, message counts, time range, metadata and attachments of a log")
    info.add_argument("file", metavar="FILE")
    info.set_defaults(func=_info)
    rec = ps.add_parser("recover", help="write a valid, indexed copy of everything that survived in a broken log")
    rec.add_argument("broken", metavar="BROKEN.mcap")
    rec.add_argument("-o", "--output", required=True, metavar="FIXED.mcap")
    rec.set_defaults(func=_recover)


def _info(args) -> int:
    print(describe(args.file))
    return 0


def _recover(args) -> int:
    r = recover(args.broken, args.output)
    if r.last_log_time_ns is None:
        kept = "no messages survived"
    else:
        kept = f"{r.messages} messages up to {r.last_log_time_ns / 1e9:.3f} s of log time"
    state = "it was complete" if r.had_footer else "it ended before its summary"
    print(f"wrote {args.output}: {kept} ({args.broken}, {r.bytes_total} bytes: {state})")
    return 0
