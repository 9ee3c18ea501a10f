"""Disturbances a user adds to the stand: a payload on the beam and extra friction on an axis, from a time on.

The physics is MuJoCo's: a payload is a body welded to the beam that gets its mass at its onset, so the
checks compare MuJoCo's accelerations with the point mass' own gravity torque and inertia written out
here (they would fail if the body sat elsewhere, had the wrong mass, or were in force before its onset),
and an added Coulomb friction holds an axis against a torque below it and not above.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import run_cli
from twin.core import params as paramsets
from twin.core.disturbance_file import AddedFriction, Payload, load, to_toml
from twin.core.errors import UserError
from twin.plants.plant_registry import make_plant
from twin.sim import scenarios

G = 9.81


def _accel(plant, x0, volts=(0.0, 0.0)):
    plant.reset(x0)
    return plant._accel()


@pytest.mark.parametrize("name", ["quanser", "real-aero"])
def test_a_payload_adds_its_gravity_torque_and_inertia_as_a_point_mass_on_the_beam(name):
    """At pitch theta, a point mass m at (x, y, z) in the beam's frame adds m g (x cos theta - z sin theta) to
    the pitch's gravity torque, m (x^2 + z^2) to the pitch inertia and m ((x cos theta - z sin theta)^2 + y^2)
    to the yaw inertia (MuJoCo's mass matrix and bias forces, the plant's own model, with and without it)."""
    import mujoco

    from twin.plants.mujoco_plant import mass_matrix
    p = paramsets.load(name)
    m, (x, y, z), th = 0.08, (0.14, 0.01, 0.03), 0.3
    bare = make_plant("mujoco", p)
    loaded = make_plant("mujoco", p, changes=[Payload(m, (x, y, z), 0.0)])
    got = []
    for plant in (bare, loaded):
        plant.reset([th, 0.0, 0.0, 0.0])
        mujoco.mj_forward(plant.model, plant.data)
        got.append((mass_matrix(plant.model, plant.data, plant.axes), plant.data.qfrc_bias[plant.axes.dof].copy()))
        plant.close()
    (m0, b0), (m1, b1) = got
    lever = x * np.cos(th) - z * np.sin(th)
    assert m1[0, 0] - m0[0, 0] == pytest.approx(m * (x * x + z * z), rel=1e-9)
    assert m1[1, 1] - m0[1, 1] == pytest.approx(m * (lever ** 2 + y * y), rel=1e-9)
    assert abs(b1[0] - b0[0]) == pytest.approx(m * p.g * lever, rel=1e-9)


def test_the_payload_pulls_the_front_of_the_beam_down():
    p = paramsets.load("quanser")
    bare, loaded = make_plant("mujoco", p), make_plant("mujoco", p, changes=[Payload(0.1, (0.15, 0.0, 0.0), 0.0)])
    a0, a1 = _accel(bare, [0.2, 0.0, 0.0, 0.0]), _accel(loaded, [0.2, 0.0, 0.0, 0.0])
    assert a1[0] < a0[0] - 1.0 and abs(a1[1]) < 1e-12


def test_a_payload_leaves_the_run_unchanged_until_its_onset_and_then_pulls_the_beam_down():
    p = paramsets.load("quanser")
    bare = make_plant("mujoco", p)
    loaded = make_plant("mujoco", p, changes=[Payload(0.05, (0.15, 0.0, 0.0), 0.2)])
    bare.reset([0.1, 0.0, 0.0, 0.0]), loaded.reset([0.1, 0.0, 0.0, 0.0])
    for k in range(400):
        a, b = bare.step([3.0, 1.0]), loaded.step([3.0, 1.0])
        if k < 200:                    # the steps that start before 0.2 s
            assert np.array_equal(a.state, b.state), k
    assert b.state[0] < a.state[0] - 1e-3        # 0.2 s with 0.07 N m more gravity: lower
    # a reset takes the payload off until its onset again
    again = loaded.reset([0.1, 0.0, 0.0, 0.0])
    bare.reset([0.1, 0.0, 0.0, 0.0])
    assert np.array_equal(loaded.step([3.0, 1.0]).state, bare.step([3.0, 1.0]).state)
    bare.close(), loaded.close()


def test_added_coulomb_friction_holds_the_yaw_against_a_smaller_torque_and_not_a_larger():
    """The yaw rotor's torque at 2 V on the quanser set is |Kyy| * 2 N m: a friction 1.4 times that holds the
    yaw at rest; 0.7 times leaves it about 0.3 of the rate it reaches without friction."""
    p = paramsets.load("quanser")
    tau = abs(p.Kyy) * 2.0
    rates = []
    for coulomb in (0.0, 1.4 * tau, 0.7 * tau):
        plant = make_plant("mujoco", p, changes=[AddedFriction("yaw", coulomb, 0.0, 0.0)] if coulomb else [])
        plant.reset([0.0, 0.0, 0.0, 0.0])
        for _ in range(300):
            m = plant.step([0.0, 2.0])
        rates.append(m.state[3])
        plant.close()
    free, held, slipping = rates
    assert abs(held) < 0.02 * abs(free)
    assert slipping == pytest.approx(0.3 * free, rel=0.1)


def test_added_viscous_friction_slows_a_spinning_yaw_as_its_coefficient_says():
    p = paramsets.load("quanser")
    b = 0.05
    plain = make_plant("mujoco", p)
    damped = make_plant("mujoco", p, changes=[AddedFriction("yaw", 0.0, b, 0.0)])
    a0 = _accel(plain, [0.0, 0.0, 0.0, 1.0])
    a1 = _accel(damped, [0.0, 0.0, 0.0, 1.0])
    from twin.plants.mujoco_plant import mass_matrix
    m_yy = mass_matrix(plain.model, plain.data, plain.axes)[1, 1]
    assert (a1[1] - a0[1]) * m_yy == pytest.approx(-b * 1.0, rel=1e-9)


def test_bad_disturbance_files_are_one_sentence(tmp_path):
    cases = {
        'kind = "magnet"': "'kind' must be one of payload, friction",
        'kind = "payload"\nmass_kg = -0.1\nposition_m = [0.1, 0, 0]': "'mass_kg' must be above zero",
        'kind = "payload"\nmass_kg = 0.1\nposition_m = [0.1, 0]': "'position_m' must be three numbers",
        'kind = "payload"\nmass_kg = 0.1\nposition_m = [0.1, 0, 0]\ncolour = "red"': "unknown key 'colour'",
        'kind = "friction"\naxis = "roll"\ncoulomb_N_m = 0.01': "'axis' must be 'pitch' or 'yaw'",
        'kind = "friction"\naxis = "yaw"\nviscous_N_m_s = -1': "'viscous_N_m_s' must not be negative",
        'kind = "friction"\naxis = "yaw"\nat_s = -2': "'at_s' must not be negative",
    }
    for body, words in cases.items():
        f = tmp_path / "d.toml"
        f.write_text("[[disturbance]]\n" + body + "\n")
        with pytest.raises(UserError, match=words):
            load(f)
    with pytest.raises(UserError, match="off the beam"):
        make_plant("mujoco", paramsets.load("quanser"), changes=[Payload(0.1, (0.5, 0.0, 0.0), 0.0)])
    with pytest.raises(UserError, match="use --plant mujoco"):
        make_plant("analytic", paramsets.load("quanser"), changes=[Payload(0.1, (0.1, 0.0, 0.0), 0.0)])


def test_a_file_round_trips_and_a_scenario_holds_the_same_entries(tmp_path):
    entries = (Payload(0.05, (0.12, 0.0, 0.01), 10.0), AddedFriction("pitch", 0.002, 0.001, 3.0))
    f = tmp_path / "d.toml"
    f.write_text(to_toml(entries, {0: ["identified: mass 95 % [0.045, 0.055] kg"]}))
    assert load(f) == entries
    doc = scenarios.to_dict(scenarios.load("case1"))
    doc["disturbance"] = [doc["disturbance"], *(e.to_dict() for e in entries)]
    sc = scenarios.from_dict(doc, where="test.toml", name="test")
    assert sc.added_disturbances == entries and sc.disturbance.pitch == 0.5        # the lumped entry kept
    assert scenarios.from_dict(scenarios.to_dict(sc), where="again", name="again").added_disturbances == entries


def test_run_and_closed_loop_replay_take_a_disturbance_file_and_record_it(tmp_path):
    f = tmp_path / "payload.toml"
    f.write_text(to_toml([Payload(0.02, (0.12, 0.0, 0.0), 15.0)]))
    r = run_cli("replay", "real-aero:closed_loop_pd", "--controller", "thesis-pd", "--params", "real-aero",
                "--disturbance", f, "--quiet", "--out", tmp_path / "replay")
    assert r.returncode == 0, r.stderr
    s = json.loads((tmp_path / "replay" / "summary.json").read_text())
    record = s.get("record", s)
    assert record["added_disturbances"] == [{"kind": "payload", "mass_kg": 0.02, "position_m": [0.12, 0.0, 0.0],
                                             "at_s": 15.0}]
    rows = np.genfromtxt(tmp_path / "replay" / "replay.csv", delimiter=",", names=True)
    before, after = rows["t_s"] < 14.9, rows["t_s"] > 25.0
    # the twin's PD needs more main voltage to hold the pitch with the payload on than before it
    assert rows["v_main_V"][after].mean() > rows["v_main_V"][before & (rows["t_s"] > 10.0)].mean() + 0.5
    late = tmp_path / "late.toml"
    late.write_text(to_toml([Payload(0.02, (0.12, 0.0, 0.0), 40.0)]))
    r = run_cli("replay", "real-aero:closed_loop_pd", "--controller", "thesis-pd", "--params", "real-aero",
                "--disturbance", late, "--quiet", "--out", tmp_path / "late")
    assert r.returncode == 2 and "after the log's end" in r.stderr and "Traceback" not in r.stderr
    r = run_cli("run", "--scenario", "case1", "--disturbance", f, "--duration", "0.5", "--quiet", "--no-log",
                "--out", tmp_path / "run")
    assert r.returncode == 0, r.stderr
    assert json.loads((tmp_path / "run" / "summary.json").read_text())["added_disturbances"][0]["mass_kg"] == 0.02


def test_the_gym_environment_takes_added_disturbances_and_the_vector_one_refuses_them():
    import gymnasium as gym

    import twin.envs  # noqa: F401  (registers AeroTwin-v0)
    entry = {"kind": "friction", "axis": "yaw", "coulomb_N_m": 0.01, "at_s": 0.0}
    env = gym.make("AeroTwin-v0", added_disturbances=[entry], episode_s=0.05)
    try:
        env.reset(seed=0)
        assert env.unwrapped.plant.changes == (AddedFriction("yaw", 0.01, 0.0, 0.0),)
        assert env.unwrapped.cfg.meta()["added_disturbances"] == [{**entry, "viscous_N_m_s": 0.0}]
        env.step(np.zeros(2))
    finally:
        env.close()
    with pytest.raises(UserError, match="option 'added_disturbances'.*'mass_kg' is missing"):
        gym.make("AeroTwin-v0", added_disturbances=[{"kind": "payload", "position_m": [0.1, 0, 0]}])
    with pytest.raises(UserError, match="option 'added_disturbances'.*batch"):
        gym.make_vec("AeroTwin-v0", num_envs=2, vectorization_mode="vector_entry_point", added_disturbances=[entry])


def test_sweep_and_compare_take_a_disturbance_file(tmp_path):
    f = tmp_path / "friction.toml"
    f.write_text(to_toml([AddedFriction("pitch", 0.001, 0.0, 0.1)]))
    r = run_cli("sweep", "--controller", "pid", "--vary", "Jp=5%", "--n", "2", "--duration", "0.3", "--workers", "1",
                "--disturbance", f, "--quiet", "--out", tmp_path / "sweep")
    assert r.returncode == 0, r.stderr
    s = json.loads((tmp_path / "sweep" / "summary.json").read_text())
    assert "adds disturbances" in s["engine_note"]
    r = run_cli("compare", "--controllers", "pid,lqr", "--disturbance", f, "--duration", "0.3", "--quiet",
                "--no-log", "--out", tmp_path / "compare")
    assert r.returncode == 0, r.stderr
    doc = json.loads((tmp_path / "compare" / "summary.json").read_text())
    runs = [doc[k] for k in ("pid", "lqr")]
    assert all(run["added_disturbances"][0]["axis"] == "pitch" for run in runs)


def test_a_simulated_vehicle_takes_a_disturbance_file_and_its_log_says_so(tmp_path):
    from twin.io.log import read_recording
    f = tmp_path / "payload.toml"
    f.write_text(to_toml([Payload(0.03, (0.1, 0.0, 0.0), 0.0)]))
    log = tmp_path / "vehicle.mcap"
    r = run_cli("vehicle", "--listen", "udpin:127.0.0.1:0", "--no-gcs", "--duration", "0.5", "--quiet",
                "--disturbance", f, "--log", log, timeout=120)
    assert r.returncode == 0, r.stderr
    meta = read_recording(log).meta
    assert meta["added_disturbances"] == [{"kind": "payload", "mass_kg": 0.03, "position_m": [0.1, 0.0, 0.0],
                                           "at_s": 0.0}]
    r = run_cli("vehicle", "--backend", "quanser", "--disturbance", f, "--no-gcs", "--duration", "0.5", "--quiet",
                "--no-log", timeout=120)
    assert r.returncode == 2 and "the quanser backend is the real one" in r.stderr and "Traceback" not in r.stderr


DT = 0.002


def _disturbed_run(path, change, controller, duration=6.5):
    """A closed-loop run of the stand twin with ``change`` in it, logged as the stand logs (its sensors, its
    commands, the reference stepping at 0.5 s): the loaded stand this test knows the truth of."""
    from controllers.registry import make_controller
    from twin.core.reference import SampledReference
    from twin.io.reallogs.csvlog import write_csv
    from twin.plants.sensors import Realism
    from twin.sim.loop import run_loop
    p = paramsets.load("real-aero")
    t = np.arange(int(round(duration / DT)) + 1) * DT
    r = np.where(t[:, None] >= 0.5, [0.4, 0.5], [0.0, 0.0])
    plant = make_plant("mujoco", p, control_period=DT, physics_dt=1e-3, realism=Realism.stand(), changes=[change])
    rec = run_loop(plant, make_controller(controller, p, DT), SampledReference(t, r), len(t) * DT).recording
    write_csv(path, rec.t, {"v_main_cmd_V": rec["v_cmd_p"], "v_tail_cmd_V": rec["v_cmd_y"],
                            "pitch_rad": rec["meas_theta"], "yaw_rad": rec["meas_psi"],
                            "pitch_rate_rad_s": rec["meas_theta_dot"], "yaw_rate_rad_s": rec["meas_psi_dot"],
                            "ref_pitch_rad": r[:len(rec.t), 0], "ref_yaw_rad": r[:len(rec.t), 1]})
    return path


def test_one_pd_run_of_a_loaded_stand_tells_the_payload_and_the_twin_then_predicts_the_pid_on_it(tmp_path):
    """15 g at 0.1 m put on at 4 s: the identification from the PD run finds its mass within 10 % and its onset
    within 0.1 s, inside its 95 % intervals (the place along the beam is not fixed by one such run: it is
    held and said so); with the identified file the twin predicts a PID run of the same loaded stand better
    than without it."""
    truth = Payload(0.015, (0.1, 0.0, 0.0), 4.0)
    pd = _disturbed_run(tmp_path / "pd.csv", truth, "thesis-pd")
    out = tmp_path / "payload.toml"
    r = run_cli("calibrate", pd, "--controller", "thesis-pd", "--disturbance", "payload", "--params", "real-aero",
                "--quiet", "--out", out, "--report", tmp_path / "report", timeout=900)
    assert r.returncode == 0, r.stderr
    (found,) = load(out)
    assert found.mass_kg == pytest.approx(truth.mass_kg, rel=0.1) and abs(found.at_s - truth.at_s) < 0.1
    doc = json.loads((tmp_path / "report" / "identified.json").read_text())
    mass = next(f for f in doc["fitted"] if f["name"] == "mass_kg")
    assert mass["lower95"] <= truth.mass_kg <= mass["upper95"], mass
    assert doc["record"]["held"] == {"x_m": 0.1} and "95 % interval" in out.read_text()
    pid = _disturbed_run(tmp_path / "pid.csv", truth, "thesis-pid")
    errors = {}
    for label, extra in (("with", ["--disturbance", out]), ("without", [])):
        r = run_cli("replay", pid, "--controller", "thesis-pid", "--params", "real-aero", *extra, "--quiet",
                    "--out", tmp_path / label)
        assert r.returncode == 0, r.stderr
        s = json.loads((tmp_path / label / "summary.json").read_text())
        errors[label] = s.get("errors", s.get("record", {}))["pitch_rad"]["rms"]
    assert errors["with"] < 0.3 * errors["without"], errors


def test_the_loaded_stand_study_identifies_from_the_pd_run_and_predicts_the_others(tmp_path):
    """validate's loaded-stand part on a short window: pitch friction identified from the PD run, the PID run
    predicted with it at a fraction of the nominal twin's error, and the report says both."""
    from twin.analysis import disturbed_runs
    from twin.present.disturbed_runs_report import markdown
    truth = AddedFriction("pitch", 0.003, 0.002, 0.0)
    res = disturbed_runs.run(("friction",), runs=["closed_loop_pd", "closed_loop_pid"], window_s=7.0,
                             truths={"friction": truth})
    k = res["kinds"]["friction"]
    assert k["identified"].entry.coulomb_N_m == pytest.approx(truth.coulomb_N_m, rel=0.2)
    row = k["runs"]["closed_loop_pid"]
    assert row["controller"] == "thesis-pid" and row["rms_with"] < 0.5 * row["rms_without"], row
    doc = disturbed_runs.to_json(res)
    assert doc["kinds"]["friction"]["targets"]["sum_ratio"] == pytest.approx(row["rms_with"] / row["rms_without"])
    from twin.present.disturbed_runs_report import figures
    figs = figures(res, tmp_path)
    assert (tmp_path / figs["friction"]["closed_loop_pid"]).stat().st_size > 10_000
    md = markdown(json.loads(json.dumps(doc)), figs)
    assert "identified coulomb_N_m" in md and "| closed_loop_pid | thesis-pid |" in md
    assert f"]({figs['friction']['closed_loop_pid']})" in md
