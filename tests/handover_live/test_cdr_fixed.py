"""The precompiled codecs give what the `handover_live.cdr` functions give (which
test_msgs holds to cyclonedds and rosbags), for any names, frames and numbers."""

from __future__ import annotations

import struct

import pytest
from cyclonedds.idl import Endianness
from hypothesis import given, settings
from hypothesis import strategies as st

from handover_core.units import NS_PER_S
from handover_core.ur import UR_JOINT_NAMES
from handover_live.cdr import (
    decode_joint_state,
    decode_joint_trajectory,
    encode_float64_multi_array,
    encode_joint_state,
    encode_joint_trajectory,
    encode_pose_array,
    encode_pose_stamped,
    encode_wrench_stamped,
)
from handover_live.cdr_fixed import (
    BOOL_FALSE,
    BOOL_TRUE,
    Float64ArrayEncoder,
    JointStateDecoder,
    JointStateEncoder,
    JointTrajectoryDecoder,
    JointTrajectoryEncoder,
    PoseArrayEncoder,
    SixDoublesEncoder,
    encode_clock,
)
from handover_live.msgs import Bool, clock, joint_state, joint_trajectory
from handover_live.ur import trajectory_points
from tests.handover_live.test_msgs import (
    doubles,
    joint_states,
    name_lists,
    texts,
    trajectories,
    wire_stamps,
)

# The six UR joints or any names; a frame of any length shifts every offset after it.
names_any = st.one_of(st.just(list(UR_JOINT_NAMES)), name_lists)
xyzs = st.tuples(doubles, doubles, doubles)


@settings(max_examples=60, deadline=None)
@given(names=names_any, frame=texts, data=st.data())
def test_the_joint_state_encoder_writes_what_encode_joint_state_writes(names, frame, data) -> None:
    enc = JointStateEncoder(names, frame)
    n = len(names)
    for _ in range(3):  # the template is not changed by a call
        q = data.draw(st.lists(doubles, min_size=n, max_size=n))
        qd = data.draw(st.lists(doubles, min_size=n, max_size=n))
        ns = data.draw(wire_stamps)
        assert enc.encode(q, qd, ns) == encode_joint_state(names, q, qd, ns, frame)


@settings(max_examples=60, deadline=None)
@given(frame=texts, six=st.lists(doubles, min_size=6, max_size=6), xyz=xyzs, ns=wire_stamps)
def test_the_wrench_and_pose_encoders_write_what_the_functions_write(frame, six, xyz, ns) -> None:
    assert SixDoublesEncoder(frame).encode(six, ns) == encode_wrench_stamped(six, ns, frame)
    pose = SixDoublesEncoder(frame, pose=True)
    quat = six[:4]
    assert pose.encode([*xyz, *quat], ns) == encode_pose_stamped(xyz, ns, frame, quat)
    assert pose.encode([*xyz, 0.0, 0.0, 0.0, 1.0], ns) == encode_pose_stamped(xyz, ns, frame)


@settings(max_examples=60, deadline=None)
@given(frame=texts, pts=st.lists(xyzs, max_size=8), ns=wire_stamps, values=st.lists(doubles))
def test_the_pose_array_and_float_array_encoders_write_what_the_functions_write(
    frame, pts, ns, values
) -> None:
    assert PoseArrayEncoder(frame, len(pts)).encode(pts, ns) == encode_pose_array(pts, ns, frame)
    assert Float64ArrayEncoder(len(values)).encode(values) == encode_float64_multi_array(values)


@settings(max_examples=60, deadline=None)
@given(names=names_any, frame=texts, n_points=st.integers(0, 4), data=st.data())
def test_the_trajectory_encoder_writes_what_encode_joint_trajectory_writes(
    names, frame, n_points, data
) -> None:
    enc = JointTrajectoryEncoder(names, n_points, frame)
    n = len(names)
    row = st.lists(doubles, min_size=n, max_size=n)
    for _ in range(3):
        pts = [
            (data.draw(row), data.draw(row), data.draw(st.integers(0, 2**31 * NS_PER_S - 1)))
            for _ in range(n_points)
        ]
        ns = data.draw(wire_stamps)
        assert enc.encode(pts, ns) == encode_joint_trajectory(names, pts, ns, frame)


def test_the_commanders_streamed_trajectory_is_encoded_as_the_function_encodes_it() -> None:
    q, qd = [0.1, -1.2, 1.3, -0.4, 1.5, 0.6], [0.01, -0.02, 0.03, -0.04, 0.05, 0.06]
    for hold_s in (0.002, 0.004, 0.008):  # one, two or three points
        pts = trajectory_points(q, qd, 0.002, 0.008, hold_s)
        enc = JointTrajectoryEncoder(UR_JOINT_NAMES, len(pts))
        raw = encode_joint_trajectory(UR_JOINT_NAMES, pts, 1_700_000_000_123_456_789)
        assert enc.encode(pts, 1_700_000_000_123_456_789) == raw


def test_the_wrong_number_of_values_is_an_error_not_other_bytes() -> None:
    with pytest.raises(struct.error):
        JointStateEncoder(UR_JOINT_NAMES).encode([0.0] * 5, [0.0] * 6, 0)
    with pytest.raises(ValueError):  # zip(strict=True): a point too many
        JointTrajectoryEncoder(UR_JOINT_NAMES, 1).encode([([0.0] * 6, [0.0] * 6, 0)] * 2, 0)


