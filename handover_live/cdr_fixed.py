"""The 500 Hz messages whose layout a node knows ahead, packed and read with precompiled
structs (XCDR1 little endian).

A message's layout (where each number sits) depends only on its strings and the counts
of its sequences: for one list of joint names, one frame and one number of points it is
the same at every tick. The encoders write the message once with zeros (by the
`handover_live.cdr` encoders) and per call pack only the stamp and the numbers into a
copy, as `handover_core.mcap_log.EpisodeMcap` does; each gives the bytes of its
`handover_live.cdr` function. The decoders learn the layout from the first message
(through the `handover_live.cdr` decoder) and read the next ones at the learned offsets
while their fixed bytes (frame, names, counts) are the learned ones; any other message
goes through the `handover_live.cdr` decoder, with the same result.
tests/handover_live/test_cdr_fixed.py holds each to its `handover_live.cdr` function.

Measured per call (thread CPU time, `scripts/bench_wire_tick.py`): the trajectory
command 17.6 → 3.4 us to write, the joint state 8.8 → 1.2 us to write and 3.1 → 1.0 us
to read, the trajectory 7.0 → 2.2 us to read.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from dataclasses import dataclass
from operator import itemgetter
from typing import Any

from handover_core.units import NS_PER_S
from handover_live.cdr import (
    _TIME,
    _U32,
    CDR_LE,
    _buffer,
    _string_seq,
    _strings,
    decode_joint_state,
    decode_joint_trajectory,
)

_CLOCK = struct.Struct("<4siI")  # the encapsulation header, then the Time
ENCAPSULATION = b"\x00\x01\x00\x00"  # CDR_LE, no options
# std_msgs/Bool, as `Bool(v).serialize()` writes it.
BOOL_TRUE = ENCAPSULATION + b"\x01"
BOOL_FALSE = ENCAPSULATION + b"\x00"


def encode_clock(ns: int) -> bytes:
    """rosgraph_msgs/Clock at `ns`: the bytes of `clock(ns).serialize()`."""
    sec, nanosec = divmod(int(ns), NS_PER_S)
    return _CLOCK.pack(ENCAPSULATION, sec, nanosec)


class _Template:
    """A message's bytes with zeros where the numbers go."""

    def __init__(self, data: bytes) -> None:
        self._data = data

    def copy(self, ns: int) -> bytearray:
        """A copy with the header stamp `ns` (a std_msgs/Header first, at offset 4)."""
        m = bytearray(self._data)
        _TIME.pack_into(m, 4, *divmod(int(ns), NS_PER_S))
        return m


class JointStateEncoder:
    """`encode_joint_state` for one list of joint names and one frame; positions and
    velocities one per joint."""

    def __init__(self, names: Sequence[str], frame_id: str = "") -> None:
        n = len(names)
        b = _buffer()
        b.header(0, 0, frame_id)
        _string_seq(b, names)
        self._pos_at = b.double_seq([0.0] * n)
        self._vel_at = b.double_seq([0.0] * n)
        b.double_seq([])  # effort
        self._tpl = _Template(b.bytes())
        self._values = struct.Struct(f"<{n}d")

    def encode(self, positions: Sequence[float], velocities: Sequence[float], ns: int) -> bytes:
        m = self._tpl.copy(ns)
        self._values.pack_into(m, self._pos_at, *positions)
        self._values.pack_into(m, self._vel_at, *velocities)
        return bytes(m)


class SixDoublesEncoder:
    """A header and six float64 (geometry_msgs/WrenchStamped: force, torque), or seven
    (`pose`: geometry_msgs/PoseStamped, position and orientation x, y, z, w), in one frame:
    `encode_wrench_stamped` and `encode_pose_stamped`."""

    def __init__(self, frame_id: str, pose: bool = False) -> None:
        n = 7 if pose else 6
        b = _buffer()
        b.header(0, 0, frame_id)
        self._at = b.doubles([0.0] * n)
        self._tpl = _Template(b.bytes())
        self._values = struct.Struct(f"<{n}d")

    def encode(self, values: Sequence[float], ns: int) -> bytes:
        m = self._tpl.copy(ns)
        self._values.pack_into(m, self._at, *values)
        return bytes(m)


