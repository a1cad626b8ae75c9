"""`handover-ml info` on the real recordings."""

from __future__ import annotations

import json

from typer.testing import CliRunner

from handover_cli.app import app
from handover_ml.config import WindowConfig
from handover_ml.store import write_store
from handover_ml.summary import summarize_store


def test_summary_of_real_recordings(real_store) -> None:
    s = summarize_store(real_store, WindowConfig())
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


def test_merge_shards_equals_whole(real_store, tmp_path) -> None:
    ids = list(real_store.episodes["episode_id"][:5])
    whole = real_store.select(ids)
    write_store(real_store.select(ids[:2]), tmp_path / "a")
    write_store(real_store.select(ids[2:]), tmp_path / "b")
    res = CliRunner().invoke(
        app, ["merge", str(tmp_path / "a"), str(tmp_path / "b"), "--out", str(tmp_path / "m")]
    )
    assert res.exit_code == 0, res.output
    from handover_ml.store import read_store

    m = read_store(tmp_path / "m")
    assert list(m.episodes["episode_id"]) == ids
    assert (m.wrench() == whole.wrench()).all() and (m.labels() == whole.labels()).all()
    assert m.meta["counts"]["episodes"] == 5
    assert m.meta["counts"]["positive"] == int(whole.labels().sum())
    # The same episode twice is refused.
    res = CliRunner().invoke(
        app, ["merge", str(tmp_path / "a"), str(tmp_path / "a"), "--out", str(tmp_path / "m2")]
    )
    assert res.exit_code == 2 and "episode ids repeat" in res.output
    assert not (tmp_path / "m2").exists()


def test_split_by_episode(real_store, tmp_path) -> None:
    from handover_ml.store import read_store

    ids = list(real_store.episodes["episode_id"][:21])  # 1 disturbance + 20 handovers
    write_store(real_store.select(ids), tmp_path / "s")

    def split(out_train: str, out_test: str) -> None:
        args = ["split", str(tmp_path / "s"), "--out-train", str(tmp_path / out_train)]
        args += ["--out-test", str(tmp_path / out_test), "--test-fraction", "0.25"]
        res = CliRunner().invoke(app, [*args, "--seed", "3"])
        assert res.exit_code == 0, res.output

    split("tr", "te")
    tr, te = read_store(tmp_path / "tr"), read_store(tmp_path / "te")
    a, b = set(tr.episodes["episode_id"]), set(te.episodes["episode_id"])
    assert not a & b and a | b == set(ids)
    assert len(b) == 5 and (te.episodes["kind"] == "handover").all()  # lone disturbance trains
    assert te.meta["split"]["seed"] == 3
    # The same seed into other folders: the same split.
    split("tr2", "te2")
    tr2, te2 = read_store(tmp_path / "tr2"), read_store(tmp_path / "te2")
    assert te2.episodes["episode_id"].tolist() == te.episodes["episode_id"].tolist()
    assert tr2.episodes["episode_id"].tolist() == tr.episodes["episode_id"].tolist()
