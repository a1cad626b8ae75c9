"""`handover-ml play`: recordings published as a ROS 2 FT driver would.

Each handover is read as `ingest` reads it (the published CSV layout, ROS 1/2 bags,
MCAP) or taken from an episode store, on the store's uniform grid, and published as
`geometry_msgs/WrenchStamped` at its rate (times `rate_factor`), after a start message
(`std_msgs/Empty`, or `Bool` true). Header stamps keep the recording's spacing at any
`rate_factor`, so a node that checks its input sees a 500 Hz sensor. Reading i of a
handover is reading i of the episode: the index `release_index` and `serve` use.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
from cyclonedds.pub import DataWriter
from cyclonedds.util import duration
from pydantic import Field

from handover_core.config import StrictModel
from handover_core.errors import InputError
from handover_core.progress import progress_bar
from handover_core.units import NS_PER_S
from handover_live.dds import MAX_DOMAIN_ID, QosName, Transport, close, matched, stop_on_signals
from handover_live.msgs import Bool, Empty, WrenchStamped, wrench_stamped
from handover_live.node_frame import TopicSet
from handover_ml.config import IngestConfig, WindowConfig
from handover_ml.ingest import ingest
from handover_ml.store import META_FILE, Episode, read_store

log = logging.getLogger(__name__)

# The last stretch before a reading's time is spun, not slept: a sleep overshoots by
# up to ~0.1 ms on Linux, a 20th of the 2 ms period.
SPIN_S = 2e-4


class PlayTopics(TopicSet):
    """`serve`'s inputs (`handover_live.config_serve.ServeTopics`), by default the same names."""

    wrench: str = "/ft_sensor/wrench"
    start: str = "/handover/start"


class PlayConfig(StrictModel):
    topics: PlayTopics = PlayTopics()
    start_type: Literal["empty", "bool"] = "empty"
    domain_id: int = Field(0, ge=0, le=MAX_DOMAIN_ID)
    qos: QosName = "reliable"
    frame_id: str = "ft_sensor"
    rate_factor: float = Field(1.0, gt=0, le=100, description="1: real time; 2: twice as fast")
    lead_s: float = Field(0.05, ge=0, description="from the start message to the first reading")
    gap_s: float = Field(1.0, ge=0, description="silence after each handover")
    wait_subscribers_s: float = Field(
        10.0, ge=0, description="how long to wait for a subscriber before publishing"
    )


@dataclass
class PlaySummary:
    handovers: int
    readings: int
    late_readings: int  # published more than one period after their time
    wall_s: float


def load_episodes(sources: Sequence[Path], episode_ids: Sequence[str] = ()) -> list[Episode]:
    """Handover episodes: those of the episode stores among `sources` in their order,
    then those of the other sources in `ingest`'s order (or `episode_ids`' order)."""
    episodes: list[Episode] = []
    is_store = {p: (Path(p) / META_FILE).is_file() for p in sources}
    raw = [p for p in sources if not is_store[p]]
    for p in sources:
        if is_store[p]:
            store = read_store(Path(p))
            episodes += [store.episode(i) for i in range(len(store.episodes))]
    if raw:
        store = ingest(raw, IngestConfig(), WindowConfig()).store
        episodes += [store.episode(i) for i in range(len(store.episodes))]
    if episode_ids:
        by_id = {e.episode_id: e for e in episodes}
        missing = [e for e in episode_ids if e not in by_id]
        if missing:
            raise InputError(", ".join(map(str, sources)), f"no episode {', '.join(missing)}")
        episodes = [by_id[e] for e in episode_ids]
    hand = [e for e in episodes if e.kind == "handover"]
    if not hand:
        raise InputError(", ".join(map(str, sources)), "no handover episodes to play")
    return hand


def _wait_until(t: float) -> None:
    dt = t - time.perf_counter()
    if dt > SPIN_S:
        time.sleep(dt - SPIN_S)
    while time.perf_counter() < t:
        pass


def play(
    episodes: Sequence[Episode],
    cfg: PlayConfig,
    stop: threading.Event | None = None,
    progress: bool = False,
) -> PlaySummary:
    """Publish each handover after a start message; returns what was sent."""
    stop = stop or threading.Event()
    with stop_on_signals(stop):
        return _play(episodes, cfg, stop, progress)


def _wait_for_subscribers(
    writers: list[DataWriter], cfg: PlayConfig, stop: threading.Event
) -> None:
    """Up to `cfg.wait_subscribers_s` for a subscriber on each writer."""
    deadline = time.monotonic() + cfg.wait_subscribers_s
    while min(map(matched, writers)) == 0 and time.monotonic() < deadline and not stop.is_set():
        time.sleep(0.01)
    if min(map(matched, writers)) == 0 and not stop.is_set():
        log.warning(
            "no subscriber on %s and %s after %.0f s: publishing anyway",
            cfg.topics.wrench,
            cfg.topics.start,
            cfg.wait_subscribers_s,
        )
    else:
        time.sleep(0.2)  # matched on our side; let the subscriber learn of us too


def _play(
    episodes: Sequence[Episode], cfg: PlayConfig, stop: threading.Event, progress: bool
) -> PlaySummary:
    transport = Transport(cfg.domain_id)
    t_begin = time.perf_counter()
    sent = late = done = 0
    try:
        wrench_w = transport.writer(cfg.topics.wrench, WrenchStamped, cfg.qos)
        start_cls = Empty if cfg.start_type == "empty" else Bool
        start_w = transport.writer(cfg.topics.start, start_cls)
        _wait_for_subscribers([wrench_w, start_w], cfg, stop)
        total = sum(e.n_samples for e in episodes)
        with progress_bar(progress) as bar:
            task = bar.add_task("play", total=total, status="")
            for k, ep in enumerate(episodes):
                if stop.is_set():
                    break
                bar.update(task, status=f"{k + 1}/{len(episodes)} {ep.episode_id}")
                start_w.write(Empty() if start_cls is Empty else Bool(True))
                period_s = 1.0 / (ep.rate_hz * cfg.rate_factor)
                t0 = time.perf_counter() + cfg.lead_s
                stamp0 = time.time_ns() + round(cfg.lead_s * NS_PER_S)
                step_ns = 1e9 / ep.rate_hz
                wrench = np.asarray(ep.wrench, dtype=np.float64)
                for i in range(len(wrench)):
                    due = t0 + i * period_s
                    _wait_until(due)
                    wrench_w.write(
                        wrench_stamped(wrench[i], stamp0 + round(i * step_ns), cfg.frame_id)
                    )
                    late += time.perf_counter() - due > period_s
                    if i % 500 == 0:
                        bar.update(task, advance=min(500, len(wrench) - i))
                        if stop.is_set():
                            break
                sent += i + 1
                done += 1
                log.info("played %s: %d readings", ep.episode_id, i + 1)
                _wait_until(time.perf_counter() + cfg.gap_s)
        wrench_w.wait_for_acks(duration(seconds=2))
    finally:
        close(transport)
    wall = time.perf_counter() - t_begin
    if late:
        log.warning("%d of %d readings went out more than one period late", late, sent)
    return PlaySummary(handovers=done, readings=sent, late_readings=late, wall_s=wall)
