"""Window index, episode-grouped splits and balancing."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from handover_core.errors import ConfigError
from handover_ml.config import WindowConfig
from handover_ml.windowing import (
    balance,
    build_window_index,
    gather,
    grouped_kfold,
    leave_one_object_out,
    train_val_split,
    windows_per_episode,
)


def _episodes(lengths: list[int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    offsets = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
    labels = np.zeros(offsets[-1], dtype=np.int8)
    for lo, hi in zip(offsets[:-1], offsets[1:], strict=True):
        labels[max(lo, hi - 7) : hi] = 1
    # Each row stores its own (episode, position) so windows can be checked exactly.
    data = (
        np.concatenate(
            [np.stack([np.full(n, e), np.arange(n)], axis=1) for e, n in enumerate(lengths)]
        )
        if lengths
        else np.zeros((0, 2))
    )
    return offsets, labels, data


@settings(max_examples=200, deadline=None)
@given(
    lengths=st.lists(st.integers(0, 400), min_size=1, max_size=8),
    length=st.integers(1, 120),
    stride=st.integers(1, 30),
)
def test_window_index_counts_and_contents(lengths, length, stride) -> None:
    cfg = WindowConfig(sequence_length=length, stride=stride)
    offsets, labels, data = _episodes(lengths)
    index = build_window_index(offsets, labels, cfg)
    expected = [(n - length) // stride + 1 if n >= length else 0 for n in lengths]
    assert len(index) == sum(expected)
    assert [windows_per_episode(n, cfg) for n in lengths] == expected
    assert np.bincount(index.episode, minlength=len(lengths)).tolist() == expected
    if len(index):
        w = gather(data, index, np.arange(len(index)))
        # A window never crosses an episode, starts at a multiple of the stride and
        # carries the label of its last reading.
        assert (w[:, :, 0] == index.episode[:, None]).all()
        assert (w[:, 0, 1] % stride == 0).all()
        assert (np.diff(w[:, :, 1], axis=1) == 1).all()
        assert (index.label == labels[index.end]).all()


def test_window_index_is_a_view_not_a_copy() -> None:
    offsets, labels, _ = _episodes([5000, 4000])
    index = build_window_index(offsets, labels, WindowConfig())
    # Three int arrays per window: O(windows), never O(windows × 500).
    assert index.start.nbytes + index.episode.nbytes + index.label.nbytes == len(index) * 13
    assert len(index) == (5000 - 500) // 10 + 1 + (4000 - 500) // 10 + 1 == 802


def test_real_windows_per_episode(real_store) -> None:
    index = build_window_index(real_store.offsets, real_store.labels(), WindowConfig())
    n = real_store.episodes["n_samples"].to_numpy()
    assert np.bincount(index.episode).tolist() == ((n - 500) // 10 + 1).tolist()
    # The last 100 readings are 1: exactly 10 windows of stride 10 end inside them.
    handover = (real_store.episodes["kind"] == "handover").to_numpy()
    pos = np.bincount(index.episode, weights=index.label, minlength=len(n))
    assert (pos[handover] == 10).all() and (pos[~handover] == 0).all()


def test_grouped_kfold_each_episode_tested_once() -> None:
    folds = list(grouped_kfold(23, 5, seed=7))
    assert len(folds) == 5
    tested = np.concatenate([test for _, test in folds])
    assert sorted(tested.tolist()) == list(range(23))
    for train, test in folds:
        assert not set(train) & set(test)
        assert len(train) + len(test) == 23
        assert len(test) in (4, 5)
    again = list(grouped_kfold(23, 5, seed=7))
    assert all((a[1] == b[1]).all() for a, b in zip(folds, again, strict=True))
    other = list(grouped_kfold(23, 5, seed=8))
    assert any(
        (a[1] != b[1]).any() for a, b in zip(folds, other, strict=True) if len(a[1]) == len(b[1])
    )


def test_grouped_kfold_rejects_impossible_k() -> None:
    with pytest.raises(ConfigError, match="n_splits=1"):
        list(grouped_kfold(10, 1, seed=0))
    with pytest.raises(ConfigError, match="n_splits=11"):
        list(grouped_kfold(10, 11, seed=0))


def test_windows_of_a_split_never_share_an_episode(real_store) -> None:
    index = build_window_index(real_store.offsets, real_store.labels(), WindowConfig())
    for train, test in grouped_kfold(len(real_store.episodes), 5, seed=0):
        a, b = index.for_episodes(train), index.for_episodes(test)
        assert len(a) + len(b) == len(index)
        assert not set(np.unique(a.episode)) & set(np.unique(b.episode))


def test_leave_one_object_out() -> None:
    objects = ["pliers", "box", None, "pliers", "wrench", "box"]
    splits = list(leave_one_object_out(objects))
    assert [name for name, _, _ in splits] == ["box", "pliers", "wrench"]
    name, train, test = splits[0]
    assert test.tolist() == [1, 5] and train.tolist() == [0, 2, 3, 4]
    with pytest.raises(ConfigError):
        list(leave_one_object_out(["box", None]))


def test_train_val_split_stratified_by_kind() -> None:
    kinds = ["handover"] * 20 + ["disturbance"] * 3
    train, val = train_val_split(23, 0.2, seed=1, kinds=kinds)
    assert len(val) == 4 + 1 and len(train) == 16 + 2
    assert sorted(np.concatenate([train, val]).tolist()) == list(range(23))
    assert sum(kinds[i] == "disturbance" for i in val) == 1
    train1, val1 = train_val_split(23, 0.2, seed=1, kinds=kinds)
    assert (val1 == val).all()
    # A lone disturbance episode stays in training.
    train, val = train_val_split(5, 0.5, seed=0, kinds=["h"] * 4 + ["d"])
    assert 4 in train and len(val) == 2


@settings(max_examples=100, deadline=None)
@given(
    n0=st.integers(1, 300),
    n1=st.integers(1, 300),
    strategies=st.lists(
        st.sampled_from(["weighted_loss", "oversampling", "undersampling"]), unique=True
    ),
    seed=st.integers(0, 2**16),
)
def test_balance_rules(n0, n1, strategies, seed) -> None:
    rng = np.random.default_rng(seed)
    labels = rng.permutation(np.r_[np.zeros(n0, np.int8), np.ones(n1, np.int8)])
    out = balance(labels, strategies, seed)
    counts = np.bincount(labels[out.rows], minlength=2)
    over, under = "oversampling" in strategies, "undersampling" in strategies
    if over and under:
        assert counts.tolist() == [round((n0 + n1) / 2)] * 2
    elif over:
        assert counts.tolist() == [max(n0, n1)] * 2
    elif under:
        assert counts.tolist() == [min(n0, n1)] * 2
        assert len(np.unique(out.rows)) == len(out.rows)  # no repeats when undersampling
    else:
        assert out.rows.tolist() == list(range(n0 + n1))
    if "weighted_loss" in strategies:
        # Weighted classes contribute equally to the loss.
        assert out.class_weight[0] * counts[0] == pytest.approx(out.class_weight[1] * counts[1])
    else:
        assert out.class_weight.tolist() == [1.0, 1.0]
    assert out.rows.dtype.kind == "i" and out.rows.max() < n0 + n1


def test_balance_exact_small_case() -> None:
    labels = np.array([0, 0, 0, 0, 0, 0, 1, 1], dtype=np.int8)
    out = balance(labels, ["weighted_loss"], seed=0)
    assert out.class_weight.tolist() == [8 / 12, 8 / 4]
    out = balance(labels, ["undersampling"], seed=0)
    assert sorted(labels[out.rows].tolist()) == [0, 0, 1, 1]
    with pytest.raises(ConfigError, match="unknown balance strategy"):
        balance(labels, ["smote"], seed=0)
