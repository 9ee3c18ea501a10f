"""The controller's parameters, as a table the parameter protocol serves (``fly``'s own component).

For the learning controller (names at most 16 characters; ``P`` pitch, ``Y`` yaw):

======================  ===================================================  ===============
name                    meaning                                              range
======================  ===================================================  ===============
K_P1 K_P2 K_Y1 K_Y2     the gains in force now, k1 (1/s^2) and k2 (1/s)      [0, 1e5]
DHAT_P DHAT_Y           the disturbance estimates in force now, rad/s^2      [-1e3, 1e3]
KDES_P1 ... KDES_Y2     desired gains k1des (1/s^2), k2des (1/s), Eq. (13)   [1e-6, 1e5]
ALPHA_P1 ALPHA_P2       learning rates of k1 and k2, Eq. (15)                [0, 1e4]
ALPHA_PD                learning rate of d_hat, Eq. (16)                     [0, 1e4]
ALPHA_Y1 ALPHA_Y2 ...   the same for yaw
======================  ===================================================  ===============

A change takes effect at the controller's next update (the table is served between control steps,
in the loop's thread). Setting a gain or an estimate changes the learned state itself; setting a
desired gain or a learning rate changes the law from then on (the Eq. (24) margin recorded at the
start was that of the configuration then).

A controller other than the learning one can offer its own table by a ``tunables()`` method
returning ``{name: (value, lo, hi, doc)}`` and a ``tune(name, value)`` method; without them it
serves none.
"""

from __future__ import annotations

import dataclasses

from twin.io.mavlink.param_protocol import Param, ParamTable

_AXES = (("P", "pitch", 0), ("Y", "yaw", 1))


def controller_table(controller) -> ParamTable:
    """The :class:`ParamTable` of ``controller`` (see the module docstring)."""
    if hasattr(controller, "tunables") and hasattr(controller, "tune"):
        params = []
        for name, (value, lo, hi, doc) in controller.tunables().items():
            params.append(Param(name, lo, hi, doc, _getter(controller, name),
                                lambda v, n=name: controller.tune(n, v)))
        return ParamTable(params)
    if getattr(controller, "name", "") == "learning" and hasattr(controller, "config"):
        return ParamTable(_learning_params(controller))
    return ParamTable([])


def _getter(controller, name):
    return lambda: float(controller.tunables()[name][0])


def _learning_params(ctl) -> list[Param]:
    # The learning controller exposes its configuration (``config``, ``set_config`` for a live
    # change), its gains (``gains()``) and a setter of the learned state (``set_learned``).
    def state_setter(attr, i):
        axis = ("pitch", "yaw")[i]
        return lambda v: ctl.set_learned(attr, axis, v)

    def gain(key):
        return lambda: ctl.gains()[key]

    def config_getter(axis, field):
        return lambda: float(getattr(getattr(ctl.config, axis), field))

    def config_setter(axis, field):
        def s(v):
            ax = dataclasses.replace(getattr(ctl.config, axis), **{field: float(v)})
            ctl.set_config(dataclasses.replace(ctl.config, **{axis: ax}))
        return s

    out = []
    for tag, axis, i in _AXES:
        low = tag.lower()
        out += [
            Param(f"K_{tag}1", 0.0, 1e5, f"{axis} gain k1 in force, 1/s^2", gain(f"k_{low}1"), state_setter("k1", i)),
            Param(f"K_{tag}2", 0.0, 1e5, f"{axis} gain k2 in force, 1/s", gain(f"k_{low}2"), state_setter("k2", i)),
            Param(f"DHAT_{tag}", -1e3, 1e3, f"{axis} disturbance estimate in force, rad/s^2", gain(f"dhat_{low}"),
                  state_setter("d_hat", i)),
        ]
        for field, name, unit in (("k1_des", f"KDES_{tag}1", "1/s^2"), ("k2_des", f"KDES_{tag}2", "1/s")):
            out.append(Param(name, 1e-6, 1e5, f"{axis} desired gain {field}, {unit}",
                             config_getter(axis, field), config_setter(axis, field)))
        for field, name in (("alpha_1", f"ALPHA_{tag}1"), ("alpha_2", f"ALPHA_{tag}2"), ("alpha_d", f"ALPHA_{tag}D")):
            out.append(Param(name, 0.0, 1e4, f"{axis} learning rate {field}", config_getter(axis, field),
                             config_setter(axis, field)))
    return out
