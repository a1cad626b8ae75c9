"""`handover-ml info` on the real recordings."""

from __future__ import annotations

import json

from typer.testing import CliRunner

from handover_ml.cli import app
from handover_ml.config import WindowConfig
from handover_ml.store import write_store
from handover_ml.summary import summarize


def test_summary_of_real_recordings(real_store) -> None:
    s = summarize(real_store, WindowConfig())
    assert s["episodes"] == 251 and s["handover"] == 250 and s["disturbance"] == 1
    assert s["objects"] == {
        "box": 63,
        "pliers": 62,
        "scissors": 41,
        "screwdriver": 42,
        "wrench": 42,
    }
    assert s["readings"] == 1_344_355 and s["positive_readings"] == 25_000
    assert s["windows"]["total"] == 122_024 and s["windows"]["positive"] == 2_500
    assert s["joint_velocities"] == 10
    assert s["duration_s"]["total"] == round(1_344_355 / 500, 1)


def test_info_cli(real_store, tmp_path) -> None:
    small = real_store.select(list(real_store.episodes["episode_id"][:4]))
    write_store(small, tmp_path / "s")
    res = CliRunner().invoke(app, ["info", str(tmp_path / "s")])
    assert res.exit_code == 0, res.output
    out = json.loads(res.output)
    assert out["episodes"] == 4 and out["disturbance"] == 1
    res = CliRunner().invoke(app, ["info", str(tmp_path / "nope")])
    assert res.exit_code == 2 and "not an episode store (missing samples.parquet)" in res.output
