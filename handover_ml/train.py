"""Training stage: episode store + `TrainConfig` + seed → a detector artifact.

    result = train(store, cfg, seed)       # TrainResult: spec, weights, history, metrics
    write_training(result, out_dir)        # artifact + train_metrics.json + training_curve.png

Every detector is trained on an episode-grouped split (`train_val_split`, stratified
by kind, seeded); windows never cross it. What "training" means per detector:

- ``lstm`` (paper Sec. V): windows of the training episodes, balanced by index
  sampling (weighted loss, oversampling, undersampling as in the paper), impacts from
  the training split's disturbance episodes added to a share of each batch, BCE on
  one-hot targets, Adam, early stopping with patience on the monitored loss (the
  paper monitors the training loss), best epoch kept. Normalization statistics come
  from the training episodes only.
- ``gbt-features``: the same windows (plus as many impact-augmented copies as
  configured) turned into hand-made features, scikit-learn's
  HistGradientBoostingClassifier with balanced class weights.
- ``force-threshold``: τ and h tuned on the training episodes (clean and with one
  injected training impact each).

The decision threshold and hold of the learned detectors are then tuned on events,
clean and with injected impacts (`handover_ml.thresholds.tune_threshold`): on
out-of-fold scores of every training handover from `tuning.cross_fit_folds` fold
models (`_cross_fit`), or on the validation episodes; the published 0.9 is kept in
the artifact as the reference. The target the detectors learn is `TargetConfig`.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import pandas as pd
import torch
import yaml
from pydantic import Field, model_validator
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from scipy.special import expit
from scipy.special import logit as logit_fn
from sklearn.ensemble import HistGradientBoostingClassifier
from sklearn.metrics import accuracy_score, f1_score

from handover_ml import distributed
from handover_ml.artifact import ArtifactSpec, save_artifact
from handover_ml.augment import (
    AugmentConfig,
    HoldConfig,
    Impact,
    ImpactConfig,
    augment_windows,
    drift_windows,
    hold_windows,
    inject_impact,
    pull_start,
    still_noise,
    store_impacts,
    synthetic_impacts,
)
from handover_ml.config import StrictModel, WindowConfig
from handover_ml.detector import Detector
from handover_ml.errors import StoreError
from handover_ml.features import FeatureConfig, window_features
from handover_ml.lstm import LSTMConfig
from handover_ml.pull import PullOnsetConfig, pull_onset
from handover_ml.store import EpisodeStore
from handover_ml.thresholds import (
    ForceThresholdConfig,
    Tuned,
    TuningConfig,
    event_extremes,
    hold_scores,
    tune_threshold,
    tuning_objective,
)
from handover_ml.trees import TreeEnsemble
from handover_ml.windowing import (
    BALANCE_STRATEGIES,
    WindowIndex,
    balance,
    build_window_index,
    grouped_kfold,
    train_val_split,
)

log = logging.getLogger(__name__)


class OptimConfig(StrictModel):
    """Optimizer and stopping (paper Sec. V: Adam 4e-3, batch 256, patience 50)."""

    learning_rate: float = Field(4e-3, gt=0, description="Adam learning rate (paper: 4e-3)")
    batch_size: int = Field(256, ge=1)
    max_epochs: int = Field(30, ge=1)
    patience: int = Field(50, ge=1, description="epochs without improvement before stopping")
    monitor: Literal["train_loss", "val_loss"] = Field(
        "train_loss", description="loss early stopping watches (paper: training loss)"
    )
    samples_per_epoch: int | None = Field(
        None, ge=1, description="windows drawn per epoch (None: every balanced window)"
    )
    grad_clip: float | None = Field(None, gt=0, description="gradient norm limit")
    lr_schedule: Literal["constant", "cosine"] = Field(
        "constant",
        description=(
            "cosine: the learning rate decays to 0 over max_epochs (per batch), so models "
            "trained on different folds end alike and a threshold carries over between them"
        ),
    )
    val_windows: int | None = Field(
        8192, ge=1, description="validation windows scored per epoch (evenly spaced subset)"
    )


class GBTConfig(StrictModel):
    """HistGradientBoostingClassifier settings and the augmented windows it sees."""

    max_iter: int = Field(300, ge=1)
    learning_rate: float = Field(0.1, gt=0)
    max_leaf_nodes: int = Field(31, ge=2)
    min_samples_leaf: int = Field(20, ge=1)
    l2_regularization: float = Field(0.0, ge=0)
    augmented_windows: int = Field(
        20000, ge=0, description="training windows copied with an impact added"
    )


class TargetConfig(StrictModel):
    """What the learned detectors are trained to call "open".

    The store's label (the published rule: the last `open_len` readings up to the key
    press) stays the label every evaluation scores against. The detector may learn its
    own target, recorded with the training config in the artifact. The key press comes
    0.1-0.9 s after the pull has risen, and a release is on time anywhere in the last
    open_len + early_tol readings (700 ms): `pull` labels the readings from the pull
    onset on, so the detector learns to tell that the person pulls (what the wrist
    force shows) instead of guessing, 200 ms ahead, when the operator will press.
    A fixed `positive_readings` over the whole 700 ms labels the same pull both ways in
    episodes whose pull is longer (docs/detectors.md: measured worse).
    """

    positive_readings: int | None = Field(
        None,
        ge=1,
        description="readings up to the release trained as 'open' (None: the store's label)",
    )
    pull: PullOnsetConfig | None = Field(
        None,
        description=(
            "also 'open' from the pull onset (handover_ml.pull) to the release: the "
            "detector learns to react to the pull, the evaluation's tolerance decides"
        ),
    )
    pull_after_recorded_start: bool = Field(
        False,
        description=(
            "search the pull onset only from the store's `t_pull_s` on, where it has one "
            "(simulated stores): an impact before the pull is not taken for its onset"
        ),
    )


class FixedRule(StrictModel):
    """A decision rule set in the config instead of tuned by `train`.

    Chosen where it can be chosen honestly: on held-out folds of many models
    (`scripts/crossval.py --sweep`), not on the few validation episodes of one.
    """

    threshold: float = Field(gt=0, lt=1, description="P(open) above which a decision opens")
    hold_decisions: int = Field(1, ge=1, description="consecutive decisions above it")


class TrainConfig(StrictModel):
    """Everything `train` needs; a YAML file or one section of a params file."""

    detector: Literal["lstm", "gbt-features", "force-threshold"] = "lstm"
    name: str = Field("lstm-cpu", min_length=1, description="detector name in reports")
    window: WindowConfig = WindowConfig()
    decision_period: int = Field(10, ge=1, description="readings between decisions")
    baseline_readings: int = Field(50, ge=1, description="readings averaged into W0")
    val_fraction: float = Field(0.15, gt=0, lt=1)
    balance: tuple[str, ...] = ("weighted_loss", "oversampling", "undersampling")
    lstm: LSTMConfig = LSTMConfig()
    optim: OptimConfig = OptimConfig()
    gbt: GBTConfig = GBTConfig()
    features: FeatureConfig = FeatureConfig()
    force: ForceThresholdConfig = ForceThresholdConfig()
    impacts: ImpactConfig = ImpactConfig()
    augment: AugmentConfig = AugmentConfig()
    tuning: TuningConfig = TuningConfig()
    target: TargetConfig = TargetConfig()
    published_threshold: float = Field(0.9, gt=0, lt=1, description="paper: P(open) > 0.9")
    use_threshold: Literal["tuned", "published", "fixed"] = "tuned"
    fixed: FixedRule | None = Field(
        None, description="the decision rule of use_threshold: fixed (chosen by cross-validation)"
    )
    members: int = Field(
        1,
        ge=1,
        description=(
            "LSTMs trained on all training episodes from different seeds; the score is the "
            "sigmoid of their mean logit"
        ),
    )
    torch_threads: int | None = Field(2, ge=1, description="CPU threads for torch")

    @model_validator(mode="after")
    def _consistent(self) -> TrainConfig:
        unknown = [s for s in self.balance if s not in BALANCE_STRATEGIES]
        if unknown:
            raise ValueError(f"balance: unknown {unknown}; choose from {BALANCE_STRATEGIES}")
        if self.detector == "lstm" and self.window.sequence_length % self.lstm.pool:
            raise ValueError(
                f"window.sequence_length ({self.window.sequence_length}) must be a multiple "
                f"of lstm.pool ({self.lstm.pool})"
            )
        if self.detector == "gbt-features" and self.features.history > self.window.sequence_length:
            raise ValueError("features.spans must not exceed window.sequence_length")
        if self.baseline_readings > self.window.sequence_length:
            raise ValueError("baseline_readings must not exceed window.sequence_length")
        if self.tuning.ensemble and (self.detector != "lstm" or not self.tuning.cross_fit_folds):
            raise ValueError("tuning.ensemble needs detector lstm and tuning.cross_fit_folds")
        if (self.use_threshold == "fixed") != (self.fixed is not None):
            raise ValueError("use_threshold: fixed and a `fixed` rule go together")
        if self.members > 1 and (self.detector != "lstm" or self.use_threshold != "fixed"):
            raise ValueError("members > 1 needs detector lstm and use_threshold: fixed")
        for name in ("hold", "drift"):
            if getattr(self.augment, name).probability > 0 and self.detector != "lstm":
                raise ValueError(f"augment.{name} is for detector lstm (its training batches)")
        return self


@dataclass
class TrainResult:
    spec: ArtifactSpec
    weights: dict[str, np.ndarray]
    history: list[dict[str, float]] = field(default_factory=list)

    @property
    def metrics(self) -> dict[str, Any]:
        return self.spec.metrics


# ----------------------------------------------------------------------------- data


@dataclass(frozen=True)
class _Data:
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


def _prepare(store: EpisodeStore, cfg: TrainConfig) -> _Data:
    if len(store.episodes) == 0:
        raise StoreError("the training store has no episodes")
    wrench = store.wrench()
    offs = store.offsets
    n = np.diff(offs)
    b = cfg.baseline_readings
    base = np.stack([wrench[o : o + b].astype(np.float64).mean(axis=0) for o in offs[:-1]])
    releases = [None if pd.isna(r) else int(r) for r in store.episodes["release_index"]]
    rule = store.label_rule
    limit = np.array(
        [
            n[i] if r is None else pull_start(r, rule.open_len, cfg.tuning.early_tol)
            for i, r in enumerate(releases)
        ],
        dtype=np.int64,
    )
    labels = store.labels()
    tc = cfg.target
    if tc.positive_readings is not None or tc.pull is not None:
        p = tc.positive_readings or rule.open_len
        labels = np.zeros_like(labels)
        starts = (
            _recorded_pull_starts(store) if tc.pull_after_recorded_start else [0] * len(releases)
        )
        for i, (o, r) in enumerate(zip(offs[:-1], releases, strict=True)):
            if r is None:
                continue
            first = max(0, r - p + 1)
            onset = (
                None
                if tc.pull is None
                else pull_onset(wrench[o : o + r + 1, :3], tc.pull, starts[i])
            )
            if onset is not None:
                first = min(first, onset)
            labels[o + first : o + r + 1] = 1
    return _Data(
        store,
        wrench,
        labels,
        offs,
        base,
        limit,
        [str(x) for x in store.episodes["episode_id"]],
        [str(k) for k in store.episodes["kind"]],
        releases,
        [_first_open(labels[o:e]) for o, e in zip(offs[:-1], offs[1:], strict=True)],
        [
            None
            if r is None or cfg.augment.hold.probability <= 0
            else still_noise(wrench[o : o + r + 1], r, cfg.augment.hold)
            for o, r in zip(offs[:-1], releases, strict=True)
        ],
    )


def _recorded_pull_starts(store: EpisodeStore) -> list[int]:
    """Per episode the first reading of its recorded pull (`t_pull_s`), 0 where none."""
    if "t_pull_s" not in store.episodes:
        return [0] * len(store.episodes)
    t = pd.to_numeric(store.episodes["t_pull_s"], errors="coerce").to_numpy(dtype=np.float64)
    return [0 if np.isnan(x) else int(np.ceil(x * store.rate_hz)) for x in t]


def _first_open(labels: np.ndarray) -> int | None:
    hit = np.flatnonzero(labels)
    return int(hit[0]) if len(hit) else None


def _split(data: _Data, cfg: TrainConfig, seed: int) -> tuple[np.ndarray, np.ndarray]:
    n = len(data.ids)
    if n < 2:
        return np.arange(n), np.arange(0)
    return train_val_split(n, cfg.val_fraction, seed, data.kinds)


def _impacts(data: _Data, episodes: np.ndarray, cfg: TrainConfig) -> list[Impact]:
    dist = [data.ids[i] for i in episodes if data.kinds[i] == "disturbance"]
    if not dist:
        return []
    return store_impacts(data.store.select(dist), cfg.impacts)


def _gather(data: _Data, index: WindowIndex, rows: np.ndarray, history: int) -> np.ndarray:
    """The last `history` readings of windows `rows` → (B, history, 6) float32."""
    end = index.start[rows] + index.length - 1
    return data.wrench[end[:, None] + np.arange(-history + 1, 1)[None, :]]


def _local_start(data: _Data, index: WindowIndex, rows: np.ndarray, history: int) -> np.ndarray:
    """The episode reading of the first row of each of `_gather`'s windows."""
    return index.start[rows] + index.length - history - data.offsets[index.episode[rows]]


