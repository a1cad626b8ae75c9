"""Force-threshold release rules and the event-level threshold tuning they share.

- `fz-threshold`, the published comparison (paper Sec. VI, after Chan et al. 2014):
  open when Fz exceeds a fixed level (10 N), no training.
- `force-threshold`, a calibrated baseline: open when |F − F₀|, the change of the force
  vector from its mean over the episode's first readings, has stayed above τ for `h`
  consecutive readings; τ and h are tuned on the training split.

Tuning works on events, not windows: for each episode, `pre` is the highest score
before the on-time window (a release there is premature; on a disturbance episode
every reading counts) and `win` the highest score inside it. A threshold θ releases
an episode prematurely when pre > θ and on time when pre ≤ θ < win. The tuner picks
the θ that maximizes on_time − premature_cost · max(0, premature − budget), with
budget = ⌊premature_budget · episodes⌋ (ties broken towards fewer premature ones) and,
among the equally good ones, the middle of the plateau in score space (the largest
margin either side).

Why a budget: the labels are a key press. In some of the shared recordings the
person pulls for more than 0.7 s before the operator pressed (docs/notes/label-bound.md),
so no release keyed to the pull can be on time there; with a zero budget a single such
tuning episode lifts the threshold above its whole pull and costs the detector many
on-time releases elsewhere. The budget is the premature rate the evaluation accepts.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from pydantic import Field, field_validator

from handover_core.config import StrictModel
from handover_ml.events import on_time_start


class FzThresholdConfig(StrictModel):
    """The published comparison: open when Fz > `force_n` (paper Sec. VI)."""

    force_n: float = Field(10.0, description="Fz level that opens the gripper, N")


class ForceThresholdConfig(StrictModel):
    """|F − F₀| > τ for `hold` readings; F₀ = mean of the first `baseline_readings`."""

    baseline_readings: int = Field(50, ge=1, description="readings averaged into F0")
    tau_n: float = Field(8.0, gt=0, description="level of |F - F0| that opens, N")
    hold: int = Field(25, ge=1, description="consecutive readings above tau_n")
    hold_grid: tuple[int, ...] = Field(
        (1, 5, 10, 25, 50, 75, 100, 150), description="hold values tried when tuning"
    )


class TuningConfig(StrictModel):
    """How decision thresholds are tuned on events (see the module docstring)."""

    early_tol: int = Field(
        250, ge=0, description="readings a release may precede the label window (250 = 500 ms)"
    )
    premature_cost: float = Field(
        1000.0, gt=0, description="on-time releases one premature release is worth"
    )
    hold_grid: tuple[int, ...] = Field(
        (1,), description="learned detectors: consecutive decisions above it, values tried"
    )
    impact_copies: int = Field(
        1, ge=0, description="copies of each tuning handover with a different impact"
    )
    cross_fit_folds: int = Field(
        0,
        ge=0,
        description=(
            "learned detectors: tune on out-of-fold scores of every training handover from "
            "this many fold models (0: on the validation split)"
        ),
    )
    ensemble: bool = Field(
        False,
        description=(
            "learned LSTMs with cross_fit_folds: deploy the fold models, each with the "
            "threshold tuned on its own out-of-fold handovers, instead of one model "
            "trained on all with a threshold carried over from the fold models"
        ),
    )
    premature_budget: float = Field(
        0.0,
        ge=0.0,
        lt=1.0,
        description="fraction of tuning episodes that may release prematurely at no cost",
    )
    margin: float = Field(
        0.0,
        ge=0.0,
        description=(
            "threshold whose worst outcome within ±margin (in score_space units) is best; "
            "0: the middle of the best plateau"
        ),
    )
    score_space: Literal["probability", "logit"] = Field(
        "logit",
        description="learned detectors: where the middle of the best threshold plateau is taken",
    )
    min_threshold: float | None = Field(None, description="lowest threshold considered")

    @field_validator("cross_fit_folds")
    @classmethod
    def _folds(cls, v: int) -> int:
        if v == 1:
            raise ValueError("cross_fit_folds must be 0 (validation split) or at least 2")
        return v

    max_threshold: float | None = Field(None, description="highest threshold considered")


@dataclass(frozen=True)
class Tuned:
    threshold: float
    on_time: int
    premature: int
    episodes: int


def event_extremes(
    scores: np.ndarray, release_index: int | None, open_len: int, early_tol: int
) -> tuple[float, float]:
    """(pre, win): highest score before the on-time window and inside it.

    `scores` per reading, NaN where the detector did not decide. For a disturbance
    episode (`release_index` None) every reading is "pre" and win is -inf.
    """
    s = np.where(np.isnan(scores), -np.inf, scores)
    if release_index is None:
        return (float(s.max()) if len(s) else -np.inf), -np.inf
    first_ok = max(0, on_time_start(release_index, open_len, early_tol))
    pre = float(s[:first_ok].max()) if first_ok > 0 else -np.inf
    win = float(s[first_ok : release_index + 1].max()) if release_index >= first_ok else -np.inf
    return pre, win


def tune_on_events(
    scored: Sequence[tuple[np.ndarray, int | None]],
    open_len: int,
    tuning: TuningConfig,
    lo: float | None,
    hi: float | None,
) -> tuple[Tuned, list[float], list[float]]:
    """The best threshold in (lo, hi) for per-reading scores of episodes, and each
    episode's (pre, win) extremes: `event_extremes` then `tune_threshold` with the
    tuning's cost, budget and margin. Every decision rule `train` tunes goes through it.
    """
    pre, win = [], []
    for scores, release in scored:
        p, q = event_extremes(scores, release, open_len, tuning.early_tol)
        pre.append(p)
        win.append(q)
    t = tuning
    tuned = tune_threshold(pre, win, t.premature_cost, lo, hi, t.premature_budget, t.margin)
    return tuned, pre, win


def tuning_objective(
    on_time: np.ndarray | int,
    premature: np.ndarray | int,
    episodes: int,
    premature_cost: float,
    premature_budget: float = 0.0,
) -> np.ndarray:
    """on_time − cost · (premature beyond the budget), a hair less per premature one."""
    budget = np.floor(premature_budget * episodes + 1e-9)
    prem = np.asarray(premature, dtype=np.float64)
    over = np.maximum(0.0, prem - budget)
    return np.asarray(on_time, dtype=np.float64) - premature_cost * over - 1e-6 * prem


def tune_threshold(
    pre: Sequence[float],
    win: Sequence[float],
    premature_cost: float,
    min_threshold: float | None = None,
    max_threshold: float | None = None,
    premature_budget: float = 0.0,
    margin: float = 0.0,
) -> Tuned:
    """Best event-level threshold for the given per-episode extremes (module docstring).

    With `margin` > 0 the threshold is the one whose worst objective within ±margin is
    best: a model retrained on other data shifts its scores, and a threshold at the
    edge of a cliff of premature releases (or of misses) does not survive that.
    """
    pre_a = np.asarray(pre, dtype=np.float64)
    win_a = np.asarray(win, dtype=np.float64)
    lo = -np.inf if min_threshold is None else float(min_threshold)
    hi = np.inf if max_threshold is None else float(max_threshold)
    if margin > 0:
        return _tune_with_margin(pre_a, win_a, premature_cost, lo, hi, premature_budget, margin)
    cand = np.unique(np.concatenate([pre_a, win_a]))
    cand = cand[np.isfinite(cand) & (cand > lo) & (cand < hi)]
    # Outcomes are constant on each interval [edge_k, edge_k+1) between the scores.
    edges = np.concatenate([[lo], cand, [hi]])
    starts = edges[:-1]
    prem = (pre_a[None, :] > starts[:, None]).sum(axis=1)
    on = ((pre_a[None, :] <= starts[:, None]) & (win_a[None, :] > starts[:, None])).sum(axis=1)
    obj = tuning_objective(on, prem, len(pre_a), premature_cost, premature_budget)
    best = obj.max()
    # Merge neighbouring intervals of the best objective into runs; take the widest.
    good = obj == best
    runs: list[tuple[int, int]] = []
    k = 0
    while k < len(good):
        if good[k]:
            j = k
            while j + 1 < len(good) and good[j + 1]:
                j += 1
            runs.append((k, j))
            k = j + 1
        else:
            k += 1
    k0, k1 = max(runs, key=lambda r: edges[r[1] + 1] - edges[r[0]])
    a, b = edges[k0], edges[k1 + 1]
    if np.isfinite(a) and np.isfinite(b):
        # Between two adjacent doubles the midpoint rounds to b, outside [a, b).
        mid = 0.5 * (a + b)
        theta = mid if mid < b else a
    elif np.isfinite(a):  # above every score: just above the highest one
        theta = a + max(1e-6, 1e-3 * abs(a))
    elif np.isfinite(b):
        theta = b - max(1e-6, 1e-3 * abs(b))
    else:
        theta = 0.0
    return Tuned(float(theta), int(on[k0]), int(prem[k0]), len(pre_a))


def _tune_with_margin(
    pre: np.ndarray,
    win: np.ndarray,
    premature_cost: float,
    lo: float,
    hi: float,
    premature_budget: float,
    margin: float,
    points_per_margin: int = 20,
) -> Tuned:
    """`tune_threshold` with a margin, on a grid of margin/points_per_margin steps."""
    scores = np.concatenate([pre, win])
    scores = scores[np.isfinite(scores)]
    if not len(scores):
        return tune_threshold(pre, win, premature_cost, lo, hi, premature_budget)
    a = max(lo, float(scores.min()) - margin) if np.isfinite(lo) else float(scores.min()) - margin
    b = min(hi, float(scores.max()) + margin) if np.isfinite(hi) else float(scores.max()) + margin
    step = margin / points_per_margin
    grid = a + step * np.arange(int(np.ceil((b - a) / step)) + 1)
    prem = (pre[None, :] > grid[:, None]).sum(axis=1)
    on = ((pre[None, :] <= grid[:, None]) & (win[None, :] > grid[:, None])).sum(axis=1)
    obj = tuning_objective(on, prem, len(pre), premature_cost, premature_budget)
    # Worst objective within ±margin; outside the grid it stays what it is at the ends.
    pad = np.concatenate(
        [np.full(points_per_margin, obj[0]), obj, np.full(points_per_margin, obj[-1])]
    )
    worst = np.lib.stride_tricks.sliding_window_view(pad, 2 * points_per_margin + 1).min(axis=1)
    best = np.flatnonzero(worst == worst.max())
    # The middle of the widest run of equally good grid points.
    runs = np.split(best, np.flatnonzero(np.diff(best) > 1) + 1)
    run = max(runs, key=len)
    k = int(run[len(run) // 2])
    return Tuned(float(grid[k]), int(on[k]), int(prem[k]), len(pre))


def force_change_n(forces: np.ndarray, baseline_force: np.ndarray) -> np.ndarray:
    """|F − F₀| in N, over the last axis: the force-threshold rule's signal.

    `forces` (..., 3) and `baseline_force` (3,) or broadcastable, float64. The one
    definition that `Detector.push` (`ForceChangeScorer`), the force threshold's
    training and the evaluation's load curves use.
    """
    return np.linalg.norm(forces - baseline_force, axis=-1)


def hold_scores(force_change_n: np.ndarray, hold: int) -> np.ndarray:
    """Rolling minimum over `hold` readings (NaN until `hold` readings exist).

    The force-threshold rule "above τ for `hold` consecutive readings" is exactly
    "this rolling minimum > τ".
    """
    out = np.full(force_change_n.shape[0], np.nan)
    if force_change_n.shape[0] >= hold:
        view = np.lib.stride_tricks.sliding_window_view(force_change_n, hold)
        out[hold - 1 :] = view.min(axis=1)
    return out
