"""The tree detector's features pinned to a reference written here from their
documented definitions (the `handover_ml.features` docstring; docs/detectors.md names
them, 58 hand-made window features).

Every feature is of the wrench change x = W - W0, W0 the mean of the episode's first
50 readings, over the last `spans` (25, 100, 250) readings of the window of 500 that
ends at a decision reading (the first full window, then every 10 readings):

- force change d = |F - F0| (N): its last value; per span its mean, max, min and
  least-squares slope against time (N/s); the fraction of the longest span above
  2, 5 and 10 N;
- torque change |T - T0| (N·m): its last value and per span its mean;
- per axis fx..tz: per span its standard deviation, and its mean over the shortest;
- local change: |F - F_ref|, F_ref the mean of the first 25 of the last 250 (500)
  readings of the window: its last value and per span its mean and max.

`window_features` on windows of a real recording, and the features `Detector.push` and
`Detector.raw_scores` hand to the trees of a `gbt-features` artifact, are compared with
the reference; the slope here comes from numpy's least-squares fit.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from threadpoolctl import threadpool_limits

from handover_ml.artifact import ArtifactSpec, save_artifact
from handover_ml.detector import Detector
from handover_ml.features import FeatureConfig, window_features
from handover_ml.train import load_train_config

WINDOW = 500
PERIOD = 10
BASELINE = 50
RATE_HZ = 500.0
SPANS = (25, 100, 250)
LEVELS_N = (2.0, 5.0, 10.0)
LOCAL_REFS = (250, 500)
LOCAL_READINGS = 25
AXES = ("fx", "fy", "fz", "tx", "ty", "tz")
RTOL = ATOL = 1e-9


@pytest.fixture(autouse=True)
def _one_thread() -> Iterator[None]:
    """numpy's BLAS on one thread: on two threads of a busy machine (the suite runs two
    workers on two cores) small matrix products take many times longer."""
    with threadpool_limits(limits=1):
        yield


def read_ft(folder: Path) -> np.ndarray:
    """A test folder's readings (dataset README: fx..tz in N and N·m) as float32, as the
    sensor path holds them."""
    table = pd.read_csv(folder / "ft_sensor_data.csv.gz")
    assert list(table.columns) == list(AXES)
    return table.to_numpy(dtype=np.float64).astype(np.float32)


@pytest.fixture(scope="module")
def recording(shared_data: Path) -> np.ndarray:
    """The first handover of the shared recordings."""
    table = pd.read_csv(shared_data / "episodes.csv")
    first = table[table["kind"] == "handover"]["folder"].iloc[0]
    return read_ft(shared_data / first)


def decision_windows(w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The decision readings and the windows of 500 readings that end there."""
    ends = np.arange(max(WINDOW, BASELINE) - 1, len(w), PERIOD)
    return ends, np.stack([w[e - WINDOW + 1 : e + 1] for e in ends])


def episode_w0(w: np.ndarray) -> np.ndarray:
    return w[:BASELINE].astype(np.float64).mean(axis=0)


def magnitude(v: np.ndarray) -> np.ndarray:
    return np.sqrt((v**2).sum(axis=-1))


def reference_features(windows: np.ndarray, w0: np.ndarray) -> dict[str, np.ndarray]:
    """The documented features of (D, 500, 6) windows of an episode whose W0 is `w0`."""
    x = windows.astype(np.float64) - w0
    d, dt = magnitude(x[..., :3]), magnitude(x[..., 3:])
    out = {"d_now_n": d[:, -1], "dt_now_nm": dt[:, -1]}
    for n in SPANS:
        dn = d[:, -n:]
        t_s = np.arange(n) / RATE_HZ
        out |= {
            f"d_mean_{n}": dn.mean(axis=1),
            f"d_max_{n}": dn.max(axis=1),
            f"d_min_{n}": dn.min(axis=1),
            f"d_slope_{n}": np.polyfit(t_s, dn.T, 1)[0],
            f"dt_mean_{n}": dt[:, -n:].mean(axis=1),
        }
        for a, axis in enumerate(AXES):
            v = x[:, -n:, a]
            spread = np.sqrt(((v - v.mean(axis=1, keepdims=True)) ** 2).mean(axis=1))
            out[f"{axis}_std_{n}"] = spread
    for a, axis in enumerate(AXES):
        out[f"{axis}_mean_{min(SPANS)}"] = x[:, -min(SPANS) :, a].mean(axis=1)
    longest = d[:, -max(SPANS) :]
    for level in LEVELS_N:
        out[f"d_above_{level:g}n"] = (longest > level).mean(axis=1)
    for r in LOCAL_REFS:
        # The first 25 of the window's last r readings.
        ref = x[:, WINDOW - r : WINDOW - r + LOCAL_READINGS, :3].mean(axis=1)
        dl = magnitude(x[..., :3] - ref[:, None, :])
        out[f"dloc{r}_now"] = dl[:, -1]
        for n in SPANS:
            out[f"dloc{r}_mean_{n}"] = dl[:, -n:].mean(axis=1)
            out[f"dloc{r}_max_{n}"] = dl[:, -n:].max(axis=1)
    return out


