"""Degrees at the edges, radians inside: the one place angles are converted."""

import math

import numpy as np

DEG_PER_RAD = 180.0 / math.pi


def deg(x):
    """Radians to degrees (scalar or array)."""
    return np.asarray(x) * DEG_PER_RAD if not isinstance(x, (int, float)) else x * DEG_PER_RAD


def rad(x):
    """Degrees to radians (scalar or array)."""
    return np.asarray(x) / DEG_PER_RAD if not isinstance(x, (int, float)) else x / DEG_PER_RAD
