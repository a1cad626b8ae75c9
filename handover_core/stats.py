"""Summaries of per-tick timings."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np


def p50_p99(values: Sequence[float] | np.ndarray) -> tuple[float, float]:
    """The median and the 99th percentile (numpy's linear interpolation); NaN, NaN for
    no values."""
    if len(values) == 0:
        return math.nan, math.nan
    p50, p99 = np.percentile(values, (50, 99))
    return float(p50), float(p99)
