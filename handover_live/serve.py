"""`handover-ml serve`: the release detector as a ROS 2 node on the FT topic.

Subscribes `geometry_msgs/WrenchStamped` readings and start messages (`std_msgs/Empty`
or `std_msgs/Bool` true, both accepted on the start topic); publishes `std_msgs/Bool`
true on the release topic once per handover and each decision's score as
`std_msgs/Float64`. The release logic is `handover_live.node.ReleaseNode`; this module is the
loop that feeds it from DDS and publishes what it asks for.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from cyclonedds.core import WaitSet
from cyclonedds.idl import IdlStruct
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from pydantic import Field, field_validator
from threadpoolctl import threadpool_limits

from handover_core.config import StrictModel
from handover_core.progress import progress_bar
from handover_live.dds import (
    MAX_DOMAIN_ID,
    QosName,
    Transport,
    check_topic,
    close,
    stop_on_signals,
    take_raw,
    wait_ns,
)
from handover_live.msgs import Bool, Empty, Float64, WrenchStamped, decode_wrench_stamped
from handover_live.node import Event, NodeConfig, ReleaseNode
from handover_ml.detector import Detector

log = logging.getLogger(__name__)

# Samples taken from a reader per call; more stay queued for the next turn of the loop.
TAKE_BATCH = 256


class Topics(StrictModel):
    wrench: str = "/ft_sensor/wrench"
    start: str = "/handover/start"
    release: str = "/gripper/release"
    probability: str = "/handover/p_open"

    @field_validator("*")
    @classmethod
    def _ros_names(cls, v: str) -> str:
        return check_topic(v)


class ServeConfig(StrictModel):
    """Everything `serve` needs besides the detector."""

    topics: Topics = Topics()
    domain_id: int = Field(0, ge=0, le=MAX_DOMAIN_ID)
    qos: QosName = Field("reliable", description="QoS of the wrench and probability topics")
    queue_depth: int = Field(
        500, ge=1, description="readings the wrench subscription keeps (1 s at 500 Hz)"
    )
    node: NodeConfig = NodeConfig()
    max_handovers: int | None = Field(None, ge=1, description="stop after this many handovers")
    type_check_s: float = Field(
        1.0, gt=0, description="how often the topics' other publishers are checked"
    )


@dataclass
class ServeSummary:
    handovers: int  # over: released, or ended by input the detector cannot trust
    releases: int
    readings: int  # received, armed or not
    nonfinite: int  # armed readings with a non-finite channel (none of them released)


class _EventLog:
    """JSON lines, flushed one by one so that a reader sees each as it happens."""

    def __init__(self, path: Path | None) -> None:
        self._f: IO[str] | None = None
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            self._f = path.open("w")

    def write(self, rec: dict[str, Any]) -> None:
        if self._f is not None:
            self._f.write(json.dumps(rec) + "\n")
            self._f.flush()

    def close(self) -> None:
        if self._f is not None:
            self._f.close()


def _record(ev: Event, latency_us: float | None = None) -> dict[str, Any]:
    rec: dict[str, Any] = {
        "event": ev.event,
        "handover": ev.handover,
        "reading": ev.reading,
        "stamp_ns": ev.stamp_ns,
        "latency_us": latency_us,
        "time_ns": time.time_ns(),
    }
    if ev.detail:
        rec["detail"] = ev.detail
    return rec


def serve(
    detector: Detector,
    cfg: ServeConfig,
    events_out: Path | None = None,
    stop: threading.Event | None = None,
    on_ready: Callable[[], None] | None = None,
    progress: bool = False,
) -> ServeSummary:
    """Run the node until `stop`, Ctrl-C (SIGINT), SIGTERM or `cfg.max_handovers`
    handovers are over."""
    stop = stop or threading.Event()
    with stop_on_signals(stop):
        return _serve(detector, cfg, events_out, stop, on_ready, progress)


@dataclass(frozen=True)
class _Endpoints:
    """The node's readers and writers, and the types each topic may carry."""

    wrench: DataReader
    starts: list[DataReader]
    release: DataWriter
    probability: DataWriter
    waitset: WaitSet
    expected: dict[str, list[type[IdlStruct]]]


