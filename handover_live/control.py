"""`handover-ml control`: the handover controller as a ROS 2 node on a UR arm's topics.

Each joint state (`/joint_states`) is a control tick: the node takes the wrenches
(`/force_torque_sensor_broadcaster/wrench`, flange frame `tool0`: the latest for the
admittance, every reading since the last tick for the detector), the latest hand pose
(`geometry_msgs/PoseStamped` in the base frame) with the person's other tracked points
of the same tracker frame (`geometry_msgs/PoseArray`, `safety.tracked_points[1:]` in
order, stamped as the hand), runs `HandoverController.step`, and sends the six joint
velocities, within the arm's limits, to the arm's velocity controller
(`Float64MultiArray`) or streamed as a joint trajectory (`JointTrajectory`:
`handover_live.ur.trajectory_points`). The release goes
out once per handover on the release topic (`std_msgs/Bool` true, as `serve` sends it),
the phase, α, score and watchdog on the state topic (`diagnostic_msgs/DiagnosticStatus`).

A handover: a start message (`std_msgs/Empty` or `Bool` true) is the person's request;
it lasts until the controller is back at rest (DONE: the controller is reset, idle and
taring, for the next one) or latches its fault (FAULT: zero until a new tool
description). A tool description (`handover_live.ur.ToolDescription` on a latched
`std_msgs/String`) sets the tool point, the object's capsule and the detector's torque
point for the next handovers, and resets the sequence.

Zero whenever it stops deciding: the controller's watchdogs (stale, non-finite or
future-stamped input: a wrench or tracker frame stamped after the tick's joint state by
more than `sequence.stamp_skew_max_s`); a joint state stamped ahead of the node's own
clock by more than that, or not after the last one (`joint_state_future_stamp`,
`joint_state_stale`: zero, and the controller is not stepped on it); joint states that
stop for `joint_state_timeout_ms` (a timer); Ctrl-C, SIGTERM,
an exception, an input error or `max_handovers`: the `finally` of `control` sends zero
(on the trajectory interface a trajectory holding the last position) and waits for its
acknowledgement before the participant goes.

`ControlNode` is the logic without the transport; `control` is the DDS loop around it.
"""

from __future__ import annotations

import gc
import logging
import math
import struct
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
from cyclonedds.idl import IdlStruct
from pydantic import Field, model_validator
from threadpoolctl import threadpool_limits

from controller.config import ControllerConfig
from controller.handover import (
    ControllerInput,
    HandoverController,
    Phase,
    StepOutput,
    stamp_ns,
    tick_time_s,
)
from handover_closed_loop.episode import StoreFrameDetector, with_tool
from handover_core.config import StrictModel
from handover_core.errors import InputError
from handover_core.progress import progress_bar
from handover_core.units import NS_PER_S
from handover_core.ur import UR_JOINT_NAMES
from handover_live.dds import (
    MAX_DOMAIN_ID,
    QosName,
    Transport,
    close,
    stop_on_signals,
    take_raw,
    wait_ns,
    write_raw,
)
from handover_live.msgs import (
    Bool,
    DiagnosticStatus,
    Empty,
    Float64MultiArray,
    JointState,
    JointTrajectory,
    PoseArray,
    PoseStamped,
    String,
    WrenchStamped,
    decode_joint_state,
    decode_pose_array,
    decode_pose_stamped,
    decode_wrench_stamped,
    encode_diagnostic_status,
    encode_float64_multi_array,
    encode_joint_trajectory,
)
from handover_live.serve import _EventLog
from handover_live.ur import (
    BASE_FRAME,
    COMMAND_TOPICS,
    WRENCH_FRAME,
    JointOrder,
    ToolDescription,
    WireTopics,
    state_fields,
    trajectory_points,
)
from handover_robot.robot import UR10E

log = logging.getLogger(__name__)

