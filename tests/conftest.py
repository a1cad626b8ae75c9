"""Shared fixtures: the real recordings (read-only, outside the project) and stores."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from handover_ml.config import IngestConfig, WindowConfig
from handover_ml.ingest import ingest
from handover_ml.store import EpisodeStore


@pytest.fixture(scope="session")
def shared_data(pytestconfig: pytest.Config) -> Path:
    """`../shared/datasets/blind_handover` beside the checkout (or $HANDOVER_ML_DATA)."""
    env = os.environ.get("HANDOVER_ML_DATA")
    root = (
        Path(env)
        if env
        else pytestconfig.rootpath / ".." / "shared" / "datasets" / "blind_handover"
    )
    if not (root / "episodes.csv").is_file():
        pytest.fail(f"real recordings not found at {root}")
    return root.resolve()


@pytest.fixture(scope="session")
def real_store(shared_data: Path) -> EpisodeStore:
    """All 250 handovers and the disturbance recording, ingested with the defaults."""
    return ingest([shared_data], IngestConfig(), WindowConfig()).store


@pytest.fixture(scope="session")
def test1_folder(shared_data: Path) -> Path:
    """A real handover test folder that also has joint velocities."""
    return next(shared_data.glob("Test 1 - [[]*"))
