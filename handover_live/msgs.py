"""ROS 2 messages as DDS types: the names and field order of the ROS 2 interfaces.

A ROS 2 message `pkg/msg/Name` travels over DDS as the type `pkg::msg::dds_::Name_`
(the rosidl DDS mapping used by every RMW), serialized as XCDR1 little endian with a
4-byte encapsulation header. Field order and types follow the message definitions of
ROS 2 (builtin_interfaces/msg/{Time,Duration},
std_msgs/msg/{Header,Bool,Empty,Float64,String,MultiArrayDimension,MultiArrayLayout,
Float64MultiArray}, geometry_msgs/msg/{Vector3,Wrench,WrenchStamped,Point,Quaternion,Pose,
PoseStamped,PoseArray}, sensor_msgs/msg/JointState,
trajectory_msgs/msg/{JointTrajectoryPoint,JointTrajectory}, rosgraph_msgs/msg/Clock,
diagnostic_msgs/msg/{KeyValue,DiagnosticStatus}); rosbags' `serialize_cdr` is the
reference the tests compare the bytes with. An empty ROS 2 message carries one
`uint8 structure_needs_at_least_one_member`, because IDL has no empty structs. Unbounded
arrays (`T[]`) are `sequence[T]`; ROS 2's `byte` is IDL `octet`, cyclonedds' `byte`.

The `decode_*` functions read the hot messages straight from their XCDR1 little-endian
bytes with `struct`, for subscribers at 500 Hz; they give what `Cls.deserialize` gives.
"""

# No `from __future__ import annotations`: cyclonedds reads the field types at run time.
import struct
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from cyclonedds.idl import IdlStruct
from cyclonedds.idl import types as t

from handover_core.units import NS_PER_S

if TYPE_CHECKING:
    from handover_core.mcap_log import CdrBuffer


@dataclass
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: t.int32 = 0
    nanosec: t.uint32 = 0


@dataclass
class Duration(IdlStruct, typename="builtin_interfaces::msg::dds_::Duration_"):
    sec: t.int32 = 0
    nanosec: t.uint32 = 0


@dataclass
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time
    frame_id: str = ""


@dataclass
class Bool(IdlStruct, typename="std_msgs::msg::dds_::Bool_"):
    data: bool = False


@dataclass
class Empty(IdlStruct, typename="std_msgs::msg::dds_::Empty_"):
    structure_needs_at_least_one_member: t.uint8 = 0


@dataclass
class Float64(IdlStruct, typename="std_msgs::msg::dds_::Float64_"):
    data: t.float64 = 0.0


@dataclass
class Vector3(IdlStruct, typename="geometry_msgs::msg::dds_::Vector3_"):
    x: t.float64 = 0.0
    y: t.float64 = 0.0
    z: t.float64 = 0.0


@dataclass
class Wrench(IdlStruct, typename="geometry_msgs::msg::dds_::Wrench_"):
    force: Vector3
    torque: Vector3


@dataclass
class WrenchStamped(IdlStruct, typename="geometry_msgs::msg::dds_::WrenchStamped_"):
    header: Header
    wrench: Wrench


@dataclass
class String(IdlStruct, typename="std_msgs::msg::dds_::String_"):
    data: str = ""


@dataclass
class MultiArrayDimension(IdlStruct, typename="std_msgs::msg::dds_::MultiArrayDimension_"):
    label: str = ""
    size: t.uint32 = 0
    stride: t.uint32 = 0


@dataclass
class MultiArrayLayout(IdlStruct, typename="std_msgs::msg::dds_::MultiArrayLayout_"):
    dim: t.sequence[MultiArrayDimension] = field(default_factory=list)
    data_offset: t.uint32 = 0


@dataclass
class Float64MultiArray(IdlStruct, typename="std_msgs::msg::dds_::Float64MultiArray_"):
    layout: MultiArrayLayout
    data: t.sequence[t.float64] = field(default_factory=list)


