"""Training stage: episode store + `TrainConfig` + seed → a detector artifact.

    result = train(store, cfg, seed)       # TrainResult: spec, weights, history, metrics
    write_training(result, out_dir)        # artifact + train_metrics.json + training_curve.png

One module per concern:

- `config`: `TrainConfig` and its sections; the packaged default; loading from YAML.
- `data`: the store as training reads it (`prepare`: target labels, baselines, the
  latest reading an impact may reach), window gathering and augmentation, and the
  tuning set (each episode clean and with injected impacts).
- `force`: ``force-threshold``, τ and h tuned on the training episodes (clean and with
  one injected training impact each) with the detector's own scores.
- `gbt`: ``gbt-features``, hand-made window features and scikit-learn's
  HistGradientBoostingClassifier with balanced class weights.
- `lstm_fit`: ``lstm`` (paper Sec. V), the LSTM fit in stages; its loss is
  `lstm_fit.lstm_loss`.
- `rules`: the learned detectors' decision rules: tuned on events (out-of-fold scores
  of `tuning.cross_fit_folds` fold models, or the validation episodes), fold models
  deployed as an ensemble, or fixed in the config for `members` seeds.
- `stage`: `train` and `write_training`.

Every detector is trained on an episode-grouped split (`train_val_split`, stratified by
kind, seeded) where it holds one out; windows never cross it. The target the detectors
learn is `TargetConfig`.
"""

from handover_ml.train.config import (
    DEFAULT_PRESET,
    FixedRule,
    GBTConfig,
    OptimConfig,
    TargetConfig,
    TrainConfig,
    default_train_config,
    load_train_config,
)
from handover_ml.train.data import tuning_set
from handover_ml.train.result import TrainResult
from handover_ml.train.rules import MEMBER_SEED_STEP
from handover_ml.train.stage import train, write_training

__all__ = [
    "DEFAULT_PRESET",
    "MEMBER_SEED_STEP",
    "FixedRule",
    "GBTConfig",
    "OptimConfig",
    "TargetConfig",
    "TrainConfig",
    "TrainResult",
    "default_train_config",
    "load_train_config",
    "train",
    "tuning_set",
    "write_training",
]
