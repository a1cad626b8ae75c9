"""`handover-ml sim-cell`: the simulated cell of `replay` as a robot on the UR driver's topics.

Each episode is `replay`'s closed-loop episode (seed S, index i: the scenario, its fault,
the world, the ISO monitor, the outcome rule), with the controller replaced by whatever
node answers on the wire. At every tick the cell publishes, in this order: the start
(once, when the person's reach begins: `replay`'s request), the grasp signal (with
`grasp_signal`: the simulated hand holds the object), the wrench (flange frame `tool0`,
only a new reading: a stalled sensor publishes nothing), the hand pose and the person's
other points (base frame: each tracker frame once, when `sim_generator.tracker`
delivers it, stamped with its capture time; none while not tracked), `/clock`
(lockstep), and the joint state last. Before an episode's first tick it publishes the
tool description (latched) and waits for its acknowledgement.

Commands are applied as the UR driver's controllers apply them
(`handover_live.ur`): on the velocity interface the last command is held with no
timeout (`forward_velocity_controller`), unless `command_timeout_ms` models a cell that
adds one; on the trajectory interface the arm follows the streamed points, holds
position when they end and aborts on `cmd_timeout` (`TrajectoryFollower`). A release
message opens the gripper for the rest of the episode.

A command answers tick k when its DDS source timestamp is not older than tick k's stamp
(`control` writes the joint state's stamp; a ROS 2 node writes its own clock, which is
later). `lockstep`: the world steps when tick k's answer arrives, or after
`lockstep_timeout_ms` (a missed tick: the held command), and what comes after the
answer waits for tick k + 1 (a node's timer zero on a loaded host is not the answer);
stamps are simulated time (continuous over the episodes) and `/clock` goes out, so a run
is deterministic.
Without it the cell runs at wall-clock 500 Hz as ros2_control runs a UR: at T0 + k·dt
tick k is published, and the command in by then (the answer to tick k - 1) drives the
arm over the period; an answer that comes after the next tick went out is a missed tick
(the held command runs on). So on the wire, in real time, a command acts one period
after the state it answers, as on the robot; in lockstep, as in `replay`, in the same
period.

The controller's phase, when a state topic is heard (`diagnostic_msgs/DiagnosticStatus`,
as `control` publishes it), gives the outcome `abort` (its fault) and the end of the
handover (DONE) as in `replay`; without one, an episode ends by the other outcomes or
`max_duration_s`.
"""

from __future__ import annotations

import gc
import logging
import math
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import Field

from controller.config import ControllerConfig
from controller.handover import Phase, stamp_ns, tick_time_s
from handover_closed_loop.config import ReplayConfig
from handover_closed_loop.episode import (
    EpisodeResult,
    LoopEnd,
    episode_outcome,
    episode_result,
    replay_sim_config,
    start_episode,
)
from handover_closed_loop.faults import STOPPING_FAULTS, FaultConfig
from handover_closed_loop.iso_monitor import WorldState
from handover_closed_loop.results import ReplayRun, summarize_episodes, write_closed_loop
from handover_core.config import StrictModel
from handover_core.errors import ConfigError, TransportError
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
    Clock,
    DiagnosticStatus,
    Empty,
    Float64MultiArray,
    JointState,
    JointTrajectory,
    PoseArray,
    PoseStamped,
    String,
    WrenchStamped,
    clock,
    decode_float64_multi_array,
    decode_joint_trajectory,
    encode_joint_state,
    encode_pose_array,
    encode_pose_stamped,
    encode_wrench_stamped,
)
from handover_live.ur import (
    BASE_FRAME,
    COMMAND_TOPICS,
    GRASP_TOPIC,
    WRENCH_FRAME,
    CommandInterface,
    JointOrder,
    ToolDescription,
    TrajectoryFollower,
    WireTopics,
    read_state,
    trajectory_rejection,
)

log = logging.getLogger(__name__)

