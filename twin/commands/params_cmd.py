"""``aero-twin params show NAME|FILE`` and ``aero-twin params check FILE``."""

from __future__ import annotations

import argparse

from twin.core import params


def register(sub) -> None:
    p = sub.add_parser(
        "params", help="show or check a parameter set",
        description="Show a parameter set with the source of every number, or validate a user's TOML file. "
                    f"Built-in sets: {', '.join(params.BUILTIN)}.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Examples:\n  aero-twin params show quanser\n  aero-twin params save paper -o my-params.toml\n"
               "  aero-twin params check my-params.toml",
    )
    ps = p.add_subparsers(dest="params_command", metavar="ACTION", required=True)
    show = ps.add_parser("show", help="print a set with units and sources")
    show.add_argument("name", metavar="NAME|FILE")
    show.set_defaults(func=_show)
    check = ps.add_parser("check", help="validate a parameter file; exit 0 if it is usable, 2 if not")
    check.add_argument("file", metavar="FILE")
    check.set_defaults(func=_check)
    save = ps.add_parser("save", help="write a set as TOML, a starting point for your own")
    save.add_argument("name", metavar="NAME|FILE")
    save.add_argument("-o", "--output", required=True, metavar="FILE")
    save.set_defaults(func=_save)


def _show(args) -> int:
    print(params.describe(params.load(args.name)))
    return 0


def _check(args) -> int:
    p = params.load(args.file)
    print(f"{args.file}: a valid parameter set '{p.name}' (actuator authority pitch {p.authority[0]:.4g} N m, "
          f"yaw {p.authority[1]:.4g} N m).")
    return 0


def _save(args) -> int:
    from twin.core.outputs import out_file, write_text

    out_file(args.output)                       # a bad path is refused before the set is read
    write_text(args.output, params.to_toml(params.load(args.name)))
    print(f"wrote {args.output}")
    return 0