def _augment(
    data: _Data,
    index: WindowIndex,
    rows: np.ndarray,
    windows: np.ndarray,
    impacts: Sequence[Impact],
    cfg: AugmentConfig,
    rng: np.random.Generator,
) -> np.ndarray:
    local_start = _local_start(data, index, rows, windows.shape[1])
    limit = data.limit[index.episode[rows]]
    return augment_windows(windows, local_start, limit, impacts, cfg, rng)


def _hold(
    data: _Data,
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
        [_episode_wrench(data, int(i)) for i in ep],
        [data.releases[int(i)] for i in ep],
        [data.open_from[int(i)] for i in ep],
        data.baseline[ep],
        [data.still_noise[int(i)] for i in ep],
        cfg,
        data.store.rate_hz,
        rng,
    )


# ------------------------------------------------------------------------ tuning


def _episode_wrench(data: _Data, i: int) -> np.ndarray:
    return data.wrench[data.offsets[i] : data.offsets[i + 1]]


def tuning_set(
    data: _Data, episodes: np.ndarray, impacts: Sequence[Impact], cfg: TrainConfig, seed: int
) -> list[tuple[np.ndarray, int | None]]:
    """Episodes to tune thresholds on: each clean, and each handover with impacts
    (`tuning.impact_copies` copies, one impact each)."""
    rng = np.random.default_rng(seed + 7919)
    out: list[tuple[np.ndarray, int | None]] = []
    rule = data.store.label_rule
    for i in episodes:
        w = _episode_wrench(data, int(i))
        out.append((w, data.releases[i]))
        if not impacts or data.kinds[i] != "handover":
            continue
        for _ in range(cfg.tuning.impact_copies):
            imp = impacts[int(rng.integers(len(impacts)))]
            inj = inject_impact(
                w,
                data.releases[i],
                imp,
                rng,
                rule.open_len,
                cfg.tuning.early_tol,
                cfg.impacts.earliest_start,
            )
            if inj is not None:
                out.append((inj[0], data.releases[i]))
    return out