# Simulated time between two episodes' stamps (the clock never goes back).
EPISODE_GAP_S = 1.0
PHASES = {p.value for p in Phase}
# Faults the cell does not apply: the detector's lives in the controller's process; a
# protective stop is carried out and measured by replay's loop only
# (`handover_closed_loop.stops`).
CONTROLLER_FAULTS = ("detector_error", "protective_stop")


class CellTopics(WireTopics):
    grasp: str = GRASP_TOPIC
    clock: str = "/clock"


class SimCellConfig(StrictModel):
    """How the simulated cell speaks on the wire (besides `replay`'s episode config)."""

    topics: CellTopics = CellTopics()
    command_interface: CommandInterface = "trajectory"
    command_timeout_ms: float | None = Field(
        None, gt=0, description="velocity interface: zero after this long without a command"
    )
    trajectory_cmd_timeout_s: float = Field(
        0.1, gt=0, description="the trajectory controller's cmd_timeout (from the trajectory's end)"
    )
    trajectory_kp_per_s: float = Field(
        20.0, ge=0, description="the trajectory controller's position gain"
    )
    lockstep: bool = False
    lockstep_timeout_ms: float = Field(
        2000.0, gt=0, description="lockstep: no answer within this: a missed tick"
    )
    grasp_signal: bool = False
    domain_id: int = Field(0, ge=0, le=MAX_DOMAIN_ID)
    qos: QosName = "reliable"
    wait_controller_s: float = Field(
        30.0, ge=0, description="how long to wait for a node on the command topic"
    )


@dataclass
class CellEpisodeResult(EpisodeResult):
    """A row of the cell's `episodes.csv`: `replay`'s, with the wire's figures."""

    ticks_published: int = 0
    commands: int = 0
    commands_per_tick: float = float("nan")
    missed_ticks: int = 0
    commands_rejected: int = 0  # as the arm's controller rejects them (logged)
    latency_p50_us: float = float("nan")
    latency_p99_us: float = float("nan")
    latency_max_us: float = float("nan")
    cell_tick_p50_us: float = float("nan")  # the cell's own work per tick (not waiting)
    cell_tick_p99_us: float = float("nan")
    # Real time: the ticks whose own work ran past the next one's due time (the cell's
    # clock then restarts from the late tick, as a simulator that loses real time does),
    # and how late the cell published a tick against its schedule (its sleep's overshoot).
    cell_overruns: int = 0
    publish_late_p50_us: float = float("nan")
    publish_late_p99_us: float = float("nan")


@dataclass
class WireTrace:
    """Per tick of one episode on the wire: what arrived and what the arm did."""

    t_s: list[float] = field(default_factory=list)
    # Lockstep: tick k's answer came before the timeout; real time: the command that ran
    # over tick k answered tick k - 1 (it came within its period).
    answered: list[bool] = field(default_factory=list)
    applied_max_rad_s: list[float] = field(default_factory=list)  # max |q_dot| applied
    true_max_rad_s: list[float] = field(default_factory=list)  # max |q_dot| of the arm
    gripper_open: list[bool] = field(default_factory=list)
    # Real time: how late the tick went out against the cell's schedule (us), and
    # whether the cell's own work for it ran past the next tick's due time.
    late_us: list[float] = field(default_factory=list)
    overran: list[bool] = field(default_factory=list)


class _NoDetector:
    """`start_episode` builds a controller the cell does not run; it needs a detector."""

    probability = float("nan")

    def reset(self) -> None:
        pass

    def push(self, wrench: np.ndarray) -> bool:
        return False


@dataclass
class _WireOut:
    """What the cell knows of the controller's tick (`Tally.note`, `episode_outcome`)."""

    phase: Phase = Phase.IDLE
    gripper_open: bool = False
    watchdog: str = ""
    iso_point: int = -1  # the controller's own ISO figures are not on the wire
    iso_excess_m_s: float = -math.inf
    cmd_excess_m_s: float = -math.inf
    lp_feasible: bool = True


