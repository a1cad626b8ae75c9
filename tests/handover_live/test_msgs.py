"""The bytes on the wire are ROS 2's: every type against rosbags' ROS 2 typestore."""

from __future__ import annotations

import numpy as np
import pytest
from cyclonedds.idl import Endianness
from hypothesis import given, settings
from hypothesis import strategies as st
from rosbags.typesys import Stores, get_typestore

from handover_live.msgs import (
    MESSAGES,
    Bool,
    Empty,
    Float64,
    Header,
    Time,
    Vector3,
    Wrench,
    WrenchStamped,
    dds_type_name,
    decode_wrench_stamped,
    ros_name_of,
    ros_type_name,
    stamp_ns,
    stamp_of,
    wrench_stamped,
    wrench_values,
)

TYPESTORE = get_typestore(Stores.ROS2_HUMBLE)
T = TYPESTORE.types

doubles = st.floats(allow_nan=False, width=64)
int32 = st.integers(-(2**31), 2**31 - 1)
uint32 = st.integers(0, 2**32 - 1)
frame_ids = st.text(st.characters(codec="utf-8", exclude_characters="\x00"), max_size=40)


def ros_time(t: Time):
    return T["builtin_interfaces/msg/Time"](sec=t.sec, nanosec=t.nanosec)


def ros_vector(v: Vector3):
    return T["geometry_msgs/msg/Vector3"](x=v.x, y=v.y, z=v.z)


def ros_message(msg):
    """The rosbags message equal to one of ours."""
    if isinstance(msg, Time):
        return ros_time(msg)
    if isinstance(msg, Header):
        return T["std_msgs/msg/Header"](stamp=ros_time(msg.stamp), frame_id=msg.frame_id)
    if isinstance(msg, Vector3):
        return ros_vector(msg)
    if isinstance(msg, Wrench):
        return T["geometry_msgs/msg/Wrench"](
            force=ros_vector(msg.force), torque=ros_vector(msg.torque)
        )
    if isinstance(msg, WrenchStamped):
        return T["geometry_msgs/msg/WrenchStamped"](
            header=ros_message(msg.header), wrench=ros_message(msg.wrench)
        )
    if isinstance(msg, Empty):
        return T["std_msgs/msg/Empty"]()
    return T[ros_name_of(type(msg))](data=msg.data)


def check_wire(msg) -> None:
    name = ros_name_of(type(msg))
    ours = msg.serialize()
    ref = bytes(TYPESTORE.serialize_cdr(ros_message(msg), name))
    assert ours == ref
    assert type(msg).deserialize(ref) == msg
    back = TYPESTORE.deserialize_cdr(ours, name)
    assert bytes(TYPESTORE.serialize_cdr(back, name)) == ref


vectors = st.builds(Vector3, doubles, doubles, doubles)
times = st.builds(Time, int32, uint32)
headers = st.builds(Header, times, frame_ids)
wrenches = st.builds(Wrench, vectors, vectors)


@settings(max_examples=200, deadline=None)
@given(st.one_of(times, headers, vectors, wrenches, st.builds(WrenchStamped, headers, wrenches)))
def test_structs_serialize_as_ros2(msg) -> None:
    check_wire(msg)


@settings(max_examples=50, deadline=None)
@given(st.one_of(st.builds(Bool, st.booleans()), st.builds(Float64, doubles), st.just(Empty())))
def test_std_msgs_serialize_as_ros2(msg) -> None:
    check_wire(msg)


def test_every_message_is_covered_and_named_as_the_rmw_names_it() -> None:
    assert set(MESSAGES) == {
        "builtin_interfaces/msg/Time",
        "std_msgs/msg/Header",
        "std_msgs/msg/Bool",
        "std_msgs/msg/Empty",
        "std_msgs/msg/Float64",
        "geometry_msgs/msg/Vector3",
        "geometry_msgs/msg/Wrench",
        "geometry_msgs/msg/WrenchStamped",
    }
    for name, cls in MESSAGES.items():
        assert cls.__idl_typename__ == dds_type_name(name)
        assert ros_type_name(dds_type_name(name)) == name
        # Field names and order of the ROS 2 definition.
        ref = list(T[name].__dataclass_fields__)
        ref = [f for f in ref if f != "__msgtype__"]
        assert list(cls.__dataclass_fields__) == ref
    assert dds_type_name("geometry_msgs/msg/WrenchStamped") == (
        "geometry_msgs::msg::dds_::WrenchStamped_"
    )
    assert ros_type_name("SomeOtherType") == "SomeOtherType"


def test_a_known_wrench_stamped_has_the_expected_bytes() -> None:
    msg = wrench_stamped(np.array([1, 2, 3, 4, 5, 6.0]), 5_000_000_007, "ft")
    assert msg.header.stamp == Time(5, 7)
    raw = msg.serialize()
    # Encapsulation CDR_LE; sec 5, nanosec 7; "ft\0" with its length 3; one byte to align
    # the doubles to 8 (XCDR1 aligns to 8 after the encapsulation header); six doubles.
    assert raw[:4] == b"\x00\x01\x00\x00"
    assert raw[4:12] == (5).to_bytes(4, "little") + (7).to_bytes(4, "little")
    assert raw[12:19] == (3).to_bytes(4, "little") + b"ft\x00"
    assert raw[19:20] == b"\x00"
    assert len(raw) == 4 + 8 + 4 + 3 + 1 + 48
    assert np.frombuffer(raw[20:], "<f8").tolist() == [1, 2, 3, 4, 5, 6]
    assert wrench_values(msg) == (1.0, 2.0, 3.0, 4.0, 5.0, 6.0)


@pytest.mark.parametrize("ns", [0, 1, 999_999_999, 1_000_000_000, 1_797_405_621_019_194_700])
def test_stamps_round_trip(ns: int) -> None:
    t = stamp_of(ns)
    assert 0 <= t.nanosec < 1_000_000_000
    assert stamp_ns(t) == ns
    assert t.sec == ns // 1_000_000_000


@settings(max_examples=200, deadline=None)
@given(
    st.builds(WrenchStamped, st.builds(Header, st.builds(Time, int32, uint32), frame_ids), wrenches)
)
def test_the_fast_decoder_reads_what_the_idl_deserializer_reads(msg) -> None:
    raw = msg.serialize()
    assert decode_wrench_stamped(raw) == (wrench_values(msg), stamp_ns(msg.header.stamp))
    # Big-endian CDR (another vendor's choice) goes through the deserializer.
    be = msg.serialize(endianness=Endianness.Big)
    assert be[:2] == b"\x00\x00"
    assert decode_wrench_stamped(be) == (wrench_values(msg), stamp_ns(msg.header.stamp))
