"""Kinematics: known poses, Jacobians against finite differences, DLS, quaternions, IK."""

from __future__ import annotations

import numpy as np
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial.transform import Rotation

from handover_robot.kinematics import (
    Kinematics,
    cross3,
    dls_solve,
    dls_solve_fast,
    frame_matrix,
    ik_nearest,
    ik_pose,
    point_in_frame,
    point_jacobian_rows,
    point_velocity,
    quaternion_error,
    quaternion_error_values,
    quaternion_from_axes,
    rotation_to_quaternion,
    twist_sums,
    ur_ik_solutions,
)
from handover_robot.robot import UR10E

KIN = Kinematics(UR10E)
joint_angles = arrays(np.float64, 6, elements=st.floats(-np.pi, np.pi))


def test_zero_pose_is_the_published_stretched_arm():
    # q = 0 (UR DH page): x = a2 + a3, y = -(d4 + d6), z = d1 - d5; the rotation is the
    # product of the Rot_x(alpha_i): Rot_x(pi/2), flange z along base -y.
    t = KIN.fk(np.zeros(6))
    np.testing.assert_allclose(t[:3, 3], [-1.18425, -0.2907, 0.06085], atol=1e-12)
    np.testing.assert_allclose(t[:3, :3], [[1, 0, 0], [0, 0, -1], [0, 1, 0]], atol=1e-12)


