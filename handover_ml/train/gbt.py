"""`gbt-features`: hand-made window features and gradient-boosted trees.

The training windows (plus `gbt.augmented_windows` copies with an impact added) are
turned into features (`handover_ml.features`) and fitted with scikit-learn's
HistGradientBoostingClassifier, with balanced class weights; the trees are then kept
as plain arrays (`handover_ml.trees.TreeEnsemble`) that the detector evaluates.
"""

from __future__ import annotations

import logging
import time
from typing import Any

import numpy as np
from sklearn.ensemble import HistGradientBoostingClassifier

from handover_ml.augment import Impact
from handover_ml.features import window_features
from handover_ml.train.config import TrainConfig
from handover_ml.train.data import (
    TrainData,
    augment_rows,
    episode_impacts,
    gather,
    impact_pool,
    learned_spec,
)
from handover_ml.train.result import Fit, TrainRun, val_metrics
from handover_ml.trees import TreeEnsemble
from handover_ml.windowing import WindowIndex, build_window_index

log = logging.getLogger(__name__)

# Windows turned into features at a time (bounds the memory of one gather).
FEATURE_CHUNK = 4096


def _features(
    data: TrainData,
    cfg: TrainConfig,
    index: WindowIndex,
    rows: np.ndarray,
    impacts: list[Impact] | None = None,
    rng: np.random.Generator | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Features of windows `rows` of `index`, and the rows they are of. With `impacts`,
    each window gets one (`augment_rows` at probability 1); those with no room drop."""
    out, keep = [], []
    h = cfg.features.history
    aug_cfg = cfg.augment.model_copy(update={"probability": 1.0})
    for k in range(0, len(rows), FEATURE_CHUNK):
        r = rows[k : k + FEATURE_CHUNK]
        w = gather(data, index, r, h).copy()
        if impacts is not None:
            assert rng is not None
            hit = augment_rows(data, index, r, w, impacts, aug_cfg, rng)
            w, r = w[hit], r[hit]
            keep.append(r)
        base = data.baseline[index.episode[r]]
        out.append(window_features(w, base, cfg.features, data.store.rate_hz))
    x = np.concatenate(out) if out else np.zeros((0, len(cfg.features.names())))
    return x, (np.concatenate(keep) if impacts is not None and keep else rows)


def _classifier(cfg: TrainConfig, seed: int) -> HistGradientBoostingClassifier:
    weighted = bool({"weighted_loss", "oversampling", "undersampling"} & set(cfg.balance))
    return HistGradientBoostingClassifier(
        max_iter=cfg.gbt.max_iter,
        learning_rate=cfg.gbt.learning_rate,
        max_leaf_nodes=cfg.gbt.max_leaf_nodes,
        min_samples_leaf=cfg.gbt.min_samples_leaf,
        l2_regularization=cfg.gbt.l2_regularization,
        class_weight="balanced" if weighted else None,
        early_stopping=False,
        random_state=seed,
    )


def fit_gbt(
    data: TrainData,
    cfg: TrainConfig,
    seed: int,
    run: TrainRun,
    train_pos: np.ndarray,
    val_pos: np.ndarray,
) -> Fit:
    clock = time.perf_counter(), time.process_time()
    impacts = episode_impacts(data, train_pos, cfg)
    pool = impact_pool(impacts, cfg, data.store.rate_hz, seed + 1)
    index = build_window_index(data.offsets, data.labels, cfg.window)
    tr = index.for_episodes(train_pos)
    rng = np.random.default_rng(seed)
    rows = np.arange(len(tr))
    x, _ = _features(data, cfg, tr, rows)
    y = tr.label[rows].astype(int)
    if cfg.augment.impacts and pool and cfg.gbt.augmented_windows:
        pick = rng.choice(rows, size=min(cfg.gbt.augmented_windows, len(rows)), replace=False)
        xa, kept = _features(data, cfg, tr, np.sort(pick), impacts, rng)
        x, y = np.concatenate([x, xa]), np.concatenate([y, tr.label[kept].astype(int)])
    log.info(
        "gbt-features: %d training windows (%d positive), %d features",
        len(y),
        int(y.sum()),
        x.shape[1],
    )
    clf = _classifier(cfg, seed)
    clf.fit(x, y)
    trees = TreeEnsemble.from_sklearn(clf)
    metrics: dict[str, Any] = {
        "train_windows": int(len(y)),
        "train_positive": int(y.sum()),
        "impacts": len(impacts),
        "trees": int(len(trees.roots)),
    }
    va = index.for_episodes(val_pos)
    if len(va):
        xv, _ = _features(data, cfg, va, np.arange(len(va)))
        metrics.update(val_metrics(trees.probability(xv), va.label))
    spec = learned_spec(
        cfg,
        data,
        train_pos,
        val_pos,
        metrics,
        clock,
        detector="gbt-features",
        features=cfg.features,
        gbt_baseline=trees.baseline,
        gbt_n_features=trees.n_features,
    )
    return Fit(spec, trees.to_arrays(), impacts, metrics, [])
