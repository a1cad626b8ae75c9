"""Training: a few steps on real recordings, the written outputs, config errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from handover_cli.app import app
from handover_core.config import parse_config
from handover_core.errors import ConfigError
from handover_ml.store import write_store
from handover_ml.train import TrainConfig, load_train_config, train, write_training

runner = CliRunner()


def test_few_step_lstm_training(lstm_result, few_store, tmp_path) -> None:
    res = lstm_result
    assert [h["epoch"] for h in res.history] == [1, 2]
    assert all(np.isfinite(h["train_loss"]) and h["train_loss"] > 0 for h in res.history)
    assert {"val_loss", "val_f1", "val_accuracy"} <= set(res.history[0])
    m = res.metrics
    assert m["best_epoch"] in (1, 2) and m["impacts"] == 5  # the disturbance is in training
    tt = m["threshold_tuning"]
    assert 0.0 < res.spec.threshold < 1.0 and tt["tuned_threshold"] == res.spec.threshold
    # Validation: 15% of 12 handovers (2), each clean and with an impact.
    assert len(res.spec.val_episodes) == 2 and tt["episodes"] == 4
    out = write_training(res, tmp_path / "run")
    assert (out / "training_curve.png").stat().st_size > 1000
    saved = json.loads((out / "train_metrics.json").read_text())
    assert len(saved["history"]) == 2


def test_seeded_training_is_reproducible(few_store, lstm_result) -> None:
    from tests.helpers.configs import SMOKE_LSTM

    again = train(few_store, parse_config(TrainConfig, SMOKE_LSTM), seed=0, progress=False)
    assert again.spec.train_episodes == lstm_result.spec.train_episodes
    for k, v in lstm_result.weights.items():
        np.testing.assert_array_equal(again.weights[k], v)


def test_force_threshold_calibration(few_store) -> None:
    cfg = parse_config(
        TrainConfig, {"detector": "force-threshold", "name": "ft", "force": {"hold_grid": [10, 50]}}
    )
    res = train(few_store, cfg, seed=0, progress=False)
    f = res.spec.force
    assert f is not None and f.hold in (10, 50) and f.tau_n == res.spec.threshold
    tuning = res.metrics["tuning"]
    # 12 handovers clean + 12 with an impact + the disturbance recording.
    assert tuning["episodes"] == 25 and tuning["premature"] == 0
    assert set(tuning["per_hold"]) == {"10", "50"}


@pytest.mark.parametrize(
    ("yaml_text", "message"),
    [
        ("detector: lstm\nsurprise: 1\n", "surprise: Extra inputs are not permitted"),
        ("detector: lstm\noptim: {batch_size: many}\n", "optim.batch_size"),
        ("detector: lstm\nlstm: {pool: 7}\n", "multiple of lstm.pool"),
        ("detector: lstm\nval_fraction: 1.5\n", "val_fraction"),
        ("detector: transformer\n", "detector"),
    ],
)
def test_bad_config_fails_before_any_work(tmp_path, yaml_text, message) -> None:
    cfg = tmp_path / "bad.yaml"
    cfg.write_text(yaml_text)
    # The store does not even exist: the config must be rejected first.
    r = runner.invoke(
        app,
        [
            "train",
            "--data",
            str(tmp_path / "no-store"),
            "--config",
            str(cfg),
            "--out",
            str(tmp_path / "out"),
        ],
    )
    assert r.exit_code == 2
    assert message in r.output and "Traceback" not in r.output
    assert not (tmp_path / "out").exists()


def test_config_validation_in_python() -> None:
    with pytest.raises(ConfigError, match="balance"):
        parse_config(TrainConfig, {"balance": ["smote"]})


def test_cli_train_then_eval(tmp_path, few_store) -> None:
    ids = few_store.episodes["episode_id"].tolist()  # 12 handovers, then the disturbance
    train_dir = write_store(few_store.select(ids[:8] + ids[-1:]), tmp_path / "train")
    store_dir = write_store(few_store, tmp_path / "store")
    cfg = tmp_path / "smoke.yaml"
    cfg.write_text(
        "detector: lstm\nname: cli-smoke\nlstm: {hidden_size: 8, head_size: 8, pool: 10}\n"
        "optim: {batch_size: 64, max_epochs: 1, samples_per_epoch: 64}\ntorch_threads: 1\n"
    )
    r = runner.invoke(
        app,
        [
            "train",
            "--data",
            str(train_dir),
            "--config",
            str(cfg),
            "--out",
            str(tmp_path / "model"),
            "--seed",
            "3",
        ],
    )
    assert r.exit_code == 0, r.output
    assert (tmp_path / "model" / "detector.json").is_file()
    r = runner.invoke(
        app,
        [
            "eval",
            "--detector",
            str(tmp_path / "model"),
            "--detector",
            "fz-threshold",
            "--data",
            str(store_dir),
            "--out",
            str(tmp_path / "eval"),
            "--inject-impacts",
            str(store_dir),
        ],
    )
    assert r.exit_code == 0, r.output
    ev = tmp_path / "eval"
    metrics = json.loads((ev / "metrics.json").read_text())
    # The LSTM is scored only on the 4 handovers it never saw (its validation episodes
    # tuned its threshold, so they count as seen); fz-threshold on all 13 episodes.
    assert metrics["detectors"]["cli-smoke"]["episodes"] == 4
    assert metrics["detectors"]["fz-threshold"]["episodes"] == 13
    ev_clean = metrics["detectors"]["fz-threshold"]["clean"]["events"]
    assert ev_clean["handover_episodes"] == 12 and ev_clean["disturbance_episodes"] == 1
    assert metrics["detectors"]["fz-threshold"]["impacts"]["events"]["handover_episodes"] == 12
    # Where the injected impacts came from: the store's one disturbance recording.
    assert metrics["impacts"] == {"count": 5, "sources": [ids[-1]]}
    header = (ev / "events.csv").read_text().splitlines()[0]
    assert header.startswith("episode_id,detector,release_index,outcome,latency_ms")
    for png in (
        "load_curves_clean.png",
        "load_curves_impacts.png",
        "confusion_matrices.png",
        "latency_histogram.png",
    ):
        assert (ev / png).stat().st_size > 1000


def test_paper_config_is_the_published_one_and_trains(few_store) -> None:
    cfg = load_train_config(Path("configs/paper.yaml"))
    lc, oc = cfg.lstm, cfg.optim
    assert (lc.hidden_size, lc.num_layers, lc.head_size, lc.pool, lc.reference) == (
        512,
        1,
        256,
        1,
        "none",
    )
    assert (oc.learning_rate, oc.batch_size, oc.patience, oc.monitor) == (
        4e-3,
        256,
        50,
        "train_loss",
    )
    assert (cfg.window.sequence_length, cfg.window.stride, cfg.decision_period) == (500, 10, 1)
    assert cfg.published_threshold == 0.9
    assert cfg.balance == ("weighted_loss", "oversampling", "undersampling")
    # One step with the paper's shapes on a CPU (decisions thinned only to keep the
    # threshold tuning of this test short).
    ids = few_store.episodes["episode_id"].tolist()
    small = few_store.select(ids[:3] + ids[-1:])
    quick = cfg.model_copy(
        update={
            "optim": oc.model_copy(
                update={"max_epochs": 1, "samples_per_epoch": 8, "batch_size": 8, "val_windows": 8}
            ),
            "decision_period": 500,
            "torch_threads": 1,
        }
    )
    res = train(small, quick, seed=0, progress=False)
    # The published network (paper Fig. 3): LSTM 6 → 512 (four gates), 512 → 256 → 2.
    assert res.weights["lstm.weight_ih_l0"].shape == (4 * 512, 6)
    assert res.weights["lstm.weight_hh_l0"].shape == (4 * 512, 512)
    assert res.weights["head.0.weight"].shape == (256, 512)
    assert res.weights["head.2.weight"].shape == (2, 256)
    # One epoch of one batch of 8 windows: its loss is the untrained network's, taken
    # before the step. PyTorch's initial weights (uniform within ±1/√fan-in: ±0.044 and
    # ±0.0625 for the head's layers) keep the two logits within about ±0.1 of 0, and a
    # BCE on a logit z is ln 2 ∓ z/2 + O(z²) whatever the target: ln 2 within 0.1.
    assert [h["epoch"] for h in res.history] == [1]
    assert abs(res.history[0]["train_loss"] - np.log(2.0)) < 0.1


def test_cross_fitted_threshold(lstm_cross_fit_result, few_store) -> None:
    res = lstm_cross_fit_result
    m = res.metrics
    # The final model trains on every episode; three fold models scored the 12 handovers
    # out of fold, each clean and with one impact.
    ids = set(few_store.episodes["episode_id"])
    assert set(res.spec.train_episodes) == ids and res.spec.val_episodes == []
    assert [f["held_out"] for f in m["cross_fit"]] == [4, 4, 4]
    tt = m["threshold_tuning"]
    assert tt["split"] == "cross-fit-3" and tt["episodes"] == 24
    assert tt["tuned_threshold"] == res.spec.threshold
    assert res.spec.train_config["target"]["pull"]["level_n"] == 8.0


def test_ensemble_of_fold_models(lstm_ensemble_result, few_store, tmp_path) -> None:
    from scipy.special import expit, logit

    from handover_ml.artifact import load_artifact
    from handover_ml.detector import Detector

    res = lstm_ensemble_result
    spec, tt = res.spec, res.metrics["threshold_tuning"]
    # Three members, each tuned on its own 4 held-out handovers (clean + one impact).
    assert tt["split"] == "ensemble-3" and tt["episodes"] == 24
    assert [m["held_out"] for m in res.metrics["members"]] == [4, 4, 4]
    hold = tt["tuned_hold_decisions"]
    assert spec.hold_decisions == hold and spec.threshold == 0.5
    np.testing.assert_allclose(
        spec.member_logit_offsets, logit(np.array(tt["member_thresholds"])), rtol=1e-12
    )
    assert tt["member_thresholds"] == [m["threshold"] for m in tt["per_hold"][str(hold)]]
    assert set(spec.train_episodes) == set(few_store.episodes["episode_id"])
    assert sorted({k.split(".", 1)[0] for k in res.weights}) == ["m0", "m1", "m2"]
    # The ensemble's score is the sigmoid of the members' mean logit above their own.
    w = few_store.episode(2).wrench
    det = Detector(spec, res.weights)
    got = det.raw_scores(w)
    at = det.decision_readings(len(w))
    z = []
    for j in range(3):
        part = {k[3:]: v for k, v in res.weights.items() if k.startswith(f"m{j}.")}
        one = Detector(spec.model_copy(update={"member_logit_offsets": []}), part)
        z.append(logit(one.raw_scores(w)[at]) - spec.member_logit_offsets[j])
    np.testing.assert_allclose(got[at], expit(np.mean(z, axis=0)), rtol=1e-9, atol=1e-12)
    # Saved and loaded as one artifact.
    out = write_training(res, tmp_path / "ens")
    spec2, weights2 = load_artifact(out)
    assert spec2.member_logit_offsets == spec.member_logit_offsets
    np.testing.assert_array_equal(Detector(spec2, weights2).raw_scores(w), got)
    assert (out / "training_curve.png").is_file()


def test_ensemble_needs_cross_fit() -> None:
    with pytest.raises(ConfigError, match="tuning.ensemble needs"):
        parse_config(TrainConfig, {"tuning": {"ensemble": True}})


def test_cross_fit_folds_are_validated() -> None:
    with pytest.raises(ConfigError, match="cross_fit_folds"):
        parse_config(TrainConfig, {"tuning": {"cross_fit_folds": 1}})


def test_own_target_labels(few_store) -> None:
    from handover_ml.train.data import prepare

    cfg = parse_config(TrainConfig, {"target": {"positive_readings": 350}})
    data = prepare(few_store, cfg)
    store_labels = few_store.labels()
    for i, r in enumerate(data.releases):
        lab = data.labels[data.offsets[i] : data.offsets[i + 1]]
        if r is None:
            assert lab.sum() == 0
            continue
        # The last 350 readings up to the release, which is the episode's last reading.
        assert lab.sum() == min(350, r + 1) and lab[r] == 1 and lab[r - 349] == 1
        assert r < 350 or lab[r - 350] == 0
    # From the pull onset on (or the label window, where the pull starts later).
    from handover_ml.pull import PullOnsetConfig, pull_onset

    cfg = parse_config(TrainConfig, {"target": {"pull": {"level_n": 8.0}}})
    data = prepare(few_store, cfg)
    earlier = 0
    for i, r in enumerate(data.releases):
        lab = data.labels[data.offsets[i] : data.offsets[i + 1]]
        if r is None:
            assert lab.sum() == 0
            continue
        w = few_store.wrench()[data.offsets[i] : data.offsets[i + 1]]
        onset = pull_onset(w[:, :3], PullOnsetConfig(level_n=8.0))
        first = r - 99 if onset is None else min(onset, r - 99)
        assert np.flatnonzero(lab).tolist() == list(range(first, r + 1))
        earlier += first < r - 99
    assert earlier == 9  # of the 12 pulls, 9 begin before the key press's last 200 ms
    # The store keeps the published rule.
    assert int(store_labels.sum()) == 12 * 100
    assert int(prepare(few_store, TrainConfig()).labels.sum()) == 12 * 100


def test_pull_target_searched_from_the_recorded_pull_start() -> None:
    """An impact before the pull is not its onset where the store records the pull start."""
    from handover_ml.config import LabelRule
    from handover_ml.store import Episode, build_store
    from handover_ml.train.data import prepare

    n, rate = 3400, 500.0
    t = np.arange(n)
    fx = np.zeros(n)
    hit = (t >= 1500) & (t <= 1600)
    fx[hit] = 13.0 * np.sin(np.pi * (t[hit] - 1500) / 100)  # a 13 N, 0.2 s impact
    fx[t >= 3000] = np.minimum(0.1 * (t[t >= 3000] - 3000), 15.0)  # 15 N in 0.3 s
    wrench = np.zeros((n, 6), np.float32)
    wrench[:, 0] = fx

    def episode(name: str, extra: dict) -> Episode:
        return Episode(name, "test", "handover", wrench, rate, rate, n - 1, extra=extra)

    store = build_store(
        [episode("sim", {"t_pull_s": 3000 / rate}), episode("real", {})], LabelRule(), rate, "t"
    )
    pull = {"level_n": 8.0, "hold_readings": 5}

    def first_open(flag: bool) -> list[int]:
        cfg = parse_config(
            TrainConfig, {"target": {"pull": pull, "pull_after_recorded_start": flag}}
        )
        data = prepare(store, cfg)
        return [
            int(np.flatnonzero(data.labels[a:b])[0])
            for a, b in zip(data.offsets[:-1], data.offsets[1:], strict=True)
        ]

    # 13 sin(π k/100) > 8 from k = 22 (fifth reading: 1526); 0.1 k > 8 from k = 81 (3085).
    assert first_open(False) == [1526, 1526]
    assert first_open(True) == [3085, 1526]  # the episode without a recorded start: as before


@pytest.mark.parametrize("space", ["logit", "probability"])
def test_threshold_plateau_middle_in_logit_space(lstm_result, space) -> None:
    from handover_ml.train.result import Fit
    from handover_ml.train.rules import finish_learned

    res = lstm_result
    det_spec = res.spec.model_copy(update={"hold_decisions": 1})
    n = 2000
    from handover_ml.detector import Detector

    at = Detector(det_spec, res.weights).decision_readings(n)
    raw = np.full(n, np.nan)
    raw[at] = 0.01
    raw[at[3]] = 0.9  # before the on-time window: must stay below the threshold
    raw[at[-2]] = 0.99999  # inside it
    cfg = parse_config(
        TrainConfig, {**res.spec.train_config, "tuning": {"hold_grid": [1], "score_space": space}}
    )
    fit = Fit(det_spec, res.weights, [], {}, [])
    out = finish_learned(fit, [(raw, n - 1)], "test", cfg)
    logit = lambda p: np.log(p / (1 - p))  # noqa: E731
    expect = (
        1 / (1 + np.exp(-(logit(0.9) + logit(0.99999)) / 2))
        if space == "logit"
        else (0.9 + 0.99999) / 2
    )
    assert out.spec.threshold == pytest.approx(expect, rel=1e-12)
    tt = out.metrics["threshold_tuning"]
    assert (tt["tuned_on_time"], tt["tuned_premature"], tt["split"]) == (1, 0, "test")


def test_simulated_detector_section_is_train_with_its_own_onset_and_rule() -> None:
    # configs/cpu.yaml's train_sim takes train as its base (YAML merge key) and
    # overrides the optimizer, the pull onset's level and hold (10 N for 10 readings),
    # the decision rule (one model at P > 0.5) and the augmentation (impacts only: no
    # held pulls, no drift), nothing else.
    real = load_train_config(Path("configs/cpu.yaml"), "train").model_dump()
    sim = load_train_config(Path("configs/cpu.yaml"), "train_sim").model_dump()
    differ = {k for k in real if real[k] != sim[k]}
    assert differ == {"optim", "members", "fixed", "augment", "target"}
    pull_real, pull_sim = real["target"].pop("pull"), sim["target"].pop("pull")
    assert real["target"] == sim["target"]
    assert {k for k in pull_real if pull_real[k] != pull_sim[k]} == {"level_n", "hold_readings"}
    assert (pull_real["level_n"], pull_real["hold_readings"]) == (8, 5)
    assert (pull_sim["level_n"], pull_sim["hold_readings"]) == (10, 10)
    same = {k for k in real["augment"] if real["augment"][k] == sim["augment"][k]}
    assert set(real["augment"]) - same == {"hold", "drift"}
    assert sim["augment"]["hold"]["probability"] == sim["augment"]["drift"]["probability"] == 0
    assert (sim["members"], sim["use_threshold"]) == (1, "fixed")
    assert sim["fixed"] == {"threshold": 0.5, "hold_decisions": 3}
    assert sim["target"]["pull_after_recorded_start"]
    assert sim["optim"]["lr_schedule"] == "constant"


def test_seed_members_at_a_fixed_rule(few_store) -> None:
    """members: 2 is the mean logit of the two models trained alone with the members'
    seeds (seed, seed + MEMBER_SEED_STEP), at the config's threshold and hold."""
    from handover_ml.detector import Detector
    from handover_ml.train import MEMBER_SEED_STEP
    from tests.helpers.configs import SMOKE_LSTM

    fixed = {
        **SMOKE_LSTM,
        "use_threshold": "fixed",
        "fixed": {"threshold": 0.8, "hold_decisions": 3},
    }
    pair = train(
        few_store, parse_config(TrainConfig, {**fixed, "members": 2}), seed=4, progress=False
    )
    alone = [
        train(few_store, parse_config(TrainConfig, fixed), seed=s, progress=False)
        for s in (4, 4 + MEMBER_SEED_STEP)
    ]
    spec = pair.spec
    assert (spec.threshold, spec.hold_decisions) == (0.8, 3)
    assert spec.member_logit_offsets == [0.0, 0.0]
    assert spec.val_episodes == [] and len(spec.train_episodes) == len(few_store.episodes)
    assert pair.metrics["threshold_tuning"]["split"] == "fixed"
    assert alone[0].spec.member_logit_offsets == [] and alone[0].spec.threshold == 0.8
    for j, a in enumerate(alone):
        for k, v in a.weights.items():
            np.testing.assert_array_equal(pair.weights[f"m{j}.{k}"], v)
    w = few_store.wrench()[few_store.offsets[0] : few_store.offsets[1]]
    logits = []
    for a in alone:
        p = Detector(a.spec, a.weights).raw_scores(w)
        logits.append(np.log(p) - np.log1p(-p))
    want = 1 / (1 + np.exp(-np.mean(logits, axis=0)))
    got = Detector(pair.spec, pair.weights).raw_scores(w)
    np.testing.assert_allclose(got, want, atol=1e-5, equal_nan=True)


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        ({"members": 2}, "members > 1"),
        ({"use_threshold": "fixed"}, "go together"),
        ({"fixed": {"threshold": 0.9}}, "go together"),
        ({"use_threshold": "fixed", "fixed": {"threshold": 1.5}}, "fixed.threshold"),
        ({"detector": "gbt-features", "augment": {"hold": {"probability": 0.3}}}, "hold"),
        ({"detector": "gbt-features", "augment": {"drift": {"probability": 0.3}}}, "drift"),
    ],
)
def test_fixed_rule_config_errors(extra: dict, message: str) -> None:
    from tests.helpers.configs import SMOKE_LSTM

    with pytest.raises(ConfigError, match=message):
        parse_config(TrainConfig, {**SMOKE_LSTM, **extra})


