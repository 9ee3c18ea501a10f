"""``aero-twin calibrate LOG... --out FILE.toml --holdout LOG...``: fit the stand model to real logs."""

from __future__ import annotations

import argparse
import shlex
import sys

from twin.core import params as paramsets
from twin.core.errors import UserError
from twin.core.outputs import out_dir, out_file


def register(sub) -> None:
    p = sub.add_parser(
        "calibrate", help="fit the stand model to real logs by simulation error; a parameter set with 95 %% intervals",
        description="Fit the free parameters of the base set's model (thrust and drag coefficients, frictions, "
                    "stiffness, rotor constants where the fidelity has them) to real logs by simulation error: each "
                    "experiment is simulated open loop over its whole window from its first state under its logged "
                    "voltages (clipped to ±v_max), and the predictions are compared with every measured sample. A "
                    "steady-state table (real-aero:steady_state, or a CSV with motor, voltage_V, rotor_speed_rad_s, "
                    "equilibrium_pitch_rad) adds its residuals. Writes the calibrated set as TOML (every fitted "
                    "number's source says the command, the data and its 95 % interval) and, with --report, "
                    "report.md, report.json and figures: each experiment measured against predicted, the fit's and "
                    "the held-out errors. At least one held-out experiment is required.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Example (the shipped set real-aero was made by this command):\n"
               "  aero-twin calibrate real-aero:steady_state real-aero:pitch_pulse real-aero:yaw_pulse \\\n"
               "      real-aero:coupling_locked_pitch real-aero:closed_loop_pd \\\n"
               "      --holdout real-aero:closed_loop_pid real-aero:coupling_free_pitch \\\n"
               "      --params quanser --out mystand.toml --report out/calibrate\n"
               "Your own AERO: log CSVs with t_s, v_main_V, v_tail_V and what you measure; see docs/real-stand.md.",
    )
    p.add_argument("logs", nargs="+", metavar="LOG", help="logs to fit: CSV, MCAP, real-aero:NAME, or a steady-state table")
    p.add_argument("--holdout", nargs="+", required=True, metavar="LOG",
                   help="logs kept out of the fit; their errors are reported (at least one)")
    p.add_argument("--out", required=True, metavar="FILE.toml", help="the calibrated parameter set")
    p.add_argument("--params", default="quanser", metavar="NAME|FILE",
                   help="base set: start point, fidelity, and the values of everything not fitted (default: %(default)s)")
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


def main(args) -> int:
    from twin.analysis.calibrate import calibrate, evaluate, load_input
    from twin.io.reallogs.reallog import RealLog

    if not (0.05 <= args.step_ms <= 20.0):
        raise UserError(f"--step-ms must be between 0.05 and 20 ms, got {args.step_ms}.")
    if args.max_evaluations < 2:
        raise UserError(f"--max-evaluations must be at least 2, got {args.max_evaluations}.")
    target = out_file(args.out)
    report = out_dir(args.report) if args.report else None
    base = paramsets.load(args.params)
    fit = [load_input(s) for s in args.logs]
    hold = [load_input(s) for s in args.holdout]
    for s, x in zip(args.holdout, hold):
        if not isinstance(x, RealLog):
            raise UserError(f"--holdout {s}: a held-out experiment must be a time series, not a steady-state table.")
    fit_names = {x.name for x in fit}
    both = [x.name for x in hold if x.name in fit_names]
    if both:
        raise UserError(f"--holdout: {', '.join(both)} is also fitted; a held-out experiment must be kept out of the fit.")
    free = None if args.free is None else [f.strip() for f in args.free.split(",") if f.strip()]
    say = (lambda text: None) if args.quiet else (lambda text: print(f"calibrate: {text}", file=sys.stderr, flush=True))
    command = "aero-twin calibrate " + " ".join(shlex.quote(a) for a in sys.argv[2:]) if len(sys.argv) > 2 else \
        "aero-twin calibrate"
    cal = calibrate(base, fit, hold, free=free, step_s=args.step_ms * 1e-3, max_evaluations=args.max_evaluations,
                    progress=say, command=command)
    name = args.name or target.stem
    import dataclasses
    desc = f"a stand calibrated from real logs by '{command}' (base set '{base.name}')"
    params = dataclasses.replace(cal.params, name=name, description=desc)
    cal.params = params
    paramsets.save(params, target)
    for r in cal.parameter_rows():
        print(f"  {r['name']:<8} {r['value']:>12.5g}  95 % [{r['lower95']:.4g}, {r['upper95']:.4g}]  (base {r['base']:.4g})")
    print(f"wrote {target} (cost {cal.initial_cost:.4g} -> {cal.cost:.4g}, {cal.iterations} evaluations, "
          f"{cal.wall_time_s:.0f} s)")
    if report is not None:
        from twin.present.calibration_report import write_report
        ev = evaluate(cal, progress=say)
        path = write_report(cal, ev, report, command)
        for row in ev.targets["experiments"]:
            parts = [f"{c} RMS {v['rms']:.3g}" for c, v in row.items() if isinstance(v, dict)]
            print(f"  held out {row['experiment']} on {row['plant']}: " + ", ".join(parts))
        print(f"wrote {path}")
    return 0
