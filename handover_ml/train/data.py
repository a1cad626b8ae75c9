"""Training data: the episode store as the detectors' training reads it.

`prepare` turns a store into `TrainData` (readings, target labels, baselines, the
latest reading an augmented impact may reach); the helpers here gather windows,
augment them, and build the tuning set that every decision rule is tuned on.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from handover_core.errors import StoreError
from handover_ml.artifact import ArtifactSpec
from handover_ml.augment import (
    AugmentConfig,
    HoldConfig,
    Impact,
    augment_windows,
    hold_windows,
    inject_random_impact,
    still_noise,
    store_impacts,
    synthetic_impacts,
)
from handover_ml.detector import episode_baseline
from handover_ml.events import first_true, label_window_start, on_time_start
from handover_ml.pull import pull_onset
from handover_ml.store import EpisodeStore
from handover_ml.train.config import TargetConfig, TrainConfig
from handover_ml.windowing import WindowIndex, train_val_split


@dataclass(frozen=True)
class TrainData:
    store: EpisodeStore
    wrench: np.ndarray  # (N, 6) float32
    labels: np.ndarray
    offsets: np.ndarray
    baseline: np.ndarray  # (E, 6) float64 per episode
    limit: np.ndarray  # (E,) first episode reading an impact may not reach
    ids: list[str]
    kinds: list[str]
    releases: list[int | None]
    open_from: list[int | None]  # per episode its first open label (None: none)
    # per episode the noise its held pulls carry (None: no key press, or no held pulls)
    still_noise: list[np.ndarray | None]


def prepare(store: EpisodeStore, cfg: TrainConfig) -> TrainData:
    """The store as training reads it: readings, the target labels, per-episode facts."""
    if len(store.episodes) == 0:
        raise StoreError("the training store has no episodes")
    wrench = store.wrench()
    offs = store.offsets
    n = np.diff(offs)
    b = cfg.baseline_readings
    base = np.stack(
        [episode_baseline(wrench[o:e], b) for o, e in zip(offs[:-1], offs[1:], strict=True)]
    )
    releases = [None if pd.isna(r) else int(r) for r in store.episodes["release_index"]]
    rule = store.label_rule
    limit = np.array(
        [
            n[i] if r is None else on_time_start(r, rule.open_len, cfg.tuning.early_tol)
            for i, r in enumerate(releases)
        ],
        dtype=np.int64,
    )
    labels = target_labels(store, wrench, releases, cfg.target)
    return TrainData(
        store,
        wrench,
        labels,
        offs,
        base,
        limit,
        [str(x) for x in store.episodes["episode_id"]],
        [str(k) for k in store.episodes["kind"]],
        releases,
        [first_true(labels[o:e]) for o, e in zip(offs[:-1], offs[1:], strict=True)],
        [
            None
            if r is None or cfg.augment.hold.probability <= 0
            else still_noise(wrench[o : o + r + 1], r, cfg.augment.hold)
            for o, r in zip(offs[:-1], releases, strict=True)
        ],
    )


def target_labels(
    store: EpisodeStore, wrench: np.ndarray, releases: list[int | None], tc: TargetConfig
) -> np.ndarray:
    """Per reading what the learned detectors are trained to call "open" (`TargetConfig`):
    the store's labels, or the last `positive_readings` and, with `pull`, every reading
    from the pull onset to the release."""
    labels = store.labels()
    if tc.positive_readings is None and tc.pull is None:
        return labels
    p = tc.positive_readings or store.label_rule.open_len
    labels = np.zeros_like(labels)
    starts = recorded_pull_starts(store) if tc.pull_after_recorded_start else [0] * len(releases)
    for i, (o, r) in enumerate(zip(store.offsets[:-1], releases, strict=True)):
        if r is None:
            continue
        first = max(0, label_window_start(r, p))
        onset = (
            None if tc.pull is None else pull_onset(wrench[o : o + r + 1, :3], tc.pull, starts[i])
        )
        if onset is not None:
            first = min(first, onset)
        labels[o + first : o + r + 1] = 1
    return labels


def recorded_pull_starts(store: EpisodeStore) -> list[int]:
    """Per episode the first reading of its recorded pull (`t_pull_s`), 0 where none."""
    if "t_pull_s" not in store.episodes:
        return [0] * len(store.episodes)
    t = pd.to_numeric(store.episodes["t_pull_s"], errors="coerce").to_numpy(dtype=np.float64)
    return [0 if np.isnan(x) else int(np.ceil(x * store.rate_hz)) for x in t]


def split_episodes(data: TrainData, cfg: TrainConfig, seed: int) -> tuple[np.ndarray, np.ndarray]:
    n = len(data.ids)
    if n < 2:
        return np.arange(n), np.arange(0)
    return train_val_split(n, cfg.val_fraction, seed, data.kinds)


def episode_impacts(data: TrainData, episodes: np.ndarray, cfg: TrainConfig) -> list[Impact]:
    dist = [data.ids[i] for i in episodes if data.kinds[i] == "disturbance"]
    if not dist:
        return []
    return store_impacts(data.store.select(dist), cfg.impacts)


def gather(data: TrainData, index: WindowIndex, rows: np.ndarray, history: int) -> np.ndarray:
    """The last `history` readings of windows `rows` → (B, history, 6) float32."""
    end = index.start[rows] + index.length - 1
    return data.wrench[end[:, None] + np.arange(-history + 1, 1)[None, :]]


def local_start(data: TrainData, index: WindowIndex, rows: np.ndarray, history: int) -> np.ndarray:
    """The episode reading of the first row of each of `gather`'s windows."""
    return index.start[rows] + index.length - history - data.offsets[index.episode[rows]]


