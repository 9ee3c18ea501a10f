"""``aero-twin fly``: the closed loop of ``run`` against a vehicle over MAVLink; the same summary and figures."""

from __future__ import annotations

import argparse
import signal
import sys

from twin.commands.common import WITH_POLICY, add_policy_options, add_scenario, check_policy, seed
from twin.commands.live_options import LiveSession, add_live_options
from twin.commands.run_outputs import clear_stale
from twin.core.outputs import out_dir
from twin.core.summary import write_summary
from twin.io.live.mailbox import Mailbox
from twin.io.log import McapRecorder
from twin.io.mavlink.fly import fly_scenario
from twin.io.mavlink.remote_plant import VehicleStopped
from twin.io.mavlink.signing import load_key
from twin.present.plots import paper_figures
from twin.present.progress import Progress
from twin.sim import scenarios
from twin.sim.experiment import check_run

DEFAULT_CONNECT = "udpout:127.0.0.1:14560"


def register(sub) -> None:
    p = sub.add_parser(
        "fly", help="run a controller against a MAVLink vehicle (the twin or the real AERO)",
        description="Connect to an 'aero-twin vehicle', set the scenario's disturbance and sensor realism on a "
                    "simulated one, reset, arm, run the scenario with the chosen controller, disarm; write "
                    "DIR/summary.json (as 'run' does, plus the link's timing and what the vehicle said it is) and "
                    "the paper's figures. A simulated vehicle must simulate the scenario's parameter set (its "
                    "read-only PLANT_* parameters say which); another is refused unless --accept-vehicle-params. The "
                    "controller is MAVLink component 191 of system 1 and serves its gains, desired gains and "
                    "learning rates as parameters while it runs.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Examples:\n"
               "  aero-twin vehicle --mode lockstep &\n"
               "  aero-twin fly --scenario case1 --controller learning --out out/fly\n"
               "  aero-twin fly --connect udpout:127.0.0.1:14560 --scenario case2 --controller lqr --duration 20",
    )
    p.add_argument("--connect", default=DEFAULT_CONNECT, metavar="URL",
                   help="the vehicle's control link (default: %(default)s)")
    add_scenario(p)
    p.add_argument("--controller", default="learning", choices=WITH_POLICY,
                   help="the paper's simple learning controller, the PID / LQR baselines, a learned policy "
                        "(--policy), or one of the thesis family (thesis-pd, ...; docs/controllers.md) "
                        "(default: %(default)s)")
    add_policy_options(p)
    p.add_argument("--controller-params", default=None, metavar="NAME|FILE",
                   help="the parameters the controller believes (default: the scenario's)")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="seconds (default: the scenario's)")
    p.add_argument("--seed", type=seed, default=None, metavar="N", help="seed of a simulated vehicle's sensor noise")
    p.add_argument("--realistic-sensors", action="store_true",
                   help="encoder quantization and differentiated rates on a simulated vehicle")
    p.add_argument("--accept-vehicle-params", action="store_true",
                   help="fly a simulated vehicle whose parameter set differs from the scenario's (refused "
                        "otherwise) and label the result with the vehicle's set")
    p.add_argument("--signing-key", default=None, metavar="FILE", help="MAVLink 2 signing key (as the vehicle's)")
    p.add_argument("--no-log", action="store_true", help="do not write DIR/run.mcap")
    p.add_argument("--quiet", action="store_true", help="no progress display")
    p.add_argument("--out", default="out/fly", metavar="DIR", help="output directory (default: %(default)s)")
    add_live_options(p)
    p.set_defaults(func=main)


def _raise_interrupt(signum, frame):
    raise KeyboardInterrupt


def _recorders(args, out):
    if args.no_log:
        return []
    return [McapRecorder(out / "run.mcap", extra_meta={"command": "fly " + " ".join(sys.argv[2:])})]


