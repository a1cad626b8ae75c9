"""The hot ROS 2 messages straight from and to their XCDR1 little-endian bytes.

The `decode_*` functions read them with `struct`, for subscribers at 500 Hz, and give
what `Cls.deserialize` of `handover_live.msgs` gives; the `encode_*` functions write the
bytes `Cls.serialize` writes (`handover_core.mcap_log.CdrBuffer`), at a fraction of the
cost. tests/handover_live/test_msgs.py holds both to cyclonedds and to rosbags.
"""

import struct
from collections.abc import Iterable
from typing import TYPE_CHECKING

from handover_core.units import NS_PER_S
from handover_live.msgs import (
    DiagnosticStatus,
    Float64MultiArray,
    JointState,
    JointTrajectory,
    PoseArray,
    PoseStamped,
    WrenchStamped,
    duration_ns,
    stamp_to_ns,
    wrench_values,
)

if TYPE_CHECKING:
    from handover_core.mcap_log import CdrBuffer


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
    return wrench_values(msg), stamp_to_ns(msg.header.stamp)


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
            stamp_to_ns(msg.header.stamp),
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
        ns, frame_id = stamp_to_ns(msg.header.stamp), msg.header.frame_id
        return ns, frame_id, (p.x, p.y, p.z), (q.x, q.y, q.z, q.w)
    ns, frame_id, o = _header(raw)
    x, y, z, qx, qy, qz, qw = _POSE.unpack_from(raw, 4 + ((o + 3) & ~7))
    return ns, frame_id, (x, y, z), (qx, qy, qz, qw)


def decode_pose_array(raw: bytes) -> tuple[int, str, list[tuple[float, float, float]]]:
    """Header stamp in ns, frame_id, and the position (x, y, z) of every pose."""
    if raw[:2] != CDR_LE:
        msg = PoseArray.deserialize(raw)
        return (
            stamp_to_ns(msg.header.stamp),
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
            stamp_to_ns(msg.header.stamp),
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


def decode_diagnostic_status(raw: bytes) -> tuple[int, str, str, str, list[tuple[str, str]]]:
    """Level, name, message, hardware_id and the key-values (as `state_fields` gives
    them): the node's state, which a cell reads at up to 500 Hz."""
    if raw[:2] != CDR_LE:
        msg = DiagnosticStatus.deserialize(raw)
        values = [(kv.key, kv.value) for kv in msg.values]
        return msg.level, msg.name, msg.message, msg.hardware_id, values
    level = raw[4]
    name, o = _string(raw, 5)
    message, o = _string(raw, o)
    hardware_id, o = _string(raw, o)
    o = (o + 3) & ~3
    (count,) = _U32.unpack_from(raw, o)
    o += 4
    pairs = []
    for _ in range(count):
        key, o = _string(raw, o)
        value, o = _string(raw, o)
        pairs.append((key, value))
    return level, name, message, hardware_id, pairs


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
