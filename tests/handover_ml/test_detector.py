"""The streaming detector: decisions equal the batch evaluation's, the ring buffer holds
the last readings, bad readings get our error."""

from __future__ import annotations

import numpy as np
import pytest

from handover_core.errors import ArtifactError, InputError
from handover_ml.augment import ImpactConfig, inject_impact, store_impacts
from handover_ml.detector import Detector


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


# Every kind of detector, each on its own scoring path: the thresholds (no baseline, and
# F0), the streaming LSTM (W0 reference; the window's own, with the force-change channel;
# an ensemble holding over two decisions), the LSTM scored a window at a time by torch,
# and the trees.
KINDS = [
    "fz-threshold",
    "force-threshold",
    "lstm",
    "lstm-window-start",
    "lstm-ensemble",
    "lstm-torch",
    "gbt",
]
# Whether the kind's score reads the episode's baseline: by hand, from the scores' definitions.
READS_BASELINE = {
    "fz-threshold": False,
    "force-threshold": True,
    "lstm": True,
    "lstm-window-start": False,
    "lstm-ensemble": True,
    "lstm-torch": True,
    "gbt": True,
}


def _detector(kind, request, threshold=None) -> Detector:
    if kind in ("fz-threshold", "force-threshold"):
        return Detector.load(kind, threshold=threshold)
    if kind == "gbt":
        res = request.getfixturevalue("gbt_result")
        return Detector(res.spec, res.weights, threshold=threshold)
    name = {"lstm-window-start": "lstm_cross_fit_result", "lstm-ensemble": "lstm_ensemble_result"}
    res = request.getfixturevalue(name.get(kind, "lstm_result"))
    spec = res.spec
    if kind == "lstm-window-start":
        lstm = spec.lstm.model_copy(update={"reference": "window_start"})
        spec = spec.model_copy(update={"lstm": lstm})
    if kind == "lstm-ensemble":
        spec = spec.model_copy(update={"hold_decisions": 2})
    if kind == "lstm-torch":  # a period other than the pooling: no streaming LSTM
        spec = spec.model_copy(update={"decision_period": 20})
    det = Detector(spec, res.weights, threshold=threshold)
    assert (det._streaming is None) == (kind == "lstm-torch")
    assert det._reads_baseline == READS_BASELINE[kind]
    return det


def _held_over(raw: np.ndarray, at: np.ndarray, hold: int, threshold: float) -> np.ndarray:
    """The decision rule by hand (docs/detectors.md, "Decision rules"): open at a decision
    whose score and the `hold` - 1 decisions' before it are all over the threshold; a
    decision without a score (NaN) is not over it."""
    want = np.zeros(len(raw), dtype=bool)
    run = 0
    for i in at:
        run = run + 1 if raw[i] > threshold else 0
        want[i] = run >= hold
    return want


def _releasing(kind, request, w: np.ndarray) -> tuple[Detector, int]:
    """The kind's detector with a threshold that releases on `w` at a reading r whose
    window starts after the baseline's readings, and r.

    The threshold lies midway in the widest gap between the scores above all those
    before, so that the streaming LSTM's float32 rounding (1e-6) cannot move a decision.
    """
    det = _detector(kind, request)
    h, b = det.history, det.baseline_readings
    at = det.decision_readings(len(w))
    v = det.scores(w)[at]
    early = np.nanmax(v[at <= h + b - 1])
    cand = np.r_[early, np.unique(v[(at > h + b - 1) & (v > early)])]
    k = int(np.argmax(np.diff(cand)))
    assert cand[k + 1] - cand[k] > 1e-5
    det = _detector(kind, request, threshold=float(0.5 * (cand[k] + cand[k + 1])))
    r = det.first_release(w)
    assert r is not None and r - h + 1 >= b
    return det, r


@pytest.mark.parametrize("bad", [np.nan, np.inf])
@pytest.mark.parametrize("where", ["last", "middle", "oldest", "baseline"])
@pytest.mark.parametrize("kind", KINDS)
def test_a_nonfinite_reading_never_releases(few_store, request, kind, where, bad) -> None:
    """A real handover that releases at r, with one reading made non-finite: r itself,
    one in the middle or at the start of r's window (one channel each), or one of the
    baseline's readings. No release while it is in the window; the clean stream's
    decisions elsewhere; for a detector that reads the baseline, none after a bad one."""
    w = few_store.episode(10).wrench  # the shortest handover
    det, r = _releasing(kind, request, w)
    h = det.history
    m, channel = {"last": (r, 2), "middle": (r - h // 2, 4), "oldest": (r - h + 1, 0)}.get(
        where, (det.baseline_readings // 2, 1)
    )
    # The decisions the rule leaves: the clean stream's, but none that rest on reading m.
    at = det.decision_readings(len(w))
    raw = det.raw_scores(w)
    rests = (at >= m) & (at - h < m)
    if m < det.baseline_readings and READS_BASELINE[kind]:
        rests[:] = True
    raw[at[rests]] = np.nan
    want = _held_over(raw, at, det.hold, det.threshold)

    w = w.copy()
    w[m, channel] = bad
    dec, prob = _stream(det, w)
    assert not dec[m : m + h].any() and (where == "baseline" or not dec[r])
    np.testing.assert_array_equal(dec, want)
    assert np.isnan(prob[at[rests]]).all()
    assert det.nonfinite_readings == 1
    # The batch evaluation takes the same decisions.
    np.testing.assert_array_equal(det.decisions(w), want)
    if where == "baseline":
        assert dec.any() != READS_BASELINE[kind]


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("kind", KINDS)
def test_a_stream_of_nonfinite_readings_never_releases(request, kind, bad) -> None:
    # Threshold -inf: any score at all would open.
    det = _detector(kind, request, threshold=-np.inf)
    w = np.full((det.min_readings + 300, 6), bad, dtype=np.float32)
    dec, prob = _stream(det, w)
    assert not dec.any() and np.isnan(prob).all()
    assert det.decisions_taken == len(det.decision_readings(len(w))) > 0
    assert det.nonfinite_readings == len(w)
    assert not det.decisions(w).any()


@pytest.mark.parametrize("kind", KINDS)
def test_decisions_come_back_a_window_after_the_last_nonfinite_reading(request, kind) -> None:
    """Threshold -inf, so that every decision with a score opens: after a run of bad
    readings, the first to open is the first decision a whole window after the run's
    last reading (and the hold's decisions before it)."""
    det = _detector(kind, request, threshold=-np.inf)
    h = det.history
    start = det.min_readings + 3 * det.decision_period + 7  # off the decision grid
    w = np.zeros((start + 3 * h + 100, 6), dtype=np.float32)
    w[:, 2] = -5.0  # an object's weight
    w[start : start + 40, 3] = np.nan
    w[start + 40] = np.inf
    last = start + 40
    at = det.decision_readings(len(w))
    scored = (at < start) | (at - last >= h)
    opens = np.zeros(len(w), dtype=bool)
    opens[at[det.hold - 1 :]] = np.lib.stride_tricks.sliding_window_view(scored, det.hold).all(
        axis=1
    )
    dec, prob = _stream(det, w)
    np.testing.assert_array_equal(dec, opens)
    assert opens[:start].any() and opens[last + h :].any() and not opens[start : last + h].any()
    np.testing.assert_array_equal(np.isnan(prob[at]), ~scored)
    np.testing.assert_array_equal(det.decisions(w), opens)