class _Wire:
    """The cell's endpoints, and the commands as they arrive."""

    def __init__(self, transport: Transport, cfg: SimCellConfig) -> None:
        t = cfg.topics
        self.cfg = cfg
        self.command_topic = t.command or COMMAND_TOPICS[cfg.command_interface]
        self.trajectory = cfg.command_interface == "trajectory"
        cmd_type = JointTrajectory if self.trajectory else Float64MultiArray
        self.joints = transport.writer(t.joint_states, JointState, cfg.qos)
        self.wrench = transport.writer(t.wrench, WrenchStamped, cfg.qos)
        self.hand = transport.writer(t.hand, PoseStamped, cfg.qos)
        self.body = transport.writer(t.body, PoseArray, cfg.qos)
        self.start = transport.writer(t.start, Empty)
        self.grasp = transport.writer(t.grasp, Bool, cfg.qos) if cfg.grasp_signal else None
        self.tool = transport.writer(t.tool, String, "latched")
        self.clock = transport.writer(t.clock, Clock, "sensor-data") if cfg.lockstep else None
        self.command = transport.reader(self.command_topic, cmd_type, "reliable", 50)
        self.release = transport.reader(t.release, Bool)
        self.state = transport.reader(t.state, DiagnosticStatus, "reliable", 50)
        self.waitset = transport.waitset([self.command])
        self.expected = {
            t.joint_states: [JointState],
            t.wrench: [WrenchStamped],
            t.hand: [PoseStamped],
            t.body: [PoseArray],
            t.start: [Empty, Bool],
            self.command_topic: [cmd_type],
            t.release: [Bool],
            t.state: [DiagnosticStatus],
            t.tool: [String],
        }
        self.order = JointOrder(UR_JOINT_NAMES, self.command_topic)


@dataclass
class _Applied:
    """The command the arm applies, as the chosen controller holds it."""

    velocity: list[float]
    velocity_t_s: float  # when the last velocity command arrived (simulated time)
    follower: TrajectoryFollower
    gripper_open: bool = False
    rejected: int = 0  # commands the arm's controller would reject (`_reject`)


def _reject(wire: _Wire, applied: _Applied, why: str) -> None:
    """A command the arm's controller rejects (logged, the first of an episode): the
    arm keeps what it was doing, as ros2_controllers' controllers do."""
    applied.rejected += 1
    if applied.rejected == 1:
        log.warning(
            "command on %s rejected, as the arm's controller rejects it: %s (the arm keeps "
            "its last command; further ones counted)",
            wire.command_topic,
            why,
        )


def _take_commands(
    wire: _Wire, applied: _Applied, tick_ns: int, t_s: float, t0_ns: int, upto_answer: bool
) -> tuple[int, bool]:
    """Apply every command waiting (`upto_answer`: up to the first that answers the
    tick, the rest wait for the next one); returns (how many, whether one answers the
    tick stamped `tick_ns`). `t0_ns`: the stamp of the episode's t = 0."""
    n, answered = 0, False
    for raw, src in take_raw(wire.command, 1 if upto_answer else 50):
        n += 1
        answered = answered or src >= tick_ns
        if wire.trajectory:
            stamp, names, points = decode_joint_trajectory(raw)
            if 0 < stamp < t0_ns:  # stamped before this episode: the last one's
                continue
            why = trajectory_rejection(wire.order, names, points)
            if why is not None:  # the controller rejects it and keeps its trajectory
                _reject(wire, applied, why)
                continue
            idx = wire.order.index(names)
            pts = [
                ([p[i] for i in idx], [v[i] for i in idx] if v else [0.0] * 6, ns)
                for p, v, ns in points
            ]
            start_s = t_s if stamp == 0 else tick_time_s(stamp - t0_ns)
            applied.follower.set(start_s, pts)
        else:
            values = decode_float64_multi_array(raw)
            if len(values) != 6:  # the forward command controller ignores it
                _reject(wire, applied, f"{len(values)} values, the arm has 6")
                continue
            applied.velocity = [float(v) for v in values]
            applied.velocity_t_s = t_s
    return n, answered


