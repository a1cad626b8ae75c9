"""Decision rules of the learned detectors: tuned, cross-fitted, fixed, or ensembles.

A learned detector's fit (`Fit`, from `handover_ml.train.lstm_fit` or
`handover_ml.train.gbt`) scores readings; its rule (threshold, hold) is chosen here:

- tuned on events (`handover_ml.thresholds.tune_on_events`), clean and with injected
  impacts, on out-of-fold scores of every training handover from
  `tuning.cross_fit_folds` fold models (`cross_fit`), or on the validation episodes;
  the published 0.9 is kept in the artifact as the reference (`finish_learned`);
- the fold models deployed together, each at its own tuned logit (`train_ensemble`);
- fixed in the config, for `members` models of different seeds (`train_fixed`).
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

import numpy as np
import torch
from scipy.special import expit
from scipy.special import logit as logit_fn

from handover_core.errors import StoreError
from handover_ml.artifact import ArtifactSpec
from handover_ml.detector import Detector
from handover_ml.thresholds import Tuned, tune_on_events, tuning_objective
from handover_ml.train.config import TrainConfig
from handover_ml.train.data import TrainData, impact_pool, split_episodes, tuning_set
from handover_ml.train.gbt import fit_gbt
from handover_ml.train.lstm_fit import fit_lstm
from handover_ml.train.result import Fit, FitFn, TrainResult, TrainRun
from handover_ml.windowing import grouped_kfold

log = logging.getLogger(__name__)


def tuning_raws(
    fit: Fit,
    data: TrainData,
    positions: np.ndarray,
    cfg: TrainConfig,
    seed: int,
    device: torch.device,
) -> list[tuple[np.ndarray, int | None]]:
    """Raw scores of `fit` on the tuning set of `positions` (clean and with impacts)."""
    det = Detector(fit.spec, fit.weights, device=device)
    # Tuning impacts: the cut training impacts and synthetic ones drawn independently of
    # the training pool (a stand-in for impacts the model has never seen).
    cut = [i for i in fit.impacts if not i.source.startswith("synthetic-")]
    pool = impact_pool(cut, cfg, data.store.rate_hz, seed + 2)
    return [(det.raw_scores(w), r) for w, r in tuning_set(data, positions, pool, cfg, seed)]


def cross_fit(
    data: TrainData, cfg: TrainConfig, seed: int, run: TrainRun, fit_fn: FitFn
) -> list[tuple[Fit, list[tuple[np.ndarray, int | None]]]]:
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
        fit = fit_fn(data, cfg, seed + 1000 * (j + 1), run, tr, np.arange(0))
        fit.metrics["held_out"] = len(b)
        out.append((fit, tuning_raws(fit, data, hand[b], cfg, seed + j, run.device)))
    return out


def fold_metrics(folds: list[tuple[Fit, list]]) -> list[dict[str, Any]]:
    return [
        {"held_out": f.metrics["held_out"], "train_time_s": f.metrics.get("train_time_s")}
        for f, _ in folds
    ]


def tune_at_hold(
    det: Detector, raws: list[tuple[np.ndarray, int | None]], hold: int, cfg: TrainConfig
) -> tuple[Tuned, list[float], list[float]]:
    """The tuned threshold for one hold, and each episode's (premature, on-time)
    extremes, in probability."""
    t = cfg.tuning
    # The plateau of equally good thresholds is split in the middle of the logit: the
    # learned scores crowd against 1 (a pull gives p = 0.999-0.99999), where the middle
    # in probability sits at the plateau's top edge and a retrained model misses.
    logit = t.score_space == "logit"
    lo = 0.0 if t.min_threshold is None else t.min_threshold
    hi = 1.0 if t.max_threshold is None else t.max_threshold
    if logit:
        lo, hi = float(logit_fn(lo)), float(logit_fn(hi))
    held = [(det.held(logit_fn(raw) if logit else raw, hold), r) for raw, r in raws]
    tuned, pre, win = tune_on_events(held, det.spec.label_rule.open_len, t, lo, hi)
    if logit:
        pre, win = list(expit(np.array(pre))), list(expit(np.array(win)))
        tuned = dataclasses.replace(tuned, threshold=float(expit(tuned.threshold)))
    return tuned, pre, win


R = TypeVar("R")


def best_hold(
    holds: Sequence[int], tune: Callable[[int], tuple[float, R]]
) -> tuple[int, R, dict[int, R]]:
    """The hold whose tuned rule scores best (`tune(hold)` → (objective, result));
    ties go to the shorter hold, which answers sooner. Also every hold's result."""
    best: tuple[tuple[float, int], int] | None = None
    results: dict[int, R] = {}
    for hold in holds:
        score, results[hold] = tune(hold)
        key = (score, -hold)
        if best is None or key > best[0]:
            best = (key, hold)
    if best is None:
        raise ValueError("no hold to tune: the hold grid is empty")
    return best[1], results[best[1]], results


def _rule_row(tuned: Tuned, threshold_key: str = "threshold") -> dict[str, float]:
    return {threshold_key: tuned.threshold, "on_time": tuned.on_time, "premature": tuned.premature}