@dataclass
class JointState(IdlStruct, typename="sensor_msgs::msg::dds_::JointState_"):
    header: Header
    name: t.sequence[str] = field(default_factory=list)
    position: t.sequence[t.float64] = field(default_factory=list)
    velocity: t.sequence[t.float64] = field(default_factory=list)
    effort: t.sequence[t.float64] = field(default_factory=list)


@dataclass
class Point(IdlStruct, typename="geometry_msgs::msg::dds_::Point_"):
    x: t.float64 = 0.0
    y: t.float64 = 0.0
    z: t.float64 = 0.0


@dataclass
class Quaternion(IdlStruct, typename="geometry_msgs::msg::dds_::Quaternion_"):
    x: t.float64 = 0.0
    y: t.float64 = 0.0
    z: t.float64 = 0.0
    w: t.float64 = 1.0


@dataclass
class Pose(IdlStruct, typename="geometry_msgs::msg::dds_::Pose_"):
    position: Point
    orientation: Quaternion


@dataclass
class PoseStamped(IdlStruct, typename="geometry_msgs::msg::dds_::PoseStamped_"):
    header: Header
    pose: Pose


@dataclass
class PoseArray(IdlStruct, typename="geometry_msgs::msg::dds_::PoseArray_"):
    header: Header
    poses: t.sequence[Pose] = field(default_factory=list)


@dataclass
class JointTrajectoryPoint(IdlStruct, typename="trajectory_msgs::msg::dds_::JointTrajectoryPoint_"):
    positions: t.sequence[t.float64] = field(default_factory=list)
    velocities: t.sequence[t.float64] = field(default_factory=list)
    accelerations: t.sequence[t.float64] = field(default_factory=list)
    effort: t.sequence[t.float64] = field(default_factory=list)
    time_from_start: Duration = field(default_factory=Duration)


@dataclass
class JointTrajectory(IdlStruct, typename="trajectory_msgs::msg::dds_::JointTrajectory_"):
    header: Header
    joint_names: t.sequence[str] = field(default_factory=list)
    points: t.sequence[JointTrajectoryPoint] = field(default_factory=list)


@dataclass
class Clock(IdlStruct, typename="rosgraph_msgs::msg::dds_::Clock_"):
    clock: Time


@dataclass
class KeyValue(IdlStruct, typename="diagnostic_msgs::msg::dds_::KeyValue_"):
    key: str = ""
    value: str = ""


# diagnostic_msgs/msg/DiagnosticStatus's constants for `level` (byte).
OK = 0
WARN = 1
ERROR = 2
STALE = 3


@dataclass
class DiagnosticStatus(IdlStruct, typename="diagnostic_msgs::msg::dds_::DiagnosticStatus_"):
    level: t.byte = OK
    name: str = ""
    message: str = ""
    hardware_id: str = ""
    values: t.sequence[KeyValue] = field(default_factory=list)


MESSAGES: dict[str, type[IdlStruct]] = {
    "builtin_interfaces/msg/Time": Time,
    "builtin_interfaces/msg/Duration": Duration,
    "std_msgs/msg/Header": Header,
    "std_msgs/msg/Bool": Bool,
    "std_msgs/msg/Empty": Empty,
    "std_msgs/msg/Float64": Float64,
    "std_msgs/msg/String": String,
    "std_msgs/msg/MultiArrayDimension": MultiArrayDimension,
    "std_msgs/msg/MultiArrayLayout": MultiArrayLayout,
    "std_msgs/msg/Float64MultiArray": Float64MultiArray,
    "geometry_msgs/msg/Vector3": Vector3,
    "geometry_msgs/msg/Wrench": Wrench,
    "geometry_msgs/msg/WrenchStamped": WrenchStamped,
    "geometry_msgs/msg/Point": Point,
    "geometry_msgs/msg/Quaternion": Quaternion,
    "geometry_msgs/msg/Pose": Pose,
    "geometry_msgs/msg/PoseStamped": PoseStamped,
    "geometry_msgs/msg/PoseArray": PoseArray,
    "sensor_msgs/msg/JointState": JointState,
    "trajectory_msgs/msg/JointTrajectoryPoint": JointTrajectoryPoint,
    "trajectory_msgs/msg/JointTrajectory": JointTrajectory,
    "rosgraph_msgs/msg/Clock": Clock,
    "diagnostic_msgs/msg/KeyValue": KeyValue,
    "diagnostic_msgs/msg/DiagnosticStatus": DiagnosticStatus,
}


