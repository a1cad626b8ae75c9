"""The pull onset: the first reading a causal detector can know the person pulls."""

from __future__ import annotations

import numpy as np

from handover_ml.pull import PullOnsetConfig, pull_onset


def test_pull_onset_of_a_step() -> None:
    f = np.zeros((2000, 3))
    f[:, 2] = 4.0  # the object's weight: a constant offset
    f[1500:, 0] = 9.0  # the pull: 9 N along x
    cfg = PullOnsetConfig(level_n=8.0, hold_readings=5, lag_readings=500, ref_readings=50)
    # Above 8 N from 1500 on; the fifth reading above is 1504.
    assert pull_onset(f, cfg) == 1504
    assert pull_onset(f, cfg.model_copy(update={"level_n": 9.5})) is None


def test_pull_onset_searched_from_a_start() -> None:
    f = np.zeros((3000, 3))
    f[1000:1100, 0] = 9.0  # an impact: 9 N for 0.2 s
    f[2000:, 0] = 9.0  # the pull
    cfg = PullOnsetConfig(level_n=8.0, hold_readings=5, lag_readings=500, ref_readings=50)
    assert pull_onset(f, cfg) == 1004
    # From 1900 on the impact is passed; the references still lie 500 readings back.
    assert pull_onset(f, cfg, start=1900) == 2004
    assert pull_onset(f, cfg, start=2002) == 2006  # the five above must lie from the start
    assert pull_onset(f, cfg, start=3000) is None


def test_slow_drift_is_not_a_pull() -> None:
    # 12 N of drift over 10 s is 0.6 N per second: never 8 N against 1 s back.
    f = np.zeros((5000, 3))
    f[:, 1] = np.linspace(0.0, 12.0, 5000)
    assert pull_onset(f, PullOnsetConfig()) is None


def test_too_short_for_the_reference() -> None:
    assert pull_onset(np.zeros((500, 3)), PullOnsetConfig()) is None
    assert pull_onset(np.zeros((501, 3)), PullOnsetConfig()) is None
