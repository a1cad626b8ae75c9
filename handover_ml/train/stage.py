"""The training stage: episode store + `TrainConfig` + seed → a detector artifact."""

from __future__ import annotations

import json
import logging
from pathlib import Path

import torch

from handover_core.errors import StoreError
from handover_ml.artifact import save_artifact
from handover_ml.device import describe_device, resolve_device
from handover_ml.store import EpisodeStore
from handover_ml.train.config import TrainConfig
from handover_ml.train.data import prepare
from handover_ml.train.force import train_force
from handover_ml.train.result import TrainResult, TrainRun
from handover_ml.train.rules import train_learned

log = logging.getLogger(__name__)


def train(
    store: EpisodeStore,
    cfg: TrainConfig,
    seed: int = 0,
    progress: bool = True,
    device: torch.device | str = "cpu",
) -> TrainResult:
    """Train (or calibrate) the detector `cfg.detector` on `store`; torch fits the LSTM
    on `device` (`handover_ml.device`), and the artifact's metrics record which."""
    run = TrainRun(progress, resolve_device(device) if isinstance(device, str) else device)
    if store.rate_hz <= 0:
        raise StoreError("store rate must be positive")
    if cfg.torch_threads:
        torch.set_num_threads(cfg.torch_threads)
    data = prepare(store, cfg)
    if not any(k == "handover" for k in data.kinds):
        raise StoreError("the training store has no handover episodes")
    if cfg.detector == "force-threshold":
        result = train_force(data, cfg, seed)
    else:
        result = train_learned(data, cfg, seed, run)
    used = describe_device(run.device) if cfg.detector == "lstm" else "cpu"
    spec = result.spec.model_copy(update={"metrics": {**result.spec.metrics, "device": used}})
    return TrainResult(spec, result.weights, result.history)


def write_training(result: TrainResult, out: Path) -> Path:
    """Artifact folder plus ``train_metrics.json`` and ``training_curve.png`` inside it."""
    out = save_artifact(result.spec, result.weights, Path(out))
    (out / "train_metrics.json").write_text(
        json.dumps({"metrics": result.spec.metrics, "history": result.history}, indent=2)
    )
    if result.history:
        plot_curve(result.history, out / "training_curve.png")
    return out


def plot_curve(history: list[dict[str, float]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    # A second panel only for a run that validated (use_threshold: tuned, cross_fit 0).
    validated = "val_f1" in history[0]
    fig, ax = plt.subplots(1, 2 if validated else 1, figsize=(10 if validated else 6, 3.5))
    ax = ax if validated else [ax]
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
    if validated:
        ax[1].plot(ep, [h["val_f1"] for h in history], label="validation F1")
        ax[1].plot(ep, [h["val_accuracy"] for h in history], label="validation accuracy")
        ax[1].set_xlabel("epoch")
        ax[1].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
