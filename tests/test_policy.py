"""The policy controller: a callable obs -> action behind the Controller interface, in the closed loop of
``run`` (equal to the Gymnasium environment step for step), on the command line of run / compare / fly
(a lockstep vehicle subprocess), and its errors."""

from __future__ import annotations

import json
import sys

import numpy as np
import pytest

from controllers.policy import PolicyController, load_policy
from conftest import ROOT, run_cli
from twin.core import params as paramsets
from twin.core.errors import UserError
from twin.plants.plant_base import Disturbance
from twin.sim import scenarios
from twin.sim.experiment import controller_for, run_scenario

POLICY_SOURCE = '''
import numpy as np
from twin.core import params
P = params.load("paper")
KINV = np.linalg.inv(P.K)

def act(obs):
    """A hand-made PID on the observation's errors, through the inverse thrust-gain matrix."""
    e, e_dot, e_int = obs[10:12], obs[12:14], obs[14:16]
    tau = np.array([0.2, 0.4]) * e + np.array([0.08, 0.2]) * e_dot + np.array([0.1, 0.1]) * e_int
    return np.clip(KINV @ tau / P.v_max, -1.0, 1.0)

act.control_rate_hz = 100.0
not_callable = 3
'''


@pytest.fixture
def policy_module(tmp_path):
    (tmp_path / "pd_policy.py").write_text(POLICY_SOURCE)
    sys.path.insert(0, str(tmp_path))
    try:
        yield load_policy(f"{tmp_path / 'pd_policy.py'}:act"), tmp_path
    finally:
        sys.path.remove(str(tmp_path))


def calm_case1(tmp_path):
    """Case I without its disturbance (the only input the environment and the loop sample differently
    when the control period is longer than the physics step: the torque of an acceleration disturbance
    is M(q) d with q at the start of each control period)."""
    sc = scenarios.load("case1").replace(disturbance=Disturbance(), name="calm-case1")
    path = tmp_path / "calm.toml"
    scenarios.save(sc, path)
    return sc, path


@pytest.mark.parametrize("rate_hz, realistic", [(1000.0, True), (100.0, False)])
def test_policy_in_the_run_loop_flies_as_in_the_environment(policy_module, tmp_path, rate_hz, realistic):
    """At 100 Hz the sensors are ideal: their rate filter samples at the control period, 1 kHz in the loop."""
    gym = pytest.importorskip("gymnasium")
    import twin.envs  # noqa: F401
    act, _ = policy_module
    sc, path = calm_case1(tmp_path)
    seconds = 2.0
    res = run_scenario(sc, "policy", "mujoco", duration=seconds, policy=act, policy_rate_hz=rate_hz,
                       realistic=realistic)
    rec = res.recording
    env = gym.make("AeroTwin-v0", scenario=str(path), control_rate_hz=rate_hz, episode_s=seconds,
                   realistic_sensors=realistic).unwrapped
    obs, info = env.reset(seed=0)
    states, actions = [info["state"]], []
    done = False
    while not done:
        a = act(obs)
        actions.append(a)
        obs, _, _, done, info = env.step(a)
        states.append(info["state"])
    hold = int(round(1000.0 / rate_hz))
    loop_states = np.stack([rec[c] for c in ("theta", "psi", "theta_dot", "psi_dot")], axis=1)[::hold]
    assert np.allclose(loop_states, np.array(states)[:-1], rtol=0, atol=1e-9)
    loop_actions = np.stack([rec["ctrl.action_p"], rec["ctrl.action_y"]], axis=1)[::hold]
    assert np.allclose(loop_actions, np.array(actions), rtol=0, atol=1e-9)
    assert np.abs(loop_actions).max() > 0.05          # it did act
    assert res.summary["policy"]["policy_rate_hz"] == rate_hz
    assert res.summary["rms_error_deg"]["pitch"] < 5.0


def test_run_and_compare_commands_fly_a_policy_with_logs_figures_and_summary(policy_module):
    _, where = policy_module
    r = run_cli("run", "--scenario", "case1", "--controller", "policy", "--policy", "pd_policy:act", "--duration", "6",
                "--quiet", "--out", where / "run", cwd=where, env={"PYTHONPATH": str(ROOT)})
    assert r.returncode == 0, r.stderr
    s = json.loads((where / "run" / "summary.json").read_text())
    assert s["controller"] == "policy" and s["policy"] == {"policy": "pd_policy:act", "policy_rate_hz": 100.0,
                                                         "observe_true_state": False}
    assert s["rms_error_deg"]["pitch"] < 5.0 and s["rms_error_deg"]["yaw"] < 5.0
    assert (where / "run" / "run.mcap").stat().st_size > 10_000 and list((where / "run").glob("*.png"))
    from twin.io.log import read_recording
    rec = read_recording(where / "run" / "run.mcap")
    assert rec.meta["controller_config"]["policy"] == "pd_policy:act"
    c = run_cli("compare", "--scenario", "case2", "--controllers", "lqr,policy", "--policy", "pd_policy:act",
                "--duration", "2", "--quiet", "--no-log", "--out", where / "cmp", cwd=where, env={"PYTHONPATH": str(ROOT)})
    assert c.returncode == 0, c.stderr
    table = (where / "cmp" / "table.md").read_text()
    assert "| case2 | policy |" in table and "| case2 | LQR |" in table


