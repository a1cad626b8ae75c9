"""The model artifact: one folder per trained detector.

- ``detector.json``: everything that shapes a decision (detector type, window, decision
  period, rate, label rule, baseline readings, the tuned and the published threshold,
  the model's shape, the normalization is in the weights), plus the training config,
  training metrics, the training data's fingerprint and the episodes it saw.
- ``weights.safetensors`` (detectors with weights): the LSTM's state dict (including
  the normalization buffers) or the tree ensemble's node arrays.

Loading parses the JSON against `ArtifactSpec` (unknown keys, a foreign ``format``
or a newer version are errors) and reads tensors through safetensors; nothing is
unpickled.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import Field, ValidationError, model_validator
from safetensors import SafetensorError
from safetensors.numpy import load_file, save_file

from handover_core.config import StrictModel
from handover_core.errors import ArtifactError
from handover_ml import __version__
from handover_ml.config import LabelRule, WindowConfig
from handover_ml.features import FeatureConfig
from handover_ml.lstm import LSTMConfig
from handover_ml.thresholds import ForceThresholdConfig, FzThresholdConfig

FORMAT = "handover-ml-detector"
FORMAT_VERSION = 1
SPEC_FILE = "detector.json"
WEIGHTS_FILE = "weights.safetensors"

DetectorType = Literal["lstm", "gbt-features", "force-threshold", "fz-threshold"]


class ArtifactSpec(StrictModel):
    """What a detector needs to decide, and where it came from."""

    format: Literal["handover-ml-detector"] = FORMAT
    format_version: Literal[1] = FORMAT_VERSION
    detector: DetectorType
    name: str
    rate_hz: float = Field(500.0, gt=0)
    label_rule: LabelRule = LabelRule()
    window: WindowConfig = WindowConfig()
    decision_period: int = Field(1, ge=1, description="readings between decisions")
    baseline_readings: int = Field(50, ge=0, description="readings averaged into W0")
    threshold: float = Field(description="decision threshold on the score in use")
    hold_decisions: int = Field(
        1, ge=1, description="consecutive decisions above the threshold needed to open"
    )
    published_threshold: float | None = None
    member_logit_offsets: list[float] = Field(
        [],
        description=(
            "an ensemble of LSTMs (weights m0.*, m1.*, ...): the logit each member was "
            "tuned to open at; the score is sigmoid(mean(logit_k - offset_k))"
        ),
    )
    lstm: LSTMConfig | None = None
    features: FeatureConfig | None = None
    gbt_baseline: float | None = None
    gbt_n_features: int | None = None
    force: ForceThresholdConfig | None = None
    fz: FzThresholdConfig | None = None
    train_config: dict[str, Any] = {}
    metrics: dict[str, Any] = {}
    data_fingerprint: str | None = None
    train_episodes: list[str] = []
    val_episodes: list[str] = []
    version: str = __version__

    @model_validator(mode="after")
    def _parts(self) -> ArtifactSpec:
        need = {
            "lstm": ("lstm",),
            "gbt-features": ("features", "gbt_baseline", "gbt_n_features"),
            "force-threshold": ("force",),
            "fz-threshold": ("fz",),
        }[self.detector]
        missing = [k for k in need if getattr(self, k) is None]
        if missing:
            raise ValueError(f"a {self.detector} artifact needs {', '.join(missing)}")
        if self.member_logit_offsets and self.detector != "lstm":
            raise ValueError("member_logit_offsets: only an lstm artifact is an ensemble")
        return self

    @property
    def has_weights(self) -> bool:
        return self.detector in ("lstm", "gbt-features")


def save_artifact(spec: ArtifactSpec, weights: dict[str, np.ndarray] | None, out: Path) -> Path:
    """Write the artifact folder atomically (temporary sibling, then rename)."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.tmp-", dir=out.parent))
    try:
        (tmp / SPEC_FILE).write_text(json.dumps(spec.model_dump(mode="json"), indent=2))
        if spec.has_weights:
            if not weights:
                raise ArtifactError(f"{out}: a {spec.detector} artifact needs weights")
            save_file(
                {k: np.ascontiguousarray(v) for k, v in weights.items()},
                str(tmp / WEIGHTS_FILE),
                metadata={"format": FORMAT},
            )
        if out.exists():
            shutil.rmtree(out)
        os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out


def load_artifact(path: Path) -> tuple[ArtifactSpec, dict[str, np.ndarray]]:
    """Read an artifact folder (or its ``detector.json``); ArtifactError on anything odd."""
    path = Path(path)
    folder = path.parent if path.is_file() and path.name == SPEC_FILE else path
    if not folder.exists():
        raise ArtifactError(f"{path}: no such detector artifact")
    if not folder.is_dir():
        raise ArtifactError(f"{path}: not a detector artifact (expected a folder with {SPEC_FILE})")
    spec_path = folder / SPEC_FILE
    try:
        raw = json.loads(spec_path.read_text())
    except FileNotFoundError:
        raise ArtifactError(f"{folder}: not a detector artifact (no {SPEC_FILE})") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ArtifactError(f"{spec_path}: unreadable ({err})") from None
    if not isinstance(raw, dict) or raw.get("format") != FORMAT:
        raise ArtifactError(f"{spec_path}: not a handover-ml detector (format is not {FORMAT!r})")
    try:
        spec = ArtifactSpec.model_validate(raw)
    except ValidationError as err:
        first = err.errors()[0]
        loc = ".".join(str(p) for p in first["loc"]) or "<root>"
        raise ArtifactError(f"{spec_path}: invalid ({loc}: {first['msg']})") from None
    weights: dict[str, np.ndarray] = {}
    if spec.has_weights:
        wpath = folder / WEIGHTS_FILE
        if not wpath.is_file():
            raise ArtifactError(f"{folder}: missing {WEIGHTS_FILE}")
        try:
            weights = load_file(str(wpath))
        except (SafetensorError, OSError, ValueError) as err:
            raise ArtifactError(f"{wpath}: not a valid safetensors file ({err})") from None
    return spec, weights
