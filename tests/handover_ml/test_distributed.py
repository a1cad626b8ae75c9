"""DDP training: two CPU processes under torchrun (gloo) end with the same weights."""

from __future__ import annotations

import re
import subprocess
import sys

import yaml

from handover_ml.artifact import load_artifact
from handover_ml.store import write_store

TINY = {
    "detector": "lstm",
    "name": "lstm-ddp",
    "window": {"sequence_length": 500, "stride": 10},
    "decision_period": 10,
    "lstm": {
        "hidden_size": 8,
        "num_layers": 1,
        "head_size": 8,
        "pool": 10,
        "reference": "episode_start",
    },
    "optim": {"learning_rate": 0.004, "batch_size": 32, "max_epochs": 2, "samples_per_epoch": 128},
    "augment": {"impacts": True},
    "torch_threads": 1,
}


def test_two_cpu_processes_reach_the_same_weights(real_store, tmp_path) -> None:
    ids = list(real_store.episodes["episode_id"][:9])  # the disturbance + 8 handovers
    write_store(real_store.select(ids), tmp_path / "store")
    cfg = tmp_path / "train.yaml"
    cfg.write_text(yaml.safe_dump({"train": TINY}))
    cmd = [
        sys.executable,
        "-m",
        "torch.distributed.run",
        "--standalone",
        "--nnodes",
        "1",
        "--nproc_per_node",
        "2",
        "-m",
        "handover_cli",
        "-v",
        "train",
        "--data",
        str(tmp_path / "store"),
        "--config",
        str(cfg),
        "--section",
        "train",
        "--out",
        str(tmp_path / "model"),
    ]
    res = subprocess.run(
        cmd,
        capture_output=True,
        text=True,
        timeout=600,
        env={"OMP_NUM_THREADS": "1", "PATH": "/usr/bin:/bin"},
    )
    log = res.stdout + res.stderr
    assert res.returncode == 0, log
    sums = re.findall(r"rank (\d): weights sha256 ([0-9a-f]{64}) \(same on all 2 ranks\)", log)
    assert sorted(r for r, _ in sums) == ["0", "1"], log
    assert len({h for _, h in sums}) == 1
    assert "rank 0 of 2 (gloo)" in log and "rank 1 of 2 (gloo)" in log
    spec, weights = load_artifact(tmp_path / "model")
    assert spec.name == "lstm-ddp" and weights