def _impact_pool(cut: list[Impact], cfg: TrainConfig, rate_hz: float, seed: int) -> list[Impact]:
    """The cut impacts plus `augment.synthetic` random ones drawn with `seed`."""
    if not cfg.augment.synthetic:
        return list(cut)
    rng = np.random.default_rng(seed)
    return list(cut) + synthetic_impacts(
        cfg.augment.synthetic, cfg.augment.synthetic_impacts, rate_hz, rng
    )


def _base_spec(
    cfg: TrainConfig, data: _Data, train_pos: np.ndarray, val_pos: np.ndarray, **kw: Any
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


def _progress() -> Progress:
    return Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TextColumn("{task.fields[info]}"),
        transient=False,
    )


# ------------------------------------------------------------------------ detectors


def _train_force(data: _Data, cfg: TrainConfig, seed: int, show: bool) -> TrainResult:
    pos = np.arange(len(data.ids))
    cut = _impacts(data, pos, cfg) if cfg.augment.impacts else []
    impacts = _impact_pool(cut, cfg, data.store.rate_hz, seed + 2) if cut else []
    episodes = tuning_set(data, pos, impacts, cfg, seed)
    open_len = data.store.label_rule.open_len
    b = cfg.baseline_readings
    best: tuple[tuple[float, int], int, Tuned] | None = None
    per_hold = {}
    for hold in cfg.force.hold_grid:
        pre, win = [], []
        for w, r in episodes:
            base = w[:b].astype(np.float64).mean(axis=0)
            d = np.linalg.norm(w[:, :3].astype(np.float64) - base[:3], axis=1)
            s = hold_scores(d, hold)
            s[: max(b, hold) - 1] = np.nan  # no decision before the baseline is known
            p, q = event_extremes(s, r, open_len, cfg.tuning.early_tol)
            pre.append(p)
            win.append(q)
        tc = cfg.tuning
        t = tune_threshold(
            pre,
            win,
            tc.premature_cost,
            tc.min_threshold,
            tc.max_threshold,
            tc.premature_budget,
        )
        per_hold[str(hold)] = {"tau_n": t.threshold, "on_time": t.on_time, "premature": t.premature}
        obj = tuning_objective(
            t.on_time, t.premature, t.episodes, tc.premature_cost, tc.premature_budget
        )
        key = (float(obj), -hold)
        if best is None or key > best[0]:
            best = (key, hold, t)
    assert best is not None
    _, hold, tuned = best
    force = cfg.force.model_copy(update={"tau_n": tuned.threshold, "hold": hold})
    log.info(
        "force-threshold: tau %.2f N, hold %d readings: %d/%d on time, %d premature",
        tuned.threshold,
        hold,
        tuned.on_time,
        tuned.episodes,
        tuned.premature,
    )
    metrics = {
        "tuning": {
            "episodes": tuned.episodes,
            "on_time": tuned.on_time,
            "premature": tuned.premature,
            "per_hold": per_hold,
            "impacts": len(impacts),
        }
    }
    spec = _base_spec(
        cfg,
        data,
        pos,
        np.arange(0),
        detector="force-threshold",
        force=force,
        threshold=tuned.threshold,
        decision_period=1,
        metrics=metrics,
    )
    return TrainResult(spec, {})


