"""The LSTM's scores pinned to a reference written here from the equations.

The streaming and batch tests (test_detector.py) compare the detector's paths with one
another, so a change that moves them all at once (the baseline W0, the normalization,
the window, the pooling) passes them. Here the scores of `Detector.push` and
`Detector.raw_scores` on every reading of a real recording are compared with a numpy
reference built from the documents alone:

- the input (docs/detectors.md, `lstm-cpu`): the window of the last 500 readings,
  a decision every 10 readings from the first full window on, minus the episode's
  starting wrench W0 (the mean of its first 50 readings), average-pooled to 50 steps
  of 10 readings, normalized as (x - mean) / std with the per-channel mean and
  standard deviation of the referenced readings of the training episodes; with
  `lstm.force_change_channel` (handover_ml/lstm.py) |F - F0| of the referenced,
  pooled force appended as a seventh channel before the normalization;
- the LSTM cell as PyTorch documents it (torch.nn.LSTM: gates i, f, g, o stacked in
  that order in W_ih, W_hh, b_ih, b_hh; c' = f * c + i * g, h' = o * tanh(c')), from a
  zero state, its last hidden state through the paper's dense layers (Sec. V, Fig. 3:
  Linear → ReLU → Linear(2) → Sigmoid; P(open) is the second unit), and for several
  members the sigmoid of their mean "open" logit (docs/detectors.md).

The weights are those of untrained, seeded `lstm-cpu` members (member j drawn after
`torch.manual_seed(seed + 7919 j)`, as training draws them), read back from a saved
artifact by the names of torch's state dict.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch
from safetensors.numpy import load_file
from threadpoolctl import threadpool_limits

from handover_ml.artifact import WEIGHTS_FILE, ArtifactSpec, save_artifact
from handover_ml.config import IngestConfig, WindowConfig
from handover_ml.detector import Detector
from handover_ml.ingest import ingest
from handover_ml.lstm import LSTMConfig
from handover_ml.train import MEMBER_SEED_STEP, TrainConfig, default_train_config
from handover_ml.train.data import prepare
from handover_ml.train.lstm_fit import normalization
from handover_ml.windowing import build_window_index

# docs/detectors.md, `lstm-cpu`: the window, the decision period, the pooling, W0.
WINDOW = 500
PERIOD = 10
POOL = 10
BASELINE = 50
# The streaming cell (float32) and torch's agree with the float64 reference within
# 1e-8 here; 1e-6 leaves room for other CPUs and still sees the window one reading off.
TOL = 1e-6
SEED = 0


@pytest.fixture(autouse=True)
def _one_thread() -> Iterator[None]:
    """numpy's BLAS and torch on one thread: on two threads of a busy machine (the
    suite runs two workers on two cores) these small matrix products take 20x longer."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        with threadpool_limits(limits=1):
            yield
    finally:
        torch.set_num_threads(threads)


def read_ft(folder: Path) -> np.ndarray:
    """The readings of a test folder as its CSV holds them (dataset README: fx, fy, fz
    [N], tx, ty, tz [N·m], one row per reading), as float32: what the sensor path
    (`Detector.push`, the store) holds."""
    table = pd.read_csv(folder / "ft_sensor_data.csv.gz")
    assert list(table.columns) == ["fx", "fy", "fz", "tx", "ty", "tz"]
    return table.to_numpy(dtype=np.float64).astype(np.float32)


@pytest.fixture(scope="module")
def folders(shared_data: Path) -> tuple[Path, list[Path]]:
    """The recording scored (the first handover) and three "training" handovers, the
    first of three other objects (for the normalization statistics)."""
    table = pd.read_csv(shared_data / "episodes.csv")
    firsts = table[table["kind"] == "handover"].groupby("object", sort=False).head(1)
    paths = [shared_data / f for f in firsts["folder"]]
    return paths[0], paths[1:4]


