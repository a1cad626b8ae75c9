"""The simulated person's body: the arm's two-link geometry and the parts' poses, and
the kernel that places them every tick against the rule on arrays."""

from __future__ import annotations

import functools
import math

import mujoco
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim_generator.config import SimConfig
from sim_generator.person import Person
from sim_generator.person_body import (
    FOREARM_M,
    UPPER_ARM_M,
    PersonFrame,
    part_poses,
    person_points,
    segment_pose,
)
from sim_generator.scenario import sample_scenario
from sim_generator.world import HandoverWorld
from tests.sim_generator import reference

FRAME = PersonFrame(np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]))


def test_an_arm_held_out_level_by_hand() -> None:
    """Shoulder (0, 0, 1), the palm's centre 0.5 m ahead: the wrist 0.08 m back along the
    arm (0.42, 0, 1); the elbow below the line, 0.30 m from the shoulder and 0.26 m from
    the wrist, at the angle of the law of cosines, cos b = (0.3^2 + 0.42^2 - 0.26^2) /
    (2 0.3 0.42) = 0.1988 / 0.252; the head 0.18 m sideways and 0.27 m up."""
    pts = person_points(FRAME, np.array([0.5, 0.0, 1.0]))
    np.testing.assert_allclose(pts["wrist"], [0.42, 0.0, 1.0], atol=1e-15)
    cos_b = 0.1988 / 0.252
    sin_b = math.sqrt(1.0 - cos_b**2)
    np.testing.assert_allclose(pts["elbow"], [0.3 * cos_b, 0.0, 1.0 - 0.3 * sin_b], atol=1e-12)
    assert math.dist(pts["elbow"], pts["shoulder"]) == pytest.approx(UPPER_ARM_M, abs=1e-12)
    assert math.dist(pts["elbow"], pts["wrist"]) == pytest.approx(FOREARM_M, abs=1e-12)
    np.testing.assert_allclose(pts["head"], [0.0, 0.18, 1.27], atol=1e-15)
    np.testing.assert_allclose(pts["torso_top"], [0.0, 0.18, 0.95], atol=1e-15)
    np.testing.assert_allclose(pts["torso_bottom"], [0.0, 0.18, 0.45], atol=1e-15)


@pytest.mark.parametrize(
    "direction", [(0.0, 0.0, 1.0), (1.0, 0.0, 0.0), (0.95, 0.3, 0.0), (-0.3, 0.5, -0.8)]
)
def test_a_segments_z_axis_runs_along_it(direction: tuple[float, float, float]) -> None:
    p0 = np.array([0.2, -0.1, 0.9])
    d = np.array(direction) / np.linalg.norm(direction)
    centre, quat = segment_pose(p0, p0 + 0.3 * d)
    np.testing.assert_allclose(centre, p0 + 0.15 * d, atol=1e-15)
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, quat)
    rot = rot.reshape(3, 3)
    np.testing.assert_allclose(rot[:, 2], d, atol=1e-12)
    np.testing.assert_allclose(rot.T @ rot, np.eye(3), atol=1e-12)
    assert np.linalg.det(rot) == pytest.approx(1.0, abs=1e-12)


def _segment_pose_on_arrays(p0: np.ndarray, p1: np.ndarray) -> np.ndarray:
    """The rule of `segment_pose` written on arrays (np.linalg.norm, np.cross)."""
    v = p1 - p0
    z = v / np.linalg.norm(v)
    ref = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(ref, z)
    x = x / np.linalg.norm(x)
    y = np.cross(z, x)
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.column_stack((x, y, z)).ravel())
    return quat