def _val_metrics(probs: np.ndarray, labels: np.ndarray) -> dict[str, float]:
    pred = (probs > 0.5).astype(int)
    return {
        "val_accuracy": float(accuracy_score(labels, pred)),
        "val_f1": float(f1_score(labels, pred, zero_division=0)),
    }


@dataclass
class _Fit:
    """A learned detector before its threshold is tuned."""

    spec: ArtifactSpec
    weights: dict[str, np.ndarray]
    impacts: list[Impact]  # the impacts cut from its training disturbances
    metrics: dict[str, Any]
    history: list[dict[str, float]]


# A detector's fit: (data, cfg, seed, show progress, training positions, validation
# positions) → _Fit; `_fit_lstm` and `_fit_gbt`.
FitFn = Callable[["_Data", "TrainConfig", int, bool, np.ndarray, np.ndarray], _Fit]


def _tuning_raws(
    fit: _Fit, data: _Data, positions: np.ndarray, cfg: TrainConfig, seed: int
) -> list[tuple[np.ndarray, int | None]]:
    """Raw scores of `fit` on the tuning set of `positions` (clean and with impacts)."""
    det = Detector(fit.spec, fit.weights)
    # Tuning impacts: the cut training impacts and synthetic ones drawn independently of
    # the training pool (a stand-in for impacts the model has never seen).
    cut = [i for i in fit.impacts if not i.source.startswith("synthetic-")]
    pool = _impact_pool(cut, cfg, data.store.rate_hz, seed + 2)
    return [(det.raw_scores(w), r) for w, r in tuning_set(data, positions, pool, cfg, seed)]


def _cross_fit(
    data: _Data, cfg: TrainConfig, seed: int, show: bool, fit_fn: FitFn
) -> list[tuple[_Fit, list[tuple[np.ndarray, int | None]]]]:
    """Fold models and their out-of-fold tuning scores, for every training handover.

    The handovers are cut into `tuning.cross_fit_folds` episode-grouped folds; a model
    trained like the final one on the other folds (and on every disturbance episode,
    the only source of recorded impacts) scores the fold. The threshold is then tuned
    on all handovers with scores from models that never saw them, instead of on a
    validation split of a few dozen episodes.
    """
    k = cfg.tuning.cross_fit_folds
    hand = np.array([i for i, kind in enumerate(data.kinds) if kind == "handover"])
    rest = np.array([i for i, kind in enumerate(data.kinds) if kind != "handover"], dtype=int)
    if len(hand) < k:
        raise StoreError(f"tuning.cross_fit_folds={k} needs at least {k} handover episodes")
    out = []
    for j, (a, b) in enumerate(grouped_kfold(len(hand), k, seed)):
        log.info("cross-fit model %d/%d: %d handovers held out", j + 1, k, len(b))
        tr = np.sort(np.concatenate([hand[a], rest]))
        fit = fit_fn(data, cfg, seed + 1000 * (j + 1), show, tr, np.arange(0))
        fit.metrics["held_out"] = len(b)
        out.append((fit, _tuning_raws(fit, data, hand[b], cfg, seed + j)))
    return out


def _fold_metrics(folds: list[tuple[_Fit, list]]) -> list[dict[str, Any]]:
    return [
        {"held_out": f.metrics["held_out"], "train_time_s": f.metrics.get("train_time_s")}
        for f, _ in folds
    ]


def _tune_at_hold(
    det: Detector, raws: list[tuple[np.ndarray, int | None]], hold: int, cfg: TrainConfig
) -> tuple[Tuned, list[float], list[float]]:
    """The tuned threshold for one hold, and each episode's (premature, on-time)
    extremes, in probability."""
    t = cfg.tuning
    open_len = det.spec.label_rule.open_len
    # The plateau of equally good thresholds is split in the middle of the logit: the
    # learned scores crowd against 1 (a pull gives p = 0.999-0.99999), where the middle
    # in probability sits at the plateau's top edge and a retrained model misses.
    logit = t.score_space == "logit"
    lo = 0.0 if t.min_threshold is None else t.min_threshold
    hi = 1.0 if t.max_threshold is None else t.max_threshold
    if logit:
        lo, hi = float(logit_fn(lo)), float(logit_fn(hi))
    pre, win = [], []
    for raw, r in raws:
        p, q = event_extremes(
            det.held(logit_fn(raw) if logit else raw, hold), r, open_len, t.early_tol
        )
        pre.append(p)
        win.append(q)
    tuned = tune_threshold(pre, win, t.premature_cost, lo, hi, t.premature_budget, t.margin)
    if logit:
        pre, win = list(expit(np.array(pre))), list(expit(np.array(win)))
        tuned = dataclasses.replace(tuned, threshold=float(expit(tuned.threshold)))
    return tuned, pre, win


def _objective(tuned: Tuned, cfg: TrainConfig) -> float:
    t = cfg.tuning
    return float(
        tuning_objective(
            tuned.on_time, tuned.premature, tuned.episodes, t.premature_cost, t.premature_budget
        )
    )


