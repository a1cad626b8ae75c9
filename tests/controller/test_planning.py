"""The handover's path (`controller.planning.HandoverPlanner`): the approach to the
hand, the resume after a stop, the hold at the release, the retreat, and the re-plans
toward a moving hand."""

from __future__ import annotations

import numpy as np
import pytest

from controller.config import ControllerConfig
from controller.planning import HandoverPlanner
from handover_core.config import parse_config
from handover_robot.kinematics import Kinematics
from handover_robot.robot import UR10E

CFG = ControllerConfig()
KIN = Kinematics(UR10E)
TCP = tuple(float(x) for x in CFG.kinematics.tcp_m)
Q0 = np.asarray(CFG.sequence.home_q_rad)


def _planner(cfg: ControllerConfig = CFG) -> HandoverPlanner:
    p = HandoverPlanner(cfg, KIN, UR10E, TCP)
    p.reset(Q0)
    return p


def _tool(q) -> np.ndarray:
    t = KIN.fk(np.asarray(q))
    return t[:3, :3] @ np.asarray(TCP) + t[:3, 3]


def _hand(dx=(0.15, 0.25, 0.05)) -> list[float]:
    return (_tool(Q0) + np.asarray(dx)).tolist()


def test_at_rest_after_a_reset():
    p = _planner()
    q_des, qd_des, qdd_des, finished = p.follower.desired_values()
    assert finished and q_des == Q0.tolist() and qd_des == [0.0] * 6 and qdd_des == [0.0] * 6
    assert p.q_target is None and p.hand_plan is None
    p.resume(Q0.tolist())  # no target: nothing to resume
    assert p.follower.desired_values()[3]


def test_the_approach_puts_the_tool_point_at_the_hand_keeping_the_orientation():
    p = _planner()
    rot = KIN.fk(Q0)[:3, :3]
    hand = _hand()
    q = Q0.tolist()
    p.approach(q, hand, rot)
    assert p.hand_plan is hand and np.array_equal(p.q_request, Q0)
    target = p.q_target
    np.testing.assert_allclose(
        _tool(target), np.asarray(hand) + CFG.sequence.handover_offset_m, atol=1e-6
    )
    np.testing.assert_allclose(KIN.fk(target)[:3, :3], rot, atol=1e-6)
    q_des, qd_des, _, finished = p.follower.desired_values()
    assert (
        not finished and q_des == pytest.approx(q, abs=1e-12) and qd_des == pytest.approx([0.0] * 6)
    )
    p.follower.s = p.follower.path.duration_s
    assert p.follower.desired_values()[0] == pytest.approx(target.tolist(), abs=1e-12)


def test_resume_hold_and_retreat_plan_from_rest():
    p = _planner()
    p.approach(Q0.tolist(), _hand(), KIN.fk(Q0)[:3, :3])
    target = p.q_target
    q_mid = (Q0 + 0.3 * (target - Q0)).tolist()
    p.resume(q_mid)  # after a stop: from where the arm stands to the same target
    assert p.q_target is target and p.follower.s == 0.0
    assert p.follower.desired_values()[0] == pytest.approx(q_mid, abs=1e-12)
    p.hold(q_mid)
    p.follower.advance(1.0, 0.2)
    np.testing.assert_allclose(p.follower.desired_values()[0], q_mid, atol=1e-12)
    p.retreat(q_mid)  # by default to where the arm was at the request
    p.follower.s = p.follower.path.duration_s
    np.testing.assert_allclose(p.follower.desired_values()[0], Q0, atol=1e-12)
    away = (Q0 + 0.2).tolist()
    cfg = parse_config(ControllerConfig, {"sequence": {"retreat_q_rad": away}})
    p = _planner(cfg)
    p.retreat(q_mid)
    p.follower.s = p.follower.path.duration_s
    np.testing.assert_allclose(p.follower.desired_values()[0], away, atol=1e-12)


def test_the_approach_follows_a_hand_that_moved_at_the_trackers_rate():
    """A re-plan when the hand moved more than `replan_distance_m` (2 cm), at most every
    `replan_min_interval_s` (0.1 s), continuous in q_des."""
    tr = CFG.trajectory
    assert (tr.replan_distance_m, tr.replan_min_interval_s) == (0.02, 0.1)
    p = _planner()
    hand = _hand()
    p.approach(Q0.tolist(), hand, KIN.fk(Q0)[:3, :3])
    p.follower.advance(1.0, 0.3)
    flange = KIN.chain(Q0.tolist())[-1]
    first = p.q_target
    p.follow(0.3, [hand[0] + 0.015, hand[1], hand[2]], Q0.tolist(), flange)  # 1.5 cm
    assert p.q_target is first
    moved = [hand[0] + 0.05, hand[1], hand[2]]
    before = p.follower.desired_values()[0]
    p.follow(0.3, moved, Q0.tolist(), flange)
    assert p.q_target is not first and p.hand_plan is moved and p.replan_t_s == 0.3
    assert p.follower.desired_values()[0] == pytest.approx(before, abs=1e-12)
    second = p.q_target
    p.follow(0.35, [moved[0] + 0.05, moved[1], moved[2]], Q0.tolist(), flange)  # too soon
    assert p.q_target is second
    p.follow(0.4, [moved[0] + 0.05, moved[1], moved[2]], Q0.tolist(), flange)
    assert p.q_target is not second
    third = p.q_target
    p.follow(0.6, None, Q0.tolist(), flange)  # the hand not tracked: nothing to follow
    assert p.q_target is third
