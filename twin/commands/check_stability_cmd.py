"""``aero-twin check-stability``: the Eq. (24) margins of a scenario's learning gains."""

from __future__ import annotations

from controllers.stability import check_stability
from twin.commands.common import add_scenario
from twin.sim import scenarios


def register(sub) -> None:
    p = sub.add_parser(
        "check-stability", help="Eq. (24) margins of a scenario's learning gains",
        description="Evaluate the stability condition of Eq. (24), k2des*a^2 + (k1 + k2*k2des - k1des)*a + k1*k2 > 0 "
                    "(a the disturbance learning rate), per axis from the scenario's initial gains. Exit status 0 "
                    "when it holds on both axes, 1 when it does not.",
    )
    add_scenario(p)
    p.set_defaults(func=main)


def main(args) -> int:
    sc = scenarios.load(args.scenario)
    report = check_stability(sc.learning, warn=False)
    for axis in ("pitch", "yaw"):
        a = getattr(report, axis)
        print(f"{sc.name} {axis}: Eq. (24) margin {a.margin:.6g} ({'holds' if a.satisfied else 'VIOLATED'}); "
              f"roots of Eq. (22) with real parts up to {a.max_real_root:.4g} 1/s")
    return 0 if report.satisfied else 1
