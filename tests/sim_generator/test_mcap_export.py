"""Simulated episodes as ROS 2 MCAP files: `ingest` reads them back to the same values."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from handover_ml.config import IngestConfig, WindowConfig
from handover_ml.ingest import ingest
from sim_generator.config import SimConfig
from sim_generator.generate import generate_store
from sim_generator.mcap_export import DISTURBANCE_DIR


@pytest.mark.parametrize("release_topic", [None, "/gripper/command"])
def test_mcap_round_trip(fast_cfg: SimConfig, tmp_path: Path, release_topic: str | None) -> None:
    cfg = fast_cfg.model_copy(
        update={"episodes": fast_cfg.episodes.model_copy(update={"disturbance_fraction": 0.5})}
    )
    store = generate_store(cfg, 3, 2, progress=False, mcap_dir=tmp_path)
    kinds = list(store.episodes["kind"])
    assert "handover" in kinds and "disturbance" in kinds
    for i, (eid, kind) in enumerate(zip(store.episodes["episode_id"], kinds, strict=True)):
        sub = tmp_path / (DISTURBANCE_DIR if kind == "disturbance" else "")
        dist = kind == "disturbance"
        icfg = IngestConfig(disturbance=dist, release_topic=None if dist else release_topic)
        back = ingest([sub / f"{eid}.mcap"], icfg, WindowConfig()).store
        ours = store.episode(i)
        theirs = back.episode(0)
        assert theirs.kind == kind
        assert theirs.release_index == ours.release_index
        np.testing.assert_array_equal(theirs.wrench, ours.wrench)
        np.testing.assert_array_equal(theirs.joint_velocity, ours.joint_velocity)
