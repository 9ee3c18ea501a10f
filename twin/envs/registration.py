"""Registering ``AeroTwin-v0`` with Gymnasium (done by ``import twin.envs``)."""

from __future__ import annotations

ENV_ID = "AeroTwin-v0"


def register_envs() -> None:
    """Register ``AeroTwin-v0`` (single: :class:`twin.envs.aero_env.AeroEnv`; vector:
    :class:`twin.envs.vector_env.AeroVectorEnv`) unless it already is.

    Also the package's ``gymnasium.envs`` entry point (pyproject.toml), for a Gymnasium that loads
    plugins; Gymnasium 1.4 does not, so ``import twin.envs`` (or ``gymnasium.make("twin.envs:AeroTwin-v0")``,
    which imports it) is what registers.
    """
    import gymnasium as gym
    if ENV_ID in gym.registry:
        return
    gym.register(id=ENV_ID, entry_point="twin.envs.aero_env:AeroEnv",
                 vector_entry_point="twin.envs.vector_env:AeroVectorEnv")
