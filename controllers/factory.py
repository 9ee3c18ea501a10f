"""Choosing a controller by name: the one place a word (CLI, scenario) becomes a Controller."""

from __future__ import annotations

from controllers.learning import LearningConfig, LearningController
from controllers.lqr import LqrConfig, LqrController
from controllers.pid import PidConfig, PidController
from twin.core.errors import UserError
from twin.core.params import ParamSet

NAMES = ("learning", "pid", "lqr")
#: Every name :func:`make_controller` takes: the three laws, and a learned policy (``policy=`` names it).
ALL_NAMES = NAMES + ("policy",)


def make_controller(name: str, belief: ParamSet, control_period: float,
                    learning: LearningConfig | None = None, pid: PidConfig | None = None,
                    lqr: LqrConfig | None = None, policy=None, policy_rate_hz: float | None = None):
    """A controller of kind ``name`` designed on the ``belief`` model.

    Parameters
    ----------
    name : {'learning', 'pid', 'lqr', 'policy'}
    belief : ParamSet
        The controller's model of the helicopter (never the plant's truth unless they coincide).
    control_period : float
        Seconds between updates.
    learning, pid, lqr : config, optional
        The configuration of the chosen kind (the others are ignored); defaults when None: the
        paper's simulation values, pole placement at 3 rad/s, Quanser's LQR weights.
    policy : str or callable, optional
        For ``policy``: ``module:function`` or the callable itself (:class:`controllers.policy.PolicyController`).
    policy_rate_hz : float, optional
        For ``policy``: how often it is evaluated (default: its ``control_rate_hz``, else every period).

    Returns
    -------
    LearningController, PidController or LqrController
        Each with ``name``, ``reset()``, ``update()``, ``internals()`` and ``config_dict()``.

    Raises
    ------
    UserError
        For an unknown name or a bad configuration.
    """
    if name == "learning":
        return LearningController(belief, control_period, learning)
    if name == "pid":
        return PidController(belief, control_period, pid)
    if name == "lqr":
        return LqrController(belief, control_period, lqr)
    if name == "policy":
        if policy is None:
            raise UserError("the policy controller needs a policy: --policy MODULE:FUNCTION (e.g. --policy mymod:act).")
        from controllers.policy import PolicyController
        return PolicyController(policy, belief, control_period, policy_rate_hz=policy_rate_hz)
    raise UserError(f"unknown controller '{name}' (choose from {', '.join(ALL_NAMES)}).")
