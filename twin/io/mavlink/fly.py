"""``fly``: the closed loop of ``run``, unchanged, against a vehicle over MAVLink.

The same scenario, the same controller built the same way (:func:`twin.sim.experiment.controller_for`),
the same loop (:func:`twin.sim.loop.run_loop`), the same summary (:func:`twin.core.summary.summarize`) and
figures: only the plant is a :class:`~twin.io.mavlink.remote_plant.RemotePlant`. Before the run the
scenario's disturbance and sensor realism are set on a simulated vehicle through its parameters, so
a lockstep twin reproduces ``run`` of the same scenario; the vehicle's read-only ``PLANT_*``
parameters say which plant and parameter set it simulates (or that it is the real stand), and that,
not the scenario's wish, is what the run's record names (:func:`vehicle_params_check`).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

from twin.core import params as paramsets
from twin.core.errors import UserError
from twin.core.recording import MemoryRecorder
from twin.core.summary import summarize
from twin.io.mavlink import protocol as P
from twin.io.mavlink.channel import open_channel
from twin.io.mavlink.param_protocol import f32
from twin.io.mavlink.remote_plant import SKIP_IDS, RemotePlant, VehicleStopped
from twin.io.mavlink.settings import VehicleIdentity, read_identity
from twin.io.mavlink.tunables import controller_table
from twin.plants.sensors import Realism
from twin.sim.experiment import RunResult, controller_for, effective_realism, realism_meta, run_meta
from twin.sim.loop import run_loop
from twin.sim.scenarios import Scenario

#: Channels the link adds to a log (``link.*``), per step.
LINK_CHANNELS = ("link.round_trip_s", "link.compute_s", "link.held")


def vehicle_settings(sc: Scenario, realism: Realism, accel: bool = True) -> dict[str, float]:
    """The vehicle parameters that put a simulated vehicle in the scenario's conditions.

    ``accel``: whether the controller reads the true acceleration (``MEAS_ACCEL``; computing it
    costs the twin a forward pass per step).
    """
    d = sc.disturbance
    counts = realism.encoder_counts or (0, 0)
    return {
        "MEAS_ACCEL": 1.0 if accel else 0.0,
        "DIST_KIND": 1.0 if d.kind == "torque" else 0.0, "DIST_PITCH": d.pitch, "DIST_YAW": d.yaw,
        "DIST_START": d.start_s,
        "REAL_ENC_P": float(counts[0]), "REAL_ENC_Y": float(counts[1]),
        "REAL_RATE_ENC": float(realism.rate_from_encoder), "REAL_RATE_HZ": realism.rate_filter_hz,
        "REAL_NOISE": realism.noise_std_rad, "REAL_SEED": float(realism.seed),
        "REAL_ROTOR_TAU": realism.rotor_tau_s,
    }


def vehicle_params_check(ident: VehicleIdentity, wanted, sc: Scenario, connect: str, accept: bool):
    """The parameter set a run on vehicle ``ident`` is labelled with, or a refusal.

    Returns the scenario's set ``wanted`` when the vehicle simulates its values, the vehicle's own set
    when ``accept`` lets a different one fly (with a warning), None for the real stand.

    Raises
    ------
    UserError
        A simulated vehicle with another set, or a vehicle that does not say what it is, without ``accept``.
    """
    if ident.simulated:
        if ident.same_params(wanted):
            return wanted
        if not accept:
            raise UserError(f"the vehicle on {connect} simulates the parameter set '{ident.params_name}' but "
                            f"scenario '{sc.name}' uses '{wanted.name}'; start the vehicle with --params "
                            f"{sc.params}, or give --accept-vehicle-params to fly the vehicle's set and label "
                            "the result with it.")
        warnings.warn(f"flying the vehicle's parameter set '{ident.params_name}' instead of '{wanted.name}' "
                      f"(scenario '{sc.name}'), as --accept-vehicle-params allows; the record names the "
                      "vehicle's.", stacklevel=3)
        return ident.params
    if ident.kind == "unknown" and not accept:
        raise UserError(f"the vehicle on {connect} does not say what plant it is (no PLANT_KIND parameter: an "
                        "older aero-twin?); give --accept-vehicle-params to fly it with the plant recorded as "
                        "'unknown'.")
    return None


class LinkTimingRecorder:
    """Wraps a recorder and appends the link's per-step timing as ``link.*`` channels."""

    def __init__(self, inner, plant: RemotePlant):
        self.inner = inner
        self.plant = plant
        self._held = 0

    def begin(self, channels, meta):
        self.inner.begin(list(channels) + list(LINK_CHANNELS), meta)

    def record(self, row):
        s = self.plant.stats
        rt = s.round_trip_s[-1] if s.round_trip_s else math.nan
        cp = s.compute_s[-1] if s.compute_s else math.nan
        held = float(s.held != self._held)
        self._held = s.held
        self.inner.record(list(row) + [rt, cp, held])

    def event(self, t, level, text):
        self.inner.event(t, level, text)

    def end(self, summary=None):
        self.inner.end(summary)


@dataclass
class FlyResult(RunResult):
    """A ``fly`` run: the recording, its summary (with a ``link`` section) and the vehicle's description."""

    vehicle: str = ""
    phases: list | None = None     # lockstep, when traced: rows of (step, *stats.CONTROLLER_PHASES)


