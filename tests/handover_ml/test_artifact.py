"""Artifact round trip and the errors for malformed or foreign files."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import torch

from handover_core.errors import ArtifactError
from handover_ml.artifact import SPEC_FILE, WEIGHTS_FILE, load_artifact
from handover_ml.detector import Detector
from handover_ml.train import write_training


@pytest.mark.parametrize("which", ["lstm", "gbt"])
def test_round_trip_gives_the_same_scores(
    which, tmp_path, few_store, lstm_result, gbt_result
) -> None:
    res = lstm_result if which == "lstm" else gbt_result
    out = write_training(res, tmp_path / which)
    assert (out / SPEC_FILE).is_file() and (out / WEIGHTS_FILE).is_file()
    assert (out / "train_metrics.json").is_file()
    loaded = Detector.load(out)
    spec = loaded.spec
    assert spec == res.spec
    assert spec.data_fingerprint == few_store.fingerprint()
    assert spec.threshold == res.spec.threshold and spec.published_threshold == 0.9
    assert spec.label_rule.open_len == 100 and spec.window.sequence_length == 500
    assert set(spec.train_episodes).isdisjoint(spec.val_episodes)
    assert len(spec.train_episodes) + len(spec.val_episodes) == len(few_store.episodes)
    w = few_store.episode(2).wrench
    np.testing.assert_array_equal(loaded.scores(w), Detector(res.spec, res.weights).scores(w))
    if which == "lstm":
        # The normalization fitted on the training split travels in the weights.
        _, weights = load_artifact(out)
        np.testing.assert_allclose(weights["norm_mean"], res.spec.metrics["norm_mean"], rtol=1e-6)


@pytest.fixture()
def artifact(tmp_path, lstm_result):
    return write_training(lstm_result, tmp_path / "good")


def test_missing_path(tmp_path) -> None:
    with pytest.raises(ArtifactError, match="no such detector artifact"):
        Detector.load(tmp_path / "nope")


def test_a_pickle_file_is_refused(tmp_path) -> None:
    p = tmp_path / "model.pt"
    torch.save({"w": torch.zeros(3)}, p)
    with pytest.raises(ArtifactError, match="not a detector artifact"):
        Detector.load(p)


def test_folder_without_spec(tmp_path) -> None:
    (tmp_path / "empty").mkdir()
    with pytest.raises(ArtifactError, match=f"no {SPEC_FILE}"):
        Detector.load(tmp_path / "empty")


def test_bad_json(artifact) -> None:
    (artifact / SPEC_FILE).write_text("{not json")
    with pytest.raises(ArtifactError, match="unreadable"):
        Detector.load(artifact)


def test_foreign_format(artifact) -> None:
    (artifact / SPEC_FILE).write_text(json.dumps({"format": "keras", "layers": []}))
    with pytest.raises(ArtifactError, match="not a handover-ml detector"):
        Detector.load(artifact)


def test_unknown_key_and_future_version(artifact) -> None:
    spec = json.loads((artifact / SPEC_FILE).read_text())
    (artifact / SPEC_FILE).write_text(json.dumps(spec | {"surprise": 1}))
    with pytest.raises(ArtifactError, match="surprise"):
        Detector.load(artifact)
    (artifact / SPEC_FILE).write_text(json.dumps(spec | {"format_version": 2}))
    with pytest.raises(ArtifactError, match="format_version"):
        Detector.load(artifact)


def test_corrupt_or_pickled_weights(artifact) -> None:
    (artifact / WEIGHTS_FILE).write_bytes(b"\x00\x01garbage" * 10)
    with pytest.raises(ArtifactError, match="not a valid safetensors file"):
        Detector.load(artifact)
    torch.save({"lstm.weight_ih_l0": torch.zeros(3)}, artifact / WEIGHTS_FILE)
    with pytest.raises(ArtifactError, match="not a valid safetensors file"):
        Detector.load(artifact)


def test_weights_of_another_shape(tmp_path, artifact, gbt_result) -> None:
    gbt = write_training(gbt_result, tmp_path / "gbt")
    shutil.copy(gbt / WEIGHTS_FILE, artifact / WEIGHTS_FILE)
    with pytest.raises(ArtifactError, match="weights do not fit the LSTM config"):
        Detector.load(artifact)
    (artifact / WEIGHTS_FILE).unlink()
    with pytest.raises(ArtifactError, match=f"missing {WEIGHTS_FILE}"):
        Detector.load(artifact)
