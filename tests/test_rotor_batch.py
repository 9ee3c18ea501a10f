"""The batch engine on the stand twin (rotor-fidelity sets): each rollout, each vector sub-environment and
each sweep draw is its single run bit for bit (the sweep's table to round-off across engines)."""

from __future__ import annotations

import csv
import json
import warnings

import gymnasium as gym
import numpy as np
import pytest
from conftest import run_cli

import controllers.learning as L
import twin.envs  # noqa: F401  (registers AeroTwin-v0)
from twin.core import params
from twin.core.errors import UserError
from twin.core.lanes import ARRAYS, FLOATS
from twin.plants.plant_base import Disturbance
from twin.plants.batch_plants import MujocoBatchPlant, make_batch_plant
from twin.plants.plant_registry import make_plant
from twin.plants.rotor_model import air_coefficients, air_controls, midstep_speed
from twin.plants.sensors import Realism
from twin.sim import scenarios
from twin.sim.batch_loop import make_batch_controller, run_batch
from twin.sim.experiment import controller_for
from twin.sim.loop import run_loop

ID = "AeroTwin-v0"


def stand_draws():
    """Three distinct rotor sets around real-aero: the calibrated set, yaw friction and centre of mass,
    the main rotor's inertia and the tail rotor's thrust coefficient."""
    base = params.load("real-aero")
    return [base, base.replace_flat({"Cy": base.Cy * 1.3, "h_cm": base.h_cm * 0.7 + 2e-4}),
            base.replace_flat({"main.J": base.main.J * 1.15, "tail.kf_fwd": base.tail.kf_fwd * 0.85})]


def singles(sc, controller, sets, duration):
    """The single run of each set: MujocoPlant through run_loop (compiled where it can, else Python)."""
    out = []
    belief = params.load(sc.controller_params)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for p in sets:
            plant = make_plant("mujoco", p, control_period=sc.control_period, disturbance=sc.disturbance,
                               realism=sc.realism)
            try:
                res = run_loop(plant, controller_for(sc, controller, belief, sc.control_period), sc.reference,
                               duration, initial_state=sc.initial_state, meta={"v_max": p.v_max})
            finally:
                plant.close()
            out.append(res.recording)
    return out


def batched(sc, controller, sets, duration, record):
    belief = params.load(sc.controller_params)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        plant = make_batch_plant("mujoco", sets, control_period=sc.control_period, disturbance=sc.disturbance,
                                 realism=sc.realism)
        ctrl = make_batch_controller(controller, belief, sc.control_period, len(sets), sc.config_for(controller))
        try:
            return run_batch(plant, ctrl, sc.reference, duration, initial_state=sc.initial_state, record=record), plant
        finally:
            plant.close()


def assert_bits_equal(res, recs):
    for i, rec in enumerate(recs):
        assert res.channels == rec.channels
        for j, ch in enumerate(rec.channels):
            np.testing.assert_array_equal(res.recording[ch][:, i], rec.data[:, j], err_msg=f"rollout {i}, {ch}")


@pytest.mark.parametrize("controller", ["thesis-pd", "thesis-pid", "thesis-cft", "thesis-rft", "thesis-srft",
                                        "learning"])
def test_each_rotor_rollout_equals_its_single_run_bit_for_bit(controller):
    """Case I (its acceleration disturbance: the stand model's M(q) d), three distinct stand sets, 0.8 s."""
    sc = scenarios.load("case1")
    sets = stand_draws()
    recs = singles(sc, controller, sets, 0.8)
    res, plant = batched(sc, controller, sets, 0.8, recs[0].channels)
    assert plant.rotors is not None and plant.per_rollout == "fields"
    assert {"dof_frictionloss", "body_ipos", "body_inertia"} <= set(plant.expanded)
    assert res.channels[-2:] == ["rotor.omega_main", "rotor.omega_tail"]
    assert_bits_equal(res, recs)
    assert not res.metrics["failed"].any()
    w = res.recording["rotor.omega_main"]
    assert np.abs(w).max() > 50.0 and np.abs(w[-1, 0] - w[-1, 2]) > 0   # spinning, each with its own rotor


def test_a_scenario_disturbance_realistic_sensors_and_true_acceleration():
    """A torque disturbance switching on mid-run (the scenario's ``disturbance`` table), encoder counts,
    differentiated rates and noise (Case III's sensors), the learning law reading the true acceleration
    (a forward pass in every rollout), 1 ms control with two 0.5 ms physics steps."""
    base = scenarios.load("case3")
    sc = base.replace(disturbance=Disturbance("torque", 0.004, -0.002, start_s=0.3),
                      learning=L.LearningConfig(accel_source="true"),
                      realism=Realism.realistic(seed=11))
    sets = stand_draws()
    recs = []
    belief = params.load(sc.controller_params)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for p in sets:
            plant = make_plant("mujoco", p, control_period=sc.control_period, physics_dt=5e-4,
                               disturbance=sc.disturbance, realism=sc.realism)
            recs.append(run_loop(plant, controller_for(sc, "learning", belief, sc.control_period), sc.reference,
                                 0.6, initial_state=sc.initial_state, meta={"v_max": p.v_max}).recording)
            plant.close()
        plant = make_batch_plant("mujoco", sets, control_period=sc.control_period, physics_dt=5e-4,
                                 disturbance=sc.disturbance, realism=sc.realism)
        ctrl = make_batch_controller("learning", belief, sc.control_period, len(sets), sc.config_for("learning"))
        res = run_batch(plant, ctrl, sc.reference, 0.6, initial_state=sc.initial_state, record=recs[0].channels)
        plant.close()
    assert_bits_equal(res, recs)
    d = res.recording["dist_p"]
    assert (d[:290] == 0).all() and (d[310:] == 0.004).all()


