"""Two measurements of the stand twin's numerics, for docs/stand-model.md (``python -m twin.analysis.stand_check``).

* :func:`agreement`: the MuJoCo stand twin against the analytic stand model on the same voltages
  (maximum absolute differences of the state).
* :func:`electrical_error`: the quasi-static motor current at the 1 ms step against MuJoCo's own
  electrical dynamics (``<dcmotor>`` with the inductance, the current a state) at a fine step.
"""

from __future__ import annotations

import argparse
import json
import time

import mujoco
import numpy as np

from twin.core import params as paramsets
from twin.plants import mujoco_plant as mp
from twin.plants.analytic import AnalyticPlant
from twin.plants.mujoco_plant import MujocoPlant
from twin.plants.rotor_model import RotorMap, air_coefficients, air_controls, midstep_speed

#: The state's columns in the figures below.
COLUMNS = ("theta", "psi", "theta_dot", "psi_dot", "omega_main", "omega_tail")


def step_voltages(n: int = 10000) -> np.ndarray:
    """The agreement run's voltages, one row per 1 ms: main 12 V (0.5-4 s) then -6 V, tail -8 V (2-6 s) then 14 V."""
    V = np.zeros((n, 2))
    V[500:4000, 0] = 12.0
    V[2000:6000, 1] = -8.0
    V[6000:, 0] = -6.0
    V[7000:, 1] = 14.0
    return V[:n]


def agreement(p, volts: np.ndarray) -> dict:
    """Largest |MuJoCo twin - analytic model| per state column over a run of ``volts`` (1 ms rows)."""

    out = []
    for cls in (AnalyticPlant, MujocoPlant):
        plant = cls(p)
        plant.report_accel = False
        plant.reset()
        out.append(np.array([np.r_[m.state, m.rotor_speeds] for m in map(plant.step, volts)]))
    return dict(zip(COLUMNS, np.abs(out[0] - out[1]).max(axis=0).tolist()))


def stand_run(p, dt: float, electrical: bool, volts: np.ndarray, period: float = 1e-3) -> tuple[np.ndarray, int]:
    """The stand twin stepped at ``dt`` on ``volts`` (held over each ``period``), as MujocoPlant steps it.

    ``electrical``: the motors get their inductance (MuJoCo's dcmotor then integrates the current as
    an activation state) instead of the quasi-static current. Returns the state after each period
    (columns :data:`COLUMNS`) and the model's number of activation states.
    """
    spec = mp.load_spec(p, dt)
    if electrical:
        for w in ("main", "tail"):
            r = p.rotor(w)
            spec.actuator(f"{w}_motor").set_to_dcmotor(motorconst=[r.k_m, r.k_m], resistance=r.R,
                                                        saturation=[0.0, r.i_max, 0.0], inductance=[r.L, 0.0])
    model = spec.compile()
    data = mujoco.MjData(model)
    rm, ax, co = RotorMap.of(model), mp.AxisMap.of(model), air_coefficients(p)
    n, prev, out = int(round(period / dt)), None, []
    for v in volts:
        data.ctrl[rm.motor[0]], data.ctrl[rm.motor[1]] = v
        for _ in range(n):
            now = [float(data.qvel[i]) for i in rm.dof]
            for i in (0, 1):
                f, d = air_controls(co[i], midstep_speed(now[i], None if prev is None else prev[i]))
                data.ctrl[rm.thrust[i]], data.ctrl[rm.drag[i]] = f, d
            prev = now
            mujoco.mj_step(model, data)
        out.append(np.r_[data.qpos[ax.qpos], data.qvel[ax.dof], data.qvel[list(rm.dof)]])
    return np.array(out), int(model.na)


def reversal_voltages(n: int = 3000) -> np.ndarray:
    """The electrical check's voltages (1 ms rows): main +18 V from 0.1 s, -18 V from 1.5 s; tail 10 V 0.3-2 s."""
    V = np.zeros((n, 2))
    V[100:1500, 0] = 18.0
    V[1500:, 0] = -18.0
    V[300:2000, 1] = 10.0
    return V[:n]


def electrical_error(p, volts: np.ndarray, fine_dt: float = 1e-5) -> dict:
    """Largest differences of the quasi-static current at 1 ms from the exact electrical dynamics at ``fine_dt``.

    Returns the whole error of the choice (``quasi_1ms_vs_exact``), and its two parts: the step
    (``quasi_1ms_vs_quasi_fine``) and the current's own dynamics (``quasi_fine_vs_exact``).
    """
    quasi, _ = stand_run(p, 1e-3, False, volts)
    quasi_fine, _ = stand_run(p, fine_dt, False, volts)
    exact, na = stand_run(p, fine_dt, True, volts)

    def diff(a, b):
        return dict(zip(COLUMNS, np.abs(a - b).max(axis=0).tolist()))
    return {"fine_dt_s": fine_dt, "activation_states_in_reference": na, "quasi_1ms_vs_exact": diff(quasi, exact),
            "quasi_1ms_vs_quasi_fine": diff(quasi, quasi_fine), "quasi_fine_vs_exact": diff(quasi_fine, exact)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m twin.analysis.stand_check", description=__doc__.splitlines()[0])
    ap.add_argument("--params", default="real-aero", help="a rotor-fidelity parameter set (default real-aero)")
    ap.add_argument("--fine-dt", type=float, default=1e-5, help="step of the exact electrical reference, s")
    a = ap.parse_args(argv)
    p = paramsets.load(a.params)
    t0 = time.perf_counter()
    doc = {"params": p.name, "agreement_10s": agreement(p, step_voltages()),
           "electrical_3s": electrical_error(p, reversal_voltages(), a.fine_dt)}
    doc["wall_s"] = time.perf_counter() - t0
    print(json.dumps(doc, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
