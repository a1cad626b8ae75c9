"""Fixtures of the simulator tests: a configuration with short episodes."""

from __future__ import annotations

import pytest

from sim_generator.config import SimConfig


@pytest.fixture(scope="session")
def fast_cfg() -> SimConfig:
    """The default world with the person's reach early: episodes of about 2-3 s."""
    return SimConfig.model_validate(
        {
            "person": {
                "reach_start_s_range": (0.3, 0.5),
                "reach_duration_s_range": (0.3, 0.4),
                "fumble_duration_s_range": (0.2, 0.4),
            },
            "episodes": {"disturbance_duration_s_range": (2.0, 2.5)},
            "impacts": {"lead_s": 0.3},
        }
    )
