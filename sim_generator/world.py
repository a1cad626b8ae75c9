"""The closed-loop handover world: `HandoverWorld`, stepped at 500 Hz.

API (stable; the controller of `controller/` and the episode generator both use it)::

    from sim_generator.config import SimConfig
    from sim_generator.scenario import sample_scenario
    from sim_generator.world import HandoverWorld

    cfg = SimConfig()                                   # or load_sim_config(path)
    sc = sample_scenario(cfg, seed=1, index=0, mode="closed_loop")
    world = HandoverWorld(cfg, sc)
    obs = world.reset()                                 # reading at t = 0
    while ...:
        obs = world.step(qdot_cmd, gripper_open)        # advances 2 ms (1/control_rate)

- `step(qdot_cmd, gripper_open)`: `qdot_cmd` (6,) joint velocities in rad/s (as
  ur_rtde speedJ; clipped to the UR10e speed limits), `gripper_open` True commands the
  fingers open (False: closed, squeezing with the scenario's grip force). NaN/inf or a
  wrong shape raises `SimulationError`.
- `Observation` (immutable, a NamedTuple): `t_s`; `q`, `qdot` (6,) rad, rad/s; `wrench` (6,) FT
  reading through the sensor model (fx fy fz N, tx ty tz N·m, flange frame = DH frame
  6, the load the tool exerts on the flange: at rest +z carries the tool's weight when
  the flange points down); `wrench_true` (6,) the same without the sensor model;
  `hand_pos_m` (3,) tracked hand (world), `hand_tracked`, `body_m` (6, 3) the
  person's wrist, elbow, shoulder, head, chest and pelvis
  (`sim_generator.person_body`); `object_in_hand` (the
  person holds it), `object_dropped` (fell with nobody holding it, sticky);
  `hand_force_n` (|force of the person's hand on the object|), `impact_force_n`
  (|impact force| acting now), `person_pulling_s` (time the person has been pulling
  while the gripper still holds); `phase` (the person's phase, `Phase`);
  `gripper_opening_m` (distance between the pads).
- `link_points_m()` -> (k, 3) world positions of `LINK_POINTS` (bodies of the arm and
  the tool, MuJoCo xpos, for the safety layer); `point_jacobian(name)` -> (3, 6)
  translational Jacobian of that body's origin w.r.t. the arm joints.
- `model`, `data`: the MuJoCo model and data. Site ``flange`` is DH frame 6 (tool
  flange); world = DH frame 0 (`mj_jacSite` on it matches the DH Jacobian). Sites
  ``pad_centre`` (between the pads), ``object_grip`` and ``object_handle`` (where the
  person grasps; `hand_target_m` is it at the handover pose plus the reach error).
- `advance(qdot_cmd | None, gripper_open)` and `advance_quiet(max_steps)`: the
  generator's path (no validation, no observation; quiet stretches inside MuJoCo).
- `hand_tracked` is False during the scenario's tracking loss (`tracking_lost_s`,
  relative to the reach start; `person.tracking_loss_fraction` of the episodes, 0 by
  default); `hand_pos_m` then still holds the true hand (a tracker would hold the last).

Ground truth (`world.truth`, `GroundTruth`): times in s of the hand's arrival,
first contact, grasp, load fully taken, pull start and the ideal release, once they
happen. The ideal release is the instant at which the person's pull, starting once
the hand holds the full load, reaches the scenario's `release_pull_force_n`: the
moment the paper's load-transfer curve calls for a release (the load on the giver has
reached zero and the receiver pulls slightly, Sec. V), with the pull force at that
instant matched to the force change at the key press in the real recordings.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal, NamedTuple

import mujoco
import numpy as np
from mujoco import rollout

from handover_core.errors import HandoverError
from handover_robot.robot import ROBOTIQ_2F85, UR10E
from sim_generator.config import SimConfig
from sim_generator.model import build_model
from sim_generator.person_body import (
    PERSON_PART_REGIONS,
    PersonFrame,
    part_poses,
    person_frame,
    person_points,
)
from sim_generator.scenario import Pulse, Scenario
from sim_generator.sensor import SensorModel

Phase = Literal[
    "absent",  # disturbance episodes: nobody reaches
    "idle",  # before the reach
    "reaching",
    "waiting",  # the hand is out, the object not yet within reach
    "fumbling",  # searching the object blindly (bumps)
    "transfer",  # the hand closed, taking the load over
    "loaded",  # the hand holds the full load, before the pull
    "pulling",
    "holding",  # the gripper opened and the person holds the object
    "missed",  # the gripper opened before the hand closed on the object
    "withdrawing",  # no-grasp: the hand goes back without the object
    "gone",
]
HELD_PHASES = frozenset({"transfer", "loaded", "pulling", "holding"})
LINK_POINTS: tuple[str, ...] = ("link3", "link4", "link5", "link6", "tool", "object")
# Warm-up with the object in the closed gripper before t = 0: the grasp's contact
# forces settle within 3 mN of equilibrium in 0.1 s (so the tare at t = 0 is clean).
SETTLE_S = 0.15
DROP_HEIGHT_M = 0.10
# The object has left its place between the pads (a hit knocked it loose).
LOOSE_M = 0.01
GRAVITY_M_S2 = 9.81
# Where the person's body is put while nobody is in the cell (disturbance episodes).
ABSENT_OFFSET_M = np.array([100.0, 0.0, 0.0])


class SimulationError(HandoverError):
    """A bad command to the simulated world (wrong shape, NaN) or a broken scenario."""


class Observation(NamedTuple):
    """What the robot and the cell report after a control period (see the module doc).

    A NamedTuple rather than a frozen dataclass: built once per 2 ms tick, and a frozen
    dataclass of 15 fields costs ~5-10 us to construct (one object.__setattr__ each).
    """

    t_s: float
    q: np.ndarray
    qdot: np.ndarray
    wrench: np.ndarray
    wrench_true: np.ndarray
    hand_pos_m: np.ndarray
    hand_tracked: bool
    body_m: np.ndarray  # (6, 3): wrist, elbow, shoulder, head, chest, pelvis (tracked as the hand)
    object_in_hand: bool
    object_dropped: bool
    hand_force_n: float
    impact_force_n: float
    person_pulling_s: float
    phase: Phase
    gripper_opening_m: float


@dataclass
class GroundTruth:
    """Event times (s) of one episode; None until (unless) they happen."""

    arrival_s: float | None = None
    first_contact_s: float | None = None
    grasp_s: float | None = None
    load_taken_s: float | None = None
    pull_s: float | None = None
    release_ideal_s: float | None = None
    gripper_open_s: float | None = None
    dropped_s: float | None = None
    events: list[tuple[float, str]] = field(default_factory=list)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """3-vector cross product (np.cross costs ~30 µs per call on small arrays)."""
    return np.array(
        (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])
    )


def _smoothstep(x: float) -> float:
    if x <= 0.0:
        return 0.0
    if x >= 1.0:
        return 1.0
    return x * x * (3.0 - 2.0 * x)


def _min_jerk(x: float) -> float:
    if x <= 0.0:
        return 0.0
    if x >= 1.0:
        return 1.0
    return x * x * x * (10.0 + x * (-15.0 + 6.0 * x))


def _half_sine(p: Pulse, t_rel: float) -> float:
    if t_rel < 0.0 or t_rel >= p.duration_s:
        return 0.0
    return p.force_n * float(np.sin(np.pi * t_rel / p.duration_s))


class HandoverWorld:
    """One scenario's world: the UR10e, the gripper, the object, the person, impacts."""

    def __init__(self, cfg: SimConfig, scenario: Scenario) -> None:
        self.cfg = cfg
        self.scenario = scenario
        self.model = build_model(cfg, scenario.obj)
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.dt_s = cfg.physics.control_dt_s
        self.substeps = cfg.physics.substeps
        self._qd_max = np.array(UR10E.qd_max_rad_s)
        self._qd_max_l: list[float] = self._qd_max.tolist()
        self._obj_body = m.body("object").id
        self._tool_body = m.body("tool").id
        self._hand_mocap = int(m.body_mocapid[m.body("hand").id])
        self._obj_qpos = int(m.joint("object").qposadr[0])
        self._obj_dof = int(m.joint("object").dofadr[0])
        self._pad_site = m.site("pad_centre").id
        self._handle_site = m.site("object_handle").id
        offset = scenario.pull_offset_m
        self._pull_offset = np.array(offset) if any(offset) else None
        self._fingers = np.array(
            [m.joint("finger_left").qposadr[0], m.joint("finger_right").qposadr[0]]
        )
        self._finger0 = int(self._fingers[0])
        self._finger_act = m.actuator("finger_left").id
        self._point_ids = np.array([m.body(n).id for n in LINK_POINTS])
        self._part_mocap = {
            name: int(m.body_mocapid[m.body(name).id]) for name in PERSON_PART_REGIONS
        }
        self.person_offset_m = np.zeros(3)  # a lunge's displacement of the whole arm
        self._half_stroke = ROBOTIQ_2F85.stroke_m / 2
        # The scenario's grip force and a finger speed as the 2F-85's.
        f = scenario.grip_force_n
        for a in (self._finger_act, self._finger_act + 1):
            m.actuator_forcerange[a] = (-f, f)
            m.actuator_biasprm[a, 2] = -f / cfg.gripper.finger_speed_m_s
        self._g_up = np.array([0.0, 0.0, scenario.obj.mass_kg * GRAVITY_M_S2])
        self.sensor = SensorModel(
            cfg.sensor,
            cfg.physics.control_rate_hz,
            scenario.sensor_seed,
            torque_point_m=scenario.torque_point_m,
        )
        self.reset()

    # ---------------------------------------------------------------- set-up
    def _place(self, q: np.ndarray) -> None:
        """Arm at `q`, object between the pads, fingers closed on it."""
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        d.qpos[:6] = q
        d.act[:6] = q
        mujoco.mj_kinematics(m, d)
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, d.site_xmat[self._pad_site])
        a = self._obj_qpos
        d.qpos[a : a + 3] = d.site_xpos[self._pad_site]
        d.qpos[a + 3 : a + 7] = quat
        # Pads 0.2 mm into the grip faces: both sides in contact from the first step.
        d.qpos[self._fingers] = self.scenario.obj.grip_size_m[1] / 2 - 2e-4
        d.ctrl[12:14] = 0.0
        mujoco.mj_forward(m, d)

    def _handover_geometry(self) -> None:
        """Hand target and the person's frame, from the object at the handover pose."""
        sc = self.scenario
        self._place(np.array(sc.q_handover_rad))
        handle = self.data.site_xpos[self._handle_site].copy()
        self.hand_target_m = handle + np.array(sc.reach_error_m)
        pull = self._set_pull()
        away = np.array([pull[0], pull[1], 0.0])
        away = away / max(np.linalg.norm(away), 1e-9)
        self._away = away
        self.hand_rest_m = self.hand_target_m + 0.4 * away - np.array([0.0, 0.0, 0.3])
        # The person stands beyond the handover point as the robot sees it (the pull's
        # direction may point anywhere; the person's body does not stand in the arm).
        radial = np.array([self.hand_target_m[0], self.hand_target_m[1], 0.0])
        radial = radial / max(float(np.linalg.norm(radial)), 1e-9)
        self.person: PersonFrame = person_frame(self.hand_target_m, radial)

    def _set_pull(self) -> np.ndarray:
        """`pull_dir_world`: the scenario's object-frame pull direction
        (`pull_direction_obj`) at the object's pose now; returns it unnormalized.

        The person pulls the object out of the gripper along its own axes. In the
        episode generator the arm is at the scenario's handover pose when the hand
        closes, where `_handover_geometry` takes it; in the closed loop the controller
        chose the pose (the request's orientation), so it is taken again as the hand
        closes on the object."""
        r_obj = self.data.site_xmat[self._pad_site].reshape(3, 3)
        pull = r_obj @ np.array(self.scenario.pull_direction_obj)
        self.pull_dir_world = pull / np.linalg.norm(pull)
        return pull

    def reset(self) -> Observation:
        """Back to t = 0: the arm at the scenario's start pose, holding the object."""
        sc = self.scenario
        m, d = self.model, self.data
        self._handover_geometry()
        self._place(np.array(sc.q_start_rad))
        # Settle the grasp (not recorded): contacts reach equilibrium before t = 0.
        for _ in range(round(SETTLE_S / self.dt_s)):
            mujoco.mj_step(m, d, self.substeps)
        d.time = 0.0
        self.t_s = 0.0
        self.k = 0
        self.truth = GroundTruth()
        self.phase: Phase = "absent" if sc.kind == "disturbance" else "idle"
        self._gripper_open = False
        self._qdot_cmd = np.zeros(6)
        d.ctrl[:12] = 0.0
        self._hand_missed = self.hand_rest_m.copy()
        self._hand_force = np.zeros(3)
        self._hand_force_n = 0.0
        self._impact_force_n = 0.0
        self._xfrc_set = False
        self._load = 0.0  # fraction of the object's weight the hand carries
        self._pull_n = 0.0
        self._capacity = 0.0
        self._t_open_s = 0.0
        self._anchor0 = np.zeros(3)
        self._quat_open = np.array([1.0, 0.0, 0.0, 0.0])
        self._z_open = 0.0
        self._dropped = False
        self._withdraw_from = self.hand_rest_m.copy()
        self._t_phase = 0.0
        # Absolute impact times: handover impacts are relative to the scheduled arrival.
        base = 0.0 if sc.kind == "disturbance" else sc.reach_start_s + sc.reach_duration_s
        self._impacts = [(base + p.start_s, p) for p in sc.impacts]
        self._bump_times: list[tuple[float, Pulse]] = []
        self._next_impact_s = min((t for t, _ in self._impacts), default=np.inf)
        d.mocap_pos[self._hand_mocap] = self.hand_rest_m
        self.person_offset_m = np.zeros(3)
        self._finger_ctrl = 0.0
        self._quiet_until_s = -1.0
        self.sensor.reset()
        return self._observe()

    @property
    def wrench_true(self) -> np.ndarray:
        """The physical FT reading now (flange frame, the tool's load on the flange)."""
        return -self.data.sensordata[:6]

    # ---------------------------------------------------------------- stepping
    def step(self, qdot_cmd: np.ndarray, gripper_open: bool) -> Observation:
        """Advance one control period with this command; the reading at its end."""
        qdot = np.asarray(qdot_cmd, dtype=np.float64)
        if qdot.shape != (6,):
            raise SimulationError(f"qdot_cmd: expected shape (6,), got {qdot.shape}")
        # On six floats: the same checks and clip as np.isfinite / np.clip, without their
        # per-call cost (~15 us a tick together).
        vals = qdot.tolist()
        if not all(map(math.isfinite, vals)):
            raise SimulationError(f"qdot_cmd: not finite at t = {self.t_s:.3f} s: {qdot}")
        clipped = [
            -m if v < -m else (m if v > m else v) for v, m in zip(vals, self._qd_max_l, strict=True)
        ]
        self.advance(clipped, bool(gripper_open), finger_speed_limited=True)
        return self._observe()

    def advance(
        self,
        qdot_cmd: np.ndarray | list[float] | None,
        gripper_open: bool,
        finger_speed_limited: bool = False,
    ) -> None:
        """`step` without validation or an observation (`None`: keep the last command).

        `finger_speed_limited` (as `step` has it): the fingers' target moves at the
        2F-85's finger speed (`gripper.finger_speed_m_s`, datasheet 20-150 mm/s) instead
        of jumping; the force-limited servo alone opens them at ~2 m/s. The generator's
        episodes end at the opening, where the target's jump is never seen.

        The episode generator drives the world through this and reads `wrench_true`
        (the physical reading at the end of the period); the sensor model is applied
        to the whole episode at once (`SensorModel.apply`, same numbers as `step`).
        """
        d = self.data
        if qdot_cmd is not None:
            d.ctrl[0:6] = qdot_cmd
            d.ctrl[6:12] = qdot_cmd
        if gripper_open != self._gripper_open:
            self._set_gripper(gripper_open)
        if finger_speed_limited:
            target = self._half_stroke if self._gripper_open else 0.0
            dx = self.cfg.gripper.finger_speed_m_s * self.dt_s
            x = self._finger_ctrl
            x = min(x + dx, target) if target > x else max(x - dx, target)
            self._finger_ctrl = x
            d.ctrl[12:14] = x
        self._person_and_impacts()
        mujoco.mj_step(self.model, d, self.substeps)
        self.k += 1
        self.t_s = self.k * self.dt_s
        if self._gripper_open and not self._dropped:
            self._update_dropped()

    def advance_quiet(self, max_steps: int) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """Up to `max_steps` periods at once while nothing but physics happens.

        While the person neither moves nor pushes, no impact acts, the gripper stays
        closed and the command stays as it is, the periods run inside MuJoCo
        (`mujoco.rollout`, bit-identical to stepping one by one). Returns the raw
        sensor data (n, 6) (MuJoCo's sign, as `data.sensordata`), the joint velocities
        and the joint positions (n, 6) of the n periods run, or None (n < 2: step
        normally).
        """
        if self._gripper_open or self._xfrc_set or max_steps < 2:
            return None
        quiet = self._quiet_until_s
        k = self.k
        dt = self.dt_s
        if not np.isfinite(quiet):
            n = max_steps
        else:
            n = int(np.ceil(quiet / dt)) - k
            while (k + n) * dt < quiet:
                n += 1
            while n > 0 and (k + n - 1) * dt >= quiet:
                n -= 1
            n = min(n, max_steps)
        if n < 2:
            return None
        m, d = self.model, self.data
        spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        state = np.empty(mujoco.mj_stateSize(m, spec))
        mujoco.mj_getState(m, d, state, spec)
        sub = self.substeps
        ctrl = np.broadcast_to(d.ctrl, (n * sub, m.nu))[None]
        states, sens = rollout.rollout(
            m, d, state[None], ctrl, initial_warmstart=d.qacc_warmstart[None].copy()
        )
        self.k = k + n
        self.t_s = self.k * dt
        qv = 1 + m.nq
        rows = states[0, sub - 1 :: sub]
        return sens[0, sub - 1 :: sub, :6], rows[:, qv : qv + 6], rows[:, 1:7]

    def _set_gripper(self, open_: bool) -> None:
        d = self.data
        self._gripper_open = open_
        d.ctrl[12:14] = self._half_stroke if open_ else 0.0
        if open_ and self.truth.gripper_open_s is None:
            self.truth.gripper_open_s = self.t_s
            self._t_open_s = self.t_s
            self._z_open = float(d.xipos[self._obj_body, 2])
            self._record("gripper_open")
            if self.phase in ("transfer", "loaded", "pulling"):
                self._capacity = self._load
                self._anchor0 = d.site_xpos[self._handle_site].copy()
                self._quat_open = d.xquat[self._obj_body].copy()
                self._enter("holding")
            elif self.phase not in ("absent", "withdrawing", "gone"):
                self._hand_missed = self._hand_position()
                self._enter("missed")

    def _record(self, what: str) -> None:
        self.truth.events.append((self.t_s, what))

    def _enter(self, phase: Phase) -> None:
        self.phase = phase
        self._t_phase = self.t_s
        self._record(phase)

    # ---------------------------------------------------------------- the person
    def _person_and_impacts(self) -> None:
        """Phase transitions at time t and the forces of the coming period."""
        t = self.t_s
        if t < self._quiet_until_s:
            return  # nothing moves, pushes or changes until then (most of an episode)
        force = self._person_force(t)
        impact_obj, impact_tool = self._impact_forces(t)
        self._set_forces(t, force, impact_obj, impact_tool)

    def _person_force(self, t: float) -> np.ndarray | None:
        """The person's phase transitions at time t, and the hand's force (3,) on the
        object at the handle for the coming period (None: none)."""
        sc, d = self.scenario, self.data
        self._reach(t)
        force = None
        if self.phase == "fumbling":
            force = self._fumble(t)
        if self.phase == "withdrawing" and t - self._t_phase >= sc.reach_duration_s:
            self._enter("gone")
        if (
            self.phase in ("transfer", "loaded", "pulling")
            and sc.let_go_after_grasp_s is not None
            and self.truth.grasp_s is not None
            and t - self.truth.grasp_s >= sc.let_go_after_grasp_s
        ):
            # The person opens the hand and withdraws, the object still in the gripper.
            self._withdraw_from = d.site_xpos[self._handle_site].copy()
            self._enter("withdrawing")
        if self.phase in ("transfer", "loaded", "pulling"):
            force = self._grasp_force(t)
        elif self.phase == "holding":
            force = self._holding_force(t)
        return force

    def _reach(self, t: float) -> None:
        """Idle -> reaching -> waiting -> fumbling: the hand arrives when the handle is
        within `grasp_radius_m` of where it reached to."""
        sc, d = self.scenario, self.data
        if self.phase == "idle" and t >= sc.reach_start_s:
            self._enter("reaching")
        if self.phase == "reaching" and t >= sc.reach_start_s + sc.reach_duration_s:
            self._enter("waiting")
        if self.phase == "waiting":
            handle = d.site_xpos[self._handle_site]
            if np.linalg.norm(handle - self.hand_target_m) <= self.cfg.person.grasp_radius_m:
                self.truth.arrival_s = t
                self._bump_times = [(t + b.start_s, b) for b in sc.bumps]
                if sc.bumps:
                    self.truth.first_contact_s = self._bump_times[0][0]
                self._enter("fumbling")

    def _fumble(self, t: float) -> np.ndarray | None:
        """Fumbling: the bumps' force on the object (None: none now); when the fumbling
        is over, the hand withdraws (no grasp) or closes on the object (None)."""
        sc, d = self.scenario, self.data
        force = None
        for tb, b in self._bump_times:
            f = _half_sine(b, t - tb)
            if f > 0.0:
                r = d.xmat[self._obj_body].reshape(3, 3)
                v = f * (r @ np.array(b.direction))
                force = v if force is None else force + v
        if t - self._t_phase >= sc.fumble_duration_s:
            force = None
            if sc.kind == "no_grasp":
                self._withdraw_from = d.site_xpos[self._handle_site].copy()
                self._enter("withdrawing")
            else:
                self.truth.grasp_s = t
                if self.truth.first_contact_s is None:
                    self.truth.first_contact_s = t
                if sc.mode == "closed_loop":
                    self._set_pull()
                self._enter("transfer")
        return force

    def _impact_forces(self, t: float) -> tuple[np.ndarray | None, np.ndarray | None]:
        """The impacts' (half-sine pulses) forces at time t on the object and on the
        gripper (None: none); their total magnitude goes to `_impact_force_n`."""
        impact_obj = impact_tool = None
        self._impact_force_n = 0.0
        if t >= self._next_impact_s:
            for ti, p in self._impacts:
                f = _half_sine(p, t - ti)
                if f > 0.0:
                    if p.target == "object" and self.object_distance_m() > LOOSE_M:
                        continue  # knocked loose: the hit no longer meets it
                    self._impact_force_n += f
                    v = f * np.array(p.direction)
                    if p.target == "object":
                        impact_obj = v if impact_obj is None else impact_obj + v
                    else:
                        impact_tool = v if impact_tool is None else impact_tool + v
            if impact_obj is None and impact_tool is None:
                # Between pulses: nothing to do until the next one starts.
                self._next_impact_s = min(
                    (ti for ti, p in self._impacts if ti + p.duration_s > t), default=np.inf
                )
        return impact_obj, impact_tool

    def _set_forces(
        self,
        t: float,
        force: np.ndarray | None,
        impact_obj: np.ndarray | None,
        impact_tool: np.ndarray | None,
    ) -> None:
        """Apply the hand's and the impacts' forces for the coming period (or clear
        them), and when none acts, note when anything can next happen."""
        d = self.data
        self._hand_force_n = 0.0 if force is None else float(np.linalg.norm(force))
        if self.phase == "holding":
            force = None  # applied by _holding_force (with its torque)
        if force is None and impact_obj is None and impact_tool is None:
            if self.phase == "holding":
                self._apply(None, None, None)
            elif self._xfrc_set:
                d.xfrc_applied[self._obj_body] = 0.0
                d.xfrc_applied[self._tool_body] = 0.0
                self._xfrc_set = False
        else:
            self._apply(force, impact_obj, impact_tool)
        if not self._xfrc_set:
            self._quiet_until_s = self._next_event_s(t)

    def _next_event_s(self, t: float) -> float:
        """With no force acting: the next time anything can happen (t: check again)."""
        sc, phase = self.scenario, self.phase
        nxt = self._next_impact_s
        if phase in ("absent", "gone", "missed"):
            return nxt
        if phase == "idle":
            return min(nxt, sc.reach_start_s)
        if phase == "reaching":
            return min(nxt, sc.reach_start_s + sc.reach_duration_s)
        if phase == "withdrawing":
            return min(nxt, self._t_phase + sc.reach_duration_s)
        if phase == "fumbling":
            bumps = (tb for tb, b in self._bump_times if tb + b.duration_s > t)
            return min(nxt, self._t_phase + sc.fumble_duration_s, min(bumps, default=np.inf))
        return t  # waiting (distance to the hand), or forces every period

    def _hand_position(self) -> np.ndarray:
        """Where the person's hand is now (world), for the observation."""
        sc, d, t = self.scenario, self.data, self.t_s
        phase = self.phase
        if phase == "reaching":
            x = _min_jerk((t - sc.reach_start_s) / sc.reach_duration_s)
            return self.hand_rest_m + x * (self.hand_target_m - self.hand_rest_m)
        if phase == "waiting":
            return self.hand_target_m.copy()
        if phase == "fumbling":
            # Searching: from where it reached to towards the object's handle.
            x = min(1.0, (t - self._t_phase) / sc.fumble_duration_s)
            handle = d.site_xpos[self._handle_site]
            return self.hand_target_m + x * (handle - self.hand_target_m)
        if phase in ("transfer", "loaded", "pulling", "holding"):
            return d.site_xpos[self._handle_site].copy()
        if phase == "withdrawing":
            x = _min_jerk((t - self._t_phase) / sc.reach_duration_s)
            return self._withdraw_from + x * (self.hand_rest_m - self._withdraw_from)
        if phase == "missed":
            return self._hand_missed
        return self.hand_rest_m.copy()

    def _apply(
        self, hand: np.ndarray | None, imp_obj: np.ndarray | None, imp_tool: np.ndarray | None
    ) -> None:
        d = self.data
        xf = np.zeros(6)
        if self.phase == "holding":
            xf[:] = self._holding_wrench
        com = d.xipos[self._obj_body]
        if hand is not None:
            arm = d.site_xpos[self._handle_site] - com
            if self._pull_offset is not None:
                arm = arm + d.xmat[self._obj_body].reshape(3, 3) @ self._pull_offset
            xf[:3] += hand
            xf[3:] += _cross(arm, hand)
        if imp_obj is not None:
            arm = d.xmat[self._obj_body].reshape(3, 3) @ self._impact_offset("object")
            xf[:3] += imp_obj
            xf[3:] += _cross(arm, imp_obj)
        d.xfrc_applied[self._obj_body] = xf
        tf = np.zeros(6)
        if imp_tool is not None:
            r = d.xmat[self._tool_body].reshape(3, 3)
            arm = (
                d.xpos[self._tool_body]
                + r @ self._impact_offset("gripper")
                - d.xipos[self._tool_body]
            )
            arm = arm + r @ np.array([0.0, 0.0, 0.08])  # hits land on the gripper body
            tf[:3] = imp_tool
            tf[3:] = _cross(arm, imp_tool)
        d.xfrc_applied[self._tool_body] = tf
        self._xfrc_set = True

    def _impact_offset(self, target: str) -> np.ndarray:
        for ti, p in self._impacts:
            if p.target == target and 0.0 <= self.t_s - ti < p.duration_s:
                return np.array(p.offset_m)
        return np.zeros(3)

    def _grasp_force(self, t: float) -> np.ndarray:
        """The hand closed on the object: it takes the weight over, then pulls."""
        sc, tr = self.scenario, self.truth
        assert tr.grasp_s is not None
        self._load = _smoothstep((t - tr.grasp_s) / sc.transfer_duration_s)
        if self.phase == "transfer" and self._load >= 1.0:
            tr.load_taken_s = t
            self._enter("loaded")
        if self.phase == "loaded" and t - self._t_phase >= sc.pull_delay_s:
            tr.pull_s = t
            tr.release_ideal_s = t + sc.release_pull_force_n / sc.pull_rate_n_per_s
            self._enter("pulling")
        self._pull_n = 0.0
        if self.phase == "pulling":
            assert tr.pull_s is not None
            self._pull_n = sc.pull_force_n(t - tr.pull_s)
        return sc.load_share * self._load * self._g_up + self._pull_n * self.pull_dir_world

    def _holding_force(self, t: float) -> np.ndarray:
        """After the release: the hand holds the object (a soft grip) and retracts.

        Its grip is as strong as the share of the load it had taken when the gripper
        opened (`_capacity`): a release early in the transfer can still drop it.
        """
        cfg, d = self.cfg.person, self.data
        c = self._capacity
        since = t - self._t_open_s
        anchor = self._anchor0 + self._away * cfg.retract_speed_m_s * min(since, 1.0)
        v_anchor = self._away * cfg.retract_speed_m_s if since < 1.0 else np.zeros(3)
        vel = np.zeros(6)
        mujoco.mj_objectVelocity(self.model, d, mujoco.mjtObj.mjOBJ_SITE, self._handle_site, vel, 0)
        pos = d.site_xpos[self._handle_site]
        pull = self._pull_n * np.exp(-since / cfg.release_force_decay_s)
        f = (
            c
            * (
                cfg.hand_stiffness_n_per_m * (anchor - pos)
                + cfg.hand_damping_ns_per_m * (v_anchor - vel[3:])
                + self._g_up
            )
            + pull * self.pull_dir_world
        )
        err = np.zeros(3)
        mujoco.mju_subQuat(err, self._quat_open, d.xquat[self._obj_body])
        r = d.xmat[self._obj_body].reshape(3, 3)
        w = 2 * np.pi * cfg.hand_rot_bandwidth_hz
        # The grip's rotational stiffness per principal axis (I_k w², damping 2 I_k w):
        # the same bandwidth about every axis. With the smallest moment on all three
        # axes the hand could not hold a long tool's weight moment about its handle:
        # the screwdriver pivoted out of every hand and counted as dropped.
        ri = d.ximat[self._obj_body].reshape(3, 3)  # principal axes in the world
        inertia = self.model.body_inertia[self._obj_body]
        e_p = ri.T @ (r @ err)
        w_p = ri.T @ vel[:3]
        torque = c * (ri @ (inertia * (w * w * e_p - 2 * w * w_p)))
        arm = pos - d.xipos[self._obj_body]
        self._holding_wrench = np.concatenate([f, torque + _cross(arm, f)])
        # Dropped: fell more than DROP_HEIGHT_M below where the gripper let it go.
        return f

    # ---------------------------------------------------------------- reading
    def _update_dropped(self) -> None:
        """Dropped: fell DROP_HEIGHT_M below where the gripper let it go, or out of the
        closed gripper (knocked loose) that far below the pads, nobody holding it."""
        if self._dropped:
            return
        d = self.data
        z = float(d.xipos[self._obj_body, 2])
        ref = self._z_open if self._gripper_open else float(d.site_xpos[self._pad_site, 2])
        if z < ref - DROP_HEIGHT_M:
            self._dropped = True
            self.truth.dropped_s = self.t_s
            self._record("dropped")

    def _observe(self) -> Observation:
        d = self.data
        sc = self.scenario
        if not self._gripper_open:
            self._update_dropped()
        wt = -d.sensordata[:6]
        hand = self._hand_position() + self.person_offset_m
        d.mocap_pos[self._hand_mocap] = hand  # drawn only: the hand has no collision
        pts = person_points(self.person, hand)
        if self.phase == "absent":  # disturbance episodes: nobody in the cell
            pts = {k: v + ABSENT_OFFSET_M for k, v in pts.items()}
        for name, (pos, quat) in part_poses(pts).items():
            k = self._part_mocap[name]
            d.mocap_pos[k] = pos
            d.mocap_quat[k] = quat
        tracked = True
        if sc.tracking_lost_s is not None:
            rel = self.t_s - sc.reach_start_s
            tracked = not (sc.tracking_lost_s[0] <= rel < sc.tracking_lost_s[1])
        pulling = 0.0
        if self.phase == "pulling" and self.truth.pull_s is not None:
            pulling = self.t_s - self.truth.pull_s
        return Observation(
            t_s=self.t_s,
            q=d.qpos[:6].copy(),
            qdot=d.qvel[:6].copy(),
            wrench=self.sensor.step(wt),
            wrench_true=wt,
            hand_pos_m=hand,
            hand_tracked=tracked,
            body_m=np.array(
                [
                    pts[k]
                    for k in ("wrist", "elbow", "shoulder", "head", "torso_top", "torso_bottom")
                ]
            ),
            object_in_hand=self.phase in HELD_PHASES and not self._dropped,
            object_dropped=self._dropped,
            hand_force_n=self._hand_force_n,
            impact_force_n=self._impact_force_n,
            person_pulling_s=pulling,
            phase=self.phase,
            gripper_opening_m=2.0 * float(d.qpos[self._finger0]),
        )

    @property
    def impact_times_s(self) -> list[float]:
        """Absolute start times (s) of the scenario's impacts."""
        return [t for t, _ in self._impacts]

    # ---------------------------------------------------------------- geometry
    def link_points_m(self) -> np.ndarray:
        """World positions (k, 3) of the bodies in `LINK_POINTS` (for the safety layer)."""
        return self.data.xpos[self._point_ids].copy()

    def point_jacobian(self, name: str) -> np.ndarray:
        """(3, 6) translational Jacobian of body `name`'s origin w.r.t. the arm joints."""
        if name not in LINK_POINTS:
            raise SimulationError(f"unknown link point {name!r}; known: {LINK_POINTS}")
        jacp = np.zeros((3, self.model.nv))
        mujoco.mj_jacBody(self.model, self.data, jacp, None, self.model.body(name).id)
        return jacp[:, :6].copy()

    def object_distance_m(self) -> float:
        """Distance between the object's grip centre and the pad centre."""
        d = self.data
        return float(np.linalg.norm(d.xpos[self._obj_body] - d.site_xpos[self._pad_site]))
