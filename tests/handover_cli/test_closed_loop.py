"""`replay --log`: the open loop, one recording streamed through each detector, writes
what the stage writes; its inputs are checked like the closed loop's."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest
from typer.testing import CliRunner

from handover_cli.app import app
from handover_ml.detector import Detector
from handover_ml.open_loop import run_open_loop

runner = CliRunner()


@pytest.fixture
def recording(shared_data: Path) -> Path:
    return next(p for p in sorted(shared_data.glob("Test 1 - *")) if p.is_dir())


def test_one_detector_writes_into_out(recording: Path, tmp_path: Path) -> None:
    out = tmp_path / "open"
    args = ["replay", "--detector", "force-threshold", "--log", str(recording)]
    r = runner.invoke(app, [*args, "--out", str(out)])
    assert r.exit_code == 0, r.output
    run_open_loop(Detector.load("force-threshold"), recording, tmp_path / "stage")
    got = pd.read_csv(out / "open_loop.csv")
    pd.testing.assert_frame_equal(got, pd.read_csv(tmp_path / "stage" / "open_loop.csv"))
    assert got["release_index"].notna().all()


def test_several_detectors_write_a_folder_each(recording: Path, tmp_path: Path) -> None:
    r = runner.invoke(
        app,
        [
            "replay",
            *("--detector", "force-threshold", "--detector", "fz-threshold"),
            *("--log", str(recording), "--out", str(tmp_path)),
        ],
    )
    assert r.exit_code == 0, r.output
    for name in ("force-threshold", "fz-threshold"):
        table = pd.read_csv(tmp_path / name / "open_loop.csv")
        assert len(table) == 1 and table["episode_id"].tolist() == [recording.name]


def test_inputs_are_checked_before_the_recording_is_read(recording: Path, tmp_path) -> None:
    r = runner.invoke(
        app,
        [
            "replay",
            *("--detector", "force-threshold", "--controller", "soft"),
            *("--log", str(recording), "--out", str(tmp_path / "open")),
        ],
    )
    assert r.exit_code == 2
    assert r.output == "error: --controller: expected compliant or stiff, got 'soft'\n"
    assert not (tmp_path / "open").exists()
