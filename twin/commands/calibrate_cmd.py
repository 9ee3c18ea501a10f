"""``aero-twin calibrate LOG... --out FILE.toml --holdout LOG...``: fit the stand model to real logs."""

from __future__ import annotations

import argparse
import shlex
import sys

from twin.analysis.calibrate import calibrate
from twin.analysis.calibration_inputs import ClosedLoopLog, load_input
from twin.analysis.calibration_quality import evaluate
from twin.analysis.identify_disturbance import identify
from twin.core import params as paramsets
from twin.core.disturbance_file import to_toml
from twin.core.errors import UserError
from twin.core.outputs import out_dir, out_file
from twin.io.reallogs.reallog import RealLog
from twin.present.calibration_report import write_report


def register(sub) -> None:
    p = sub.add_parser(
        "calibrate", help="fit the stand model to real logs by simulation error; a parameter set with 95 %% intervals",
        description="Fit the free parameters of the base set's model (thrust and drag coefficients, frictions, "
                    "stiffness, rotor constants where the fidelity has them) to real logs by simulation error: each "
                    "experiment is simulated open loop over its whole window from its first state under its logged "
                    "voltages (clipped to ±v_max), and the predictions are compared with every measured sample. A "
                    "steady-state table (real-aero:steady_state, or a CSV with motor, voltage_V, rotor_speed_rad_s, "
                    "equilibrium_pitch_rad) adds its residuals. A closed-loop run given as LOG@CONTROLLER (or any log "
                    "with reference columns when --controller names the controller that ran it) is simulated in "
                    "closed loop instead, the controller following the log's reference through the stand's sensors, "
                    "and its estimates and voltage commands are compared with the log's; the fit's step is then the "
                    "log's sample period (--step-ms). Writes the calibrated set as TOML (every fitted "
                    "number's source says the command, the data and its 95 % interval) and, with --report, "
                    "report.md, report.json and figures: each experiment measured against predicted, the fit's and "
                    "the held-out errors. At least one held-out experiment is required.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Example (the command that made the shipped set real-aero, docs/real-stand.md):\n"
               "  aero-twin calibrate real-aero:steady_state real-aero:pitch_pulse real-aero:yaw_pulse \\\n"
               "      real-aero:coupling_locked_pitch real-aero:closed_loop_pd@thesis-pd \\\n"
               "      real-aero:closed_loop_pid@thesis-pid \\\n"
               "      --holdout real-aero:closed_loop_continuous-finite-time@thesis-cft \\\n"
               "      real-aero:closed_loop_robustified-finite-time@thesis-rft \\\n"
               "      real-aero:closed_loop_seeber-robustified-finite-time@thesis-srft real-aero:coupling_free_pitch \\\n"
               "      --params real-aero --name real-aero --step-ms 2 --max-evaluations 30 \\\n"
               "      --out mystand.toml --report out/calibrate\n"
               "Your own AERO: log CSVs with t_s, v_main_V, v_tail_V and what you measure; see docs/real-stand.md.",
    )
    p.add_argument("logs", nargs="+", metavar="LOG",
                   help="logs to fit: CSV, MCAP, real-aero:NAME, or a steady-state table; LOG@CONTROLLER for a "
                        "closed-loop run simulated in closed loop with that controller")
    p.add_argument("--holdout", nargs="+", default=None, metavar="LOG",
                   help="logs kept out of the fit; their errors are reported (at least one; not with "
                        "--disturbance); LOG@CONTROLLER as above")
    p.add_argument("--disturbance", default=None, choices=("payload", "friction"),
                   help="identify a disturbance from one closed-loop LOG instead of calibrating the stand: a payload's "
                        "mass, onset and (where the log fixes it) place along the beam, or an axis' added Coulomb "
                        "and viscous friction; --out is then a disturbance file (docs/disturbances.md)")
    p.add_argument("--axis", default=None, choices=("pitch", "yaw"),
                   help="with --disturbance friction: the axis (default: the one the nominal twin misses most)")
    p.add_argument("--position-m", type=float, default=0.1, metavar="X",
                   help="with --disturbance payload: the place along the beam held when the log does not fix it, m "
                        "(default: %(default)s)")
    p.add_argument("--controller", default=None, metavar="NAME",
                   help="the controller that ran every log with reference columns given without @CONTROLLER "
                        "(default: such logs are fitted open loop on their voltages)")
    p.add_argument("--out", required=True, metavar="FILE.toml", help="the calibrated parameter set")
    p.add_argument("--params", default=None, metavar="NAME|FILE",
                   help="base set: start point, fidelity, and the values of everything not fitted (default: quanser; "
                        "with --disturbance the stand twin the disturbance is added to, default real-aero)")
    p.add_argument("--name", default=None, help="name of the calibrated set (default: the output file's stem)")
    p.add_argument("--free", default=None, metavar="LIST",
                   help="comma-separated parameters to fit (default: the fidelity's stand parameters)")
    p.add_argument("--report", default=None, metavar="DIR", help="write report.md, report.json and figures here")
    p.add_argument("--step-ms", type=float, default=2.0, metavar="MS",
                   help="integration step of the fit's simulations, ms (default: %(default)s)")
    p.add_argument("--max-evaluations", type=int, default=60, metavar="N",
                   help="largest number of residual evaluations (default: %(default)s)")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=main)


