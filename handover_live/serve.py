"""`handover-ml serve`: the release detector as a ROS 2 node on the FT topic.

Subscribes `geometry_msgs/WrenchStamped` readings and start messages (`std_msgs/Empty`
or `std_msgs/Bool` true, both accepted on the start topic); publishes `std_msgs/Bool`
true on the release topic once per handover and each decision's score as
`std_msgs/Float64`. The release logic is `handover_live.node.ReleaseNode`, the config
`handover_live.config_serve.ServeConfig`; this module feeds the logic from DDS and
publishes what it asks for, inside the frame of the live nodes (`handover_live.node_frame`).
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader

from handover_live.cdr import decode_wrench_stamped
from handover_live.config_serve import ServeConfig
from handover_live.dds import take_raw
from handover_live.msgs import Bool, Float64, WrenchStamped
from handover_live.node import Event, ReleaseNode
from handover_live.node_frame import Endpoints, EventLog, Starts, run_node
from handover_ml.detector import Detector

log = logging.getLogger(__name__)

# Samples taken from a reader per call; more stay queued for the next turn of the loop.
TAKE_BATCH = 256
START, READING = 0, 1  # the kinds of a turn's samples, a start first at equal timestamps


@dataclass
class ServeSummary:
    handovers: int  # over: released, or ended by input the detector cannot trust
    releases: int
    readings: int  # received, armed or not
    nonfinite: int  # armed readings with a non-finite channel (none of them released)


def _record(ev: Event, latency_us: float | None = None) -> dict[str, Any]:
    rec: dict[str, Any] = {
        "event": ev.event,
        "handover": ev.handover,
        "reading": ev.reading,
        "stamp_ns": ev.stamp_ns,
        "latency_us": latency_us,
    }
    if ev.detail:
        rec["detail"] = ev.detail
    return rec


@dataclass(frozen=True)
class _Endpoints:
    wrench: DataReader
    starts: Starts
    release: DataWriter
    probability: DataWriter


class _ServeWire:
    """`serve` in the node frame: `ReleaseNode` fed from the wrench and start topics."""

    name = "serve"
    _ep: _Endpoints  # set by `open`, which the frame calls before any turn
    _events: EventLog

    def __init__(self, detector: Detector, cfg: ServeConfig) -> None:
        self.cfg = cfg
        self.node = ReleaseNode(detector, cfg.node)
        self.deadline_s = cfg.node.max_age_s  # stale input is seen in time

    @property
    def ended(self) -> int:
        return self.node.ended

    def open(self, ep: Endpoints, events: EventLog) -> list[DataReader]:
        cfg, t = self.cfg, self.cfg.topics
        wrench = ep.reader(t.wrench, WrenchStamped, cfg.qos, cfg.queue_depth)
        starts = ep.starts(t.start)
        self._ep = _Endpoints(
            wrench, starts, ep.writer(t.release, Bool), ep.writer(t.probability, Float64, cfg.qos)
        )
        self._events = events
        log.info(
            "serving %s on %s (domain %d, %s): start %s, release %s",
            self.node.detector.name,
            t.wrench,
            cfg.domain_id,
            cfg.qos,
            t.start,
            t.release,
        )
        return [wrench, *starts.readers]

    def turn(self, woke_ns: int) -> None:
        self._feed(self._take_in_order(self._ep), woke_ns, self._ep, self._events)
        ev = self.node.tick(time.perf_counter_ns())
        if ev is not None:
            self._events.write(_record(ev))

    @staticmethod
    def _take_in_order(ep: _Endpoints) -> list[tuple[int, int, Any]]:
        """The starts and raw readings waiting, as (source timestamp, kind, sample) in
        publication order: a reading published before the start is not its."""
        batch: list[tuple[int, int, Any]] = [(src_ns, START, None) for src_ns in ep.starts.take()]
        for raw, src_ns in take_raw(ep.wrench, TAKE_BATCH):
            batch.append((src_ns, READING, raw))
        batch.sort(key=lambda x: (x[0], x[1]))
        return batch

    def _feed(
        self, batch: list[tuple[int, int, Any]], now: int, ep: _Endpoints, out: EventLog
    ) -> None:
        """Each start and reading of `batch` (woken at `now`, perf_counter ns) to the node,
        and what it asks for to the release and probability topics and the event log."""
        for src_ns, kind, raw in batch:
            if kind == START:
                out.write(_record(self.node.start(src_ns)))
                continue
            values, stamp = decode_wrench_stamped(raw)
            step = self.node.reading(values, stamp, now)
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

    def status(self) -> str:
        n = self.node
        return f"handover {n.handover}, {n.releases} released, {n.readings} readings"

    def halt(self) -> None:
        """Nothing to command: `serve` only ever sends a release, and stops sending."""

    def close(self) -> None:
        """Nothing besides the endpoints."""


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
    served = _ServeWire(detector, cfg)
    run_node(served, cfg, events_out, stop, on_ready, progress)
    n = served.node
    summary = ServeSummary(n.ended, n.releases, n.readings, n.nonfinite)
    log.info(
        "served %d handovers: %d releases, %d readings (%d not finite)",
        summary.handovers,
        summary.releases,
        summary.readings,
        summary.nonfinite,
    )
    return summary
