"""One rule, one definition: each rule that training, evaluation and deployment share is
held together here with its users.

- the on-time window (`events.on_time_start`): `score_event`, the threshold tuning's
  `event_extremes`, the impacts' latest end, training's impact limit and the label
  bound of `scripts/label_ceiling.py`;
- the force-threshold score and decision: what `train` tunes is what `Detector.push`
  runs, reading for reading;
- an impact per handover: the evaluation's impact condition and the tuning set's
  impact copies inject the same episodes from the same draws;
- the disturbance recording cut in two: the pipeline's split and `scripts/sim2real.py`;
- the baseline W0: training's per-episode baseline and `Detector.push`'s.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from handover_core.config import parse_config
from handover_ml.augment import Impact, ImpactConfig, inject_impact, store_impacts
from handover_ml.detector import Detector
from handover_ml.evaluate import injected_condition
from handover_ml.events import first_true, on_time_start, score_event
from handover_ml.split import share_disturbances, split_store
from handover_ml.store import EpisodeStore
from handover_ml.thresholds import event_extremes
from handover_ml.train import TrainConfig, train, tuning_set
from handover_ml.train.data import episode_impacts, impact_pool, prepare
from handover_ml.train.rules import best_hold


def test_on_time_start_at_the_published_defaults() -> None:
    # Dataset README / paper: the last 100 readings up to the key press are "open";
    # eval accepts 250 readings (500 ms) earlier. Release at 1000: 901 - 250 = 651.
    assert on_time_start(1000, 100, 250) == 651


@given(
    release_index=st.integers(0, 5000),
    open_len=st.integers(1, 300),
    early_tol=st.integers(0, 500),
    release=st.integers(0, 5000),
)
def test_the_on_time_window_is_the_same_for_eval_and_the_tuning(
    release_index: int, open_len: int, early_tol: int, release: int
) -> None:
    """A release at `release` is premature for `score_event` exactly where the tuning
    counts a score there as "before the window", and on time exactly where it counts
    it inside."""
    if release > release_index:
        return  # after the recorded release: the episode has ended
    outcome, _ = score_event(release, release_index, open_len, early_tol, 500.0)
    scores = np.full(release_index + 1, np.nan)
    scores[release] = 1.0
    pre, win = event_extremes(scores, release_index, open_len, early_tol)
    assert (outcome == "premature") == (pre == 1.0)
    assert (outcome == "on_time") == (win == 1.0)


@given(release_index=st.integers(700, 3000), length=st.integers(1, 100))
def test_an_injected_impact_ends_just_before_the_on_time_window(
    release_index: int, length: int
) -> None:
    open_len, early_tol = 100, 250
    w = np.zeros((release_index + 1, 6), dtype=np.float32)
    imp = Impact(delta=np.ones((length, 6), dtype=np.float32), source="test", start=0)
    latest = on_time_start(release_index, open_len, early_tol) - length
    # earliest_start at the latest start: the one place it can go.
    got = inject_impact(w, release_index, imp, np.random.default_rng(0), 100, 250, latest)
    assert got is not None and got[1] == latest
    last = latest + length - 1  # the impact's last reading: a release there is premature
    assert score_event(last, release_index, open_len, early_tol, 500.0)[0] == "premature"
    assert score_event(last + 1, release_index, open_len, early_tol, 500.0)[0] == "on_time"
    rng = np.random.default_rng(0)
    assert inject_impact(w, release_index, imp, rng, 100, 250, latest + 1) is None


def test_the_label_bound_scores_as_eval_does() -> None:
    from scripts.label_ceiling import score_delays

    release, open_len, early_tol = 1000, 100, 250
    for onset in range(500, 1001, 7):
        got = score_delays([onset], [release], open_len, early_tol, range(0, 2))
        for row, d in zip(got, range(0, 2), strict=True):
            outcome, _ = score_event(onset + d, release, open_len, early_tol, 500.0)
            if onset + d > release:
                outcome = "missed"
            assert row[outcome] == 1, (onset, d, row)


def test_training_limits_impacts_to_the_on_time_window(few_store: EpisodeStore) -> None:
    cfg = TrainConfig()
    data = prepare(few_store, cfg)
    rule = few_store.label_rule
    for i, r in enumerate(data.releases):
        if r is not None:
            assert data.limit[i] == on_time_start(r, rule.open_len, cfg.tuning.early_tol)


FORCE = {
    "detector": "force-threshold",
    "name": "force-threshold",
    "force": {"hold_grid": [1, 25, 100]},
    "tuning": {"premature_budget": 0.02},
}


@pytest.fixture(scope="module")
def force_result(few_store: EpisodeStore):
    return train(few_store, parse_config(TrainConfig, FORCE), seed=0, progress=False)


def test_the_force_threshold_train_tunes_is_the_one_push_runs(
    few_store: EpisodeStore, force_result
) -> None:
    """The tuning's on-time and premature counts, recounted by pushing the tuning
    episodes reading by reading through the trained artifact's detector."""
    cfg = parse_config(TrainConfig, FORCE)
    data = prepare(few_store, cfg)
    pos = np.arange(len(data.ids))
    # The tuning set exactly as train_force draws it (seed 0).
    pool = impact_pool(episode_impacts(data, pos, cfg), cfg, few_store.rate_hz, 2)
    episodes = tuning_set(data, pos, pool, cfg, 0)
    tuned = force_result.metrics["tuning"]
    assert tuned["episodes"] == len(episodes) > len(pos)
    det = Detector(force_result.spec)
    counts = {"on_time": 0, "premature": 0}
    rule = few_store.label_rule
    for w, r in episodes:
        det.reset()
        release = first_true(np.array([det.push(x) for x in w]))
        outcome, _ = score_event(release, r, rule.open_len, cfg.tuning.early_tol, 500.0)
        counts[outcome] = counts.get(outcome, 0) + 1
    assert (counts["on_time"], counts["premature"]) == (tuned["on_time"], tuned["premature"])


