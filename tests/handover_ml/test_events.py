"""Event scoring on hand-made cases with known outcomes."""

from __future__ import annotations

import pytest

from handover_ml.events import score_event, summarize_outcomes

# Release (last reading before opening) at 999, open_len 100: label window 900..999,
# early_tol 250: on time from reading 650.
CASES = [
    (900, 999, "on_time", 0.0),
    (999, 999, "on_time", 198.0),
    (650, 999, "on_time", -500.0),
    (649, 999, "premature", -502.0),
    (10, 999, "premature", -1780.0),
    (None, 999, "missed", None),
    (None, None, "no_release", None),
    (1234, None, "false_release", None),
]


@pytest.mark.parametrize(("release", "release_index", "outcome", "latency_ms"), CASES)
def test_score_event(release, release_index, outcome, latency_ms) -> None:
    got = score_event(release, release_index, open_len=100, early_tol=250, rate_hz=500.0)
    assert got == (outcome, latency_ms)


def test_summarize_counts_and_rates() -> None:
    outcomes = [c[2] for c in CASES]
    lat = [c[3] for c in CASES]
    s = summarize_outcomes(outcomes, lat)
    assert (s["on_time"], s["premature"], s["missed"]) == (3, 2, 1)
    assert (s["false_release"], s["no_release"]) == (1, 1)
    assert s["handover_episodes"] == 6 and s["disturbance_episodes"] == 2
    assert s["on_time_rate"] == 0.5 and s["premature_rate"] == 2 / 6
    assert s["false_release_rate"] == 0.5
    assert s["latency_ms_median"] == 0.0  # of the on-time releases: -500, 0, 198
