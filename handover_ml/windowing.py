"""Windows, episode-grouped splits and class balancing.

A window is the `sequence_length` readings ending at one reading of an episode; its
label is the label of that last reading (paper Sec. V). Windows are kept as an index
(start row, label, episode) into the store's contiguous arrays, never as copies:
memory stays O(total readings); `gather` materializes only the batch asked for.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np
from sklearn.model_selection import GroupKFold, LeaveOneGroupOut

from handover_core.errors import ConfigError
from handover_ml.config import WindowConfig

BALANCE_STRATEGIES = ("weighted_loss", "oversampling", "undersampling")


def windows_per_episode(n_samples: int, cfg: WindowConfig) -> int:
    """floor((n - L) / S) + 1 for n >= L, else 0."""
    if n_samples < cfg.sequence_length:
        return 0
    return (n_samples - cfg.sequence_length) // cfg.stride + 1


@dataclass(frozen=True)
class WindowIndex:
    """Window `k` covers rows `start[k] : start[k] + length` of the store arrays."""

    start: np.ndarray  # int64 global row of the first reading
    episode: np.ndarray  # int32 position of the episode in the episode table
    label: np.ndarray  # int8 label of the window's last reading
    length: int

    def __len__(self) -> int:
        return int(self.start.shape[0])

    @property
    def end(self) -> np.ndarray:
        """Global row of each window's last reading."""
        return self.start + (self.length - 1)

    def subset(self, keep: np.ndarray) -> WindowIndex:
        return WindowIndex(self.start[keep], self.episode[keep], self.label[keep], self.length)

    def for_episodes(self, episodes: np.ndarray) -> WindowIndex:
        """Windows of the given episode positions."""
        return self.subset(np.isin(self.episode, episodes))


def build_window_index(offsets: np.ndarray, labels: np.ndarray, cfg: WindowConfig) -> WindowIndex:
    """Index every window of every episode; `offsets` has len(episodes) + 1 entries."""
    offsets = np.asarray(offsets, dtype=np.int64)
    lengths = np.diff(offsets)
    counts = np.where(
        lengths >= cfg.sequence_length, (lengths - cfg.sequence_length) // cfg.stride + 1, 0
    )
    episode = np.repeat(np.arange(len(lengths), dtype=np.int32), counts)
    # Position of each window inside its episode: 0, 1, ... counts[e]-1.
    first = np.concatenate([[0], np.cumsum(counts)[:-1]])
    local = np.arange(int(counts.sum()), dtype=np.int64) - np.repeat(first, counts)
    start = offsets[:-1][episode] + local * cfg.stride
    label = np.asarray(labels)[start + cfg.sequence_length - 1].astype(np.int8)
    return WindowIndex(start=start, episode=episode, label=label, length=cfg.sequence_length)


def gather(data: np.ndarray, index: WindowIndex, rows: np.ndarray) -> np.ndarray:
    """Materialize windows `rows` of `index` from `data` (N, C) → (len(rows), L, C)."""
    starts = index.start[np.asarray(rows)]
    return data[starts[:, None] + np.arange(index.length)[None, :]]


def grouped_kfold(
    n_episodes: int, n_splits: int, seed: int
) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """Seeded k-fold over episode positions: every episode is tested exactly once."""
    if not 2 <= n_splits <= n_episodes:
        raise ConfigError(f"n_splits={n_splits} needs 2 <= n_splits <= {n_episodes} episodes")
    rng = np.random.default_rng(seed)
    # GroupKFold balances fold sizes deterministically; shuffling the episode order
    # first makes the assignment seeded without depending on scikit-learn's version.
    perm = rng.permutation(n_episodes)
    groups = np.arange(n_episodes)
    for train, test in GroupKFold(n_splits=n_splits).split(groups, groups=groups):
        yield np.sort(perm[train]), np.sort(perm[test])


def leave_one_object_out(
    objects: Sequence[str | None],
) -> Iterator[tuple[str, np.ndarray, np.ndarray]]:
    """One split per object: its episodes are the test set. Unknown objects stay in train."""
    objs = np.array(["" if o is None else str(o) for o in objects])
    known = objs != ""
    if len(set(objs[known])) < 2:
        raise ConfigError("leave-one-object-out needs episodes of at least two objects")
    pos = np.arange(len(objs))
    for _, test in LeaveOneGroupOut().split(pos[known], groups=objs[known]):
        test_pos = pos[known][test]
        name = objs[test_pos[0]]
        yield name, np.setdiff1d(pos, test_pos), test_pos


def train_val_split(
    n_episodes: int, val_fraction: float, seed: int, kinds: Sequence[str] | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Seeded episode split; with `kinds`, each kind is split separately (stratified)."""
    if not 0.0 < val_fraction < 1.0:
        raise ConfigError(f"val_fraction must be in (0, 1), got {val_fraction}")
    rng = np.random.default_rng(seed)
    kinds_arr = np.array(kinds if kinds is not None else ["all"] * n_episodes)
    train, val = [], []
    for k in sorted(set(kinds_arr)):
        pos = np.flatnonzero(kinds_arr == k)
        pos = pos[rng.permutation(len(pos))]
        # At least one episode of each kind on both sides; a lone episode trains.
        n_val = int(round(val_fraction * len(pos)))
        n_val = min(max(n_val, 1), len(pos) - 1) if len(pos) >= 2 else 0
        val.append(pos[:n_val])
        train.append(pos[n_val:])
    return np.sort(np.concatenate(train)), np.sort(np.concatenate(val))


@dataclass(frozen=True)
class Balanced:
    """Training window positions to draw (with repeats) and per-class loss weights."""

    rows: np.ndarray  # positions into the training WindowIndex
    class_weight: np.ndarray  # (2,) float, weight of class 0 and class 1 in the loss


def balance(labels: np.ndarray, strategies: Sequence[str], seed: int) -> Balanced:
    """Balance the two classes of the training windows by index sampling.

    - ``oversampling`` alone: draw the minority with replacement up to the majority count.
    - ``undersampling`` alone: draw the majority without replacement down to the minority.
    - both: meet in the middle, each class to the mean of the two counts.
    - ``weighted_loss``: inverse-frequency class weights of the (re)sampled set,
      n / (2 n_c); after resampling to equal counts these are 1.
    No strategy: every window once, unit weights. Never copies window data.
    """
    unknown = [s for s in strategies if s not in BALANCE_STRATEGIES]
    if unknown:
        raise ConfigError(f"unknown balance strategy {unknown}; choose from {BALANCE_STRATEGIES}")
    labels = np.asarray(labels)
    rng = np.random.default_rng(seed)
    by_class = [np.flatnonzero(labels == c) for c in (0, 1)]
    counts = [len(p) for p in by_class]
    rows = np.arange(len(labels))
    over, under = "oversampling" in strategies, "undersampling" in strategies
    if (over or under) and min(counts) > 0:
        if over and under:
            target = [int(round(np.mean(counts)))] * 2
        elif over:
            target = [max(counts)] * 2
        else:
            target = [min(counts)] * 2
        parts = []
        for pos, n_target in zip(by_class, target, strict=True):
            replace = n_target > len(pos)
            parts.append(rng.choice(pos, size=n_target, replace=replace))
        rows = np.sort(np.concatenate(parts))
    weight = np.ones(2)
    if "weighted_loss" in strategies:
        sampled = np.bincount(labels[rows], minlength=2).astype(float)
        present = sampled > 0
        weight[present] = sampled.sum() / (2.0 * sampled[present])
    return Balanced(rows=rows, class_weight=weight)
