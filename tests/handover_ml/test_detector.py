"""The streaming detector: decisions equal the batch evaluation's, the ring buffer holds
the last readings, bad readings get our error."""

from __future__ import annotations

import numpy as np
import pytest

from handover_ml.augment import ImpactConfig, inject_impact, store_impacts
from handover_ml.detector import Detector
from handover_ml.errors import ArtifactError, InputError


def _stream(det: Detector, wrench: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    det.reset()
    dec, prob = [], []
    for row in wrench:
        dec.append(det.push(row))
        prob.append(det.probability)
    return np.array(dec), np.array(prob)


def _episodes(store):
    """A clean handover and the same one with a real impact injected before the pull."""
    ep = store.episode(3)
    imp = store_impacts(store, ImpactConfig())[1]
    inj, _ = inject_impact(
        ep.wrench, ep.release_index, imp, np.random.default_rng(0), 100, 250, 500, scale=2.0
    )
    return [ep.wrench, inj]


@pytest.mark.parametrize("kind", ["fz-threshold", "force-threshold", "lstm", "gbt"])
def test_streaming_equals_batch(kind, few_store, lstm_result, gbt_result) -> None:
    if kind == "lstm":
        det = Detector(lstm_result.spec, lstm_result.weights)
    elif kind == "gbt":
        det = Detector(gbt_result.spec, gbt_result.weights)
    else:
        det = Detector.load(kind)
    for w in _episodes(few_store):
        batch_scores = det.raw_scores(w)
        batch_dec = det.decisions(w)
        dec, prob = _stream(det, w)
        np.testing.assert_array_equal(dec, batch_dec)
        decided = ~np.isnan(batch_scores)
        assert decided.sum() == len(det.decision_readings(len(w))) > 0
        # `probability` holds the last score: equal at the decision readings.
        np.testing.assert_allclose(prob[decided], batch_scores[decided], rtol=0, atol=1e-6)
        assert np.isnan(prob[: det.min_readings - 1]).all()
    # A threshold the scores cross gives releases, so the equality above is not vacuous.
    if kind in ("lstm", "gbt"):
        w = _episodes(few_store)[0]
        s = det.scores(w)
        # Between two scores near the median, where they are furthest apart: the
        # streaming LSTM computes its scores in another order (float32, within 1e-6),
        # so a threshold equal to a score would test rounding, not the decisions.
        v = np.unique(s[~np.isnan(s)])
        lo, hi = int(0.4 * len(v)), max(int(0.6 * len(v)), int(0.4 * len(v)) + 1)
        k = lo + int(np.argmax(np.diff(v[lo : hi + 1])))
        assert v[k + 1] - v[k] > 1e-5
        mid = float(0.5 * (v[k] + v[k + 1]))
        det2 = Detector(
            det.spec, lstm_result.weights if kind == "lstm" else gbt_result.weights, threshold=mid
        )
        d2, _ = _stream(det2, w)
        assert d2.any() and (d2 == det2.decisions(w)).all()


def test_hold_over_decisions_streams_like_batch(few_store, lstm_result) -> None:
    spec = lstm_result.spec.model_copy(update={"hold_decisions": 3})
    w = _episodes(few_store)[1]
    raw = Detector(spec, lstm_result.weights).raw_scores(w)
    # A threshold between the scores, so that some decisions open and some do not.
    theta = float(np.nanpercentile(raw, 60))
    det = Detector(spec, lstm_result.weights, threshold=theta)
    dec, _ = _stream(det, w)
    np.testing.assert_array_equal(dec, det.decisions(w))
    # By hand: open at a decision when it and the two before scored above θ.
    at = det.decision_readings(len(w))
    above = raw[at] > theta
    expect = np.zeros(len(w), dtype=bool)
    expect[at[2:]] = above[2:] & above[1:-1] & above[:-2]
    np.testing.assert_array_equal(dec, expect)
    assert 0 < dec.sum() < len(at)


def test_force_threshold_rule_by_hand() -> None:
    det = Detector.load("force-threshold")  # F0 over 50 readings, τ 8 N, hold 25
    assert (det.baseline_readings, det.threshold, det.history) == (50, 8.0, 25)
    w = np.zeros((300, 6), dtype=np.float32)
    w[:, 2] = -3.0  # the object's weight: cancelled by F0
    w[100:124, 0] = 9.0  # 24 readings above 8 N: one short of the hold
    w[200:, 1] = 9.0  # from 200 on: opens at the 25th reading above, 224
    d, _ = _stream(det, w)
    assert np.flatnonzero(d).tolist() == list(range(224, 300))
    assert det.first_release(w) == 224


def test_fz_threshold_is_the_published_rule() -> None:
    det = Detector.load("fz-threshold")
    w = np.zeros((10, 6), dtype=np.float32)
    w[6, 2] = 10.0  # not above 10 N
    w[7, 2] = 10.5
    d, p = _stream(det, w)
    assert np.flatnonzero(d).tolist() == [7]
    assert p[7] == 10.5


def test_ring_buffer_view_holds_the_last_readings() -> None:
    det = Detector.load("force-threshold")
    for k in range(137):
        det.push([k, 0, 0, 0, 0, 0])
    i = (det._n - 1) % det.history
    view = det._buf[i + 1 : i + 1 + det.history, 0]
    assert view.tolist() == list(range(137 - 25, 137))


def test_push_rejects_a_bad_reading() -> None:
    det = Detector.load("fz-threshold")
    with pytest.raises(InputError, match="six numbers"):
        det.push([1.0, 2.0, 3.0])


def test_nan_reading_never_opens() -> None:
    det = Detector.load("fz-threshold")
    assert det.push([0, 0, float("nan"), 0, 0, 0]) is False


def test_unknown_builtin_name() -> None:
    with pytest.raises(ArtifactError, match="no such detector artifact"):
        Detector.load("fz-treshold")


@pytest.mark.parametrize("reference", ["episode_start", "window_start", "none"])
@pytest.mark.parametrize("model", ["lstm_result", "lstm_cross_fit_result", "lstm_ensemble_result"])
def test_streaming_lstm_gives_the_batch_scores(few_store, request, model, reference) -> None:
    # Decision period = pooling: every window's LSTM steps run as its pooled steps come;
    # with the force-change channel too (lstm_cross_fit_result), and for an ensemble.
    lstm_result = request.getfixturevalue(model)
    lstm = lstm_result.spec.lstm.model_copy(update={"reference": reference})
    spec = lstm_result.spec.model_copy(update={"lstm": lstm})
    det = Detector(spec, lstm_result.weights)
    assert det._streaming is not None
    w = _episodes(few_store)[1]
    batch = det.raw_scores(w)
    _, prob = _stream(det, w)
    at = det.decision_readings(len(w))
    np.testing.assert_allclose(prob[at], batch[at], rtol=0, atol=1e-6)
    # A period other than the pooling keeps the whole-window path.
    other = Detector(spec.model_copy(update={"decision_period": 5}), lstm_result.weights)
    assert other._streaming is None


def test_streaming_lstm_spreads_a_periods_work_over_its_readings(
    few_store, lstm_ensemble_result
) -> None:
    # 50 windows take each pooled step: no reading steps more than `chunk` of them, and
    # every decided window is up to date when its decision comes (nothing left to run).
    det = Detector(lstm_ensemble_result.spec, lstm_ensemble_result.weights)
    st = det._streaming
    assert st is not None and (st.steps, st.chunk) == (50, 6)
    rows: list[int] = []
    cell = st._cell

    def counted(h, c, xw):
        rows.append(h.shape[1])
        return cell(h, c, xw)

    decide = st.decide
    in_decide: list[int] = []

    def counted_decide(n):
        k = len(rows)
        p = decide(n)
        in_decide.append(len(rows) - k)
        return p

    st._cell, st.decide = counted, counted_decide
    w = _episodes(few_store)[1]
    per_reading = []
    det.reset()
    for row in w:
        rows.clear()
        det.push(row)
        per_reading.append(sum(rows))
    assert len(in_decide) == len(det.decision_readings(len(w))) and not any(in_decide)
    per_reading = np.array(per_reading)
    assert per_reading.max() == st.chunk
    # The work is the batched step's: every live window once per pooled step.
    steps = (len(w) - st.offset) // st.pool
    assert per_reading.sum() == sum(min(s + 1, st.steps) for s in range(steps))


@pytest.mark.parametrize(
    ("length", "baseline", "reference", "ref_readings"),
    [
        (60, 50, "episode_start", 50),  # the baseline is known after the first windows start
        (60, 75, "episode_start", 50),  # the baseline needs more readings than a window:
        (60, 5, "none", 50),  # windows start off the reading grid (offset 5)
        (60, 50, "window_start", 25),  # a window's reference spans 2.5 pooled steps
        (60, 50, "window_start", 60),  # ... or the whole window
        (60, 0, "window_start", 1),
        # 20 pooled steps, 3 windows a reading: a reading's windows wrap around the rows.
        (200, 150, "episode_start", 50),
        (200, 50, "window_start", 60),
        (250, 5, "none", 50),
    ],
)
def test_streaming_lstm_for_every_alignment(
    few_store, lstm_result, length, baseline, reference, ref_readings
) -> None:
    # The weights fit any window length; the decision grid, the first window's start
    # and the reference's delay change with it, and the stream must follow each.
    lstm = lstm_result.spec.lstm.model_copy(
        update={"reference": reference, "reference_readings": ref_readings}
    )
    window = lstm_result.spec.window.model_copy(update={"sequence_length": length})
    spec = lstm_result.spec.model_copy(
        update={"lstm": lstm, "window": window, "baseline_readings": baseline}
    )
    det = Detector(spec, lstm_result.weights)
    assert det._streaming is not None
    assert det._streaming.offset == max(length, baseline) % 10
    w = _episodes(few_store)[1][: 340 + length].copy()
    w[230, 4] = np.nan  # the windows that hold it score NaN, the later ones recover
    batch = det.raw_scores(w)
    _, prob = _stream(det, w)
    at = det.decision_readings(len(w))
    holds_nan = (at >= 230) & (at - length + 1 <= 230)
    np.testing.assert_array_equal(np.isnan(batch[at]), holds_nan)
    np.testing.assert_allclose(prob[at], batch[at], rtol=0, atol=1e-6)
    # Twice: reset forgets the episode.
    _, again = _stream(det, w)
    np.testing.assert_array_equal(again, prob)
