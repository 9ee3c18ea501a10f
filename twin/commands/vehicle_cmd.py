"""``aero-twin vehicle``: serve the twin, the analytic model or the real AERO as a MAVLink vehicle."""

from __future__ import annotations

import argparse
import json
import signal
import sys
import time
from pathlib import Path

from twin.core import disturbance_file
from twin.core import params as paramsets
from twin.core.errors import UserError
from twin.core.outputs import out_dir, out_file
from twin.io.live.server import parse_address
from twin.io.log import McapRecorder
from twin.io.mavlink import protocol as P
from twin.io.mavlink import step_codec
from twin.io.mavlink.channel import open_channel
from twin.io.mavlink.settings import plant_engine
from twin.io.mavlink.signing import load_key
from twin.io.mavlink.stats import VEHICLE_PHASES
from twin.io.mavlink.vehicle import MODES, Vehicle
from twin.io.mavlink.watchdog import DEFAULT_COMMAND_TIMEOUT_S, DEFAULT_HEARTBEAT_TIMEOUT_S
from twin.plants.hardware.quanser import QuanserConfig, QuanserPlant
from twin.plants.mujoco_plant import model_xml
from twin.plants.plant_registry import make_plant
from twin.sim.kernel.stepper import compiled_or_python

BACKENDS = ("twin", "mujoco", "analytic", "quanser")
DEFAULT_LISTEN = "udpin:127.0.0.1:14560"
ENGINES = ("auto", "compiled", "python")
DEFAULT_GCS = "udpout:127.0.0.1:14550"


def register(sub) -> None:
    p = sub.add_parser(
        "vehicle", help="serve the twin (or the real AERO) as a MAVLink vehicle",
        description="Serve a plant as MAVLink system 1, component 1: HEARTBEAT, SYS_STATUS, ATTITUDE and "
                    "ACTUATOR_OUTPUT_STATUS out; SET_ACTUATOR_CONTROL_TARGET, arm/disarm and parameters in. "
                    "Starts disarmed at 0 V. The controller connects on --listen ('aero-twin fly'); ground "
                    "stations get the stream on each --gcs link and see the controller's component through "
                    "the vehicle's routing. docs/mavlink.md has the message set and the MAVProxy/QGroundControl "
                    "how-to.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Examples:\n"
               "  aero-twin vehicle --mode lockstep                 the MuJoCo twin, as fast as the controller\n"
               "  aero-twin vehicle --mode lockstep --listen shm:aero   faster still, for a controller on this host\n"
               "  aero-twin vehicle --out out/stand-day1            its log in out/stand-day1/vehicle-<time>.mcap\n"
               "  aero-twin vehicle --mode realtime --gcs udpout:127.0.0.1:14550 --gcs tcpin:127.0.0.1:5760\n"
               "  aero-twin vehicle --backend quanser --mode realtime --signing-key stand.key",
    )
    p.add_argument("--backend", default="twin", choices=BACKENDS,
                   help="twin (= mujoco), analytic (the paper's equations) or quanser (the real AERO through "
                        "Quanser's HIL API) (default: %(default)s)")
    p.add_argument("--mode", default="realtime", choices=MODES,
                   help="realtime: the plant runs on the monotonic clock; lockstep: one control period per "
                        "command (default: %(default)s)")
    p.add_argument("--listen", default=DEFAULT_LISTEN, metavar="URL",
                   help="the controller's link (default: %(default)s); shm:NAME for a controller on this host "
                        "in lockstep, the fastest link there is ('aero-twin fly --connect shm:NAME')")
    p.add_argument("--gcs", action="append", default=None, metavar="URL",
                   help=f"a ground-station link, repeatable (default: {DEFAULT_GCS}); --no-gcs for none")
    p.add_argument("--no-gcs", action="store_true", help="no ground-station link")
    p.add_argument("--gcs-rate", type=float, default=None, metavar="HZ",
                   help="ATTITUDE and ACTUATOR_OUTPUT_STATUS rate on ground-station links, Hz of wall clock "
                        "(default: the control rate; 50 suits MAVProxy, which is slow at 1 kHz)")
    p.add_argument("--params", default="paper", metavar="NAME|FILE",
                   help=f"the simulated plant's parameters: {', '.join(paramsets.BUILTIN)} or a TOML file "
                        "(default: %(default)s)")
    p.add_argument("--disturbance", default=None, metavar="FILE",
                   help="a disturbance file ([[disturbance]] entries: payload, friction) added to the simulated "
                        "stand, each at_s seconds after the plant's reset (docs/disturbances.md)")
    p.add_argument("--rate", type=float, default=1000.0, metavar="HZ", help="control rate (default: %(default)s)")
    p.add_argument("--engine", default="auto", choices=ENGINES,
                   help="who steps a simulated plant: the compiled loop's C (one ctypes call a step; the same "
                        "measurements bit for bit), Python, or auto: compiled where it can (not the analytic "
                        "stand model) (default: %(default)s)")
    p.add_argument("--cmd-timeout", type=float, default=DEFAULT_COMMAND_TIMEOUT_S, metavar="S",
                   help="command watchdog in realtime mode (default: %(default)s s)")
    p.add_argument("--hb-timeout", type=float, default=DEFAULT_HEARTBEAT_TIMEOUT_S, metavar="S",
                   help="disarm when the controller's heartbeat is silent this long (default: %(default)s s)")
    p.add_argument("--signing-key", default=None, metavar="FILE",
                   help="MAVLink 2 signing on the control link: 32 raw bytes, 64 hex characters or a passphrase")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="stop after this many seconds of wall clock (default: until Ctrl-C or SIGTERM)")
    p.add_argument("--card", default="quanser_aero_usb", metavar="TYPE",
                   help="quanser backend: card type, quanser_aero_usb or quanser_aero2_usb (default: %(default)s)")
    p.add_argument("--card-id", default="0", metavar="ID",
                   help="quanser backend: board identifier; 0@tcpip://localhost:18950 for the virtual AERO 2")
    p.add_argument("--out", default="out/vehicle", metavar="DIR",
                   help="where the vehicle's MCAP log goes, as vehicle-<UTC start time>.mcap (default: %(default)s)")
    p.add_argument("--log", default=None, metavar="FILE.mcap",
                   help="the MCAP log's file instead (every control step: true and measured state, applied volts, "
                        "armed, failsafe, latency; every STATUSTEXT as a log event)")
    p.add_argument("--no-log", action="store_true",
                   help="no MCAP log (logging costs some microseconds a control step, docs/logs.md; the "
                        "benchmark runs without)")
    p.add_argument("--stats-json", default=None, metavar="FILE",
                   help="write the counters and the latency / lateness percentiles here when stopping")
    p.add_argument("--trace-phases", action="store_true",
                   help="lockstep: time-stamp every step's phases (command received, decoded, plant stepped, "
                        "measurement framed and sent) and write them under 'phases' in --stats-json (the "
                        "benchmark's breakdown, docs/performance.md)")
    p.add_argument("--foxglove", default=None, metavar="[HOST:]PORT",
                   help="also serve Foxglove's WebSocket protocol on HOST:PORT (HOST 127.0.0.1 unless given): the "
                        "log's topics live, the parameters above as Foxglove parameters, arm/disarm/reset as "
                        "services (docs/live.md)")
    p.add_argument("--quiet", action="store_true", help="print only errors")
    p.set_defaults(func=main)