def _await_answer(
    wire: _Wire,
    applied: _Applied,
    ns: int,
    t_s: float,
    t0_ns: int,
    t_pub: float,
    end: float,
    upto_answer: bool,
) -> tuple[int, bool, float]:
    """Take the commands until one answers the tick stamped `ns` or `end` (perf_counter
    s) passes; returns (commands taken, answered, its latency from `t_pub` in us).
    `upto_answer` (lockstep): what comes after the answer is the next tick's (a node's
    timer zero sent after it must not replace it)."""
    n_all = 0
    while True:
        n, ans = _take_commands(wire, applied, ns, t_s, t0_ns, upto_answer)
        n_all += n
        if ans:
            return n_all, True, (time.perf_counter() - t_pub) * 1e6
        if n and upto_answer:
            continue
        left = end - time.perf_counter()
        if left <= 0:
            return n_all, False, math.nan
        wire.waitset.wait(wait_ns(min(left, 0.1) * 1e3))


def _take_release_state(wire: _Wire, applied: _Applied, out: _WireOut) -> None:
    for s in wire.release.take(N=16):
        if isinstance(s, Bool) and s.data:
            applied.gripper_open = True
    # (A node that leaves disposes of its writer: an invalid sample, no state.)
    states = [read_state(s) for s in wire.state.take(N=50) if isinstance(s, DiagnosticStatus)]
    for st in states:
        # DONE holds for the rest of the episode: the node resets to IDLE for its next
        # handover at once, and a cell that took both states at one tick (real time, a
        # late cell) would never see the controller back at rest.
        if st["phase"] in PHASES and out.phase is not Phase.DONE:
            out.phase = Phase(st["phase"])
    if states:
        # A watchdog in any state of the take stopped the arm at this tick.
        out.watchdog = next((w for st in states if (w := st.get("watchdog", ""))), "")
    out.gripper_open = applied.gripper_open


def _qdot(cfg: SimCellConfig, applied: _Applied, t_s: float, q: np.ndarray) -> np.ndarray:
    if cfg.command_interface == "trajectory":
        return np.array(applied.follower.velocity(t_s, q.tolist()))
    if (
        cfg.command_timeout_ms is not None
        and t_s - applied.velocity_t_s > cfg.command_timeout_ms / 1e3
    ):
        return np.zeros(6)
    return np.array(applied.velocity)


def _sleep_until(due: float) -> None:
    """Sleep (not spin: the DDS threads and the controller's process need the cores;
    a sleep overshoots by ~0.1 ms, a 20th of a period)."""
    left = due - time.perf_counter()
    if left > 0:
        time.sleep(left)


@dataclass
class _Clock:
    """Stamps (ns) of the cell: simulated time in lockstep, else wall time; continuous
    over the episodes."""

    lockstep: bool
    offset_ns: int = NS_PER_S  # not 0: a trajectory stamped 0 starts "now"

    def stamp(self, t_s: float) -> int:
        return self.offset_ns + stamp_ns(t_s)


def _publish_tick(
    wire: _Wire,
    ns: int,
    obs: Any,
    wrench: np.ndarray,
    wrench_ns: int | None,
    person: tuple[np.ndarray, np.ndarray, int] | None,
) -> None:
    if wire.grasp is not None:
        wire.grasp.write(Bool(bool(obs.object_in_hand)))
    if wrench_ns is not None:
        write_raw(wire.wrench, encode_wrench_stamped(wrench.tolist(), wrench_ns, WRENCH_FRAME))
    if person is not None:  # (hand, body points, their frame's stamp)
        hand, body, person_ns = person
        write_raw(wire.hand, encode_pose_stamped(hand.tolist(), person_ns, BASE_FRAME))
        write_raw(wire.body, encode_pose_array(body.tolist(), person_ns, BASE_FRAME))
    if wire.clock is not None:
        wire.clock.write(clock(ns))
    write_raw(
        wire.joints,
        encode_joint_state(UR_JOINT_NAMES, obs.q.tolist(), obs.qdot.tolist(), ns),
    )


