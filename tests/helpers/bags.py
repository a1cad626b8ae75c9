"""Writers of small ROS 1 / ROS 2 / MCAP bags for the ingest tests (rosbags' writers)."""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_typestore

TS = get_typestore(Stores.ROS2_HUMBLE)
Time = TS.types["builtin_interfaces/msg/Time"]
Header = TS.types["std_msgs/msg/Header"]
Vector3 = TS.types["geometry_msgs/msg/Vector3"]
Wrench = TS.types["geometry_msgs/msg/Wrench"]
WrenchStamped = TS.types["geometry_msgs/msg/WrenchStamped"]
JointState = TS.types["sensor_msgs/msg/JointState"]
Bool = TS.types["std_msgs/msg/Bool"]
Empty = TS.types["std_msgs/msg/Empty"]
UR_NAMES = [
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
]


def _time(t_ns: int) -> Time:
    return Time(sec=int(t_ns // 1_000_000_000), nanosec=int(t_ns % 1_000_000_000))


@dataclass
class Handover:
    wrench: np.ndarray  # (n, 6)
    joints: np.ndarray | None = None


@dataclass
class BagSpec:
    handovers: list[Handover]
    rate_hz: float = 500.0
    t0_ns: int = 1_700_000_000 * 1_000_000_000
    pause_s: float = 1.0  # between handovers
    header_jitter_s: float = 0.0  # uniform ±
    receive_jitter_s: float = 0.0  # receive = header + latency in [0, jitter]
    duplicate_every: int = 0  # republish every k-th message with the same stamp
    release: bool = True
    # state: true at the opening, false 100 ms later; state-repeated: true every 100 ms
    # for 1 s, then false; event: one true per opening; empty: one std_msgs/Empty;
    # closed: false only (the gripper never opens).
    release_style: str = "state"
    stamped: bool = True
    wrench_topic: str = "/ft_sensor/wrench"
    joint_topic: str = "/joint_states"
    release_topic: str = "/gripper/release"
    joint_names: list[str] | None = None
    seed: int = 0


def messages(spec: BagSpec) -> list[tuple[int, str, str, object]]:
    """(receive ns, topic, msgtype, message) for every message, sorted by receive time."""
    rng = np.random.default_rng(spec.seed)
    out = []
    t_start = spec.t0_ns
    period_ns = int(round(1e9 / spec.rate_hz))
    for h in spec.handovers:
        n = len(h.wrench)
        # Integer nanoseconds: epoch seconds in float64 are only good to ~0.2 µs.
        t_nom = t_start + np.arange(n, dtype=np.int64) * period_ns
        jit = rng.uniform(-spec.header_jitter_s, spec.header_jitter_s, n) * 1e9
        t_hdr = t_nom + np.round(jit).astype(np.int64)
        # One publisher's messages arrive in order (ROS transport), late by a jittered
        # latency: receive stamps are monotone per topic.
        lat = np.round(rng.uniform(0, spec.receive_jitter_s, n) * 1e9).astype(np.int64)
        t_rcv = np.maximum.accumulate(t_hdr + lat + 100_000)
        for i in range(n):
            f = h.wrench[i]
            w = Wrench(
                force=Vector3(x=float(f[0]), y=float(f[1]), z=float(f[2])),
                torque=Vector3(x=float(f[3]), y=float(f[4]), z=float(f[5])),
            )
            if spec.stamped:
                msg, ty = (
                    WrenchStamped(
                        header=Header(stamp=_time(int(t_hdr[i])), frame_id="tool0"), wrench=w
                    ),
                    "geometry_msgs/msg/WrenchStamped",
                )
            else:
                msg, ty = w, "geometry_msgs/msg/Wrench"
            rcv = int(t_rcv[i])
            out.append((rcv, spec.wrench_topic, ty, msg))
            if spec.duplicate_every and i % spec.duplicate_every == 0:
                out.append((rcv, spec.wrench_topic, ty, msg))
            if h.joints is not None:
                names = spec.joint_names or UR_NAMES
                order = [UR_NAMES.index(nm.split("/")[-1]) for nm in names]
                js = JointState(
                    header=Header(stamp=_time(int(t_hdr[i])), frame_id=""),
                    name=list(names),
                    position=np.zeros(6),
                    velocity=np.asarray(h.joints[i][order], dtype=np.float64),
                    effort=np.zeros(6),
                )
                out.append((rcv + 500, spec.joint_topic, "sensor_msgs/msg/JointState", js))
        t_end = int(t_rcv[-1]) + 500_000
        if spec.release:
            out += _release(spec, t_end)
        t_start = int(t_nom[-1]) + int(spec.pause_s * 1e9)
    out.sort(key=lambda m: m[0])
    return out


def _release(spec: BagSpec, t_ns: int) -> list[tuple[int, str, str, object]]:
    topic, b = spec.release_topic, "std_msgs/msg/Bool"
    if spec.release_style == "empty":
        return [(t_ns, topic, "std_msgs/msg/Empty", Empty())]
    if spec.release_style == "closed":
        return [(t_ns, topic, b, Bool(data=False))]
    if spec.release_style == "event":
        return [(t_ns, topic, b, Bool(data=True))]
    if spec.release_style == "state-repeated":
        opens = [(t_ns + k * 100_000_000, topic, b, Bool(data=True)) for k in range(10)]
        return [*opens, (t_ns + 1_000_000_000, topic, b, Bool(data=False))]
    assert spec.release_style == "state", spec.release_style
    return [(t_ns, topic, b, Bool(data=True)), (t_ns + 100_000_000, topic, b, Bool(data=False))]


def write_ros1(path: Path, msgs: list[tuple[int, str, str, object]]) -> Path:
    """A ROS 1 bag of `messages`' tuples (as they are, e.g. edited by a test)."""
    with Writer1(path) as w:
        conns = {}
        for stamp, topic, ty, msg in msgs:
            if topic not in conns:
                conns[topic] = w.add_connection(topic, ty, typestore=TS)
            w.write(conns[topic], stamp, TS.serialize_ros1(msg, ty))
    return path


def write_bag(path: Path, spec: BagSpec, storage: str) -> Path:
    """storage: 'ros1', 'sqlite3', 'mcap' (ROS 2 folder) or 'bare-mcap' (one .mcap file)."""
    msgs = messages(spec)
    if storage == "ros1":
        return write_ros1(path.with_suffix(".bag"), msgs)
    plugin = StoragePlugin.SQLITE3 if storage == "sqlite3" else StoragePlugin.MCAP
    folder = path if storage != "bare-mcap" else path.parent / (path.name + "_bag")
    with Writer2(folder, version=9, storage_plugin=plugin) as w:
        conns = {}
        for stamp, topic, ty, msg in msgs:
            if topic not in conns:
                conns[topic] = w.add_connection(topic, ty, typestore=TS)
            w.write(conns[topic], stamp, TS.serialize_cdr(msg, ty))
    if storage == "bare-mcap":
        mcap = next(folder.glob("*.mcap"))
        target = path.with_suffix(".mcap")
        shutil.move(mcap, target)
        shutil.rmtree(folder)
        return target
    return folder
