"""The handover sequence: request -> plan -> approach -> contact -> release -> retreat.

One `HandoverController.step` per control period (paper Algorithm 1, T_r = 2 ms):

1. watchdogs: FT data older than `ft_max_age_s`, hand tracking lost (older than
   `tracking_max_age_s`), an input stamped ahead of the tick's time by more than
   `stamp_skew_max_s` (invalid: as if missing; `ft_future_stamp`,
   `tracking_future_stamp`), or a non-finite input: the arm gets zero velocity and the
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
6. the gripper opens when the detector says so, the tool point is within
   `release_radius_m` of the hand (a release decided far from any hand would drop the
   object: the detector's decisions are honoured only where a hand can hold it), and
   the external force on the tool (the reading less the tare and the payload's
   weight) is at least `release_min_force_n` (a hand pulls when it takes the tool; a
   decision with no force behind it is an impact that has passed or a hand that let
   go).
"""

from __future__ import annotations

import enum
import logging
import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import NamedTuple, Protocol, runtime_checkable

import numpy as np

from controller.admittance import (
    AdmittanceGains,
    Payload,
    admittance_acceleration_values,
    dead_zone_values,
    sensor_to_base_values,
)
from controller.config import ControllerConfig
from controller.coverage import (
    PersonPart,
    RobotCapsule,
    arm_capsules,
    capsule_ends,
    end_speed_bounds,
    pair_rows,
    row_speed,
)
from controller.safety import (
    ISO_TS_15066_BODY_REGIONS,
    BodyRegion,
    SafetyParams,
    joint_stop_time_s,
    pfl_speed_limit,
    robot_effective_mass,
    ssm_limit,
    velocity_scaling_values,
)
from controller.trajectory import PathFollower, SplinePath, quintic_duration
from handover_core.units import NS_PER_S
from handover_robot.kinematics import (
    Frame,
    Kinematics,
    Vec3,
    dls_solve_fast,
    frame_matrix,
    ik_nearest,
    point_in_frame,
    point_jacobian_rows,
    point_velocity,
    quaternion_error_values,
    quaternion_from_axes,
    twist_sums,
)
from handover_robot.robot import ROBOTIQ_2F85, UR10E, GripperParams, RobotParams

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


class ControllerInput(NamedTuple):
    """What the robot and the cell give the controller at one tick (immutable; a
    NamedTuple: one is built every 2 ms, and a frozen dataclass costs several us).

    `wrench` is the latest FT reading (sensor = flange frame, sensor convention) taken at
    `wrench_t_s`; `hand_pos_m` the tracked hand (base frame) seen at `hand_t_s`, or None;
    `body_m` the person's other tracked points (`safety.tracked_points[1:]`, base frame)
    seen at `hand_t_s` too, or None (not tracked).
    """

    t_s: float
    q: np.ndarray
    qdot: np.ndarray
    wrench: np.ndarray
    wrench_t_s: float
    hand_pos_m: np.ndarray | None
    hand_t_s: float
    request: bool = True
    body_m: Sequence[np.ndarray] | None = None
    # FT readings between the last tick's and `wrench`, oldest first, as (t_s, wrench):
    # a node that fell behind the sensor still gives the detector every reading (its
    # window is the last 500 readings, not the last 500 ticks it computed).
    earlier_wrenches: Sequence[tuple[float, Sequence[float]]] = ()


@dataclass(slots=True)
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
    # ISO check at this tick, one entry per row of the LP (a pair of a robot capsule and
    # a person part, or a capsule's end while the person is not tracked): the limits and
    # the speeds they bound.
    v_max_m_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    v_cmd_toward_m_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    v_meas_toward_m_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    # Their largest excesses (speed towards the person minus its limit; -inf: no point
    # checked): measured, at row `iso_point` (the first of the largest), and commanded.
    iso_excess_m_s: float = -math.inf
    iso_point: int = -1
    cmd_excess_m_s: float = -math.inf
    f_ext_n: float = 0.0
    tcp_to_hand_m: float = float("nan")


def stamp_ns(t_s: float) -> int:
    """A time as a ROS 2 stamp counts it: whole nanoseconds."""
    return round(t_s * NS_PER_S)


def tick_time_s(ns: int) -> float:
    """The controller's time from a stamp (ns since the controller's reset).

    The one clock rule of the closed loop and the live node: `replay` gives the
    controller its simulated times through a stamp (`tick_time_s(stamp_ns(t))`), as
    `control` gets them from the wire's header stamps, so that both run the same
    arithmetic (a last-bit difference in a time grows, through the person's contacts,
    into a different episode). Counted from the reset, the times stay small: a wall-clock
    stamp of ~1.7e9 s as a float resolves only 0.24 us.
    """
    return ns / NS_PER_S


