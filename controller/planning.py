"""The handover's path: Algorithm 1's "Plan Trajectory" and "Spline Interpolation".

A quintic from the arm's configuration to the handover configuration (inverse
kinematics of the tool point at the tracked hand plus `sequence.handover_offset_m`, the
branch nearest the arm), its duration from `trajectory.plan_speed_fraction` of the joint
speed limits and `plan_accel_fraction` of the acceleration limits, sampled at
`n_knots` and interpolated by a cubic spline (`controller.trajectory`). While the arm
approaches, the plan follows the hand; it holds where the release happened and then
retreats.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence

import numpy as np

from controller.config import ControllerConfig
from controller.trajectory import PathFollower, SplinePath, quintic_duration
from handover_robot.kinematics import Kinematics, Vec3, frame_matrix, ik_nearest
from handover_robot.robot import RobotParams

log = logging.getLogger(__name__)


class HandoverPlanner:
    """The path the arm follows (`follower`), where it goes and where it came from."""

    def __init__(
        self, cfg: ControllerConfig, kin: Kinematics, robot: RobotParams, tcp_m: Vec3
    ) -> None:
        tr, seq = cfg.trajectory, cfg.sequence
        self.kin = kin
        self.tcp_m = tcp_m
        self.offset_m = np.asarray(seq.handover_offset_m)
        self.retreat_q = None if seq.retreat_q_rad is None else np.asarray(seq.retreat_q_rad)
        self.plan_qd = np.asarray(robot.qd_max_rad_s) * tr.plan_speed_fraction
        self.plan_qdd = np.asarray(cfg.limits.qdd_max_rad_s2) * tr.plan_accel_fraction
        self.min_duration_s = tr.min_duration_s
        self.n_knots = tr.n_knots
        self.replan_distance_m = tr.replan_distance_m
        self.replan_min_interval_s = tr.replan_min_interval_s
        self.reset(np.zeros(kin.n))

    def reset(self, q0: np.ndarray) -> None:
        """At rest at q0: a path that has ended there, no target."""
        self.follower = PathFollower(SplinePath.quintic(q0, q0, 1.0, 4))
        self.follower.s = self.follower.path.duration_s
        self.q_target: np.ndarray | None = None
        self.q_request = np.array(q0, dtype=float)  # where the arm was at the request
        self.hand_plan: list[float] | None = None  # the hand the approach is planned for
        self.replan_t_s = -math.inf

    def target_q(self, hand: np.ndarray, q_seed: np.ndarray, rot: np.ndarray) -> np.ndarray:
        """Joint angles putting the tool point at the hand (plus the configured offset),
        keeping the flange orientation `rot`: of all IK solutions the one nearest `q_seed`
        (`ik_nearest`), so the arm takes the short way."""
        target = np.eye(4)
        target[:3, :3] = rot
        target[:3, 3] = hand + self.offset_m
        q, ok = ik_nearest(self.kin, target, q_seed, self.tcp_m)
        if not ok:
            log.debug("handover pose not reached exactly by IK; using the closest one")
        return q

    def plan(self, q_from: np.ndarray, q_to: np.ndarray) -> None:
        """A new quintic from rest at `q_from` to rest at `q_to`."""
        t = quintic_duration(q_from, q_to, self.plan_qd, self.plan_qdd, self.min_duration_s)
        self.follower = PathFollower(SplinePath.quintic(q_from, q_to, t, self.n_knots))
        self.q_target = q_to

    def replan(self, q_to: np.ndarray) -> None:
        """A new quintic to `q_to` from the current path state (`PathFollower.replan`)."""
        self.follower.replan(q_to, self.plan_qd, self.plan_qdd, self.min_duration_s, self.n_knots)
        self.q_target = q_to

    def approach(self, q: list[float], hand: list[float], rot: np.ndarray) -> None:
        """At the request: plan from `q` to the hand, the flange keeping `rot`."""
        q_arr = np.array(q)
        self.q_request = q_arr.copy()
        self.plan(q_arr, self.target_q(np.array(hand), q_arr, rot))
        self.hand_plan = hand

    def resume(self, q: list[float]) -> None:
        """After a stop: a new plan from rest at `q` to the same target."""
        if self.q_target is not None:
            self.plan(np.array(q), self.q_target)

    def hold(self, q: list[float]) -> None:
        """Stay at `q` (where the release happened)."""
        self.plan(np.array(q), np.array(q))

    def retreat(self, q: list[float]) -> None:
        """Back to `sequence.retreat_q_rad`, or to the pose at the request."""
        q_ret = self.retreat_q if self.retreat_q is not None else self.q_request
        self.plan(np.array(q), q_ret)

    def follow(
        self, t_s: float, hand: list[float] | None, q: list[float], flange: Sequence[float]
    ) -> None:
        """Re-plan toward the hand when it moved more than `replan_distance_m` from the
        hand planned for, at most every `replan_min_interval_s` (a hand tracker's rate;
        each plan costs an IK and a spline).

        The IK branch is the one nearest where the arm is now: a target first planned for
        the hand far away (at the start of its reach) does not fix the branch for good.
        The orientation is the flange's now: a re-plan moves the tool, it does not turn
        it back."""
        if (
            hand is not None
            and self.hand_plan is not None
            and t_s - self.replan_t_s >= self.replan_min_interval_s
            and math.dist(hand, self.hand_plan) > self.replan_distance_m
        ):
            rot = frame_matrix(flange)[:3, :3]  # type: ignore[arg-type]
            self.replan(self.target_q(np.array(hand), np.array(q), rot))
            self.hand_plan = hand
            self.replan_t_s = t_s