TAKE_BATCH = 64
# Tracker frames kept per topic to pair a hand with its body points by stamp: the two
# topics are at most a frame apart as a tick reads them; a few more cover reordering.
PAIRING_FRAMES = 4
CommandInterface = Literal["trajectory", "velocity"]


class ControlTopics(WireTopics):
    grasp: str | None = Field(None, description="std_msgs/Bool grasp signal (None: not used)")


class ControlConfig(StrictModel):
    """Everything `control` needs besides the detector and the controller's config."""

    topics: ControlTopics = ControlTopics()
    command_interface: CommandInterface = "trajectory"
    domain_id: int = Field(0, ge=0, le=MAX_DOMAIN_ID)
    qos: QosName = Field("reliable", description="QoS of the joint state and sensor topics")
    base_frame: str = Field(BASE_FRAME, description="the frame of the hand pose and points")
    wrench_frame: str = Field(WRENCH_FRAME, description="the frame of the wrench (the flange)")
    detector_frame: Literal["recordings", "flange"] = Field(
        "recordings", description="the frame the detector was trained in (`store_frame`)"
    )
    tool: ToolDescription = ToolDescription()
    trajectory_horizon_s: float = Field(
        0.008, gt=0, description="the streamed trajectory's end, where it brings the arm to rest"
    )
    trajectory_hold_s: float = Field(
        0.004,
        gt=0,
        description="the streamed trajectory keeps the commanded velocities this long (a late "
        "answer finds the arm at speed), then ramps them to rest at the horizon",
    )
    joint_state_timeout_ms: float = Field(
        10.0,
        gt=0,
        description="no joint state for this long after the last command: zero is commanded",
    )
    grasp_max_age_ms: float = Field(
        50.0, gt=0, description="a grasp message older than this does not allow a release"
    )
    max_handovers: int | None = Field(None, ge=1, description="stop after this many handovers")
    type_check_s: float = Field(1.0, gt=0, description="how often other nodes' types are checked")
    state_rate_hz: float = Field(
        50.0, gt=0, description="the state topic's rate (besides every change of phase)"
    )

    @model_validator(mode="after")
    def _hold_within_horizon(self) -> ControlConfig:
        if self.trajectory_hold_s >= self.trajectory_horizon_s:
            raise ValueError(
                f"trajectory_hold_s ({self.trajectory_hold_s}) must be shorter than "
                f"trajectory_horizon_s ({self.trajectory_horizon_s}): the streamed "
                "trajectory would not bring the arm to rest"
            )
        return self


@dataclass
class ControlSummary:
    handovers: int  # over: back at rest, or latched in the fault
    releases: int
    ticks: int
    skipped_ticks: int  # joint states not answered (a newer one waited already)
    timeouts: int  # joint states stopped for longer than the timeout
    # p50, p99 [us] of a tick's parts: taking the inputs, the controller, the publishing.
    inputs_us: tuple[float, float] = (math.nan, math.nan)
    step_us: tuple[float, float] = (math.nan, math.nan)
    publish_us: tuple[float, float] = (math.nan, math.nan)


class GraspGate:
    """The detector's decision, honoured only while the grasp signal says the hand holds
    the object: the latest grasp message true and younger than `max_age_s`."""

    def __init__(self, inner: Any, max_age_s: float) -> None:
        self.inner = inner
        self.max_age_s = max_age_s
        self.grasp = False
        self.grasp_at_s = -math.inf  # arrival, time.monotonic
        self.vetoed = 0  # decisions to release that the signal held back

    @property
    def probability(self) -> float:
        return float(getattr(self.inner, "probability", float("nan")))

    def reset(self) -> None:
        self.inner.reset()

    def push(self, wrench: np.ndarray) -> bool:
        decision = bool(self.inner.push(wrench))
        if not decision:
            return False
        if self.grasp and time.monotonic() - self.grasp_at_s <= self.max_age_s:
            return True
        self.vetoed += 1
        return False


