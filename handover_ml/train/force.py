"""The calibrated force threshold: τ and hold tuned on the training episodes.

`force-threshold` opens when |F − F₀| has stayed above τ for `hold` readings
(`handover_ml.thresholds`). For each hold of `force.hold_grid` the training episodes
(clean, and with one training impact each) are scored by the very `Detector` the
artifact deploys, and τ is tuned on those events as the learned detectors' thresholds
are (`handover_ml.thresholds.tune_on_events`: cost, budget and margin of `tuning`).
"""

from __future__ import annotations

import logging
from typing import Any

import numpy as np

from handover_ml.artifact import ArtifactSpec
from handover_ml.detector import Detector
from handover_ml.thresholds import Tuned, tune_on_events
from handover_ml.train.config import TrainConfig
from handover_ml.train.data import TrainData, base_spec, episode_impacts, impact_pool, tuning_set
from handover_ml.train.result import TrainResult
from handover_ml.train.rules import best_hold, objective

log = logging.getLogger(__name__)


def _at(spec: ArtifactSpec, tau_n: float, hold: int, **update: Any) -> ArtifactSpec:
    """`spec` with the rule |F − F0| > `tau_n` for `hold` readings."""
    force = spec.force.model_copy(update={"tau_n": tau_n, "hold": hold})  # type: ignore[union-attr]
    return spec.model_copy(update={"force": force, "threshold": tau_n, **update})


def train_force(data: TrainData, cfg: TrainConfig, seed: int) -> TrainResult:
    pos = np.arange(len(data.ids))
    cut = episode_impacts(data, pos, cfg) if cfg.augment.impacts else []
    impacts = impact_pool(cut, cfg, data.store.rate_hz, seed + 2) if cut else []
    episodes = tuning_set(data, pos, impacts, cfg, seed)
    open_len = data.store.label_rule.open_len
    tc = cfg.tuning

    # The artifact's spec, trained on every episode; the tuning varies only its rule.
    untuned = base_spec(
        cfg,
        data,
        pos,
        np.arange(0),
        detector="force-threshold",
        force=cfg.force,
        threshold=cfg.force.tau_n,
        decision_period=1,
    )

    def tune(hold: int) -> tuple[float, Tuned]:
        # The deployed rule's own scores (`Detector.raw_scores`, equal to pushing the
        # readings one by one): no decision before the baseline is known.
        det = Detector(_at(untuned, cfg.force.tau_n, hold))
        scored = [(det.raw_scores(w), r) for w, r in episodes]
        tuned = tune_on_events(scored, open_len, tc, tc.min_threshold, tc.max_threshold)[0]
        return objective(tuned, cfg), tuned

    hold, tuned, by_hold = best_hold(cfg.force.hold_grid, tune)
    per_hold = {
        str(h): {"tau_n": t.threshold, "on_time": t.on_time, "premature": t.premature}
        for h, t in by_hold.items()
    }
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
    spec = _at(untuned, tuned.threshold, hold, metrics=metrics)
    return TrainResult(ArtifactSpec.model_validate(spec.model_dump()), {})
