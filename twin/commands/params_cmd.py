"""``aero-twin params show NAME|FILE``, ``aero-twin params check FILE`` and ``aero-twin params save NAME -o FILE``.

``check`` refuses what a run refuses: the set's own checks (:func:`twin.core.params.validate`, at
load) and each simulated plant's, by building the plant as a run does (:func:`check_plants`).
"""

from __future__ import annotations

import argparse

from twin.core import params
from twin.core.errors import UserError
from twin.core.outputs import out_file, write_text
from twin.plants.plant_registry import PLANT_KINDS, make_plant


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
    check = ps.add_parser("check", help="validate a parameter file as a run would (its numbers and every simulated "
                                        "plant built with it); exit 0 if it is usable, 2 if not")
    check.add_argument("file", metavar="FILE")
    check.set_defaults(func=_check)
    save = ps.add_parser("save", help="write a set as TOML, a starting point for your own (named after the file; "
                                      "edit its name key to name it otherwise)")
    save.add_argument("name", metavar="NAME|FILE")
    save.add_argument("-o", "--output", required=True, metavar="FILE")
    save.set_defaults(func=_save)


def _show(args) -> int:
    print(params.describe(params.load(args.name)))
    return 0


def check_plants(p, where: str) -> None:
    """Build every simulated plant with the set ``p`` and close it, as a run builds its plant.

    Raises
    ------
    UserError
        ``<where>: the <kind> plant refuses it: ...`` for the first plant that refuses the set.
    """

    for kind in PLANT_KINDS:
        try:
            make_plant(kind, p).close()
        except UserError as exc:
            raise UserError(f"{where}: the {kind} plant refuses it: {exc}") from None


def _check(args) -> int:
    p = params.load(args.file)
    check_plants(p, args.file)
    print(f"{args.file}: a valid parameter set '{p.name}' of {p.fidelity} fidelity, built by every simulated plant "
          f"(actuator authority pitch {p.authority[0]:.4g} N m, yaw {p.authority[1]:.4g} N m).")
    return 0


def _save(args) -> int:
    import dataclasses


    out_file(args.output)                       # a bad path is refused before the set is read
    p = params.load(args.name)
    p = dataclasses.replace(p, name=params.file_set_name(args.output))
    write_text(args.output, params.to_toml(p))
    print(f"wrote {args.output} (the set '{p.name}'; its name key names it)")
    return 0