def dds_type_name(ros_name: str) -> str:
    """`pkg/msg/Name` → `pkg::msg::dds_::Name_` (the RMW's DDS type name)."""
    pkg, kind, name = ros_name.split("/")
    return f"{pkg}::{kind}::dds_::{name}_"


def ros_type_name(dds_name: str) -> str:
    """`pkg::msg::dds_::Name_` → `pkg/msg/Name`; other names are returned as they are."""
    parts = dds_name.split("::")
    if len(parts) == 4 and parts[2] == "dds_" and parts[3].endswith("_"):
        return f"{parts[0]}/{parts[1]}/{parts[3][:-1]}"
    return dds_name


def ros_name_of(cls: type[IdlStruct]) -> str:
    for name, c in MESSAGES.items():
        if c is cls:
            return name
    raise KeyError(cls)


def stamp_of(ns: int) -> Time:
    sec, nanosec = divmod(int(ns), NS_PER_S)
    return Time(sec=sec, nanosec=nanosec)


def stamp_ns(stamp: Time) -> int:
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


def wrench_stamped(values: np.ndarray, ns: int, frame_id: str = "") -> WrenchStamped:
    """A reading fx, fy, fz [N], tx, ty, tz [N·m] stamped at `ns` (ns since the epoch)."""
    fx, fy, fz, tx, ty, tz = (float(v) for v in values)
    return WrenchStamped(
        header=Header(stamp=stamp_of(ns), frame_id=frame_id),
        wrench=Wrench(force=Vector3(fx, fy, fz), torque=Vector3(tx, ty, tz)),
    )


def wrench_values(msg: WrenchStamped) -> tuple[float, float, float, float, float, float]:
    f, tq = msg.wrench.force, msg.wrench.torque
    return (f.x, f.y, f.z, tq.x, tq.y, tq.z)


# XCDR1 little endian, after the 4-byte encapsulation header (offsets count from there):
# stamp (int32 sec, uint32 nanosec), frame_id (uint32 length with the NUL, bytes), then
# six float64 aligned to 8.
_STAMP = struct.Struct("<iiI")  # the header's CDR_LE id (0x00 0x01, options) read as one int
_DOUBLES = struct.Struct("<6d")
CDR_LE = b"\x00\x01"


def decode_wrench_stamped(raw: bytes) -> tuple[tuple[float, ...], int]:
    """(fx, fy, fz, tx, ty, tz), header stamp in ns, straight from the serialized bytes.

    Same result as `WrenchStamped.deserialize` (tests/handover_live/test_msgs.py) at ~1/50 of its
    cost, which a 500 Hz subscriber pays for every reading.
    """
    if raw[:2] != CDR_LE:
        return _slow(raw)
    _, sec, nanosec = _STAMP.unpack_from(raw, 0)
    (n,) = struct.unpack_from("<I", raw, 12)
    end = 16 + n - 4  # data offset of the first byte after the string
    start = 4 + ((end + 7) & ~7)  # the doubles, aligned to 8 within the data
    return _DOUBLES.unpack_from(raw, start), sec * NS_PER_S + nanosec


def _slow(raw: bytes) -> tuple[tuple[float, ...], int]:
    msg = WrenchStamped.deserialize(raw)
    return wrench_values(msg), stamp_ns(msg.header.stamp)


def duration_of(ns: int) -> Duration:
    sec, nanosec = divmod(int(ns), NS_PER_S)
    return Duration(sec=sec, nanosec=nanosec)


def duration_ns(d: Duration) -> int:
    return int(d.sec) * NS_PER_S + int(d.nanosec)


def clock(ns: int) -> Clock:
    """The /clock message for the time `ns` (ns since the epoch)."""
    return Clock(clock=stamp_of(ns))