def test_lstm_trains_with_held_pulls_and_drift(few_store, lstm_result, monkeypatch) -> None:
    """Every training batch goes through both augmentations: half the windows drifted,
    half the open windows made held pulls (`probability: 0.5` each; handover_ml.augment's
    HoldConfig: held pulls replace positive windows only), validation windows never."""
    from handover_ml.train import lstm_fit
    from tests.helpers.configs import SMOKE_LSTM

    seen = {"windows": 0, "drifted": 0, "open": 0, "held": 0, "held_closed": 0}
    hold_rows, drift_windows = lstm_fit.hold_rows, lstm_fit.drift_windows

    def held_spy(data, idx, rows, w, cfg, rng):
        held = hold_rows(data, idx, rows, w, cfg, rng)
        label = idx.label[rows]
        seen["windows"] += len(rows)
        seen["open"] += int((label > 0).sum())
        seen["held"] += int((held > 0).sum())
        seen["held_closed"] += int(((held > 0) & (label == 0)).sum())
        return held

    def drift_spy(w, start, cfg, rate_hz, rng):
        before = w.copy()
        hit = drift_windows(w, start, cfg, rate_hz, rng)
        seen["drifted"] += int(hit.sum())
        changed = (w != before).any(axis=(1, 2))
        assert np.array_equal(changed, hit)  # the drifted windows, and only those
        return hit

    monkeypatch.setattr(lstm_fit, "hold_rows", held_spy)
    monkeypatch.setattr(lstm_fit, "drift_windows", drift_spy)
    aug = {"hold": {"probability": 0.5}, "drift": {"probability": 0.5}}
    cfg = parse_config(TrainConfig, {**SMOKE_LSTM, "augment": aug})
    res = train(few_store, cfg, seed=0, progress=False)
    assert res.spec.train_episodes == lstm_result.spec.train_episodes
    # The smoke config: 2 epochs of 128 windows, each window drifted with probability
    # 1/2: Binomial(256, 1/2), 128 ± 8, within 4 standard deviations.
    assert [h["epoch"] for h in res.history] == [1, 2]
    assert seen["windows"] == 2 * 128 and 96 <= seen["drifted"] <= 160
    # Held pulls: open windows only (about half the windows: the classes are balanced),
    # each with probability 1/2 (every real handover is longer than a window, so each
    # can be held), again within 4 standard deviations.
    n_open = seen["open"]
    assert n_open >= 32 and seen["held_closed"] == 0
    assert abs(seen["held"] - n_open / 2) <= 2 * np.sqrt(n_open)
    assert all(np.isfinite(h["train_loss"]) for h in res.history)
    saved = res.spec.train_config["augment"]
    assert saved["hold"]["probability"] == 0.5 and saved["drift"]["probability"] == 0.5
