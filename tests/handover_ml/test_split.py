"""The split stage: episodes never cross it, disturbance recordings cut between impacts."""

from __future__ import annotations

import numpy as np
from typer.testing import CliRunner

from handover_cli.app import app
from handover_ml.augment import ImpactConfig, find_impacts
from handover_ml.split import cut_disturbance, split_store
from handover_ml.store import read_store, write_store

runner = CliRunner()


def _disturbance(store):
    kinds = store.episodes["kind"].tolist()
    return store.episode(kinds.index("disturbance"))


def test_cut_disturbance_shares_the_impacts(real_store) -> None:
    ep = _disturbance(real_store)
    cfg = ImpactConfig()
    whole = find_impacts(ep.wrench, cfg)
    # The README's four impacts, and one more rise above 2 N at the end of the cut.
    assert len(whole) == 5
    a, b = cut_disturbance(ep, cfg)
    assert (a.episode_id, b.episode_id) == (f"{ep.episode_id}#a", f"{ep.episode_id}#b")
    np.testing.assert_array_equal(np.concatenate([a.wrench, b.wrench]), ep.wrench)
    np.testing.assert_array_equal(
        np.concatenate([a.joint_velocity, b.joint_velocity]), ep.joint_velocity
    )
    assert a.release_index is None and b.release_index is None
    # The cut is halfway between the end of impact 2 and the start of impact 3.
    cut = (whole[1].start + whole[1].length + whole[2].start) // 2
    assert a.n_samples == cut
    assert len(find_impacts(a.wrench, cfg)) == 2 and len(find_impacts(b.wrench, cfg)) == 3


def test_cut_disturbance_needs_two_impacts(real_store) -> None:
    ep = _disturbance(real_store)
    quiet = type(ep)(**{**ep.__dict__, "wrench": np.tile(ep.wrench[:1], (3000, 1))})
    assert cut_disturbance(quiet, ImpactConfig()) is None


def test_split_store_with_cut_disturbances(real_store) -> None:
    train, test = split_store(real_store, 0.2, seed=3, cut_disturbances=True)
    tr_ids, te_ids = set(train.episodes["episode_id"]), set(test.episodes["episode_id"])
    assert not tr_ids & te_ids
    dist = str(_disturbance(real_store).episode_id)
    assert f"{dist}#a" in tr_ids and f"{dist}#b" in te_ids and dist not in tr_ids | te_ids
    assert (train.episodes["kind"] == "handover").sum() == 200
    assert (test.episodes["kind"] == "handover").sum() == 50
    # The source's meta carries over (what the store was ingested with); counts are new.
    for part in (train, test):
        assert part.meta["ingest"] == real_store.meta["ingest"]
        assert part.meta["inputs"] == real_store.meta["inputs"]
    assert test.meta["counts"]["handover"] == 50
    # Labels are rebuilt with the store's rule: 100 positive readings per handover.
    assert int(train.labels().sum()) == 200 * 100 and int(test.labels().sum()) == 50 * 100
    # The same handovers as the plain split of the handovers alone.
    plain_tr, plain_te = split_store(real_store, 0.2, seed=3)
    hand = set(real_store.episodes["episode_id"][real_store.episodes["kind"] == "handover"])
    assert tr_ids & hand == set(plain_tr.episodes["episode_id"]) & hand
    # Without cutting, the lone disturbance recording stays whole in training.
    assert dist in set(plain_tr.episodes["episode_id"])
    assert dist not in set(plain_te.episodes["episode_id"])


def test_cli_split_cut_disturbances(real_store, tmp_path) -> None:
    src = write_store(real_store, tmp_path / "real")
    r = runner.invoke(
        app,
        [
            "split",
            str(src),
            "--cut-disturbances",
            "--out-train",
            str(tmp_path / "tr"),
            "--out-test",
            str(tmp_path / "te"),
        ],
    )
    assert r.exit_code == 0, r.output
    te = read_store(tmp_path / "te")
    assert te.meta["split"]["cut_disturbances"] is True
    assert te.episodes["kind"].tolist().count("disturbance") == 1
    assert len(te.episodes) == 51 and len(read_store(tmp_path / "tr").episodes) == 201
