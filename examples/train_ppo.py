"""Train PPO (Stable-Baselines3) on the twin to track the paper's Case I, then fly it against the paper's controllers.

    .venv/bin/python examples/train_ppo.py --minutes 9 --out out/ppo

1. Training: ``AeroTwin-v0`` on the paper's parameter set (MuJoCo twin; Case I's 0.5 rad/s^2 disturbance
   only with ``--train-disturbance``) and, by default, a random sine reference per axis and episode
   (``scenario="random"``: amplitudes up to 12 deg pitch and 50 deg yaw, 0.2-1.2 rad/s), which covers
   Case I's references (10 cos t deg, 45 sin(t/4) deg) and what lies around them; 50 Hz control, 8-s
   episodes (short, so a policy that loses the beam starts again soon). The policy is linear in the
   normalized observation (``net_arch pi=[]``: gains on the errors, their integral and the reference,
   a learned PID with feed-forward; the value function has two layers of 64), which PPO finds in a
   budget of minutes where a two-layer policy did not (docs/gym.md). It trains on ``-log(1 + cost)``,
   a monotone transform of the environment's reward (``--no-log-cost`` for the reward as it is), and
   the episode returns printed are of that. The policy's bias starts at the hover voltages of the
   controllers' belief (the paper's set needs 19 of its 24 V to hold the beam level; from 0 V the beam
   lies on its pitch stop, where small actions change nothing). ``--envs`` twins in one vector
   environment on the batch engine
   (``gymnasium.make_vec(..., vectorization_mode="vector_entry_point")``, adapted below to
   Stable-Baselines3's VecEnv), observations normalized by SB3's VecNormalize. Torch on one thread (the
   machine is shared). Training stops after ``--timesteps`` steps or ``--minutes`` of wall clock,
   whichever comes first.
2. Saved: ``OUT/policy.zip`` and ``OUT/normalization.npz``; ``examples/ppo_policy.py:act`` loads them,
   so ``aero-twin run --controller policy --policy examples/ppo_policy.py:act`` flies the policy.
3. Compared: the learning controller, PID, LQR and the policy on the same run (``run_scenario`` of
   Case I, 60 s, MuJoCo twin, 1 kHz loop; the policy evaluated at 50 Hz and held), written as
   ``OUT/table.md``, ``OUT/summary.json`` (with the training's figures) and the paper-style overlays.

Needs the ``rl`` extra: ``scripts/setup rl`` (gymnasium, stable-baselines3, torch).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
#: Discount per step: at 50 Hz a horizon of about one second.
GAMMA = 0.98
sys.path.insert(0, str(ROOT / "examples"))


def sb3_vec_env(num_envs: int, seed: int, log_cost: bool = True, **options):
    """``AeroTwin-v0``'s vector environment as a Stable-Baselines3 VecEnv (SAME_STEP autoreset, as SB3 wants).

    ``log_cost``: train on ``-log(1 + cost)`` instead of the environment's reward ``-cost`` (the same order of
    every step, but a beam lost by radians no longer outweighs everything else in the return's scale)."""
    import gymnasium as gym
    from stable_baselines3.common.vec_env import VecEnv

    import twin.envs  # noqa: F401  (registers AeroTwin-v0)

    class AeroSB3VecEnv(VecEnv):
        def __init__(self):
            self.venv = gym.make_vec("AeroTwin-v0", num_envs=num_envs, vectorization_mode="vector_entry_point",
                                     autoreset_mode="SameStep", **options)
            super().__init__(num_envs, self.venv.single_observation_space, self.venv.single_action_space)
            self._seed = seed
            self._actions = None

        def reset(self):
            obs, _ = self.venv.reset(seed=self._seed)
            self._seed = None
            return obs.astype(np.float32)

        def step_async(self, actions):
            self._actions = actions

        def step_wait(self):
            obs, reward, terminated, truncated, info = self.venv.step(self._actions)
            done = terminated | truncated
            if log_cost:
                reward = -np.log1p(-reward)
            infos = [{} for _ in range(self.num_envs)]
            if done.any():
                final = info["final_obs"]
                for i in np.flatnonzero(done):
                    infos[i]["terminal_observation"] = final[i].astype(np.float32)
                    infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
            return obs.astype(np.float32), reward.astype(np.float32), done, infos

        def close(self):
            self.venv.close()

        def get_attr(self, attr_name, indices=None):
            return [getattr(self.venv, attr_name)] * len(self._get_indices(indices))

        def set_attr(self, attr_name, value, indices=None):
            setattr(self.venv, attr_name, value)

        def env_method(self, method_name, *args, indices=None, **kwargs):
            return [getattr(self.venv, method_name)(*args, **kwargs)] * len(self._get_indices(indices))

        def env_is_wrapped(self, wrapper_class, indices=None):
            return [False] * len(self._get_indices(indices))

        def seed(self, seed=None):
            self._seed = seed
            return [seed] * self.num_envs

    return AeroSB3VecEnv()


