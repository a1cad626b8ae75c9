"""Open-loop replay: a detector streamed over a real recording."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest

from handover_ml.open_loop import run_open_loop

SHARED = Path("../shared/datasets/blind_handover")


def test_open_loop_on_a_real_recording(tmp_path):
    tests = sorted(p for p in SHARED.glob("Test 1 - *") if p.is_dir())
    if not tests:
        pytest.skip("shared recordings not available")
    from handover_ml.detector import Detector

    rows = run_open_loop(Detector.load("force-threshold"), tests[0], tmp_path)
    assert len(rows) == 1
    r = rows[0]
    assert r.recorded_release_index is not None and r.n_readings > 500
    table = pd.read_csv(tmp_path / "open_loop.csv")
    assert list(table.columns) == [
        "episode_id",
        "kind",
        "n_readings",
        "release_index",
        "recorded_release_index",
        "delta_ms",
    ]
    assert len(list(tmp_path.glob("*.png"))) == 1
