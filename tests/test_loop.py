"""The closed loop: row alignment, clamping record, internals, recorders closed on interruption."""

from __future__ import annotations

import numpy as np
import pytest

from twin.core import params
from twin.plants.analytic import AnalyticPlant
from twin.sim.loop import run_loop
from twin.sim.rows import BASE_CHANNELS
from twin.core.reference import AxisSignal, Reference
from twin.core.recording import MemoryRecorder


class ConstantVolts:
    """A controller that commands fixed voltages and counts its updates."""

    name = "constant"

    def __init__(self, volts):
        self.volts = np.asarray(volts, dtype=float)
        self.calls = 0

    def reset(self):
        self.calls = 0

    def update(self, t, measurement, reference):
        self.calls += 1
        return self.volts

    def internals(self):
        return {"calls": float(self.calls)}


class Interrupting(ConstantVolts):
    def update(self, t, measurement, reference):
        if self.calls == 50:
            raise KeyboardInterrupt
        return super().update(t, measurement, reference)


REF = Reference(AxisSignal("sin", amplitude=0.1, omega=2.0), AxisSignal("constant", offset=0.3))


def test_rows_are_aligned_and_clamped():
    plant = AnalyticPlant(params.load("paper"))
    ctrl = ConstantVolts([30.0, -5.0])
    res = run_loop(plant, ctrl, REF, 0.1, initial_state=[0.05, 0.0, 0.0, 0.0])
    rec = res.recording
    assert res.completed and rec.data.shape[0] == 100 and ctrl.calls == 100
    assert rec.channels[: len(BASE_CHANNELS)] == list(BASE_CHANNELS)
    np.testing.assert_allclose(rec.t, np.arange(100) * 1e-3)
    np.testing.assert_allclose(rec["ref_theta"], 0.1 * np.sin(2 * rec.t))
    np.testing.assert_allclose(rec["ref_theta_dot"], 0.2 * np.cos(2 * rec.t))
    assert rec["theta"][0] == 0.05  # the first row is the initial state
    np.testing.assert_allclose(rec["err_theta"], rec["ref_theta"] - rec["theta"])
    assert np.all(rec["v_cmd_p"] == 30.0) and np.all(rec["v_p"] == 24.0)  # clamped at v_max
    assert np.all(rec["v_y"] == -5.0)
    np.testing.assert_array_equal(rec["ctrl.calls"], np.arange(1, 101))


def test_loop_is_deterministic():
    a = run_loop(AnalyticPlant(params.load("paper")), ConstantVolts([10, 3]), REF, 0.2).recording
    b = run_loop(AnalyticPlant(params.load("paper")), ConstantVolts([10, 3]), REF, 0.2).recording
    np.testing.assert_array_equal(a.data, b.data)


def test_recorders_are_closed_when_interrupted():
    class Spy(MemoryRecorder):
        ended = False

        def end(self, summary=None):
            Spy.ended = True

    spy = Spy()
    with pytest.raises(KeyboardInterrupt):
        run_loop(AnalyticPlant(params.load("paper")), Interrupting([1, 1]), REF, 1.0, recorders=[spy])
    assert Spy.ended and spy.recording.data.shape[0] == 50


def test_too_short_duration_is_refused():
    with pytest.raises(ValueError):
        run_loop(AnalyticPlant(params.load("paper")), ConstantVolts([0, 0]), REF, 1e-5)


class NeedsAccel(ConstantVolts):
    needs_accel = True

    def update(self, t, measurement, reference):
        assert measurement.accel is not None
        return super().update(t, measurement, reference)


class NoAccel(ConstantVolts):
    needs_accel = False

    def update(self, t, measurement, reference):
        assert measurement.accel is None
        return super().update(t, measurement, reference)


def test_the_plant_computes_accel_only_for_a_controller_that_reads_it():
    p = params.load("paper")
    plant = AnalyticPlant(p)
    run_loop(plant, NoAccel([1.0, 0.5]), REF, 0.05)
    assert plant.report_accel is False
    run_loop(plant, NeedsAccel([1.0, 0.5]), REF, 0.05)
    assert plant.report_accel is True
    plant.report_accel = False
    run_loop(plant, ConstantVolts([1.0, 0.5]), REF, 0.05)   # says nothing: the plant is left as it is
    assert plant.report_accel is False