def plant_factory(args):
    """``(factory, simulated)`` for the chosen backend."""
    if not (args.rate > 0 and args.rate <= 100000):
        raise UserError(f"--rate must be a positive number of Hz up to 100000, got {args.rate}.")
    dt = 1.0 / args.rate
    if args.backend == "quanser":
        if args.disturbance is not None:
            raise UserError("--disturbance adds a payload or friction to a simulated stand; the quanser backend "
                            "is the real one (put the mass on it).")
        plant = QuanserPlant(cfg=QuanserConfig(card_type=args.card, card_id=args.card_id), control_period=dt)
        return (lambda disturbance, realism: plant), False
    kind = "analytic" if args.backend == "analytic" else "mujoco"
    true_params = paramsets.load(args.params)
    # fail now, in one sentence, if it cannot be built (or not stepped as --engine asks)
    changes = ()
    if args.disturbance is not None:
        changes = disturbance_file.load(args.disturbance)
    compiled_or_python(make_plant(kind, true_params, control_period=dt, changes=changes), args.engine).close()

    def factory(disturbance, realism):
        plant = make_plant(kind, true_params, control_period=dt, disturbance=disturbance, realism=realism,
                           changes=changes)
        return compiled_or_python(plant, args.engine)
    return factory, True


def write_stats(stats, path, **extra) -> None:
    """The vehicle's counters and timing percentiles as JSON (for benchmarks and scripts)."""
    doc = {**extra, "steps": stats.steps, "commands": stats.commands, "duplicates": stats.duplicates,
           "rejected": dict(stats.rejected), "failsafes": [reason for _, reason in stats.failsafes],
           "overruns": stats.overruns, "cpu_s": stats.cpu_s, **stats.percentiles()}
    if stats.phases is not None:
        doc["phases"] = {"columns": ["step", *VEHICLE_PHASES], "clock": "CLOCK_MONOTONIC ns",
                         "rows": [list(r) for r in stats.phases]}
    Path(path).write_text(json.dumps(doc, indent=2) + "\n")


def log_path(args) -> Path | None:
    """The vehicle's MCAP file: ``--log``, else a new ``vehicle-<UTC time>.mcap`` in ``--out``; None with ``--no-log``.

    Raises
    ------
    UserError
        For ``--log`` together with ``--no-log``, or a log whose directory cannot be created.
    """
    if args.no_log:
        if args.log:
            raise UserError("--log and --no-log contradict each other; give one.")
        return None

    if args.log:
        return out_file(args.log)
    out = out_dir(args.out, owner="vehicle")
    stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
    path, n = out / f"vehicle-{stamp}.mcap", 1
    while path.exists():            # two vehicles started in the same second keep their own logs
        path, n = out / f"vehicle-{stamp}-{n}.mcap", n + 1
    return path


