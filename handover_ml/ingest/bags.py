"""ROS 1 bags, ROS 2 bag folders (sqlite3, mcap) and bare MCAP files.

Bags are read with rosbags' `AnyReader`; a bare ``.mcap`` file (no ``metadata.yaml``)
is read with the `mcap` reader and its CDR payloads are decoded by a rosbags typestore.
Topics: a wrench topic (`geometry_msgs/msg/WrenchStamped` or `geometry_msgs/msg/Wrench`),
optionally joint states (`sensor_msgs/msg/JointState`) and the gripper's release
topic (`std_msgs/msg/Bool` or `std_msgs/msg/Empty`). Cells publish the release as a
state (true while open, false while closed, repeated or on change) or as an event (one
`true` or `Empty` per opening): `release_openings` reads both.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from handover_core.errors import InputError
from handover_core.ur import UR_JOINT_NAMES
from handover_ml.config import IngestConfig
from handover_ml.ingest.resample import Stream

log = logging.getLogger(__name__)

WRENCH_STAMPED = "geometry_msgs/msg/WrenchStamped"
WRENCH = "geometry_msgs/msg/Wrench"
JOINT_STATE = "sensor_msgs/msg/JointState"
BOOL = "std_msgs/msg/Bool"
EMPTY = "std_msgs/msg/Empty"
RELEASE_TYPES = (BOOL, EMPTY)
WRENCH_TYPES = (WRENCH_STAMPED, WRENCH)


@dataclass(frozen=True)
class BagStreams:
    """What one bag holds for the pipeline, stamps in seconds."""

    wrench: Stream
    joints: Stream | None
    release_s: np.ndarray | None  # gripper openings (release_openings); None: no topic
    t_origin_ns: int  # first wrench stamp; every t_s above is relative to it


def is_ros2_bag_folder(path: Path) -> bool:
    return path.is_dir() and (path / "metadata.yaml").is_file()


def _normalize_type(msgtype: str) -> str:
    # ROS 1 names have no "/msg/" part.
    if "/msg/" not in msgtype and msgtype.count("/") == 1:
        pkg, name = msgtype.split("/")
        return f"{pkg}/msg/{name}"
    return msgtype


class _Source:
    """Uniform access to topics and decoded messages of one bag or MCAP file."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.topics: dict[str, str] = {}

    def __enter__(self) -> _Source:
        return self

    def __exit__(self, *exc: object) -> None:
        return None

    def messages(self, topic: str) -> Iterator[tuple[int, Any]]:
        """(receive time in ns, decoded message) in log order."""
        raise NotImplementedError


