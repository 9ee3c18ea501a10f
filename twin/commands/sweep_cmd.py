"""``aero-twin sweep``: Monte-Carlo robustness of a controller under uncertainty in the plant's parameters,
its own settings or the scenario."""

from __future__ import annotations

import argparse
import shutil
import signal
import sys
import time
from pathlib import Path

from twin.analysis.sweep import (
    ENGINES,
    EXECUTORS,
    Layout,
    check_some_ran,
    execute,
    parse_vary,
    plan_sweep,
    resume_refusal,
    run_job,
    summarize_sweep,
)
from twin.analysis.sweep_estimate import MEM_AVAILABLE_ENV, check_fits, estimate, rss_bytes
from twin.commands.common import (
    WITH_POLICY,
    add_disturbance_file,
    add_policy_options,
    add_scenario,
    check_policy,
    load_scenario,
    seed,
)
from twin.core.errors import UserError
from twin.core.outputs import out_dir
from twin.plants.plant_registry import PLANT_KINDS as PLANTS
from twin.present.progress import Progress
from twin.present.sweep_report import (
    FAILED_TABLE,
    STATE,
    DrawsTable,
    figure_names,
    finished_rows,
    header,
    read_rows,
    read_state,
    rows_text,
    write_report,
    write_state,
)
from twin.sim.experiment import check_run

DEFAULT_OUT = "out/sweep"