def _stacked(
    fits: list[_Fit], member_keys: tuple[str, ...]
) -> tuple[dict[str, np.ndarray], list[dict[str, float]], dict[str, Any]]:
    """Several fits as one ensemble artifact: weights `m{j}.*`, the training history
    with each entry's member, and the members' metrics."""
    weights = {f"m{j}.{k}": v for j, f in enumerate(fits) for k, v in f.weights.items()}
    history = [h | {"member": j} for j, f in enumerate(fits) for h in f.history]
    metrics = {
        "members": [{k: f.metrics[k] for k in member_keys if k in f.metrics} for f in fits],
        "train_time_s": sum(f.metrics.get("train_time_s", 0.0) for f in fits),
    }
    return weights, history, metrics


def _train_ensemble(
    data: _Data, cfg: TrainConfig, seed: int, show: bool, fit_fn: FitFn
) -> TrainResult:
    """The fold models as one detector, each member opening at its own tuned logit.

    A threshold tuned on one model's scores does not carry over to another model
    (docs/detectors.md): each fold model is tuned on its own held-out handovers, the
    one hold that is best summed over the members is kept, and the ensemble opens
    when the mean of the members' logits above their own thresholds is positive.
    """
    folds = _cross_fit(data, cfg, seed, show, fit_fn)
    best: tuple[tuple[float, int], int, list[Tuned]] | None = None
    per_hold: dict[str, list[dict[str, float]]] = {}
    for hold in cfg.tuning.hold_grid:
        tuned = [_tune_at_hold(Detector(f.spec, f.weights), r, hold, cfg)[0] for f, r in folds]
        per_hold[str(hold)] = [
            {"threshold": x.threshold, "on_time": x.on_time, "premature": x.premature}
            for x in tuned
        ]
        key = (sum(_objective(x, cfg) for x in tuned), -hold)
        if best is None or key > best[0]:
            best = (key, hold, tuned)
    assert best is not None
    _, hold, tuned = best
    first = folds[0][0]
    weights, history, metrics = _stacked(
        [f for f, _ in folds], ("best_epoch", "train_time_s", "held_out")
    )
    # Clipped so that a member tuned to its score's bound keeps a finite offset.
    offsets = [float(logit_fn(np.clip(x.threshold, 1e-12, 1 - 1e-12))) for x in tuned]
    metrics["threshold_tuning"] = {
        "split": f"ensemble-{len(folds)}",
        "episodes": sum(x.episodes for x in tuned),
        "tuned_hold_decisions": hold,
        "tuned_on_time": sum(x.on_time for x in tuned),
        "tuned_premature": sum(x.premature for x in tuned),
        "member_thresholds": [x.threshold for x in tuned],
        "per_hold": per_hold,
        "published_threshold": cfg.published_threshold,
    }
    log.info(
        "%s: %d members, hold %d, thresholds %s (tuned on %d episodes: %d on time, %d premature)",
        cfg.name,
        len(folds),
        hold,
        ", ".join(f"{x.threshold:.4f}" for x in tuned),
        metrics["threshold_tuning"]["episodes"],
        metrics["threshold_tuning"]["tuned_on_time"],
        metrics["threshold_tuning"]["tuned_premature"],
    )
    spec = first.spec.model_copy(
        update={
            "threshold": 0.5,
            "hold_decisions": hold,
            "member_logit_offsets": offsets,
            "metrics": metrics,
            "train_episodes": list(data.ids),
            "val_episodes": [],
        }
    )
    return TrainResult(ArtifactSpec.model_validate(spec.model_dump()), weights, history)


def _finish_learned(
    fit: _Fit, raws: list[tuple[np.ndarray, int | None]], split: str, cfg: TrainConfig
) -> TrainResult:
    """Tune threshold and hold on `raws`; fill in the metrics."""
    spec, weights, metrics = fit.spec, fit.weights, fit.metrics
    det = Detector(spec, weights)
    t = cfg.tuning
    best: tuple[tuple[float, int], int, Tuned] | None = None
    per_hold: dict[str, dict[str, float]] = {}
    for hold in t.hold_grid:
        tuned, pre, win = _tune_at_hold(det, raws, hold, cfg)
        per_hold[str(hold)] = {
            "threshold": tuned.threshold,
            "on_time": tuned.on_time,
            "premature": tuned.premature,
        }
        key = (_objective(tuned, cfg), -hold)
        if best is None or key > best[0]:
            best = (key, hold, tuned)
        if hold == 1:
            pub = cfg.published_threshold
            pub_on = int(sum((p <= pub) and (q > pub) for p, q in zip(pre, win, strict=True)))
            pub_pre = int(sum(p > pub for p in pre))
    assert best is not None
    _, hold, tuned = best
    metrics["threshold_tuning"] = {
        "split": split,
        "episodes": tuned.episodes,
        "tuned_threshold": tuned.threshold,
        "tuned_hold_decisions": hold,
        "tuned_on_time": tuned.on_time,
        "tuned_premature": tuned.premature,
        "per_hold": per_hold,
        "published_threshold": cfg.published_threshold,
    }
    if 1 in t.hold_grid:
        metrics["threshold_tuning"].update(published_on_time=pub_on, published_premature=pub_pre)
    if cfg.use_threshold == "tuned":
        threshold = tuned.threshold
    else:
        threshold, hold = cfg.published_threshold, 1
    log.info(
        "%s: threshold %.4f, hold %d (tuned on %d episodes: %d on time, %d premature)",
        cfg.name,
        threshold,
        hold,
        tuned.episodes,
        tuned.on_time,
        tuned.premature,
    )
    spec = spec.model_copy(
        update={"threshold": threshold, "hold_decisions": hold, "metrics": metrics}
    )
    return TrainResult(ArtifactSpec.model_validate(spec.model_dump()), weights, fit.history)


# Member j of a seed ensemble is trained with seed + j * MEMBER_SEED_STEP (a prime, so
# that no member shares the seed of another run's fold model, seed + f).
MEMBER_SEED_STEP = 7919


