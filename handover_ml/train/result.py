"""What training produces: the artifact of `train` and a learned detector's fit."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from sklearn.metrics import accuracy_score, f1_score

from handover_ml.artifact import ArtifactSpec
from handover_ml.augment import Impact

if TYPE_CHECKING:
    from handover_ml.train.config import TrainConfig
    from handover_ml.train.data import TrainData


@dataclass(frozen=True)
class TrainRun:
    """How a training runs, apart from what it learns: progress bars, and where torch
    fits the LSTM (`--device`; the trees and the threshold run on the CPU)."""

    progress: bool = False
    device: torch.device = field(default_factory=lambda: torch.device("cpu"))


@dataclass
class TrainResult:
    spec: ArtifactSpec
    weights: dict[str, np.ndarray]
    history: list[dict[str, float]] = field(default_factory=list)

    @property
    def metrics(self) -> dict[str, Any]:
        return self.spec.metrics


@dataclass
class Fit:
    """A learned detector before its threshold is tuned."""

    spec: ArtifactSpec
    weights: dict[str, np.ndarray]
    impacts: list[Impact]  # the impacts cut from its training disturbances
    metrics: dict[str, Any]
    history: list[dict[str, float]]


# A detector's fit: (data, cfg, seed, run, training positions, validation positions)
# → Fit; `fit_lstm` and `fit_gbt`.
FitFn = Callable[["TrainData", "TrainConfig", int, TrainRun, np.ndarray, np.ndarray], Fit]


def val_metrics(probs: np.ndarray, labels: np.ndarray) -> dict[str, float]:
    pred = (probs > 0.5).astype(int)
    return {
        "val_accuracy": float(accuracy_score(labels, pred)),
        "val_f1": float(f1_score(labels, pred, zero_division=0)),
    }