def fly_scenario(sc: Scenario, controller_name: str, connect: str, *, controller_params: str | None = None,
                 duration: float | None = None, seed: int | None = None, realistic: bool | None = None,
                 key: bytes | None = None, recorders=(), progress=None, log=None,
                 connect_timeout_s: float = 5.0, accept_vehicle_params: bool = False,
                 trace_phases: bool = False, on_plant=None, policy=None,
                 policy_rate_hz: float | None = None) -> FlyResult:
    """Fly ``sc`` with ``controller_name`` on the vehicle at ``connect``; arm, run, disarm.

    The vehicle says what it is (:func:`twin.io.mavlink.settings.read_identity`): the record names the
    plant's parameter set the vehicle reports (or "the real stand"), never the scenario's unchecked.
    A simulated vehicle whose set differs from the scenario's is refused unless
    ``accept_vehicle_params``; then the run goes ahead and its record names the vehicle's set.

    ``on_plant(plant)``, if given, is called with the :class:`RemotePlant` once the link is up
    (``fly --live`` serves the controller's parameter table, ``plant.server``, in Foxglove).

    Raises
    ------
    UserError
        No vehicle on the link, a control rate that differs from the scenario's, a simulated vehicle
        with another parameter set (without ``accept_vehicle_params``), a vehicle that refuses the
        scenario's settings.
    VehicleStopped, KeyboardInterrupt
        The vehicle disarmed or went silent, or the run was interrupted (SIGINT, SIGTERM); the vehicle
        has been disarmed and the partial result is in ``exc.result``.

    ``trace_phases`` keeps the controller's per-step timestamps (``FlyResult.phases``) for the
    benchmark's breakdown of a lockstep step.
    """
    log = log or (lambda level, text: None)
    belief = paramsets.load(controller_params or sc.controller_params)
    wanted = paramsets.load(sc.params)
    controller = controller_for(sc, controller_name, belief, sc.control_period, policy, policy_rate_hz)
    channel = open_channel(connect, "control", *P.CONTROLLER_ID, key=key, skip_ids=SKIP_IDS)
    try:
        plant = RemotePlant(channel, tunables=controller_table(controller), log=log,
                            connect_timeout_s=connect_timeout_s, trace_phases=trace_phases)
        if on_plant is not None:
            on_plant(plant)
        if not math.isclose(plant.control_period, sc.control_period, rel_tol=1e-6):
            raise UserError(f"the vehicle runs at {1 / plant.control_period:g} Hz but scenario '{sc.name}' at "
                            f"{sc.control_rate_hz:g} Hz; start the vehicle with --rate {sc.control_rate_hz:g}.")
        plant.control_period = sc.control_period     # the same double as the in-process run
        ident = read_identity(plant.vehicle_params)
        true_params = vehicle_params_check(ident, wanted, sc, connect, accept_vehicle_params)
        realism = effective_realism(sc, realistic, seed)
        simulated = "DIST_KIND" in plant.vehicle_params
        if simulated:
            needs = getattr(controller, "needs_accel", None)
            settings = vehicle_settings(sc, realism, accel=needs is None or bool(needs))
            if "MEAS_ACCEL" not in plant.vehicle_params:
                del settings["MEAS_ACCEL"]      # a vehicle from before the parameter: it always sends it
            for name, value in settings.items():
                echoed = plant.set_vehicle_param(name, value)
                if echoed != f32(value):
                    raise UserError(f"the vehicle refused {name} = {value:g} for scenario '{sc.name}' "
                                    f"({plant.last_text or 'kept ' + format(echoed, 'g')}).")
        elif sc.disturbance.active or not realism.ideal:
            warnings.warn("the vehicle is real hardware: the scenario's disturbance and sensor realism are not "
                          "imposed (the stand has its own).", stacklevel=2)
        meta = run_meta(sc, controller, "mavlink", true_params, belief, params_name=ident.params_name)
        imposed = simulated           # the scenario's disturbance and realism are set (and echoed) only there
        meta.update({
            "v_max": plant.v_max, "vehicle_link": connect, "vehicle_mode": plant.mode,
            "vehicle_simulated": simulated,
            "realism": realism_meta(realism) if imposed else None,
        })
        if not imposed:
            meta["disturbance"] = None
        meta["vehicle"] = {"backend": ident.kind, "simulated": simulated, "params": meta["params"],
                           "params_values": meta["params_values"], "mode": plant.mode, "link": connect,
                           "realism": meta["realism"] if imposed else "the stand's own sensors",
                           "disturbance": meta["disturbance"] if imposed else "none imposed"}
        for r in recorders:
            if hasattr(r, "writes_in_loop"):
                # a lockstep loop waits on the vehicle anyway and writes its own log chunks (faster,
                # twin.io.log.writer); a realtime one must not pause a tick for a write
                r.writes_in_loop = plant.mode == "lockstep"
        memory = MemoryRecorder()
        extra = [memory] + [LinkTimingRecorder(r, plant) for r in recorders]
        completed = False
        stopped: BaseException | None = None
        try:
            result = run_loop(plant, controller, sc.reference, duration or sc.duration_s,
                              initial_state=sc.initial_state, recorders=extra, meta=meta, progress=progress)
            rec, wall, completed = result.recording, result.wall_time_s, result.completed
        except (VehicleStopped, KeyboardInterrupt) as exc:
            stopped = exc                  # the summary of what ran goes with the exception
            rec, wall = memory.recording, math.nan
        finally:
            plant.close()                  # disarm: the vehicle applies 0 V
        rec.meta["wall_time_s"] = wall
        rec.meta["completed"] = completed
        summary = summarize(rec, wall if math.isfinite(wall) else None)
        summary["plant"] = "mavlink"
        summary["link"] = {"url": connect, "mode": plant.mode, **plant.stats.summary()}
        out = FlyResult(rec, summary, vehicle=plant.last_text, phases=plant.phases)
        if stopped is not None:
            stopped.result = out
            raise stopped
        return out
    finally:
        channel.close()