def _train_fixed(
    data: _Data, cfg: TrainConfig, seed: int, show: bool, fit_fn: FitFn
) -> TrainResult:
    """`members` models on every training episode, at the config's decision rule.

    A threshold tuned on some models does not carry over to others (docs/detectors.md):
    their scores crowd against 1 at different places. The mean logit of several seeds
    is steadier, and the rule is chosen on the held-out folds of cross-validation.
    """
    assert cfg.fixed is not None
    everything, none = np.arange(len(data.ids)), np.arange(0)
    fits = [
        fit_fn(data, cfg, seed + j * MEMBER_SEED_STEP, show, everything, none)
        for j in range(cfg.members)
    ]
    first = fits[0]
    weights, history, metrics = first.weights, first.history, dict(first.metrics)
    if len(fits) > 1:
        weights, history, metrics = _stacked(fits, ("best_epoch", "train_time_s", "train_loss"))
    metrics["threshold_tuning"] = {
        "split": "fixed",
        "threshold": cfg.fixed.threshold,
        "hold_decisions": cfg.fixed.hold_decisions,
        "published_threshold": cfg.published_threshold,
    }
    update: dict[str, Any] = {
        "threshold": cfg.fixed.threshold,
        "hold_decisions": cfg.fixed.hold_decisions,
        "metrics": metrics,
        "train_episodes": list(data.ids),
        "val_episodes": [],
    }
    if len(fits) > 1:
        update["member_logit_offsets"] = [0.0] * len(fits)
    log.info(
        "%s: %d member(s), threshold %.4f, hold %d (fixed)",
        cfg.name,
        len(fits),
        cfg.fixed.threshold,
        cfg.fixed.hold_decisions,
    )
    spec = first.spec.model_copy(update=update)
    return TrainResult(ArtifactSpec.model_validate(spec.model_dump()), weights, history)


def _train_learned(data: _Data, cfg: TrainConfig, seed: int, show: bool) -> TrainResult:
    """Fit the LSTM or the trees, then tune its threshold (cross-fitted or on val)."""
    fit_fn = _fit_lstm if cfg.detector == "lstm" else _fit_gbt
    if cfg.use_threshold == "fixed":
        return _train_fixed(data, cfg, seed, show, fit_fn)
    if cfg.tuning.cross_fit_folds and cfg.tuning.ensemble:
        return _train_ensemble(data, cfg, seed, show, fit_fn)
    if cfg.tuning.cross_fit_folds:
        folds = _cross_fit(data, cfg, seed, show, fit_fn)
        raws = [r for _, fold_raws in folds for r in fold_raws]
        fit = fit_fn(data, cfg, seed, show, np.arange(len(data.ids)), np.arange(0))
        fit.metrics["cross_fit"] = _fold_metrics(folds)
        return _finish_learned(fit, raws, f"cross-fit-{cfg.tuning.cross_fit_folds}", cfg)
    train_pos, val_pos = _split(data, cfg, seed)
    fit = fit_fn(data, cfg, seed, show, train_pos, val_pos)
    tune_pos, split = (val_pos, "val") if len(val_pos) else (train_pos, "train")
    return _finish_learned(fit, _tuning_raws(fit, data, tune_pos, cfg, seed), split, cfg)


def _fit_gbt(
    data: _Data,
    cfg: TrainConfig,
    seed: int,
    show: bool,
    train_pos: np.ndarray,
    val_pos: np.ndarray,
) -> _Fit:
    t0, c0 = time.perf_counter(), time.process_time()
    impacts = _impacts(data, train_pos, cfg)
    pool = _impact_pool(impacts, cfg, data.store.rate_hz, seed + 1)
    index = build_window_index(data.offsets, data.labels, cfg.window)
    tr = index.for_episodes(train_pos)
    rng = np.random.default_rng(seed)
    h = cfg.features.history

    def feats(rows: np.ndarray, aug: bool) -> tuple[np.ndarray, np.ndarray]:
        out, keep = [], []
        for k in range(0, len(rows), 4096):
            r = rows[k : k + 4096]
            w = _gather(data, tr, r, h).copy()
            if aug:
                hit = _augment(
                    data,
                    tr,
                    r,
                    w,
                    impacts,
                    cfg.augment.model_copy(update={"probability": 1.0}),
                    rng,
                )
                w, r = w[hit], r[hit]
                keep.append(r)
            out.append(
                window_features(w, data.baseline[tr.episode[r]], cfg.features, data.store.rate_hz)
            )
        x = np.concatenate(out) if out else np.zeros((0, len(cfg.features.names())))
        return x, (np.concatenate(keep) if aug and keep else rows)

    rows = np.arange(len(tr))
    x, _ = feats(rows, aug=False)
    y = tr.label[rows].astype(int)
    if cfg.augment.impacts and pool and cfg.gbt.augmented_windows:
        pick = rng.choice(rows, size=min(cfg.gbt.augmented_windows, len(rows)), replace=False)
        xa, kept = feats(np.sort(pick), aug=True)
        x, y = np.concatenate([x, xa]), np.concatenate([y, tr.label[kept].astype(int)])
    log.info(
        "gbt-features: %d training windows (%d positive), %d features",
        len(y),
        int(y.sum()),
        x.shape[1],
    )
    weighted = bool({"weighted_loss", "oversampling", "undersampling"} & set(cfg.balance))
    clf = HistGradientBoostingClassifier(
        max_iter=cfg.gbt.max_iter,
        learning_rate=cfg.gbt.learning_rate,
        max_leaf_nodes=cfg.gbt.max_leaf_nodes,
        min_samples_leaf=cfg.gbt.min_samples_leaf,
        l2_regularization=cfg.gbt.l2_regularization,
        class_weight="balanced" if weighted else None,
        early_stopping=False,
        random_state=seed,
    )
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
        vr = np.arange(len(va))
        wv = _gather(data, va, vr, h)
        pv = trees.probability(
            window_features(wv, data.baseline[va.episode], cfg.features, data.store.rate_hz)
        )
        metrics.update(_val_metrics(pv, va.label))
    metrics["train_time_s"] = time.perf_counter() - t0
    metrics["train_cpu_s"] = time.process_time() - c0
    spec = _base_spec(
        cfg,
        data,
        train_pos,
        val_pos,
        detector="gbt-features",
        features=cfg.features,
        gbt_baseline=trees.baseline,
        gbt_n_features=trees.n_features,
        threshold=cfg.published_threshold,
        published_threshold=cfg.published_threshold,
        metrics=metrics,
    )
    return _Fit(spec, trees.to_arrays(), impacts, metrics, [])


