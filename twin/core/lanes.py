"""Per-axis arithmetic for one rollout or many, so each law is written once.

Every law of the project (the model's equations, the learning law, PID, LQR, the thesis' laws, the
sensors) is written once, on per-axis quantities: ``th``, ``thd`` for pitch, the pitch and yaw halves
of a gain, and so on. What those quantities *are* is the lane:

* :data:`FLOATS`: one rollout, each quantity a Python float. The closed loop advances one rollout
  at a time, where numpy's per-call overhead on 2-vectors would cost several times the arithmetic.
* :data:`ARRAYS`: many rollouts (the batch engine), each quantity an ndarray of shape ``(n,)``.

Both lanes perform the same IEEE-double operations in the same order: the only difference is the
library that evaluates ``sin`` and ``cos`` (the C library's for floats, as the compiled loop uses;
numpy's for arrays, which on the machines measured gives the same bits), which is why single runs and
the compiled loop agree bit for bit and a batch agrees with them. Powers with a non-integer exponent
are the exception that numpy's vectorized code (SVML on AVX-512) and the C library's ``pow`` round
differently in about one case in twenty: a law that takes them for a batch as well as for one rollout
(the thesis' finite-time laws) writes ``lane.pow(x, p)``, which both lanes evaluate with numpy's array
power (on a one-element array for floats, about 1.5 us a call), so the two lanes give the same bits.
"""

from __future__ import annotations

import math

import numpy as np

_F64 = np.dtype(np.float64)
_array = np.array


class _Floats:
    """One rollout: pairs become two Python floats."""

    name = "floats"
    sin = staticmethod(math.sin)
    cos = staticmethod(math.cos)

    @staticmethod
    def split(a) -> list:
        """The components of an array of shape ``(k,)`` as ``k`` floats."""
        if type(a) is np.ndarray and a.dtype is _F64:    # the per-step case first: a dozen a step
            return a.tolist()
        try:
            return a.tolist() if a.dtype == np.float64 else a.astype(float).tolist()
        except AttributeError:      # a tuple or list
            return [float(v) for v in a]

    @staticmethod
    def join(*parts) -> np.ndarray:
        """Floats back into one array of shape ``(len(parts),)``."""
        return _array(parts, float)     # positional: the keyword costs a fifth of the call

    @staticmethod
    def clip(x, lo, hi):
        """``x`` limited to ``[lo, hi]`` (NaN stays NaN)."""
        return min(max(x, lo), hi)

    sqrt = staticmethod(math.sqrt)

    @staticmethod
    def pow(x, p):
        """``x ** p`` as numpy's array power gives it (:data:`ARRAYS`' ``pow``, module docstring), a float."""
        return float((_array((x,), _F64) ** p)[0])

    @staticmethod
    def sign(x):
        """-1.0, 0.0 or 1.0 as ``numpy.sign`` (NaN stays NaN, -0.0 gives 0.0)."""
        return 1.0 if x > 0 else -1.0 if x < 0 else 0.0 if x == 0 else x

    @staticmethod
    def where(cond, a, b):
        """``a`` where ``cond`` holds, else ``b`` (both already evaluated, as ``numpy.where``)."""
        return a if cond else b


class _Arrays:
    """Many rollouts: pairs become two arrays of shape ``(n,)`` (or scalars shared by all)."""

    name = "arrays"
    sin = staticmethod(np.sin)
    cos = staticmethod(np.cos)

    @staticmethod
    def split(a) -> list:
        """The last-axis components of an array of shape ``(..., k)``."""
        a = np.asarray(a, dtype=float)
        return [a[..., i] for i in range(a.shape[-1])]

    @staticmethod
    def join(*parts) -> np.ndarray:
        """Components (broadcast against each other) stacked on a new last axis."""
        return np.stack(np.broadcast_arrays(*parts), axis=-1)

    @staticmethod
    def clip(x, lo, hi):
        """``x`` limited to ``[lo, hi]`` elementwise (NaN stays NaN)."""
        return np.minimum(np.maximum(x, lo), hi)

    sqrt = staticmethod(np.sqrt)
    sign = staticmethod(np.sign)

    @staticmethod
    def pow(x, p):
        """``x ** p`` elementwise (numpy's array power)."""
        return np.asarray(x, dtype=float) ** p
    where = staticmethod(np.where)


#: The lane of one rollout.
FLOATS = _Floats()
#: The lane of a batch of rollouts.
ARRAYS = _Arrays()


def lane_of(*arrays):
    """:data:`FLOATS` when every argument is one rollout's 1-d array (or None), else :data:`ARRAYS`."""
    for a in arrays:
        if a is not None and (a.ndim if type(a) is np.ndarray else np.ndim(a)) != 1:
            return ARRAYS
    return FLOATS