#: Options that name where results go: left out of the command a calibrated set records as its source
#: (a path of the machine it ran on says nothing of the data).
OUTPUT_OPTIONS = ("--out", "--report")


def recorded_command(argv: list) -> str:
    """The calibrate command line as a set's sources record it: its inputs, without the output paths."""
    kept, skip = [], False
    for a in argv:
        if skip:
            skip = False
            continue
        if a in OUTPUT_OPTIONS:
            skip = True
            continue
        if any(a.startswith(o + "=") for o in OUTPUT_OPTIONS):
            continue
        kept.append(shlex.quote(a))
    return " ".join(["aero-twin calibrate", *kept])


def main(args) -> int:

    if args.disturbance is not None:
        return identify_main(args)
    for opt in ("axis",):
        if getattr(args, opt) is not None:
            raise UserError(f"--{opt} goes with --disturbance.")
    if not args.holdout:
        raise UserError("--holdout is required: keep at least one experiment out of the fit to judge it on "
                        "(or give --disturbance to identify a disturbance from one run).")
    args.params = args.params or "quanser"

    if not (0.05 <= args.step_ms <= 20.0):
        raise UserError(f"--step-ms must be between 0.05 and 20 ms, got {args.step_ms}.")
    if args.max_evaluations < 2:
        raise UserError(f"--max-evaluations must be at least 2, got {args.max_evaluations}.")
    target = out_file(args.out)
    report = out_dir(args.report) if args.report else None
    base = paramsets.load(args.params)
    fit = [load_input(s, args.controller) for s in args.logs]
    hold = [load_input(s, args.controller) for s in args.holdout]
    for s, x in zip(args.holdout, hold):
        if not isinstance(x, (RealLog, ClosedLoopLog)):
            raise UserError(f"--holdout {s}: a held-out experiment must be a time series, not a steady-state table.")
    fit_names = {x.name for x in fit}
    both = [x.name for x in hold if x.name in fit_names]
    if both:
        raise UserError(f"--holdout: {', '.join(both)} is also fitted; a held-out experiment must be kept out of the fit.")
    free = None if args.free is None else [f.strip() for f in args.free.split(",") if f.strip()]
    say = (lambda text: None) if args.quiet else (lambda text: print(f"calibrate: {text}", file=sys.stderr, flush=True))
    command = recorded_command(sys.argv[2:])
    cal = calibrate(base, fit, hold, free=free, step_s=args.step_ms * 1e-3, max_evaluations=args.max_evaluations,
                    progress=say, command=command)
    name = args.name or target.stem
    import dataclasses
    desc = f"a stand calibrated from real logs by '{command}' (base set '{base.name}')"
    params = dataclasses.replace(cal.params, name=name, description=desc)
    cal.params = params
    cal.save(target)                 # the set, and the fit's covariance for sweep --from-calibration
    for r in cal.parameter_rows():
        print(f"  {r['name']:<8} {r['value']:>12.5g}  95 % [{r['lower95']:.4g}, {r['upper95']:.4g}]  (base {r['base']:.4g})")
    print(f"wrote {target} (cost {cal.initial_cost:.4g} -> {cal.cost:.4g}, {cal.iterations} evaluations, "
          f"{cal.wall_time_s:.0f} s)")
    if report is not None:
        ev = evaluate(cal, progress=say)
        path = write_report(cal, ev, report, command)
        for row in ev.targets["experiments"]:
            parts = [f"{c} RMS {v['rms']:.3g}" for c, v in row.items() if isinstance(v, dict)]
            print(f"  held out {row['experiment']} on {row['plant']}: " + ", ".join(parts))
        for row in ev.targets["closed_loop"]:
            print(f"  closed loop ({row['role']}) {row['experiment']} with {row['controller']} on {row['plant']}: "
                  f"pitch RMS {row['pitch_rad']['rms']:.3g}, yaw RMS {row['yaw_rad']['rms']:.3g} rad; steady volts "
                  f"main {row['steady_main_V']['difference']:+.2f} V, tail {row['steady_tail_V']['difference']:+.2f} V "
                  f"from the stand's")
        print(f"wrote {path}")
    return 0