def _open_endpoints(transport: Transport, cfg: ServeConfig) -> _Endpoints:
    """Subscribe the wrench and start topics, and publish the release and probability
    ones (`cfg.topics`)."""
    t = cfg.topics
    wrench_r = transport.reader(t.wrench, WrenchStamped, cfg.qos, cfg.queue_depth)
    start_rs = [transport.reader(t.start, Empty), transport.reader(t.start, Bool)]
    return _Endpoints(
        wrench=wrench_r,
        starts=start_rs,
        release=transport.writer(t.release, Bool),
        probability=transport.writer(t.probability, Float64, cfg.qos),
        waitset=transport.waitset([wrench_r, *start_rs]),
        expected={
            t.wrench: [WrenchStamped],
            t.start: [Empty, Bool],
            t.release: [Bool],
            t.probability: [Float64],
        },
    )


def _take_in_order(ep: _Endpoints) -> list[tuple[int, int, Any]]:
    """The start messages (kind 0) and raw readings (kind 1) waiting, as (source
    timestamp, kind, sample) in publication order: a reading published before the
    start is not its."""
    batch: list[tuple[int, int, Any]] = []
    for r in ep.starts:
        for s in r.take(N=TAKE_BATCH):
            if isinstance(s, (Empty, Bool)) and getattr(s, "data", True):
                batch.append((s.sample_info.source_timestamp, 0, s))
    for raw, src_ns in take_raw(ep.wrench, TAKE_BATCH):
        batch.append((src_ns, 1, raw))
    batch.sort(key=lambda x: (x[0], x[1]))
    return batch


def _feed(
    node: ReleaseNode, batch: list[tuple[int, int, Any]], now: int, ep: _Endpoints, out: _EventLog
) -> None:
    """Each start and reading of `batch` (woken at `now`, perf_counter ns) to the node,
    and what it asks for to the release and probability topics and the event log."""
    for src_ns, kind, s in batch:
        if kind == 0:
            out.write(_record(node.start(src_ns)))
            continue
        values, stamp = decode_wrench_stamped(s)
        step = node.reading(values, stamp, now)
        # The release first: it is the message a gripper waits for.
        if step.release:
            ep.release.write(Bool(True))
            latency_us = (time.perf_counter_ns() - now) / 1e3
            ev = step.event
            log.info(
                "handover %d: release at reading %d (p_open %.4f)",
                ev.handover,
                ev.reading,
                step.probability if step.probability is not None else float("nan"),
            )
            out.write(_record(ev, latency_us))
        elif step.event is not None:
            out.write(_record(step.event))
        if step.probability is not None:
            ep.probability.write(Float64(step.probability))


def _serve(
    detector: Detector,
    cfg: ServeConfig,
    events_out: Path | None,
    stop: threading.Event,
    on_ready: Callable[[], None] | None,
    progress: bool,
) -> ServeSummary:
    node = ReleaseNode(detector, cfg.node)
    t = cfg.topics
    transport = Transport(cfg.domain_id)
    out = _EventLog(events_out)
    try:
        ep = _open_endpoints(transport, cfg)
        # Woken at least twice per max age, so that stale input is seen in time.
        timeout = wait_ns(min(cfg.node.max_age_ms / 2, 100.0))
        log.info(
            "serving %s on %s (domain %d, %s): start %s, release %s",
            detector.name,
            t.wrench,
            cfg.domain_id,
            cfg.qos,
            t.start,
            t.release,
        )
        if on_ready is not None:
            on_ready()
        next_check = 0.0
        # One BLAS thread: a decision's small matrix products gain nothing from two, and
        # a second thread waiting for a busy core made a decision take milliseconds.
        with progress_bar(progress) as bar, threadpool_limits(limits=1):
            task = bar.add_task("serve", total=cfg.max_handovers, status="waiting for a start")
            while not stop.is_set():
                if cfg.max_handovers is not None and node.ended >= cfg.max_handovers:
                    break
                ep.waitset.wait(timeout)
                now = time.perf_counter_ns()
                _feed(node, _take_in_order(ep), now, ep, out)
                ev = node.tick(time.perf_counter_ns())
                if ev is not None:
                    out.write(_record(ev))
                if time.monotonic() >= next_check:
                    transport.check_types(ep.expected)
                    next_check = time.monotonic() + cfg.type_check_s
                    bar.update(
                        task,
                        completed=node.ended,
                        status=f"handover {node.handover}, {node.releases} released, "
                        f"{node.readings} readings",
                    )
    finally:
        out.close()
        close(transport)
    summary = ServeSummary(node.ended, node.releases, node.readings, node.nonfinite)
    log.info(
        "served %d handovers: %d releases, %d readings (%d not finite)",
        summary.handovers,
        summary.releases,
        summary.readings,
        summary.nonfinite,
    )
    return summary