def train(args) -> dict:
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    from ppo_policy import CONTROL_RATE_HZ
    from twin.core import params as paramsets
    from twin.sim import scenarios

    torch.set_num_threads(1)
    case1 = scenarios.load("case1")
    options = dict(scenario=args.train_scenario, plant="mujoco", control_rate_hz=CONTROL_RATE_HZ,
                   episode_s=args.episode_s, params=case1.params,
                   disturbance=dataclasses.asdict(case1.disturbance) if args.train_disturbance else "none",
                   reference_range_deg=(12.0, 50.0), omega_range_rad_s=(0.2, 1.2))
    env = VecNormalize(VecMonitor(sb3_vec_env(args.envs, args.seed, args.log_cost, **options)), norm_obs=True,
                       norm_reward=True, clip_obs=10.0, gamma=GAMMA)
    model = PPO("MlpPolicy", env, n_steps=args.n_steps, batch_size=1024, n_epochs=10, learning_rate=args.lr,
                gamma=GAMMA, gae_lambda=0.95, ent_coef=0.0, clip_range=0.2, seed=args.seed, device="cpu",
                policy_kwargs=dict(net_arch=dict(pi=[], vf=[64, 64]), log_std_init=args.log_std), verbose=0)
    # The paper's set holds the beam level only with 19 of its 24 V on the front rotor (m g l_cm against
    # Kpp): a policy starting at 0 V sits on the pitch stop, where small actions change nothing. The
    # linear policy's bias starts at the hover voltages of the controllers' belief (the paper's set),
    # K^-1 (m g l_cm, 0) / V_max; PPO learns the rest (every gain, and the bias itself, from there).
    belief = paramsets.load(case1.controller_params)
    hover = np.linalg.solve(belief.K, [belief.m * belief.g * belief.l_cm, 0.0]) / belief.v_max
    with torch.no_grad():
        model.policy.action_net.bias.copy_(torch.as_tensor(hover, dtype=torch.float32))
    deadline = time.monotonic() + 60.0 * args.minutes

    class Clock(BaseCallback):
        """Stop at the wall-clock deadline; print progress once per rollout."""

        def _on_step(self) -> bool:
            return time.monotonic() < deadline

        def _on_rollout_end(self) -> None:
            ep = [e["r"] for e in self.model.ep_info_buffer] if self.model.ep_info_buffer else []
            print(f"train_ppo: {self.num_timesteps} steps, {time.monotonic() - start:.0f} s"
                  + (f", mean episode reward {np.mean(ep):.4g}" if ep else ""), flush=True)

    start = time.monotonic()
    model.learn(total_timesteps=args.timesteps, callback=Clock())
    wall = time.monotonic() - start
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    model.save(out / "policy.zip")
    rms = env.obs_rms
    np.savez(out / "normalization.npz", mean=rms.mean, var=rms.var, clip=env.clip_obs, epsilon=env.epsilon)
    env.close()
    return {"timesteps": int(model.num_timesteps), "wall_s": wall, "envs": args.envs, "options": options,
            "n_steps": args.n_steps, "torch_threads": torch.get_num_threads(), "torch": torch.__version__,
            "seed": args.seed, "log_cost": args.log_cost, "lr": args.lr, "log_std_init": args.log_std,
            "initial_bias": hover.tolist(), "train_disturbance": args.train_disturbance, "policy_net": "linear (pi=[]), value [64, 64]"}