class PoseArrayEncoder:
    """`encode_pose_array` for `n` points (x, y, z) in one frame, each pose with the
    identity orientation."""

    def __init__(self, frame_id: str, n: int) -> None:
        self.n = n
        b = _buffer()
        b.header(0, 0, frame_id)
        b.u32(n)
        self._at = [b.doubles([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]) for _ in range(n)]
        self._tpl = _Template(b.bytes())
        self._xyz = struct.Struct("<3d")

    def encode(self, points: Sequence[Sequence[float]], ns: int) -> bytes:
        m = self._tpl.copy(ns)
        pack = self._xyz.pack_into
        for at, p in zip(self._at, points, strict=True):
            pack(m, at, *p)
        return bytes(m)


class Float64ArrayEncoder:
    """`encode_float64_multi_array` for `n` values (the layout empty)."""

    def __init__(self, n: int) -> None:
        b = _buffer()
        b.u32(0)  # layout.dim
        b.u32(0)  # layout.data_offset
        self._at = b.double_seq([0.0] * n)
        self._data = b.bytes()
        self._values = struct.Struct(f"<{n}d")

    def encode(self, values: Sequence[float]) -> bytes:
        m = bytearray(self._data)
        self._values.pack_into(m, self._at, *values)
        return bytes(m)


class JointTrajectoryEncoder:
    """`encode_joint_trajectory` for one list of joint names and `n_points` points, each
    with a position and a velocity per joint (no accelerations, no efforts)."""

    def __init__(self, names: Sequence[str], n_points: int, frame_id: str = "") -> None:
        n = len(names)
        b = _buffer()
        b.header(0, 0, frame_id)
        _string_seq(b, names)
        b.u32(n_points)
        self._at: list[tuple[int, int, int]] = []
        for _ in range(n_points):
            pos = b.double_seq([0.0] * n)
            vel = b.double_seq([0.0] * n)
            b.double_seq([])  # accelerations
            b.double_seq([])  # effort
            b.align(4)
            self._at.append((pos, vel, b.pos + 4))  # time_from_start (data from 4)
            b.i32(0)
            b.u32(0)
        self._tpl = _Template(b.bytes())
        self._values = struct.Struct(f"<{n}d")

    def encode(
        self, points: Sequence[tuple[Sequence[float], Sequence[float], int]], ns: int
    ) -> bytes:
        m = self._tpl.copy(ns)
        pack = self._values.pack_into
        for (pos_at, vel_at, t_at), (pos, vel, t_ns) in zip(self._at, points, strict=True):
            pack(m, pos_at, *pos)
            pack(m, vel_at, *vel)
            _TIME.pack_into(m, t_at, *divmod(int(t_ns), NS_PER_S))
        return bytes(m)


# ---- decoders ---------------------------------------------------------------------------
@dataclass(frozen=True)
class _JointStateLayout:
    key: bytes  # from the frame id's length (offset 12) through the positions' count
    names: list[str]
    pos_at: int
    pos: struct.Struct
    vel_count_at: int
    n_vel: int
    vel_at: int
    vel: struct.Struct


def _doubles_at(o: int, count: int) -> int:
    """The offset of `count` float64 after a count that ends at `o` (none: `o`)."""
    return 4 + ((o + 3) & ~7) if count else o


def _joint_state_layout(raw: bytes, names: list[str]) -> _JointStateLayout | None:
    """Where a little-endian JointState's numbers sit (the walk of `decode_joint_state`)."""
    if raw[:2] != CDR_LE:
        return None
    (n,) = _U32.unpack_from(raw, 12)
    _, o = _strings(raw, 16 + n)  # the names, after the frame id (its length counts the NUL)
    o = (o + 3) & ~3  # the positions' count
    (n_pos,) = _U32.unpack_from(raw, o)
    key = raw[12 : o + 4]
    pos_at = _doubles_at(o + 4, n_pos)
    vel_count_at = (pos_at + 8 * n_pos + 3) & ~3
    (n_vel,) = _U32.unpack_from(raw, vel_count_at)
    vel_at = _doubles_at(vel_count_at + 4, n_vel)
    return _JointStateLayout(
        key,
        list(names),
        pos_at,
        struct.Struct(f"<{n_pos}d"),
        vel_count_at,
        n_vel,
        vel_at,
        struct.Struct(f"<{n_vel}d"),
    )