@dataclass
class Tick:
    """What one joint state asks of the transport."""

    qdot_cmd: list[float]
    release: bool
    out: StepOutput | None  # None: the controller was not run (no wrench yet)
    t_s: float
    q: list[float]
    qdot: list[float]
    hand: np.ndarray | None = None  # the hand pose the controller was given


@dataclass
class ControlNode:
    """The sequence of handovers over the wire (module docstring), without transport."""

    detector: Any
    ctrl_cfg: ControllerConfig
    cfg: ControlConfig
    grasp: bool = False
    handover: int = 0  # handovers started
    ended: int = 0
    releases: int = 0
    ticks: int = 0
    request: bool = False
    events: list[dict[str, Any]] = field(default_factory=list)
    last_state: tuple[Any, ...] = ()  # what the last state message said
    # The node's own clock (ns, the epoch of the joint states' stamps: a ROS 2 node's
    # system time); a joint state stamped ahead of it is not taken.
    clock_ns: Callable[[], int] = time.time_ns

    def __post_init__(self) -> None:
        self.order = JointOrder(UR_JOINT_NAMES, self.cfg.topics.joint_states)
        self.qd_max = list(UR10E.qd_max_rad_s)
        self.gate = GraspGate(None, self.cfg.grasp_max_age_ms / 1e3) if self.grasp else None
        # The inputs with their header stamps (ns); the controller's times count from
        # the stamp of the tick it was reset at (`tick_time_s`).
        self.wrench: tuple[float, ...] | None = None
        self.wrench_ns = 0
        self._given_ns = 0  # the stamp of the reading the last tick had
        # Readings since the last tick older than `wrench` (a late node's backlog).
        self._earlier: deque[tuple[int, tuple[float, ...]]] = deque(maxlen=TAKE_BATCH)
        # The last few tracker frames of each topic, by stamp: a tick pairs the newest
        # hand that has its frame's body points (`_person`).
        self._hands: deque[tuple[int, np.ndarray]] = deque(maxlen=PAIRING_FRAMES)
        self._bodies: dict[int, list[np.ndarray]] = {}
        self.t0_ns = 0
        self._n_body = len(self.ctrl_cfg.safety.tracked_points) - 1
        self._released = False
        self._reset_pending = True
        self._last_js_ns: int | None = None  # the stamp of the last joint state taken
        self._skew_ns = stamp_ns(self.ctrl_cfg.sequence.stamp_skew_max_s)
        self.stamps_rejected = 0  # joint states not taken for their stamp
        self.set_tool(self.cfg.tool, announce=False)

    # ---- inputs --------------------------------------------------------------------
    def set_tool(self, tool: ToolDescription, announce: bool = True) -> None:
        """A new tool in the gripper: a controller for it, reset at the next tick."""
        if announce and self.request:
            log.warning("handover %d: a new tool before it ended", self.handover)
            self._end("new tool")
        self.tool = tool
        cfg = with_tool(
            self.ctrl_cfg,
            np.asarray(tool.tcp_m),
            None if tool.object_capsule is None else tool.object_capsule.model_dump(),
            tool.contact_area_cm2,
        )
        det: Any = StoreFrameDetector(
            self.detector, self.cfg.detector_frame, tool.detector_torque_point_m
        )
        if self.gate is not None:
            self.gate.inner = det
            det = self.gate
        self.ctrl = HandoverController(cfg, det)
        self._reset_pending = True
        if announce:
            log.info("tool %s", tool.name)

    def start(self) -> None:
        if self.ctrl.phase is Phase.FAULT:
            log.warning("start ignored: the controller latched its fault (a new tool resets it)")
            return
        if self.request:
            return
        self.handover += 1
        self.request = True
        self._released = False
        self.events.append({"event": "start", "handover": self.handover})
        log.info("handover %d: start", self.handover)

    def set_wrench(self, values: tuple[float, ...], stamp_ns: int) -> None:
        """A new reading; the one it replaces goes to the next tick's earlier readings
        unless a tick has had it (the detector is given every reading, in order)."""
        if self.wrench is not None and self.wrench_ns > self._given_ns:
            self._earlier.append((self.wrench_ns, self.wrench))
        self.wrench = values
        self.wrench_ns = stamp_ns

    def _check_frame(self, frame: str, topic: str) -> None:
        if frame != self.cfg.base_frame:
            raise InputError(
                f"pose on {topic}",
                f"in frame {frame!r}, not the base frame {self.cfg.base_frame!r}",
            )

    def set_hand(self, stamp_ns: int, frame: str, xyz: tuple[float, float, float]) -> None:
        self._check_frame(frame, self.cfg.topics.hand)
        self._hands.append((stamp_ns, np.array(xyz, dtype=float)))

    def set_body(self, stamp_ns: int, frame: str, points: list[tuple[float, ...]]) -> None:
        self._check_frame(frame, self.cfg.topics.body)
        if len(points) != self._n_body:
            raise InputError(
                f"pose array on {self.cfg.topics.body}",
                f"{len(points)} points, the config tracks {self._n_body} besides the hand",
            )
        self._bodies[stamp_ns] = [np.array(p, dtype=float) for p in points]
        while len(self._bodies) > PAIRING_FRAMES:
            del self._bodies[next(iter(self._bodies))]

    @property
    def hand(self) -> np.ndarray | None:
        """The newest hand pose taken (None before the first)."""
        return self._hands[-1][1] if self._hands else None

    @property
    def hand_ns(self) -> int | None:
        return self._hands[-1][0] if self._hands else None

    @property
    def body(self) -> list[np.ndarray] | None:
        """The newest body points taken (None before the first)."""
        return next(reversed(self._bodies.values()), None)

    def _person(self) -> tuple[np.ndarray | None, int | None, list[np.ndarray] | None]:
        """(hand, its stamp, the body points of the same tracker frame or None).

        The hand and the body come on two topics: a tick that falls between a frame's
        hand and its body points (the tracker, or a cell, publishing the next frame as
        the node reads) uses the newest frame that has both, not the new hand without
        points (tracking lost: the arm would stop) nor with an older frame's points."""
        if not self._hands:
            return None, None, None
        if self._n_body:
            for ns, hand in reversed(self._hands):
                body = self._bodies.get(ns)
                if body is not None:
                    return hand, ns, body
        ns, hand = self._hands[-1]
        return hand, ns, None

    def set_grasp(self, value: bool) -> None:
        if self.gate is not None:
            self.gate.grasp = bool(value)
            self.gate.grasp_at_s = time.monotonic()

    # ---- one tick ------------------------------------------------------------------
    def _joint_stamp_invalid(self, stamp: int) -> str:
        """'' for a joint state to take; else why not: stamped ahead of the node's clock
        by more than the skew allowance, or not after the last one taken."""
        if stamp - self.clock_ns() > self._skew_ns:
            return "joint_state_future_stamp"
        if self._last_js_ns is not None and stamp <= self._last_js_ns:
            return "joint_state_stale"
        return ""

    def _end(self, why: str) -> None:
        self.ended += 1
        self.request = False
        self.events.append({"event": "end", "handover": self.handover, "detail": why})
        log.info("handover %d over: %s", self.handover, why)

    def joint_state(
        self, names: list[str], pos: tuple[float, ...], vel: tuple[float, ...], stamp_ns: int
    ) -> Tick:
        q = self.order.pick(names, pos, "positions")
        qd = self.order.pick(names, vel, "velocities")
        self.ticks += 1
        why = self._joint_stamp_invalid(stamp_ns)
        if why:
            # Not a tick: zero, the controller not stepped (its clock is the joint
            # states' stamps: a future one would age every other input at once, and the
            # ones after it would read as going back).
            self.stamps_rejected += 1
            if self.stamps_rejected == 1 or self.stamps_rejected % 500 == 0:
                log.warning("joint state %s (%d so far): zero commanded", why, self.stamps_rejected)
            t_s = tick_time_s(stamp_ns - self.t0_ns)
            hold = StepOutput(np.zeros(6), self.ctrl.gripper_open, self.ctrl.phase, watchdog=why)
            return Tick([0.0] * 6, False, hold if self.wrench is not None else None, t_s, q, qd)
        self._last_js_ns = stamp_ns
        # A non-finite joint state is not a place to reset to: the step latches FAULT.
        if self._reset_pending and all(math.isfinite(x) for x in q):
            self.ctrl.reset(np.array(q))
            self._reset_pending = False
            self.t0_ns = stamp_ns
        t_s = tick_time_s(stamp_ns - self.t0_ns)
        if self.wrench is None:  # nothing to decide on yet
            return Tick([0.0] * 6, False, None, t_s, q, qd)
        # The body points count only with the hand's stamp (one tracker frame).
        hand, hand_ns, body = self._person()
        hand_t = -math.inf if hand_ns is None else tick_time_s(hand_ns - self.t0_ns)
        inp = ControllerInput(
            t_s,
            np.array(q),
            np.array(qd),
            np.array(self.wrench),
            tick_time_s(self.wrench_ns - self.t0_ns),
            hand,
            hand_t,
            self.request,
            body,
            [(tick_time_s(ns - self.t0_ns), w) for ns, w in self._earlier],
        )
        self._earlier.clear()
        self._given_ns = self.wrench_ns
        out = self.ctrl.step(inp)
        cmd = out.qdot_cmd.tolist()
        if not all(math.isfinite(v) for v in cmd):
            cmd = [0.0] * 6
        cmd = [max(-m, min(m, v)) for v, m in zip(cmd, self.qd_max, strict=True)]
        release = out.gripper_open and not self._released
        if release:
            self._released = True
            self.releases += 1
            self.events.append({"event": "release", "handover": self.handover, "t_s": t_s})
        if self.request and out.phase is Phase.DONE:
            self._end("done")
            self._reset_pending = True  # idle and taring for the next one
        elif self.request and out.phase is Phase.FAULT:
            self._end(f"fault ({out.watchdog})")
        return Tick(cmd, release, out, t_s, q, qd, hand)


