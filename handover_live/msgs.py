"""ROS 2 messages as DDS types: the names and field order of the ROS 2 interfaces.

A ROS 2 message `pkg/msg/Name` travels over DDS as the type `pkg::msg::dds_::Name_`
(the rosidl DDS mapping used by every RMW), serialized as XCDR1 little endian with a
4-byte encapsulation header. Field order and types follow the message definitions of
ROS 2 (builtin_interfaces/msg/Time, std_msgs/msg/{Header,Bool,Empty,Float64},
geometry_msgs/msg/{Vector3,Wrench,WrenchStamped}); rosbags' `serialize_cdr` is the
reference the tests compare the bytes with. An empty ROS 2 message carries one
`uint8 structure_needs_at_least_one_member`, because IDL has no empty structs.
"""

# No `from __future__ import annotations`: cyclonedds reads the field types at run time.
import struct
from dataclasses import dataclass

import numpy as np
from cyclonedds.idl import IdlStruct
from cyclonedds.idl import types as t

NS_PER_S = 1_000_000_000


@dataclass
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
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


MESSAGES: dict[str, type[IdlStruct]] = {
    "builtin_interfaces/msg/Time": Time,
    "std_msgs/msg/Header": Header,
    "std_msgs/msg/Bool": Bool,
    "std_msgs/msg/Empty": Empty,
    "std_msgs/msg/Float64": Float64,
    "geometry_msgs/msg/Vector3": Vector3,
    "geometry_msgs/msg/Wrench": Wrench,
    "geometry_msgs/msg/WrenchStamped": WrenchStamped,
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

    Same result as `WrenchStamped.deserialize` (tests/live/test_msgs.py) at ~1/50 of its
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