def _floats(x: np.ndarray | Sequence[float]) -> list[float]:
    """A 1-D float vector as a list of Python floats (the 500 Hz path works on floats)."""
    if type(x) is np.ndarray and x.dtype == np.float64 and x.ndim == 1:
        return x.tolist()
    return np.asarray(x, dtype=float).ravel().tolist()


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
        # The admittance works in the reaction convention (paper eq. 5's -F_ext).
        self._ft_sign = -1.0 if adm.ft_convention == "load" else 1.0
        moving_mass = float(sum(robot.link_mass_kg))
        self.safety = SafetyParams(
            max_decel_m_s2=sc.max_decel_m_s2,
            reaction_time_s=cfg.reaction_time_s,
            intrusion_m=sc.intrusion_m,
            human_uncertainty_m=sc.human_uncertainty_m,
            robot_uncertainty_m=sc.robot_uncertainty_m,
            contact=sc.contact,
            contact_area_cm2=sc.tool_contact_area_cm2,
            robot_mass_kg=robot_effective_mass(
                moving_mass, gripper.mass_kg + cfg.sequence.payload_mass_kg
            ),
            stop_time_limit_s=(
                None
                if sc.stopping_limits is None
                else sc.stopping_limits.time_s + sc.stopping_limits.time_tolerance_s
            ),
            stop_distance_limit_m=(
                None
                if sc.stopping_limits is None
                else sc.stopping_limits.distance_m + sc.stopping_limits.distance_tolerance_m
            ),
        )
        self.capsules, self.parts = self._coverage(robot)
        # The person not tracked: every point's speed within the smallest PFL speed of
        # the regions the arm can reach (contact anywhere on the body stays within limits).
        self.fallback_m_s = min(
            self._pfl(ISO_TS_15066_BODY_REGIONS[r], None)
            for r in (sc.fallback_regions or tuple(ISO_TS_15066_BODY_REGIONS))
        )
        # Every parameter of the 500 Hz path as plain floats, read once here.
        self._tcp_l: Vec3 = tuple(float(x) for x in cfg.kinematics.tcp_m)  # type: ignore[assignment]
        self._qdd_l: list[float] = self.qdd_max.tolist()
        self._qd_max_l: list[float] = self.qd_max.tolist()
        # q_ddot_max dt: the acceleration constraint per period (the LP's, paper eq. 7).
        self._acc_l: list[float] = (self.qdd_max * self.dt_s).tolist()
        self._speed_keep = 1.0 - cfg.safety.speed_margin
        self._vh_unmeasured = cfg.safety.unmeasured_human_speed_m_s
        self._pfl_relative = cfg.safety.pfl_on_relative_speed
        # The most periods a late tick bridges (`_periods_since`): the FT watchdog's age.
        self._max_periods = max(1, math.floor(cfg.sequence.ft_max_age_s / self.dt_s + 1e-9))
        self._gains_l = (
            self.gains.mass.tolist(),
            self.gains.damping.tolist(),
            self.gains.stiffness.tolist(),
        )
        self.reset(np.asarray(cfg.sequence.home_q_rad))

    def _pfl(self, region: BodyRegion, part_area_cm2: float | None) -> float:
        """The PFL speed of `region` for this arm: the force capped by the pressure on the
        smaller of the tool's contact face and the part's own patch."""
        area = self.safety.contact_area_cm2
        if part_area_cm2 is not None and area is not None:
            area = min(area, part_area_cm2)
        return pfl_speed_limit(region, self.safety.robot_mass_kg, self.safety.contact, area)

    def _coverage(self, robot: RobotParams) -> tuple[list[RobotCapsule], list[PersonPart]]:
        """The arm's and tool's capsules and the person's parts, from the config."""
        sc = self.cfg.safety
        caps = arm_capsules(robot, sc.link_radii_m)
        caps += [
            RobotCapsule(c.name, robot.n_joints, c.a_m, c.b_m, c.radius_m) for c in sc.tool_capsules
        ]
        index = {name: i for i, name in enumerate(sc.tracked_points)}
        parts = [
            PersonPart(
                p.name,
                tuple(index[x] for x in p.points),
                p.radius_m,
                p.body_region,
                self._pfl(ISO_TS_15066_BODY_REGIONS[p.body_region], p.contact_area_cm2),
            )
            for p in sc.person_parts
        ]
        return caps, parts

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
        self._last_ft_t: float | None = None  # stamp of the last reading that arrived
        self._valid_ft_t: float | None = None  # ... and of the last one accepted
        self._ft_prev: list[float] | None = None  # the last accepted reading
        self._ft_rejected_run = 0
        self.ft_rejected = 0  # readings dropped as implausible since the reset
        self.ft_future = 0  # readings dropped as stamped ahead of the tick since the reset
        self._ft_future_seen = False  # one was, since the last accepted reading
        self._person_why = "tracking_lost"  # why the person is not tracked (`_tracked_person`)
        self._hand_plan: list[float] | None = None
        # The tracked points' last (stamp, positions) and their filtered velocities.
        self._person_prev: tuple[float, list[Vec3]] | None = None
        self._person_vel: list[Vec3] = []
        # The stamp of the first frame since the person was (re)acquired (None: no
        # difference yet): until the filter has differenced frames spanning its time
        # constant, the person is assumed to approach at `unmeasured_human_speed_m_s`.
        self._person_vel_t0: float | None = None
        self._person_vel_t: float = -math.inf  # the stamp of the last difference
        self._phase_t0 = 0.0
        self._gripper_open = False
        self._held = False  # a watchdog held the arm: re-plan from rest when it clears
        self._tick_t: float | None = None  # the last tick's time
        self._step_dt_s = self.dt_s  # the periods since it (`_periods_since`)
        self._q_target: np.ndarray | None = None
        self._q_request = np.array(q0, dtype=float)  # where the arm was at the request
        self._replan_t = -math.inf
        self._xdot_des_prev: tuple[float, list[float]] | None = None
        self._xddot_des = [0.0] * 6
        self._xdot_adm: list[float] | None = None  # admittance velocity state (tool twist)
        # (q_des, q'_des, (frames, tool point, quaternion, twist)) of the last desired pose.
        self._desired: tuple[list[float], list[float], tuple] | None = None

    @property
    def gripper_open(self) -> bool:
        """Whether the controller has commanded the gripper open."""
        return self._gripper_open

    # ---- planning ----------------------------------------------------------------------
    def _target_q(self, hand: np.ndarray, q_seed: np.ndarray, rot: np.ndarray) -> np.ndarray:
        """Joint angles putting the tool point at the hand (plus the configured offset),
        keeping the flange orientation `rot`: of all IK solutions the one nearest `q_seed`
        (`ik_nearest`), so the arm takes the short way. The first plan keeps the
        orientation at the request, a re-plan the one the flange has then."""
        target = np.eye(4)
        target[:3, :3] = rot
        target[:3, 3] = hand + np.asarray(self.cfg.sequence.handover_offset_m)
        q, ok = ik_nearest(self.kin, target, q_seed, self.tcp_m)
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
        """One control tick: the sequence, the motion and the safety scaling."""
        seq = self.cfg.sequence
        n = self.kin.n
        if self.phase is Phase.FAULT:
            return StepOutput(np.zeros(n), self._gripper_open, Phase.FAULT, watchdog="fault")
        q, qdot, wrench = _floats(inp.q), _floats(inp.qdot), _floats(inp.wrench)
        hand_in = None if inp.hand_pos_m is None else _floats(inp.hand_pos_m)
        if not self._inputs_finite(inp, q, qdot, hand_in):
            return StepOutput(np.zeros(n), self._gripper_open, Phase.FAULT, watchdog="nan")
        self._step_dt_s = self._periods_since(inp.t_s) * self.dt_s
        reading = self._take_reading(inp, wrench)
        if reading is None:
            return StepOutput(
                np.zeros(n), self._gripper_open, Phase.FAULT, watchdog="detector_error"
            )
        decision, accepted = reading
        # Fresh: not older than the watchdog's age, and not ahead of this tick (a clock
        # that went back makes the last reading one from the future).
        fresh_ft = (
            self._valid_ft_t is not None
            and -seq.stamp_skew_max_s <= inp.t_s - self._valid_ft_t <= seq.ft_max_age_s
        )
        # The admittance acts on the last accepted reading (zero before the first).
        wrench = self._ft_prev if self._ft_prev is not None else [0.0] * 6
        prob = float(getattr(self.detector, "probability", float("nan")))

        person = self._tracked_person(inp, hand_in)
        hand = hand_in if person is not None else None
        self._update_person_velocity(inp.hand_t_s, person)

        frames = self.kin.chain(q)
        flange = frames[-1]
        tcp = point_in_frame(flange, self._tcp_l)
        dist = math.dist(hand, tcp) if hand is not None else float("nan")

        if self.phase is Phase.IDLE and not self._start_on_request(
            inp, q, flange, hand, fresh_ft, accepted
        ):
            return StepOutput(np.zeros(n), False, Phase.IDLE, probability=prob, tcp_to_hand_m=dist)
        if self.phase is Phase.DONE:
            return StepOutput(np.zeros(n), self._gripper_open, Phase.DONE, probability=prob)
        watchdog = self._watchdog(fresh_ft, hand)
        if watchdog:
            return StepOutput(
                np.zeros(n),
                self._gripper_open,
                self.phase,
                watchdog=watchdog,
                probability=prob,
                tcp_to_hand_m=dist,
            )
        self._advance_sequence(inp.t_s, q, flange, hand, dist, decision, wrench)

        # Path-velocity decomposition: s advanced by the last alpha (Algorithm 1, line 1).
        # Ticks a late node skipped were periods the arm ran its last command through:
        # the path's time advances by them (else it lags the arm, and the admittance's
        # pull back to it slows every handover that the node falls behind in).
        self.follower.advance(self.alpha, self._step_dt_s)
        q_des, qd_des, qdd_des, finished = self.follower.desired_values()
        if self.phase is Phase.APPROACH and finished and dist <= seq.arrive_tolerance_m:
            self._set_phase(Phase.CONTACT, inp.t_s)
        if self.phase is Phase.RETREAT and finished:
            self._set_phase(Phase.DONE, inp.t_s)
            return StepOutput(np.zeros(n), self._gripper_open, Phase.DONE, probability=prob)

        sums_meas = twist_sums(frames, qdot)
        f_ext = (0.0, 0.0, 0.0)
        if self.cfg.mode == "compliant":
            qdot_adm, f_ext = self._admittance(
                frames, tcp, sums_meas[n], qdot, wrench, q_des, qd_des, qdd_des
            )
        else:
            qdot_adm = self._stiff_command(q, qdot, q_des, qd_des)
        out = self._scaled(inp.t_s, frames, qdot, sums_meas, qdot_adm, person)
        if out is None:
            return StepOutput(np.zeros(n), self._gripper_open, Phase.FAULT, watchdog="nan")
        out.probability = prob
        out.release_decision = decision
        out.f_ext_n = math.hypot(f_ext[0], f_ext[1], f_ext[2])
        out.tcp_to_hand_m = dist
        return out

    def _periods_since(self, t_s: float) -> int:
        """Control periods since the last tick: 1 at the first, and where ticks come one
        period apart; more where a node fell behind and skipped joint states, up to the
        FT watchdog's age (`sequence.ft_max_age_s`): a longer gap is not bridged."""
        last, self._tick_t = self._tick_t, t_s
        if last is None:
            return 1
        return min(max(round((t_s - last) / self.dt_s), 1), self._max_periods)

    def _inputs_finite(
        self,
        inp: ControllerInput,
        q: list[float],
        qdot: list[float],
        hand_in: list[float] | None,
    ) -> bool:
        """False (and FAULT, latched) when a joint value, the time or a tracked point is
        not finite."""
        total = sum(q) + sum(qdot) + inp.t_s
        if hand_in is not None:
            total += sum(hand_in)
        if inp.body_m is not None:
            total += float(np.sum(inp.body_m))
        if not math.isfinite(total):
            log.warning("t=%.3f s: non-finite input: stopping (FAULT)", inp.t_s)
            self._set_phase(Phase.FAULT, inp.t_s)
            return False
        return True

    def _take_reading(self, inp: ControllerInput, wrench: list[float]) -> tuple[bool, bool] | None:
        """A new FT reading goes to the detector, once; an implausible one is dropped as
        a lost packet, and the FT watchdog counts from the last accepted one.

        Returns (the detector's release decision, whether a reading was accepted now),
        or None when the detector failed (FAULT)."""
        decision = False
        for t_s, earlier in inp.earlier_wrenches:
            got = self._one_reading(inp.t_s, t_s, _floats(earlier))
            if got is None:
                return None
            decision = decision or got[0]  # a decision reading among them counts
        got = self._one_reading(inp.t_s, inp.wrench_t_s, wrench)
        return None if got is None else (decision or got[0], got[1])

    def _one_reading(
        self, tick_s: float, t_s: float, wrench: list[float]
    ) -> tuple[bool, bool] | None:
        """One reading taken at `t_s` (`_take_reading`): (decision, accepted), None on a
        detector failure. A reading not newer than the last one is not given again; one
        stamped ahead of the tick by more than `stamp_skew_max_s` is dropped, and does not
        become the stamp the next readings must be newer than (a single stamp 100 s ahead
        would otherwise drop every reading for 100 s while it kept the watchdog quiet)."""
        if t_s - tick_s > self.cfg.sequence.stamp_skew_max_s:
            self.ft_future += 1
            self._ft_future_seen = True
            if self.ft_future == 1:
                log.warning(
                    "t=%.3f s: FT reading stamped %.3f s ahead of the tick: dropped",
                    tick_s,
                    t_s - tick_s,
                )
            return False, False
        if self._last_ft_t is not None and t_s <= self._last_ft_t:
            return False, False
        self._last_ft_t = t_s
        if not self._plausible(wrench):
            return False, False
        self._valid_ft_t = t_s
        self._ft_future_seen = False
        try:
            return bool(self.detector.push(np.array(wrench, dtype=float))), True
        except Exception as err:  # noqa: BLE001 - any detector failure stops the arm
            log.error(
                "t=%.3f s: the detector failed (%s: %s): stopping (FAULT)",
                tick_s,
                type(err).__name__,
                err,
            )
            self._set_phase(Phase.FAULT, tick_s)
            return None

    def _stiff_command(
        self, q: list[float], qdot: list[float], q_des: list[float], qd_des: list[float]
    ) -> list[float]:
        """The paper's comparison, a stiff joint PD around the path:
        q_dot_des + Kp (q_des - q) + Kd (q_dot_des - q_dot)."""
        st = self.cfg.stiff
        kp, kd = st.kp_per_s, st.kd
        return [
            vd + kp * (qd_ - qq) + kd * (vd - v)
            for qd_, vd, qq, v in zip(q_des, qd_des, q, qdot, strict=True)
        ]

    def _start_on_request(
        self,
        inp: ControllerInput,
        q: list[float],
        flange: Sequence[float],
        hand: list[float] | None,
        fresh_ft: bool,
        accepted: bool,
    ) -> bool:
        """While idle: tare the sensor's history; on a request with the hand tracked and
        fresh FT data, plan the approach (True: the handover starts)."""
        if accepted:
            self._tare_buf.append(self._ft_sign * np.asarray(inp.wrench, dtype=float))
        if not (inp.request and hand is not None and fresh_ft):
            return False
        adm = self.cfg.admittance
        rot = frame_matrix(flange)[:3, :3]
        # The median over the last `tare_window_s`: an impact or a bump while the arm
        # waits (up to 0.4 s here) must not become the sensor's offset.
        self.payload = Payload.tare(
            np.median(self._tare_buf, axis=0), rot, adm.payload_mass_kg, adm.payload_com_m
        )
        q_arr = np.array(q)
        self._q_request = q_arr.copy()
        q_to = self._target_q(np.array(hand), q_arr, rot)
        self._plan(q_arr, q_to)
        self._hand_plan = hand
        self._set_phase(Phase.APPROACH, inp.t_s)
        return True

    def external_force_n(self, flange: Sequence[Sequence[float]], wrench: Sequence[float]) -> float:
        """|f| of the external force on the tool (N): the sensor reading `wrench` less the
        tare and the payload's weight at the flange pose `flange` (inf before the tare:
        nothing to compare against)."""
        c = self._contact_wrench(flange, wrench)
        return math.inf if c is None else math.hypot(c[0], c[1], c[2])

    def _contact_wrench(
        self, flange: Sequence[Sequence[float]], wrench: Sequence[float]
    ) -> list[float] | None:
        """The reading less the tare and the payload's weight, in the sensor frame, with
        the flange axes `flange[:3]` (None before the tare)."""
        if self.payload is None:
            return None
        sign = self._ft_sign
        return self.payload.contact_wrench_values(
            [sign * w for w in wrench], flange[0], flange[1], flange[2]
        )

    def _plausible(self, wrench: list[float]) -> bool:
        """A reading a wrist FT sensor can give: finite, and no force (torque) channel
        jumping by more than `ft_max_step_n` (`ft_max_step_nm`) from the last accepted
        reading, unless it has for `ft_max_rejected` readings (then the step is real)."""
        seq = self.cfg.sequence
        if not math.isfinite(sum(wrench)):
            self.ft_rejected += 1
            return False
        prev = self._ft_prev
        if prev is not None and self._ft_rejected_run < seq.ft_max_rejected:
            df = max(abs(wrench[0] - prev[0]), abs(wrench[1] - prev[1]), abs(wrench[2] - prev[2]))
            dt = max(abs(wrench[3] - prev[3]), abs(wrench[4] - prev[4]), abs(wrench[5] - prev[5]))
            if df > seq.ft_max_step_n or dt > seq.ft_max_step_nm:
                self._ft_rejected_run += 1
                self.ft_rejected += 1
                return False
        self._ft_prev = wrench
        self._ft_rejected_run = 0
        return True

    def _watchdog(self, fresh_ft: bool, hand: list[float] | None) -> str:
        """Stale FT data, or the person lost while moving to the hand: stop here (the arm
        resumes from rest with a new plan when it clears). '' when all is well. (Lost
        after the release, in OPENING and RETREAT, the arm goes on within the fallback
        limit of `_scaled`.)"""
        watchdog = ""
        if not fresh_ft:
            watchdog = "ft_future_stamp" if self._ft_future_seen else "ft_stale"
        elif hand is None and self.phase in (Phase.APPROACH, Phase.CONTACT):
            watchdog = self._person_why
        if watchdog:
            self.alpha = 0.0
            self._held = True
            self._xdot_adm = None
        return watchdog

    def _advance_sequence(
        self,
        t_s: float,
        q: list[float],
        flange: Sequence[float],
        hand: list[float] | None,
        dist: float,
        decision: bool,
        wrench: list[float],
    ) -> None:
        """Resume after a stop, release, retreat and re-plan toward a moving hand."""
        seq = self.cfg.sequence
        if self._held:
            # Resume from rest where the arm stopped: a new plan to the same target.
            self._held = False
            if self._q_target is not None:
                self._plan(np.array(q), self._q_target)

        # Release: the detector's decision, honoured only near the hand and while the
        # hand pulls.
        if (
            self.phase in (Phase.APPROACH, Phase.CONTACT)
            and decision
            and hand is not None
            and dist <= seq.release_radius_m
            and self.external_force_n(flange, wrench) >= seq.release_min_force_n
        ):
            self._gripper_open = True
            self._set_phase(Phase.OPENING, t_s)
            self._plan(np.array(q), np.array(q))  # hold where the release happened
        if self.phase is Phase.OPENING and t_s - self._phase_t0 >= seq.open_duration_s:
            q_ret = (
                np.asarray(seq.retreat_q_rad) if seq.retreat_q_rad is not None else self._q_request
            )
            self._plan(np.array(q), q_ret)
            self._set_phase(Phase.RETREAT, t_s)

        # Re-plan when the hand moved, during the approach only: once the object is at
        # the hand, the hand that holds it moves with it, and following it would turn
        # the admittance's stiffness off. At most every `replan_min_interval_s` (a hand
        # tracker's rate; each plan costs an IK and a spline).
        tr = self.cfg.trajectory
        if (
            self.phase is Phase.APPROACH
            and hand is not None
            and self._hand_plan is not None
            and t_s - self._replan_t >= tr.replan_min_interval_s
            and math.dist(hand, self._hand_plan) > tr.replan_distance_m
        ):
            # The IK branch nearest where the arm is now: a target first planned for the
            # hand far away (at the start of its reach) does not fix the branch for good.
            # The orientation is the flange's now: a re-plan moves the tool, it does not
            # turn it back (keeping the request's instead: the same outcomes in 180
            # closed-loop handovers, 176 successes either way).
            self._replan(self._target_q(np.array(hand), np.array(q), frame_matrix(flange)[:3, :3]))
            self._hand_plan = hand
            self._replan_t = t_s

    def _tracked_person(
        self, inp: ControllerInput, hand_in: list[float] | None
    ) -> list[Vec3] | None:
        """The tracked points (hand first) when all of them are given and fresh, else None
        (`_person_why` says why). A frame stamped ahead of the tick by more than
        `stamp_skew_max_s` is invalid, as if missing: its age would read as negative and
        keep it fresh for as long as it is ahead."""
        seq = self.cfg.sequence
        self._person_why = "tracking_lost"
        if hand_in is None:
            return None
        age = inp.t_s - inp.hand_t_s
        if age < -seq.stamp_skew_max_s:
            self._person_why = "tracking_future_stamp"
            return None
        if age > seq.tracking_max_age_s:
            return None
        n_body = len(self.cfg.safety.tracked_points) - 1
        body = inp.body_m if n_body else ()
        if body is None or len(body) != n_body:
            return None
        pts: list[Vec3] = [(hand_in[0], hand_in[1], hand_in[2])]
        for p in body:
            x = _floats(p)
            pts.append((x[0], x[1], x[2]))
        return pts

    def _iso_rows(
        self,
        frames: Sequence[Frame],
        qdot: list[float],
        person: list[Vec3] | None,
        sums: Sequence[Sequence[Sequence[float]]] | None = None,
    ) -> tuple[list[tuple[int, int, Vec3, Vec3, float, float]], list[float]]:
        """The LP's ISO rows: (capsule, part (-1: none), direction, point, radius, spread)
        and each one's v_max.

        Tracked: a row per (capsule, part) pair (`controller.coverage.pair_rows`), v_max =
        max(SSM, PFL of the part's region) (paper eq. 4); given the link motions `sums`
        (the command's and the measured `twist_sums`), the pairs that cannot bind are left
        out. Not tracked: both ends of every capsule, their speed in any direction within
        `fallback_m_s`."""
        caps = self.capsules
        ends = capsule_ends(caps, frames)
        zero: Vec3 = (0.0, 0.0, 0.0)
        if person is None:
            specs = [
                (i, -1, zero, e, caps[i].radius_m, 1.0) for i, pair in enumerate(ends) for e in pair
            ]
            return specs, [self.fallback_m_s] * len(specs)
        # The command of this tick can raise the joint speeds by q''_max T_r at most.
        t_stop = joint_stop_time_s(qdot, self._qdd_l) + self.dt_s
        vh_floor = 0.0 if self.person_speed_measured else self._vh_unmeasured

        relative = self._pfl_relative

        def limit(sep: float, v_h: float, pfl: float) -> float:
            vh = v_h if v_h > vh_floor else vh_floor
            ssm = self._ssm(sep, vh, t_stop)
            if relative:  # PFL bounds the relative speed: the arm's share of it
                pfl = pfl - vh if pfl > vh else 0.0
            return ssm if ssm > pfl else pfl

        bounds = None if sums is None else end_speed_bounds(caps, ends, sums)  # type: ignore[arg-type]
        rows = pair_rows(caps, ends, self.parts, person, self._person_vel, bounds, limit)
        specs = [
            (r.capsule, r.part, r.direction, r.point_m, caps[r.capsule].radius_m, r.spread)
            for r in rows
        ]
        v_max = [limit(r.separation_m, r.human_speed_m_s, self.parts[r.part].pfl_m_s) for r in rows]
        return specs, v_max

    def _ssm(self, separation_m: float, human_speed_m_s: float, t_stop_s: float) -> float:
        """v_SSM by the configured stopping model (`SafetyConfig.stopping`)."""
        return ssm_limit(
            self.safety, self.cfg.safety.stopping, separation_m, human_speed_m_s, t_stop_s
        )

    def _scaled(
        self,
        t_s: float,
        frames: Sequence[Frame],
        qdot: list[float],
        sums_meas: Sequence[Sequence[float]],
        qdot_adm: list[float],
        person: list[Vec3] | None,
    ) -> StepOutput | None:
        """The command `qdot_adm` scaled by the safety layer; None if it is not finite."""
        # Safety layer: the speeds each ISO row bounds, of the admittance command and of
        # the measured motion, and alpha from the LP (paper eq. 7).
        sums_adm = twist_sums(frames, qdot_adm)
        specs, v_max = self._iso_rows(frames, qdot, person, (sums_adm, sums_meas))
        toward_adm, toward_meas, iso_v = [], [], []
        worst, worst_i = -math.inf, -1
        keep = self._speed_keep
        for i, ((c, _, d, p, r, sp), vm) in enumerate(zip(specs, v_max, strict=True)):
            k = self.capsules[c].link
            a = row_speed(d, r, sums_adm[k], p, sp)  # type: ignore[arg-type]
            toward_adm.append(a)
            m = row_speed(d, r, sums_meas[k], p, sp)  # type: ignore[arg-type]
            toward_meas.append(m)
            if m - vm > worst or worst_i < 0:
                worst, worst_i = m - vm, i
            iso_v.append(vm * keep)
        alpha, feasible = velocity_scaling_values(
            toward_adm,
            iso_v,
            qdot_adm,
            qdot,
            self._qd_max_l,
            self._acc_l,
        )
        u = [alpha * x for x in qdot_adm]
        if not math.isfinite(sum(u)):  # belt and braces: never send a non-finite command
            self._set_phase(Phase.FAULT, t_s)
            return None
        self.alpha = alpha
        v_cmd = [alpha * x for x in toward_adm]
        cmd_excess = max([c - vm for c, vm in zip(v_cmd, v_max, strict=True)], default=-math.inf)
        return StepOutput(
            np.array(u),
            self._gripper_open,
            self.phase,
            alpha=alpha,
            lp_feasible=feasible,
            watchdog="" if person is not None else "tracking_fallback",
            v_max_m_s=np.array(v_max),
            v_cmd_toward_m_s=np.array(v_cmd),
            v_meas_toward_m_s=np.array(toward_meas),
            iso_excess_m_s=worst,
            iso_point=worst_i,
            cmd_excess_m_s=cmd_excess,
        )

    # ---- pieces ------------------------------------------------------------------------
    @property
    def person_speed_measured(self) -> bool:
        """Whether the speed filter has an estimate: frames differenced over at least its
        time constant since the person was (re)acquired. Until then the limits take the
        person as approaching at `safety.unmeasured_human_speed_m_s` (ISO 13855's K)."""
        t0 = self._person_vel_t0
        return t0 is not None and self._person_vel_t - t0 >= self.cfg.safety.person_speed_filter_s

    def _update_person_velocity(self, t_s: float, pts: list[Vec3] | None) -> None:
        """First-order filtered finite differences of the tracked points' positions; the
        filter restarts at the first difference after the person is (re)acquired."""
        if pts is None:
            self._person_prev = None
            self._person_vel = []
            self._person_vel_t0 = None
            return
        prev = self._person_prev
        if prev is None or len(self._person_vel) != len(pts):
            self._person_vel = [(0.0, 0.0, 0.0)] * len(pts)
            self._person_vel_t0 = None
        if prev is not None and t_s > prev[0] and len(prev[1]) == len(pts):
            dt = t_s - prev[0]
            # The first difference is the estimate (a = 1), not a step from zero.
            first = self._person_vel_t0 is None
            if first:
                self._person_vel_t0 = prev[0]  # the differences span from this frame
            self._person_vel_t = t_s
            a = 1.0 if first else dt / (self.cfg.safety.person_speed_filter_s + dt)
            self._person_vel = [
                (
                    v[0] + a * ((p[0] - o[0]) / dt - v[0]),
                    v[1] + a * ((p[1] - o[1]) / dt - v[1]),
                    v[2] + a * ((p[2] - o[2]) / dt - v[2]),
                )
                for v, p, o in zip(self._person_vel, pts, prev[1], strict=True)
            ]
        if prev is None or t_s > prev[0]:
            self._person_prev = (t_s, pts)

    def _admittance(
        self,
        frames: list[Frame],
        tcp: Vec3,
        sums_tool: tuple[float, ...],
        qdot: list[float],
        wrench: list[float],
        q_des: list[float],
        qd_des: list[float],
        qdd_des: list[float],
    ) -> tuple[list[float], Sequence[float]]:
        """Paper eq. 5-6: q_dot_adm from the admittance around the desired tool motion.

        `sums_tool` are the measured joint-velocity sums of the flange's link
        (`twist_sums`), from which the tool's measured twist follows."""
        kin, tcp_off, n = self.kin, self._tcp_l, self.kin.n
        kc = self.cfg.kinematics
        if self._xdot_adm is None:  # (re)start: the admittance starts at the arm's velocity
            self._xdot_adm = [*point_velocity(sums_tool, tcp), *sums_tool[:3]]
        xdot = self._xdot_adm

        # The desired tool pose and twist; while the path stands still (arrived, holding
        # at the hand: most of a handover) q_des and q'_des repeat, and so do they.
        cached = self._desired
        if cached is not None and cached[0] == q_des and cached[1] == qd_des:
            fr_des, tcp_des, quat_des, xdot_des = cached[2]
        else:
            fr_des = kin.chain(q_des)
            fl_des = fr_des[-1]
            tcp_des = point_in_frame(fl_des, tcp_off)
            quat_des = quaternion_from_axes(*fl_des[:3])
            sd = twist_sums(fr_des, qd_des)[n]
            xdot_des = [*point_velocity(sd, tcp_des), *sd[:3]]
            self._desired = (q_des, qd_des, (fr_des, tcp_des, quat_des, xdot_des))
        # x_ddot_des = J q''_des + J_dot q'_des = d(J q'_des)/ds (s_ddot = 0, s_dot = 1): the
        # difference of x_dot_des between the last two values of s; on the first tick of
        # a path only J q''_des is known, and where s did not move the last value holds.
        s_now = self.follower.s
        prev = self._xdot_des_prev
        if prev is None:
            sdd = twist_sums(fr_des, qdd_des)[n]
            self._xddot_des = [*point_velocity(sdd, tcp_des), *sdd[:3]]
        elif s_now > prev[0]:
            ds = s_now - prev[0]
            self._xddot_des = [(a - b) / ds for a, b in zip(xdot_des, prev[1], strict=True)]
        self._xdot_des_prev = (s_now, xdot_des)

        x_ax, y_ax, z_ax, _ = frames[-1]
        f_ext: Sequence[float] = (0.0,) * 6
        contact = self._contact_wrench(frames[-1], wrench)
        if contact is not None:
            f_base = sensor_to_base_values(contact, x_ax, y_ax, z_ax, tcp_off)
            adm = self.cfg.admittance
            f_ext = dead_zone_values(f_base, adm.dead_zone_force_n, adm.dead_zone_torque_nm)
        err = [tcp_des[0] - tcp[0], tcp_des[1] - tcp[1], tcp_des[2] - tcp[2]]
        err += quaternion_error_values(quat_des, quaternion_from_axes(x_ax, y_ax, z_ax))
        xddot = admittance_acceleration_values(
            *self._gains_l, err, xdot, xdot_des, self._xddot_des, f_ext
        )
        # Euler over T_r. The state is the admittance's own velocity, not the measured one:
        # the arm runs at alpha x_dot_adm, and feeding that back would make any lasting
        # alpha < 1 compound tick after tick (x_dot_adm = alpha x_dot_adm + T_r x_ddot
        # settles only with a tracking error of (1 - alpha) x_dot_adm M / (K T_r)).
        dt = self._step_dt_s
        xdot_adm = [v + a * dt for v, a in zip(xdot, xddot, strict=True)]
        self._xdot_adm = xdot_adm
        jac = np.array(point_jacobian_rows(frames, n, tcp))
        qdot_adm = dls_solve_fast(jac, np.array(xdot_adm), kc.dls_eps, kc.dls_lambda_max)
        return qdot_adm.tolist(), f_ext