# ---- the DDS loop ----------------------------------------------------------------------
def _frame_prefix(frame: str) -> bytes:
    """The CDR bytes of a header's frame_id (length with the NUL, then the bytes)."""
    raw = frame.encode() + b"\x00"
    return struct.pack("<I", len(raw)) + raw


@dataclass
class _Endpoints:
    joints: Any
    wrench: Any
    hand: Any
    body: Any
    starts: list[Any]
    grasp: Any
    tool: Any
    command: Any
    release: Any
    state: Any
    waitset: Any
    expected: dict[str, list[type[IdlStruct]]]


def _open(transport: Transport, cfg: ControlConfig) -> _Endpoints:
    t = cfg.topics
    command_topic = t.command or COMMAND_TOPICS[cfg.command_interface]
    cmd_type: type[IdlStruct] = (
        JointTrajectory if cfg.command_interface == "trajectory" else Float64MultiArray
    )
    joints = transport.reader(t.joint_states, JointState, cfg.qos, 10)
    wrench = transport.reader(t.wrench, WrenchStamped, cfg.qos, 10)
    hand = transport.reader(t.hand, PoseStamped, cfg.qos, 10)
    body = transport.reader(t.body, PoseArray, cfg.qos, 10)
    starts = [transport.reader(t.start, Empty), transport.reader(t.start, Bool)]
    grasp = None if t.grasp is None else transport.reader(t.grasp, Bool, cfg.qos, 10)
    tool = transport.reader(t.tool, String, "latched")
    expected: dict[str, list[type[IdlStruct]]] = {
        t.joint_states: [JointState],
        t.wrench: [WrenchStamped],
        t.hand: [PoseStamped],
        t.body: [PoseArray],
        t.start: [Empty, Bool],
        command_topic: [cmd_type],
        t.release: [Bool],
        t.state: [DiagnosticStatus],
        t.tool: [String],
    }
    if t.grasp is not None:
        expected[t.grasp] = [Bool]
    return _Endpoints(
        joints=joints,
        wrench=wrench,
        hand=hand,
        body=body,
        starts=starts,
        grasp=grasp,
        tool=tool,
        command=transport.writer(command_topic, cmd_type),
        release=transport.writer(t.release, Bool),
        state=transport.writer(t.state, DiagnosticStatus),
        waitset=transport.waitset([joints]),
        expected=expected,
    )


