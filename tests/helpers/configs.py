"""Training configs small enough for a test: seconds on one core."""

from __future__ import annotations

SMOKE_LSTM = {
    "detector": "lstm",
    "name": "lstm-smoke",
    "decision_period": 10,
    "lstm": {"hidden_size": 8, "num_layers": 1, "head_size": 8, "pool": 10},
    "optim": {"batch_size": 64, "max_epochs": 2, "samples_per_epoch": 128},
    "torch_threads": 1,
}
SMOKE_GBT = {
    "detector": "gbt-features",
    "name": "gbt-smoke",
    "decision_period": 10,
    "gbt": {"max_iter": 10, "augmented_windows": 300},
}
