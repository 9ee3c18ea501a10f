"""The ``aero-twin`` command: parses, calls the modules that do the work, prints.

Each subcommand lives in ``twin/commands/<name>_cmd.py`` with a ``register(subparsers)`` function that
adds its parser and sets ``func``; this module only assembles them and turns user errors into one
sentence and exit status 2. A command line that names a command imports that command's module only
(its imports, MuJoCo's or matplotlib's, are what it needs anyway); the full parser, every module, is
built for the top-level ``--help``, an unknown command, and the docs. A command runs inside
:func:`twin.core.outputs.session`, so a refusal leaves no output directory it made behind.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import warnings

from twin import __version__
from twin.commands.common import OneLineParser
from twin.core.errors import UserError
from twin.core.outputs import session
from twin.present.gl_context import check_importable

#: Modules under twin.commands, in the order their commands appear in --help: ``<command>_cmd``, with a
#: command's dashes as underscores (``check-stability`` is ``check_stability_cmd``).
COMMAND_MODULES = [
    "params_cmd",
    "scenario_cmd",
    "run_cmd", "compare_cmd", "reproduce_cmd", "check_stability_cmd",
    "log_cmd", "review_cmd",
    "render_cmd", "snapshot_cmd",
    "vehicle_cmd", "fly_cmd",
    "validate_cmd", "identify_cmd",
    "replay_cmd", "calibrate_cmd",
    "sweep_cmd", "bench_cmd",
]

EPILOG = """\
Angles are given and shown in degrees; everything inside is SI and radians.
Examples:
  aero-twin params show paper            the paper's Table 1 with each number's source
  aero-twin run --scenario case1 --controller learning --out out/case1
                                          one run on the MuJoCo twin: summary.json and figures
  aero-twin compare --scenario case2 --out out/case2   learning vs PID vs LQR, paper-style overlays
  aero-twin reproduce --out out/reproduce              the paper's Cases I-III, report.md with figures
Run 'aero-twin COMMAND --help' for a command's options.
"""


def _module_of(command: str) -> str:
    return command.replace("-", "_") + "_cmd"


def command_of(argv: list[str]) -> str | None:
    """The command ``argv`` names (its first word that is not an option), or None when it names none
    of :data:`COMMAND_MODULES` or asks for the top-level help first."""
    for word in argv:
        if word in ("-h", "--help", "--version"):
            return None
        if not word.startswith("-"):
            return word if _module_of(word) in COMMAND_MODULES else None
    return None


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The argument parser: every command's (also used by the docs and the tests), or only the command ``only``."""
    parser = OneLineParser(
        prog="aero-twin",
        description="A MuJoCo digital twin of the Quanser AERO 2-DOF helicopter, with the simple learning "
                    "controller of Reyhanoglu, Jafari and Rehan (Electronics 2022), PID and LQR.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"aero-twin {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES if only is None else [_module_of(only)]:
        importlib.import_module(f"twin.commands.{name}").register(sub)
    return parser


def _show_warning(message, category, filename, lineno, file=None, line=None):
    print(f"aero-twin: warning: {message}", file=sys.stderr)


def _refuse(exc: UserError) -> int:
    print(f"aero-twin: error: {exc}", file=sys.stderr)
    return exc.exit_code


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the process exit status."""
    argv = sys.argv[1:] if argv is None else list(argv)
    try:
        check_importable()                 # before the command's module imports MuJoCo
    except UserError as exc:
        return _refuse(exc)
    parser = build_parser(command_of(argv))
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    warnings.showwarning = _show_warning
    try:
        with session():
            result = args.func(args)
    except UserError as exc:
        return _refuse(exc)
    except KeyboardInterrupt:
        print("aero-twin: interrupted; what was written so far is kept.", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0
    return int(result or 0)
