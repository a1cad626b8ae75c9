"""The handover sequence: request -> plan -> approach -> contact -> release -> retreat.

One `HandoverController.step` per control period (paper Algorithm 1, T_r = 2 ms):

1. watchdogs: FT data older than `ft_max_age_s`, hand tracking lost (older than
   `tracking_max_age_s`), or a non-finite input: the arm gets zero velocity and the
   gripper is never opened while one of them holds; a non-finite input latches (FAULT);
2. every new FT reading goes to the release detector (the published node fed it at
   every reading, from the start);
3. s <- s + alpha T_r; q_des, q_dot_des, q_ddot_des from the spline (path-velocity
   decomposition, s_ddot = 0); the plan is redone when the hand moved more than
   `replan_distance_m` from the hand it was planned for;
4. compliant: x_des, x_dot_des, x_ddot_des by forward kinematics, the admittance
   (paper eq. 5) and q_dot_adm = J^-1 x_dot_adm (damped least squares);
   stiff (the paper's comparison): q_dot_adm = q_dot_des + Kp (q_des - q) + Kd (...);
5. the safety layer: v_max_i = max(SSM, PFL) for each robot point, alpha from the LP,
   u = alpha q_dot_adm;
6. the gripper opens when the detector says so and the tool point is within
   `release_radius_m` of the hand (a release decided far from any hand would drop the
   object: the detector's decisions are honoured only where a hand can hold it).
"""

from __future__ import annotations

import enum
import logging
import math
from collections import deque
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from controller.admittance import (
    AdmittanceGains,
    Payload,
    admittance_acceleration,
    dead_zone,
    sensor_to_base,
)
from controller.config import ControllerConfig
from controller.kinematics import Kinematics, dls_solve, ik_pose
from controller.robot import ROBOTIQ_2F85, UR10E, GripperParams, RobotParams
from controller.safety import (
    ISO_TS_15066_BODY_REGIONS,
    HumanPoint,
    SafetyParams,
    pfl_speed_limit,
    point_limits,
    robot_effective_mass,
    speeds_towards,
    velocity_scaling_detail,
)
from controller.trajectory import PathFollower, SplinePath, quintic_duration

log = logging.getLogger(__name__)


@runtime_checkable
class ReleaseDetector(Protocol):
    """The streaming API of `handover_ml.detector.Detector` (issue 3)."""

    probability: float

    def reset(self) -> None: ...

    def push(self, wrench: np.ndarray) -> bool: ...


class Phase(str, enum.Enum):
    IDLE = "idle"
    APPROACH = "approach"
    CONTACT = "contact"
    OPENING = "opening"
    RETREAT = "retreat"
    DONE = "done"
    FAULT = "fault"


@dataclass(frozen=True)
class ControllerInput:
    """What the robot and the cell give the controller at one tick.

    `wrench` is the latest FT reading (sensor = flange frame, sensor convention) taken at
    `wrench_t_s`; `hand_pos_m` the tracked hand (base frame) seen at `hand_t_s`, or None.
    """

    t_s: float
    q: np.ndarray
    qdot: np.ndarray
    wrench: np.ndarray
    wrench_t_s: float
    hand_pos_m: np.ndarray | None
    hand_t_s: float
    request: bool = True


@dataclass
class StepOutput:
    """The command and what the controller saw while computing it."""

    qdot_cmd: np.ndarray
    gripper_open: bool
    phase: Phase
    alpha: float = 0.0
    lp_feasible: bool = True
    watchdog: str = ""
    probability: float = float("nan")
    release_decision: bool = False
    # ISO check at this tick: per-point limits and speeds towards the person.
    v_max_m_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    v_cmd_toward_m_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    v_meas_toward_m_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    f_ext_n: float = 0.0
    tcp_to_hand_m: float = float("nan")


def _finite(*arrays: np.ndarray | float | None) -> bool:
    """No NaN or inf in any of the arrays (None is skipped); one reduction per array."""
    total = 0.0
    for a in arrays:
        if a is not None:
            total += float(np.sum(a))
    return math.isfinite(total)


