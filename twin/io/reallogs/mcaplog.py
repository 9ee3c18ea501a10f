"""Real logs from aero-twin MCAP files: a run's log (``run``, ``reproduce``) or a vehicle's
(``vehicle --backend quanser`` on the real stand, or any vehicle).

Which columns become what:

* voltages: the applied voltages ``v_p, v_y`` (after clamping). In a run's log row ``k`` holds the
  voltages applied over ``[t_k, t_k+1)`` (:mod:`twin.sim.loop`); a vehicle's log row holds those applied
  over the period that *ended* at its time (:meth:`twin.io.mavlink.vehicle.Vehicle._record`), so its
  voltages are moved one row earlier and its last row dropped;
* measurements: what the sensors gave (``meas_theta, meas_psi, meas_theta_dot, meas_psi_dot``), not
  the true state a simulated plant also logs: a replay is compared with what a stand measures;
* rotor speeds: ``omega_main, omega_tail`` (rad/s) where the plant logs them;
* rows before the vehicle was armed carry no voltages (NaN): the log starts at the first row that
  has them.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from twin.core.errors import UserError
from twin.io.log.reader import read_recording
from twin.io.reallogs.reallog import RealLog, check

#: MCAP channel -> real-log column.
MEASURED_CHANNELS = {
    "meas_theta": "pitch_rad",
    "meas_psi": "yaw_rad",
    "meas_theta_dot": "pitch_rate_rad_s",
    "meas_psi_dot": "yaw_rate_rad_s",
    "omega_main": "main_rotor_speed_rad_s",
    "omega_tail": "tail_rotor_speed_rad_s",
}


def read_mcap(path, *, name: str | None = None) -> RealLog:
    """Read and check an aero-twin MCAP log as a :class:`RealLog`.

    Raises
    ------
    UserError
        A missing or damaged file (from :func:`twin.io.log.reader.read_log`), a log without ``t`` or
        ``v_p, v_y``, no row with voltages, or anything :func:`twin.io.reallogs.reallog.check` refuses.
    """
    path = Path(path)
    if not path.is_file():
        raise UserError(f"log '{path}' does not exist.")
    rec = read_recording(path)
    where = str(path)
    missing = [c for c in ("t", "v_p", "v_y") if c not in rec]
    if missing:
        raise UserError(f"{where}: the recording has no channel{'s' if len(missing) > 1 else ''} "
                        f"{', '.join(repr(m) for m in missing)}; a replay needs the time and the applied voltages.")
    t = rec.t.copy()
    volts = np.column_stack([rec["v_p"], rec["v_y"]])
    measured = {col: rec[ch].copy() for ch, col in MEASURED_CHANNELS.items() if ch in rec}
    vehicle = "link.step" in rec or rec.meta.get("source") == "aero-twin vehicle"
    if vehicle:   # voltages of row k+1 were applied from t_k on
        volts = volts[1:]
        t = t[:-1]
        measured = {k: v[:-1] for k, v in measured.items()}
    has_volts = np.isfinite(volts).all(axis=1)
    if not has_volts.any():
        raise UserError(f"{where}: no row of the recording has applied voltages (a vehicle that was never armed?).")
    first = int(np.argmax(has_volts))
    sel = slice(first, None)
    measured = {k: v[sel] for k, v in measured.items() if np.isfinite(v[sel]).any()}
    plant = rec.meta.get("plant", rec.meta.get("backend", ""))
    desc = f"aero-twin {'vehicle' if vehicle else 'run'} log" + (f" ({plant})" if plant else "")
    log = RealLog(name=name or path.stem, source=where, t=t[sel] - t[sel][0] + t[sel][0], volts=volts[sel],
                  measured=measured, voltage_kind="applied", description=desc)
    return check(log)
