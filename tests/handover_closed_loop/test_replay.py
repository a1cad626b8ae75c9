"""`handover_closed_loop.replay` re-exports the closed loop's public names from their modules."""

from __future__ import annotations

import handover_closed_loop.replay as replay
from handover_closed_loop.episode import OUTCOMES

HOMES = {
    "handover_closed_loop.config",
    "handover_closed_loop.episode",
    "handover_closed_loop.results",
    "handover_closed_loop.runner",
    "handover_ml.open_loop",
}


def test_replay_re_exports_the_names_from_their_homes():
    for name in set(replay.__all__) - {"OUTCOMES"}:
        assert getattr(replay, name).__module__ in HOMES, name
    assert replay.OUTCOMES is OUTCOMES
    assert {"run_closed_loop", "replay_closed_loop", "run_episode", "EpisodeResult"} <= set(
        replay.__all__
    )
