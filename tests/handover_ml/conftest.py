"""Small stores and quickly trained detectors shared by the detector tests."""

from __future__ import annotations

import pytest
import torch

from handover_ml.config import parse_config
from handover_ml.store import EpisodeStore
from handover_ml.train import TrainConfig, TrainResult, train

SMOKE_LSTM = {
    "detector": "lstm",
    "name": "lstm-smoke",
    "decision_period": 10,
    "lstm": {"hidden_size": 8, "num_layers": 1, "head_size": 8, "pool": 10},
    "optim": {"batch_size": 64, "max_epochs": 2, "samples_per_epoch": 128},
    "torch_threads": 1,
}
SMOKE_GBT = {
    "detector": "gbt-features",
    "name": "gbt-smoke",
    "decision_period": 10,
    "gbt": {"max_iter": 10, "augmented_windows": 300},
}


@pytest.fixture(scope="session")
def few_store(real_store: EpisodeStore) -> EpisodeStore:
    """Twelve real handovers (two per object group) and the disturbance recording."""
    eps = real_store.episodes
    hand = eps[eps["kind"] == "handover"]["episode_id"].tolist()
    dist = eps[eps["kind"] == "disturbance"]["episode_id"].tolist()
    return real_store.select(hand[::21][:12] + dist)


@pytest.fixture(scope="session")
def lstm_result(few_store: EpisodeStore) -> TrainResult:
    torch.set_num_threads(1)
    return train(few_store, parse_config(TrainConfig, SMOKE_LSTM), seed=0, progress=False)


@pytest.fixture(scope="session")
def gbt_result(few_store: EpisodeStore) -> TrainResult:
    return train(few_store, parse_config(TrainConfig, SMOKE_GBT), seed=0, progress=False)


SMOKE_LSTM_CROSS_FIT = {
    **SMOKE_LSTM,
    "name": "lstm-smoke-cf",
    "lstm": {**SMOKE_LSTM["lstm"], "force_change_channel": True},
    "target": {"pull": {}},
    "tuning": {"cross_fit_folds": 3, "impact_copies": 1},
}


@pytest.fixture(scope="session")
def lstm_cross_fit_result(few_store: EpisodeStore) -> TrainResult:
    """The LSTM with the force-change channel, its own target and a cross-fitted threshold."""
    torch.set_num_threads(1)
    cfg = parse_config(TrainConfig, SMOKE_LSTM_CROSS_FIT)
    return train(few_store, cfg, seed=0, progress=False)


@pytest.fixture(scope="session")
def lstm_ensemble_result(few_store: EpisodeStore) -> TrainResult:
    """Three fold models deployed together, each with its own tuned threshold."""
    torch.set_num_threads(1)
    cfg = parse_config(
        TrainConfig,
        {
            **SMOKE_LSTM_CROSS_FIT,
            "name": "lstm-smoke-ensemble",
            "tuning": {**SMOKE_LSTM_CROSS_FIT["tuning"], "ensemble": True, "hold_grid": [1, 2]},
        },
    )
    return train(few_store, cfg, seed=0, progress=False)
