"""The LSTM fit (paper Sec. V), in stages: generators, windows, normalization, the
network and its optimizer, batches, the loss, the epochs with early stopping.

Windows of the training episodes, balanced by index sampling (weighted loss,
oversampling, undersampling as in the paper); impacts from the training split's
disturbance episodes added to a share of each batch (and held pulls, drifting offsets
where configured); BCE on one-hot targets (`lstm_loss`), Adam, early stopping with
patience on the monitored loss (the paper monitors the training loss), best epoch
kept. Normalization statistics come from the training episodes only.
"""

from __future__ import annotations

import copy
import logging
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from handover_core.errors import ConfigError, StoreError
from handover_core.progress import progress_bar
from handover_ml import distributed
from handover_ml.augment import Impact, drift_windows
from handover_ml.lstm import ReleaseLSTM
from handover_ml.train.config import TrainConfig
from handover_ml.train.data import (
    TrainData,
    augment_rows,
    episode_impacts,
    episode_wrench,
    gather,
    hold_rows,
    impact_pool,
    learned_spec,
    local_start,
)
from handover_ml.train.result import Fit, TrainRun, val_metrics
from handover_ml.windowing import WindowIndex, balance, build_window_index

log = logging.getLogger(__name__)

# Windows sampled for the statistics of a window-referenced input, and scored per
# validation batch.
NORM_SAMPLE_WINDOWS = 4096
VAL_BATCH = 1024


def lstm_loss(logits: torch.Tensor, y: torch.Tensor, class_weight: torch.Tensor) -> torch.Tensor:
    """The LSTM's loss: BCE of the two logits against one-hot [do not open, open]
    targets (paper Sec. V: Sigmoid + BCE, computed stably on logits), averaged over
    the two outputs, weighted per window by its class (`weighted_loss`)."""
    target = torch.nn.functional.one_hot(y, 2).float()
    per = torch.nn.functional.binary_cross_entropy_with_logits(
        logits, target, reduction="none"
    ).mean(dim=1)
    return (per * class_weight[y]).sum() / class_weight[y].sum()


def _generators(seed: int, ctx: distributed.DistContext) -> tuple[np.random.Generator, ...]:
    """(augmentation, epoch permutation) generators.

    Under torchrun every rank draws the same epoch permutations (each trains on its
    stride) and its own augmentation; one process keeps one generator for both.
    """
    rng = np.random.default_rng(seed)
    perm_rng = rng if ctx.world_size == 1 else np.random.default_rng([seed, 1])
    if ctx.world_size > 1:
        rng = np.random.default_rng([seed, 2, ctx.rank])
    return rng, perm_rng


def _windows(
    data: TrainData, cfg: TrainConfig, train_pos: np.ndarray, val_pos: np.ndarray
) -> tuple[WindowIndex, WindowIndex]:
    """Training windows, and the evenly spaced validation windows scored per epoch."""
    index = build_window_index(data.offsets, data.labels, cfg.window)
    tr, va = index.for_episodes(train_pos), index.for_episodes(val_pos)
    if cfg.optim.val_windows and len(va) > cfg.optim.val_windows:
        keep = np.linspace(0, len(va) - 1, cfg.optim.val_windows).round().astype(np.int64)
        va = va.subset(np.unique(keep))
    if len(tr) == 0 or tr.label.min() == tr.label.max():
        raise StoreError("training windows need both classes; is the store too small?")
    return tr, va


