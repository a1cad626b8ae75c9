"""Hand-made window features for the `gbt-features` baseline.

Every feature is computed from the wrench change x = W − W₀ relative to the mean wrench
W₀ of the episode's first readings (the object's weight and the sensor bias cancel),
over the last `spans` readings of the window:

- force change magnitude d = |F − F₀| (N): its current value; per span its mean, max,
  min and least-squares slope (N/s); the fraction of the longest span above each of
  `levels_n` (time above a level);
- torque change magnitude |T − T₀| (N·m): current value and per-span mean;
- per axis (fx..tz): the spread (standard deviation) per span and the mean change over
  the shortest span.

- local change: the force change relative to the mean of the `local_ref_readings`
  readings that start `local_refs` readings before the window's end (the wrist offset
  drifts by several newtons over a recording, a pull changes it by ~10 N within 0.3 s):
  its current value and per span its mean and max.

With spans (25, 100, 250), three levels and local references (250, 500) that is 58
features.
"""

from __future__ import annotations

import numpy as np
from pydantic import Field, field_validator, model_validator

from handover_core.config import StrictModel


class FeatureConfig(StrictModel):
    spans: tuple[int, ...] = Field((25, 100, 250), description="readings per feature span")
    levels_n: tuple[float, ...] = Field((2.0, 5.0, 10.0), description="time-above levels, N")
    local_refs: tuple[int, ...] = Field(
        (250, 500), description="readings before the window's end of the local references"
    )
    local_ref_readings: int = Field(
        25, ge=1, description="readings averaged into each local reference (50 ms)"
    )

    @field_validator("spans")
    @classmethod
    def _spans(cls, v: tuple[int, ...]) -> tuple[int, ...]:
        if not v or min(v) < 2:
            raise ValueError("spans need at least one entry, each >= 2 readings")
        return tuple(sorted(v))

    @field_validator("local_refs")
    @classmethod
    def _local_refs(cls, v: tuple[int, ...]) -> tuple[int, ...]:
        return tuple(sorted(v))

    @model_validator(mode="after")
    def _refs_fit(self) -> FeatureConfig:
        if self.local_refs and min(self.local_refs) < self.local_ref_readings:
            raise ValueError("every local_refs entry must be >= local_ref_readings")
        return self

    @property
    def history(self) -> int:
        return max((*self.spans, *self.local_refs))

    def names(self) -> list[str]:
        axes = ("fx", "fy", "fz", "tx", "ty", "tz")
        out = ["d_now_n", "dt_now_nm"]
        for n in self.spans:
            out += [f"d_mean_{n}", f"d_max_{n}", f"d_min_{n}", f"d_slope_{n}", f"dt_mean_{n}"]
            out += [f"{a}_std_{n}" for a in axes]
        out += [f"{a}_mean_{self.spans[0]}" for a in axes]
        out += [f"d_above_{lv:g}n" for lv in self.levels_n]
        for r in self.local_refs:
            out.append(f"dloc{r}_now")
            for n in self.spans:
                out += [f"dloc{r}_mean_{n}", f"dloc{r}_max_{n}"]
        return out


def window_features(
    windows: np.ndarray, baseline: np.ndarray, cfg: FeatureConfig, rate_hz: float
) -> np.ndarray:
    """(B, H, 6) raw windows (H ≥ cfg.history) and (B, 6) baselines → (B, n_features)."""
    h = max(cfg.spans)
    x = windows[:, -h:, :].astype(np.float64) - baseline[:, None, :]
    d = np.sqrt(np.einsum("bhc,bhc->bh", x[..., :3], x[..., :3]))
    dt = np.sqrt(np.einsum("bhc,bhc->bh", x[..., 3:], x[..., 3:]))
    cols = [d[:, -1], dt[:, -1]]
    for n in cfg.spans:
        dn = d[:, -n:]
        t = (np.arange(n) - (n - 1) / 2.0) / rate_hz  # centred time, s
        slope = (dn @ t) / float(t @ t)
        cols += [dn.mean(axis=1), dn.max(axis=1), dn.min(axis=1), slope]
        cols.append(dt[:, -n:].mean(axis=1))
        cols += list(x[:, -n:, :].std(axis=1).T)
    cols += list(x[:, -cfg.spans[0] :, :].mean(axis=1).T)
    cols += [(d > lv).mean(axis=1) for lv in cfg.levels_n]
    f_recent = windows[:, -h:, :3].astype(np.float64)
    width = windows.shape[1]
    for r in cfg.local_refs:
        # Averaged in float64, as W0 (`detector.episode_baseline`) and every other
        # input here: a mean of the float32 readings rounds it to float32 (~5e-7 N).
        part = windows[:, width - r : width - r + cfg.local_ref_readings, :3]
        ref = part.astype(np.float64).mean(axis=1)
        dl = np.linalg.norm(f_recent - ref[:, None, :], axis=2)
        cols.append(dl[:, -1])
        for n in cfg.spans:
            cols += [dl[:, -n:].mean(axis=1), dl[:, -n:].max(axis=1)]
    return np.stack(cols, axis=1)
