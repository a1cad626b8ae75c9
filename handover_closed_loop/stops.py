"""Protective stops executed and measured (`replay --faults protective_stop`).

A UR e-Series protective (safeguard) stop is a stop category 2 of IEC 60204-1 (SS2 of
IEC 61800-5-2): "Stop the robot with power available to the drives, while maintaining
the trajectory" (UR5e User Manual, sec. 3.2 Stop Categories, and its Safety Functions
Table, SF2 "Safeguard Stop (Protective Stop according to ISO 10218-1)"). The cell's arm
brakes so (`ramp_command`): from the stop's start every joint's velocity command ramps
linearly to zero from the joint's measured velocity, all joints reaching zero together
(the path is kept), the slowest-to-stop joint at its deceleration limit. The arm's drive
follows that ramp with its own velocity loop (`sim_generator.world`: velocity servos),
whatever the controller commands meanwhile; the gripper keeps its state (the program is
paused). The stop is latched, as on the robot, until an operator resets it (not
simulated).

The stop is judged against what the controller's SSM assumed when it began
(`assumed_stop`): from the stop's command, the arm's reaction that T_r budgets
(`arm_reaction_s`, at speed) and then the stopping time T_s and, per robot point moving
at v_r, the stopping distance S_s, by the controller's stopping model
(`SafetyConfig.stopping`) and its config values. The measured figures come from the
simulator's true state (`StopMeter`): the time from the stop's start until every point
of the arm stays within a millimetre of where it comes to rest, and for every robot
geom (the arm's links, the gripper and its fingers, the object while the gripper holds
it) the farthest any of its points gets from where it was at the stop's start. The
ratios measured / assumed must not exceed 1 for SSM's separation to hold.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np

from controller.safety import joint_stop_time_s
from handover_closed_loop.iso_monitor import ARM_BODIES, FINGER_BODIES, OBJECT_BODY

N_ARM_JOINTS = 6


def ramp_stop_time_s(qdot0_rad_s: Sequence[float], decel_rad_s2: Sequence[float]) -> float:
    """How long the path-keeping ramp from `qdot0_rad_s` lasts: every joint reaches zero
    together, so the ramp is as long as the slowest joint's stop at its deceleration,
    max_j |q'_j| / a_j (the rule of `controller.safety.joint_stop_time_s`)."""
    return joint_stop_time_s(qdot0_rad_s, decel_rad_s2)


def ramp_command(qdot0_rad_s: Sequence[float], since_s: float, ramp_s: float) -> list[float]:
    """The joint velocity command `since_s` after the stop's start: q'_0 (1 - t / T), zero
    from T on (a linear ramp of every joint together, IEC 60204-1 category 2: the drives
    brake along the path)."""
    if ramp_s <= 0.0:
        return [0.0] * len(qdot0_rad_s)
    s = 1.0 - since_s / ramp_s
    s = s if s > 0.0 else 0.0
    return [s * v for v in qdot0_rad_s]


@dataclass(frozen=True)
class AssumedStop:
    """What SSM assumed when the stop began: T_s, and per robot point S_s."""

    time_s: float
    distances_m: tuple[float, ...]


