"""`handover-ml replay`'s closed loop, by its former one-module name: re-exports only.

The code lives by concern in:
- `handover_closed_loop.episode`: one episode in closed loop (`run_episode`), its
  outcome rule (`episode_outcome`), the detector in the store's frame;
- `handover_closed_loop.runner`: many episodes (`run_closed_loop`, in one loop or in
  worker processes) and the stage behind the CLI (`replay_closed_loop`);
- `handover_closed_loop.results`: summaries (`summarize_episodes`, `summarize_faults`)
  and the files of a run (`write_closed_loop`, `write_comparison`);
- `handover_closed_loop.plots`: the plots of those files;
- `handover_closed_loop.config`: `ReplayConfig`, the `replay:` section.

The open loop of a recording (`run_open_loop`) is `handover_ml.open_loop`.
"""

from __future__ import annotations

from handover_closed_loop.config import ReplayConfig, load_replay_config
from handover_closed_loop.episode import (
    OUTCOMES,
    EpisodeResult,
    StoreFrameDetector,
    Trace,
    episode_outcome,
    replay_sim_config,
    run_episode,
    tool_point_in_flange,
    with_tool,
)
from handover_closed_loop.results import (
    ReplayRun,
    summarize_episodes,
    summarize_faults,
    write_closed_loop,
    write_comparison,
)
from handover_closed_loop.runner import (
    EpisodeJob,
    replay_closed_loop,
    run_closed_loop,
    single_thread_inference,
)
from handover_ml.open_loop import OpenLoopRow, run_open_loop

__all__ = [
    "OUTCOMES",
    "EpisodeJob",
    "EpisodeResult",
    "OpenLoopRow",
    "ReplayConfig",
    "ReplayRun",
    "StoreFrameDetector",
    "Trace",
    "episode_outcome",
    "load_replay_config",
    "replay_closed_loop",
    "replay_sim_config",
    "run_closed_loop",
    "run_episode",
    "run_open_loop",
    "single_thread_inference",
    "summarize_episodes",
    "summarize_faults",
    "tool_point_in_flange",
    "with_tool",
    "write_closed_loop",
    "write_comparison",
]
