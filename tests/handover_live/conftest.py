"""A smoke LSTM written as an artifact, real handovers it releases on, the simulator's
default config for the cells on the wire."""

from __future__ import annotations

from pathlib import Path

import pytest

from handover_ml.detector import Detector
from handover_ml.store import Episode, EpisodeStore
from handover_ml.train import TrainResult, write_training
from sim_generator.config import load_sim_config


@pytest.fixture(scope="session")
def lstm_artifact(lstm_result: TrainResult, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_training(lstm_result, tmp_path_factory.mktemp("live") / "lstm")


@pytest.fixture(scope="session")
def released_handovers(real_store: EpisodeStore, lstm_artifact: Path) -> list[Episode]:
    """The three shortest of the first 40 handovers on which the smoke LSTM releases."""
    det = Detector.load(lstm_artifact)
    eps = [real_store.episode(i) for i in range(40)]
    hits = [e for e in eps if e.kind == "handover" and det.first_release(e.wrench) is not None]
    assert len(hits) >= 3, "the smoke LSTM should release on some real handovers"
    return sorted(hits, key=lambda e: e.n_samples)[:3]


@pytest.fixture(scope="session")
def sim() -> object:
    """The simulator's default config (`replay`'s, and the cell's)."""
    return load_sim_config(None)
