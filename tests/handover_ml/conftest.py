"""Cross-fitted and ensemble detectors for the detector tests (smoke models: tests/conftest.py)."""

from __future__ import annotations

import pytest
import torch

from handover_core.config import parse_config
from handover_ml.store import EpisodeStore
from handover_ml.train import TrainConfig, TrainResult, train
from tests.helpers.configs import SMOKE_LSTM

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