def referenced(w: np.ndarray, baseline: bool = True) -> np.ndarray:
    """The readings minus W0, the mean of the episode's first 50 (float64); without
    `baseline` the readings themselves (`reference: none`, the paper's raw window)."""
    x = w.astype(np.float64)
    return x - x[:BASELINE].mean(axis=0) if baseline else x


def documented_normalization(
    train: list[np.ndarray], force_change: bool = False, baseline: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    """Per-channel mean and standard deviation of the referenced readings of the
    training episodes (docs/detectors.md, Training: Windows), |F - F0| as a seventh."""
    x = np.concatenate([referenced(w, baseline) for w in train])
    if force_change:
        x = np.column_stack([x, np.sqrt((x[:, :3] ** 2).sum(axis=1))])
    return x.mean(axis=0), x.std(axis=0)


def sigmoid(z: np.ndarray) -> np.ndarray:
    return 1.0 / (1.0 + np.exp(-z))


def lstm_last_hidden(x: np.ndarray, m: dict[str, np.ndarray]) -> np.ndarray:
    """torch.nn.LSTM (one layer, batch_first, zero initial state) on x (B, T, C), its
    last h, from the documented equations."""
    w_ih, w_hh = m["lstm.weight_ih_l0"].astype(np.float64), m["lstm.weight_hh_l0"]
    b = m["lstm.bias_ih_l0"].astype(np.float64) + m["lstm.bias_hh_l0"]
    n = w_hh.shape[1]
    h = np.zeros((x.shape[0], n))
    c = np.zeros((x.shape[0], n))
    for t in range(x.shape[1]):
        z = x[:, t] @ w_ih.T + h @ w_hh.astype(np.float64).T + b
        i = sigmoid(z[:, :n])
        f = sigmoid(z[:, n : 2 * n])
        g = np.tanh(z[:, 2 * n : 3 * n])
        o = sigmoid(z[:, 3 * n :])
        c = f * c + i * g
        h = o * np.tanh(c)
    return h


def open_logit(x: np.ndarray, m: dict[str, np.ndarray]) -> np.ndarray:
    """The dense layers on the last hidden state: Linear → ReLU → Linear(2); unit 1."""
    h = lstm_last_hidden(x, m)
    a = np.maximum(h @ m["head.0.weight"].astype(np.float64).T + m["head.0.bias"], 0.0)
    return (a @ m["head.2.weight"].astype(np.float64).T + m["head.2.bias"])[:, 1]


def reference_inputs(
    w: np.ndarray,
    mean: np.ndarray,
    std: np.ndarray,
    *,
    pool: int = POOL,
    period: int = PERIOD,
    baseline: bool = True,
    force_change: bool = False,
    divide: bool = True,
    reverse: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """(decision readings, the network's inputs there (D, steps, C)). `divide` and
    `reverse` give wrong inputs, to show that the comparison tells them from the
    documented one."""
    x = referenced(w, baseline)
    ends = np.arange(max(WINDOW, BASELINE) - 1, len(w), period)
    windows = np.stack([x[e - WINDOW + 1 : e + 1] for e in ends])  # oldest reading first
    if reverse:
        windows = windows[:, ::-1]
    steps = WINDOW // pool
    pooled = np.stack(
        [windows[:, s * pool : (s + 1) * pool].mean(axis=1) for s in range(steps)], axis=1
    )
    if force_change:
        mag = np.sqrt((pooled[..., :3] ** 2).sum(axis=-1, keepdims=True))
        pooled = np.concatenate([pooled, mag], axis=-1)
    return ends, (pooled - mean) / std if divide else pooled - mean


def reference_scores(x: np.ndarray, members: list[dict[str, np.ndarray]]) -> np.ndarray:
    """P(open): the sigmoid of the members' mean "open" logit (one member: its own)."""
    return sigmoid(np.mean([open_logit(x, m) for m in members], axis=0))


def members_of(path: Path) -> list[dict[str, np.ndarray]]:
    """The state dicts in an artifact's weights file (`m{j}.` prefixed for several)."""
    flat = load_file(str(path / WEIGHTS_FILE))
    if "lstm.weight_ih_l0" in flat:
        return [flat]
    k = len({name.split(".", 1)[0] for name in flat})
    return [
        {name[len(f"m{j}.") :]: v for name, v in flat.items() if name.startswith(f"m{j}.")}
        for j in range(k)
    ]


def untrained_artifact(cfg: TrainConfig, mean: np.ndarray, std: np.ndarray, out: Path) -> Path:
    """`cfg`'s members drawn as training draws them, with the given normalization."""
    weights: dict[str, np.ndarray] = {}
    for j in range(cfg.members):
        with torch.random.fork_rng():  # the session's torch generator is left as it was
            torch.manual_seed(SEED + j * MEMBER_SEED_STEP)
            model = cfg.lstm.build(cfg.window.sequence_length)
        model.set_normalization(
            torch.tensor(mean, dtype=torch.float32), torch.tensor(std, dtype=torch.float32)
        )
        prefix = f"m{j}." if cfg.members > 1 else ""
        weights |= {prefix + k: v.numpy() for k, v in model.state_dict().items()}
    spec = ArtifactSpec(
        detector="lstm",
        name=f"{cfg.name} (untrained)",
        lstm=cfg.lstm,
        window=cfg.window,
        decision_period=cfg.decision_period,
        baseline_readings=cfg.baseline_readings,
        threshold=0.5,
        member_logit_offsets=[0.0] * cfg.members if cfg.members > 1 else [],
    )
    return save_artifact(spec, weights, out)


def variant(name: str) -> TrainConfig:
    """`lstm-cpu` as shipped (three members); one member with the force-change channel;
    and the paper's input path (`lstm-paper`: the raw window, no pooling, a decision at
    every reading), sized down so that a decision per reading stays quick."""
    cfg = default_train_config()
    if name == "force-change":
        lstm = cfg.lstm.model_copy(update={"force_change_channel": True})
        cfg = cfg.model_copy(update={"lstm": lstm, "members": 1})
    if name == "paper-input":
        lstm = cfg.lstm.model_copy(
            update={"pool": 1, "reference": "none", "hidden_size": 16, "head_size": 16}
        )
        cfg = cfg.model_copy(update={"lstm": lstm, "members": 1, "decision_period": 1})
    return cfg


def _stream(det: Detector, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per reading: decisions taken so far and `probability`, pushing every reading."""
    det.reset()
    taken, prob = np.zeros(len(w), dtype=np.int64), np.zeros(len(w))
    for k, row in enumerate(w):
        det.push(row)
        taken[k], prob[k] = det.decisions_taken, det.probability
    return taken, prob


def test_config_is_the_documented_lstm_cpu() -> None:
    cfg = default_train_config()
    assert cfg.name == "lstm-cpu" and cfg.members == 3
    assert (cfg.window.sequence_length, cfg.decision_period, cfg.baseline_readings) == (
        WINDOW,
        PERIOD,
        BASELINE,
    )
    assert cfg.lstm == LSTMConfig(
        hidden_size=64, num_layers=1, head_size=256, pool=POOL, reference="episode_start"
    )


@pytest.mark.parametrize("name", ["lstm-cpu", "force-change", "paper-input"])
def test_scores_equal_the_reference(folders, tmp_path, name) -> None:
    cfg = variant(name)
    lc = cfg.lstm
    fc, baseline = lc.force_change_channel, lc.reference == "episode_start"
    scored, train = folders
    w = read_ft(scored)
    if name == "paper-input":
        # The whole window path at every reading (torch per decision): the recording's
        # last 530 readings, its pull, as an episode of its own (no W0 is read).
        w = w[-530:]
    mean, std = documented_normalization([read_ft(f) for f in train], fc, baseline)
    path = untrained_artifact(cfg, mean, std, tmp_path / name)
    members = members_of(path)
    assert len(members) == cfg.members
    for m in members:  # the stored statistics are the documented ones
        np.testing.assert_allclose(m["norm_mean"], mean, rtol=1e-6)
        np.testing.assert_allclose(m["norm_std"], std, rtol=1e-6)
    ends, x = reference_inputs(
        w,
        mean,
        std,
        pool=lc.pool,
        period=cfg.decision_period,
        baseline=baseline,
        force_change=fc,
    )
    ref = reference_scores(x, members)
    # Untrained, the scores still move with the input by far more than the tolerance.
    assert np.ptp(ref) > 100 * TOL

    det = Detector.load(path)
    # `push` runs the streaming cell where the decision period is the pooling.
    assert (det._streaming is not None) == (name != "paper-input")
    taken, prob = _stream(det, w)
    # A decision at the first full window and every period after it, none between.
    np.testing.assert_array_equal(np.flatnonzero(np.diff(taken, prepend=0)), ends)
    assert np.isnan(prob[: ends[0]]).all()
    np.testing.assert_allclose(prob[ends], ref, rtol=0, atol=TOL)
    # The batch path (torch) gives the same scores.
    batch = det.raw_scores(w)
    np.testing.assert_allclose(batch[ends], ref, rtol=0, atol=TOL)
    assert np.isnan(np.delete(batch, ends)).all()


def test_the_reference_tells_wrong_inputs_apart(folders, tmp_path) -> None:
    # The tolerance is fine enough: an input built another way (W0 not taken off, no
    # division by the std, the window in reverse order or one reading late, every 10th
    # reading instead of the pooled mean) scores off the detector by far more than it.
    cfg = variant("lstm-cpu")
    scored, train = folders
    w = read_ft(scored)
    mean, std = documented_normalization([read_ft(f) for f in train])
    path = untrained_artifact(cfg, mean, std, tmp_path / "lstm-cpu")
    members = members_of(path)
    det = Detector.load(path)
    ends, _ = reference_inputs(w, mean, std)
    got = det.raw_scores(w)[ends]
    for wrong in ({"baseline": False}, {"divide": False}, {"reverse": True}):
        _, x = reference_inputs(w, mean, std, **wrong)
        assert np.abs(reference_scores(x, members) - got).max() > 10 * TOL, wrong
    # The window one reading late (every reading moved one on).
    _, x = reference_inputs(np.concatenate([w[:1], w[:-1]]), mean, std)
    assert np.abs(reference_scores(x, members) - got).max() > 10 * TOL
    # Every 10th reading (the last of each pooled step) instead of the step's mean.
    x = referenced(w)
    sub = np.stack([x[e - WINDOW + POOL : e + 1 : POOL] for e in ends])
    assert np.abs(reference_scores((sub - mean) / std, members) - got).max() > 10 * TOL


@pytest.mark.parametrize("fc", [False, True])
def test_normalization_fit_is_the_documented_rule(folders, fc) -> None:
    # Training's statistics (handover_ml.train.lstm_fit.normalization) on a store
    # ingested from the training handovers are the documented rule computed here.
    _, train = folders
    store = ingest(train, IngestConfig(), WindowConfig()).store
    for k, f in enumerate(train):  # the store holds the CSV's readings
        np.testing.assert_array_equal(store.episode(k).wrench, read_ft(f))
    cfg = default_train_config()
    cfg = cfg.model_copy(update={"lstm": cfg.lstm.model_copy(update={"force_change_channel": fc})})
    data = prepare(store, cfg)
    index = build_window_index(data.offsets, data.labels, cfg.window)
    mean, std = normalization(data, cfg, index, np.arange(len(train)))
    want_mean, want_std = documented_normalization([read_ft(f) for f in train], fc)
    np.testing.assert_allclose(mean, want_mean, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(std, want_std, rtol=1e-9)
