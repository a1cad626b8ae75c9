"""Open-loop replay: a detector streamed over a real recording."""

from __future__ import annotations

import pandas as pd

from handover_ml.detector import Detector
from handover_ml.open_loop import run_open_loop


def test_open_loop_on_a_real_recording(test1_folder, tmp_path):
    """The built-in force threshold (docs/detectors.md: |F − F0| > 8 N for 25 readings,
    F0 the mean of the first 50) over Test 1, against the recorded release.

    By hand from `Test 1/ft_sensor_data.csv.gz` (4597 rows, one per reading): |F − F0|
    first exceeds 8 N at row 4489 (8.044 N; 7.931 N at row 4488) and stays over it, so
    the 25th reading over it is row 4513. The recorded release is the last row, 4596
    (the data's README: the gripper opened at the last row); 4513 − 4596 = −83 readings,
    −166 ms at 500 Hz.
    """
    rows = run_open_loop(Detector.load("force-threshold"), test1_folder, tmp_path)
    assert len(rows) == 1
    r = rows[0]
    assert (r.n_readings, r.release_index, r.recorded_release_index) == (4597, 4513, 4596)
    assert r.delta_ms == -166.0
    table = pd.read_csv(tmp_path / "open_loop.csv")
    assert list(table.columns) == [
        "episode_id",
        "kind",
        "n_readings",
        "release_index",
        "recorded_release_index",
        "delta_ms",
    ]
    assert table.iloc[0].tolist() == [r.episode_id, "handover", 4597, 4513, 4596, -166.0]
    assert len(list(tmp_path.glob("*.png"))) == 1
