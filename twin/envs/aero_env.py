"""``AeroTwin-v0``: the AERO as a Gymnasium environment, on the twin or, with ``connect``, on a vehicle.

One step holds the action for one control period (``control_rate_hz``, 100 Hz by default; the
physics stays at 1 kHz, so a step is ``1000 / control_rate_hz`` physics steps with the same volts).

Observation
    :class:`controllers.observation.Observer`'s vector (float64, SI): measured angles and rates, the
    reference and its two derivatives, the errors of angle and rate and the error's integral; the
    true state only with ``observe_true_state=True``. The same code builds the observation of the
    policy controller (:mod:`controllers.policy`) in ``run`` and ``fly``.
Action
    The two voltages normalized to [-1, 1], as on the MAVLink link (``controls[0..1] = V / V_max``):
    ``volts = clip(action, -1, 1) * V_max``, ``V_max`` the nominal parameter set's (24 V for the
    paper's) or, with ``connect``, the vehicle's ``VOLT_MAX``.
Reward
    :func:`twin.envs.reward.tracking_reward` (docs/gym.md has the formula).
Episode
    Ends by truncation after ``episode_s`` (the scenario's duration by default); never terminates:
    the AERO has no terminal state (its pitch stops are part of the model).
info
    ``t`` (s), ``state`` (true theta, psi, theta_dot, psi_dot; NaN on the stand), ``volts`` (applied
    over the step, V), ``volts_cmd`` (commanded), ``saturated`` (per rotor: the action was at or beyond
    +-1), and at reset ``params`` (the episode's drawn parameter values) and ``config`` (what ran).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from controllers.observation import Observer
from controllers.observation import names as observation_names
from twin.core.errors import UserError
from twin.envs.episodes import draw_episode
from twin.envs.options import PHYSICS_DT, make_config
from twin.envs.references import ReferenceBank
from twin.envs.reward import tracking_reward
from twin.plants.plant_registry import make_plant
from twin.present.scene import SceneRenderer

NAN4 = np.full(4, np.nan)


def spaces(true_state: bool):
    """``(observation_space, action_space)`` of one environment."""
    n = len(observation_names(true_state))
    obs = gym.spaces.Box(-np.inf, np.inf, shape=(n,), dtype=np.float64)
    act = gym.spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
    return obs, act


def clip_action(action, n: int) -> tuple[np.ndarray, np.ndarray]:
    """``(clipped, saturated)`` of ``n`` actions: shape (n, 2) each; refuses a non-finite action."""
    a = np.asarray(action, dtype=float).reshape(n, 2)
    if not np.all(np.isfinite(a)):
        raise ValueError(f"AeroTwin-v0 received a non-finite action {a.tolist()}")
    return np.clip(a, -1.0, 1.0), np.abs(a) >= 1.0


class AeroEnv(gym.Env):
    """The AERO, one helicopter; options as :func:`twin.envs.options.make_config` (docs/gym.md).

    Parameters
    ----------
    render_mode : {None, 'rgb_array'}
        ``rgb_array``: :meth:`render` returns the offscreen render (:class:`twin.present.scene.SceneRenderer`,
        the tracking camera, a ghost at the reference).
    **options
        The environment's options.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(self, render_mode: str | None = None, **options):
        if render_mode not in (None, "rgb_array"):
            raise UserError(f"AeroTwin-v0 option 'render_mode': must be None or 'rgb_array', got {render_mode!r}.")
        self.render_mode = render_mode
        self.cfg = cfg = make_config(**options)
        self.observation_space, self.action_space = spaces(cfg.observe_true_state)
        self.observer = Observer(cfg.control_period, 1, cfg.observe_true_state, cfg.integral_limit)
        self.dt = cfg.control_period
        self.plant = None
        self._plant_params = None
        self._renderer = None
        self._k = 0
        if cfg.connect is not None:
            from twin.envs.vehicle_plant import VehiclePlant  # the MAVLink client (pymavlink): only with connect=URL
            self.plant = VehiclePlant(cfg)
            self.dt = self.plant.control_period
            self.v_max = self.plant.v_max
        else:
            self.v_max = cfg.params.v_max
        self.episode_params = cfg.params
        self.reference = None
        self._m = None

    # -- the plant of an episode --------------------------------------------------------------------
    def _sim_plant(self, p):
        """A simulated plant with the episode's parameters (the last one again if they did not change)."""
        if self.plant is not None and self._plant_params == p:
            return self.plant
        if self.plant is not None:
            self.plant.close()
        cfg = self.cfg
        self.plant = make_plant(cfg.plant, p, control_period=cfg.control_period, physics_dt=PHYSICS_DT,
                                disturbance=cfg.disturbance, realism=cfg.realism, changes=cfg.added_disturbances)
        self.plant.report_accel = False          # no observation reads it; on MuJoCo it costs a forward pass
        self._plant_params = p
        return self.plant

    def _observe(self, m, t: float):
        ref = self._bank.at(t)
        state = m.state if self.cfg.observe_true_state else None
        obs = self.observer.observe(m.angles[None], m.rates[None], ref, None if state is None else state[None])
        return obs[0], ref

    def _info(self, m, t, volts_cmd, saturated) -> dict:
        return {"t": t, "state": m.state.copy() if m.state is not None else NAN4.copy(),
                "volts": m.volts.copy() if m.volts is not None else np.clip(volts_cmd, -self.v_max, self.v_max),
                "volts_cmd": volts_cmd, "saturated": saturated}

    # -- the Gymnasium interface --------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        cfg = self.cfg
        p, self.reference = draw_episode(cfg, self.np_random)
        plant = self._sim_plant(p) if cfg.connect is None else self.plant
        self.episode_params = p
        self._bank = ReferenceBank([self.reference])
        self.observer.reset()
        self._k = 0
        m = plant.reset(cfg.initial_state)
        self._m = m
        obs, _ = self._observe(m, 0.0)
        info = self._info(m, 0.0, np.zeros(2), np.zeros(2, dtype=bool))
        info["params"] = p.values()
        info["config"] = cfg.meta()
        if cfg.connect is not None:
            info["vehicle"] = {"mode": self.plant.mode, "simulated": self.plant.simulated,
                               "rest_wait_s": self.plant.rest_wait_s}
        return obs, info

    def step(self, action):
        if self._m is None:
            raise RuntimeError("AeroTwin-v0: step() before reset()")
        a, sat = clip_action(action, 1)
        volts = a[0] * self.v_max
        m = self.plant.step(volts)
        self._k += 1
        t = self._k * self.dt
        obs, ref = self._observe(m, t)
        err = ref[0] - m.angles[None]
        reward = float(tracking_reward(err, a, self.cfg.weights)[0])
        self._m = m
        truncated = self._k >= self.cfg.episode_steps
        return obs, reward, False, truncated, self._info(m, t, volts, sat[0])

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        if self._renderer is None:
            self._renderer = SceneRenderer(self.episode_params, size=self.cfg.render_size, ghost=True)
        m = self._m
        theta, psi = (m.angles if m is not None else np.zeros(2)).tolist()
        r = self._bank.at(self._k * self.dt)[0][0] if m is not None else np.zeros(2)
        return self._renderer.render(theta, psi, (float(r[0]), float(r[1]))).copy()

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        if self.plant is not None:
            self.plant.close()
            self.plant = None
            self._plant_params = None
        super().close()
