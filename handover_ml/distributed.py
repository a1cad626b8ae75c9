"""Data-parallel training across processes (`torchrun`), gloo on CPU, NCCL on GPU.

    torchrun --nproc_per_node 2 -m handover_cli train --data STORE --config params.yaml \\
        --section train --out models/lstm

torchrun sets RANK / WORLD_SIZE / MASTER_ADDR / MASTER_PORT; `init_from_env` joins the
process group. Every rank draws the same epoch permutation and trains on its own
stride of it; DistributedDataParallel averages the gradients, so the weights stay
identical on every rank (checked at the end with a checksum all-gather). Only rank 0
writes the artifact.
"""

from __future__ import annotations

import hashlib
import logging
import os
from dataclasses import dataclass

import numpy as np
import torch
import torch.distributed as dist

from handover_core.errors import HandoverError

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class DistContext:
    rank: int
    world_size: int
    backend: str

    @property
    def is_main(self) -> bool:
        return self.rank == 0


SINGLE = DistContext(rank=0, world_size=1, backend="none")


def init_from_env() -> DistContext:
    """Join the torchrun process group when WORLD_SIZE > 1, else a single process."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return SINGLE
    if not dist.is_available():
        raise HandoverError("WORLD_SIZE > 1 but torch.distributed is not available")
    backend = "nccl" if torch.cuda.is_available() else "gloo"
    if not dist.is_initialized():
        dist.init_process_group(backend=backend)
    ctx = DistContext(rank=dist.get_rank(), world_size=dist.get_world_size(), backend=backend)
    log.info("rank %d of %d (%s)", ctx.rank, ctx.world_size, backend)
    return ctx


def context() -> DistContext:
    """This process's place in the process group `init_from_env` joined (or SINGLE)."""
    if not (dist.is_available() and dist.is_initialized()):
        return SINGLE
    return DistContext(dist.get_rank(), dist.get_world_size(), dist.get_backend())


def wrap(model: torch.nn.Module, ctx: DistContext) -> torch.nn.Module:
    """DistributedDataParallel around `model` (the module itself for one process)."""
    if ctx.world_size == 1:
        return model
    return torch.nn.parallel.DistributedDataParallel(model)


def shard(rows: np.ndarray, ctx: DistContext) -> np.ndarray:
    """This rank's stride of `rows`; every rank gets the same count (the tail is cut),
    so all ranks run the same number of synchronized steps."""
    if ctx.world_size == 1:
        return rows
    n = len(rows) - len(rows) % ctx.world_size
    return rows[ctx.rank : n : ctx.world_size]


def mean_over_ranks(value: float, ctx: DistContext) -> float:
    """The mean of a per-rank scalar (e.g. the epoch's training loss)."""
    if ctx.world_size == 1:
        return value
    t = torch.tensor([value], dtype=torch.float64)
    dist.all_reduce(t, op=dist.ReduceOp.SUM)
    return float(t.item()) / ctx.world_size


def weights_checksum(model: torch.nn.Module) -> str:
    h = hashlib.sha256()
    for name, p in sorted(model.state_dict().items()):
        h.update(name.encode())
        h.update(p.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()


def check_same_weights(model: torch.nn.Module, ctx: DistContext) -> str:
    """Checksum of the weights, verified equal on every rank."""
    mine = weights_checksum(model)
    if ctx.world_size == 1:
        return mine
    every: list[str | None] = [None] * ctx.world_size
    dist.all_gather_object(every, mine)
    if len(set(every)) != 1:
        raise HandoverError(f"ranks ended with different weights: {every}")
    log.info("rank %d: weights sha256 %s (same on all %d ranks)", ctx.rank, mine, ctx.world_size)
    return mine


def shutdown(ctx: DistContext) -> None:
    if ctx.world_size > 1 and dist.is_initialized():
        dist.destroy_process_group()
