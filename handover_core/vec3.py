"""3-vectors as plain float sequences, for the per-tick geometry where numpy's call
overhead (~4-30 us per `np.cross` or `np.linalg.norm` on a 3-vector) would dominate."""

from __future__ import annotations

import math
from collections.abc import Sequence

Vec3 = tuple[float, float, float]


def norm3(v: Sequence[float]) -> float:
    """|v|: the square root of the dot product."""
    return math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])


def cross3(a: Sequence[float], b: Sequence[float]) -> Vec3:
    """a x b."""
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def add3(a: Sequence[float], b: Sequence[float]) -> Vec3:
    """a + b."""
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


def dot3(a: Sequence[float], b: Sequence[float]) -> float:
    """a . b."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
