"""The environment's plant when ``connect=URL``: a MAVLink vehicle, the twin's or the stand's.

:class:`VehiclePlant` wraps the remote plant of ``fly`` (:class:`twin.io.mavlink.remote_plant.RemotePlant`)
so the environment drives a vehicle with the same safety as ``fly``: the vehicle arms at reset and
disarms (0 V) on :meth:`VehiclePlant.close`; a realtime vehicle's command watchdog (50 ms) drops to
0 V and disarms if the agent stops sending, and the episode then ends with
:class:`~twin.io.mavlink.remote_plant.VehicleStopped`.

What differs from the simulated environment, and why:

* the control rate is the vehicle's divided by a whole number: an action is sent once per vehicle
  period, ``vehicle rate / control_rate_hz`` times (the vehicle's own zero-order hold does the rest);
* a simulated vehicle is set to the scenario's disturbance and sensors as ``fly`` sets it, and its
  reset puts it at the initial state; its parameters are its own (``aero-twin vehicle --params``),
  so ``vary`` is refused;
* the real stand (a vehicle whose parameters are not a simulation's) cannot be put anywhere: reset
  disarms it (0 V), waits until both measured rates stay below ``rest_rate_deg_s`` for ``rest_s``
  seconds, and resets there (the stand zeroes its encoders where the beam rests); the initial state
  must be zero and no true state is known (``observe_true_state`` is refused, ``info['state']`` is
  NaN);
* in realtime the vehicle's clock runs on while the agent thinks: an agent slower than the watchdog
  stops the run, as it must on hardware.
"""

from __future__ import annotations

import math
import time
import types

import numpy as np

from twin.core.errors import UserError
from twin.core.measurement import Measurement
from twin.io.mavlink import protocol as P
from twin.io.mavlink.channel import open_channel
from twin.io.mavlink.fly import vehicle_settings
from twin.io.mavlink.param_protocol import f32
from twin.io.mavlink.remote_plant import SKIP_IDS, RemotePlant, VehicleStopped
from twin.io.mavlink.signing import load_key
from twin.io.mavlink.waits import wait


class VehiclePlant:
    """A vehicle behind ``url`` as the environment's plant, one environment step per :meth:`step`.

    Parameters
    ----------
    cfg : twin.envs.options.EnvConfig
        ``connect``, ``signing_key``, ``control_rate_hz``, ``disturbance``, ``realism`` and the rest
        criteria are read.
    connect_timeout_s : float

    Raises
    ------
    UserError
        No vehicle answers, a control rate the vehicle's does not divide, settings it refuses.
    """

    def __init__(self, cfg, connect_timeout_s: float = 5.0, clock=time.monotonic):
        self.cfg = cfg
        self.clock = clock
        key = load_key(cfg.signing_key) if cfg.signing_key else None
        self.channel = open_channel(cfg.connect, "control", *P.CONTROLLER_ID, key=key, skip_ids=SKIP_IDS)
        try:
            self.remote = RemotePlant(self.channel, connect_timeout_s=connect_timeout_s)
            hold = self.remote.control_period * cfg.control_rate_hz
            hold = 1.0 / hold
            if abs(hold - round(hold)) > 1e-6 * hold or round(hold) < 1:
                raise UserError(f"AeroTwin-v0 option 'control_rate_hz': {cfg.control_rate_hz:g} Hz does not divide "
                                f"the vehicle's {1 / self.remote.control_period:g} Hz into whole periods.")
            self.hold = int(round(hold))
            self.control_period = self.hold * self.remote.control_period
            self.v_max = self.remote.v_max
            self.mode = self.remote.mode
            self.simulated = "DIST_KIND" in self.remote.vehicle_params
            if self.simulated:
                settings = vehicle_settings(types.SimpleNamespace(disturbance=cfg.disturbance), cfg.realism,
                                            accel=False)
                if "MEAS_ACCEL" not in self.remote.vehicle_params:
                    del settings["MEAS_ACCEL"]
                for name, value in settings.items():
                    for _ in range(3):     # a late echo (a busy realtime vehicle) reads as a refusal: ask again
                        echoed = self.remote.set_vehicle_param(name, value)
                        if echoed == f32(value):
                            break
                    if echoed != f32(value):
                        raise UserError(f"the vehicle on {cfg.connect} refused {name} = {value:g} "
                                        f"({self.remote.last_text or 'kept ' + format(echoed, 'g')}).")
            else:
                if np.any(cfg.initial_state != 0.0):
                    raise UserError("AeroTwin-v0 option 'scenario': the real stand starts where it rests; its "
                                    "initial state must be zero.")
                if self.mode != "realtime":
                    raise UserError(f"the stand on {cfg.connect} runs in lockstep; reset waits for it to come to "
                                    "rest at 0 V, which needs its realtime stream (start the vehicle with --mode "
                                    "realtime).")
        except BaseException:
            self.channel.close()
            raise
        self._m: Measurement | None = None
        self.rest_wait_s = math.nan

    def reset(self, initial_state) -> Measurement:
        """Disarm; on the real stand wait for rest at 0 V; reset the vehicle there and arm it."""
        if self.simulated:
            self._m = self.remote.reset(initial_state)
        else:
            self.remote.arm(False)
            self.rest_wait_s = self.wait_at_rest()
            self._m = self.remote.reset(None)
        return self._m

    def wait_at_rest(self) -> float:
        """Seconds until both measured rates stayed below ``rest_rate`` for ``rest_s`` (disarmed, 0 V)."""
        cfg = self.cfg
        start = self.clock()
        still_since = None
        seen = None
        while True:
            self.remote.poll()
            newest = self.remote.newest
            now = self.clock()
            if newest is not None and newest is not seen:
                seen = newest
                m, arrival = newest
                if arrival >= start and np.all(np.abs(m.rates) < cfg.rest_rate):
                    still_since = arrival if still_since is None else still_since
                else:
                    still_since = None
            if still_since is not None and now - still_since >= cfg.rest_s:
                return now - start
            if now - start > cfg.rest_timeout_s:
                rates = "no measurement" if seen is None else \
                    f"rates {np.degrees(seen[0].rates).round(2).tolist()} deg/s"
                raise VehicleStopped(f"the stand on {cfg.connect} did not come to rest at 0 V within "
                                     f"{cfg.rest_timeout_s:g} s ({rates}; rest is below "
                                     f"{math.degrees(cfg.rest_rate):g} deg/s for {cfg.rest_s:g} s).")
            wait([self.channel], 0.05)

    def step(self, volts) -> Measurement:
        """Send ``volts`` for each of the ``hold`` vehicle periods of one environment step."""
        m = self._m
        for _ in range(self.hold):
            m = self.remote.step(volts)
        self._m = m
        return m

    def close(self) -> None:
        """Disarm (the vehicle applies 0 V) and close the link."""
        try:
            self.remote.close()
        finally:
            self.channel.close()