class _Commander:
    """Sends the commands of one interface; remembers the last one (for the zero)."""

    def __init__(self, ep: _Endpoints, cfg: ControlConfig, dt_s: float) -> None:
        self.ep = ep
        self.trajectory = cfg.command_interface == "trajectory"
        self.horizon_s = cfg.trajectory_horizon_s
        self.hold_s = cfg.trajectory_hold_s
        self.dt_s = dt_s
        self.last_q: list[float] | None = None
        self.last_ns = 0  # the stamp of the last joint state answered

    def send(self, qdot: list[float], q: list[float], stamp_ns: int) -> None:
        self.last_q = q
        self.last_ns = stamp_ns
        if self.trajectory:
            pts = trajectory_points(q, qdot, self.dt_s, self.horizon_s, self.hold_s)
            raw = encode_joint_trajectory(UR_JOINT_NAMES, pts, stamp_ns)
        else:
            raw = encode_float64_multi_array(qdot)
        # The source timestamp is the joint state's stamp: the cell pairs the command
        # with its tick by it (a ROS 2 node ignores it).
        write_raw(self.ep.command, raw, stamp_ns)

    def zero(self) -> None:
        """Zero velocity; on the trajectory interface a trajectory holding the last
        position, stamped as the last joint state (a cell that has moved on since can
        tell it is stale); nothing known yet: an empty trajectory (a stop for ROS 1's
        trajectory controller; ROS 2's rejects it and keeps what it was doing, which
        this node never commanded)."""
        if self.trajectory:
            pts = [] if self.last_q is None else [(self.last_q, [0.0] * 6, round(self.dt_s * 1e9))]
            raw = encode_joint_trajectory(UR_JOINT_NAMES, pts, self.last_ns)
        else:
            raw = encode_float64_multi_array([0.0] * 6)
        write_raw(self.ep.command, raw, self.last_ns or None)


