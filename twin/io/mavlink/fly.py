"""``fly``: the closed loop of ``run``, unchanged, against a vehicle over MAVLink.

The same scenario, the same controller built the same way (:func:`twin.sim.experiment.controller_for`),
the same loop (:func:`twin.sim.loop.run_loop`), the same summary (:func:`twin.core.summary.summarize`) and
figures: only the plant is a :class:`~twin.io.mavlink.remote_plant.RemotePlant`. Before the run the
scenario's disturbance and sensor realism are set on a simulated vehicle through its parameters, so
a lockstep twin reproduces ``run`` of the same scenario.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

from twin.core import params as paramsets
from twin.core.errors import UserError
from twin.sim.experiment import RunResult, controller_for, effective_realism, realism_meta, run_meta
from twin.sim.loop import run_loop
from twin.io.mavlink import protocol as P
from twin.io.mavlink.links import open_channel
from twin.io.mavlink.param_protocol import f32
from twin.io.mavlink.remote_plant import SKIP_IDS, RemotePlant, VehicleStopped
from twin.io.mavlink.tunables import controller_table
from twin.core.recording import MemoryRecorder
from twin.sim.scenarios import Scenario
from twin.plants.sensors import Realism
from twin.core.summary import summarize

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


def fly_scenario(sc: Scenario, controller_name: str, connect: str, *, controller_params: str | None = None,
                 duration: float | None = None, seed: int | None = None, realistic: bool | None = None,
                 key: bytes | None = None, recorders=(), progress=None, log=None,
                 connect_timeout_s: float = 5.0, policy=None, policy_rate_hz: float | None = None) -> FlyResult:
    """Fly ``sc`` with ``controller_name`` on the vehicle at ``connect``; arm, run, disarm.

    Raises
    ------
    UserError
        No vehicle on the link, a control rate that differs from the scenario's, a vehicle that
        refuses the scenario's settings.
    VehicleStopped, KeyboardInterrupt
        The vehicle disarmed or went silent, or the run was interrupted (SIGINT, SIGTERM); the vehicle
        has been disarmed and the partial result is in ``exc.result``.
    """
    log = log or (lambda level, text: None)
    belief = paramsets.load(controller_params or sc.controller_params)
    true_params = paramsets.load(sc.params)
    controller = controller_for(sc, controller_name, belief, sc.control_period, policy, policy_rate_hz)
    channel = open_channel(connect, "control", *P.CONTROLLER_ID, key=key, skip_ids=SKIP_IDS)
    try:
        plant = RemotePlant(channel, tunables=controller_table(controller), log=log,
                            connect_timeout_s=connect_timeout_s)
        if not math.isclose(plant.control_period, sc.control_period, rel_tol=1e-6):
            raise UserError(f"the vehicle runs at {1 / plant.control_period:g} Hz but scenario '{sc.name}' at "
                            f"{sc.control_rate_hz:g} Hz; start the vehicle with --rate {sc.control_rate_hz:g}.")
        plant.control_period = sc.control_period     # the same double as the in-process run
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
        meta = run_meta(sc, controller, "mavlink", true_params, belief)
        meta.update({
            "v_max": plant.v_max, "vehicle_link": connect, "vehicle_mode": plant.mode,
            "vehicle_simulated": simulated,
            "realism": realism_meta(realism),
        })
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
        out = FlyResult(rec, summary, vehicle=plant.last_text)
        if stopped is not None:
            stopped.result = out
            raise stopped
        return out
    finally:
        channel.close()