def normalization(
    data: TrainData, cfg: TrainConfig, tr: WindowIndex, train_pos: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Per-channel (mean, std) of the network's input, from the training episodes only
    (readings after the reference; the force change as a seventh channel if used)."""
    L = cfg.window.sequence_length
    if cfg.lstm.reference == "window_start":
        # The reference moves with the window: statistics of referenced training windows.
        k = cfg.lstm.reference_readings
        n = min(len(tr), NORM_SAMPLE_WINDOWS)
        pick = np.unique(np.linspace(0, len(tr) - 1, n).round().astype(int))
        allw = gather(data, tr, pick, L).astype(np.float64)
        allw = (allw - allw[:, :k].mean(axis=1, keepdims=True)).reshape(-1, allw.shape[-1])
    else:
        use_ref = cfg.lstm.reference == "episode_start"
        parts = []
        for i in train_pos:
            w = episode_wrench(data, int(i)).astype(np.float64)
            parts.append(w - data.baseline[i] if use_ref else w)
        allw = np.concatenate(parts)
    if cfg.lstm.force_change_channel:
        allw = np.concatenate([allw, np.linalg.norm(allw[:, :3], axis=1, keepdims=True)], axis=1)
    mean, std = allw.mean(axis=0), allw.std(axis=0)
    return mean, np.where(std < 1e-6, 1.0, std)


@dataclass
class _Batches:
    """Batches of windows as the network reads them, augmented for training."""

    data: TrainData
    cfg: TrainConfig
    pool: list[Impact]
    rng: np.random.Generator
    device: torch.device

    def tensors(
        self, idx: WindowIndex, rows: np.ndarray, aug: bool
    ) -> tuple[torch.Tensor, torch.Tensor | None, torch.Tensor]:
        """(windows, reference or None, labels) of rows `rows` of `idx`."""
        data, cfg, rng = self.data, self.cfg, self.rng
        L = cfg.window.sequence_length
        w = gather(data, idx, rows, L)
        if aug and self.pool:
            w = w.copy()
            augment_rows(data, idx, rows, w, self.pool, cfg.augment, rng)
        if aug and cfg.augment.hold.probability > 0:
            held = hold_rows(data, idx, rows, w, cfg.augment.hold, rng)
        else:
            held = 0
        if aug and cfg.augment.drift.probability > 0:
            start = local_start(data, idx, rows, L) + held
            drift_windows(w, start, cfg.augment.drift, data.store.rate_hz, rng)
        ref = torch.from_numpy(data.baseline[idx.episode[rows]].astype(np.float32))
        y = torch.from_numpy(idx.label[rows].astype(np.int64))
        use_ref = cfg.lstm.reference == "episode_start"
        x = torch.from_numpy(np.ascontiguousarray(w))
        d = self.device
        return x.to(d), (ref.to(d) if use_ref else None), y.to(d)


def _validation(model: ReleaseLSTM, batches: _Batches, va: WindowIndex) -> dict[str, float]:
    """Loss, accuracy and F1 on the validation windows ({} without any)."""
    if not len(va):
        return {}
    model.eval()
    probs, losses, n = [], 0.0, 0
    with torch.inference_mode():
        for k in range(0, len(va), VAL_BATCH):
            r = np.arange(k, min(k + VAL_BATCH, len(va)))
            x, ref, y = batches.tensors(va, r, aug=False)
            logits = model(x, ref)
            target = torch.nn.functional.one_hot(y, 2).float()
            bce = torch.nn.functional.binary_cross_entropy_with_logits(
                logits, target, reduction="sum"
            )
            losses += float(bce) / 2
            n += len(r)
            probs.append(torch.sigmoid(logits[:, 1]).cpu().numpy())
    model.train()
    return {"val_loss": losses / n, **val_metrics(np.concatenate(probs), va.label)}


@dataclass
class _Optimization:
    """The network, what updates it, and how an epoch is drawn."""

    model: ReleaseLSTM
    net: torch.nn.Module  # the model, or its DistributedDataParallel wrapper
    opt: torch.optim.Optimizer
    sched: torch.optim.lr_scheduler.LRScheduler | None
    class_weight: torch.Tensor
    rows: np.ndarray  # the balanced training rows
    per_epoch: int
    n_batches: int
    ctx: distributed.DistContext


def _optimization(
    cfg: TrainConfig,
    tr: WindowIndex,
    mean: np.ndarray,
    std: np.ndarray,
    seed: int,
    ctx: distributed.DistContext,
    device: torch.device,
) -> _Optimization:
    # Built (its initial weights drawn) on the CPU, then moved: the same seed gives the
    # same start on every device.
    model = cfg.lstm.build(cfg.window.sequence_length)
    model.set_normalization(
        torch.tensor(mean, dtype=torch.float32), torch.tensor(std, dtype=torch.float32)
    )
    model.to(device)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.optim.learning_rate)
    net = distributed.wrap(model, ctx)  # DistributedDataParallel under torchrun
    bal = balance(tr.label, cfg.balance, seed)
    per_epoch = min(cfg.optim.samples_per_epoch or len(bal.rows), len(bal.rows))
    bs = cfg.optim.batch_size
    n_batches = (len(distributed.shard(np.arange(per_epoch), ctx)) + bs - 1) // bs
    sched = (
        torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=n_batches * cfg.optim.max_epochs)
        if cfg.optim.lr_schedule == "cosine"
        else None
    )
    cw = torch.tensor(bal.class_weight, dtype=torch.float32, device=device)
    return _Optimization(model, net, opt, sched, cw, bal.rows, per_epoch, n_batches, ctx)


def _train_epoch(
    o: _Optimization,
    cfg: TrainConfig,
    batches: _Batches,
    tr: WindowIndex,
    rows: np.ndarray,
    advance: Any,
) -> float:
    """One pass over `rows`; the mean training loss of this rank's windows."""
    bs = cfg.optim.batch_size
    total, count = 0.0, 0
    for k in range(0, len(rows), bs):
        x, ref, y = batches.tensors(tr, rows[k : k + bs], aug=True)
        o.opt.zero_grad()
        loss = lstm_loss(o.net(x, ref), y, o.class_weight)
        loss.backward()
        if cfg.optim.grad_clip:
            torch.nn.utils.clip_grad_norm_(o.model.parameters(), cfg.optim.grad_clip)
        o.opt.step()
        if o.sched is not None:
            o.sched.step()
        total += float(loss.detach()) * len(y)
        count += len(y)
        advance(f"loss {total / count:.4f}")
    return total / count


@dataclass
class _Best:
    loss: float = np.inf
    epoch: int = 0
    state: dict[str, Any] | None = None


def _epochs(
    o: _Optimization,
    cfg: TrainConfig,
    batches: _Batches,
    tr: WindowIndex,
    va: WindowIndex,
    perm_rng: np.random.Generator,
    progress: bool,
    t0: float,
) -> tuple[list[dict[str, float]], _Best]:
    """Epochs until `max_epochs` or `patience` epochs without a better monitored loss."""
    history: list[dict[str, float]] = []
    best, stale = _Best(), 0
    with progress_bar(progress) as prog:
        ep_task = prog.add_task("epochs", total=cfg.optim.max_epochs, status="")
        b_task = prog.add_task("batches", total=o.n_batches, status="")
        o.model.train()
        for epoch in range(cfg.optim.max_epochs):
            rows = distributed.shard(perm_rng.permutation(o.rows)[: o.per_epoch], o.ctx)
            prog.reset(b_task, total=o.n_batches)

            def advance(status: str) -> None:
                prog.update(b_task, advance=1, status=status)

            loss = _train_epoch(o, cfg, batches, tr, rows, advance)
            rec = {
                "epoch": epoch + 1,
                "train_loss": distributed.mean_over_ranks(loss, o.ctx),
                **_validation(o.model, batches, va),
                "elapsed_s": time.perf_counter() - t0,
            }
            history.append(rec)
            mon = rec.get(cfg.optim.monitor, rec["train_loss"])
            info = " ".join(
                f"{k} {v:.4f}" for k, v in rec.items() if k not in ("epoch", "elapsed_s")
            )
            prog.update(ep_task, advance=1, status=info)
            log.info("epoch %d: %s", epoch + 1, info)
            if mon < best.loss:
                best, stale = _Best(mon, epoch + 1, copy.deepcopy(o.model.state_dict())), 0
            else:
                stale += 1
                if stale >= cfg.optim.patience:
                    log.info("early stop after epoch %d (best %d)", epoch + 1, best.epoch)
                    break
    return history, best


def fit_lstm(
    data: TrainData,
    cfg: TrainConfig,
    seed: int,
    run: TrainRun,
    train_pos: np.ndarray,
    val_pos: np.ndarray,
) -> Fit:
    t0, c0 = time.perf_counter(), time.process_time()
    torch.manual_seed(seed)
    ctx = distributed.context()
    if ctx.world_size > 1 and run.device.type != "cpu":
        raise ConfigError("--device: data-parallel training (torchrun) runs on the CPU")
    rng, perm_rng = _generators(seed, ctx)
    impacts = episode_impacts(data, train_pos, cfg) if cfg.augment.impacts else []
    pool = impact_pool(impacts, cfg, data.store.rate_hz, seed + 1) if impacts else []
    tr, va = _windows(data, cfg, train_pos, val_pos)
    mean, std = normalization(data, cfg, tr, train_pos)
    o = _optimization(cfg, tr, mean, std, seed, ctx, run.device)
    batches = _Batches(data, cfg, pool, rng, run.device)
    history, best = _epochs(o, cfg, batches, tr, va, perm_rng, run.progress, t0)
    assert best.state is not None
    o.model.load_state_dict(best.state)
    distributed.check_same_weights(o.model, ctx)
    weights = {k: v.detach().cpu().numpy() for k, v in o.model.state_dict().items()}
    metrics: dict[str, Any] = {
        "best_epoch": best.epoch,
        "epochs": len(history),
        "monitor": cfg.optim.monitor,
        "best_monitored_loss": float(best.loss),
        "train_windows": int(len(tr)),
        "train_positive": int(tr.label.sum()),
        "impacts": len(impacts),
        "norm_mean": mean.tolist(),
        "norm_std": std.tolist(),
        **{k: v for k, v in history[best.epoch - 1].items() if k != "epoch"},
    }
    spec = learned_spec(
        cfg, data, train_pos, val_pos, metrics, (t0, c0), detector="lstm", lstm=cfg.lstm
    )
    return Fit(spec, weights, impacts, metrics, history)