def run_cell_episode(
    wire: _Wire,
    cclock: _Clock,
    ctrl_cfg: ControllerConfig,
    replay_cfg: ReplayConfig,
    sim_cfg: Any,
    seed: int,
    index: int,
    fault_name: str | None,
    fault_cfg: FaultConfig,
    mcap_path: Path | None,
    stop: threading.Event,
    trace: WireTrace | None = None,
) -> CellEpisodeResult | None:
    """One episode on the wire (None: stopped before its end); `trace` gets its ticks."""
    from sim_generator.tracker import episode_tracker

    cfg = wire.cfg
    wall0, cpu0 = time.perf_counter(), time.process_time()
    ep = start_episode(
        ctrl_cfg,
        sim_cfg,
        _NoDetector(),
        seed,
        index,
        fault_name,
        fault_cfg,
        False,
        replay_cfg.monitor,
    )
    world, tally, inject, fault, obs = ep.world, ep.tally, ep.inject, ep.fault, ep.obs
    # The person's points through the tracker, as replay's loop has them.
    tracker = episode_tracker(world.cfg, ep.scenario.seed, ep.scenario.index)
    last_frame_t = -math.inf
    ecfg = ep.ctrl.cfg
    capsule = next((c for c in ecfg.safety.tool_capsules if c.name == "object"), None)
    tool = ToolDescription(
        name=ep.scenario.obj.name,
        tcp_m=ecfg.kinematics.tcp_m,
        object_capsule=capsule,
        detector_torque_point_m=tuple(ep.scenario.torque_point_m),
        contact_area_cm2=ecfg.safety.tool_contact_area_cm2,
    )
    wire.tool.write(tool.to_message())
    if not wire.tool.wait_for_acks(wait_ns(2000)):
        log.warning("episode %d: the tool description was not acknowledged", index)
    dt = world.dt_s
    if not cclock.lockstep:
        cclock.offset_ns = time.time_ns()
    t0_ns = cclock.offset_ns
    # What the last episode's controller sent after its end is not this episode's.
    take_raw(wire.command, 1000)
    applied = _Applied(
        [0.0] * 6, 0.0, TrajectoryFollower(6, cfg.trajectory_kp_per_s, cfg.trajectory_cmd_timeout_s)
    )
    applied.follower.reset(obs.q.tolist())
    wout = _WireOut()
    # The MCAP's ticks, written once the episode is over: not in the 2 ms loop.
    logged: list[tuple[Any, ...]] | None = [] if mcap_path is not None else None
    stopping = fault is not None and fault.name in STOPPING_FAULTS
    stop_ms = math.nan
    started = False
    last_wrench_t = -math.inf
    n_ticks = round(replay_cfg.max_duration_s / dt)
    monitored: list[tuple[WorldState, bool]] = []
    latencies: list[float] = []
    busy_us: list[float] = []  # the cell's own work per tick (publish, monitor, step)
    late_us: list[float] = []  # real time: each tick's publication after its schedule
    overruns = 0
    missed = commands = published = 0
    outcome = None
    lock_s = cfg.lockstep_timeout_ms / 1e3
    t_wall0 = time.perf_counter()
    fresh = False  # real time: the answer to the last tick came in its period
    try:
        for tick in range(n_ticks):
            if stop.is_set():
                return None
            if fault is not None:
                late = inject.late_ticks(obs.t_s, tick, dt, fault_cfg.tick_late_every)
                for _ in range(late):  # a late tick: the world runs on, nothing published
                    if obs.object_dropped:
                        break
                    obs = world.step(_qdot(cfg, applied, obs.t_s, obs.q), applied.gripper_open)
                lunge = inject.lunge_offset(
                    obs.t_s,
                    obs.hand_pos_m - world.person_offset_m,
                    lambda: world.link_points_m()[-1],
                )
                world.person_offset_m = np.zeros(3) if lunge is None else lunge
                tracked, seen = inject.hand(obs.t_s, obs.hand_tracked, obs.hand_pos_m)
                wrench, wrench_t = inject.wrench(obs.t_s, obs.wrench)
            else:
                tracked, seen, wrench, wrench_t = (
                    obs.hand_tracked,
                    obs.hand_pos_m,
                    obs.wrench,
                    obs.t_s,
                )
            ns = cclock.stamp(obs.t_s)
            t_tick = time.perf_counter()
            if not cclock.lockstep:
                late_us.append((t_tick - t_wall0 - obs.t_s) * 1e6)
            wait_us = 0.0
            if not started and obs.phase != "idle":
                wire.start.write(Empty())
                wire.start.wait_for_acks(wait_ns(500))
                started = True
            new_wrench = wrench_t > last_wrench_t
            if new_wrench:
                last_wrench_t = wrench_t
            # A tracker frame goes out once, when delivered, stamped with its capture.
            frame = tracker.observe(obs.t_s, seen, obs.body_m, tracked)
            person = None
            if frame is not None and frame.stamp_s > last_frame_t:
                last_frame_t = frame.stamp_s
                person = (frame.hand_m, frame.body_m, cclock.stamp(frame.stamp_s))
            _publish_tick(
                wire,
                ns,
                obs,
                wrench,
                cclock.stamp(wrench_t) if new_wrench else None,
                person,
            )
            t_pub = time.perf_counter()
            published += 1
            # The ISO monitor judges the recorded states after the episode: its ~0.3 ms a
            # tick is not taken from the period the cell must keep.
            monitored.append((WorldState.of(world.data), tally.robot_holds(obs)))
            if cclock.lockstep:  # the world waits for tick k's answer
                t_w = time.perf_counter()
                n, answered, lat = _await_answer(
                    wire, applied, ns, obs.t_s, t0_ns, t_pub, t_pub + lock_s, True
                )
                wait_us = (time.perf_counter() - t_w) * 1e6
                commands += n
                if answered:
                    latencies.append(lat)
                else:
                    missed += 1
            else:  # ros2_control's cycle: the command in by now runs this period
                answered = fresh
            _take_release_state(wire, applied, wout)
            qdot = _qdot(cfg, applied, obs.t_s, obs.q)
            if (
                stopping
                and math.isnan(stop_ms)
                and obs.t_s >= fault.t_s
                and wout.watchdog
                and not np.any(qdot)
            ):
                stop_ms = (obs.t_s - fault.t_s) * 1e3
            tally.note(obs, wout)
            if trace is not None:
                trace.t_s.append(obs.t_s)
                trace.answered.append(answered)
                trace.applied_max_rad_s.append(float(np.max(np.abs(qdot))))
                trace.true_max_rad_s.append(float(np.max(np.abs(obs.qdot))))
                trace.gripper_open.append(applied.gripper_open)
            if logged is not None:
                logged.append(
                    (
                        obs.t_s,
                        obs.wrench,
                        obs.q,
                        obs.qdot,
                        applied.gripper_open,
                        obs.hand_pos_m if obs.hand_tracked else None,
                    )
                )
            obs = world.step(qdot, applied.gripper_open)
            busy_us.append((time.perf_counter() - t_tick) * 1e6 - wait_us)
            if not cclock.lockstep:
                overran = time.perf_counter() > t_wall0 + obs.t_s
                # Tick k's answer may come until tick k + 1 goes out (T0 + (k + 1) dt).
                n, fresh, lat = _await_answer(
                    wire, applied, ns, obs.t_s, t0_ns, t_pub, t_wall0 + obs.t_s, False
                )
                commands += n
                if fresh:
                    latencies.append(lat)
                else:
                    missed += 1
                if trace is not None:
                    trace.late_us.append(late_us[-1])
                    trace.overran.append(overran)
                if overran:
                    # Tick k + 1 goes out now and the schedule counts from it: a cell that
                    # ran on behind its schedule would publish with no period left for
                    # the node, and count the node's misses for its own lateness.
                    overruns += 1
                    t_wall0 = time.perf_counter() - obs.t_s
                _sleep_until(t_wall0 + obs.t_s)
            tally.after_step(obs.t_s, wout.phase, replay_cfg.settle_s)
            outcome = episode_outcome(obs, wout, tally, replay_cfg, tick == n_ticks - 1)
            if outcome is not None:
                break
    finally:
        if logged is not None and mcap_path is not None:
            from handover_core.mcap_log import EpisodeMcap

            with EpisodeMcap(mcap_path) as writer:
                for row in logged:
                    writer.tick(*row)
    for state, held in monitored:
        tally.add(tally.monitor.tick(state, held))
    if cclock.lockstep:
        cclock.offset_ns = cclock.stamp(obs.t_s + EPISODE_GAP_S)
    base = episode_result(
        ep, LoopEnd(outcome or "timeout", obs, [], stop_ms), seed, index, wall0, cpu0
    )
    lat = np.asarray(latencies) if latencies else np.full(1, np.nan)
    late = np.asarray(late_us) if late_us else np.full(1, np.nan)
    return CellEpisodeResult(
        **{k: getattr(base, k) for k in EpisodeResult.__dataclass_fields__},
        ticks_published=published,
        commands=commands,
        commands_per_tick=commands / max(published, 1),
        missed_ticks=missed,
        commands_rejected=applied.rejected,
        latency_p50_us=float(np.percentile(lat, 50)),
        latency_p99_us=float(np.percentile(lat, 99)),
        latency_max_us=float(np.max(lat)),
        cell_tick_p50_us=float(np.percentile(busy_us, 50)) if busy_us else math.nan,
        cell_tick_p99_us=float(np.percentile(busy_us, 99)) if busy_us else math.nan,
        cell_overruns=overruns,
        publish_late_p50_us=float(np.percentile(late, 50)),
        publish_late_p99_us=float(np.percentile(late, 99)),
    )