def test_fly_with_a_policy_against_a_lockstep_twin_reproduces_run(policy_module, tmp_path):
    from test_mavlink_fly import assert_same_figures, lockstep_vehicle
    _, where = policy_module
    spec = f"{where / 'pd_policy.py'}:act"
    with lockstep_vehicle() as url:
        fly = run_cli("fly", "--connect", url, "--scenario", "case1", "--controller", "policy", "--policy", spec,
                      "--duration", "1.5", "--quiet", "--out", tmp_path / "fly", timeout=300)
    assert fly.returncode == 0, fly.stderr
    run = run_cli("run", "--scenario", "case1", "--controller", "policy", "--policy", spec, "--duration", "1.5",
                  "--quiet", "--no-log", "--out", tmp_path / "run")
    assert run.returncode == 0, run.stderr
    f = json.loads((tmp_path / "fly" / "summary.json").read_text())
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert f["link"]["mode"] == "lockstep" and f["policy"] == s["policy"]
    assert_same_figures(f, s)


def test_policy_errors_are_one_sentence(policy_module):
    _, where = policy_module
    belief = paramsets.load("paper")
    for spec, words in (("pd_policy", "MODULE:FUNCTION"), ("no_such_module_xyz:act", "cannot import"),
                        ("pd_policy:missing", "no attribute 'missing'"), ("pd_policy:not_callable", "not callable"),
                        (f"{where / 'absent.py'}:act", "no file")):
        with pytest.raises(UserError, match=words):
            PolicyController(spec, belief, 1e-3)
    with pytest.raises(UserError, match="does not divide"):
        PolicyController(lambda obs: np.zeros(2), belief, 1e-3, policy_rate_hz=300.0)
    with pytest.raises(UserError, match="needs a policy"):
        controller_for(scenarios.load("case1"), "policy", belief, 1e-3)
    bad = PolicyController(lambda obs: np.array([np.nan, 0.0]), belief, 1e-3)
    m = type("M", (), {"angles": np.zeros(2), "rates": np.zeros(2), "state": None})()
    with pytest.raises(UserError, match="not two finite numbers"):
        bad.update(0.0, m, (np.zeros(2),) * 3)
    r = run_cli("run", "--controller", "policy", "--quiet", "--out", where / "x")
    assert r.returncode == 2 and "needs --policy" in r.stderr and "Traceback" not in r.stderr


#: A policy whose action turns NaN at its 101st evaluation (t = 0.1 s at 1 kHz).
NAN_POLICY = """
import math


def act(obs):
    act.calls += 1
    return [math.nan, 0.0] if act.calls > 100 else [0.1, 0.0]


act.calls = 0
"""
NAN_SENTENCE = "returned [nan, 0.0] at t = 0.1 s, not two finite numbers; the run stops there."


def test_the_example_ppo_policy_without_a_trained_model_is_one_sentence_before_the_run(tmp_path):
    """Stable-Baselines3 said FileNotFoundError 'out/ppo/policy.zip.zip' from inside the loop; the controller
    now loads the model when it is built (act.load), and a missing one is a sentence, exit 2."""
    r = run_cli("run", "--scenario", "case1", "--controller", "policy", "--policy", "examples/ppo_policy.py:act",
                "--duration", "0.2", "--quiet", "--out", tmp_path / "run", env={"AERO_TWIN_PPO_DIR": str(tmp_path / "none")})
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert f"aero-twin: error: no trained PPO policy in {tmp_path / 'none'}" in r.stderr
    assert "train one with python examples/train_ppo.py" in r.stderr
    assert not (tmp_path / "run" / "run.mcap").exists()          # said before anything ran


def test_a_policy_returning_nan_stops_the_run_in_one_sentence_and_the_log_keeps_what_ran(tmp_path):
    from twin.io.log import read_recording
    (tmp_path / "nan_policy.py").write_text(NAN_POLICY)
    r = run_cli("run", "--scenario", "case1", "--controller", "policy", "--policy", f"{tmp_path / 'nan_policy.py'}:act",
                "--duration", "0.5", "--quiet", "--out", tmp_path / "run")
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert NAN_SENTENCE in r.stderr
    rec = read_recording(tmp_path / "run" / "run.mcap")         # flushed and readable, every step that ran
    assert rec.data.shape[0] == 100 and rec["t"][-1] == pytest.approx(0.099)


def test_a_policy_returning_nan_on_a_flown_vehicle_disarms_it_at_0_v(tmp_path):
    from test_mavlink_fly import lockstep_vehicle
    from twin.io.log import read_recording
    (tmp_path / "nan_policy.py").write_text(NAN_POLICY)
    log = tmp_path / "vehicle.mcap"
    with lockstep_vehicle(log=log) as url:
        fly = run_cli("fly", "--connect", url, "--scenario", "case1", "--controller", "policy", "--policy",
                      f"{tmp_path / 'nan_policy.py'}:act", "--duration", "0.5", "--quiet", "--no-log",
                      "--out", tmp_path / "fly", timeout=300)
    assert fly.returncode == 2 and "Traceback" not in fly.stderr, fly.stderr
    assert NAN_SENTENCE in fly.stderr
    served = read_recording(log)
    assert served.data.shape[0] == 100                           # the NaN was never applied
    assert any(text.startswith("disarmed") for _, _, text in served.events)   # and the stand left at 0 V
