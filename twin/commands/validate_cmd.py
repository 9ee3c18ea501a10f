"""``aero-twin validate --out DIR``: the analytic model against the MuJoCo physics, in numbers and figures."""

from __future__ import annotations

import argparse
import sys
import warnings

from controllers.registry import PAPER_CONTROLLERS
from twin.analysis import disturbed_runs, realstand, realstand_closed_loop, validate
from twin.analysis.disturbed_runs import STUDY
from twin.commands.common import seed
from twin.core.errors import UserError
from twin.core.outputs import out_dir, remove_stale, stale_note
from twin.io.reallogs import shipped
from twin.present import realstand_closed_loop_report
from twin.present.disturbed_runs_report import figures, markdown
from twin.present.realstand_report import write
from twin.present.validation_report import write_report
from twin.sim import scenarios


def register(sub) -> None:
    p = sub.add_parser(
        "validate", help="compare the analytic model with the MuJoCo physics; report.md, report.json, figures",
        description="Compare Eqs. (1)-(2) with MuJoCo: instantaneously at random states (mass matrix, bias forces, "
                    "input map), along open-loop voltage profiles and the closed-loop Cases I-III on both plants, as "
                    "the time step halves, and where the analytic model stops describing the physics (rotor geometry, "
                    "rotor lag, quantization, stiffness). Writes DIR/report.md, DIR/report.json and PNG figures; "
                    "exit status 1 if a check fails.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Examples:\n  aero-twin validate --out out/validate\n"
               "  aero-twin validate --samples 200 --profile-duration 2 --cases case1 --case-duration 5 \\\n"
               "      --out out/quick",
    )
    p.add_argument("--out", default="out/validate", metavar="DIR", help="output directory (default: %(default)s)")
    p.add_argument("--samples", type=int, default=2000, metavar="N",
                   help="random states per parameter set for the instantaneous comparison (default: %(default)s)")
    p.add_argument("--seed", type=seed, default=0, metavar="N", help="seed of the random states (default: %(default)s)")
    p.add_argument("--profile-duration", type=float, default=10.0, metavar="S",
                   help="seconds of each open-loop voltage profile (default: %(default)s)")
    p.add_argument("--cases", default="case1,case2,case3", metavar="LIST",
                   help="closed-loop scenarios, comma-separated, or 'none' (default: %(default)s)")
    p.add_argument("--case-duration", type=float, default=None, metavar="S",
                   help="seconds of each closed-loop case (default: the scenario's, 60 s)")
    p.add_argument("--controller", default="learning", choices=PAPER_CONTROLLERS,
                   help="controller of the closed-loop cases (default: %(default)s)")
    p.add_argument("--real-stand", default="all", metavar="LIST",
                   help="shipped real-AERO experiments to replay on the paper, Quanser, stand-model and MuJoCo twins, "
                        "comma-separated, 'all' or 'none' (default: %(default)s; section 'The real stand')")
    p.add_argument("--stand-params", default="real-aero", metavar="NAME|FILE",
                   help="the calibrated stand set of the real-stand section (default: %(default)s)")
    p.add_argument("--disturbed", default="payload,friction", metavar="LIST",
                   help="with closed-loop runs in --real-stand (closed_loop_pd among them): a loaded stand per kind "
                        "(payload, friction), identified from the PD run and predicted for the others, "
                        "comma-separated, or 'none' (default: %(default)s; a few minutes each)")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=main)


