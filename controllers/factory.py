"""Choosing a controller by name: the one place a word (CLI, scenario) becomes a Controller."""

from __future__ import annotations

from controllers.learning import LearningConfig, LearningController
from controllers.lqr import LqrConfig, LqrController
from controllers.pid import PidConfig, PidController
from twin.core.errors import UserError
from twin.core.params import ParamSet

NAMES = ("learning", "pid", "lqr")


def make_controller(name: str, belief: ParamSet, control_period: float,
                    learning: LearningConfig | None = None, pid: PidConfig | None = None,
                    lqr: LqrConfig | None = None):
    """A controller of kind ``name`` designed on the ``belief`` model.

    Parameters
    ----------
    name : {'learning', 'pid', 'lqr'}
    belief : ParamSet
        The controller's model of the helicopter (never the plant's truth unless they coincide).
    control_period : float
        Seconds between updates.
    learning, pid, lqr : config, optional
        The configuration of the chosen kind (the others are ignored); defaults when None: the
        paper's simulation values, pole placement at 3 rad/s, Quanser's LQR weights.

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
    raise UserError(f"unknown controller '{name}' (choose from {', '.join(NAMES)}).")
