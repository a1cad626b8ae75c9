"""Typed configuration of the closed loop (`replay:` section of configs/controller.yaml).

How `handover-ml replay` runs and scores closed-loop episodes; the controller's own
parameters are `controller.config.ControllerConfig`, the faults' ranges
`handover_closed_loop.faults.FaultConfig`.
"""

from __future__ import annotations

from pathlib import Path

from pydantic import Field

from handover_ml.config import StrictModel, load_section, read_yaml


class ReplayConfig(StrictModel):
    """How `handover-ml replay` runs and scores closed-loop episodes (`replay:` section)."""

    max_duration_s: float = Field(25.0, gt=0, description="an episode longer than this: timeout")
    failed_pull_s: float = Field(
        2.0, gt=0, description="the person pulled this long without a release: failed_release"
    )
    failed_force_n: float = Field(
        50.0, gt=0, description="the person's force beyond this without a release: failed_release"
    )
    settle_s: float = Field(
        1.0, gt=0, description="time after the release to see whether the object falls"
    )
    mcap: bool = Field(True, description="write one MCAP per episode")
    plot_episodes: int = Field(3, ge=0, description="episodes with a time-series plot")
    workers: int = Field(
        1,
        ge=1,
        description="episodes run side by side in this many processes (1: one loop, with "
        "the MCAP files written by a writer process beside it); same results",
    )


def load_replay_config(path: Path | None) -> ReplayConfig:
    """`ReplayConfig` from the `replay` section of a YAML file (defaults without one)."""
    if path is None:
        return ReplayConfig()
    data = read_yaml(path)
    if "replay" not in data:
        return ReplayConfig()
    return load_section(ReplayConfig, path, "replay")