def test_shoulder_up_pose():
    # q2 = -pi/2 points both arm links straight up (z = d1 - a2 - a3); q4 = -pi/2 turns
    # the wrist so that d5 points up as well; y = -(d4 + d6) as at q = 0.
    t = KIN.fk(np.array([0.0, -np.pi / 2, 0.0, -np.pi / 2, 0.0, 0.0]))
    np.testing.assert_allclose(t[:3, 3], [0.0, -0.2907, 0.1807 + 1.18425 + 0.11985], atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(joint_angles)
def test_jacobian_matches_finite_differences(q):
    h = 1e-6
    jac = KIN.jacobian(q)
    t0 = KIN.fk(q)
    for i in range(6):
        dq = np.zeros(6)
        dq[i] = h
        tp, tm = KIN.fk(q + dq), KIN.fk(q - dq)
        np.testing.assert_allclose((tp[:3, 3] - tm[:3, 3]) / (2 * h), jac[:3, i], atol=1e-7)
        skew = (tp[:3, :3] - tm[:3, :3]) / (2 * h) @ t0[:3, :3].T
        w = np.array([skew[2, 1], skew[0, 2], skew[1, 0]])
        np.testing.assert_allclose(w, jac[3:, i], atol=1e-7)


@settings(max_examples=30, deadline=None)
@given(joint_angles, arrays(np.float64, 3, elements=st.floats(-0.3, 0.3)))
def test_point_jacobians_agree_with_single_point_jacobian(q, offset):
    fr = KIN.frames(q)
    links = np.array([1, 2, 3, 4, 5, 6, 6])
    offs = np.tile(offset, (7, 1))
    p, jv = KIN.point_jacobians(fr, links, offs)
    for i, link in enumerate(links):
        jac = KIN.jacobian_from_frames(fr, int(link), offset)
        np.testing.assert_allclose(jv[i], jac[:3], atol=1e-12)
        np.testing.assert_allclose(p[i], fr[link][:3, :3] @ offset + fr[link][:3, 3], atol=1e-12)
        assert not np.any(jac[:, link:])  # joints beyond the link do not move it


@settings(max_examples=60, deadline=None)
@given(
    joint_angles,
    arrays(np.float64, 6, elements=st.floats(-2, 2)),
    arrays(np.float64, 3, elements=st.floats(-0.3, 0.3)),
)
def test_float_chain_equals_the_numpy_frames(q, qdot, offset):
    # The 500 Hz path's floats against the numpy frames and Jacobians (which equal
    # MuJoCo's, test_episode.py): every frame, and every point's position, Jacobian and
    # velocity from the joint-velocity sums.
    fr = KIN.frames(q)
    chain = KIN.chain(q.tolist())
    assert len(chain) == 7
    for i in range(7):
        np.testing.assert_allclose(frame_matrix(chain[i]), fr[i], atol=1e-12)
    sums = twist_sums(chain, qdot.tolist())
    for link in range(1, 7):
        p = point_in_frame(chain[link], offset.tolist())
        jac = KIN.jacobian_from_frames(fr, link, offset)
        np.testing.assert_allclose(p, fr[link][:3, :3] @ offset + fr[link][:3, 3], atol=1e-12)
        np.testing.assert_allclose(point_jacobian_rows(chain, link, p), jac, atol=1e-12)
        np.testing.assert_allclose(point_velocity(sums[link], p), jac[:3] @ qdot, atol=1e-12)
        np.testing.assert_allclose(sums[link][:3], jac[3:] @ qdot, atol=1e-12)  # link's omega


@settings(max_examples=150, deadline=None)
@given(
    joint_angles,
    arrays(np.float64, 6, elements=st.floats(-1, 1)),
    st.sampled_from([None, 2, 4]),
    st.floats(-0.05, 0.05),
)
def test_dls_fast_equals_dls_everywhere(q, xdot, singular_joint, near):
    # Near the elbow (q3 = 0) and wrist (q5 = 0) singularities the damped SVD path runs,
    # elsewhere the Cholesky test and LU; both give dls_solve's answer.
    q = q.copy()
    if singular_joint is not None:
        q[singular_joint] = near
    jac = KIN.tool_jacobian(KIN.frames(q), np.array([0.0, 0.0, 0.17]))
    expected = dls_solve(jac, xdot, eps=0.04, lambda_max=0.08)
    got = dls_solve_fast(jac, xdot, eps=0.04, lambda_max=0.08)
    np.testing.assert_allclose(got, expected, atol=1e-9 * max(1.0, np.abs(expected).max()))


def test_dls_fast_at_exact_singularities_and_zero():
    xdot = np.array([0.1, -0.2, 0.05, 0.3, 0.1, -0.1])
    for q in (np.zeros(6), np.array([0.0, -1.0, 1.0, 0.0, 0.0, 0.0])):
        jac = KIN.jacobian(q)
        np.testing.assert_allclose(
            dls_solve_fast(jac, xdot, 0.04, 0.08), dls_solve(jac, xdot, 0.04, 0.08), atol=1e-12
        )
    assert np.all(dls_solve_fast(np.zeros((6, 6)), xdot, 0.04, 0.08) == 0.0)


def test_cross3_equals_numpy_cross():
    rng = np.random.default_rng(0)
    u, v = rng.normal(size=(5, 4, 3)), rng.normal(size=(4, 3))
    np.testing.assert_allclose(cross3(u, v), np.cross(u, v), atol=1e-15)


@settings(max_examples=60, deadline=None)
@given(joint_angles, arrays(np.float64, 6, elements=st.floats(-1, 1)))
def test_dls_is_finite_and_exact_away_from_singularities(q, xdot):
    jac = KIN.jacobian(q)
    qdot = dls_solve(jac, xdot, eps=0.04, lambda_max=0.08)
    assert np.all(np.isfinite(qdot))
    if np.linalg.svd(jac, compute_uv=False)[-1] >= 0.04:
        np.testing.assert_allclose(qdot, np.linalg.solve(jac, xdot), atol=1e-9)


def test_dls_at_exact_singularities_is_finite_and_bounded():
    xdot = np.array([0.1, -0.2, 0.05, 0.3, 0.1, -0.1])
    for q in (np.zeros(6), np.array([0.0, -1.0, 1.0, 0.0, 0.0, 0.0])):  # stretched; wrist
        jac = KIN.jacobian(q)
        assert np.linalg.svd(jac, compute_uv=False)[-1] < 1e-9
        qdot = dls_solve(jac, xdot, eps=0.04, lambda_max=0.08)
        assert np.all(np.isfinite(qdot))
        # |q_dot| <= |x_dot| / (2 lambda_max): the damped gain sigma/(sigma^2+lambda^2) peak
        assert np.linalg.norm(qdot) <= np.linalg.norm(xdot) / (2 * 0.08) + 1e-9
    assert np.all(dls_solve(np.zeros((6, 6)), xdot, 0.04, 0.08) == 0.0)


@settings(max_examples=100, deadline=None)
@given(arrays(np.float64, 4, elements=st.floats(-1, 1)).filter(lambda v: np.linalg.norm(v) > 0.1))
def test_quaternion_round_trip(v):
    quat = v / np.linalg.norm(v)
    rot = Rotation.from_quat(quat[[1, 2, 3, 0]]).as_matrix()
    got = rotation_to_quaternion(rot)
    expected = quat if quat[0] >= 0 else -quat
    if abs(expected[0]) < 1e-9:  # w = 0: q and -q are the same rotation, both valid
        expected = expected * np.sign(np.dot(expected, got))
    np.testing.assert_allclose(got, expected, atol=1e-9)


@settings(max_examples=100, deadline=None)
@given(
    arrays(np.float64, 3, elements=st.floats(-3, 3)),
    arrays(np.float64, 3, elements=st.floats(-3, 3)),
)
def test_float_quaternions_equal_the_numpy_ones(rv1, rv2):
    r1, r2 = Rotation.from_rotvec(rv1).as_matrix(), Rotation.from_rotvec(rv2).as_matrix()
    q1 = quaternion_from_axes(*(tuple(r1[:, j]) for j in range(3)))
    np.testing.assert_allclose(q1, rotation_to_quaternion(r1), atol=1e-15)
    q2 = rotation_to_quaternion(r2)
    np.testing.assert_allclose(
        quaternion_error_values(q1, q2.tolist()),
        quaternion_error(np.array(q1), q2),
        atol=1e-15,
    )


def test_quaternion_error_values():
    q = rotation_to_quaternion(np.eye(3))
    np.testing.assert_array_equal(quaternion_error(q, q), np.zeros(3))
    # Desired = current rotated by 0.2 rad about base z: error = sin(0.1) z.
    rot = Rotation.from_rotvec([0, 0, 0.2]).as_matrix()
    e = quaternion_error(rotation_to_quaternion(rot), q)
    np.testing.assert_allclose(e, [0, 0, np.sin(0.1)], atol=1e-12)
    # The sign of the quaternion does not matter (short way round).
    e2 = quaternion_error(-rotation_to_quaternion(rot), q)
    np.testing.assert_allclose(e2, e, atol=1e-12)


@settings(max_examples=20, deadline=None)
@given(arrays(np.float64, 6, elements=st.floats(-0.3, 0.3)))
def test_ik_recovers_a_nearby_pose(dq):
    q_seed = np.array([0.0, -1.9, 1.9, -1.57, -1.57, 0.0])
    target = _tool_pose(q_seed + dq)
    q, ok = ik_pose(KIN, target, q_seed, TCP)
    assert ok
    _assert_reaches(q, target)


TCP = np.array([0.0, 0.0, 0.17])


def _tool_pose(q: np.ndarray) -> np.ndarray:
    """The 4×4 pose of the tool point TCP (flange frame) at q."""
    target = KIN.frames(q)[-1].copy()
    target[:3, 3] = target[:3, :3] @ TCP + target[:3, 3]
    return target


def _assert_reaches(q: np.ndarray, target: np.ndarray) -> None:
    t = KIN.fk(q)
    np.testing.assert_allclose(t[:3, :3] @ TCP + t[:3, 3], target[:3, 3], atol=1e-6)
    np.testing.assert_allclose(t[:3, :3], target[:3, :3], atol=1e-5)


def _wrapped_distance(q, q_ref):
    return float(np.linalg.norm((q - q_ref + np.pi) % (2 * np.pi) - np.pi))


@settings(max_examples=100, deadline=None)
@given(joint_angles)
def test_closed_form_ik_finds_every_branch(q):
    t = KIN.fk(q)
    sols = ur_ik_solutions(KIN, t, q6_singular=float(q[5]))
    assert len(sols) <= 8
    for s in sols:
        np.testing.assert_allclose(KIN.fk(s), t, atol=1e-9)
    # The configuration the pose came from is one of them (up to whole turns), away from
    # the elbow and wrist singularities (there the angles are ill-conditioned, or q6 free).
    if abs(np.sin(q[2])) > 1e-3 and abs(np.sin(q[4])) > 1e-3:
        assert len(sols) >= 1
        assert min(_wrapped_distance(s, q) for s in sols) < 1e-7


@settings(max_examples=60, deadline=None)
@given(joint_angles, arrays(np.float64, 6, elements=st.floats(-1.2, 1.2)))
@example(np.array([0.0, 0.0, 2.0, 0.0, 1.0, 0.0]), np.full(6, 1.125))
def test_ik_nearest_is_never_farther_than_newton(q_true, dq):
    # The tool point and orientation of q_true, asked for from q_ref = q_true + dq: the
    # nearest branch is at most as far as q_true itself (usually q_true), and never
    # farther than the branch the Newton iteration from q_ref lands on. (Away from the
    # elbow and wrist singularities, where solutions form continuous families.)
    assume(abs(np.sin(q_true[2])) > 0.05 and abs(np.sin(q_true[4])) > 0.05)
    q_ref = q_true + dq
    target = _tool_pose(q_true)
    q, ok = ik_nearest(KIN, target, q_ref, TCP)
    assert ok
    _assert_reaches(q, target)
    assert np.all(q >= np.asarray(UR10E.q_min_rad)) and np.all(q <= np.asarray(UR10E.q_max_rad))
    d = float(np.linalg.norm(q - q_ref))
    assert d <= _wrapped_distance(q_true, q_ref) + 1e-6
    q_newton, ok_newton = ik_pose(KIN, target, q_ref, TCP)
    # Newton's branch at its whole turns nearest q_ref, where the joint limits allow it:
    # from the example below Newton puts the elbow at 4.28 rad, past the UR10e's ±π.
    q_turned = q_ref + (q_newton - q_ref + np.pi) % (2 * np.pi) - np.pi
    lo, hi = np.asarray(UR10E.q_min_rad), np.asarray(UR10E.q_max_rad)
    if ok_newton and np.all(q_turned >= lo) and np.all(q_turned <= hi):
        # Newton stops within 1e-6 m and 1e-6 rad of the pose, which near (not at) a
        # singularity leaves its joints up to ~1e-4 rad off the exact branch; another
        # branch lies tenths of a radian away.
        assert d <= float(np.linalg.norm(q_turned - q_ref)) + 1e-3


def test_ik_nearest_avoids_the_base_swing():
    # A target 0.5-0.9 rad away on each joint from the request pose: the damped Newton
    # iteration from there ends with the base turned by over 1 rad, the nearest branch
    # is the configuration the target came from.
    rng = np.random.default_rng(7)
    home = np.array([0.0, -1.9, 1.9, -1.57, -1.57, 0.0])
    swings = 0
    for _ in range(40):
        q_true = home + rng.uniform(-0.25, 0.25, 6)
        q_ref = q_true + rng.choice([-1, 1], 6) * rng.uniform(0.5, 0.9, 6)
        target = _tool_pose(q_true)
        q, ok = ik_nearest(KIN, target, q_ref, TCP)
        assert ok
        q_newton, _ = ik_pose(KIN, target, q_ref, TCP)
        swings += abs(q_newton[0] - q_ref[0]) > 1.0
        assert np.linalg.norm(q - q_ref) <= np.linalg.norm(q_newton - q_ref) + 1e-6
        assert abs(q[0] - q_ref[0]) <= 0.9 + 1e-6
    assert swings > 0  # the case this guards against occurs


def test_closed_form_ik_needs_the_ur_structure():
    from dataclasses import replace

    other = Kinematics(replace(UR10E, dh_alpha_rad=(0.0,) * 6))
    assert ur_ik_solutions(other, other.fk(np.zeros(6))) == []
    far = np.eye(4)
    far[:3, 3] = [5.0, 0.0, 0.0]  # out of reach
    assert ur_ik_solutions(KIN, far) == []
