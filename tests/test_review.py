"""Offline review: summary.json and the paper's figures recomputed from an MCAP log alone equal the
run's own, through the library and through ``aero-twin review``."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from conftest import run_cli
from twin.core import params
from twin.io.log import McapRecorder, read_log
from twin.analysis.review import run_facts
from twin.present.log_review import review_log
from twin.sim.loop import run_loop
from twin.plants.plant_registry import make_plant
from twin.core.reference import AxisSignal, Reference
from twin.core.summary import summarize

ROOT = Path(__file__).resolve().parents[1]


class AdaptivePD:
    """A small controller with internals named like the learning controller's (gains, estimates), so
    the review draws every figure; what it computes does not matter here, only that it is logged."""

    name = "learning"

    def __init__(self, dt: float):
        self.dt = dt
        self.reset()

    def reset(self):
        self.k = np.array([2.0, 0.5, 2.0, 0.5])
        self.dhat = np.zeros(2)

    def update(self, t, m, ref):
        r, r_dot, _ = ref
        e, e_dot = np.asarray(r) - m.angles, np.asarray(r_dot) - m.rates
        self.k += self.dt * np.array([e[0] ** 2, e_dot[0] ** 2, e[1] ** 2, e_dot[1] ** 2])
        self.dhat += self.dt * e
        return 40.0 * np.array([self.k[0] * e[0] + self.k[1] * e_dot[0], self.k[2] * e[1] + self.k[3] * e_dot[1]])

    def internals(self):
        return {"k_p1": self.k[0], "k_p2": self.k[1], "k_y1": self.k[2], "k_y2": self.k[3],
                "dhat_p": self.dhat[0], "dhat_y": self.dhat[1]}


def run(tmp_path, duration=3.0, summary_to_log=False):
    truth = params.load("paper")
    plant = make_plant("analytic", truth, control_period=1e-3)
    ctrl = AdaptivePD(1e-3)
    ref = Reference(AxisSignal("sin", amplitude=0.2, omega=1.5), AxisSignal("cos", amplitude=0.4, omega=0.8))
    log = tmp_path / "run.mcap"
    recorder = McapRecorder(log, model_xml="<mujoco/>")
    meta = {"scenario": "review-test", "controller": ctrl.name, "plant": "analytic", "params": truth.name,
            "controller_params": "paper", "v_max": truth.v_max, "stability_margin": {"pitch": 0.5, "yaw": 0.25},
            "params_values": truth.values()}
    if summary_to_log:  # a run that hands its summary to the recorder's end()
        end = recorder.end
        recorder.end = lambda summary=None: None
    result = run_loop(plant, ctrl, ref, duration, recorders=[recorder], meta=meta)
    rec = result.recording
    rec.meta["wall_time_s"] = result.wall_time_s
    rec.meta["completed"] = result.completed
    summary = summarize(rec, result.wall_time_s)
    if summary_to_log:
        end(summary)
    return log, rec, summary


def test_the_log_reads_back_into_the_runs_recording(tmp_path):
    log, rec, _ = run(tmp_path)
    back = read_log(log).recording
    assert back.channels == rec.channels
    assert np.array_equal(back.data.view(np.uint64), rec.data.view(np.uint64))
    assert back.meta["scenario"] == "review-test" and back.meta["duration_s"] == rec.meta["duration_s"]


def test_review_recomputes_the_runs_summary(tmp_path):
    log, rec, summary = run(tmp_path)
    result = review_log(log, tmp_path / "review")
    got = json.loads(result.summary_path.read_text())
    want = json.loads(json.dumps(summary))
    if result.stored_summary is None:
        # wall time is a fact of the run, not of its steps: without a stored summary the recorder's
        # own measure, from begin() to end(), stands in for the loop's, which it encloses
        assert got.pop("wall_time_s") >= want.pop("wall_time_s")
    else:  # the loop handed its summary to the recorder's end()
        assert result.matches_stored
    assert got == want
    assert {p.name for p in result.figures} >= {"tracking.png", "gains_pitch.png", "gains_yaw.png",
                                                  "disturbance.png", "voltage.png"}
    assert all(p.stat().st_size > 1000 for p in result.figures)


def test_review_equals_a_summary_the_run_stored_in_its_log(tmp_path):
    log, _, summary = run(tmp_path, summary_to_log=True)
    result = review_log(log, tmp_path / "review")
    assert result.matches_stored is True
    assert json.loads(result.summary_path.read_text()) == json.loads(json.dumps(summary))


def test_an_interrupted_run_reviews_as_not_completed(tmp_path):
    log, rec, _ = run(tmp_path, duration=1.0)
    contents = read_log(log)
    contents.recording.data = contents.recording.data[:500]  # as if the loop had stopped half-way
    contents.end.pop("summary", None)                        # (and had stored no summary)
    assert run_facts(contents)[1] is False
    assert run_facts(read_log(log))[1] is True


def cli(*args):
    return run_cli(*args, timeout=120)


def test_review_command_end_to_end(tmp_path):
    log, _, summary = run(tmp_path, duration=2.0, summary_to_log=True)
    out = tmp_path / "out"
    r = cli("review", log, "--out", out)
    assert r.returncode == 0, r.stderr
    assert "equals the one the run stored" in r.stdout
    assert json.loads((out / "summary.json").read_text()) == json.loads(json.dumps(summary))
    assert (out / "tracking.png").exists() and (out / "voltage.png").exists()


def test_review_command_refuses_a_cut_file_in_one_sentence(tmp_path):
    log, _, _ = run(tmp_path, duration=1.0)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(log.read_bytes()[:-100])
    r = cli("review", cut, "--out", tmp_path / "out")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "log recover" in r.stderr


def test_a_log_from_a_fly_run_holds_the_link_timing_and_reviews_to_the_flights_summary(tmp_path):
    """``fly`` over MAVLink on loopback against a lockstep analytic vehicle, logging to MCAP."""
    import threading

    from twin.sim import scenarios
    from twin.io.mavlink import protocol as P
    from twin.io.mavlink.fly import LINK_CHANNELS, fly_scenario
    from twin.io.mavlink.channel import open_channel
    from twin.io.mavlink.vehicle import Vehicle

    truth = params.load("paper")
    factory = lambda d, r: make_plant("analytic", truth, control_period=1e-3, disturbance=d, realism=r)  # noqa: E731
    control = open_channel("udpin:127.0.0.1:0", "control", *P.VEHICLE_ID, link_id=1)
    vehicle = Vehicle(factory, control, [], mode="lockstep")
    thread = threading.Thread(target=vehicle.serve, kwargs={"duration_s": 60.0}, daemon=True)
    thread.start()
    log = tmp_path / "fly.mcap"
    try:
        flown = fly_scenario(scenarios.load("case1"), "learning", f"udpout:127.0.0.1:{control.link.address[1]}",
                             duration=1.0, recorders=[McapRecorder(log)])
    finally:
        vehicle.stop()
        thread.join(5.0)
        control.close()
    contents = read_log(log)
    rec = contents.recording
    assert rec.channels == flown.recording.channels + list(LINK_CHANNELS)
    n = len(flown.recording.channels)
    assert np.array_equal(rec.data[:, :n].view(np.uint64), flown.recording.data.view(np.uint64))
    assert np.all(np.isfinite(rec["link.round_trip_s"])) and np.all(rec["link.round_trip_s"] > 0)
    with open(log, "rb") as f:
        from mcap.reader import make_reader
        topics = {c.topic for c in make_reader(f).get_summary().channels.values()}
    assert "/aero/link" in topics and rec.meta["plant"] == "mavlink"
    result = review_log(log, tmp_path / "review")
    got = json.loads(result.summary_path.read_text())
    want = json.loads(json.dumps(flown.summary))
    want.pop("link")  # the link's statistics are fly's own report, not a function of the recorded steps
    assert got.pop("wall_time_s") >= want.pop("wall_time_s")  # equal when the loop stored its summary
    assert got == want


# -- every kind of log the project writes reviews ------------------------------------------------------
# run: test_review_command_end_to_end above and tests/test_cli_run.py; fly: the test above. 'sweep' writes
# no MCAP log (draws.csv and summary.json only), so it has nothing to review.

def test_compare_and_reproduce_logs_review_to_their_runs_summaries(tmp_path):
    r = cli("compare", "--scenario", "case2", "--plant", "analytic", "--duration", "0.5", "--quiet",
            "--out", tmp_path / "cmp")
    assert r.returncode == 0, r.stderr
    r = cli("reproduce", "--plant", "analytic", "--duration", "0.3", "--jobs", "1", "--quiet", "--out", tmp_path / "rep")
    assert r.returncode == 0, r.stderr
    for log, summary in ((tmp_path / "cmp" / "lqr.mcap", tmp_path / "cmp" / "summary.json"),
                         (tmp_path / "rep" / "case3" / "learning.mcap", tmp_path / "rep" / "case3" / "summary.json")):
        out = tmp_path / "review" / log.parent.name
        r = cli("review", log, "--out", out)
        assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr
        want = json.loads(summary.read_text())[log.stem]
        got = json.loads((out / "summary.json").read_text())
        assert got.pop("wall_time_s") >= 0 and want.pop("wall_time_s") >= 0
        assert got == want
        assert (out / "tracking.png").exists()


def _review_vehicle_log(log, out, plant, params_name, steps):
    r = cli("review", log, "--out", out)
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["source"] == "aero-twin vehicle" and s["plant"] == plant and s["params"] == params_name
    assert s["steps"] >= steps and s["armed_steps"] >= steps and s["failsafes"] == []
    assert s["counters"]["steps"] == s["steps"]
    assert 0 < s["max_abs_voltage"]["pitch"] <= 24.0
    assert (out / "tracking.png").exists() and (out / "voltage.png").exists()
    assert f"{plant}, {params_name}" in r.stdout
    return s


def test_a_vehicles_own_log_reviews_for_the_twin_and_the_analytic_backend(tmp_path):
    from test_mavlink_fly import lockstep_vehicle

    from twin.sim import scenarios
    from twin.io.mavlink.fly import fly_scenario

    for backend, plant in (("twin", "mujoco"), ("analytic", "analytic")):
        log = tmp_path / f"{backend}.mcap"
        with lockstep_vehicle(backend=backend, log=log) as url:
            fly_scenario(scenarios.load("case1"), "pid", url, duration=0.3)
        s = _review_vehicle_log(log, tmp_path / backend, plant, "paper", 300)
        assert s["simulated"] is True and s["max_abs_angle_deg"]["yaw"] > 0


def test_the_real_stand_on_a_fake_card_fly_and_vehicle_logs_name_the_stand_and_review(tmp_path):
    """The Quanser backend on the fake HIL card, served in realtime: fly records 'the real stand' (no
    parameter set, the stand's own sensors, no disturbance imposed), and both logs review."""
    import threading
    import warnings

    from twin.sim import scenarios
    from twin.plants.hardware.fake_hil import FakeHIL
    from twin.plants.hardware.quanser import QuanserConfig, QuanserPlant
    from twin.io.mavlink import protocol as P
    from twin.io.mavlink.fly import fly_scenario
    from twin.io.mavlink.channel import open_channel
    from twin.io.mavlink.settings import REAL_STAND
    from twin.io.mavlink.vehicle import Vehicle

    card = FakeHIL()
    hw = QuanserPlant(card, QuanserConfig(), control_period=1e-3)
    control = open_channel("udpin:127.0.0.1:0", "control", *P.VEHICLE_ID, link_id=1)
    vlog = tmp_path / "vehicle.mcap"
    vehicle = Vehicle(lambda d, r: hw, control, [], mode="realtime", simulated=False, command_timeout_s=1.0,
                      recorder=McapRecorder(vlog))
    thread = threading.Thread(target=vehicle.serve, kwargs={"duration_s": 60.0}, daemon=True)
    thread.start()
    flog = tmp_path / "fly.mcap"
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            flown = fly_scenario(scenarios.load("case1"), "pid", f"udpout:127.0.0.1:{control.link.address[1]}",
                                 duration=0.3, recorders=[McapRecorder(flog)])
    finally:
        vehicle.stop()
        thread.join(10.0)
        control.close()
    assert any("real hardware" in str(w.message) for w in caught)
    s = flown.summary
    assert s["params"] == REAL_STAND and s["vehicle"]["backend"] == "hardware" and not s["vehicle"]["simulated"]
    assert s["vehicle"]["params_values"] is None and s["vehicle"]["realism"] == "the stand's own sensors"
    assert s["vehicle"]["disturbance"] == "none imposed"
    meta = read_log(flog).recording.meta
    assert meta["params"] == REAL_STAND and meta["params_values"] is None and meta["disturbance"] is None
    r = cli("review", flog, "--out", tmp_path / "fly-review")
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr
    assert json.loads((tmp_path / "fly-review" / "summary.json").read_text())["params"] == REAL_STAND
    v = _review_vehicle_log(vlog, tmp_path / "vehicle-review", "hardware", REAL_STAND, 250)
    assert v["simulated"] is False and v["max_abs_angle_deg"] == {"pitch": 0.0, "yaw": 0.0}  # the card never moved
