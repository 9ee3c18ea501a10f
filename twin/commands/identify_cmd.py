"""``aero-twin identify LOG.mcap --out fitted.toml``: fit the analytic model's parameters to a logged run."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

from twin.analysis import identify
from twin.core import params
from twin.core.errors import UserError
from twin.core.outputs import out_file
from twin.io.log import read_recording
from twin.plants.plant_registry import PLANT_KINDS


def register(sub) -> None:
    p = sub.add_parser(
        "identify", help="fit the model's thrust gains, frictions and stiffness to a logged run",
        description="Least-squares fit of Kpp, Kpy, Kyp, Kyy, Dp, Dy, Ksp and the gravity term m g l_cm of the "
                    "analytic model (Eqs. (1)-(2)) to the measured angles and applied voltages of an MCAP log, with "
                    "95 % confidence intervals, written as a parameter file the twin and the controllers load. "
                    "Motion alone fixes only ratios to the inertias, so the inertias (and m, g, the rotor arms) come "
                    "from a prior set. A log of the 'sysid' scenario excites both axes well enough.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Examples:\n"
               "  aero-twin run --scenario sysid --controller lqr --realistic-sensors --out out/sysid\n"
               "  aero-twin identify out/sysid/run.mcap --out fitted.toml\n"
               "  aero-twin run --scenario case3 --params fitted.toml --out out/case3-fitted",
    )
    p.add_argument("log", metavar="LOG.mcap", help="an aero-twin MCAP log (from 'aero-twin run' or a hardware run)")
    p.add_argument("--out", required=True, metavar="FILE", help="parameter file to write (TOML)")
    p.add_argument("--prior", default=None, metavar="NAME|FILE",
                   help="set that fixes the inertias, mass, gravity and arms (default: the plant's set the log "
                        "records for a simulated run, else quanser, the manufacturer's)")
    p.add_argument("--smoothing-ms", type=float, default=identify.SMOOTHING_S * 1e3, metavar="MS",
                   help="standard deviation of the differentiating Gaussian kernel (default: %(default)g ms)")
    p.add_argument("--from", dest="t_start", type=float, default=None, metavar="S",
                   help="use the log from this time on")
    p.add_argument("--to", dest="t_end", type=float, default=None, metavar="S", help="use the log up to this time")
    p.add_argument("--json", default=None, metavar="FILE", help="also write the estimates and intervals as JSON")
    p.set_defaults(func=main)


def _truth(meta: dict):
    """The plant's parameters a simulated run recorded (None for a hardware log)."""
    vals = meta.get("params_values") if isinstance(meta, dict) else None
    simulated = meta.get("plant") in PLANT_KINDS or (meta.get("vehicle") or {}).get("simulated")
    if not isinstance(vals, dict) or not simulated:
        return None
    out = dict(vals)
    if all(isinstance(vals.get(k), (int, float)) for k in ("m", "g", "l_cm")):
        out["G"] = vals["m"] * vals["g"] * vals["l_cm"]  # the gravity term the fit estimates
    return out


def _prior(arg, meta: dict):
    """``--prior`` if given; else the plant's set the log records (a simulated run), else ``quanser``."""
    if arg is not None:
        return params.load(arg), f"'{arg}' (--prior)"
    truth = _truth(meta)
    if truth is not None:
        vals = {k: truth[k] for k in params.FIELDS if k in truth}
        if len(vals) == len(params.FIELDS):
            name = str(meta.get("params") or "the log's plant")
            return params.from_dict({"name": name, "values": vals}, where="the log's params_values", name=name), \
                f"'{name}', the log's own plant set"
    return params.load("quanser"), "'quanser' (the log records no plant set)"


def main(args) -> int:
    if not (math.isfinite(args.smoothing_ms) and args.smoothing_ms > 0):
        raise UserError(f"--smoothing-ms must be a positive number of milliseconds, got {args.smoothing_ms}.")

    out = out_file(args.out)
    if args.json:
        out_file(args.json)
    rec = read_recording(args.log)
    prior, prior_text = _prior(args.prior, rec.meta if isinstance(rec.meta, dict) else {})
    fit = identify.identify(rec, prior, smoothing_s=args.smoothing_ms * 1e-3, where=str(args.log),
                            t_start=args.t_start, t_end=args.t_end)
    identify.write(fit, out)
    params.load(out)  # what was written must load back
    truth = _truth(rec.meta)
    print(f"{args.log}: {fit.samples} samples per axis, {fit.method}; R^2 pitch {fit.r2['pitch']:.3f}, "
          f"yaw {fit.r2['yaw']:.3f}; inertias from {prior_text}")
    header = f"  {'':<4} {'estimate':>12} {'95 % CI':>11} {'CI %':>7}"
    if truth:
        header += f"  {'log plant':>11} {'error':>8}"
    print(header)
    doc = fit.to_dict()
    doc["errors_against_log_plant"] = {}
    for k, e in fit.estimates.items():
        rel = f"{100 * e.rel_ci95:>6.2f}%" if abs(e.value) > e.ci95 else f"{'(n.s.)':>7}"
        line = f"  {k:<4} {e.value:>12.6g} {'±' + format(e.ci95, '.3g'):>11} {rel}"
        if truth and k in truth:
            ref = truth[k]
            if ref:
                err = (e.value - ref) / ref
                doc["errors_against_log_plant"][k] = err
                line += f"  {ref:>11.6g} {100 * err:>+7.2f}%"
            else:
                line += f"  {ref:>11.6g} {'':>8}"
        print(line)
    if any(abs(e.value) <= e.ci95 for e in fit.estimates.values()):
        print("  (n.s.: not significantly different from zero at 95 %)")
    for note in fit.notes:
        print(f"  note: {note}")
    if args.json:
        Path(args.json).write_text(json.dumps(doc, indent=2) + "\n")
    print(f"wrote {out}" + (f" and {args.json}" if args.json else ""))
    return 0
