"""`--device auto|cpu|cuda`: the CPU by default, recorded in the artifact, a one-line error
for a CUDA device the machine does not have; on a machine with one, a model trained there
scores as on the CPU."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from handover_cli.app import app
from handover_core.config import parse_config
from handover_core.errors import ConfigError
from handover_ml.detector import Detector
from handover_ml.device import describe_device, resolve_device
from handover_ml.store import EpisodeStore, write_store
from handover_ml.train import TrainConfig, TrainResult, train, write_training
from tests.helpers.configs import SMOKE_LSTM

runner = CliRunner()
no_cuda = pytest.mark.skipif(torch.cuda.is_available(), reason="this machine has CUDA")
needs_cuda = pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")


@pytest.mark.parametrize(("has_cuda", "auto"), [(False, "cpu"), (True, "cuda")])
def test_resolve_device(monkeypatch, has_cuda: bool, auto: str) -> None:
    # `--device auto`: CUDA where the machine has it, the CPU otherwise
    # (docs/detectors.md); `cpu` whatever the machine has.
    monkeypatch.setattr(torch.cuda, "is_available", lambda: has_cuda)
    assert resolve_device("auto") == torch.device(auto)
    assert resolve_device("cpu") == torch.device("cpu")
    if has_cuda:
        assert resolve_device("cuda") == torch.device("cuda")
    with pytest.raises(ConfigError, match="--device: expected one of auto, cpu, cuda"):
        resolve_device("gpu")


@no_cuda
def test_cuda_without_a_device_is_an_error() -> None:
    with pytest.raises(ConfigError, match="--device cuda: no CUDA device is available"):
        resolve_device("cuda")


def test_the_artifact_records_the_device(lstm_result: TrainResult, gbt_result) -> None:
    assert lstm_result.metrics["device"] == describe_device(torch.device("cpu")) == "cpu"
    assert gbt_result.metrics["device"] == "cpu"  # the trees are fitted by scikit-learn


@pytest.fixture(scope="module")
def stores(tmp_path_factory, few_store: EpisodeStore) -> tuple[Path, Path]:
    tmp = tmp_path_factory.mktemp("device")
    ids = few_store.episodes["episode_id"].tolist()
    return (
        write_store(few_store.select(ids[:6] + ids[-1:]), tmp / "train"),
        write_store(few_store.select(ids[6:12]), tmp / "test"),
    )


@pytest.fixture(scope="module")
def model(tmp_path_factory, lstm_result: TrainResult) -> Path:
    return write_training(lstm_result, tmp_path_factory.mktemp("device-model") / "lstm")


@no_cuda
@pytest.mark.parametrize("command", ["train", "eval", "replay", "serve"])
def test_every_torch_command_refuses_a_missing_cuda_in_one_line(
    command: str, stores: tuple[Path, Path], model: Path, tmp_path: Path
) -> None:
    train_dir, test_dir = stores
    args = {
        "train": ["--data", str(train_dir), "--out", str(tmp_path / "m")],
        "eval": ["--detector", str(model), "--data", str(test_dir), "--out", str(tmp_path)],
        "replay": ["--detector", str(model), "--episodes", "1", "--out", str(tmp_path)],
        "serve": ["--detector", str(model)],
    }[command]
    r = runner.invoke(app, [command, *args, "--device", "cuda"])
    assert r.exit_code == 2, r.output
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: --device cuda: no CUDA device")
    assert not (tmp_path / "m").exists()  # nothing written


def test_cli_train_on_the_cpu_records_it(stores: tuple[Path, Path], tmp_path: Path) -> None:
    cfg = tmp_path / "lstm.yaml"
    cfg.write_text(json.dumps(SMOKE_LSTM | {"optim": {"max_epochs": 1, "samples_per_epoch": 64}}))
    out = tmp_path / "model"
    r = runner.invoke(
        app, ["train", "--data", str(stores[0]), "--config", str(cfg), "--out", str(out)]
    )
    assert r.exit_code == 0, r.output
    spec = json.loads((out / "detector.json").read_text())
    assert spec["metrics"]["device"] == "cpu"
    metrics = json.loads((out / "train_metrics.json").read_text())["metrics"]
    assert metrics["device"] == "cpu"


@needs_cuda
def test_a_model_trained_on_cuda_scores_the_same_on_the_cpu(
    few_store: EpisodeStore, tmp_path: Path
) -> None:
    torch.set_num_threads(1)
    res = train(few_store, parse_config(TrainConfig, SMOKE_LSTM), seed=0, device="cuda")
    assert res.metrics["device"].startswith("cuda:")
    path = write_training(res, tmp_path / "lstm")
    on_cpu, on_gpu = Detector.load(path), Detector.load(path, device="cuda")
    w = few_store.episode(0).wrench
    a, b = on_cpu.raw_scores(w), on_gpu.raw_scores(w)
    m = np.isfinite(a)
    assert m.any() and np.array_equal(m, np.isfinite(b))
    np.testing.assert_allclose(a[m], b[m], atol=1e-5)
