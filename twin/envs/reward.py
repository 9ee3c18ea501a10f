"""The environments' reward: a quadratic tracking cost of the step just made.

``reward = -(w_theta * e_theta^2 + w_psi * e_psi^2 + w_effort * (a_p^2 + a_y^2))``

with ``e = r - measured angle`` at the end of the step (rad; the measured angle, because that is
what the stand has too, so the same reward is computed on the twin and on the stand) and ``a`` the
step's action, the voltages normalized to [-1, 1] (after clipping). Weights in 1/rad^2 and per unit
action squared; defaults :data:`DEFAULT_WEIGHTS` make a 10-degree error on one axis (0.030 per
step) cost as much as three full-scale actions on both rotors.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class RewardWeights:
    """Weights of the tracking cost.

    Attributes
    ----------
    pitch, yaw : float
        Per rad^2 of angle error.
    effort : float
        Per unit of normalized action squared (summed over the two rotors).
    """

    pitch: float = 1.0
    yaw: float = 1.0
    effort: float = 0.005


DEFAULT_WEIGHTS = RewardWeights()


def tracking_reward(err: np.ndarray, action: np.ndarray, w: RewardWeights) -> np.ndarray:
    """The reward of each helicopter, shape ``(n,)``, for errors ``err`` (n, 2), rad, and actions (n, 2)."""
    return -(w.pitch * err[:, 0] ** 2 + w.yaw * err[:, 1] ** 2 + w.effort * (action[:, 0] ** 2 + action[:, 1] ** 2))