def test_the_poses_on_floats_are_the_array_computations_floats() -> None:
    """The person is placed every tick on floats; the quaternions are those of the
    array computation to the last bit (the closed loop's episodes depend on them)."""
    rng = np.random.default_rng(0)
    for _ in range(2000):
        p0 = rng.normal(size=3)
        p1 = p0 + rng.normal(size=3) * rng.choice([1e-3, 0.3, 2.0])
        if rng.random() < 0.2:  # the other reference axis: nearly along x
            p1 = p0 + np.array([1.0, 0.05, -0.02]) * rng.choice([-1.0, 1.0])
        assert segment_pose(p0, p1)[1].tolist() == _segment_pose_on_arrays(p0, p1).tolist()
    poses = part_poses(person_points(FRAME, np.array([0.45, 0.1, 0.95])))
    assert set(poses) == {
        "person_hand",
        "person_forearm",
        "person_upper_arm",
        "person_head",
        "person_torso",
    }


# ---------------------------------------------------------------- the kernel
@functools.cache
def one_person() -> Person:
    """A world's person (its MuJoCo arrays), to place wherever a test says it stands."""
    cfg = SimConfig()
    return HandoverWorld(cfg, sample_scenario(cfg, seed=3, index=0)).person


def placed(person: Person, hand: np.ndarray, fn: object) -> tuple[bytes, ...]:
    """The body's points and every mocap pose after `fn(person, hand)`, as bytes."""
    d = person._data
    d.mocap_pos[:] = np.nan  # whatever `fn` leaves unwritten shows
    d.mocap_quat[:] = np.nan
    body = fn(person, hand)  # type: ignore[operator]
    return body.tobytes(), d.mocap_pos.tobytes(), d.mocap_quat.tobytes()


COORD = st.floats(-2.0, 2.0, allow_nan=False, allow_subnormal=False)
# Where the hand is from the shoulder: anywhere, straight below or above it (the arm's
# plane then comes from the medial side), on it, barely off it, beyond the arm's reach.
REACH = st.one_of(
    st.tuples(COORD, COORD, COORD),
    st.tuples(st.just(0.0), st.just(0.0), COORD),
    st.tuples(st.floats(-1e-7, 1e-7), st.floats(-1e-7, 1e-7), COORD),
    st.just((0.0, 0.0, 0.0)),
    st.tuples(*[st.floats(-1e-12, 1e-12)] * 3),
)


@settings(max_examples=400, deadline=None)
@given(
    st.tuples(COORD, COORD, COORD),
    st.floats(-math.pi, math.pi),
    st.booleans(),
    REACH,
    st.booleans(),
)
def test_the_kernel_places_the_person_as_the_rule_on_arrays(
    shoulder: tuple[float, float, float],
    heading: float,
    flip: bool,
    reach: tuple[float, float, float],
    absent: bool,
) -> None:
    """`Person.place_body` (`place_arm` and `mju_mat2Quat`) against `person_points` and
    `part_poses` (`reference.place_body`): points and poses to the last bit."""
    away = np.array([math.cos(heading), math.sin(heading), 0.0])
    medial = np.cross([0.0, 0.0, 1.0], away) * (-1.0 if flip else 1.0)
    person = one_person()
    person.stand(PersonFrame(np.array(shoulder), away, medial))
    person.phase = "absent" if absent else "waiting"
    hand = np.array(shoulder) + np.array(reach)
    assert placed(person, hand, Person.place_body) == placed(person, hand, reference.place_body)


def test_the_kernel_places_the_person_of_an_episode_as_the_rule_on_arrays() -> None:
    """Over a closed-loop handover and a disturbance (nobody in the cell), tick by tick:
    the hand where the world puts it, the person where `aim` stands it."""
    cfg = SimConfig()
    ticks = 0
    for index in (1, 3):
        world = HandoverWorld(cfg, sample_scenario(cfg, seed=1, index=index, mode="closed_loop"))
        person = world.person
        while world.t_s < 4.0:
            obs = world.step(np.zeros(6), False)
            new = placed(person, obs.hand_pos_m, Person.place_body)
            assert new == placed(person, obs.hand_pos_m, reference.place_body)
            assert obs.body_m.tobytes() == new[0]
            ticks += 1
    assert ticks == 4000