def compare(args) -> dict:
    from twin.core.summary import write_summary
    from twin.present.plots import comparison_figures
    from twin.present.report import error_table
    from twin.sim import scenarios
    from twin.sim.experiment import run_scenario

    from ppo_policy import SavedPolicy

    out = Path(args.out)
    sc = scenarios.load("case1")
    policy = SavedPolicy(out)
    results = {}
    for name in ("learning", "pid", "lqr", "policy"):
        t0 = time.monotonic()
        results[name] = run_scenario(sc, name, "mujoco", duration=args.compare_s,
                                     policy=policy if name == "policy" else None)
        print(f"train_ppo: compared {name} ({time.monotonic() - t0:.1f} s)", flush=True)
    summaries = {n: r.summary for n, r in results.items()}
    write_summary(summaries, out / "summary_runs.json")
    comparison_figures({n: r.recording for n, r in results.items()}, out, "case1 (mujoco), PPO vs the paper's")
    table = error_table({sc.name: summaries})
    (out / "table.md").write_text(table + "\n")
    print(table)
    return summaries


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--timesteps", type=int, default=2_000_000, help="PPO steps at most (default: %(default)s)")
    p.add_argument("--minutes", type=float, default=9.0, help="wall-clock limit of training (default: %(default)s)")
    p.add_argument("--envs", type=int, default=32, help="twins in the vector environment (default: %(default)s)")
    p.add_argument("--n-steps", type=int, default=128, help="PPO rollout length per twin (default: %(default)s)")
    p.add_argument("--train-scenario", default="random", choices=("random", "case1"),
                   help="what to train on: random sines (up to 12 deg pitch, 50 deg yaw, 0.2-1.2 rad/s, a new one "
                        "each episode) or Case I's own references; either way with Case I's disturbance and "
                        "parameters (default: %(default)s)")
    p.add_argument("--episode-s", type=float, default=8.0, help="training episode, s (default: %(default)s)")
    p.add_argument("--train-disturbance", action="store_true",
                   help="train with Case I's disturbance too (the comparison always has it); in 9 minutes this did "
                        "not leave the hover voltages (docs/gym.md)")
    p.add_argument("--lr", type=float, default=1e-3, help="PPO learning rate (default: %(default)s)")
    p.add_argument("--log-std", type=float, default=-1.5,
                   help="initial log standard deviation of the exploration noise, in action units (default: %(default)s)")
    p.add_argument("--no-log-cost", dest="log_cost", action="store_false",
                   help="train on the environment's reward as it is, not on -log(1 + cost)")
    p.add_argument("--compare-s", type=float, default=60.0, help="length of the comparison runs, s (default: 60)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="out/ppo", help="output directory (default: %(default)s)")
    p.add_argument("--compare-only", action="store_true", help="skip training; compare the policy saved in --out")
    args = p.parse_args(argv)
    os.environ.setdefault("MPLBACKEND", "Agg")
    out = Path(args.out)
    training = None
    if not args.compare_only:
        training = train(args)
        (out / "training.json").write_text(json.dumps(training, indent=2) + "\n")
        print(f"train_ppo: trained {training['timesteps']} steps in {training['wall_s']:.0f} s; saved {out / 'policy.zip'}")
    elif (out / "training.json").exists():
        training = json.loads((out / "training.json").read_text())
    runs = compare(args)
    doc = {"training": training, "comparison": {n: {k: s.get(k) for k in ("rms_error_deg", "max_abs_error_deg",
                                                                          "max_abs_voltage", "saturation_fraction")}
                                                for n, s in runs.items()}}
    (out / "summary.json").write_text(json.dumps(doc, indent=2) + "\n")
    print(f"train_ppo: wrote {out / 'summary.json'}, {out / 'table.md'} and the figures in {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