def test_the_force_score_is_the_held_force_change(few_store: EpisodeStore, force_result) -> None:
    """Detector.push's score from the rule's definition: min over the last h readings of
    |F − F0|, F0 the mean of the first 50 readings (computed here by hand)."""
    det = Detector(force_result.spec)
    h = force_result.spec.force.hold
    w = few_store.episode(0).wrench
    f0 = w[:50, :3].astype(np.float64).sum(axis=0) / 50
    for n in (max(h, 50) - 1, 900, len(w) - 1):
        det.reset()
        for x in w[: n + 1]:
            det.push(x)
        f = w[n - h + 1 : n + 1, :3].astype(np.float64) - f0
        d = [np.sqrt(fx * fx + fy * fy + fz * fz) for fx, fy, fz in f]
        assert det.probability == pytest.approx(min(d), rel=1e-12)


def test_eval_and_the_tuning_inject_the_same_impacts(few_store: EpisodeStore) -> None:
    cfg = parse_config(TrainConfig, {"tuning": {"impact_copies": 1}})
    data = prepare(few_store, cfg)
    impacts = store_impacts(few_store, ImpactConfig())
    assert impacts
    seed = 11
    cond = injected_condition(
        few_store, impacts, seed + 7919, cfg.tuning.early_tol, cfg.impacts.earliest_start
    )
    tuned = tuning_set(data, np.arange(len(data.ids)), impacts, cfg, seed)
    # The tuning set: each episode clean (a view of the store's readings), then each
    # handover's impact copy.
    copies = [w for w, _ in tuned if not np.shares_memory(w, data.wrench)]
    hand = [w for w, s in zip(cond.wrench, cond.impact_start, strict=True) if s is not None]
    assert len(copies) == len(hand) > 0
    for a, b in zip(copies, hand, strict=True):
        np.testing.assert_array_equal(a, b)


def test_sim2real_cuts_the_disturbance_recording_as_the_split_does(
    few_store: EpisodeStore,
) -> None:
    import scripts.sim2real as sim2real

    assert sim2real.share_disturbances is share_disturbances
    _, test = split_store(few_store, 0.2, 0, cut_disturbances=True)
    first, second = share_disturbances(few_store, ImpactConfig())
    held = test.select([e.episode_id for e in second])
    assert len(second) == 1 and held.episode(0).episode_id == second[0].episode_id
    np.testing.assert_array_equal(held.episode(0).wrench, second[0].wrench)
    np.testing.assert_array_equal(held.episode(0).joint_velocity, second[0].joint_velocity)


def test_training_and_push_share_the_baseline(few_store: EpisodeStore, force_result) -> None:
    data = prepare(few_store, parse_config(TrainConfig, FORCE))
    det = Detector(force_result.spec)
    for i in (0, 5):
        w = few_store.episode(i).wrench
        det.reset()
        for x in w[:50]:
            det.push(x)
        np.testing.assert_array_equal(det._baseline, data.baseline[i])
        by_hand = w[:50].astype(np.float64).sum(axis=0) / 50
        np.testing.assert_allclose(data.baseline[i], by_hand, rtol=1e-12)


def test_best_hold_prefers_the_shorter_hold_on_a_tie() -> None:
    scores = {1: 3.0, 5: 4.0, 10: 4.0, 25: 2.0}
    hold, result, every = best_hold([1, 5, 10, 25], lambda h: (scores[h], f"rule {h}"))
    assert (hold, result) == (5, "rule 5")
    assert list(every) == [1, 5, 10, 25]