def control(
    detector: Any,
    ctrl_cfg: ControllerConfig,
    cfg: ControlConfig,
    events_out: Path | None = None,
    mcap_out: Path | None = None,
    stop: threading.Event | None = None,
    on_ready: Callable[[], None] | None = None,
    progress: bool = False,
) -> ControlSummary:
    """Run the node until `stop`, Ctrl-C, SIGTERM, an error or `cfg.max_handovers`."""
    stop = stop or threading.Event()
    with stop_on_signals(stop):
        return _control(detector, ctrl_cfg, cfg, events_out, mcap_out, stop, on_ready, progress)


def _drain(node: ControlNode, ep: _Endpoints, cfg: ControlConfig, wrench_frame: bytes) -> None:
    """Everything but the joint states, in the order a tick needs it: the tool (it resets
    the sequence), the start, the grasp, the person, the wrenches."""
    # Raw takes throughout: a Python `take` costs ~10 us even on an empty reader.
    for raw, _ in take_raw(ep.tool, 4):
        text = String.deserialize(raw).data
        node.set_tool(ToolDescription.from_text(text, f"tool description on {cfg.topics.tool}"))
    empty_r, bool_r = ep.starts
    # std_msgs/Empty, or Bool true (its byte after the 4-byte encapsulation header).
    if take_raw(empty_r, 16) or any(raw[4] for raw, _ in take_raw(bool_r, 16)):
        node.start()
    if ep.grasp is not None:
        grasps = take_raw(ep.grasp, 16)
        if grasps:
            node.set_grasp(bool(grasps[-1][0][4]))
    # The last frames of each (not only the newest): a hand and its body points pair
    # by stamp, and one of the two may be a frame ahead of the other.
    for raw, _ in take_raw(ep.hand, TAKE_BATCH)[-PAIRING_FRAMES:]:
        stamp, frame, xyz, _ = decode_pose_stamped(raw)
        node.set_hand(stamp, frame, xyz)
    for raw, _ in take_raw(ep.body, TAKE_BATCH)[-PAIRING_FRAMES:]:
        stamp, frame, pts = decode_pose_array(raw)
        node.set_body(stamp, frame, pts)
    # Every reading, in order: a node that fell behind still gives the detector each.
    for raw, _ in take_raw(ep.wrench, TAKE_BATCH):
        if raw[12 : 12 + len(wrench_frame)] != wrench_frame:
            frame = WrenchStamped.deserialize(raw).header.frame_id
            raise InputError(
                f"wrench on {cfg.topics.wrench}",
                f"in frame {frame!r}, the controller reads {cfg.wrench_frame!r} (the flange)",
            )
        values, stamp = decode_wrench_stamped(raw)
        node.set_wrench(values, stamp)


