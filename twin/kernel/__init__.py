"""The compiled closed loop: :func:`twin.loop.run_loop`'s steps in C, for the runs it can reproduce.

``closed_loop.c`` is the loop (reference, controller, plant step, row) against MuJoCo's C API;
:mod:`twin.kernel.build` compiles and loads it; :mod:`twin.kernel.loop` decides which runs it takes
and keeps the Python objects in step with it. ``python -m twin.kernel build`` builds it ahead of
use (``scripts/setup`` does).
"""

from twin.kernel.build import KernelUnavailable, build, load  # noqa: F401
from twin.kernel.loop import ENGINES, CompiledLoop, why_not  # noqa: F401