def assumed_stop(
    qdot_rad_s: Sequence[float],
    point_speeds_m_s: Sequence[float],
    stopping: str,
    qdd_max_rad_s2: Sequence[float],
    dt_s: float,
    max_decel_m_s2: float,
    reaction_s: float = 0.0,
) -> AssumedStop:
    """T_s and S_s of the controller's stopping model (`SafetyConfig.stopping`) at the
    measured joint speeds `qdot_rad_s`, for robot points moving at `point_speeds_m_s`,
    from the stop's command on: with `reaction_s`, the arm's reaction to a command that
    SSM's T_r budgets before the stop (`SafetyConfig.arm_reaction_s`), at speed (its
    time added to T_s, v_r times it to S_s).

    "joint_limits" (`SafetyLayer.rows`): T_s = max_j |q'_j| / q''_max_j plus
    one control period (the tick's command can still raise the speeds), and S_s =
    v_r T_s / 2, the distance of a linear stop (`controller.safety.
    ssm_speed_limit_stop_time`). "constant_decel" (the paper's eq. 2): a point at v_r
    stops in v_r / a_max over v_r^2 / (2 a_max); T_s is the longest of them."""
    r = reaction_s
    if stopping == "joint_limits":
        t_s = joint_stop_time_s(qdot_rad_s, qdd_max_rad_s2) + dt_s
        return AssumedStop(r + t_s, tuple(v * (r + t_s / 2.0) for v in point_speeds_m_s))
    t_s = max((v / max_decel_m_s2 for v in point_speeds_m_s), default=0.0)
    return AssumedStop(
        r + t_s, tuple(v * r + v * v / (2.0 * max_decel_m_s2) for v in point_speeds_m_s)
    )


