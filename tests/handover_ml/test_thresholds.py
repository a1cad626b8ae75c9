"""Threshold rules and event-level tuning on hand-made signals."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from handover_ml.thresholds import event_extremes, hold_scores, tune_threshold


def test_tune_picks_the_middle_of_the_best_plateau() -> None:
    # Pre-window maxima 1, 2, 3; window maxima 5, 6, 2.5: any θ in [3, 5) releases
    # episodes 0 and 1 on time and none early; the middle of that plateau is 4.
    t = tune_threshold([1.0, 2.0, 3.0], [5.0, 6.0, 2.5], premature_cost=1000.0)
    assert (t.threshold, t.on_time, t.premature, t.episodes) == (4.0, 2, 0, 3)


def test_tune_trades_premature_by_its_cost() -> None:
    pre, win = [1.0, 1.0, 1.0, 4.0], [3.0, 3.0, 3.0, 5.0]
    # Cheap premature releases: θ in [1, 3) gets 3 on time for 1 premature.
    cheap = tune_threshold(pre, win, premature_cost=0.5)
    assert (cheap.threshold, cheap.on_time, cheap.premature) == (2.0, 3, 1)
    # Expensive: only θ in [4, 5) avoids it, one on time.
    dear = tune_threshold(pre, win, premature_cost=1000.0)
    assert (dear.threshold, dear.on_time, dear.premature) == (4.5, 1, 0)


def test_premature_budget_buys_on_time_releases() -> None:
    # Episode 3 is the slow key press: its pull (score 4) comes before its on-time
    # window. Zero budget: only θ in [4, 5) avoids it (1 on time). A budget of one in
    # four episodes frees it: θ in [1, 3) has 3 on time for that one premature release.
    pre, win = [1.0, 1.0, 1.0, 4.0], [3.0, 3.0, 3.0, 5.0]
    none = tune_threshold(pre, win, 1000.0, premature_budget=0.0)
    assert (none.threshold, none.on_time, none.premature) == (4.5, 1, 0)
    one = tune_threshold(pre, win, 1000.0, premature_budget=0.25)
    assert (one.threshold, one.on_time, one.premature) == (2.0, 3, 1)
    # ⌊0.24 · 4⌋ = 0: below one episode the budget buys nothing.
    assert tune_threshold(pre, win, 1000.0, premature_budget=0.24).threshold == 4.5


def test_budget_is_not_spent_for_nothing() -> None:
    # Both plateaus release the two episodes on time; the one without a premature
    # release wins although the budget would allow one.
    # θ in [1, 3): 2 on time, episode 2 premature; θ in [3, 5): 2 on time, none.
    pre, win = [1.0, 1.0, 3.0], [5.0, 5.0, 2.0]
    t = tune_threshold(pre, win, 1000.0, premature_budget=0.5)
    assert (t.threshold, t.on_time, t.premature) == (4.0, 2, 0)


def test_tune_respects_bounds() -> None:
    t = tune_threshold([-np.inf, -np.inf], [0.7, 0.8], 1000.0, min_threshold=0.5)
    assert t.threshold == pytest.approx(0.6) and t.on_time == 2


def _synthetic_pull(n: int, start: int, level_n: float, bump_n: float, bump_at: int):
    """|F − F0|: zero, a short bump, then a ramp to `level_n` from `start` to the end."""
    d = np.zeros(n)
    d[bump_at : bump_at + 20] = bump_n
    d[start:] = np.linspace(0.0, level_n, n - start)
    return d


def test_force_threshold_tuning_finds_tau_above_bumps() -> None:
    # Three episodes of 2000 readings, release at 1999, label window from 1900, on time
    # from 1650. A 20-reading bump of 6 N at 500; pulls ramp to 12 N from 1700.
    # With hold 1 the bump (6 N) sets the lowest safe τ; the pulls reach 12 N, so the
    # best plateau is [6, 12) → τ = 9 N, all three on time.
    pre, win = [], []
    for _ in range(3):
        s = hold_scores(_synthetic_pull(2000, 1700, 12.0, 6.0, 500), 1)
        p, q = event_extremes(s, 1999, open_len=100, early_tol=250)
        pre.append(p)
        win.append(q)
    assert pre == [6.0, 6.0, 6.0] and win == [12.0, 12.0, 12.0]
    t = tune_threshold(pre, win, 1000.0)
    assert (t.threshold, t.on_time, t.premature) == (9.0, 3, 0)
    # A hold longer than the bump hides it: before 1650 the held score is 0 N (the ramp
    # starts at 1700); at the end it is the ramp 24 readings earlier, 12·275/299 N. The
    # plateau is [0, that) and τ its middle.
    pre2, win2 = [], []
    for _ in range(3):
        s = hold_scores(_synthetic_pull(2000, 1700, 12.0, 6.0, 500), 25)
        p, q = event_extremes(s, 1999, open_len=100, early_tol=250)
        pre2.append(p)
        win2.append(q)
    assert pre2 == [0.0, 0.0, 0.0]
    end = 12.0 * 275 / 299
    assert win2 == pytest.approx([end] * 3, rel=1e-12)
    t2 = tune_threshold(pre2, win2, 1000.0)
    assert (t2.threshold, t2.on_time, t2.premature) == (pytest.approx(end / 2), 3, 0)


def test_event_extremes_disturbance_and_nan() -> None:
    s = np.array([np.nan, 1.0, 3.0, np.nan])
    assert event_extremes(s, None, 100, 250) == (3.0, -np.inf)
    # Handover of 4 readings released at 3, open_len 2, tol 1: on time from reading 1.
    assert event_extremes(s, 3, 2, 1) == (-np.inf, 3.0)


@settings(max_examples=50, deadline=None)
@given(
    st.lists(st.floats(-5, 5), min_size=1, max_size=30),
    st.integers(1, 6),
)
def test_hold_scores_is_min_over_hold(values, hold) -> None:
    d = np.array(values)
    s = hold_scores(d, hold)
    for i in range(len(d)):
        if i < hold - 1:
            assert np.isnan(s[i])
        else:
            assert s[i] == d[i - hold + 1 : i + 1].min()


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.tuples(st.floats(0, 10), st.floats(0, 10)), min_size=1, max_size=12),
    st.sampled_from([0.5, 1.0, 1000.0]),
)
@example([(9.999999999999998, 10.0)], 0.5)  # the interval is two adjacent doubles
def test_tuned_threshold_achieves_its_reported_counts(pairs, cost) -> None:
    pre = [p for p, _ in pairs]
    win = [w for _, w in pairs]
    t = tune_threshold(pre, win, cost)
    th = t.threshold
    on = sum(p <= th < w for p, w in pairs)
    prem = sum(p > th for p in pre)
    assert (on, prem) == (t.on_time, t.premature)
    # No threshold on a fine grid does better on the objective.
    grid = np.linspace(-1, 11, 241)
    best = max(sum(p <= g < w for p, w in pairs) - cost * sum(p > g for p in pre) for g in grid)
    assert on - cost * prem >= best - 1e-9


def test_margin_keeps_the_threshold_off_a_cliff() -> None:
    # Episode 0 is on time for θ in [1, 6), episode 1 for θ in [5, 10). The best plateau
    # [5, 6) has a cliff of premature releases below it: its middle (5.5) is what a
    # zero margin picks. With a margin of 1 the thresholds whose whole ±1 neighbourhood
    # releases nothing early and episode 1 on time are [6, 9): their middle is 7.5.
    pre, win = [1.0, 5.0], [6.0, 10.0]
    t0 = tune_threshold(pre, win, premature_cost=1000.0)
    assert (t0.threshold, t0.on_time, t0.premature) == (5.5, 2, 0)
    t1 = tune_threshold(pre, win, premature_cost=1000.0, margin=1.0)
    assert t1.threshold == pytest.approx(7.5, abs=1e-9)
    assert (t1.on_time, t1.premature, t1.episodes) == (1, 0, 2)