def joint_state(
    names: Iterable[str],
    positions: Iterable[float],
    velocities: Iterable[float],
    ns: int,
    frame_id: str = "",
) -> JointState:
    """Joint positions [rad or m] and velocities stamped at `ns`; no efforts."""
    return JointState(
        header=Header(stamp=stamp_of(ns), frame_id=frame_id),
        name=list(names),
        position=[float(v) for v in positions],
        velocity=[float(v) for v in velocities],
    )


def pose_stamped(
    xyz: Iterable[float],
    ns: int,
    frame_id: str,
    quat: Iterable[float] = (0.0, 0.0, 0.0, 1.0),
) -> PoseStamped:
    """The pose at `xyz` [m] with the orientation `quat` (x, y, z, w) in `frame_id`."""
    x, y, z = (float(v) for v in xyz)
    qx, qy, qz, qw = (float(v) for v in quat)
    return PoseStamped(
        header=Header(stamp=stamp_of(ns), frame_id=frame_id),
        pose=Pose(position=Point(x, y, z), orientation=Quaternion(qx, qy, qz, qw)),
    )


def pose_array(points: Iterable[Iterable[float]], ns: int, frame_id: str) -> PoseArray:
    """One pose per point (x, y, z) [m], each with the identity orientation."""
    poses = []
    for p in points:
        x, y, z = (float(v) for v in p)
        poses.append(Pose(position=Point(x, y, z), orientation=Quaternion()))
    return PoseArray(header=Header(stamp=stamp_of(ns), frame_id=frame_id), poses=poses)


def float64_multi_array(values: Iterable[float]) -> Float64MultiArray:
    """The values as a flat array with an empty layout (no dimensions, offset 0)."""
    return Float64MultiArray(layout=MultiArrayLayout(), data=[float(v) for v in values])


def joint_trajectory(
    names: Iterable[str],
    points: Iterable[tuple[Iterable[float], Iterable[float], int]],
    ns: int,
    frame_id: str = "",
) -> JointTrajectory:
    """Points (positions, velocities, time_from_start in ns) for the joints `names`."""
    return JointTrajectory(
        header=Header(stamp=stamp_of(ns), frame_id=frame_id),
        joint_names=list(names),
        points=[
            JointTrajectoryPoint(
                positions=[float(v) for v in positions],
                velocities=[float(v) for v in velocities],
                time_from_start=duration_of(t_ns),
            )
            for positions, velocities, t_ns in points
        ],
    )


# The decoders below walk XCDR1 little endian the way `decode_wrench_stamped` does, with
# absolute offsets into `raw`: data starts at 4 (after the encapsulation header), and an
# item of size n is aligned to n within the data. As 4 divides 4, a 4-byte alignment is the
# same on absolute offsets; an 8-byte one is `4 + ((o + 3) & ~7)`. A sequence is a uint32
# count (aligned to 4) and its items; an empty one of doubles has no padding.
_U32 = struct.Struct("<I")
_TIME = struct.Struct("<iI")


def _string(raw: bytes, o: int) -> tuple[str, int]:
    o = (o + 3) & ~3
    (n,) = _U32.unpack_from(raw, o)  # with the NUL
    o += 4
    return raw[o : o + n - 1].decode(), o + n


def _strings(raw: bytes, o: int) -> tuple[list[str], int]:
    o = (o + 3) & ~3
    (count,) = _U32.unpack_from(raw, o)
    o += 4
    out = []
    for _ in range(count):
        s, o = _string(raw, o)
        out.append(s)
    return out, o


def _doubles(raw: bytes, o: int) -> tuple[tuple[float, ...], int]:
    o = (o + 3) & ~3
    (count,) = _U32.unpack_from(raw, o)
    o += 4
    if not count:
        return (), o
    o = 4 + ((o + 3) & ~7)
    return struct.unpack_from(f"<{count}d", raw, o), o + 8 * count