def augment_rows(
    data: TrainData,
    index: WindowIndex,
    rows: np.ndarray,
    windows: np.ndarray,
    impacts: Sequence[Impact],
    cfg: AugmentConfig,
    rng: np.random.Generator,
) -> np.ndarray:
    first = local_start(data, index, rows, windows.shape[1])
    limit = data.limit[index.episode[rows]]
    return augment_windows(windows, first, limit, impacts, cfg, rng)


def hold_rows(
    data: TrainData,
    index: WindowIndex,
    rows: np.ndarray,
    windows: np.ndarray,
    cfg: HoldConfig,
    rng: np.random.Generator,
) -> np.ndarray:
    ep = index.episode[rows]
    return hold_windows(
        windows,
        index.label[rows],
        [episode_wrench(data, int(i)) for i in ep],
        [data.releases[int(i)] for i in ep],
        [data.open_from[int(i)] for i in ep],
        data.baseline[ep],
        [data.still_noise[int(i)] for i in ep],
        cfg,
        data.store.rate_hz,
        rng,
    )


def episode_wrench(data: TrainData, i: int) -> np.ndarray:
    return data.wrench[data.offsets[i] : data.offsets[i + 1]]


def tuning_set(
    data: TrainData, episodes: np.ndarray, impacts: Sequence[Impact], cfg: TrainConfig, seed: int
) -> list[tuple[np.ndarray, int | None]]:
    """Episodes to tune thresholds on: each clean, and each handover with impacts
    (`tuning.impact_copies` copies, one impact each)."""
    rng = np.random.default_rng(seed + 7919)
    out: list[tuple[np.ndarray, int | None]] = []
    rule = data.store.label_rule
    for i in episodes:
        w = episode_wrench(data, int(i))
        out.append((w, data.releases[i]))
        if not impacts or data.kinds[i] != "handover":
            continue
        for _ in range(cfg.tuning.impact_copies):
            inj = inject_random_impact(
                w,
                data.releases[i],
                impacts,
                rng,
                rule.open_len,
                cfg.tuning.early_tol,
                cfg.impacts.earliest_start,
            )
            if inj is not None:
                out.append((inj[0], data.releases[i]))
    return out


def impact_pool(cut: list[Impact], cfg: TrainConfig, rate_hz: float, seed: int) -> list[Impact]:
    """The cut impacts plus `augment.synthetic` random ones drawn with `seed`."""
    if not cfg.augment.synthetic:
        return list(cut)
    rng = np.random.default_rng(seed)
    return list(cut) + synthetic_impacts(
        cfg.augment.synthetic, cfg.augment.synthetic_impacts, rate_hz, rng
    )


def learned_spec(
    cfg: TrainConfig,
    data: TrainData,
    train_pos: np.ndarray,
    val_pos: np.ndarray,
    metrics: dict[str, Any],
    clock: tuple[float, float],
    **kw: Any,
) -> ArtifactSpec:
    """A learned detector's spec before its decision rule is chosen: at the published
    threshold, its metrics closed with the wall and CPU time since `clock`
    (`time.perf_counter()`, `time.process_time()` at its start)."""
    metrics["train_time_s"] = time.perf_counter() - clock[0]
    metrics["train_cpu_s"] = time.process_time() - clock[1]
    return base_spec(
        cfg,
        data,
        train_pos,
        val_pos,
        threshold=cfg.published_threshold,
        published_threshold=cfg.published_threshold,
        metrics=metrics,
        **kw,
    )


def base_spec(
    cfg: TrainConfig, data: TrainData, train_pos: np.ndarray, val_pos: np.ndarray, **kw: Any
) -> ArtifactSpec:
    return ArtifactSpec(
        name=cfg.name,
        rate_hz=data.store.rate_hz,
        label_rule=data.store.label_rule,
        window=cfg.window,
        baseline_readings=cfg.baseline_readings,
        train_config=cfg.model_dump(mode="json"),
        data_fingerprint=data.store.fingerprint(),
        train_episodes=[data.ids[i] for i in train_pos],
        val_episodes=[data.ids[i] for i in val_pos],
        **({"decision_period": cfg.decision_period} | kw),
    )
