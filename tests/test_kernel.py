"""The compiled closed loop (twin/kernel) against the Python loop it replaces: the same rows, the same
objects afterwards, the same errors, and the fallback when it cannot be built.

The rows are compared to 1e-12 (relative, and absolute for values near zero); on the project's
machine they are equal bit for bit (``docs/performance.md``), the tolerance is for a C library whose
``sin`` differs from the one Python's ``math`` uses in a last bit.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from conftest import run_cli

from controllers.registry import CONTROLLERS, make_controller
from controllers.learning import LearningBounds, LearningConfig
from controllers.lqr import LqrConfig
from controllers.pid import PidConfig
from twin.core import params
from twin.sim import scenarios
from twin.core.errors import UserError
from twin.sim.excitation import Chirp, Multisine, OpenLoopController, Prbs, Steps
from twin.sim.experiment import controller_for, effective_realism
from twin.sim.loop import run_loop
from twin.plants.mujoco_plant import MujocoWarningError
from twin.plants.plant_base import Disturbance
from twin.plants.plant_registry import PLANTS, make_plant
from twin.core.recording import MemoryRecorder
from twin.core.reference import AxisSignal, Reference
from twin.plants.sensors import Realism

ROOT = Path(__file__).resolve().parents[1]
TOL = dict(rtol=1e-12, atol=1e-12)
#: Every registered plant and controller the compiled loop has C for (their entries' ``kernel_code``).
KERNEL_PLANTS = tuple(name for name, e in PLANTS.items() if e.kernel_code is not None)
KERNEL_CONTROLLERS = tuple(name for name, e in CONTROLLERS.items() if e.kernel_code is not None)


def _case_parts(case, controller, plant_kind, realistic=None, **plant_kw):
    sc = scenarios.load(case)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")   # Case III's Eq. (24) StabilityWarning
        plant = make_plant(plant_kind, params.load(sc.params), control_period=sc.control_period,
                           disturbance=plant_kw.pop("disturbance", sc.disturbance),
                           realism=plant_kw.pop("realism", effective_realism(sc, realistic, None)), **plant_kw)
        ctrl = controller_for(sc, controller, params.load(sc.controller_params), sc.control_period)
    return sc, plant, ctrl


def _both(build, duration, **loop_kw):
    """Run the closed loop ``build()`` returns on both engines; (python result, compiled result, parts)."""
    out = {}
    for engine in ("python", "compiled"):
        plant, ctrl, ref, x0 = build()
        res = run_loop(plant, ctrl, ref, duration, initial_state=x0, engine=engine, **loop_kw)
        assert res.recording.meta["loop_engine"] == engine
        out[engine] = (res, plant, ctrl)
    return out["python"], out["compiled"]


def _assert_same_rows(a, b):
    assert a.recording.channels == b.recording.channels
    np.testing.assert_allclose(b.recording.data, a.recording.data, **TOL)


@pytest.mark.parametrize("plant_kind", KERNEL_PLANTS)
@pytest.mark.parametrize("controller", KERNEL_CONTROLLERS)
@pytest.mark.parametrize("case", ["case1", "case2", "case3"])
def test_the_paper_cases_give_the_python_loops_rows(case, controller, plant_kind):
    def build():
        sc, plant, ctrl = _case_parts(case, controller, plant_kind)
        return plant, ctrl, sc.reference, sc.initial_state
    (a, *_), (b, *_) = _both(build, 1.5)
    _assert_same_rows(a, b)
    for key in ("rms_error_deg", "max_abs_error_deg", "max_abs_voltage"):
        assert a.summary[key] == pytest.approx(b.summary[key], rel=1e-12, abs=1e-15)


REALISMS = {
    "noise": Realism(noise_std_rad=2e-3, seed=7),
    "encoders, lag, noise": Realism(encoder_counts=(2048, 4096), rate_from_encoder=True, rate_filter_hz=30.0,
                                    noise_std_rad=1e-3, seed=3, rotor_tau_s=0.02),
}
LEARNING = {
    "true accel": LearningConfig(accel_source="true"),
    "bounded, filtered errors": LearningConfig(bounds=LearningBounds(k1=(1.0, 5.5), k2=(0.5, 3.2), d_max=0.3),
                                               filter_errors=True, accel_filter_hz=25.0),
}


@pytest.mark.parametrize("plant_kind", KERNEL_PLANTS)
@pytest.mark.parametrize("realism", sorted(REALISMS))
@pytest.mark.parametrize("law", sorted(LEARNING))
def test_every_option_of_the_plant_and_the_law_gives_the_same_rows(plant_kind, realism, law):
    """Noise from the plant's own generator, encoder counts, differentiated rates, rotor lag over two
    physics steps per period, a torque disturbance switching on mid-run, the true acceleration,
    projection bounds and filtered errors."""
    ref = Reference(AxisSignal("sin", amplitude=0.3, omega=1.5, phase=0.2, offset=0.05),
                    AxisSignal("cos", amplitude=0.5, omega=0.8, offset=-0.1))

    def build():
        plant = make_plant(plant_kind, params.load("quanser"), control_period=2e-3, physics_dt=1e-3,
                           disturbance=Disturbance("torque", pitch=0.01, yaw=-0.02, start_s=0.4),
                           realism=REALISMS[realism])
        ctrl = make_controller("learning", params.load("paper"), 2e-3, learning=LEARNING[law])
        return plant, ctrl, ref, (0.1, -0.2, 0.3, 0.0)
    (a, pa, ca), (b, pb, cb) = _both(build, 1.2)
    _assert_same_rows(a, b)
    assert not np.isnan(a.recording.data).any()


@pytest.mark.parametrize("controller, config", [
    ("pid", {"pid": PidConfig(omega=(4.0, 2.5), zeta=(0.9, 0.6), tracking_time_s=0.05)}),
    ("lqr", {"lqr": LqrConfig(q=(300.0, 50.0, 5.0, 20.0), r=(0.02, 0.05), reference_rate=False)}),
])
def test_the_baselines_configured_otherwise_give_the_same_rows(controller, config):
    ref = Reference(AxisSignal("sin", amplitude=0.4, omega=2.0), AxisSignal("constant", offset=0.6))

    def build():
        plant = make_plant("mujoco", params.load("quanser"),
                           disturbance=Disturbance("acceleration", pitch=0.3, yaw=0.2, start_s=0.25))
        return plant, make_controller(controller, params.load("estimated"), 1e-3, **config), ref, None
    (a, *_), (b, *_) = _both(build, 1.0)
    _assert_same_rows(a, b)
    assert np.abs(a.recording["v_cmd_p"]).max() > 24.0 or controller == "lqr"  # PID's anti-windup was exercised


def test_the_plant_and_controller_are_left_as_the_python_loop_leaves_them():
    """After the run, the objects go on identically: the next steps agree, and so do the gains."""
    def build():
        sc, plant, ctrl = _case_parts("case3", "learning", "mujoco")
        return plant, ctrl, sc.reference, sc.initial_state
    (a, pa, ca), (b, pb, cb) = _both(build, 0.7)
    assert ca.gains() == cb.gains()
    assert ca.internals() == cb.internals()
    assert pa.t == pb.t
    for plant, ctrl in ((pa, ca), (pb, cb)):
        m = plant.step(ctrl.update(plant.t, plant.step(np.array([1.0, -2.0])), ((0.1, 0.2), (0, 0), (0, 0))))
        plant.after = (m.angles.tolist(), m.rates.tolist(), m.state.tolist(), ctrl.gains())
    assert pa.after == pb.after


def test_the_pid_integral_is_left_as_the_python_loop_leaves_it():
    def build():
        sc, plant, ctrl = _case_parts("case1", "pid", "analytic")
        return plant, ctrl, sc.reference, sc.initial_state
    (a, pa, ca), (b, pb, cb) = _both(build, 0.9)
    assert ca.internals() == cb.internals()
    np.testing.assert_array_equal(ca._integ, cb._integ)


def test_the_c_row_layout_is_the_row_schema():
    """The C is compiled with twin.sim.rows' layout (-DROW_*), and the library reports what it was given."""
    from twin.sim import rows
    from twin.sim.kernel.build import load, row_flags
    from twin.sim.kernel.compiled_loop import ROW_BASE, _V_CMD
    assert ROW_BASE == len(rows.BASE_CHANNELS) == load().aero_row_base()
    assert list(rows.BASE_CHANNELS[_V_CMD]) == ["v_cmd_p", "v_cmd_y"]
    flags = dict(f[2:].split("=") for f in row_flags())
    assert {int(flags["ROW_" + c.upper()]) for c in rows.BASE_CHANNELS} == set(range(len(rows.BASE_CHANNELS)))
    assert int(flags["ROW_V_CMD_P"]) == rows.INDEX["v_cmd_p"] and int(flags["ROW_BASE"]) == rows.N_BASE


