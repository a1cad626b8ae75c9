"""Many closed-loop episodes against the simulator: a run's files and MCAP output,
workers and errors."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from controller.config import ControllerConfig
from handover_closed_loop.config import ReplayConfig
from handover_closed_loop.episode import OUTCOMES
from handover_closed_loop.runner import replay_closed_loop, run_closed_loop
from handover_ml.config import IngestConfig, WindowConfig
from sim_generator.config import SimConfig


def test_closed_loop_episode_outputs(tmp_path):
    runs = replay_closed_loop(
        [("compliant", "force-threshold")],
        ControllerConfig(),
        ReplayConfig(plot_episodes=1),
        SimConfig(),
        episodes=1,
        seed=2,
        impacts=False,
        out_dir=tmp_path,
        progress=False,
    )
    summary = json.loads((tmp_path / "summary.json").read_text())
    for key in (
        "episodes",
        "success",
        "drop",
        "failed_release",
        "iso_violations",
        "realtime_factor",
    ):
        assert key in summary
    assert summary["episodes"] == 1
    assert summary["config"]["controller"]["mode"] == "compliant"
    rows = pd.read_csv(tmp_path / "episodes.csv")
    assert len(rows) == 1
    # The summary counts the episodes' outcomes, one of which each episode has.
    counted = {k: int((rows.outcome == k).sum()) for k in OUTCOMES}
    assert {k: summary[k] for k in OUTCOMES} == counted and sum(counted.values()) == 1
    # The command never exceeds the ISO limit (the LP bounds it by construction).
    assert rows.max_cmd_excess_m_s[0] <= 1e-9
    assert runs[0].results[0].outcome == rows.outcome[0]
    for name in ("outcomes.png", "episode_000.png", "mcap/episode_000.mcap"):
        assert (tmp_path / name).stat().st_size > 0

    # The MCAP: ROS 2 CDR channels with one message per tick, read back by ingest.
    from mcap.reader import make_reader

    path = tmp_path / "mcap" / "episode_000.mcap"
    with path.open("rb") as fh:
        summ = make_reader(fh).get_summary()
    topics = {
        c.topic: (c.message_encoding, summ.schemas[c.schema_id].encoding, c.id)
        for c in summ.channels.values()
    }
    assert set(topics) == {"/ft_sensor/wrench", "/joint_states", "/gripper/command", "/hand/pose"}
    assert all(v[:2] == ("cdr", "ros2msg") for v in topics.values())
    n_ticks = round(rows.duration_s[0] / 0.002)
    counts = summ.statistics.channel_message_counts
    assert counts[topics["/ft_sensor/wrench"][2]] == n_ticks
    assert counts[topics["/joint_states"][2]] == n_ticks
    from handover_ml.ingest import ingest

    ep = ingest([path], IngestConfig(), WindowConfig()).store.episode(0)
    assert ep.n_samples == n_ticks
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    with path.open("rb") as fh:
        for _, _channel, message in make_reader(fh).iter_messages(topics=["/ft_sensor/wrench"]):
            msg = ts.deserialize_cdr(message.data, "geometry_msgs/msg/WrenchStamped")
            break
    first = [
        msg.wrench.force.x,
        msg.wrench.force.y,
        msg.wrench.force.z,
        msg.wrench.torque.x,
        msg.wrench.torque.y,
        msg.wrench.torque.z,
    ]
    np.testing.assert_allclose(ep.wrench[0], first, rtol=1e-6)  # float32 in the store
    assert msg.header.frame_id == "tool0"


def test_workers_give_the_results_of_one_loop(tmp_path):
    # Each episode depends only on (seed, index) and the detector is reset at each one:
    # two processes side by side give the same episodes, files and summary.
    timing = ("step_p50_us", "step_p99_us", "wall_s", "cpu_s")
    out = {}
    for workers in (1, 2):
        d = tmp_path / f"w{workers}"
        (run,) = replay_closed_loop(
            [("stiff", "force-threshold")],
            ControllerConfig(),
            ReplayConfig(plot_episodes=1, workers=workers),
            SimConfig(),
            episodes=2,  # one a worker
            seed=4,
            impacts=True,
            out_dir=d,
            progress=False,
        )
        out[workers] = (run, pd.read_csv(d / "episodes.csv").drop(columns=list(timing)), d)
    (r1, rows1, d1), (r2, rows2, d2) = out[1], out[2]
    pd.testing.assert_frame_equal(rows1, rows2)
    assert r2.summary["workers"] == 2 and r2.summary["success"] == r1.summary["success"]
    assert r2.traces.keys() == r1.traces.keys() == {0}
    assert r2.traces[0].force_n == r1.traces[0].force_n
    for i in range(2):
        name = f"mcap/episode_{i:03d}.mcap"
        assert (d2 / name).read_bytes() == (d1 / name).read_bytes()


class _FailingDetector:
    """Fails to reset for its second episode (outside the controller's step, which
    turns a failing `push` into an abort: tests/handover_closed_loop/test_faults.py)."""

    probability = float("nan")

    def __init__(self) -> None:
        self.episodes = 0

    def reset(self) -> None:
        self.episodes += 1
        if self.episodes == 3:  # the controller's constructor resets once more
            raise RuntimeError("detector broke")

    def push(self, wrench) -> bool:
        return False


def test_an_episode_error_is_the_one_reported(tmp_path, caplog):
    # The writer process fails as well (the first episode's file cannot be written):
    # the episode's error, not the writer's, reaches the caller; the writer's is logged.
    (tmp_path / "mcap" / "episode_000.mcap").mkdir(parents=True)
    cfg = ReplayConfig(plot_episodes=0)
    with pytest.raises(RuntimeError, match="detector broke"):
        run_closed_loop(
            ControllerConfig(), cfg, SimConfig(), _FailingDetector(), "x", 3, 0, False, tmp_path
        )
    assert "MCAP writer failed too" in caplog.text


def test_hand_packed_cdr_equals_rosbags_serializer(tmp_path):
    from mcap.reader import make_reader
    from rosbags.typesys import Stores, get_typestore

    from handover_core.mcap_log import TOPICS, EpisodeMcap

    rng = np.random.default_rng(1)
    wrench, q, qd, hand = (
        rng.normal(size=6),
        rng.normal(size=6),
        rng.normal(size=6),
        rng.normal(size=3),
    )
    path = tmp_path / "x.mcap"
    with EpisodeMcap(path) as w:
        w.tick(1.234, wrench, q, qd, True, hand)
    ts = get_typestore(Stores.ROS2_HUMBLE)
    by_topic = {}
    with path.open("rb") as fh:
        for _, channel, message in make_reader(fh).iter_messages():
            by_topic[channel.topic] = message.data
    types = {topic: t for topic, t in TOPICS.values()}
    for topic, data in by_topic.items():
        msg = ts.deserialize_cdr(data, types[topic])
        assert bytes(ts.serialize_cdr(msg, types[topic])) == data  # byte for byte
    m = ts.deserialize_cdr(by_topic["/joint_states"], types["/joint_states"])
    np.testing.assert_array_equal(m.position, q)
    np.testing.assert_array_equal(m.velocity, qd)
    assert m.name[0] == "shoulder_pan_joint" and len(m.effort) == 0
    assert (m.header.stamp.sec, m.header.stamp.nanosec) == (1_700_000_001, 234_000_000)
    m = ts.deserialize_cdr(by_topic["/ft_sensor/wrench"], types["/ft_sensor/wrench"])
    assert (m.wrench.force.x, m.wrench.torque.z) == (wrench[0], wrench[5])
    m = ts.deserialize_cdr(by_topic["/hand/pose"], types["/hand/pose"])
    assert (m.pose.position.x, m.pose.orientation.w, m.header.frame_id) == (hand[0], 1.0, "base")
    assert ts.deserialize_cdr(by_topic["/gripper/command"], types["/gripper/command"]).data is True
