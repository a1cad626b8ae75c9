"""Timestamped streams → the store's uniform grid.

Readings are resampled by linear interpolation (per channel, `numpy.interp`) onto
t_k = t_first + k / rate_hz, k = 0 .. round((t_last - t_first) · rate_hz), where
t_first and t_last are the episode's first and last reading. Identical stamps are
dropped (the first reading is kept); stamps going backwards and gaps above
`max_gap_ms` are errors naming the time and the option that would accept them.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from handover_core.errors import InputError

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Stream:
    """Readings of one topic: stamps in seconds and (n, C) values."""

    t_s: np.ndarray
    values: np.ndarray
    topic: str
    time_source: str

    def __len__(self) -> int:
        return int(self.t_s.shape[0])


def clean_stamps(stream: Stream, source: str, t_origin_s: float) -> Stream:
    """Drop repeated stamps; reject stamps going backwards."""
    t = stream.t_s
    if len(t) == 0:
        return stream
    dt = np.diff(t)
    back = np.flatnonzero(dt < 0)
    if back.size:
        k = int(back[0]) + 1
        other = "receive" if stream.time_source == "header" else "header"
        raise InputError(
            source,
            f"{stream.topic}: {stream.time_source} stamps go backwards at "
            f"t={t[k] - t_origin_s:.4f} s (by {-dt[k - 1] * 1e3:.3f} ms); "
            f"--time-source {other} may order them",
        )
    keep = np.concatenate([[True], dt > 0])
    dropped = int((~keep).sum())
    if dropped:
        log.warning(
            "%s: %s: dropped %d of %d readings with repeated stamps",
            source,
            stream.topic,
            dropped,
            len(t),
        )
        return Stream(t[keep], stream.values[keep], stream.topic, stream.time_source)
    return stream


def check_gaps(
    t_s: np.ndarray, max_gap_ms: float, source: str, what: str, t_origin_s: float
) -> None:
    """Raise if two consecutive stamps are further apart than `max_gap_ms`."""
    if len(t_s) < 2:
        return
    dt = np.diff(t_s)
    k = int(np.argmax(dt))
    gap_ms = round(float(dt[k]) * 1e6) / 1e3  # to the µs: float seconds carry ~1e-16 noise
    if gap_ms > max_gap_ms:
        raise InputError(
            source,
            f"{what}: gap of {gap_ms:.1f} ms after t={t_s[k] - t_origin_s:.4f} s exceeds "
            f"--max-gap-ms {max_gap_ms:g}; --max-gap-ms {math.ceil(gap_ms)} would accept it",
        )


def uniform_grid(t_first_s: float, t_last_s: float, rate_hz: float) -> np.ndarray:
    """t_first + k / rate, k = 0 .. round((t_last - t_first) * rate).

    Rounding, not flooring, keeps the reading count of a jittered log equal to the
    nominal one; a last grid point up to half a period past the last reading takes
    that reading's value (`numpy.interp` holds the end values).
    """
    n = int(round((t_last_s - t_first_s) * rate_hz)) + 1
    return t_first_s + np.arange(n) / rate_hz


def interpolate(t_s: np.ndarray, values: np.ndarray, grid_s: np.ndarray) -> np.ndarray:
    """Linear interpolation of every column of `values` onto `grid_s` (float64)."""
    out = np.empty((len(grid_s), values.shape[1]), dtype=np.float64)
    for c in range(values.shape[1]):
        out[:, c] = np.interp(grid_s, t_s, values[:, c])
    return out


def measured_rate_hz(t_s: np.ndarray) -> float:
    """Mean input rate from the stamps."""
    if len(t_s) < 2 or t_s[-1] <= t_s[0]:
        return float("nan")
    return float((len(t_s) - 1) / (t_s[-1] - t_s[0]))