def test_recorders_without_a_block_method_get_every_row():
    class RowsOnly:
        def begin(self, channels, meta):
            self.rows = []

        def record(self, row):
            self.rows.append(np.array(row))

        def event(self, t, level, text):
            pass

        def end(self, summary=None):
            self.summary = summary

    spy = RowsOnly()
    sc, plant, ctrl = _case_parts("case1", "learning", "analytic")
    res = run_loop(plant, ctrl, sc.reference, 1.3, recorders=[spy], engine="compiled")
    np.testing.assert_array_equal(np.array(spy.rows), res.recording.data)
    assert spy.summary == res.summary


def test_progress_is_reported_from_the_compiled_loop():
    seen = []
    sc, plant, ctrl = _case_parts("case1", "lqr", "analytic")
    run_loop(plant, ctrl, sc.reference, 3.0, progress=seen.append, engine="compiled")
    assert len(seen) >= 10 and seen == sorted(seen) and seen[-1] == 1.0


def test_an_interrupt_between_blocks_closes_the_recorders_with_what_ran():
    class Stop(MemoryRecorder):
        def end(self, summary=None):
            self.ended_with = summary

    def progress(f):
        if f > 0.3:
            raise KeyboardInterrupt

    spy = Stop()
    sc, plant, ctrl = _case_parts("case1", "learning", "mujoco")
    with pytest.raises(KeyboardInterrupt):
        run_loop(plant, ctrl, sc.reference, 2.0, recorders=[spy], progress=progress, engine="compiled")
    rows = spy.recording.data.shape[0]
    assert 0.3 * 2000 < rows < 2000 and spy.ended_with is None
    assert plant.t == pytest.approx(rows * 1e-3)   # the plant stands where the recording ends


