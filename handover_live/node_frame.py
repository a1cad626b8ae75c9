"""The frame the live nodes run in: `serve` and `control` are each their logic and their
config inside it.

The frame owns what every node on the wire does the same way:
- the entry (`run_node`): SIGINT and SIGTERM set the stop event instead of raising
  (`stop_on_signals`); on every way out (the stop, `max_handovers`, an exception, an input
  error) the node's `halt` runs first (for a node that commands the arm, the zero command),
  then the node's own `close`, the event log and the DDS participant;
- the endpoints (`Endpoints`): readers and writers on one participant, each recording the
  type its topic carries, so that another node using one of the topics with another type
  is an error (`Transport.check_types`) and not a wait for data that never come;
- the start topic (`Starts`): `std_msgs/Empty` and `std_msgs/Bool` both subscribed, each
  sample decoded as its type (a Bool starts a handover when true);
- the loop (`_loop`): wait for the node's wake readers, hand the node the time it woke,
  check the types and update the progress bar every `type_check_s`, until the stop or
  `max_handovers` handovers are over;
- the event log (`EventLog`): JSON lines, each stamped with the wall clock.

A node supplies its endpoints, one turn of the loop, its safe state on the way out and
its summary (`LiveNode`); its parameters are its config (`config_<node>.py`), whose common
part is `FrameConfig`.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from collections.abc import Callable
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any, Protocol

from cyclonedds.core import WaitSet
from cyclonedds.idl import IdlStruct
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from pydantic import Field, field_validator
from threadpoolctl import threadpool_limits

from handover_core.config import StrictModel
from handover_core.progress import progress_bar
from handover_core.units import NS_PER_S
from handover_live.dds import (
    MAX_DOMAIN_ID,
    QosName,
    Transport,
    check_topic,
    close,
    stop_on_signals,
    take_raw,
)
from handover_live.msgs import Bool, Empty

log = logging.getLogger(__name__)

# Start messages taken per turn; more stay queued for the next one.
START_BATCH = 256
# The loop wakes at least this often even with a long deadline (the stop event, the types).
MAX_WAIT_S = 0.1


class TopicSet(StrictModel):
    """A node's ROS 2 topics: every field a topic name (None: the topic is not used)."""

    @field_validator("*")
    @classmethod
    def _ros_names(cls, v: str | None) -> str | None:
        return None if v is None else check_topic(v)


class FrameConfig(StrictModel):
    """What every live node is configured with besides its topics and its logic."""

    domain_id: int = Field(0, ge=0, le=MAX_DOMAIN_ID)
    qos: QosName = Field(
        "reliable", description="QoS of the node's streams (starts and releases are reliable)"
    )
    max_handovers: int | None = Field(None, ge=1, description="stop after this many handovers")
    type_check_s: float = Field(
        1.0, gt=0, description="how often the topics' other publishers are checked"
    )


class EventLog:
    """JSON lines, stamped with the wall clock (`time_ns`) and flushed one by one, so that
    a reader sees each event as it happens. No path: nothing is written."""

    def __init__(self, path: Path | None) -> None:
        self._f: IO[str] | None = None
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            self._f = path.open("w")

    def write(self, rec: dict[str, Any]) -> None:
        if self._f is not None:
            self._f.write(json.dumps({**rec, "time_ns": time.time_ns()}) + "\n")
            self._f.flush()

    def close(self) -> None:
        if self._f is not None:
            self._f.close()


@dataclass(frozen=True)
class Starts:
    """The start topic's two readers: `std_msgs/Empty`, and `std_msgs/Bool` (true starts)."""

    empty: DataReader
    flag: DataReader

    @property
    def readers(self) -> list[DataReader]:
        return [self.empty, self.flag]

    def take(self) -> list[int]:
        """The source timestamps (ns) of the starts waiting: every Empty, every Bool true.

        Raw takes: a 500 Hz loop takes from these readers at every turn, and a Python
        `take` costs ~10 us even on an empty reader; a sample is decoded only when one came.
        """
        stamps = [src_ns for _, src_ns in take_raw(self.empty, START_BATCH)]
        for raw, src_ns in take_raw(self.flag, START_BATCH):
            if Bool.deserialize(raw).data:
                stamps.append(src_ns)
        return stamps