def _wait_for_controller(wire: _Wire, cfg: SimCellConfig, stop: threading.Event) -> None:
    t_end = time.monotonic() + cfg.wait_controller_s
    while not wire.command.get_matched_publications():
        if stop.is_set():
            return
        if time.monotonic() > t_end:
            raise TransportError(
                f"no node publishes {wire.command_topic} after {cfg.wait_controller_s:.0f} s"
            )
        time.sleep(0.05)
    # Its readers of the cell's topics match after its writer: wait for the joint states'.
    while not wire.joints.get_matched_subscriptions() and time.monotonic() < t_end:
        time.sleep(0.05)


def sim_cell(
    ctrl_cfg: ControllerConfig,
    replay_cfg: ReplayConfig,
    sim_cfg: Any,
    cfg: SimCellConfig,
    episodes: int,
    seed: int,
    impacts: bool,
    out_dir: Path | None,
    faults: Sequence[str | None] | None = None,
    fault_cfg: FaultConfig | None = None,
    stop: threading.Event | None = None,
    on_ready: Callable[[], None] | None = None,
    progress: bool = False,
    traces: dict[int, WireTrace] | None = None,
) -> ReplayRun:
    """`episodes` handovers on the wire; `episodes.csv`, `summary.json` and the MCAP of
    each episode into `out_dir` when given; each episode's `WireTrace` into `traces`."""
    stop = stop or threading.Event()
    bad = sorted({f for f in faults or () if f in CONTROLLER_FAULTS})
    if bad:
        where = (
            "happens in the controller's process" if bad[0] == "detector_error" else "is replay's"
        )
        raise ConfigError(f"fault {bad[0]} {where}: run it with replay")
    fault_cfg = fault_cfg or FaultConfig()
    scfg = replay_sim_config(sim_cfg, impacts)
    plan = list(faults) if faults is not None else [None] * episodes
    mcap_dir = None
    if out_dir is not None and replay_cfg.mcap:
        mcap_dir = out_dir / "mcap"
        mcap_dir.mkdir(parents=True, exist_ok=True)
    results: list[CellEpisodeResult] = []
    t_run = time.perf_counter()
    with stop_on_signals(stop):
        transport = Transport(cfg.domain_id)
        try:
            wire = _Wire(transport, cfg)
            if on_ready is not None:
                on_ready()
            _wait_for_controller(wire, cfg, stop)
            cclock = _Clock(cfg.lockstep)
            gc.freeze()  # MuJoCo, the models: the collector walks only what the loop makes
            with progress_bar(progress) as bar:
                task = bar.add_task("sim-cell", total=episodes, status="")
                for i in range(episodes):
                    transport.check_types(wire.expected)
                    mcap = mcap_dir / f"episode_{i:03d}.mcap" if mcap_dir is not None else None
                    res = run_cell_episode(
                        wire,
                        cclock,
                        ctrl_cfg,
                        replay_cfg,
                        scfg,
                        seed,
                        i,
                        plan[i],
                        fault_cfg,
                        mcap,
                        stop,
                        None if traces is None else traces.setdefault(i, WireTrace()),
                    )
                    if res is None:
                        break
                    results.append(res)
                    log.info(
                        "episode %d: %s (release %.3f s, %d missed ticks, latency p99 %.0f us)",
                        i,
                        res.outcome,
                        res.release_s,
                        res.missed_ticks,
                        res.latency_p99_us,
                    )
                    bar.update(task, completed=i + 1, status=res.outcome)
        finally:
            close(transport)
    return _run_record(
        results, cfg, ctrl_cfg, replay_cfg, scfg, seed, impacts, faults, t_run, out_dir
    )