def identify_main(args) -> int:
    """``calibrate LOG --controller NAME --disturbance KIND``: one closed-loop run, one disturbance file."""
    import json


    if len(args.logs) != 1:
        raise UserError(f"--disturbance identifies from one closed-loop log, got {len(args.logs)}.")
    if args.holdout:
        raise UserError("--holdout goes with a stand's calibration; --disturbance fits one run.")
    if args.axis is not None and args.disturbance != "friction":
        raise UserError("--axis goes with --disturbance friction.")
    x = load_input(args.logs[0], args.controller)
    if not isinstance(x, ClosedLoopLog):
        raise UserError(f"{args.logs[0]}: --disturbance needs a closed-loop log with reference columns and its "
                        f"controller (LOG@CONTROLLER or --controller NAME).")
    if args.max_evaluations < 2:
        raise UserError(f"--max-evaluations must be at least 2, got {args.max_evaluations}.")
    target = out_file(args.out)
    report = out_dir(args.report) if args.report else None
    base = paramsets.load(args.params or "real-aero")
    say = (lambda text: None) if args.quiet else (lambda text: print(f"calibrate: {text}", file=sys.stderr, flush=True))
    command = recorded_command(sys.argv[2:])
    res = identify(x.log, x.controller, args.disturbance, base, axis=args.axis, position_m=args.position_m,
                   max_evaluations=args.max_evaluations, progress=say, command=command)
    target.write_text(to_toml([res.entry], {0: res.comments()},
                              description=f"a {args.disturbance} identified from {x.log.source} run by "
                                          f"{x.controller} on the '{base.name}' twin"))
    for line in res.comments()[1:]:
        print(f"  {line}")
    if res.record["held"]:
        print(f"  held: {', '.join(f'{k} = {v:g}' for k, v in res.record['held'].items())} (not fixed by this log)")
    print(f"wrote {target} (cost {res.initial_cost:.4g} without it -> {res.cost:.4g}, {res.record['evaluations']} "
          f"runs, {res.record['wall_time_s']:.0f} s)")
    if report is not None:
        (report / "identified.json").write_text(json.dumps(res.to_json(), indent=2) + "\n")
        print(f"wrote {report / 'identified.json'}")
    return 0