def _fit_lstm(
    data: _Data,
    cfg: TrainConfig,
    seed: int,
    show: bool,
    train_pos: np.ndarray,
    val_pos: np.ndarray,
) -> _Fit:
    t0, c0 = time.perf_counter(), time.process_time()
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    # Under torchrun every rank draws the same epoch permutations (each trains on its
    # stride) and its own augmentation; one process keeps one generator for both.
    ctx = distributed.context()
    perm_rng = rng if ctx.world_size == 1 else np.random.default_rng([seed, 1])
    if ctx.world_size > 1:
        rng = np.random.default_rng([seed, 2, ctx.rank])
    impacts = _impacts(data, train_pos, cfg) if cfg.augment.impacts else []
    pool = _impact_pool(impacts, cfg, data.store.rate_hz, seed + 1) if impacts else []
    index = build_window_index(data.offsets, data.labels, cfg.window)
    tr, va = index.for_episodes(train_pos), index.for_episodes(val_pos)
    if cfg.optim.val_windows and len(va) > cfg.optim.val_windows:
        keep = np.linspace(0, len(va) - 1, cfg.optim.val_windows).round().astype(np.int64)
        va = va.subset(np.unique(keep))
    if len(tr) == 0 or tr.label.min() == tr.label.max():
        raise StoreError("training windows need both classes; is the store too small?")
    L = cfg.window.sequence_length
    use_ref = cfg.lstm.reference == "episode_start"

    # Normalization from the training episodes only (readings, after the reference).
    if cfg.lstm.reference == "window_start":
        # The reference moves with the window: statistics of referenced training windows.
        k = cfg.lstm.reference_readings
        pick = np.unique(np.linspace(0, len(tr) - 1, min(len(tr), 4096)).round().astype(int))
        allw = _gather(data, tr, pick, L).astype(np.float64)
        allw = (allw - allw[:, :k].mean(axis=1, keepdims=True)).reshape(-1, allw.shape[-1])
    else:
        parts = []
        for i in train_pos:
            w = _episode_wrench(data, int(i)).astype(np.float64)
            parts.append(w - data.baseline[i] if use_ref else w)
        allw = np.concatenate(parts)
    if cfg.lstm.force_change_channel:
        allw = np.concatenate([allw, np.linalg.norm(allw[:, :3], axis=1, keepdims=True)], axis=1)
    mean, std = allw.mean(axis=0), allw.std(axis=0)
    std = np.where(std < 1e-6, 1.0, std)

    model = cfg.lstm.build(L)
    model.set_normalization(
        torch.tensor(mean, dtype=torch.float32), torch.tensor(std, dtype=torch.float32)
    )
    opt = torch.optim.Adam(model.parameters(), lr=cfg.optim.learning_rate)
    net = distributed.wrap(model, ctx)  # DistributedDataParallel under torchrun
    bal = balance(tr.label, cfg.balance, seed)
    cw = torch.tensor(bal.class_weight, dtype=torch.float32)
    n_epoch = min(cfg.optim.samples_per_epoch or len(bal.rows), len(bal.rows))
    bs = cfg.optim.batch_size
    n_batches = (len(distributed.shard(np.arange(n_epoch), ctx)) + bs - 1) // bs
    sched = (
        torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=n_batches * cfg.optim.max_epochs)
        if cfg.optim.lr_schedule == "cosine"
        else None
    )

    def batch_tensors(idx: WindowIndex, rows: np.ndarray, aug: bool):
        w = _gather(data, idx, rows, L)
        if aug and pool:
            w = w.copy()
            _augment(data, idx, rows, w, pool, cfg.augment, rng)
        if aug and cfg.augment.hold.probability > 0:
            held = _hold(data, idx, rows, w, cfg.augment.hold, rng)
        else:
            held = 0
        if aug and cfg.augment.drift.probability > 0:
            start = _local_start(data, idx, rows, L) + held
            drift_windows(w, start, cfg.augment.drift, data.store.rate_hz, rng)
        ref = torch.from_numpy(data.baseline[idx.episode[rows]].astype(np.float32))
        y = torch.from_numpy(idx.label[rows].astype(np.int64))
        return torch.from_numpy(np.ascontiguousarray(w)), (ref if use_ref else None), y

    def loss_of(logits: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        target = torch.nn.functional.one_hot(y, 2).float()
        per = torch.nn.functional.binary_cross_entropy_with_logits(
            logits, target, reduction="none"
        ).mean(dim=1)
        return (per * cw[y]).sum() / cw[y].sum()

    def evaluate_val() -> dict[str, float]:
        if not len(va):
            return {}
        model.eval()
        probs, losses, n = [], 0.0, 0
        with torch.inference_mode():
            for k in range(0, len(va), 1024):
                r = np.arange(k, min(k + 1024, len(va)))
                x, ref, y = batch_tensors(va, r, aug=False)
                logits = model(x, ref)
                target = torch.nn.functional.one_hot(y, 2).float()
                losses += (
                    float(
                        torch.nn.functional.binary_cross_entropy_with_logits(
                            logits, target, reduction="sum"
                        )
                    )
                    / 2
                )
                n += len(r)
                probs.append(torch.sigmoid(logits[:, 1]).numpy())
        model.train()
        return {"val_loss": losses / n, **_val_metrics(np.concatenate(probs), va.label)}

    history: list[dict[str, float]] = []
    best_loss, best_state, best_epoch, stale = np.inf, None, 0, 0
    with _progress() if show else _NullProgress() as prog:
        ep_task = prog.add_task("epochs", total=cfg.optim.max_epochs, info="")
        b_task = prog.add_task("batches", total=n_batches, info="")
        model.train()
        for epoch in range(cfg.optim.max_epochs):
            rows = distributed.shard(perm_rng.permutation(bal.rows)[:n_epoch], ctx)
            prog.reset(b_task, total=n_batches)
            total, count = 0.0, 0
            for k in range(0, len(rows), bs):
                x, ref, y = batch_tensors(tr, rows[k : k + bs], aug=True)
                opt.zero_grad()
                loss = loss_of(net(x, ref), y)
                loss.backward()
                if cfg.optim.grad_clip:
                    torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.optim.grad_clip)
                opt.step()
                if sched is not None:
                    sched.step()
                total += float(loss.detach()) * len(y)
                count += len(y)
                prog.update(b_task, advance=1, info=f"loss {total / count:.4f}")
            rec = {
                "epoch": epoch + 1,
                "train_loss": distributed.mean_over_ranks(total / count, ctx),
                **evaluate_val(),
                "elapsed_s": time.perf_counter() - t0,
            }
            history.append(rec)
            mon = rec.get(cfg.optim.monitor, rec["train_loss"])
            info = " ".join(
                f"{k} {v:.4f}" for k, v in rec.items() if k not in ("epoch", "elapsed_s")
            )
            prog.update(ep_task, advance=1, info=info)
            log.info("epoch %d: %s", epoch + 1, info)
            if mon < best_loss:
                best_loss, best_epoch, stale = mon, epoch + 1, 0
                best_state = copy.deepcopy(model.state_dict())
            else:
                stale += 1
                if stale >= cfg.optim.patience:
                    log.info("early stop after epoch %d (best %d)", epoch + 1, best_epoch)
                    break
    assert best_state is not None
    model.load_state_dict(best_state)
    distributed.check_same_weights(model, ctx)
    weights = {k: v.detach().cpu().numpy() for k, v in model.state_dict().items()}
    metrics: dict[str, Any] = {
        "best_epoch": best_epoch,
        "epochs": len(history),
        "monitor": cfg.optim.monitor,
        "best_monitored_loss": float(best_loss),
        "train_windows": int(len(tr)),
        "train_positive": int(tr.label.sum()),
        "impacts": len(impacts),
        "norm_mean": mean.tolist(),
        "norm_std": std.tolist(),
        **{k: v for k, v in history[best_epoch - 1].items() if k != "epoch"},
    }
    metrics["train_time_s"] = time.perf_counter() - t0
    metrics["train_cpu_s"] = time.process_time() - c0
    spec = _base_spec(
        cfg,
        data,
        train_pos,
        val_pos,
        detector="lstm",
        lstm=cfg.lstm,
        threshold=cfg.published_threshold,
        published_threshold=cfg.published_threshold,
        metrics=metrics,
    )
    return _Fit(spec, weights, impacts, metrics, history)