def test_non_finite_voltages_fail_as_in_the_python_loop():
    def build():
        plant = make_plant("analytic", params.load("paper"))
        ctrl = make_controller("lqr", params.load("paper"), 1e-3)
        K = ctrl.design.K.copy()
        K[1, 3] = math.nan
        object.__setattr__(ctrl, "design", replace(ctrl.design, K=K))
        ref = Reference(AxisSignal("constant"), AxisSignal("constant"))
        return plant, ctrl, ref, (0.1, 0.0, 0.0, 0.0)
    errors = {}
    for engine in ("python", "compiled"):
        plant, ctrl, ref, x0 = build()
        rec = MemoryRecorder()
        with pytest.raises(ValueError) as exc:
            run_loop(plant, ctrl, ref, 0.5, initial_state=x0, recorders=[rec], engine=engine)
        errors[engine] = (str(exc.value), rec.recording.data.shape[0])
    assert errors["python"] == errors["compiled"]
    assert "non-finite voltages" in errors["python"][0]


def test_a_mujoco_failure_fails_as_in_the_python_loop():
    errors = {}
    for engine in ("python", "compiled"):
        plant = make_plant("mujoco", params.load("paper"))
        ctrl = make_controller("lqr", params.load("paper"), 1e-3)
        ref = Reference(AxisSignal("constant"), AxisSignal("constant"))
        rec = MemoryRecorder()
        with pytest.raises(MujocoWarningError) as exc:
            run_loop(plant, ctrl, ref, 0.5, initial_state=(0.0, 0.0, 0.0, 1e200), recorders=[rec], engine=engine)
        errors[engine] = (str(exc.value), rec.recording.data.shape[0])
    assert errors["python"] == errors["compiled"]


@pytest.mark.parametrize("controller", ["lqr", "pid"])
def test_the_identification_run_with_its_excitation_gives_the_same_rows(controller):
    def build():
        sc, plant, ctrl = _case_parts("sysid", controller, "mujoco", realistic=True)
        return plant, ctrl, sc.reference, sc.initial_state
    (a, pa, ca), (b, pb, cb) = _both(build, 1.5)
    _assert_same_rows(a, b)
    assert "ctrl.exc_p" in a.recording.channels and np.abs(a.recording["ctrl.exc_p"]).max() > 0.1
    assert ca.internals() == cb.internals()