def _header(raw: bytes) -> tuple[int, str, int]:
    """Stamp in ns, frame_id, and the offset after a leading std_msgs/Header."""
    sec, nanosec = _TIME.unpack_from(raw, 4)
    frame_id, o = _string(raw, 12)
    return sec * NS_PER_S + nanosec, frame_id, o


def decode_joint_state(raw: bytes) -> tuple[int, list[str], tuple[float, ...], tuple[float, ...]]:
    """Header stamp in ns, names, positions, velocities (efforts are not read)."""
    if raw[:2] != CDR_LE:
        msg = JointState.deserialize(raw)
        return (
            stamp_ns(msg.header.stamp),
            list(msg.name),
            tuple(msg.position),
            tuple(msg.velocity),
        )
    ns, _, o = _header(raw)
    names, o = _strings(raw, o)
    positions, o = _doubles(raw, o)
    velocities, _ = _doubles(raw, o)
    return ns, names, positions, velocities


_POSE = struct.Struct("<7d")


def decode_pose_stamped(
    raw: bytes,
) -> tuple[int, str, tuple[float, float, float], tuple[float, float, float, float]]:
    """Header stamp in ns, frame_id, position (x, y, z), orientation (x, y, z, w)."""
    if raw[:2] != CDR_LE:
        msg = PoseStamped.deserialize(raw)
        p, q = msg.pose.position, msg.pose.orientation
        ns, frame_id = stamp_ns(msg.header.stamp), msg.header.frame_id
        return ns, frame_id, (p.x, p.y, p.z), (q.x, q.y, q.z, q.w)
    ns, frame_id, o = _header(raw)
    x, y, z, qx, qy, qz, qw = _POSE.unpack_from(raw, 4 + ((o + 3) & ~7))
    return ns, frame_id, (x, y, z), (qx, qy, qz, qw)


def decode_pose_array(raw: bytes) -> tuple[int, str, list[tuple[float, float, float]]]:
    """Header stamp in ns, frame_id, and the position (x, y, z) of every pose."""
    if raw[:2] != CDR_LE:
        msg = PoseArray.deserialize(raw)
        return (
            stamp_ns(msg.header.stamp),
            msg.header.frame_id,
            [(p.position.x, p.position.y, p.position.z) for p in msg.poses],
        )
    ns, frame_id, o = _header(raw)
    o = (o + 3) & ~3
    (count,) = _U32.unpack_from(raw, o)
    if not count:
        return ns, frame_id, []
    o += 4
    v = struct.unpack_from(f"<{7 * count}d", raw, 4 + ((o + 3) & ~7))  # 7 doubles a pose
    return ns, frame_id, [v[i : i + 3] for i in range(0, 7 * count, 7)]


def decode_float64_multi_array(raw: bytes) -> tuple[float, ...]:
    """The data; the layout is stepped over."""
    if raw[:2] != CDR_LE:
        return tuple(Float64MultiArray.deserialize(raw).data)
    (count,) = _U32.unpack_from(raw, 4)  # layout.dim
    o = 8
    for _ in range(count):
        _, o = _string(raw, o)  # label
        o = ((o + 3) & ~3) + 8  # size, stride
    o = ((o + 3) & ~3) + 4  # data_offset
    return _doubles(raw, o)[0]


def decode_joint_trajectory(
    raw: bytes,
) -> tuple[int, list[str], list[tuple[tuple[float, ...], tuple[float, ...], int]]]:
    """Header stamp in ns, joint names, and per point (positions, velocities,
    time_from_start in ns); accelerations and efforts are not read."""
    if raw[:2] != CDR_LE:
        msg = JointTrajectory.deserialize(raw)
        return (
            stamp_ns(msg.header.stamp),
            list(msg.joint_names),
            [
                (tuple(p.positions), tuple(p.velocities), duration_ns(p.time_from_start))
                for p in msg.points
            ],
        )
    ns, _, o = _header(raw)
    names, o = _strings(raw, o)
    o = (o + 3) & ~3
    (count,) = _U32.unpack_from(raw, o)
    o += 4
    points = []
    for _ in range(count):
        positions, o = _doubles(raw, o)
        velocities, o = _doubles(raw, o)
        _, o = _doubles(raw, o)  # accelerations
        _, o = _doubles(raw, o)  # effort
        o = (o + 3) & ~3
        sec, nanosec = _TIME.unpack_from(raw, o)
        o += 8
        points.append((positions, velocities, sec * NS_PER_S + nanosec))
    return ns, names, points