class JointStateDecoder:
    """`decode_joint_state`, reading each message at the offsets learned from the last one
    that went through it, while its frame, names and counts are those."""

    def __init__(self) -> None:
        self._lay: _JointStateLayout | None = None

    def decode(self, raw: bytes) -> tuple[int, list[str], tuple[float, ...], tuple[float, ...]]:
        lay = self._lay
        if lay is not None and raw.startswith(CDR_LE) and raw.startswith(lay.key, 12):
            try:
                same = _U32.unpack_from(raw, lay.vel_count_at)[0] == lay.n_vel
                if same:
                    sec, nanosec = _TIME.unpack_from(raw, 4)
                    pos = lay.pos.unpack_from(raw, lay.pos_at)
                    vel = lay.vel.unpack_from(raw, lay.vel_at)
                    return sec * NS_PER_S + nanosec, list(lay.names), pos, vel
            except struct.error:  # shorter than the learned layout: not that message
                pass
        out = decode_joint_state(raw)
        self._lay = _joint_state_layout(raw, out[1])
        return out


@dataclass(frozen=True)
class _TrajectoryLayout:
    key: bytes  # from the frame id's length (offset 12) through the points' count
    names: list[str]
    body_at: int  # the first point's positions' count
    body: struct.Struct  # every point: counts, numbers, time from start
    counts: Any  # itemgetter of the counts in `body`'s tuple
    expected: tuple[int, ...]
    points: tuple[tuple[int, int, int, int, int], ...]  # pos, vel slices; the sec's index


def _trajectory_layout(raw: bytes, names: list[str]) -> _TrajectoryLayout | None:
    """Where a little-endian JointTrajectory's numbers sit (the walk of
    `decode_joint_trajectory`), as one struct from its first point on."""
    if raw[:2] != CDR_LE:
        return None
    (n,) = _U32.unpack_from(raw, 12)
    _, o = _strings(raw, 16 + n)  # the joint names, after the frame id
    o = (o + 3) & ~3
    (n_points,) = _U32.unpack_from(raw, o)
    key, o = raw[12 : o + 4], o + 4
    body_at, fmt = o, ["<"]
    idx, count_idx, expected, points = 0, [], [], []
    for _ in range(n_points):
        spans = []
        for _seq in range(4):  # positions, velocities, accelerations, effort
            pad = -o % 4
            (n,) = _U32.unpack_from(raw, o + pad)
            fmt.append(f"{pad}xI")
            count_idx.append(idx)
            expected.append(n)
            idx, o = idx + 1, o + pad + 4
            if n:
                start = _doubles_at(o, n)
                fmt.append(f"{start - o}x{n}d")
                o = start + 8 * n
            spans.append((idx, idx + n))
            idx += n
        pad = -o % 4
        fmt.append(f"{pad}xiI")  # time_from_start
        points.append((*spans[0], *spans[1], idx))
        idx, o = idx + 2, o + pad + 8
    counts = itemgetter(*count_idx) if count_idx else _no_counts
    return _TrajectoryLayout(
        key,
        list(names),
        body_at,
        struct.Struct("".join(fmt)),
        counts,
        tuple(expected),
        tuple(points),
    )


def _no_counts(_: tuple[Any, ...]) -> tuple[int, ...]:
    return ()


class JointTrajectoryDecoder:
    """`decode_joint_trajectory`, reading each message at the offsets learned from the
    last one that went through it, while its frame, names and counts are those."""

    def __init__(self) -> None:
        self._lay: _TrajectoryLayout | None = None

    def decode(
        self, raw: bytes
    ) -> tuple[int, list[str], list[tuple[tuple[float, ...], tuple[float, ...], int]]]:
        lay = self._lay
        if lay is not None and raw.startswith(CDR_LE) and raw.startswith(lay.key, 12):
            try:
                v = lay.body.unpack_from(raw, lay.body_at)
            except struct.error:  # shorter than the learned layout: not that message
                v = None
            if v is not None and lay.counts(v) == lay.expected:
                sec, nanosec = _TIME.unpack_from(raw, 4)
                points = [
                    (v[a:b], v[c:d], v[s] * NS_PER_S + v[s + 1]) for a, b, c, d, s in lay.points
                ]
                return sec * NS_PER_S + nanosec, list(lay.names), points
        out = decode_joint_trajectory(raw)
        self._lay = _trajectory_layout(raw, out[1])
        return out