def _run_record(
    results: list[CellEpisodeResult],
    cfg: SimCellConfig,
    ctrl_cfg: ControllerConfig,
    replay_cfg: ReplayConfig,
    scfg: Any,
    seed: int,
    impacts: bool,
    faults: Sequence[str | None] | None,
    t_run: float,
    out_dir: Path | None,
) -> ReplayRun:
    from handover_closed_loop.results import summarize_faults

    summary = summarize_episodes(results, {"step_p50_us": math.nan, "step_p99_us": math.nan})
    if faults is not None:
        summary["faults"] = summarize_faults(results)
    ticks = sum(r.ticks_published for r in results)
    missed = sum(r.missed_ticks for r in results)
    overruns = sum(r.cell_overruns for r in results)
    lat = [r.latency_p99_us for r in results if math.isfinite(r.latency_p99_us)]
    summary["wire"] = {
        "command_interface": cfg.command_interface,
        "lockstep": cfg.lockstep,
        "command_timeout_ms": cfg.command_timeout_ms,
        "ticks": ticks,
        "commands": sum(r.commands for r in results),
        "missed_ticks": missed,
        "missed_fraction": missed / ticks if ticks else math.nan,
        "cell_overruns": overruns,
        "cell_overrun_fraction": overruns / ticks if ticks else math.nan,
        "latency_p50_us_median": float(np.median([r.latency_p50_us for r in results]))
        if results
        else math.nan,
        "latency_p99_us_max": max(lat, default=math.nan),
    }
    summary["run_wall_s"] = time.perf_counter() - t_run
    summary.update(
        detector="(on the wire)",
        controller="wire",
        seed=seed,
        impacts=impacts,
        config={
            "controller": ctrl_cfg.model_dump(mode="json"),
            "replay": replay_cfg.model_dump(mode="json"),
            "sim": scfg.model_dump(mode="json"),
            "cell": cfg.model_dump(mode="json"),
        },
    )
    run = ReplayRun("sim-cell", "(on the wire)", "wire", results, {}, summary)
    if out_dir is not None:
        write_closed_loop(run, out_dir)
    return run