def main(args) -> int:
    if args.samples < 10:
        raise UserError(f"--samples must be at least 10, got {args.samples}.")
    for name, v in (("--profile-duration", args.profile_duration), ("--case-duration", args.case_duration)):
        if v is not None and not (0.05 <= v < 1e5):
            raise UserError(f"{name} must be between 0.05 s and 1e5 s, got {v}.")
    cases = () if args.cases.strip().lower() == "none" else tuple(c.strip() for c in args.cases.split(",") if c.strip())
    for c in cases:
        scenarios.load(c)  # refuses an unknown scenario before any work
    _stand_experiments(args)  # and an unknown real experiment
    _disturbed_kinds(args)    # and an unknown disturbed kind

    say = None if args.quiet else (lambda text: print(f"validate: {text}", file=sys.stderr, flush=True))
    out = out_dir(args.out, owner="validate")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the cases' own warnings (Eq. (24) margins) belong to 'run', not here
        v = validate.validate(n=args.samples, seed=args.seed, profile_duration=args.profile_duration, cases=cases,
                              case_duration=args.case_duration, controller=args.controller, progress=say)
    doc = write_report(v, out)

    owned = ["report.md", "report.json", "instantaneous.png", "convergence.png", "closed_loop.png", "limits.png"]
    owned += [p.name for p in out.glob("trajectory_*.png")]
    note = stale_note(remove_stale(out, owned, [out / "report.md", out / "report.json",
                                                *(out / f for f in doc["figures"])]))
    real = _real_stand(args, out, say)
    if real is not None:
        import json
        doc["real_stand"] = real
        (out / "report.json").write_text(json.dumps(doc, indent=2) + "\n")
    inst = doc["instantaneous"]
    failed = [c["name"] for c in doc["checks"] if not c["pass"]]
    print(f"validation {'PASS' if doc['pass'] else 'FAIL'}: {len(doc['checks']) - len(failed)} of "
          f"{len(doc['checks'])} checks; zero-pitch agreement {inst['max_rel_error_at_zero_pitch']:.2g} relative, "
          f"{inst['max_rel_error']:.3g} at up to {inst['pitch_range_deg']:.0f} deg of pitch (the cos(theta) yaw row)")
    if failed:
        print("failed: " + ", ".join(failed))
    print(f"wrote {out / 'report.md'}, {out / 'report.json'} and {len(doc['figures'])} figures in {out}")
    if note:
        print(note)
    return 0 if doc["pass"] else 1


def _stand_experiments(args):
    """The real experiments asked for (None for none); refuses an unknown name."""
    spec = args.real_stand.strip().lower()
    if spec == "none":
        return None
    if spec == "all":
        return shipped.names()
    names = [n.strip() for n in args.real_stand.split(",") if n.strip()]
    for n in names:
        shipped.experiment(n)
    return names


def _disturbed_kinds(args) -> list:
    """The kinds of ``--disturbed`` (refused in one sentence if unknown)."""
    if args.disturbed.strip() == "none":
        return []
    kinds = [k.strip() for k in args.disturbed.split(",") if k.strip()]
    bad = [k for k in kinds if k not in STUDY]
    if bad:
        raise UserError(f"--disturbed: unknown kind {bad[0]!r} (choose from {', '.join(STUDY)}, or 'none').")
    return kinds


def _real_stand(args, out, say):
    """Run and write the real-stand section; appends it to report.md. Returns its JSON, or None."""
    names = _stand_experiments(args)
    if names is None:
        return None
    res = realstand.run(names, args.stand_params, progress=say)
    doc, md = write(res, out)
    closed = [n for n in names if n in shipped.closed_loop_runs()]
    if closed:
        res = realstand_closed_loop.run(closed, args.stand_params, progress=say)
        doc["closed_loop"], more = realstand_closed_loop_report.write(res, out)
        md += "\n" + more
        kinds = _disturbed_kinds(args)
        if kinds and disturbed_runs.IDENTIFY_FROM in closed:
            result = disturbed_runs.run(kinds, args.stand_params, runs=closed, progress=say)
            figs = figures(result, out)
            study = disturbed_runs.to_json(result)
            study["figures"] = [f for per in figs.values() for f in per.values()]
            doc["closed_loop"]["disturbed"] = study
            md += markdown(study, figs)
    with open(out / "report.md", "a") as f:
        f.write("\n" + md)
    return doc