@settings(max_examples=50, deadline=None)
@given(ns=st.integers(-(2**31) * NS_PER_S, 2**31 * NS_PER_S - 1))
def test_clock_and_bool_are_the_bytes_serialize_writes(ns: int) -> None:
    assert encode_clock(ns) == clock(ns).serialize()
    assert Bool(True).serialize() == BOOL_TRUE
    assert Bool(False).serialize() == BOOL_FALSE


# ---- the decoders: a run of messages, some with the layout of the one before ------------


def _js_variants(msg: object) -> list[bytes]:
    """The message's bytes, cut short, and big endian (the fallback)."""
    raw = msg.serialize()  # type: ignore[attr-defined]
    return [raw, raw[: len(raw) // 2], msg.serialize(endianness=Endianness.Big)]  # type: ignore[attr-defined]


@settings(max_examples=80, deadline=None)
@given(msgs=st.lists(joint_states, min_size=1, max_size=4), data=st.data())
def test_the_joint_state_decoder_reads_what_decode_joint_state_reads(msgs, data) -> None:
    dec = JointStateDecoder()
    for msg in msgs:
        # Again with the same layout and other numbers: the learned offsets are read.
        same = joint_state(
            msg.name,
            data.draw(st.lists(doubles, min_size=len(msg.position), max_size=len(msg.position))),
            data.draw(st.lists(doubles, min_size=len(msg.velocity), max_size=len(msg.velocity))),
            data.draw(wire_stamps),
            msg.header.frame_id,
        )
        same.effort = msg.effort
        for raw in [*_js_variants(msg), same.serialize(), msg.serialize()]:
            try:
                want = decode_joint_state(raw)
            except Exception as err:  # noqa: BLE001 - whatever the function raises
                with pytest.raises(type(err)):
                    dec.decode(raw)
                continue
            assert dec.decode(raw) == want


@settings(max_examples=80, deadline=None)
@given(msgs=st.lists(trajectories, min_size=1, max_size=4), data=st.data())
def test_the_trajectory_decoder_reads_what_decode_joint_trajectory_reads(msgs, data) -> None:
    dec = JointTrajectoryDecoder()
    for msg in msgs:
        again = joint_trajectory(
            msg.joint_names,
            [
                (
                    data.draw(
                        st.lists(doubles, min_size=len(p.positions), max_size=len(p.positions))
                    ),
                    data.draw(
                        st.lists(doubles, min_size=len(p.velocities), max_size=len(p.velocities))
                    ),
                    data.draw(st.integers(0, 2**31 * NS_PER_S - 1)),
                )
                for p in msg.points
            ],
            data.draw(wire_stamps),
            msg.header.frame_id,
        )
        for p, q in zip(again.points, msg.points, strict=True):
            p.accelerations, p.effort = q.accelerations, q.effort
        raw = msg.serialize()
        for r in (raw, again.serialize(), raw[: len(raw) // 2], raw[:-1], raw):
            try:
                want = decode_joint_trajectory(r)
            except Exception as err:  # noqa: BLE001 - whatever the function raises
                with pytest.raises(type(err)):
                    dec.decode(r)
                continue
            assert dec.decode(r) == want
        be = msg.serialize(endianness=Endianness.Big)
        assert dec.decode(be) == decode_joint_trajectory(be)


def test_a_message_with_the_learned_layout_is_read_without_the_function(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The fast path is the one taken at the 500 Hz tick: once learned, the function is
    not called for a message of the same layout (another stamp and numbers)."""
    import handover_live.cdr_fixed as fixed

    q, qd = [0.1, -1.2, 1.3, -0.4, 1.5, 0.6], [0.01, -0.02, 0.03, -0.04, 0.05, 0.06]
    js, tr = JointStateDecoder(), JointTrajectoryDecoder()
    js.decode(encode_joint_state(UR_JOINT_NAMES, q, qd, 5))
    pts = trajectory_points(q, qd, 0.002, 0.008, 0.004)
    tr.decode(encode_joint_trajectory(UR_JOINT_NAMES, pts, 5))

    def no_call(raw: bytes) -> None:
        raise AssertionError("the fast path was not taken")

    monkeypatch.setattr(fixed, "decode_joint_state", no_call)
    monkeypatch.setattr(fixed, "decode_joint_trajectory", no_call)
    raw = encode_joint_state(UR_JOINT_NAMES, qd, q, 7_000_000_009)
    assert (
        js.decode(raw)
        == decode_joint_state(raw)
        == (7_000_000_009, list(UR_JOINT_NAMES), tuple(qd), tuple(q))
    )
    pts = trajectory_points(qd, q, 0.002, 0.008, 0.004)
    raw = encode_joint_trajectory(UR_JOINT_NAMES, pts, 7_000_000_009)
    assert tr.decode(raw) == decode_joint_trajectory(raw)
    # Another layout (a joint more) goes through the function.
    with pytest.raises(AssertionError, match="fast path"):
        js.decode(encode_joint_state([*UR_JOINT_NAMES, "finger"], [*q, 0.0], [*qd, 0.0], 9))