class Endpoints:
    """A node's readers and writers on one participant, with the types each topic carries."""

    def __init__(self, transport: Transport) -> None:
        self.transport = transport
        self.expected: dict[str, list[type[IdlStruct]]] = {}

    def _expect(self, topic: str, cls: type[IdlStruct]) -> None:
        types = self.expected.setdefault(topic, [])
        if cls not in types:
            types.append(cls)

    def reader(
        self, topic: str, cls: type[IdlStruct], qos: QosName = "reliable", depth: int = 10
    ) -> DataReader:
        self._expect(topic, cls)
        return self.transport.reader(topic, cls, qos, depth)

    def writer(
        self, topic: str, cls: type[IdlStruct], qos: QosName = "reliable", depth: int = 10
    ) -> DataWriter:
        self._expect(topic, cls)
        return self.transport.writer(topic, cls, qos, depth)

    def starts(self, topic: str) -> Starts:
        return Starts(self.reader(topic, Empty), self.reader(topic, Bool))

    def check_types(self) -> None:
        self.transport.check_types(self.expected)


class LiveNode(Protocol):
    """What a node supplies to the frame."""

    name: str  # the progress bar's label
    # The longest silence the node watches for (stale input, stopped joint states): the
    # loop wakes at least twice within it.
    deadline_s: float

    @property
    def ended(self) -> int:
        """Handovers over, for `max_handovers`."""
        ...

    def open(self, ep: Endpoints, events: EventLog) -> list[DataReader]:
        """Open the node's endpoints; returns the readers whose data wake the loop."""
        ...

    def turn(self, woke_ns: int) -> None:
        """One turn of the loop, woken at `woke_ns` (`time.perf_counter_ns`)."""
        ...

    def status(self) -> str:
        """One line for the progress bar."""
        ...

    def halt(self) -> None:
        """The node's safe state on its way out, on every path (a node that commands the
        arm commands zero). Runs whether or not `open` got through."""
        ...

    def close(self) -> None:
        """Close what the node opened besides its endpoints (after `halt`)."""
        ...


def _halt(node: LiveNode) -> None:
    try:
        node.halt()
    except Exception:  # noqa: BLE001 - best effort on a broken transport; the rest must close
        log.exception("%s: could not send the final zero command", node.name)


def run_node(
    node: LiveNode,
    cfg: FrameConfig,
    events_out: Path | None = None,
    stop: threading.Event | None = None,
    on_ready: Callable[[], None] | None = None,
    progress: bool = False,
) -> None:
    """Run `node` until `stop`, Ctrl-C (SIGINT), SIGTERM, an exception or
    `cfg.max_handovers` handovers are over; `on_ready` once its endpoints are open."""
    stop = stop or threading.Event()
    with stop_on_signals(stop), ExitStack() as exits:
        transport = Transport(cfg.domain_id)
        exits.callback(close, transport)
        events = EventLog(events_out)
        exits.callback(events.close)
        # Called in reverse: the halt first, before anything it may need is closed.
        exits.callback(node.close)
        exits.callback(_halt, node)
        ep = Endpoints(transport)
        waitset = transport.waitset(node.open(ep, events))
        if on_ready is not None:
            on_ready()
        _loop(node, cfg, ep, waitset, stop, progress)


def _loop(
    node: LiveNode,
    cfg: FrameConfig,
    ep: Endpoints,
    waitset: WaitSet,
    stop: threading.Event,
    progress: bool,
) -> None:
    wait_ns = round(min(node.deadline_s / 2, MAX_WAIT_S) * NS_PER_S)
    next_check = 0.0
    # One BLAS thread: a decision's small matrix products gain nothing from two, and a
    # second thread that waits for a busy core delays a decision by milliseconds
    # (docs/notes/serve-latency.md).
    with progress_bar(progress) as bar, threadpool_limits(limits=1):
        task = bar.add_task(node.name, total=cfg.max_handovers, status="waiting for a start")
        while not stop.is_set():
            if cfg.max_handovers is not None and node.ended >= cfg.max_handovers:
                break
            waitset.wait(wait_ns)
            node.turn(time.perf_counter_ns())
            if time.monotonic() >= next_check:
                ep.check_types()
                next_check = time.monotonic() + cfg.type_check_s
                bar.update(task, completed=node.ended, status=node.status())
