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


class _SplitPlant:
    """An analytic plant whose step comes in two halves, as a vehicle over MAVLink does
    (:meth:`twin.io.mavlink.remote_plant.RemotePlant.send_step`)."""

    def __init__(self, plant):
        self.plant, self.sent = plant, None
        self.control_period, self.v_max = plant.control_period, plant.v_max

    def reset(self, x0=None):
        return self.plant.reset(x0)

    def send_step(self, volts):
        assert self.sent is None, "two sends without a receive"
        self.sent = np.array(volts)

    def receive_step(self):
        v, self.sent = self.sent, None
        return self.plant.step(v)

    def step(self, volts):  # pragma: no cover - the loop must use the two halves
        raise AssertionError("the loop stepped a split plant in one call")


class ReusingController:
    """A PD law that hands back the same output array and internals dict every period, mutated."""

    name = "reusing"

    def __init__(self):
        self.out, self.info = np.zeros(2), {"e_theta": 0.0}

    def reset(self):
        pass

    def update(self, t, m, ref):
        r, r_dot, _ = ref
        self.out[:] = 40.0 * (r - m.angles) + 10.0 * (r_dot - m.rates)
        self.info["e_theta"] = float(r[0] - m.angles[0])
        return self.out

    def internals(self):
        return self.info


def test_a_split_plant_records_the_same_rows_as_a_plain_one_with_the_record_a_period_later():
    # The split loop records period k while the plant computes k + 1: a controller that reuses its
    # output and internals must still have period k's values in row k.
    p = params.load("paper")
    ref = Reference(AxisSignal("cos", 0.2, 2.0), AxisSignal("sin", 0.5, 0.5))
    plain = run_loop(AnalyticPlant(p), ReusingController(), ref, 0.3, initial_state=[0.1, 0.0, 0.0, 0.0],
                     engine="python")
    split = run_loop(_SplitPlant(AnalyticPlant(p)), ReusingController(), ref, 0.3,
                     initial_state=[0.1, 0.0, 0.0, 0.0], engine="python")
    a, b = plain.recording, split.recording
    assert a.channels == b.channels and a.data.shape == b.data.shape == (300, len(a.channels))
    np.testing.assert_array_equal(a.data, b.data)
    assert np.ptp(a["ctrl.e_theta"]) > 0.003 and np.ptp(a["v_cmd_p"]) > 0.3