def test_air_law_and_powers_give_the_same_bits_on_floats_and_arrays():
    """The one air law (rotor_model.air_controls at the mid-step speed) and lane.pow, per element of a batch
    and as floats (what the single plant and a single controller evaluate)."""
    rng = np.random.default_rng(3)
    sets = stand_draws()
    coef = np.array([air_coefficients(p) for p in sets])                # (3, rotor, 5)
    now, prev = rng.normal(0, 200, (3, 2)), rng.normal(0, 200, (3, 2))
    now[0, 0], prev[1, 1] = 0.0, -0.0
    thrust, drag = air_controls(tuple(coef[:, :, j] for j in range(5)), midstep_speed(now, prev), ARRAYS)
    for i in range(3):
        for r in range(2):
            f, d = air_controls(tuple(coef[i, r].tolist()), midstep_speed(float(now[i, r]), float(prev[i, r])))
            assert (f, d) == (thrust[i, r], drag[i, r])
    x, p = rng.uniform(0, 3, 2000), 0.6137
    many = ARRAYS.pow(x, p)
    assert [FLOATS.pow(float(v), p) for v in x] == many.tolist()


def test_the_vector_env_on_real_aero_equals_single_envs():
    n, seed = 3, 5
    options = dict(scenario="random", plant="mujoco", params="real-aero", vary="Jp=5%,Dy=30%",
                   episode_s=0.08)
    actions = np.random.default_rng(2).uniform(-1.1, 1.1, (100, n, 2))
    venv = gym.make_vec(ID, num_envs=n, vectorization_mode="vector_entry_point", **options)
    obs, info = venv.reset(seed=seed)
    got = {"obs": [obs], "state": [info["state"]], "reward": []}
    for a in actions:
        obs, r, _, _, info = venv.step(a)
        got["obs"].append(obs)
        got["state"].append(info["state"])
        got["reward"].append(r)
    assert venv.plant.rotors is not None
    venv.close()
    got = {k: np.array(v) for k, v in got.items()}
    for i in range(n):
        env = gym.make(ID, **options)
        obs, info = env.reset(seed=seed + i)
        want = {"obs": [obs], "state": [info["state"]], "reward": []}
        ended = False
        for a in actions[:, i]:
            if ended:          # Gymnasium's NEXT_STEP autoreset, as the vector environment does it
                (obs, info), r, ended = env.reset(), 0.0, False
            else:
                obs, r, te, tr, info = env.step(a)
                ended = te or tr
            want["obs"].append(obs)
            want["state"].append(info["state"])
            want["reward"].append(r)
        env.close()
        for k, v in want.items():
            np.testing.assert_array_equal(got[k][:, i], np.array(v), err_msg=f"{k}, sub-environment {i}")
    assert not np.array_equal(got["state"][-1, 0], got["state"][-1, 1])


def _draws_csv(tmp_path, engine):
    out = tmp_path / engine
    cmd = ["sweep", "--params", "real-aero", "--controller", "thesis-pd",
           "--vary", "Cy=20%", "--vary", "main.J=10%", "--n", "4", "--duration", "0.4", "--seed", "3",
           "--workers", "1", "--engine", engine, "--quiet", "--out", str(out)]
    proc = run_cli(*cmd, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert json.loads((out / "summary.json").read_text())["engine"] == engine      # the record names what ran
    with open(out / "draws.csv") as f:
        return list(csv.DictReader(f))


def test_sweep_on_real_aero_with_engine_batch_equals_single_runs(tmp_path):
    batch, single = _draws_csv(tmp_path, "batch"), _draws_csv(tmp_path, "compiled")
    assert len(batch) == len(single) == 4 and batch[0].keys() == single[0].keys()
    for b, s in zip(batch, single):
        for k in b:
            assert float(b[k]) == pytest.approx(float(s[k]), rel=1e-9, abs=1e-12, nan_ok=True), k
    assert all(float(r["failed"]) == 0.0 for r in batch)


def test_refusals_name_what_cannot_run():
    stand, paper = params.load("real-aero"), params.load("paper")
    with pytest.raises(UserError, match="rotor fidelity.*analytic batch plant does not integrate"):
        make_batch_plant("analytic", [stand])
    with pytest.raises(UserError, match="mix fidelities \\('paper' ideal, 'real-aero' rotor\\)"):
        MujocoBatchPlant([paper, stand])
    with pytest.raises(UserError, match="rotor_tau_s"):
        MujocoBatchPlant([stand], realism=Realism(rotor_tau_s=0.02))
    with pytest.raises(UserError, match="option 'params'.*analytic batch plant"):
        gym.make_vec(ID, num_envs=2, vectorization_mode="vector_entry_point", params="real-aero", plant="analytic")


def test_bench_batch_section_reports_the_rotor_figures(tmp_path):
    """``aero-twin bench --only batch --quick`` writes both stand-twin ratios (no timing is asserted)."""
    from twin.cli import main as cli_main
    path = tmp_path / "bench.json"
    assert cli_main(["bench", "--only", "batch", "--quick", "--quiet", "--json", str(path)]) == 0
    doc = json.loads(path.read_text())
    for key in ("batch_efficiency", "rotor_batch_efficiency", "rotor_vector_env_efficiency"):
        assert isinstance(doc[key], float) and doc[key] > 0, key
    rb = doc["details"]["rotor_batch"]
    assert rb["n"] == 100 and rb["failed"] == 0 and rb["per_rollout"] == "fields"
    assert doc["details"]["batch"]["rotor_vector_env"]["physics_steps_per_step"] == 10
    assert "per_n" in doc["details"]["batch"]          # the extra's details merge into the section's