def main(args) -> int:
    check_policy([args.controller], args)
    sc = scenarios.load(args.scenario)
    check_run(sc, controller_params=args.controller_params, duration=args.duration)
    key = load_key(args.signing_key) if args.signing_key else None
    out = out_dir(args.out, owner="fly")
    mailbox = bridge = None
    if args.live is not None:       # the controller's parameters in Foxglove, applied between steps
        mailbox = Mailbox()
        from twin.io.live.tuning import ParamBridge  # foxglove-sdk: the live extra
        bridge = ParamBridge(None, mailbox)
    live = LiveSession(args, f"aero-twin fly {sc.name} {args.controller}", quiet=args.quiet, listener=bridge)
    try:
        status = _fly(args, sc, key, out, live, mailbox, bridge, paper_figures)
        if status == 0:
            live.linger()
    finally:
        live.close()
    return status


def _fly(args, sc, key, out, live, mailbox, bridge, paper_figures) -> int:
    bar = Progress(1.0, f"{sc.name} {args.controller} over {args.connect}", enabled=not args.quiet)

    # on a terminal a message starts a line of its own, off the progress bar's; elsewhere the bar draws no
    # line to leave, and a newline would put a blank line before every message
    off_bar = "\n" if bar.tty and bar.enabled else ""

    def log(level, text):
        if level != "info" or not args.quiet:
            print(f"{off_bar}fly: {text}", file=sys.stderr, flush=True)

    previous = signal.signal(signal.SIGTERM, _raise_interrupt)
    status = 0
    try:
        res = fly_scenario(sc, args.controller, args.connect, controller_params=args.controller_params,
                           duration=args.duration, seed=args.seed,
                           realistic=True if args.realistic_sensors else None, key=key,
                           recorders=_recorders(args, out) + live.recorders(mailbox), progress=bar.update, log=log,
                           accept_vehicle_params=args.accept_vehicle_params, policy=args.policy,
                           policy_rate_hz=args.policy_rate,
                           on_plant=(lambda plant: bridge.bind(plant.server)) if bridge is not None else None)
    except VehicleStopped as exc:
        res = getattr(exc, "result", None)
        if res is None:
            raise
        print(f"aero-twin: error: {exc}", file=sys.stderr)
        status = exc.exit_code
    except KeyboardInterrupt as exc:
        res = getattr(exc, "result", None)
        if res is None:
            raise
        print("aero-twin: interrupted; the vehicle was disarmed and what ran is summarized.", file=sys.stderr)
        status = 130
    finally:
        signal.signal(signal.SIGTERM, previous)
        bar.close()
    write_summary(res.summary, out / "summary.json")
    figs = paper_figures(res.recording, out, f"{sc.name}, {args.controller} (MAVLink {res.summary['link']['mode']})") \
        if res.recording.data.shape[0] > 1 else {}
    s = res.summary
    if "rms_error_deg" in s:
        link = s["link"]
        rt = link.get("round_trip")
        v = s.get("vehicle") or {}
        print(f"{sc.name} {args.controller} over MAVLink ({link['mode']}) on {v.get('backend', 'a vehicle')} "
              f"with {s.get('params')}: RMS error (2nd half) pitch "
              f"{s['rms_error_deg']['pitch']:.4f} deg, yaw {s['rms_error_deg']['yaw']:.4f} deg; "
              f"{s['steps']} steps in {s['wall_time_s'] or float('nan'):.2f} s wall"
              + (f"; round trip p50 {rt['p50_ms']:.3f} ms, p99 {rt['p99_ms']:.3f} ms" if rt else "")
              + (f"; {link['held_measurements']} measurements held" if link["held_measurements"] else ""))
    print(f"wrote {out / 'summary.json'} and {len(figs)} figures in {out}")
    clear_stale(out, [out / "summary.json", *figs.values()] + ([] if args.no_log else [out / "run.mcap"]),
                ("summary.json", "run.mcap"))
    reported = s.get("link", {}).get("vehicle_reported") or {}
    if not args.quiet and {"LAT_P50", "LAT_P99"} <= reported.keys():
        print(f"vehicle-side command latency over its last second: p50 {reported['LAT_P50']:.3f} ms, "
              f"p99 {reported['LAT_P99']:.3f} ms")
    return status
