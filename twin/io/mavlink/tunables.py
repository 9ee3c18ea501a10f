"""The controller's live parameters as a table the parameter protocol serves (``fly``'s own component).

A controller offers them by ``tunables()`` (``{name: (value, lo, hi, doc)}``, names at most 16
characters) and ``tune(name, value)``: the learning controller (its gains and estimates in force,
desired gains and learning rates per axis: :meth:`controllers.learning.LearningController.tunables`),
PID (its pole placement) and LQR (its weights). A change takes effect at the controller's next
update (the table is served between control steps, in the loop's thread). A controller without
them serves none.
"""

from __future__ import annotations

from twin.io.mavlink.param_protocol import Param, ParamTable


def controller_table(controller) -> ParamTable:
    """The :class:`ParamTable` of ``controller`` (see the module docstring)."""
    if not (hasattr(controller, "tunables") and hasattr(controller, "tune")):
        return ParamTable([])
    return ParamTable([Param(name, lo, hi, doc, _getter(controller, name), lambda v, n=name: controller.tune(n, v))
                       for name, (value, lo, hi, doc) in controller.tunables().items()])


def _getter(controller, name):
    return lambda: float(controller.tunables()[name][0])