# ---- encoders for the 500 Hz paths ---------------------------------------------------
# `IdlStruct.serialize` costs ~50-150 us a message in pure Python; a node that publishes
# a command, a state and the cell's five streams every 2 ms packs the bytes itself
# (`handover_core.mcap_log.CdrBuffer`, XCDR1 little endian), written by
# `handover_live.dds.write_raw`. Each equals its type's `serialize()` (tests/handover_live/
# test_msgs.py).


def _buffer() -> "CdrBuffer":
    from handover_core.mcap_log import CdrBuffer

    return CdrBuffer()


def _stamp_header(b: "CdrBuffer", ns: int, frame_id: str) -> None:
    sec, nanosec = divmod(int(ns), NS_PER_S)
    b.header(sec, nanosec, frame_id)


def _string_seq(b: "CdrBuffer", names: Iterable[str]) -> None:
    names = list(names)
    b.u32(len(names))
    for n in names:
        b.string(n)


def encode_joint_state(
    names: Iterable[str],
    positions: Iterable[float],
    velocities: Iterable[float],
    ns: int,
    frame_id: str = "",
) -> bytes:
    b = _buffer()
    _stamp_header(b, ns, frame_id)
    _string_seq(b, names)
    b.double_seq([float(x) for x in positions])
    b.double_seq([float(x) for x in velocities])
    b.double_seq([])
    return b.bytes()


def encode_joint_trajectory(
    names: Iterable[str],
    points: Iterable[tuple[Iterable[float], Iterable[float], int]],
    ns: int,
    frame_id: str = "",
) -> bytes:
    b = _buffer()
    _stamp_header(b, ns, frame_id)
    _string_seq(b, names)
    points = list(points)
    b.u32(len(points))
    for pos, vel, t_ns in points:
        b.double_seq([float(x) for x in pos])
        b.double_seq([float(x) for x in vel])
        b.double_seq([])
        b.double_seq([])
        sec, nanosec = divmod(int(t_ns), NS_PER_S)
        b.i32(sec)
        b.u32(nanosec)
    return b.bytes()


def encode_float64_multi_array(values: Iterable[float]) -> bytes:
    b = _buffer()
    b.u32(0)  # layout.dim: empty
    b.u32(0)  # layout.data_offset
    b.double_seq([float(x) for x in values])
    return b.bytes()


def encode_wrench_stamped(values: Iterable[float], ns: int, frame_id: str = "") -> bytes:
    b = _buffer()
    _stamp_header(b, ns, frame_id)
    b.doubles([float(x) for x in values])
    return b.bytes()


def encode_pose_stamped(
    xyz: Iterable[float], ns: int, frame_id: str, quat: Iterable[float] = (0.0, 0.0, 0.0, 1.0)
) -> bytes:
    b = _buffer()
    _stamp_header(b, ns, frame_id)
    b.doubles([float(x) for x in xyz] + [float(x) for x in quat])
    return b.bytes()


def encode_pose_array(points: Iterable[Iterable[float]], ns: int, frame_id: str) -> bytes:
    b = _buffer()
    _stamp_header(b, ns, frame_id)
    points = [list(p) for p in points]
    b.u32(len(points))
    for p in points:
        b.doubles([float(x) for x in p] + [0.0, 0.0, 0.0, 1.0])
    return b.bytes()


def encode_diagnostic_status(
    level: int, name: str, message: str, hardware_id: str, values: Iterable[tuple[str, str]]
) -> bytes:
    b = _buffer()
    b.u8(level)
    b.string(name)
    b.string(message)
    b.string(hardware_id)
    values = list(values)
    b.u32(len(values))
    for k, v in values:
        b.string(k)
        b.string(v)
    return b.bytes()
