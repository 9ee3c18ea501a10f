"""``aero-twin scenario show|save|check``: the built-in cases as TOML, and users' own files."""

from __future__ import annotations

import tomli_w

from controllers.registry import CONTROLLERS, RUNNABLE
from twin.core.outputs import out_file
from twin.sim import scenarios
from twin.sim.experiment import check_run


def register(sub) -> None:
    p = sub.add_parser("scenario", help="show, save or check a scenario file",
                       description="Print a scenario as TOML, save one as a starting point for your own, or "
                                   f"validate a file. Built-in: {', '.join(scenarios.BUILTIN)}.")
    ps = p.add_subparsers(dest="scenario_command", metavar="ACTION", required=True)
    show = ps.add_parser("show", help="print a scenario as TOML")
    show.add_argument("name", metavar="NAME|FILE")
    show.set_defaults(func=lambda a: print(tomli_w.dumps(scenarios.to_dict(scenarios.load(a.name))), end="") or 0)
    save = ps.add_parser("save", help="write a scenario as TOML")
    save.add_argument("name", metavar="NAME|FILE")
    save.add_argument("-o", "--output", required=True, metavar="FILE")
    save.set_defaults(func=_save)
    check = ps.add_parser("check", help="validate a scenario file; exit 0 if usable, 2 if not")
    check.add_argument("file", metavar="FILE")
    check.set_defaults(func=_check)


def _save(a) -> int:

    scenarios.save(scenarios.load(a.name), out_file(a.output))
    print(f"wrote {a.output}")
    return 0


def _check(a) -> int:

    sc = scenarios.load(a.file)
    # what 'run' checks before it starts (the same function): the parameter sets, the duration, each
    # controller that runs with its defaults as configured (either family), the plant with the
    # scenario's disturbance and sensors
    checked = check_run(sc, controllers=RUNNABLE, plant_kind="mujoco")
    print(f"{a.file}: a valid scenario '{sc.name}' ({sc.duration_s:g} s at {sc.control_rate_hz:g} Hz; plant "
          f"'{checked.true_params.name}', controllers believe '{checked.belief.name}'; "
          f"{', '.join(RUNNABLE)} build).")
    print("controllers, as configured by its tables:")
    for line in controller_lines(sc):
        print(f"  {line}")
    return 0


def controller_lines(sc) -> list[str]:
    """One line per registered controller: ``[name]`` and its configuration as ``key = value`` pairs.

    Nested tables are flattened to dotted keys (``pitch.k1_0 = 5.0``); a configuration equal to the
    controller's defaults says so.
    """

    def value(v) -> str:
        if isinstance(v, (list, tuple)):
            return "[" + ", ".join(value(x) for x in v) + "]"
        return tomli_w.dumps({"v": v})[4:].strip()     # TOML's spelling: true, "text", inf

    def flat(d: dict, prefix: str = "") -> list[str]:
        out = []
        for k, v in d.items():
            if isinstance(v, dict):
                out += flat(v, f"{prefix}{k}.")
            else:
                out.append(f"{prefix}{k} = {value(v)}")
        return out

    lines = []
    for name, e in CONTROLLERS.items():
        cfg = sc.config_for(name)
        note = " (the defaults)" if cfg == e.config_type() else ""
        lines.append(f"[{name}]{note} " + ", ".join(flat(cfg.to_dict())))
    return lines