class HandoverController:
    """The compliant (or stiff) handover controller of one arm, at `cfg.rate_hz`."""

    def __init__(
        self,
        cfg: ControllerConfig,
        detector: ReleaseDetector,
        robot: RobotParams = UR10E,
        gripper: GripperParams = ROBOTIQ_2F85,
    ) -> None:
        self.cfg = cfg
        self.detector = detector
        self.robot = robot
        self.kin = Kinematics(robot)
        self.dt_s = cfg.dt_s
        self.tcp_m = np.asarray(cfg.kinematics.tcp_m)
        self.qd_max = np.asarray(robot.qd_max_rad_s) * cfg.limits.qd_fraction
        self.qdd_max = np.asarray(cfg.limits.qdd_max_rad_s2)
        tr = cfg.trajectory
        self._plan_qd = np.asarray(robot.qd_max_rad_s) * tr.plan_speed_fraction
        self._plan_qdd = self.qdd_max * tr.plan_accel_fraction
        adm = cfg.admittance
        self.gains = AdmittanceGains(
            np.asarray(adm.mass), np.asarray(adm.damping), np.asarray(adm.stiffness)
        )
        sc = cfg.safety
        self.region = ISO_TS_15066_BODY_REGIONS[sc.body_region]
        # The admittance works in the reaction convention (paper eq. 5's -F_ext).
        self._ft_sign = -1.0 if adm.ft_convention == "load" else 1.0
        moving_mass = float(sum(robot.link_mass_kg))
        self.safety = SafetyParams(
            max_decel_m_s2=sc.max_decel_m_s2,
            reaction_time_s=sc.reaction_time_s,
            intrusion_m=sc.intrusion_m,
            human_uncertainty_m=sc.human_uncertainty_m,
            robot_uncertainty_m=sc.robot_uncertainty_m,
            contact=sc.contact,
            contact_area_cm2=sc.contact_area_cm2,
            robot_mass_kg=robot_effective_mass(
                moving_mass, gripper.mass_kg + cfg.sequence.payload_mass_kg
            ),
        )
        # Checked points: the configured ones, then the tool point (last row).
        self._pt_links = np.asarray([p.link for p in sc.points] + [robot.n_joints])
        self._pt_offsets = np.asarray(
            [p.offset_m for p in sc.points] + [cfg.kinematics.tcp_m], dtype=float
        )
        self._pt_radii = np.asarray([p.radius_m for p in sc.points] + [sc.tool_radius_m])
        self._pfl = pfl_speed_limit(
            self.region, self.safety.robot_mass_kg, sc.contact, sc.contact_area_cm2
        )
        self.reset(np.asarray(cfg.sequence.home_q_rad))

    # ---- state -------------------------------------------------------------------------
    def reset(self, q0: np.ndarray) -> None:
        """Back to IDLE at configuration q0 (the arm at rest), detector cleared."""
        self.detector.reset()
        self.phase = Phase.IDLE
        self.follower = PathFollower(SplinePath.quintic(q0, q0, 1.0, 4))
        self.follower.s = self.follower.path.duration_s
        self.alpha = 0.0
        self.payload: Payload | None = None
        n_tare = max(1, round(self.cfg.sequence.tare_window_s * self.cfg.rate_hz))
        self._tare_buf: deque[np.ndarray] = deque(maxlen=n_tare)
        self._last_ft_t: float | None = None
        self._hand_plan: np.ndarray | None = None
        self._hand_prev: tuple[float, np.ndarray] | None = None
        self._hand_vel = np.zeros(3)
        self._phase_t0 = 0.0
        self._gripper_open = False
        self._held = False  # a watchdog held the arm: re-plan from rest when it clears
        self._q_target: np.ndarray | None = None
        self._q_request = np.array(q0, dtype=float)  # where the arm was at the request
        self._replan_t = -math.inf
        self._xdot_des_prev: tuple[float, np.ndarray] | None = None
        self._xddot_des = np.zeros(6)
        self._xdot_adm: np.ndarray | None = None  # admittance velocity state (tool twist)

    # ---- planning ----------------------------------------------------------------------
    def _target_q(self, hand: np.ndarray, q_seed: np.ndarray, rot: np.ndarray) -> np.ndarray:
        """Joint angles putting the tool point at the hand (plus the configured offset),
        keeping the flange orientation `rot` (the one at the request)."""
        target = np.eye(4)
        target[:3, :3] = rot
        target[:3, 3] = hand + np.asarray(self.cfg.sequence.handover_offset_m)
        q, ok = ik_pose(self.kin, target, q_seed, self.tcp_m)
        if not ok:
            log.debug("handover pose not reached exactly by IK; using the closest one")
        return q

    def _plan(self, q_from: np.ndarray, q_to: np.ndarray) -> None:
        tr = self.cfg.trajectory
        t = quintic_duration(q_from, q_to, self._plan_qd, self._plan_qdd, tr.min_duration_s)
        self.follower = PathFollower(SplinePath.quintic(q_from, q_to, t, tr.n_knots))
        self._q_target = q_to
        self._xdot_des_prev = None

    def _replan(self, q_to: np.ndarray) -> None:
        tr = self.cfg.trajectory
        self.follower.replan(q_to, self._plan_qd, self._plan_qdd, tr.min_duration_s, tr.n_knots)
        self._q_target = q_to
        self._xdot_des_prev = None

    def _set_phase(self, phase: Phase, t_s: float) -> None:
        if phase is not self.phase:
            log.debug("t=%.3f s: %s -> %s", t_s, self.phase.value, phase.value)
        self.phase = phase
        self._phase_t0 = t_s

    # ---- one tick ----------------------------------------------------------------------
    def step(self, inp: ControllerInput) -> StepOutput:
        seq = self.cfg.sequence
        zero = np.zeros(self.kin.n)
        if self.phase is Phase.FAULT:
            return StepOutput(zero, self._gripper_open, Phase.FAULT, watchdog="fault")
        if not _finite(inp.q, inp.qdot, inp.wrench, inp.hand_pos_m, inp.t_s):
            log.warning("t=%.3f s: non-finite input: stopping (FAULT)", inp.t_s)
            self._set_phase(Phase.FAULT, inp.t_s)
            return StepOutput(zero, self._gripper_open, Phase.FAULT, watchdog="nan")

        # New FT readings go to the detector, each once.
        decision = False
        fresh_ft = inp.t_s - inp.wrench_t_s <= seq.ft_max_age_s
        if self._last_ft_t is None or inp.wrench_t_s > self._last_ft_t:
            decision = bool(self.detector.push(np.asarray(inp.wrench, dtype=float)))
            self._last_ft_t = inp.wrench_t_s
        prob = float(getattr(self.detector, "probability", float("nan")))

        tracked = inp.hand_pos_m is not None and inp.t_s - inp.hand_t_s <= seq.tracking_max_age_s
        hand = np.asarray(inp.hand_pos_m, dtype=float) if tracked else None
        self._update_hand_velocity(inp.t_s, inp.hand_t_s, hand)

        frames = self.kin.frames(inp.q)
        rot = frames[-1][:3, :3]
        tcp = rot @ self.tcp_m + frames[-1][:3, 3]
        dist = math.dist(hand.tolist(), tcp.tolist()) if hand is not None else float("nan")

        # Phase logic that does not need the motion.
        if self.phase is Phase.IDLE:
            self._tare_buf.append(self._ft_sign * np.asarray(inp.wrench, dtype=float))
            if inp.request and tracked and fresh_ft:
                adm = self.cfg.admittance
                # The median over the last `tare_window_s`: an impact or a bump while
                # the arm waits (up to 0.4 s here) must not become the sensor's offset.
                self.payload = Payload.tare(
                    np.median(self._tare_buf, axis=0), rot, adm.payload_mass_kg, adm.payload_com_m
                )
                self._q_request = np.array(inp.q, dtype=float)
                q_to = self._target_q(hand, inp.q, rot)
                self._plan(inp.q, q_to)
                self._hand_plan = hand
                self._set_phase(Phase.APPROACH, inp.t_s)
            else:
                return StepOutput(zero, False, Phase.IDLE, probability=prob, tcp_to_hand_m=dist)
        if self.phase is Phase.DONE:
            return StepOutput(zero, self._gripper_open, Phase.DONE, probability=prob)

        watchdog = ""
        if not fresh_ft:
            watchdog = "ft_stale"
        elif not tracked and self.phase in (Phase.APPROACH, Phase.CONTACT):
            watchdog = "tracking_lost"
        if watchdog:
            self.alpha = 0.0
            self._held = True
            self._xdot_adm = None
            return StepOutput(
                zero,
                self._gripper_open,
                self.phase,
                watchdog=watchdog,
                probability=prob,
                tcp_to_hand_m=dist,
            )
        if self._held:
            # Resume from rest where the arm stopped: a new plan to the same target.
            self._held = False
            if self._q_target is not None:
                self._plan(inp.q, self._q_target)

        # Release: the detector's decision, honoured only near the hand.
        if (
            self.phase in (Phase.APPROACH, Phase.CONTACT)
            and decision
            and hand is not None
            and dist <= seq.release_radius_m
        ):
            self._gripper_open = True
            self._set_phase(Phase.OPENING, inp.t_s)
            self._plan(inp.q, inp.q)  # hold where the release happened
        if self.phase is Phase.OPENING and inp.t_s - self._phase_t0 >= seq.open_duration_s:
            q_ret = (
                np.asarray(seq.retreat_q_rad) if seq.retreat_q_rad is not None else self._q_request
            )
            self._plan(inp.q, q_ret)
            self._set_phase(Phase.RETREAT, inp.t_s)

        # Re-plan when the hand moved, during the approach only: once the object is at
        # the hand, the hand that holds it moves with it, and following it would turn
        # the admittance's stiffness off. At most every `replan_min_interval_s` (a hand
        # tracker's rate; each plan costs an IK and a spline).
        tr = self.cfg.trajectory
        if (
            self.phase is Phase.APPROACH
            and hand is not None
            and self._hand_plan is not None
            and inp.t_s - self._replan_t >= tr.replan_min_interval_s
            and math.dist(hand.tolist(), self._hand_plan.tolist()) > tr.replan_distance_m
        ):
            q_seed = self._q_target if self._q_target is not None else inp.q
            self._replan(self._target_q(hand, q_seed, rot))
            self._hand_plan = hand
            self._replan_t = inp.t_s

        # Path-velocity decomposition: s advanced by the last alpha (Algorithm 1, line 1).
        self.follower.advance(self.alpha, self.dt_s)
        q_des, qd_des, qdd_des, finished = self.follower.desired()
        if self.phase is Phase.APPROACH and finished and dist <= seq.arrive_tolerance_m:
            self._set_phase(Phase.CONTACT, inp.t_s)
        if self.phase is Phase.RETREAT and finished:
            self._set_phase(Phase.DONE, inp.t_s)
            return StepOutput(zero, self._gripper_open, Phase.DONE, probability=prob)

        # Checked points at q; the last is the tool point, whose Jacobian the admittance uses.
        pts, jvs = self._points(frames)
        f_ext = np.zeros(6)
        if self.cfg.mode == "compliant":
            j_tool = np.empty((6, self.kin.n))
            j_tool[:3] = jvs[-1]
            j_tool[3:] = frames[:-1, :3, 2].T
            qdot_adm, f_ext = self._admittance(inp, frames, j_tool, q_des, qd_des, qdd_des)
        else:
            st = self.cfg.stiff
            qdot_adm = qd_des + st.kp_per_s * (q_des - inp.q) + st.kd * (qd_des - inp.qdot)

        # Safety layer.
        humans = []
        if hand is not None:
            humans.append(
                HumanPoint(
                    hand, self._hand_vel, self.cfg.safety.hand_radius_m, self.region, self._pfl
                )
            )
        lim = point_limits(pts, self._pt_radii, humans, self.safety)
        # Speeds towards the person of the admittance command and of the measured motion.
        toward = speeds_towards(lim.directions, jvs @ np.stack((qdot_adm, inp.qdot), axis=1))
        jr_qdot_adm = toward[:, 0]
        finite_lim = np.isfinite(lim.v_max_m_s)
        res = velocity_scaling_detail(
            jr_qdot_adm[finite_lim],
            lim.v_max_m_s[finite_lim],
            qdot_adm,
            inp.qdot,
            self.qd_max,
            self.qdd_max,
            self.dt_s,
        )
        u = res.alpha * qdot_adm
        if not _finite(u):  # belt and braces: never send a non-finite command
            self._set_phase(Phase.FAULT, inp.t_s)
            return StepOutput(zero, self._gripper_open, Phase.FAULT, watchdog="nan")
        self.alpha = res.alpha
        return StepOutput(
            u,
            self._gripper_open,
            self.phase,
            alpha=res.alpha,
            lp_feasible=res.feasible,
            probability=prob,
            release_decision=decision,
            v_max_m_s=lim.v_max_m_s,
            v_cmd_toward_m_s=res.alpha * jr_qdot_adm,
            v_meas_toward_m_s=toward[:, 1],
            f_ext_n=math.hypot(*f_ext[:3].tolist()),
            tcp_to_hand_m=dist,
        )

    # ---- pieces ------------------------------------------------------------------------
    def _update_hand_velocity(self, t_s: float, hand_t_s: float, hand: np.ndarray | None) -> None:
        """First-order filtered finite difference of the tracked hand position."""
        if hand is None:
            self._hand_prev = None
            self._hand_vel = np.zeros(3)
            return
        if self._hand_prev is not None and hand_t_s > self._hand_prev[0]:
            dt = hand_t_s - self._hand_prev[0]
            raw = (hand - self._hand_prev[1]) / dt
            a = dt / (self.cfg.safety.hand_speed_filter_s + dt)
            self._hand_vel = self._hand_vel + a * (raw - self._hand_vel)
        if self._hand_prev is None or hand_t_s > self._hand_prev[0]:
            self._hand_prev = (hand_t_s, hand)

    def _points(self, frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Positions (m, 3) and linear Jacobians (m, 3, n) of the checked robot points."""
        return self.kin.point_jacobians(frames, self._pt_links, self._pt_offsets)

    def _admittance(
        self,
        inp: ControllerInput,
        frames: np.ndarray,
        j_cur: np.ndarray,
        q_des: np.ndarray,
        qd_des: np.ndarray,
        qdd_des: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Paper eq. 5-6: q_dot_adm from the admittance around the desired tool motion."""
        kin, tcp = self.kin, self.tcp_m
        kc = self.cfg.kinematics
        t_cur = frames[-1].copy()
        t_cur[:3, 3] = t_cur[:3, :3] @ tcp + t_cur[:3, 3]
        if self._xdot_adm is None:  # (re)start: the admittance starts at the arm's velocity
            self._xdot_adm = j_cur @ inp.qdot
        xdot = self._xdot_adm

        fr_des = kin.frames(q_des)
        t_des = fr_des[-1].copy()
        t_des[:3, 3] = t_des[:3, :3] @ tcp + t_des[:3, 3]
        j_des = kin.tool_jacobian(fr_des, tcp)
        xdot_des = j_des @ qd_des
        # x_ddot_des = J q''_des + J_dot q'_des = d(J q'_des)/ds (s_ddot = 0, s_dot = 1): the
        # difference of x_dot_des between the last two values of s; on the first tick of
        # a path only J q''_des is known, and where s did not move the last value holds.
        s_now = self.follower.s
        if self._xdot_des_prev is None:
            self._xddot_des = j_des @ qdd_des
        elif s_now > self._xdot_des_prev[0]:
            self._xddot_des = (xdot_des - self._xdot_des_prev[1]) / (s_now - self._xdot_des_prev[0])
        self._xdot_des_prev = (s_now, xdot_des)
        xddot_des = self._xddot_des

        f_ext = np.zeros(6)
        if self.payload is not None:
            rot = frames[-1][:3, :3]
            contact = self.payload.contact_wrench(self._ft_sign * inp.wrench, rot)
            f_ext = sensor_to_base(contact, rot, tcp)
            adm = self.cfg.admittance
            f_ext = dead_zone(f_ext, adm.dead_zone_force_n, adm.dead_zone_torque_nm)
        xddot = admittance_acceleration(self.gains, t_cur, t_des, xdot, xdot_des, xddot_des, f_ext)
        # Euler over T_r. The state is the admittance's own velocity, not the measured one:
        # the arm runs at alpha x_dot_adm, and feeding that back would make any lasting
        # alpha < 1 compound tick after tick (x_dot_adm = alpha x_dot_adm + T_r x_ddot
        # settles only with a tracking error of (1 - alpha) x_dot_adm M / (K T_r)).
        xdot_adm = xdot + xddot * self.dt_s
        self._xdot_adm = xdot_adm
        qdot_adm = dls_solve(j_cur, xdot_adm, kc.dls_eps, kc.dls_lambda_max)
        return qdot_adm, f_ext