class _NullProgress:
    def __enter__(self) -> _NullProgress:
        return self

    def __exit__(self, *exc: object) -> None:
        return None

    def add_task(self, *a: Any, **k: Any) -> int:
        return 0

    def update(self, *a: Any, **k: Any) -> None:
        return None

    def reset(self, *a: Any, **k: Any) -> None:
        return None


def train(
    store: EpisodeStore, cfg: TrainConfig, seed: int = 0, progress: bool = True
) -> TrainResult:
    """Train (or calibrate) the detector `cfg.detector` on `store`."""
    if store.rate_hz <= 0:
        raise StoreError("store rate must be positive")
    if cfg.torch_threads:
        torch.set_num_threads(cfg.torch_threads)
    data = _prepare(store, cfg)
    if not any(k == "handover" for k in data.kinds):
        raise StoreError("the training store has no handover episodes")
    if cfg.detector == "force-threshold":
        return _train_force(data, cfg, seed, progress)
    return _train_learned(data, cfg, seed, progress)


def write_training(result: TrainResult, out: Path) -> Path:
    """Artifact folder plus ``train_metrics.json`` and ``training_curve.png`` inside it."""
    out = save_artifact(result.spec, result.weights, Path(out))
    (out / "train_metrics.json").write_text(
        json.dumps({"metrics": result.spec.metrics, "history": result.history}, indent=2)
    )
    if result.history:
        _plot_curve(result.history, out / "training_curve.png")
    return out


def _plot_curve(history: list[dict[str, float]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(10, 3.5))
    members = sorted({h["member"] for h in history if "member" in h})
    for m in members:  # an ensemble: one training curve per member
        hs = [h for h in history if h.get("member") == m]
        ax[0].plot([h["epoch"] for h in hs], [h["train_loss"] for h in hs], label=f"member {m}")
    ep = [h["epoch"] for h in history]
    if not members:
        ax[0].plot(ep, [h["train_loss"] for h in history], label="train loss")
    if "val_loss" in history[0]:
        ax[0].plot(ep, [h["val_loss"] for h in history], label="validation loss")
    ax[0].set_xlabel("epoch")
    ax[0].set_ylabel("BCE")
    ax[0].legend()
    if "val_f1" in history[0]:
        ax[1].plot(ep, [h["val_f1"] for h in history], label="validation F1")
        ax[1].plot(ep, [h["val_accuracy"] for h in history], label="validation accuracy")
        ax[1].set_xlabel("epoch")
        ax[1].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


DEFAULT_PRESET = "presets/lstm-cpu.yaml"


def default_train_config() -> TrainConfig:
    """The default detector (lstm-cpu), shipped with the package: `train` without a config.

    The package's copy of configs/cpu.yaml's `train` section (the pipeline's), so that
    an installed `handover-ml` needs no checkout of the project.
    """
    from importlib import resources

    from handover_ml.config import parse_config

    text = resources.files("handover_ml").joinpath(DEFAULT_PRESET).read_text()
    return parse_config(TrainConfig, yaml.safe_load(text), f"handover_ml/{DEFAULT_PRESET}")


def load_train_config(path: Path, section: str | None = None) -> TrainConfig:
    """`TrainConfig` from a YAML file: the given section; else the `train` section of a
    params file (configs/cpu.yaml, paper.yaml, smoke.yaml); else the whole file."""
    from handover_ml.config import load_section, read_yaml

    if section is None and "train" in read_yaml(path):
        section = "train"
    return load_section(TrainConfig, path, section)