def objective(tuned: Tuned, cfg: TrainConfig) -> float:
    t = cfg.tuning
    return float(
        tuning_objective(
            tuned.on_time, tuned.premature, tuned.episodes, t.premature_cost, t.premature_budget
        )
    )


def stacked(
    fits: list[Fit], member_keys: tuple[str, ...]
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


def train_ensemble(
    data: TrainData, cfg: TrainConfig, seed: int, run: TrainRun, fit_fn: FitFn
) -> TrainResult:
    """The fold models as one detector, each member opening at its own tuned logit.

    A threshold tuned on one model's scores does not carry over to another model
    (docs/notes/lstm-variants.md): each fold model is tuned on its own held-out handovers, the
    one hold that is best summed over the members is kept, and the ensemble opens
    when the mean of the members' logits above their own thresholds is positive.
    """
    folds = cross_fit(data, cfg, seed, run, fit_fn)
    dets = [Detector(f.spec, f.weights) for f, _ in folds]

    def tune(hold: int) -> tuple[float, list[Tuned]]:
        tuned = [tune_at_hold(d, r, hold, cfg)[0] for d, (_, r) in zip(dets, folds, strict=True)]
        return sum(objective(x, cfg) for x in tuned), tuned

    hold, tuned, by_hold = best_hold(cfg.tuning.hold_grid, tune)
    per_hold = {str(h): [_rule_row(x) for x in xs] for h, xs in by_hold.items()}
    first = folds[0][0]
    weights, history, metrics = stacked(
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


def finish_learned(
    fit: Fit, raws: list[tuple[np.ndarray, int | None]], split: str, cfg: TrainConfig
) -> TrainResult:
    """Tune threshold and hold on `raws`; fill in the metrics."""
    spec, weights, metrics = fit.spec, fit.weights, fit.metrics
    det = Detector(spec, weights)
    t = cfg.tuning

    def tune(hold: int) -> tuple[float, tuple[Tuned, list[float], list[float]]]:
        found = tune_at_hold(det, raws, hold, cfg)
        return objective(found[0], cfg), found

    hold, (tuned, _, _), by_hold = best_hold(t.hold_grid, tune)
    per_hold = {str(h): _rule_row(x) for h, (x, _, _) in by_hold.items()}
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
    if 1 in by_hold:  # the published rule: P(open) > 0.9 at every decision
        _, pre, win = by_hold[1]
        pub = cfg.published_threshold
        metrics["threshold_tuning"].update(
            published_on_time=int(
                sum((p <= pub) and (q > pub) for p, q in zip(pre, win, strict=True))
            ),
            published_premature=int(sum(p > pub for p in pre)),
        )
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


def train_fixed(
    data: TrainData, cfg: TrainConfig, seed: int, run: TrainRun, fit_fn: FitFn
) -> TrainResult:
    """`members` models on every training episode, at the config's decision rule.

    A threshold tuned on some models does not carry over to others (docs/notes/lstm-variants.md):
    their scores crowd against 1 at different places. The mean logit of several seeds
    is steadier, and the rule is chosen on the held-out folds of cross-validation.
    """
    assert cfg.fixed is not None
    everything, none = np.arange(len(data.ids)), np.arange(0)
    fits = [
        fit_fn(data, cfg, seed + j * MEMBER_SEED_STEP, run, everything, none)
        for j in range(cfg.members)
    ]
    first = fits[0]
    weights, history, metrics = first.weights, first.history, dict(first.metrics)
    if len(fits) > 1:
        weights, history, metrics = stacked(fits, ("best_epoch", "train_time_s", "train_loss"))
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


def train_learned(data: TrainData, cfg: TrainConfig, seed: int, run: TrainRun) -> TrainResult:
    """Fit the LSTM or the trees, then tune its threshold (cross-fitted or on val)."""
    fit_fn = fit_lstm if cfg.detector == "lstm" else fit_gbt
    if cfg.use_threshold == "fixed":
        return train_fixed(data, cfg, seed, run, fit_fn)
    if cfg.tuning.cross_fit_folds and cfg.tuning.ensemble:
        return train_ensemble(data, cfg, seed, run, fit_fn)
    if cfg.tuning.cross_fit_folds:
        folds = cross_fit(data, cfg, seed, run, fit_fn)
        raws = [r for _, fold_raws in folds for r in fold_raws]
        fit = fit_fn(data, cfg, seed, run, np.arange(len(data.ids)), np.arange(0))
        fit.metrics["cross_fit"] = fold_metrics(folds)
        return finish_learned(fit, raws, f"cross-fit-{cfg.tuning.cross_fit_folds}", cfg)
    train_pos, val_pos = split_episodes(data, cfg, seed)
    fit = fit_fn(data, cfg, seed, run, train_pos, val_pos)
    tune_pos, split = (val_pos, "val") if len(val_pos) else (train_pos, "train")
    raws = tuning_raws(fit, data, tune_pos, cfg, seed, run.device)
    return finish_learned(fit, raws, split, cfg)
