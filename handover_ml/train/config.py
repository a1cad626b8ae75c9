"""What `train` reads: `TrainConfig` and its sections, and where a config comes from.

Every training parameter lives here, validated before any work starts, and is saved
with the artifact it shapes (`ArtifactSpec.train_config`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import yaml
from pydantic import Field, model_validator

from handover_core.config import StrictModel
from handover_ml.augment import AugmentConfig, ImpactConfig
from handover_ml.config import WindowConfig
from handover_ml.features import FeatureConfig
from handover_ml.lstm import LSTMConfig
from handover_ml.pull import PullOnsetConfig
from handover_ml.thresholds import ForceThresholdConfig, TuningConfig
from handover_ml.windowing import BALANCE_STRATEGIES


class OptimConfig(StrictModel):
    """Optimizer and stopping (paper Sec. V: Adam 4e-3, batch 256, patience 50)."""

    learning_rate: float = Field(4e-3, gt=0, description="Adam learning rate (paper: 4e-3)")
    batch_size: int = Field(256, ge=1)
    max_epochs: int = Field(30, ge=1)
    patience: int = Field(50, ge=1, description="epochs without improvement before stopping")
    monitor: Literal["train_loss", "val_loss"] = Field(
        "train_loss", description="loss early stopping watches (paper: training loss)"
    )
    samples_per_epoch: int | None = Field(
        None, ge=1, description="windows drawn per epoch (None: every balanced window)"
    )
    grad_clip: float | None = Field(None, gt=0, description="gradient norm limit")
    lr_schedule: Literal["constant", "cosine"] = Field(
        "constant",
        description=(
            "cosine: the learning rate decays to 0 over max_epochs (per batch), so models "
            "trained on different folds end alike and a threshold carries over between them"
        ),
    )
    val_windows: int | None = Field(
        8192, ge=1, description="validation windows scored per epoch (evenly spaced subset)"
    )


class GBTConfig(StrictModel):
    """HistGradientBoostingClassifier settings and the augmented windows it sees."""

    max_iter: int = Field(300, ge=1)
    learning_rate: float = Field(0.1, gt=0)
    max_leaf_nodes: int = Field(31, ge=2)
    min_samples_leaf: int = Field(20, ge=1)
    l2_regularization: float = Field(0.0, ge=0)
    augmented_windows: int = Field(
        20000, ge=0, description="training windows copied with an impact added"
    )


class TargetConfig(StrictModel):
    """What the learned detectors are trained to call "open".

    The store's label (the published rule: the last `open_len` readings up to the key
    press) stays the label every evaluation scores against. The detector may learn its
    own target, recorded with the training config in the artifact. The key press comes
    0.1-0.9 s after the pull has risen, and a release is on time anywhere in the last
    open_len + early_tol readings (700 ms): `pull` labels the readings from the pull
    onset on, so the detector learns to tell that the person pulls (what the wrist
    force shows) instead of guessing, 200 ms ahead, when the operator will press.
    A fixed `positive_readings` over the whole 700 ms labels the same pull both ways in
    episodes whose pull is longer (docs/notes/lstm-variants.md: measured worse).
    """

    positive_readings: int | None = Field(
        None,
        ge=1,
        description="readings up to the release trained as 'open' (None: the store's label)",
    )
    pull: PullOnsetConfig | None = Field(
        None,
        description=(
            "also 'open' from the pull onset (handover_ml.pull) to the release: the "
            "detector learns to react to the pull, the evaluation's tolerance decides"
        ),
    )
    pull_after_recorded_start: bool = Field(
        False,
        description=(
            "search the pull onset only from the store's `t_pull_s` on, where it has one "
            "(simulated stores): an impact before the pull is not taken for its onset"
        ),
    )


class FixedRule(StrictModel):
    """A decision rule set in the config instead of tuned by `train`.

    Chosen where it can be chosen honestly: on held-out folds of many models
    (`scripts/crossval.py --sweep`), not on the few validation episodes of one.
    """

    threshold: float = Field(gt=0, lt=1, description="P(open) above which a decision opens")
    hold_decisions: int = Field(1, ge=1, description="consecutive decisions above it")


class TrainConfig(StrictModel):
    """Everything `train` needs; a YAML file or one section of a params file."""

    detector: Literal["lstm", "gbt-features", "force-threshold"] = "lstm"
    name: str = Field("lstm-cpu", min_length=1, description="detector name in reports")
    window: WindowConfig = WindowConfig()
    decision_period: int = Field(10, ge=1, description="readings between decisions")
    baseline_readings: int = Field(50, ge=1, description="readings averaged into W0")
    val_fraction: float = Field(0.15, gt=0, lt=1)
    balance: tuple[str, ...] = ("weighted_loss", "oversampling", "undersampling")
    lstm: LSTMConfig = LSTMConfig()
    optim: OptimConfig = OptimConfig()
    gbt: GBTConfig = GBTConfig()
    features: FeatureConfig = FeatureConfig()
    force: ForceThresholdConfig = ForceThresholdConfig()
    impacts: ImpactConfig = ImpactConfig()
    augment: AugmentConfig = AugmentConfig()
    tuning: TuningConfig = TuningConfig()
    target: TargetConfig = TargetConfig()
    published_threshold: float = Field(0.9, gt=0, lt=1, description="paper: P(open) > 0.9")
    use_threshold: Literal["tuned", "published", "fixed"] = "tuned"
    fixed: FixedRule | None = Field(
        None, description="the decision rule of use_threshold: fixed (chosen by cross-validation)"
    )
    members: int = Field(
        1,
        ge=1,
        description=(
            "LSTMs trained on all training episodes from different seeds; the score is the "
            "sigmoid of their mean logit"
        ),
    )
    torch_threads: int | None = Field(2, ge=1, description="CPU threads for torch")

    @model_validator(mode="after")
    def _consistent(self) -> TrainConfig:
        unknown = [s for s in self.balance if s not in BALANCE_STRATEGIES]
        if unknown:
            raise ValueError(f"balance: unknown {unknown}; choose from {BALANCE_STRATEGIES}")
        if self.detector == "lstm" and self.window.sequence_length % self.lstm.pool:
            raise ValueError(
                f"window.sequence_length ({self.window.sequence_length}) must be a multiple "
                f"of lstm.pool ({self.lstm.pool})"
            )
        if self.detector == "gbt-features" and self.features.history > self.window.sequence_length:
            raise ValueError("features.spans must not exceed window.sequence_length")
        if self.baseline_readings > self.window.sequence_length:
            raise ValueError("baseline_readings must not exceed window.sequence_length")
        if self.tuning.ensemble and (self.detector != "lstm" or not self.tuning.cross_fit_folds):
            raise ValueError("tuning.ensemble needs detector lstm and tuning.cross_fit_folds")
        if (self.use_threshold == "fixed") != (self.fixed is not None):
            raise ValueError("use_threshold: fixed and a `fixed` rule go together")
        if self.members > 1 and (self.detector != "lstm" or self.use_threshold != "fixed"):
            raise ValueError("members > 1 needs detector lstm and use_threshold: fixed")
        for name in ("hold", "drift"):
            if getattr(self.augment, name).probability > 0 and self.detector != "lstm":
                raise ValueError(f"augment.{name} is for detector lstm (its training batches)")
        return self


DEFAULT_PRESET = "presets/lstm-cpu.yaml"


def default_train_config() -> TrainConfig:
    """The default detector (lstm-cpu), shipped with the package: `train` without a config.

    The package's copy of configs/cpu.yaml's `train` section (the pipeline's), so that
    an installed `handover-ml` needs no checkout of the project.
    """
    from importlib import resources

    from handover_core.config import parse_config

    text = resources.files("handover_ml").joinpath(DEFAULT_PRESET).read_text()
    return parse_config(TrainConfig, yaml.safe_load(text), f"handover_ml/{DEFAULT_PRESET}")


def load_train_config(path: Path, section: str | None = None) -> TrainConfig:
    """`TrainConfig` from a YAML file: the given section; else the `train` section of a
    params file (configs/cpu.yaml, paper.yaml, smoke.yaml); else the whole file."""
    from handover_core.config import load_section, read_yaml

    if section is None and "train" in read_yaml(path):
        section = "train"
    return load_section(TrainConfig, path, section)