class _AnyReaderSource(_Source):
    def __enter__(self) -> _AnyReaderSource:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore

        self._reader = AnyReader([self.path], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
        self._reader.open()
        self.topics = {c.topic: _normalize_type(c.msgtype) for c in self._reader.connections}
        return self

    def __exit__(self, *exc: object) -> None:
        self._reader.close()

    def messages(self, topic: str) -> Iterator[tuple[int, Any]]:
        conns = [c for c in self._reader.connections if c.topic == topic]
        for conn, stamp_ns, raw in self._reader.messages(connections=conns):
            yield stamp_ns, self._reader.deserialize(raw, conn.msgtype)


class _McapSource(_Source):
    """A bare MCAP file with ROS 2 (CDR) channels."""

    def __enter__(self) -> _McapSource:
        from mcap.reader import make_reader
        from rosbags.typesys import Stores, get_types_from_msg, get_typestore

        self._file = open(self.path, "rb")  # noqa: SIM115 - closed in __exit__
        self._reader = make_reader(self._file)
        self._typestore = get_typestore(Stores.ROS2_HUMBLE)
        summary = self._reader.get_summary()
        if summary is None:
            raise InputError(str(self.path), "MCAP file has no summary section")
        self._schemas = summary.schemas
        extra: dict[str, Any] = {}
        for channel in summary.channels.values():
            schema = self._schemas.get(channel.schema_id)
            if schema is None:
                continue
            msgtype = _normalize_type(schema.name)
            self.topics[channel.topic] = msgtype
            if channel.message_encoding != "cdr":
                continue
            if msgtype not in self._typestore.fielddefs and schema.encoding == "ros2msg":
                extra.update(get_types_from_msg(schema.data.decode(), msgtype))
        if extra:
            self._typestore.register(extra)
        return self

    def __exit__(self, *exc: object) -> None:
        self._file.close()

    def messages(self, topic: str) -> Iterator[tuple[int, Any]]:
        for schema, _channel, message in self._reader.iter_messages(topics=[topic]):
            msgtype = _normalize_type(schema.name)
            yield message.log_time, self._typestore.deserialize_cdr(message.data, msgtype)


def open_source(path: Path) -> _Source:
    if path.is_file() and path.suffix == ".mcap":
        return _McapSource(path)
    return _AnyReaderSource(path)


def _stamp_ns(header: Any) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def _relative_s(stamps_ns: list[int], origin_ns: int) -> np.ndarray:
    # Integer nanoseconds first: epoch seconds in float64 lose ~0.2 µs.
    return (np.asarray(stamps_ns, dtype=np.int64) - origin_ns) * 1e-9


def _pick_topic(
    topics: dict[str, str],
    wanted: str | None,
    types: tuple[str, ...],
    what: str,
    option: str,
    src: str,
    required: bool,
) -> str | None:
    if wanted is not None:
        if wanted not in topics:
            raise InputError(
                src, f"no topic {wanted} (topics: {', '.join(sorted(topics)) or 'none'})"
            )
        if topics[wanted] not in types:
            raise InputError(
                src, f"topic {wanted} has type {topics[wanted]}, expected {' or '.join(types)}"
            )
        return wanted
    found = sorted(t for t, ty in topics.items() if ty in types)
    if len(found) == 1:
        return found[0]
    if not found:
        if required:
            raise InputError(src, f"no {what} topic ({' or '.join(types)}) in the bag")
        return None
    if required:
        raise InputError(
            src, f"several {what} topics ({', '.join(found)}); choose one with {option}"
        )
    log.info("%s: several %s topics (%s); pass %s to use one", src, what, ", ".join(found), option)
    return None


def read_bag(path: Path, cfg: IngestConfig) -> BagStreams:
    """Read the wrench, joint and release topics of one bag or MCAP file."""
    src = str(path)
    try:
        with open_source(path) as bag:
            return _read(bag, cfg, src)
    except InputError:
        raise
    except Exception as err:  # rosbags/mcap raise many types for damaged files
        raise InputError(src, f"cannot read bag ({type(err).__name__}: {err})") from None


def _read(bag: _Source, cfg: IngestConfig, src: str) -> BagStreams:
    topics = bag.topics
    w_topic = _pick_topic(
        topics, cfg.wrench_topic, WRENCH_TYPES, "wrench", "--wrench-topic", src, required=True
    )
    assert w_topic is not None
    stamped = topics[w_topic] == WRENCH_STAMPED
    use_header = stamped and cfg.time_source == "header"
    if cfg.time_source == "header" and not stamped:
        log.info("%s: %s has no header; using receive time", src, w_topic)
    t, vals = [], []
    for recv_ns, msg in bag.messages(w_topic):
        w = msg.wrench if stamped else msg
        t.append(_stamp_ns(msg.header) if use_header else recv_ns)
        vals.append((w.force.x, w.force.y, w.force.z, w.torque.x, w.torque.y, w.torque.z))
    if not t:
        raise InputError(src, f"topic {w_topic} has no messages")
    origin = int(t[0])
    wrench = Stream(
        _relative_s(t, origin),
        np.array(vals, dtype=np.float64),
        w_topic,
        "header" if use_header else "receive",
    )
    joints = None
    j_topic = _pick_topic(
        topics, cfg.joint_topic, (JOINT_STATE,), "joint state", "--joint-topic", src, required=False
    )
    if j_topic is not None:
        joints = _read_joints(bag, j_topic, cfg.time_source == "header", src, origin)
    release = None
    if cfg.release_topic is not None:
        r_topic = _pick_topic(
            topics,
            cfg.release_topic,
            RELEASE_TYPES,
            "release",
            "--release-topic",
            src,
            required=True,
        )
        assert r_topic is not None
        stamps, opened = [], []
        for recv_ns, msg in bag.messages(r_topic):
            stamps.append(recv_ns)
            opened.append(True if topics[r_topic] == EMPTY else bool(msg.data))
        openings = release_openings(stamps, opened, cfg.release_min_gap_s)
        release = _relative_s(openings, origin)  # empty: never opened (an error for handovers)
    return BagStreams(wrench, joints, release, origin)


def _read_joints(bag: _Source, topic: str, header: bool, src: str, origin_ns: int) -> Stream | None:
    t, vals = [], []
    order: list[int] | None = None
    for recv_ns, msg in bag.messages(topic):
        vel = np.asarray(msg.velocity, dtype=np.float64)
        if vel.size == 0:
            continue
        if order is None:
            order = _joint_order(list(msg.name), vel.size, topic, src)
        t.append(_stamp_ns(msg.header) if header else recv_ns)
        vals.append(vel[order])
    if not t:
        log.info("%s: %s carries no velocities; no joint columns", src, topic)
        return None
    return Stream(
        _relative_s(t, origin_ns), np.array(vals), topic, "header" if header else "receive"
    )


def _joint_order(names: list[str], n: int, topic: str, src: str) -> list[int]:
    """Indices that put the message's joints in UR order (names may carry a prefix)."""
    if len(names) == n:
        idx = []
        for ur in UR_JOINT_NAMES:
            hits = [i for i, name in enumerate(names) if name.endswith(ur)]
            if len(hits) != 1:
                break
            idx.append(hits[0])
        else:
            return idx
    if n == 6:
        return list(range(6))
    raise InputError(src, f"{topic}: {n} joint velocities, expected the 6 of a UR arm")


def release_openings(stamps_ns: list[int], opened: list[bool], min_gap_s: float) -> list[int]:
    """Stamps of the messages that report a new gripper opening.

    A message saying "open" (`Bool` true, or any `Empty`) is a new opening when the
    previous message said "closed", when it is the first, or when the topic was quiet
    for at least `min_gap_s` before it: a state topic republishes `true` while the
    gripper stays open (faster than the gap), an event topic publishes one message per
    opening (one handover apart, longer than the gap).
    """
    gap_ns = min_gap_s * 1e9
    out: list[int] = []
    for k, (t, now) in enumerate(zip(stamps_ns, opened, strict=True)):
        if now and (k == 0 or not opened[k - 1] or t - stamps_ns[k - 1] >= gap_ns):
            out.append(t)
    return out
