"""The vehicle's settings as MAVLink parameters (docs/mavlink.md §5 has the table).

Every vehicle has the voltage limit, the two safety timeouts, the (read-only) control rate and timing
mode, and the ground-station telemetry rate. A simulated vehicle adds the disturbance (in force
from the next step), the sensor realism (in force from the next reset, which rebuilds the plant) and
whether AERO_MEAS carries the true acceleration (``fly`` sets it from its controller).
Each parameter reads and writes the :class:`~twin.io.mavlink.vehicle.Vehicle` it belongs to.
"""

from __future__ import annotations

from dataclasses import replace

from twin.io.mavlink.param_protocol import Param, ParamTable


def vehicle_table(v) -> ParamTable:
    """The parameter table of vehicle ``v`` (a :class:`~twin.io.mavlink.vehicle.Vehicle`)."""
    params = _common(v)
    if v.simulated:
        params += _simulation(v)
    return ParamTable(params)


def _common(v) -> list[Param]:
    rate = 1.0 / v.control_period
    lockstep = float(v.mode == "lockstep")

    def set_attr(obj, attr):
        return lambda x: setattr(obj, attr, float(x))

    return [
        Param("VOLT_MAX", 0.1, v.v_limit, "voltage limit in force, V (commands are fractions of it)",
              lambda: v.volt_max, set_attr(v, "volt_max")),
        Param("CMD_TIMEOUT", 0.005, 1.0, "command watchdog, s (realtime): longer silence -> 0 V, disarm",
              lambda: v.watchdog.timeout_s, set_attr(v.watchdog, "timeout_s")),
        Param("HB_TIMEOUT", 0.5, 30.0, "controller heartbeat loss, s: longer silence -> disarm",
              lambda: v.heartbeat.timeout_s, set_attr(v.heartbeat, "timeout_s")),
        Param("CTRL_RATE", rate, rate, "control rate, Hz (read-only: set at start)", lambda: rate),
        Param("LOCKSTEP", lockstep, lockstep, "1 lockstep, 0 realtime (read-only)", lambda: lockstep),
        Param("GCS_RATE", 0.0, 10000.0, "telemetry rate on ground-station links, Hz of wall clock (0 every step)",
              lambda: v.gcs_rate_hz, set_attr(v, "gcs_rate_hz")),
    ]


def _simulation(v) -> list[Param]:
    def dist(field):
        def set_(x):
            value = ("acceleration", "torque")[int(x)] if field == "kind" else float(x)
            v.disturbance = replace(v.disturbance, **{field: value})
            v.plant.disturbance = v.disturbance       # in force from the next step
        return set_

    def real(mutate):
        def set_(x):
            v.realism = mutate(v.realism, x)          # in force from the next reset
        return set_

    counts = list(v.realism.encoder_counts or (0, 0))

    def set_accel(x):
        v.report_accel = bool(x)
        if hasattr(v.plant, "report_accel"):
            v.plant.report_accel = v.report_accel     # in force from the next step

    def enc(axis):
        return lambda: float(counts[axis])

    def set_enc(axis):
        def set_(x):
            counts[axis] = int(x)     # quantization needs both counts; either at 0 means exact angles
            v.realism = replace(v.realism, encoder_counts=tuple(counts) if all(counts) else None)
        return set_

    return [
        Param("DIST_KIND", 0, 1, "disturbance kind: 0 acceleration (rad/s^2, Eq. (7)), 1 torque (N m)",
              lambda: float(v.disturbance.kind == "torque"), dist("kind"), integer=True),
        Param("DIST_PITCH", -100.0, 100.0, "disturbance on pitch, rad/s^2 or N m (DIST_KIND)",
              lambda: v.disturbance.pitch, dist("pitch")),
        Param("DIST_YAW", -100.0, 100.0, "disturbance on yaw, rad/s^2 or N m (DIST_KIND)",
              lambda: v.disturbance.yaw, dist("yaw")),
        Param("DIST_START", 0.0, 1e6, "time the disturbance switches on, s", lambda: v.disturbance.start_s,
              dist("start_s")),
        Param("REAL_ENC_P", 0, 1 << 20, "pitch encoder counts/rev, 0 exact angles (next reset)", enc(0),
              set_enc(0), integer=True),
        Param("REAL_ENC_Y", 0, 1 << 20, "yaw encoder counts/rev, 0 exact angles (next reset)", enc(1),
              set_enc(1), integer=True),
        Param("REAL_RATE_ENC", 0, 1, "1: rates from differentiated encoder angles (next reset)",
              lambda: float(v.realism.rate_from_encoder),
              real(lambda r, x: replace(r, rate_from_encoder=bool(x))), integer=True),
        Param("REAL_RATE_HZ", 0.1, 1e4, "cut-off of the rate filter, Hz (next reset)",
              lambda: v.realism.rate_filter_hz, real(lambda r, x: replace(r, rate_filter_hz=float(x)))),
        Param("REAL_NOISE", 0.0, 0.1, "angle noise standard deviation, rad (next reset)",
              lambda: v.realism.noise_std_rad, real(lambda r, x: replace(r, noise_std_rad=float(x)))),
        Param("REAL_SEED", 0, 1 << 24, "seed of the sensor noise (next reset)", lambda: float(v.realism.seed),
              real(lambda r, x: replace(r, seed=int(x))), integer=True),
        Param("REAL_ROTOR_TAU", 0.0, 1.0, "rotor lag time constant, s (next reset)",
              lambda: v.realism.rotor_tau_s, real(lambda r, x: replace(r, rotor_tau_s=float(x)))),
        Param("MEAS_ACCEL", 0, 1, "1: AERO_MEAS carries the true acceleration (costs a forward pass a step)",
              lambda: float(v.report_accel), set_accel, integer=True),
    ]
