"""The HTML report, built from real stage outputs on a few real recordings."""

from __future__ import annotations

import json
import re

from typer.testing import CliRunner

from handover_ml.cli import app
from handover_ml.store import write_store


def test_report_from_stage_outputs(real_store, tmp_path) -> None:
    ids = list(real_store.episodes["episode_id"][:6])  # the disturbance + 5 handovers
    write_store(real_store.select(ids), tmp_path / "store")
    runner = CliRunner()
    res = runner.invoke(
        app,
        [
            "--quiet",
            "eval",
            "--detector",
            "fz-threshold",
            "--data",
            str(tmp_path / "store"),
            "--out",
            str(tmp_path / "eval"),
            "--inject-impacts",
            str(tmp_path / "store"),
        ],
    )
    assert res.exit_code == 0, res.output
    metrics = json.loads((tmp_path / "eval" / "metrics.json").read_text())
    ev = metrics["detectors"]["fz-threshold"]["clean"]["events"]
    replay = tmp_path / "replay"
    replay.mkdir()
    (replay / "summary.json").write_text(
        json.dumps(
            {
                "episodes": 60,
                "success": 59,
                "drop": 1,
                "failed_release": 0,
                "iso_violations": 0,
                "realtime_factor": 7.5,
            }
        )
    )
    res = runner.invoke(
        app,
        [
            "--quiet",
            "report",
            "--out",
            str(tmp_path / "r.html"),
            "--store",
            f"real={tmp_path / 'store'}",
            "--eval",
            f"real={tmp_path / 'eval'}",
            "--replay",
            f"compliant={replay}",
        ],
    )
    assert res.exit_code == 0, res.output
    page = (tmp_path / "r.html").read_text()
    # Dataset row: 6 episodes, 5 handovers, 1 disturbance.
    assert "<td>real</td><td>6</td><td>5</td><td>1</td>" in page
    # Detector row with the handover count and the on-time rate from metrics.json.
    on_time = f"{100 * ev['on_time_rate']:.1f}%"
    assert re.search(
        rf"<td>fz-threshold</td><td>clean</td><td>5</td><td>{re.escape(on_time)}", page
    )
    # The impacts' source, so a reader can check they are not the training ones.
    assert f"one of 5 impacts cut from {ids[0]} added to every handover" in page
    # Closed-loop rows beside the paper's figures, and the ISO check.
    row = "<td>compliant</td><td>60</td><td>59</td><td>1</td><td>0</td><td>0</td><td>1/60</td>"
    assert row in page
    assert "2/60" in page and "16/60" in page
    assert "<td>compliant</td><td>0</td><td>pass</td>" in page
    # Plots embedded, nothing linked.
    assert page.count("data:image/png;base64,") >= 3
    assert 'src="http' not in page and "src='/" not in page


def test_report_needs_inputs(tmp_path) -> None:
    res = CliRunner().invoke(app, ["report", "--out", str(tmp_path / "r.html")])
    assert res.exit_code == 2 and "nothing to report" in res.output
    res = CliRunner().invoke(
        app, ["report", "--out", str(tmp_path / "r.html"), "--eval", f"x={tmp_path}"]
    )
    assert res.exit_code == 2 and "metrics.json: cannot read report input" in res.output