@pytest.mark.parametrize("signal", [
    Multisine(amplitude_v=(3.0, 5.0), f_min_hz=0.5, f_max_hz=20.0, n_tones=8, start_s=0.1, offset_v=(1.0, 0.0)),
    Prbs(amplitude_v=(2.0, 4.0), clock_s=0.02, order=7),
    Chirp(amplitude_v=(4.0, 6.0), f0_hz=0.2, f1_hz=5.0, sweep_s=0.8, offset_v=(0.0, 1.0)),
    Steps(steps=((0.0, 2.0, -3.0), (0.4, -1.0, 5.0)), start_s=0.05),
], ids=["multisine", "prbs", "chirp", "steps"])
def test_open_loop_excitations_give_the_same_rows(signal):
    ref = Reference(AxisSignal("constant"), AxisSignal("constant"))

    def build():
        return make_plant("analytic", params.load("quanser")), OpenLoopController(signal), ref, None
    (a, *_), (b, *_) = _both(build, 1.0)
    _assert_same_rows(a, b)


def test_compiled_is_refused_in_a_sentence_for_what_it_cannot_run():
    class Hover:
        name = "hover"

        def reset(self):
            pass

        def update(self, t, measurement, reference):
            return np.array([12.0, 0.0])

        def internals(self):
            return {}

    sc = scenarios.load("case1")
    plant = make_plant("mujoco", params.load(sc.params))
    with pytest.raises(UserError, match="the controller is Hover, not the shipped"):
        run_loop(plant, Hover(), sc.reference, 0.1, engine="compiled")
    res = run_loop(plant, Hover(), sc.reference, 0.1)     # auto: the Python loop
    assert res.recording.meta["loop_engine"] == "python"
    with pytest.raises(UserError, match="loop engine must be one of auto, compiled, python"):
        run_loop(plant, Hover(), sc.reference, 0.1, engine="fast")


def _cli(*args, env=None):
    return run_cli(*args, env=env, timeout=300)


def test_the_cli_runs_either_engine_to_the_same_summary(tmp_path):
    for engine in ("compiled", "python"):
        p = _cli("run", "--scenario", "case2", "--controller", "pid", "--duration", "2", "--quiet",
                 "--engine", engine, "--out", str(tmp_path / engine))
        assert p.returncode == 0, p.stderr
    a, b = (json.loads((tmp_path / e / "summary.json").read_text()) for e in ("compiled", "python"))
    a.pop("wall_time_s"), b.pop("wall_time_s")
    assert a == b


def test_without_a_compiler_runs_fall_back_to_python_and_compiled_is_refused(tmp_path):
    """A machine with no C compiler: the kernel cannot be built; auto runs in Python, compiled exits 2."""
    env = {"CC": str(tmp_path / "no-such-cc"), "AERO_TWIN_KERNEL_CACHE": str(tmp_path / "cache")}
    p = _cli("run", "--scenario", "case1", "--duration", "0.5", "--quiet", "--no-log", "--out", str(tmp_path / "a"),
             env=env)
    assert p.returncode == 0, p.stderr
    p = _cli("run", "--scenario", "case1", "--duration", "0.5", "--quiet", "--engine", "compiled",
             "--out", str(tmp_path / "b"), env=env)
    assert p.returncode == 2
    assert "the compiled loop cannot run this" in p.stderr and "C compiler" in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1
    p = subprocess.run([sys.executable, "-m", "twin.sim.kernel", "build"], capture_output=True, text=True, cwd=ROOT,
                       env={**os.environ, **env})
    assert p.returncode == 1 and "Runs use the Python loop" in p.stderr


@pytest.mark.parametrize("plant_kind", KERNEL_PLANTS)
def test_a_run_onto_both_pitch_stops_gives_the_python_loops_rows(plant_kind):
    """The stops' contact (twin.core.equations.stop_lanes, in C stop_accel; MuJoCo's limit): a beam falling
    onto the lower stop, then driven onto the upper one by a reference beyond it, with the true acceleration
    the law reads computed at the stop."""
    from twin.core.equations import PITCH_STOP
    ref = Reference(AxisSignal("constant", offset=1.4), AxisSignal("sin", amplitude=0.5, omega=2.0))

    def build():
        plant = make_plant(plant_kind, params.load("paper"))
        ctrl = make_controller("learning", params.load("paper"), 1e-3, learning=LearningConfig(accel_source="true"))
        return plant, ctrl, ref, (-0.95, 0.0, -2.5, 0.0)
    (a, *_), (b, *_) = _both(build, 3.0)
    _assert_same_rows(a, b)
    th = a.recording["theta"]
    assert -PITCH_STOP - 0.02 < th.min() < -PITCH_STOP and PITCH_STOP < th.max() < PITCH_STOP + 0.02
    assert th[-1] == pytest.approx(PITCH_STOP, abs=5e-3)   # on the stop, short of the reference
