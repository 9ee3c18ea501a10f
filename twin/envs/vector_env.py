"""``AeroTwin-v0`` as a vector environment on the batch engine: ``n`` twins stepped in one call.

``gymnasium.make_vec("AeroTwin-v0", num_envs=n, vectorization_mode="vector_entry_point", **options)``
builds :class:`AeroVectorEnv`: one batch plant (:func:`twin.plants.batch_plants.make_batch_plant`) whose rollout
``i`` is sub-environment ``i``, one :class:`~controllers.observation.Observer` and one
:class:`~twin.envs.references.ReferenceBank` for all of them, so a step is a handful of numpy calls
on ``(n, .)`` arrays and one ``step`` of the batch.

Each sub-environment equals the single environment (:class:`twin.envs.aero_env.AeroEnv`) with the
same seed and actions: ``reset(seed=s)`` seeds sub-environment ``i`` with ``s + i`` (as Gymnasium's
SyncVectorEnv does), each draws its episodes (parameters with ``vary``, references) from its own
generator with :func:`twin.envs.episodes.draw_episode`, and the batch engine's rollouts equal single
runs (tests/test_envs.py checks 1e-9). A rotor-fidelity set (``params='real-aero'``, the stand twin) runs
on the MuJoCo batch plant as on the single environment's plant, each sub-environment bit for bit the
single environment (tests/test_rotor_batch.py); the analytic batch plant takes paper-fidelity sets only.

Autoreset: Gymnasium's default, ``AutoresetMode.NEXT_STEP`` (Gymnasium 1.x): the step after a
sub-environment's episode ended resets it and returns its first observation with reward 0 and
``terminated = truncated = False``. ``SAME_STEP`` is offered too (``autoreset_mode="SameStep"``:
the final observation and info go to ``info["final_obs"]``, ``info["final_info"]``). Every episode has
the same length and none terminates early, so the sub-environments end, and reset, together: the
batch plant is reset as a whole (its public ``reset``), rebuilt only when ``vary`` drew new
parameters. Sensor noise (``realistic_sensors`` with a noise level) is one stream shared by the
rollouts (the batch engine's), seeded by ``sensor_seed``, as in a single environment.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from controllers.observation import Observer
from twin.core.errors import UserError
from twin.envs.aero_env import clip_action, spaces
from twin.envs.episodes import draw_episode
from twin.envs.options import PHYSICS_DT, make_config
from twin.envs.references import ReferenceBank
from twin.envs.reward import tracking_reward
from twin.plants.batch_plants import batch_refusal, make_batch_plant

_INFO_KEYS = ("t", "state", "volts", "volts_cmd", "saturated")


class AeroVectorEnv(VectorEnv):
    """``num_envs`` AERO twins on the batch engine; options as the single environment's.

    Parameters
    ----------
    num_envs : int
    autoreset_mode : str or AutoresetMode
        ``NextStep`` (default, Gymnasium's) or ``SameStep``.
    threads : int
        Threads of the MuJoCo batch (1: the calling thread alone).
    **options
        As :func:`twin.envs.options.make_config`; ``connect`` is refused (one stand, one environment).
    """

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, autoreset_mode=AutoresetMode.NEXT_STEP, threads: int = 1,
                 render_mode=None, **options):
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise UserError(f"AeroTwin-v0 option 'num_envs': must be a positive integer, got {num_envs!r}.")
        if options.get("connect") is not None:
            raise UserError("AeroTwin-v0 option 'connect': a vector environment runs twins; a vehicle is one "
                            "environment (gymnasium.make).")
        if render_mode is not None:
            raise UserError("AeroTwin-v0 option 'render_mode': the vector environment does not render; render a "
                            "single environment.")
        try:
            mode = autoreset_mode if isinstance(autoreset_mode, AutoresetMode) else AutoresetMode(autoreset_mode)
        except ValueError:
            mode = None
        if mode not in (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP):
            raise UserError(f"AeroTwin-v0 option 'autoreset_mode': must be NextStep or SameStep, got "
                            f"{autoreset_mode!r}.")
        self.cfg = cfg = make_config(**options)
        if cfg.added_disturbances:
            raise UserError("AeroTwin-v0 option 'added_disturbances': the vector environment runs on the batch "
                            "engine, which does not model a payload or added friction; make single environments "
                            "of it (gymnasium.make).")
        reason = batch_refusal([cfg.params], cfg.plant)
        if reason is not None:       # the batch plant is built at reset; every option is checked here
            raise UserError(f"AeroTwin-v0 option 'params': the vector environment runs on the batch engine, and "
                            f"{reason}; use plant='mujoco' or make single environments of it (gymnasium.make).")
        self.num_envs = n = int(num_envs)
        self.threads = int(threads)
        self.metadata = {**self.metadata, "autoreset_mode": mode}
        self.autoreset_mode = mode
        self.render_mode = None
        self.single_observation_space, self.single_action_space = spaces(cfg.observe_true_state)
        self.observation_space = batch_space(self.single_observation_space, n)
        self.action_space = batch_space(self.single_action_space, n)
        self.observer = Observer(cfg.control_period, n, cfg.observe_true_state, cfg.integral_limit)
        self.dt = cfg.control_period
        self.v_max = cfg.params.v_max
        self._rngs = [None] * n
        self.plant = None
        self._plant_params = None
        self._k = 0
        self._m = None
        self._autoreset = False

    # -- episodes -----------------------------------------------------------------------------------
    def _new_episodes(self):
        """Draw every sub-environment's episode and reset the batch plant (rebuilt if parameters changed)."""
        cfg = self.cfg
        drawn = [draw_episode(cfg, rng) for rng in self._rngs]
        sets = [p for p, _ in drawn]
        if self.plant is None or sets != self._plant_params:
            if self.plant is not None:
                self.plant.close()
            self.plant = make_batch_plant(cfg.plant, sets, control_period=cfg.control_period, physics_dt=PHYSICS_DT,
                                          disturbance=cfg.disturbance, realism=cfg.realism, threads=self.threads)
            self._plant_params = sets
        self.episode_params = sets
        self._bank = ReferenceBank([ref for _, ref in drawn])
        self.observer.reset()
        self._k = 0
        m = self.plant.reset(cfg.initial_state)
        self._m = m
        obs = self._observe(m, 0.0)[0]
        z = np.zeros((self.num_envs, 2))
        info = self._info(m, 0.0, z, np.zeros((self.num_envs, 2), dtype=bool))
        info["params"] = np.array([[v for v in p.values().values()] for p in sets])
        info["_params"] = np.ones(self.num_envs, dtype=bool)
        return obs, info

    def _observe(self, m, t: float):
        ref = self._bank.at(t)
        state = m.state if self.cfg.observe_true_state else None
        return self.observer.observe(m.angles, m.rates, ref, state), ref

    def _info(self, m, t, volts_cmd, saturated) -> dict:
        n = self.num_envs
        info = {"t": np.full(n, t), "state": m.state.copy(), "volts": m.volts.copy(), "volts_cmd": volts_cmd,
                "saturated": saturated}
        for k in _INFO_KEYS:
            info["_" + k] = np.ones(n, dtype=bool)
        return info

    # -- the Gymnasium interface --------------------------------------------------------------------
    def reset(self, *, seed=None, options=None):
        """Reset every sub-environment; ``seed`` (int) seeds sub-environment ``i`` with ``seed + i``, or a list
        gives each its own."""
        if options and options.get("reset_mask") is not None and not np.all(options["reset_mask"]):
            raise UserError("AeroTwin-v0: the vector environment resets all its sub-environments together "
                            "(they end together); a partial reset_mask is not supported.")
        if seed is None:
            seeds = [None] * self.num_envs
        elif isinstance(seed, (int, np.integer)):
            seeds = [int(seed) + i for i in range(self.num_envs)]
        else:
            seeds = list(seed)
            if len(seeds) != self.num_envs:
                raise UserError(f"AeroTwin-v0: reset got {len(seeds)} seeds for {self.num_envs} environments.")
        for i, s in enumerate(seeds):
            if s is not None or self._rngs[i] is None:
                self._rngs[i], _ = gym.utils.seeding.np_random(s)
        self._autoreset = False
        return self._new_episodes()

    def step(self, actions):
        if self._m is None:
            raise RuntimeError("AeroTwin-v0: step() before reset()")
        n = self.num_envs
        if self._autoreset:             # NEXT_STEP: this call resets the sub-environments that ended
            self._autoreset = False
            obs, info = self._new_episodes()
            return obs, np.zeros(n), np.zeros(n, dtype=bool), np.zeros(n, dtype=bool), info
        a, sat = clip_action(actions, n)
        volts = a * self.v_max
        m = self.plant.step(volts)
        if np.any(self.plant.failed):
            bad = np.flatnonzero(self.plant.failed).tolist()
            raise RuntimeError(f"AeroTwin-v0: sub-environment(s) {bad[:10]} diverged at t = {self._k * self.dt:g} s")
        self._k += 1
        t = self._k * self.dt
        obs, ref = self._observe(m, t)
        reward = tracking_reward(ref[0] - m.angles, a, self.cfg.weights)
        self._m = m
        ended = self._k >= self.cfg.episode_steps
        truncated = np.full(n, ended)
        terminated = np.zeros(n, dtype=bool)
        info = self._info(m, t, volts, sat)
        if ended:
            if self.autoreset_mode == AutoresetMode.NEXT_STEP:
                self._autoreset = True
            else:                       # SAME_STEP: reset now, the final step goes into info
                final_obs, final_info = obs, info
                obs, info = self._new_episodes()
                info["final_obs"] = final_obs
                info["_final_obs"] = np.ones(n, dtype=bool)
                info["final_info"] = final_info
                info["_final_info"] = np.ones(n, dtype=bool)
        return obs, reward, terminated, truncated, info

    def close_extras(self, **kwargs):
        if self.plant is not None:
            self.plant.close()
            self.plant = None