def register(sub) -> None:
    p = sub.add_parser(
        "sweep", help="Monte-Carlo robustness under parameter, controller or scenario uncertainty (many draws)",
        description="Draw N times the numbers --vary names (each NAME=P% uniform within ±P% of its nominal value, "
                    "independently): the twin's true parameters (the controller's belief unchanged), the swept "
                    "controller's settings or the scenario's reference, initial state and disturbance. Run the "
                    "controller on every draw and write DIR/draws.csv (one row per draw: the numbers it ran "
                    "with, then its figures), DIR/summary.json (statistics, the nominal run, the worst draws) "
                    "and figures: the error distribution, the worst draws' errors over time, the error against "
                    "each varied number.\n\n"
                    "What NAME can be:\n"
                    "  Jp, Kpp, ...            a number of the true parameter set (SI units); on a rotor-fidelity\n"
                    "                          set also h_cm, Cp, Cy, main.J, tail.kf_fwd, ... (docs/stand-model.md)\n"
                    "  CONTROLLER.FIELD        a field of the swept controller's scenario table, as the scenario\n"
                    "                          file spells it: pid.omega[0] (one axis), pid.omega (both, each\n"
                    "                          drawn on its own), pid.zeta, lqr.q[1], learning.pitch.alpha_1,\n"
                    "                          learning.alpha_1 (pitch and yaw), learning.accel_filter_hz\n"
                    "  reference.FIELD         the reference: reference.pitch.amplitude_deg, reference.amplitude_deg\n"
                    "                          (both axes), reference.yaw.omega_rad_s, ... (degrees where the\n"
                    "                          file has them); likewise initial_state.FIELD, disturbance.pitch\n"
                    "Controller and scenario fields, and --controller policy, run one single run per draw (a batch\n"
                    "runs one configuration and one reference for all its rollouts); draws.csv has a column per\n"
                    "drawn number (pid.omega[0], pid.omega[1]), in the unit its name or file gives it.\n\n"
                    "--from-calibration FILE draws the parameters a calibration fitted (a set 'aero-twin calibrate'\n"
                    "wrote) from a Gaussian with the fit's covariance (or, where the file records none, from its\n"
                    "95 % intervals, independently), clipped to physical values; alone or with --vary.\n\n"
                    "Draws run in chunks; draws.csv is appended chunk by chunk, so memory does not grow with --n,\n"
                    "and a stopped sweep (Ctrl-C, a kill) keeps every finished chunk: --resume DIR with the same\n"
                    "options continues it. Before it goes on, the sweep times its first chunk and prints (unless\n"
                    "--quiet) the estimated wall time and peak memory; a local sweep whose memory would exceed the\n"
                    f"machine's MemAvailable (or {MEM_AVAILABLE_ENV}, in MB) is refused.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Examples:\n"
               "  aero-twin sweep --scenario case1 --controller learning --vary Jp=20% --vary Kpp=30% "
               "--n 1000 --seed 1 --out out/sweep\n"
               "  aero-twin sweep --params quanser --controller-params paper --vary Dp=50% --n 200 --seed 2 "
               "--plant analytic --out out/sweep-q\n"
               "  aero-twin sweep --vary Jy=10% --n 500 --seed 3 --executor ray --ray-address 127.0.0.1:6379 "
               "--out out/sweep-ray\n"
               "  aero-twin sweep --controller pid --vary pid.omega=20% --vary reference.amplitude_deg=10% --n 200 "
               "--out out/sweep-pid\n"
               "  aero-twin sweep --controller learning --vary learning.alpha_1=30% --vary learning.alpha_d=30% "
               "--n 200 --out out/sweep-rates\n"
               "  aero-twin sweep --controller policy --policy mypolicy.py:act --vary Jp=20% --n 50 "
               "--out out/sweep-policy\n"
               "  aero-twin sweep --from-calibration my-stand.toml --controller thesis-pid --n 1000 --out out/sweep-cal\n"
               "  aero-twin sweep --resume out/sweep-cal --from-calibration my-stand.toml --controller thesis-pid "
               "--n 1000",
    )
    add_scenario(p)
    add_disturbance_file(p)
    p.add_argument("--controller", default="learning", choices=WITH_POLICY,
                   help="controller to test: the paper's learning controller, the PID / LQR baselines, the thesis' five (thesis-pd ... thesis-srft), or a learned "
                        "policy (--policy) (default: %(default)s)")
    add_policy_options(p)
    p.add_argument("--vary", action="append", default=[], metavar="NAME=P%",
                   help="vary NAME uniformly within ±P%% of its nominal value; repeatable. NAME: a true parameter "
                        "(Jp), a field of the controller's scenario table (pid.omega, pid.omega[0], "
                        "learning.alpha_1, learning.pitch.alpha_1) or of the reference, initial_state or "
                        "disturbance (reference.amplitude_deg); see above")
    p.add_argument("--from-calibration", default=None, metavar="FILE",
                   help="draw the parameters a calibration fitted from its uncertainty: a set written by 'aero-twin "
                        "calibrate' (or a shipped calibrated set, e.g. real-aero); it is the nominal true set")
    p.add_argument("--n", type=int, default=100, metavar="N", help="number of draws (default: %(default)s)")
    p.add_argument("--seed", type=seed, default=0, metavar="N", help="seed of the draws (default: %(default)s)")
    p.add_argument("--plant", default="mujoco", choices=PLANTS,
                   help="the MuJoCo twin or the paper's analytic model (default: %(default)s)")
    p.add_argument("--params", default=None, metavar="NAME|FILE",
                   help="the nominal true parameters the draws vary (default: the scenario's)")
    p.add_argument("--controller-params", default=None, metavar="NAME|FILE",
                   help="the parameters the controller believes, not varied (default: the scenario's)")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="seconds per draw (default: the scenario's)")
    p.add_argument("--executor", default="local", choices=EXECUTORS,
                   help="local: a process per core; ray: tasks on a Ray cluster (extra 'ray') (default: %(default)s)")
    p.add_argument("--engine", default="auto", choices=ENGINES,
                   help="how each chunk of draws runs: batch (the batch engine on mujoco.batch), compiled (one "
                        "compiled single run per draw), or auto: compiled where the compiled loop builds, the "
                        "faster here; the figures agree to round-off. Controller or scenario fields and --controller policy "
                        "run single runs whatever the choice; batch is then refused (default: %(default)s)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="processes of the local executor (default: all cores)")
    p.add_argument("--ray-address", default=None, metavar="HOST:PORT",
                   help="Ray cluster to use (default: RAY_ADDRESS, else a local instance)")
    p.add_argument("--out", default=None, metavar="DIR", help=f"output directory (default: {DEFAULT_OUT})")
    p.add_argument("--resume", default=None, metavar="DIR",
                   help="continue the stopped sweep in DIR (give the options it ran with: they are checked)")
    p.add_argument("--quiet", action="store_true", help="no estimate, no progress display")
    p.set_defaults(func=main)


def _interrupt(signum, frame):
    raise KeyboardInterrupt


def _say(args):
    return (lambda text: None) if args.quiet else (lambda text: print(f"sweep: {text}", file=sys.stderr, flush=True))


def main(args) -> int:
    if not args.vary and args.from_calibration is None:
        raise UserError("give at least one --vary NAME=PERCENT%, e.g. --vary Jp=20%, or --from-calibration FILE.")
    variations = [parse_vary(v) for v in args.vary]
    check_policy([args.controller], args)
    if args.n < 1:
        raise UserError(f"--n must be a positive number of draws, got {args.n}.")
    if args.resume is not None and args.out is not None and Path(args.out) != Path(args.resume):
        raise UserError(f"--resume {args.resume} continues the sweep in that directory; leave --out out "
                        f"(it gives {args.out}).")
    where = args.resume or args.out or DEFAULT_OUT
    sc = load_scenario(args)
    checked = check_run(sc, params=args.params or args.from_calibration, controller_params=args.controller_params,
                        duration=args.duration)
    out = out_dir(where, owner="sweep")                  # before the draws: a bad --out must not cost a sweep
    state = read_state(out)
    if args.resume is not None and (state is None or not (out / "draws.csv").is_file()):
        raise UserError(f"--resume {args.resume}: it holds no sweep to continue (no {STATE} and draws.csv).")
    if args.resume is None and state is not None and not state.get("complete"):
        raise UserError(f"--out {out} holds a sweep that did not finish; continue it with --resume {out} (and the "
                        f"options it ran with), or give another --out.")
    plan = plan_sweep(sc, args.controller, variations, args.n, args.seed, plant=args.plant, params=args.params,
                      controller_params=args.controller_params, duration=args.duration, executor=args.executor,
                      workers=args.workers, ray_address=args.ray_address, engine=args.engine, policy=args.policy,
                      policy_rate_hz=args.policy_rate, calibration=args.from_calibration,
                      chunks=Layout(**state["layout"]) if args.resume is not None else None)
    say = _say(args)
    stats = plan.stats()
    table_path = out / "draws.csv"
    before, nominal, head = 0, {}, None
    if args.resume is not None:
        refusal = resume_refusal(state["identity"], plan, args.resume)
        if refusal:
            raise UserError(refusal)
        head, nominal = state["header"], state["nominal"]
        before = finished_rows(table_path, head, plan.layout)
        for draws, values, metrics in read_rows(table_path, len(plan.columns), head[1 + len(plan.columns):]):
            stats.add(draws, values, metrics)
        say(f"resuming {out}: {before} of {plan.n} draws ran before")
    first = plan.layout.chunks_done(before)
    start = time.perf_counter()
    est = None
    if first < plan.layout.count:
        # the timed chunk: in this process, before anything is written
        indices, m = run_job(plan.job(first))
        timed = time.perf_counter() - start
        draws, values, metrics, nom = plan.split(indices, m)
        nominal = nom if nom is not None else nominal
        head = head or header(plan.columns, figure_names(metrics))
        row_bytes = len(rows_text(draws, values, metrics, head[1 + len(plan.columns):])) / max(1, draws.size)
        est = estimate(plan, int(draws.size), timed, plan.n - before - int(draws.size), rss_bytes(), row_bytes)
        say(est.sentence(plan))
        present = table_path.stat().st_size if args.resume is not None else 0
        check_fits(est, plan, disk_free=shutil.disk_usage(out).free + present)
        state = {"identity": plan.identity(), "layout": plan.layout.to_json(), "header": head, "nominal": nominal,
                 "complete": False, "estimate": est.to_json()}
        if args.resume is None:
            for stale in ("summary.json", FAILED_TABLE):     # another sweep's, which these draws replace
                (out / stale).unlink(missing_ok=True)
        table = DrawsTable(table_path, head, append=args.resume is not None)
        write_state(out, state)
        bar = Progress(plan.n - before, f"sweep {sc.name} {args.controller} on {args.plant} with "
                                        f"'{checked.true_params.name}'", enabled=not args.quiet)

        def done(indices, m):
            draws, values, metrics, _ = plan.split(indices, m)
            table.write(draws, values, metrics)
            stats.add(draws, values, metrics)
            bar.update(stats.count - before, f"{stats.count}/{plan.n} draws")

        previous = signal.signal(signal.SIGTERM, _interrupt)    # a kill stops the sweep as Ctrl-C does
        try:
            table.write(draws, values, metrics)
            stats.add(draws, values, metrics)
            bar.update(stats.count - before, f"{stats.count}/{plan.n} draws")
            execute(plan.jobs(range(first + 1, plan.layout.count)), done, executor=plan.executor,
                    workers=plan.workers, ray_address=plan.ray_address)
        except KeyboardInterrupt:
            table.close()
            bar.close()
            print(f"aero-twin: sweep stopped after {stats.count} of {plan.n} draws; {table_path} keeps them; "
                  f"continue with --resume {out} and the same options.", file=sys.stderr)
            raise
        finally:
            signal.signal(signal.SIGTERM, previous)
            table.close()
        bar.close()
    wall = time.perf_counter() - start
    state["complete"] = True
    write_state(out, state)
    try:
        check_some_ran(stats, plan.scenario, args.params)
    except UserError as exc:
        kept = table_path.replace(out / FAILED_TABLE)
        (out / STATE).unlink()
        raise UserError(f"{str(exc).rstrip('.')} (the draws' rows are kept in {kept}).") from None
    summary = summarize_sweep(plan, stats, nominal, wall, resumed_rows=before)
    if est is not None:
        summary["estimate"] = est.to_json()
    files = write_report(plan, stats, summary, nominal, out, {"table": table_path})
    _report(args, plan, summary, files, out)
    return 0


def _report(args, plan, s: dict, files: dict, out: Path) -> None:
    """The lines a finished sweep prints."""
    rms = s["statistics"].get("rms_error_deg_total", {})
    nominal = s["nominal"].get("rms_error_deg_total")
    drawn = [v.name for v in plan.variations]
    drawn = "" if drawn == [v.name for v in map(parse_vary, args.vary)] else f"drawn: {', '.join(drawn)}; "
    what = list(args.vary)
    if plan.prior is not None:
        what.append(f"{', '.join(plan.prior.names)} from the calibration {args.from_calibration}")
    resumed = f", {s['resumed']['draws_before']} of them before --resume" if "resumed" in s else ""
    print(f"{plan.n} draws of {', '.join(what)} ({drawn}{plan.scenario.name}, {s['controller']} on {plan.plant}, "
          f"{s['params']}; {'batch engine' if s['engine'] == 'batch' else 'single runs'}{resumed}): total RMS error "
          f"median {rms.get('p50', float('nan')):.4g} deg, 95th percentile {rms.get('p95', float('nan')):.4g} deg, "
          f"worst {rms.get('max', float('nan')):.4g} deg (nominal {nominal if nominal is None else f'{nominal:.4g}'} "
          f"deg); {s['failed']} failed; {s['wall_time_s']:.1f} s wall")
    if s["failed"]:
        f = s["failures"]
        when = f", from t = {f['fail_time_s']['min']:.4g} s" if "fail_time_s" in f else ""
        print(f"{s['failed']} of {plan.n} draws failed ({f['reason']}{when}); their RMS errors are NaN "
              f"in {files['table']} and left out of the statistics")
    top = [d for d in s["drivers"] if d["rank_correlation"] is not None][:3]
    if top and len(plan.columns) > 1:
        print("the error follows most " + ", ".join(f"{d['name']} (rank correlation {d['rank_correlation']:+.2f})"
                                                     for d in top))
    print(f"wrote {files['table']}, {files['summary']} and 3 figures in {out}")