def rotation_angle_rad(q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
    """The angle of the rotation between unit quaternions (rows of `q0`, `q1`, w x y z):
    of r = conj(q0) q1, 2 atan2(|r_xyz|, |r_w|) (acos of r_w loses the small angles)."""
    w0, v0, w1, v1 = q0[..., :1], q0[..., 1:], q1[..., :1], q1[..., 1:]
    rw = np.sum(q0 * q1, axis=-1)
    rv = w0 * v1 - w1 * v0 - np.cross(v0, v1)
    return 2.0 * np.arctan2(np.linalg.norm(rv, axis=-1), np.abs(rw))


@dataclass(frozen=True)
class StopSettings:
    """The stop's settings (`FaultConfig.protective_stop_*`, where each is sourced)."""

    decel_scale: float  # the arm's deceleration over the controller's q''_max
    rest_rad_s: float  # every arm joint slower than this: at rest
    settle_s: float  # how long after the ramp's end the arm is watched
    min_distance_m: float  # points whose S_s is below this have no distance ratio
    settled_m: float = 1e-3  # stopped: every point within this of where it comes to rest


@dataclass
class StopMeter:
    """One protective stop of a world: the ramp it commands and what it measures.

    `command` once per tick from the stop's start: the arm's command; `finished` once the
    arm has been watched `settle_s` past the ramp's end and is at rest; then `record`.
    A geom's stopping distance is measured on the world's true poses (MuJoCo's kinematics
    of its joint positions) as the farthest any of its points gets from where it was at
    the stop's start, over the whole stop (the distance the separation can shrink by;
    UR's hardware manual, sec. 9, measures "from where the stop is initiated to the
    final position", which this bounds): per tick an upper bound, the centre's
    displacement plus the rotation angle times the geom's bounding radius. The path
    length is not it: after the ramp the servo's position loop draws a joint that ran
    past its target back a little, which a path length would count twice.
    The fingers and the held object are taken rigid with the tool: the gripper finishing
    an opening it had begun (a protective stop pauses the program, not the gripper's
    own motion), or the object moving in the grip or with the person's hand, is not the
    arm's stop."""

    model: Any
    settings: StopSettings
    stopping: str
    qdd_max_rad_s2: tuple[float, ...]
    dt_s: float
    max_decel_m_s2: float
    reaction_s: float = 0.0  # SSM's budget for the arm's reaction (`arm_reaction_s`)
    t0_s: float = math.nan
    qdot0: list[float] = field(default_factory=list)
    ramp_s: float = 0.0
    gripper_open: bool = False
    assumed: AssumedStop | None = None
    finished: bool = False
    _data: Any = None
    _bodies: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    _local: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    _rbound: np.ndarray = field(default_factory=lambda: np.zeros(0))
    _names: list[str] = field(default_factory=list)
    _pose0: tuple[np.ndarray, np.ndarray] | None = None  # centres, body quaternions at t0
    _moved_m: np.ndarray = field(default_factory=lambda: np.zeros(0))
    _pending: str | None = None  # an outcome decided before the arm was at rest
    # Per tick from the stop's start: (t, the geoms' centres, their bodies' quaternions).
    _track: list[tuple[float, np.ndarray, np.ndarray]] = field(default_factory=list)

    @property
    def started(self) -> bool:
        return not math.isnan(self.t0_s)

    def command(
        self, t_s: float, qpos: np.ndarray, qvel: np.ndarray, gripper_open: bool, held: bool
    ) -> list[float]:
        """The arm's command at tick `t_s` of the stop (world state `qpos`, `qvel`);
        `gripper_open` and `held` (the object is the robot's) count at the first tick."""
        if not self.started:
            self._start(t_s, qpos, qvel, gripper_open, held)
        else:
            self._measure(qpos, t_s)
        speed = max(abs(v) for v in qvel[:N_ARM_JOINTS].tolist())
        since = t_s - self.t0_s
        if since >= self.ramp_s + self.settings.settle_s and speed < self.settings.rest_rad_s:
            self.finished = True
        return ramp_command(self.qdot0, since, self.ramp_s)

    def outcome(self, decided: str | None, at_rest: str | None) -> str | None:
        """The episode's outcome once the stop has begun: one decided (`decided`) before
        the arm is at rest waits for the rest, so that every stop is measured whole; at
        rest the first one decided, else `at_rest` (the episode's outcome as if its time
        were up: the stop stays latched, its reset is not simulated)."""
        if self._pending is None:
            self._pending = decided
        if not self.finished:
            return None
        return self._pending or at_rest

    def _start(
        self, t_s: float, qpos: np.ndarray, qvel: np.ndarray, gripper_open: bool, held: bool
    ) -> None:
        m = self.model
        self._data = mujoco.MjData(m)
        d = self._data
        d.qpos[:] = qpos
        d.qvel[:] = qvel
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        self.t0_s, self.gripper_open = t_s, gripper_open
        self.qdot0 = qvel[:N_ARM_JOINTS].tolist()
        decel = [self.settings.decel_scale * a for a in self.qdd_max_rad_s2]
        self.ramp_s = ramp_stop_time_s(self.qdot0, decel)
        names = [m.body(int(b)).name for b in m.geom_bodyid]
        tool = m.body("tool").id
        bodies, local, rb, labels = [], [], [], []
        for g in range(m.ngeom):
            on_arm = names[g] in ARM_BODIES
            if not (on_arm or names[g] in FINGER_BODIES or (held and names[g] == OBJECT_BODY)):
                continue
            # The fingers and the object rigid with the tool: their own motion (the
            # gripper finishing an opening, the object in the grip) is not the arm's stop.
            b = int(m.geom_bodyid[g]) if on_arm else tool
            rot = d.xmat[b].reshape(3, 3)
            bodies.append(b)
            local.append(rot.T @ (d.geom_xpos[g] - d.xpos[b]))
            rb.append(float(m.geom_rbound[g]))
            labels.append(m.geom(g).name or f"{names[g]}#{g}")
        self._bodies, self._local = np.array(bodies, dtype=int), np.array(local)
        self._rbound, self._names = np.array(rb), labels
        # Each geom's fastest point at the start: |v(c)| + |w| r_bound, from the Jacobian
        # of its body at its centre (the bound `IsoMonitor` puts on a geom's points).
        jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        speeds = []
        for b, c, r in zip(self._bodies.tolist(), self._centres(), rb, strict=True):
            mujoco.mj_jac(m, d, jacp, jacr, c, b)
            speeds.append(float(np.linalg.norm(jacp @ qvel) + np.linalg.norm(jacr @ qvel) * r))
        self.assumed = assumed_stop(
            self.qdot0,
            speeds,
            self.stopping,
            self.qdd_max_rad_s2,
            self.dt_s,
            self.max_decel_m_s2,
            self.reaction_s,
        )
        self._pose0 = (self._centres(), d.xquat[self._bodies].copy())
        self._moved_m = np.zeros(len(bodies))
        self._track = [(t_s, *self._pose0)]

    def _centres(self) -> np.ndarray:
        d = self._data
        rot = d.xmat[self._bodies].reshape(-1, 3, 3)
        return d.xpos[self._bodies] + np.einsum("nij,nj->ni", rot, self._local)

    def _measure(self, qpos: np.ndarray, t_s: float) -> None:
        d = self._data
        d.qpos[:] = qpos
        mujoco.mj_kinematics(self.model, d)
        c, quat = self._centres(), d.xquat[self._bodies]
        c0, quat0 = self._pose0  # type: ignore[misc]
        # A point p of the geom at distance <= r_bound from its centre moved by at most
        # |c - c0| + 2 sin(theta / 2) r_bound <= |c - c0| + theta r_bound.
        moved = np.linalg.norm(c - c0, axis=1) + rotation_angle_rad(quat0, quat) * self._rbound
        np.maximum(self._moved_m, moved, out=self._moved_m)
        self._track.append((t_s, c, quat.copy()))

    def _settled_time_s(self) -> float:
        """From the stop's start to the first tick from which every geom's points stay
        within `settled_m` of where the arm comes to rest (its last pose): the stopping
        time as the separation sees it (the position loop's last creep, under a
        millimetre, does not count; a joint-speed threshold would make it depend on how
        fine the threshold is)."""
        _, cf, qf = self._track[-1]
        t_end = self._track[-1][0]
        for t, c, quat in reversed(self._track):
            off = np.linalg.norm(c - cf, axis=1) + rotation_angle_rad(quat, qf) * self._rbound
            if float(off.max()) > self.settings.settled_m:
                return t_end - self.t0_s
            t_end = t
        return t_end - self.t0_s

    def record(self) -> dict[str, Any]:
        """The `EpisodeResult` fields of the stop (empty: it never began). Unfinished (the
        episode's time ran out first), the ratios are lower bounds."""
        if not self.started or self.assumed is None:
            return {}
        time_s = self._settled_time_s()
        s_s = np.array(self.assumed.distances_m)
        excess = self._moved_m - s_s
        counted = s_s >= self.settings.min_distance_m
        ratio = np.where(counted, self._moved_m / np.where(counted, s_s, 1.0), -np.inf)
        worst = int(np.argmax(ratio)) if counted.any() else int(np.argmax(excess))
        return {
            "stop_time_s": time_s,
            "stop_assumed_time_s": self.assumed.time_s,
            "stop_time_ratio": time_s / self.assumed.time_s
            if self.assumed.time_s > 0
            else math.nan,
            "stop_distance_ratio": float(ratio[worst]) if counted.any() else math.nan,
            "stop_distance_m": float(self._moved_m[worst]),
            "stop_assumed_distance_m": float(s_s[worst]),
            "stop_distance_excess_m": float(excess.max()),
            "stop_geom": self._names[worst],
        }


def protective_stop_meter(model: Any, ctrl_cfg: Any, fault_cfg: Any) -> StopMeter:
    """The meter of one episode's protective stop: the world's `model`, the controller's
    config (`ControllerConfig`: its stopping model, q''_max, period, a_max; read, the
    figures SSM used) and the fault's settings (`FaultConfig`)."""
    return StopMeter(
        model,
        StopSettings(
            fault_cfg.protective_stop_decel_scale,
            fault_cfg.protective_stop_rest_rad_s,
            fault_cfg.protective_stop_settle_s,
            fault_cfg.protective_stop_min_distance_m,
            # Stopped: within the same millimetre of rest (one resolution for both).
            fault_cfg.protective_stop_min_distance_m,
        ),
        ctrl_cfg.safety.stopping,
        tuple(ctrl_cfg.limits.qdd_max_rad_s2),
        ctrl_cfg.dt_s,
        ctrl_cfg.safety.max_decel_m_s2,
        ctrl_cfg.safety.arm_reaction_s,
    )