def _control(
    detector: Any,
    ctrl_cfg: ControllerConfig,
    cfg: ControlConfig,
    events_out: Path | None,
    mcap_out: Path | None,
    stop: threading.Event,
    on_ready: Callable[[], None] | None,
    progress: bool,
) -> ControlSummary:
    node = ControlNode(detector, ctrl_cfg, cfg, grasp=cfg.topics.grasp is not None)
    transport = Transport(cfg.domain_id)
    out = _EventLog(events_out)
    writer = None
    skipped = timeouts = 0
    cmd: _Commander | None = None
    timing: list[tuple[int, int, int]] = []  # per tick: inputs, step, publish (ns)
    try:
        ep = _open(transport, cfg)
        cmd = _Commander(ep, cfg, ctrl_cfg.dt_s)
        if mcap_out is not None:
            from handover_core.mcap_log import EpisodeMcap

            writer = EpisodeMcap(mcap_out, t0_ns=0).__enter__()
        wrench_frame = _frame_prefix(cfg.wrench_frame)
        state_every = max(1, round(ctrl_cfg.rate_hz / cfg.state_rate_hz))
        # Everything loaded so far (torch, the detector, the controller) stays: the
        # collector walks only what the loop makes (a full collection costs ms).
        gc.freeze()
        timeout_ns = wait_ns(cfg.joint_state_timeout_ms)
        wait = wait_ns(min(cfg.joint_state_timeout_ms / 2, 100.0))
        log.info(
            "controlling on %s (domain %d): %s interface on %s",
            cfg.topics.joint_states,
            cfg.domain_id,
            cfg.command_interface,
            cfg.topics.command or COMMAND_TOPICS[cfg.command_interface],
        )
        if on_ready is not None:
            on_ready()
        last_js = time.monotonic_ns()
        silent = True  # no joint state yet, or they stopped: zero was sent
        next_check = 0.0
        n_events = 0
        with progress_bar(progress) as bar, threadpool_limits(limits=1):
            task = bar.add_task("control", total=cfg.max_handovers, status="waiting")
            while not stop.is_set():
                if cfg.max_handovers is not None and node.ended >= cfg.max_handovers:
                    break
                ep.waitset.wait(wait)
                t_wake = time.perf_counter_ns()
                # The joint states first, then the rest: the cell publishes a tick's joint
                # state last, so everything of that tick is in by then. Taken the other
                # way, an input arriving between the two takes is one tick old.
                states = take_raw(ep.joints, TAKE_BATCH)
                _drain(node, ep, cfg, wrench_frame)
                now = time.monotonic_ns()
                if states:
                    skipped += len(states) - 1
                    stamp, names, pos, vel = decode_joint_state(states[-1][0])
                    t_in = time.perf_counter_ns()
                    tick = node.joint_state(names, pos, vel, stamp)
                    t_step = time.perf_counter_ns()
                    _publish(ep, cmd, node, tick, stamp, state_every)
                    t_out = time.perf_counter_ns()
                    timing.append((t_in - t_wake, t_step - t_in, t_out - t_step))
                    # The timeout counts from the command just sent: a tick that took
                    # long to compute is not joint states that stopped.
                    last_js, silent = time.monotonic_ns(), False
                    if writer is not None and tick.out is not None:
                        writer.tick(
                            stamp / NS_PER_S,  # the wire's stamps: one time line for all
                            np.array(node.wrench),
                            np.array(tick.q),
                            np.array(tick.qdot),
                            tick.out.gripper_open,
                            tick.hand,
                        )
                elif not silent and now - last_js > timeout_ns:
                    cmd.zero()
                    silent = True
                    timeouts += 1
                    node.events.append({"event": "joint_states_timeout"})
                    log.warning("no joint state for %.1f ms: zero commanded", (now - last_js) / 1e6)
                while n_events < len(node.events):
                    out.write({**node.events[n_events], "time_ns": time.time_ns()})
                    n_events += 1
                if time.monotonic() >= next_check:
                    transport.check_types(ep.expected)
                    next_check = time.monotonic() + cfg.type_check_s
                    bar.update(
                        task,
                        completed=node.ended,
                        status=f"handover {node.handover}, {node.releases} released, "
                        f"{node.ticks} ticks",
                    )
    finally:
        if cmd is not None:
            try:
                cmd.zero()
                cmd.ep.command.wait_for_acks(timeout=wait_ns(200))
            except Exception:  # noqa: BLE001 - the zero is best effort on a broken transport
                log.exception("could not send the final zero command")
        if writer is not None:
            writer.__exit__(None, None, None)
        out.close()
        close(transport)
    summary = ControlSummary(node.ended, node.releases, node.ticks, skipped, timeouts)
    if timing:
        tm = np.asarray(timing) / 1e3
        summary.inputs_us, summary.step_us, summary.publish_us = (
            (float(np.percentile(tm[:, i], 50)), float(np.percentile(tm[:, i], 99)))
            for i in range(3)
        )
        log.info(
            "per tick (p50/p99 us): inputs %.0f/%.0f, controller %.0f/%.0f, publish %.0f/%.0f",
            *summary.inputs_us,
            *summary.step_us,
            *summary.publish_us,
        )
    log.info(
        "controlled %d handovers: %d releases, %d ticks (%d skipped, %d joint-state timeouts)",
        *(summary.handovers, summary.releases, summary.ticks, skipped, timeouts),
    )
    return summary


def _publish(
    ep: _Endpoints, cmd: _Commander, node: ControlNode, tick: Tick, stamp: int, every: int
) -> None:
    """The release first (the gripper waits for it), the state, then the command: the
    cell reads the release and the state of a tick once its command is in. The state
    goes out when the phase, the watchdog or the gripper change, and every `every`
    ticks besides (α and the score)."""
    if tick.release:
        ep.release.write(Bool(True))
        log.info("handover %d: release at t=%.3f s", node.handover, tick.t_s)
    o = tick.out
    if o is not None:
        key = (o.phase, o.watchdog, o.gripper_open, node.handover)
        if key != node.last_state or node.ticks % every == 0:
            node.last_state = key
            fields = state_fields(
                o.phase.value, o.alpha, o.probability, o.watchdog, node.handover, o.gripper_open
            )
            write_raw(ep.state, encode_diagnostic_status(*fields))
    cmd.send(tick.qdot_cmd, tick.q, stamp)
