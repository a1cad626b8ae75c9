"""Simulated episodes as ROS 2 MCAP files that `handover-ml ingest` reads back.

One file per episode (`handover-ml simulate --mcap DIR`): handovers as
``DIR/<episode_id>.mcap``, disturbance and no-grasp episodes as
``DIR/disturbances/<episode_id>.mcap`` (ingest them with `--disturbance`). Channels
are those of the replay logs (`handover_core.mcap_log.EpisodeMcap`): ``/ft_sensor/wrench``
(geometry_msgs/WrenchStamped, the stored readings), ``/joint_states``
(sensor_msgs/JointState, positions and velocities), ``/gripper/command``
(std_msgs/Bool, True from the release reading on: its rising edge is the release, and
the end of the file is too, so ingest gives back the same release index with or
without `--release-topic /gripper/command`); no hand pose (the generator does not
track it). Stamps start at 1.7e9 s and step by exactly 2 ms.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from handover_core.mcap_log import EpisodeMcap
from handover_ml.store import Episode

DISTURBANCE_DIR = "disturbances"


def mcap_path(out_dir: Path, episode: Episode) -> Path:
    sub = Path(out_dir) / (DISTURBANCE_DIR if episode.kind == "disturbance" else "")
    return sub / f"{episode.episode_id}.mcap"


def write_episode_mcap(episode: Episode, q: np.ndarray, out_dir: Path) -> Path:
    """Write `episode` (with joint positions `q`, (n, 6) rad) under `out_dir`."""
    path = mcap_path(out_dir, episode)
    path.parent.mkdir(parents=True, exist_ok=True)
    qd = (
        episode.joint_velocity
        if episode.joint_velocity is not None
        else np.zeros((episode.n_samples, 6), dtype=np.float32)
    )
    release = episode.release_index
    tmp = path.with_suffix(".mcap.tmp")
    with EpisodeMcap(tmp) as log:
        for i in range(episode.n_samples):
            log.tick(
                i / episode.rate_hz,
                episode.wrench[i].astype(np.float64),
                q[i],
                qd[i].astype(np.float64),
                release is not None and i >= release,
                None,
            )
    tmp.replace(path)
    return path
