"""The one row schema of a run: which channels a step records, in which order, in which unit.

Row ``k`` of a recording is the sample at ``t_k = k * control_period``: the state there, the
reference there, the voltages the controller chose there (held over ``[t_k, t_k+1)``), the
disturbance over that interval, then the controller's internals after its update (``ctrl.<key>``).

Everything that writes or reads rows takes the layout from here: the Python loop and the batch
engine (:func:`base_row`), the compiled loop (its C is compiled with :func:`c_defines`, one
``ROW_<NAME>`` per channel), the MCAP log's topics and the summaries (by name).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Channel:
    """One column of a row: ``name``, its SI ``unit`` and what it is."""

    name: str
    unit: str
    meaning: str


#: Channels every run records, in row order, before the controller's internals (``ctrl.*``).
BASE = (
    Channel("t", "s", "time of the sample"),
    Channel("theta", "rad", "true pitch (NaN where the plant does not know it)"),
    Channel("psi", "rad", "true yaw"),
    Channel("theta_dot", "rad/s", "true pitch rate"),
    Channel("psi_dot", "rad/s", "true yaw rate"),
    Channel("meas_theta", "rad", "measured pitch: what the controller saw"),
    Channel("meas_psi", "rad", "measured yaw"),
    Channel("meas_theta_dot", "rad/s", "measured pitch rate"),
    Channel("meas_psi_dot", "rad/s", "measured yaw rate"),
    Channel("ref_theta", "rad", "reference pitch"),
    Channel("ref_psi", "rad", "reference yaw"),
    Channel("ref_theta_dot", "rad/s", "reference pitch rate"),
    Channel("ref_psi_dot", "rad/s", "reference yaw rate"),
    Channel("ref_theta_ddot", "rad/s^2", "reference pitch acceleration"),
    Channel("ref_psi_ddot", "rad/s^2", "reference yaw acceleration"),
    Channel("err_theta", "rad", "reference minus true (or, without a true state, measured) pitch"),
    Channel("err_psi", "rad", "reference minus true (or measured) yaw"),
    Channel("v_cmd_p", "V", "controller output, pitch rotor"),
    Channel("v_cmd_y", "V", "controller output, yaw rotor"),
    Channel("v_p", "V", "applied pitch-rotor voltage (clamped, lagged)"),
    Channel("v_y", "V", "applied yaw-rotor voltage"),
    Channel("dist_p", "N m", "generalized disturbance torque on pitch"),
    Channel("dist_y", "N m", "generalized disturbance torque on yaw"),
)

#: Their names, in row order.
BASE_CHANNELS: tuple[str, ...] = tuple(c.name for c in BASE)
#: Column of each base channel.
INDEX: dict[str, int] = {name: i for i, name in enumerate(BASE_CHANNELS)}
#: Columns before the controller's internals.
N_BASE = len(BASE)
#: The controller's two commanded voltages in the row.
V_CMD = slice(INDEX["v_cmd_p"], INDEX["v_cmd_y"] + 1)


#: Channels a run on a plant with rotor dynamics (a rotor-fidelity set) records after the internals.
ROTOR = (
    Channel("rotor.omega_main", "rad/s", "true main-rotor speed relative to the beam (Measurement.rotor_speeds)"),
    Channel("rotor.omega_tail", "rad/s", "true tail-rotor speed relative to the beam"),
)
ROTOR_CHANNELS: tuple[str, ...] = tuple(c.name for c in ROTOR)


def channels(controller, rotors: bool = False) -> list[str]:
    """All channel names of a run with ``controller``: the base ones, then ``ctrl.<internal>``, then
    :data:`ROTOR_CHANNELS` when the plant reports rotor speeds (``rotors``; the compiled loop writes
    them into the row's last two columns)."""
    return (list(BASE_CHANNELS) + ["ctrl." + k for k in controller.internals()]
            + (list(ROTOR_CHANNELS) if rotors else []))


def base_row(t, state, angles, rates, ref, err, v_cmd, applied, dist) -> list:
    """The base columns of one row, in :data:`BASE` order.

    Each argument is a sequence of per-axis quantities (floats for one run, arrays of shape
    ``(n,)`` for a batch): ``state`` four, ``ref`` the three pairs ``(r, r_dot, r_ddot)``, the
    others two; ``t`` one number.
    """
    r0, r1, r2 = ref
    return [t, *state, *angles, *rates, *r0, *r1, *r2, *err, *v_cmd, *applied, *dist]


def c_defines() -> dict[str, int]:
    """``ROW_<NAME>`` (upper-case channel name) -> column, and ``ROW_BASE``: the compiled loop's row layout."""
    out = {"ROW_" + name.upper(): i for i, name in enumerate(BASE_CHANNELS)}
    out["ROW_BASE"] = N_BASE
    return out