def assert_features_equal(got: np.ndarray, names: list[str], want: dict[str, np.ndarray]) -> None:
    assert got.shape == (len(next(iter(want.values()))), len(want))
    for k, name in enumerate(names):
        np.testing.assert_allclose(got[:, k], want[name], rtol=RTOL, atol=ATOL, err_msg=name)


@pytest.fixture(scope="module")
def features_cfg(pytestconfig: pytest.Config) -> FeatureConfig:
    """The features of `gbt-features` (configs/gbt.yaml), the documented ones."""
    cfg = load_train_config(pytestconfig.rootpath / "configs" / "gbt.yaml")
    assert cfg.detector == "gbt-features"
    assert (cfg.window.sequence_length, cfg.decision_period, cfg.baseline_readings) == (
        WINDOW,
        PERIOD,
        BASELINE,
    )
    f = cfg.features
    assert (f.spans, f.levels_n, f.local_refs, f.local_ref_readings) == (
        SPANS,
        LEVELS_N,
        LOCAL_REFS,
        LOCAL_READINGS,
    )
    assert f.history == WINDOW
    return f


def test_feature_names_are_the_documented_58(features_cfg) -> None:
    want = reference_features(np.zeros((1, WINDOW, 6), dtype=np.float32), np.zeros(6))
    names = features_cfg.names()
    assert len(names) == len(set(names)) == 58
    assert set(names) == set(want)


def test_window_features_equal_the_reference(recording, features_cfg) -> None:
    ends, windows = decision_windows(recording)
    w0 = episode_w0(recording)
    want = reference_features(windows, w0)
    got = window_features(windows, np.broadcast_to(w0, (len(ends), 6)), features_cfg, RATE_HZ)
    assert_features_equal(got, features_cfg.names(), want)
    # The recording's pull takes the force change over every level and makes the
    # local changes differ from the episode-start one: no feature is trivially equal.
    assert want["d_above_10n"].max() > 0 and want["d_max_250"].max() > 10.0
    assert np.abs(want["dloc250_now"] - want["d_now_n"]).max() > 1.0
    assert all(np.ptp(v) > 0 for v in want.values())


class _Recorder:
    """Trees that keep the features they are given."""

    def __init__(self, trees: object) -> None:
        self.trees, self.seen = trees, []

    def probability(self, x: np.ndarray) -> np.ndarray:
        self.seen.append(np.array(x))
        return self.trees.probability(x)  # type: ignore[attr-defined]


def test_detector_gives_the_trees_the_reference_features(
    recording, features_cfg, tmp_path, monkeypatch
) -> None:
    # An artifact of one leaf (P(open) 0.5): the features, not the trees, are tested.
    leaf = {
        "feature": np.zeros(1, np.int64),
        "threshold": np.zeros(1),
        "left": np.zeros(1, np.int64),
        "right": np.zeros(1, np.int64),
        "is_leaf": np.ones(1, np.uint8),
        "value": np.zeros(1),
        "missing_left": np.zeros(1, np.uint8),
        "roots": np.zeros(1, np.int64),
    }
    spec = ArtifactSpec(
        detector="gbt-features",
        name="gbt-features (one leaf)",
        features=features_cfg,
        gbt_baseline=0.0,
        gbt_n_features=58,
        decision_period=PERIOD,
        baseline_readings=BASELINE,
        threshold=0.9975,
    )
    det = Detector.load(save_artifact(spec, leaf, tmp_path / "gbt"))
    rec = _Recorder(det.scorer.trees)  # type: ignore[attr-defined]
    monkeypatch.setattr(det.scorer, "trees", rec)
    ends, windows = decision_windows(recording)
    want = reference_features(windows, episode_w0(recording))
    names = features_cfg.names()

    det.reset()
    taken = np.zeros(len(recording), dtype=np.int64)
    for k, row in enumerate(recording):
        det.push(row)
        taken[k] = det.decisions_taken
    np.testing.assert_array_equal(np.flatnonzero(np.diff(taken, prepend=0)), ends)
    assert_features_equal(np.concatenate(rec.seen), names, want)

    rec.seen.clear()
    det.raw_scores(recording)
    assert_features_equal(np.concatenate(rec.seen), names, want)
