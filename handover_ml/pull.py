"""The pull: where a person starts taking the object, read from the wrist force alone.

The shared recordings end when the operator pressed a key, anywhere from ~0.1 s to
~0.9 s after the person's pull has risen (docs/notes/label-bound.md, `scripts/label_ceiling.py`).
The pull is what a detector reading only the wrist force can react to; its onset is the
first reading where the force has left its mean over `ref_readings` readings `lag_readings`
earlier by more than `level_n` for `hold_readings` consecutive readings. Measured against
a reference 1 s back, the slow drift of the wrist offset (median 2.8 N over a recording)
does not count, and a pull (≈ 10 N within 0.3 s) does.
"""

from __future__ import annotations

import numpy as np
from pydantic import Field

from handover_core.config import StrictModel


class PullOnsetConfig(StrictModel):
    """How the pull onset is found (module docstring)."""

    level_n: float = Field(8.0, gt=0, description="force change that marks the pull, N")
    hold_readings: int = Field(5, ge=1, description="consecutive readings above the level")
    lag_readings: int = Field(500, ge=1, description="the reference lies this far back")
    ref_readings: int = Field(50, ge=1, description="readings averaged into the reference")


def pull_onset(force_n: np.ndarray, cfg: PullOnsetConfig, start: int = 0) -> int | None:
    """First reading of the pull in (n, 3) forces, or None (module docstring).

    The reading returned is the last of the `hold_readings` above the level: the first
    at which a causal detector could know it. Only readings from `start` on are
    searched (where the pull is known to begin no earlier, e.g. a simulated episode's
    recorded pull start); their references still lie `lag_readings` back.
    """
    lag, k = cfg.lag_readings, cfg.ref_readings
    n, first = len(force_n), max(lag, start)
    if n <= first or k > lag:
        return None
    f = np.asarray(force_n, dtype=np.float64)
    c = np.vstack([np.zeros((1, 3)), np.cumsum(f, axis=0)])
    t = np.arange(first, n)
    ref = (c[t - lag + k] - c[t - lag]) / k
    above = np.linalg.norm(f[t] - ref, axis=1) > cfg.level_n
    run = np.convolve(above.astype(int), np.ones(cfg.hold_readings, dtype=int), mode="full")
    hit = np.flatnonzero(run[: len(above)] >= cfg.hold_readings)
    return int(t[hit[0]]) if len(hit) else None
