"""The controllers aero-twin ships, one entry each (stand-in on branch issue12b).

This file exists on the branch only so that the scenario tables can be written against the registry's
interface; the lead's ``controllers/registry.py`` replaces it at merge. Interface: :data:`CONTROLLERS`
(name -> :class:`ControllerEntry` with ``name``, ``description``, ``config_type``, ``make``,
``kernel_code``), :data:`NAMES`, :func:`entry`, :func:`make_controller`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from twin.core.errors import UserError


@dataclass(frozen=True)
class ControllerEntry:
    """What the project needs to know about one controller (see the lead's registry)."""

    name: str
    description: str
    config_type: type
    make: Callable
    kernel_code: int | None = None


def _maker(cls_path: str):
    def make(belief, control_period, config=None, n=None):
        import importlib
        module, cls = cls_path.rsplit(".", 1)
        if n is not None:
            from twin.sim.batch import make_batch_controller
            return make_batch_controller(module.split(".")[-1], belief, control_period, n,
                                         **{module.split(".")[-1]: config})
        return getattr(importlib.import_module(module), cls)(belief, control_period, config)
    return make


def _entries() -> tuple[ControllerEntry, ...]:
    from controllers.learning import LearningConfig
    from controllers.lqr import LqrConfig
    from controllers.pid import PidConfig
    return (
        ControllerEntry("learning", "the paper's simple learning controller (Eqs. 3, 10, 13-16)", LearningConfig,
                        _maker("controllers.learning.LearningController"), kernel_code=0),
        ControllerEntry("pid", "Quanser-style PID by pole placement on the belief model", PidConfig,
                        _maker("controllers.pid.PidController"), kernel_code=1),
        ControllerEntry("lqr", "Quanser's LQR on the linearized belief model", LqrConfig,
                        _maker("controllers.lqr.LqrController"), kernel_code=2),
    )


CONTROLLERS: dict[str, ControllerEntry] = {e.name: e for e in _entries()}
NAMES: tuple[str, ...] = tuple(CONTROLLERS)


def entry(name: str) -> ControllerEntry:
    """The entry of controller ``name``; a UserError listing the names for an unknown one."""
    try:
        return CONTROLLERS[name]
    except KeyError:
        raise UserError(f"unknown controller '{name}' (choose from {', '.join(NAMES)}).") from None


def make_controller(name: str, belief, control_period: float, config=None, *, n: int | None = None):
    """Controller ``name`` designed on ``belief`` with ``config`` (its entry's defaults when None)."""
    e = entry(name)
    if config is not None and not isinstance(config, e.config_type):
        raise TypeError(f"controller '{name}' takes a {e.config_type.__name__}, not {type(config).__name__}")
    return e.make(belief, control_period, config, n=n)
