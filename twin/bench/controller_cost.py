"""What one controller update costs, per registered paper controller (``controller_update_us``)."""

from __future__ import annotations

import math
import time
import warnings

import numpy as np

from controllers.registry import PAPER_CONTROLLERS, make_controller
from twin.bench.single_run import case1_scenario, loop_time
from twin.core.measurement import Measurement


def controller_updates(seconds: float, repeats: int) -> dict:
    """Microseconds per ``update()`` of each controller over the measurements of a Case I run."""

    sc, truth, belief = case1_scenario()
    _, res = loop_time("analytic", seconds)
    rec = res.recording
    meas = [Measurement(t, np.array(a), np.array(w), accel=np.zeros(2)) for t, a, w in
            zip(rec.t, np.stack([rec["meas_theta"], rec["meas_psi"]], 1), np.stack([rec["meas_theta_dot"],
                                                                                     rec["meas_psi_dot"]], 1))]
    refs = [sc.reference.at(t) for t in rec.t]
    out = {}
    for name in PAPER_CONTROLLERS:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ctrl = make_controller(name, belief, sc.control_period, sc.config_for(name))
        best = math.inf
        for _ in range(repeats):
            ctrl.reset()
            update = ctrl.update
            start = time.perf_counter()
            for m, ref in zip(meas, refs):
                update(m.t, m, ref)
            best = min(best, time.perf_counter() - start)
        out[name] = best / len(meas) * 1e6
    return out
