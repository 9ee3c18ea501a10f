"""Gymnasium front end: ``import twin.envs`` registers ``AeroTwin-v0`` (docs/gym.md)."""

from twin.envs.registration import register_envs

register_envs()
