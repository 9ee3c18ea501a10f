"""The python-control peer: the same closed loop as a python-control system, timed against the
project's run (``peer_speedup``, :mod:`twin.bench.suite`)."""

from __future__ import annotations

import time

import numpy as np

from controllers.learning import LawConstants, LearningState, learning_step
from twin.bench.single_run import case1_scenario, loop_time
from twin.core.equations import rk4_step
from twin.plants.plant_base import disturbance_torque


def peer_system(sc, truth, belief):
    """Case I's closed loop (analytic plant, learning law) as a python-control discrete-time system.

    State (15): plant ``(theta, psi, theta_dot, psi_dot)``, the law's ``k1``, ``k2``, ``d_hat`` (2
    each), the previous rate error and acceleration-error filter (2 each), and a "primed" flag.
    Inputs (6): ``r``, ``r_dot``, ``r_ddot`` (pitch, yaw). Output: the plant state. The update calls
    the project's own law (:func:`controllers.learning.learning_step`), disturbance
    (:func:`twin.plants.plant_base.disturbance_torque`) and integrator (:func:`twin.core.equations.rk4_step`),
    as a python-control user of the package would: the peer measures python-control's loop around the
    shipped code, not a copy of it.
    """
    import control


    cfg, dt = sc.learning, sc.control_period
    if cfg.accel_source != "filtered-difference" or cfg.filter_errors or cfg.bounds is not None:
        raise ValueError("the peer implements the plain filtered-difference law only")
    law = LawConstants.from_config(cfg, dt)
    Kb_inv = np.linalg.inv(belief.K)
    d, v_max, zeros = sc.disturbance, truth.v_max, np.zeros(2)

    def update(t, x, u, params):
        q = x[0:4]
        st = LearningState(k1=x[4:6].copy(), k2=x[6:8].copy(), d_hat=x[8:10].copy(), e2_prev=x[10:12].copy(),
                           e2dot=x[12:14].copy(), e1f=zeros, e2f=zeros, primed=bool(x[14] > 0.5))
        res = learning_step(st, law, belief, Kb_inv, q[0:2], q[2:4], u[0:2], u[2:4], u[4:6])
        volts = np.clip(res.volts, -v_max, v_max)
        tau = disturbance_torque(d, t, truth, lambda: float(q[0]), zeros)
        q_next = rk4_step(truth, q, volts, tau, dt)
        return np.concatenate([q_next, st.k1, st.k2, st.d_hat, st.e2_prev, st.e2dot, [1.0]])

    def output(t, x, u, params):
        return x[0:4]

    return control.nlsys(update, output, states=15, inputs=6, outputs=4, dt=dt, name="aero_case1_learning")


def peer(seconds: float, repeats: int) -> dict:
    """``peer_speedup``: the python-control closed loop against the project's analytic run."""
    import control

    sc, truth, belief = case1_scenario()
    steps = int(round(seconds / sc.control_period))
    T = np.arange(steps) * sc.control_period
    U = np.empty((6, steps))
    for k, t in enumerate(T):
        r, rd, rdd = sc.reference.at(t)
        U[:, k] = np.concatenate([r, rd, rdd])
    cfg = sc.learning
    x0 = np.concatenate([sc.initial_state, [cfg.pitch.k1_0, cfg.yaw.k1_0, cfg.pitch.k2_0, cfg.yaw.k2_0,
                                            cfg.pitch.d_hat_0, cfg.yaw.d_hat_0], np.zeros(5)])
    sys = peer_system(sc, truth, belief)
    peer_s, own_s, python_s = [], [], []
    for _ in range(repeats):
        start = time.perf_counter()
        resp = control.input_output_response(sys, T, U, x0, return_states=True)
        peer_s.append(time.perf_counter() - start)
        wall, res = loop_time("analytic", seconds)
        own_s.append(wall)
        python_s.append(loop_time("analytic", seconds, engine="python")[0])
    rec = res.recording
    own = np.stack([rec["theta"], rec["psi"], rec["theta_dot"], rec["psi_dot"]])
    diff = float(np.max(np.abs(resp.states[0:4, :steps] - own[:, :steps])))
    a, b, py = min(peer_s), min(own_s), min(python_s)
    return {"seconds": seconds, "steps": steps, "engine": rec.meta["loop_engine"], "peer_s": a,
            "project_analytic_s": b, "project_python_loop_s": py,
            "peer_us_per_step": a / steps * 1e6, "project_us_per_step": b / steps * 1e6,
            "project_python_loop_us_per_step": py / steps * 1e6,
            "max_abs_state_diff": diff, "peer_speedup": a / b, "peer_speedup_over_python_loop": a / py}