def _raise_interrupt(signum, frame):
    raise KeyboardInterrupt


def main(args) -> int:
    for name, v in (("--cmd-timeout", args.cmd_timeout), ("--hb-timeout", args.hb_timeout)):
        if not (v > 0 and v < 3600):
            raise UserError(f"{name} must be a positive number of seconds, got {v}.")
    if args.duration is not None and not args.duration > 0:
        raise UserError(f"--duration must be a positive number of seconds, got {args.duration}.")
    if args.trace_phases and not args.stats_json:
        raise UserError("--trace-phases writes the timestamps into the --stats-json file; give --stats-json FILE.")
    key = load_key(args.signing_key) if args.signing_key else None
    gcs_urls = [] if args.no_gcs else (args.gcs or [DEFAULT_GCS])

    def log(level, text):
        if not args.quiet or level == "error":
            print(f"vehicle: {text}", file=sys.stderr, flush=True)

    mcap_path = log_path(args)            # checked before any link opens or the stand is touched
    fox_address = None
    if args.foxglove is not None:
        fox_address = parse_address(args.foxglove, "--foxglove")
    factory, simulated = plant_factory(args)
    mjcf = None                 # the simulated plant's MJCF: the 3D scene of its log and live view
    if simulated:
        mjcf = model_xml(paramsets.load(args.params))
    channels = []
    links = []            # the Foxglove server, closed with the MAVLink links
    # A SIGTERM from the moment the control link can be seen (a supervisor may stop the vehicle at once)
    # is held until serve() starts, then stops it as SIGINT does: the statistics are still written.
    sigterm_pending = []
    previous = signal.signal(signal.SIGTERM, lambda signum, frame: sigterm_pending.append(signum))
    try:
        control = open_channel(args.listen, "control", *P.VEHICLE_ID, key=key, link_id=1, serve=True)
        channels.append(control)
        for i, url in enumerate(gcs_urls):
            channels.append(open_channel(url, f"gcs{i}", *P.VEHICLE_ID, link_id=2 + i, serve=True))
        recorder = None
        if mcap_path is not None:
            # lockstep waits for its controller anyway, so it writes its chunks itself (faster, see
            # twin.io.log.writer); realtime must never pause a tick for a write, so a thread does.
            recorder = McapRecorder(mcap_path, extra_meta={"command": "vehicle " + " ".join(sys.argv[2:])},
                                    model_xml=mjcf,
                                    writes_in_loop=args.mode == "lockstep")
        vehicle = Vehicle(factory, control, channels[1:], mode=args.mode, simulated=simulated,
                          command_timeout_s=args.cmd_timeout, heartbeat_timeout_s=args.hb_timeout, log=log,
                          recorder=recorder, trace_phases=args.trace_phases)
        if fox_address is not None:
            from twin.io.live.vehicle_link import attach  # foxglove-sdk: the live extra
            foxglove = attach(vehicle, *fox_address, model_xml=mjcf)
            links.append(foxglove)
            print(f"vehicle: Foxglove on {foxglove.server.url}", file=sys.stderr, flush=True)  # even --quiet: the port
        if args.gcs_rate is not None:
            ok, why = vehicle.table.set("GCS_RATE", args.gcs_rate)
            if not ok:
                raise UserError(f"--gcs-rate: {why}.")
        if not args.quiet:
            engine = f", {plant_engine(vehicle)} steps" if simulated else ""
            engine += f", frames in {step_codec.ENGINE_DETAIL}"
            print(f"vehicle: {args.backend} ({args.params if simulated else args.card}{engine}) {args.mode} at "
                  f"{args.rate:g} Hz; controller on {args.listen}; ground stations on "
                  f"{', '.join(gcs_urls) or 'none'}{'; signed control link' if key else ''}; "
                  f"log {mcap_path if mcap_path is not None else 'off'}", file=sys.stderr, flush=True)
        try:
            signal.signal(signal.SIGTERM, _raise_interrupt)
            # stopped before serving: serve no time, which still leaves 0 V and counts nothing
            stats = vehicle.serve(duration_s=0.0 if sigterm_pending else args.duration)
        except KeyboardInterrupt:
            stats = vehicle.stats         # SIGINT or SIGTERM: serve() has already left 0 V
    finally:
        signal.signal(signal.SIGTERM, previous)
        for ch in channels + links:
            ch.close()
    if args.stats_json:
        write_stats(stats, args.stats_json, mode=args.mode, rate_hz=args.rate,
                    plant_engine=plant_engine(vehicle), frame_codec=step_codec.ENGINE)
    if not args.quiet:
        pct = stats.percentiles()
        lat = pct["latency"]
        late = pct["lateness"]
        rejected = dict(stats.rejected)
        print(f"vehicle: {stats.steps} steps, {stats.commands} commands, rejected {rejected or 'none'}, "
              f"{len(stats.failsafes)} failsafe(s)"
              + (f", command latency p50 {lat['p50_ms']:.3f} ms p99 {lat['p99_ms']:.3f} ms" if lat else "")
              + (f", tick lateness p99 {late['p99_ms']:.3f} ms" if late else ""), file=sys.stderr)
    return 0
