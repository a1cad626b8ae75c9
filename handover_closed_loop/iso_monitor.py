"""An ISO/TS 15066 monitor outside the controller: the simulator's true state, every tick,
judged with a model of its own.

The controller bounds the speeds it believes safe from what it sees (its capsules, the
tracked points, their age) and from its own parameters. This monitor judges the motion
from the world itself, with its own model (`MonitorModel`, from `IsoMonitorConfig`, the
simulated arm's bodies and the scenario's true object), and its own formulas of the
standard: it imports nothing from `controller/`, only the standard's tables as data
(`handover_robot.iso_ts_15066`). A controller given a wrong model (a tool face too large,
a stop too optimistic) is judged by this one.

For every pair of a robot geom (the arm's links, the gripper and its fingers, the object
while the gripper holds it) and a geom of the person (`sim_generator.person_body`: hand,
forearm, upper arm, head, torso), MuJoCo's distance query (`mj_geomDistance`) gives the
separation S and the closest points c_r, c_h and n = (c_h - c_r)/|...|; the true
velocities (the arm's from its joint velocities, the held object's as the tool's, the
person's from its geometry between ticks) give

- the robot's speed towards the person v_r = n . v(c_r), and the person's towards the
  robot v_h = max(-n . u(c_h), 0);
- SSM (clause 5.5.4, eq. 1): S_p = v_h (T_r + T_s) + v_r T_r + S_s + C + Z_d + Z_r with
  the arm's true stop (`stop_lag_s`, then every joint braking at `stop_decel_rad_s2`:
  T_s = lag + max_j |q'_j| / a, S_s = v_r (lag + (T_s - lag)/2)) and C = Z_d = Z_r = 0 (the
  true geometry has no uncertainty): v_SSM = (S - v_h (T_r + T_s)) / (T_r + lag + (T_s -
  lag)/2);
- PFL (Annex A, eq. A.5-A.6) on the robot's speed towards the person v_r, as the
  controller bounds it (paper eq. 4); with `pfl_on_relative_speed` on the relative speed
  n . (v(c_r) - u(c_h)) of Annex A (the relative speed between the robot and the body
  region: a person moving into the arm counts), v_PFL = F / sqrt(mu k), F the
  region's force capped at p A, A the smaller of the robot geom's smallest face (boxes:
  their smallest face; cylinders: the end disc; curved geoms: none) and the person part's
  smallest patch, mu with m_R = M/2 + m_L (M the simulated arm's moving links, m_L the
  gripper and, while held, the scenario's object), over every region the person geom can
  present (the lowest);
- in contact (S <= 0), whatever the direction: the robot's speed at the contact point
  and the relative speed of the two bodies there.

A tick of a pair violates the standard when the arm moves towards the person faster
than SSM allows *and* a contact at that closing speed would exceed PFL (paper eq. 4,
v_max = max(v_SSM, v_PFL), with PFL on the relative speed): its excess is min(v_r -
v_SSM, v_close - v_PFL), a violation above `iso_tolerance_m_s`, tracked or not.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from handover_closed_loop import iso_kernels as K
from handover_core.vec3 import add3, cross3, norm3
from handover_robot.iso_ts_15066 import ISO_TS_15066_BODY_REGIONS, BodyRegion
from sim_generator.person_body import PERSON_PART_REGIONS

ARM_BODIES = ("link1", "link2", "link3", "link4", "link5", "link6", "tool")
MOVING_LINKS = ARM_BODIES[:6]  # M of eq. A.6: the arm's moving links
FINGER_BODIES = ("finger_left", "finger_right")
OBJECT_BODY = "object"
# Pairs farther apart than this are not queried: MuJoCo returns distmax for them.
DIST_MAX_M = 5.0


@dataclass(frozen=True)
class MonitorModel:
    """What the monitor assumes of the cell: its own, from the standard and the
    simulator's truth (module doc)."""

    reaction_time_s: float  # T_r
    stop_decel_rad_s2: float
    stop_lag_s: float
    contact: str  # "quasi_static" | "transient"
    robot_mass_kg: float  # m_R (eq. A.6) while the gripper holds the object
    robot_mass_free_kg: float  # ... once it does not
    person_patch_cm2: dict[str, float | None]
    pfl_on_relative_speed: bool = False


def pfl_speed(
    region: BodyRegion, robot_mass_kg: float, contact: str, area_cm2: float | None
) -> float:
    """ISO/TS 15066 eq. A.5 with A.6's reduced mass: the largest relative speed (m/s) of a
    contact with `region` within its force (Table A.2), the force capped by the
    pressure on `area_cm2` (None: no cap)."""
    force = region.force_quasi_static_n
    pressure = region.pressure_quasi_static_n_per_cm2
    if contact == "transient":
        if region.transient_multiplier is None:
            return 0.0  # Table A.2: no transient contact with the head
        force *= region.transient_multiplier
        pressure *= region.transient_multiplier
    if area_cm2 is not None:
        force = min(force, pressure * area_cm2)
    mu = 1.0 / (1.0 / robot_mass_kg + 1.0 / region.effective_mass_kg)
    return force / math.sqrt(mu * region.spring_constant_n_per_mm * 1e3)


def smallest_face_cm2(geom_type: int, size: np.ndarray) -> float | None:
    """The smallest flat face a geom presents (cm²): a box's smallest side, a cylinder's
    end disc; None for curved geoms (spheres, capsules, ellipsoids)."""
    if geom_type == mujoco.mjtGeom.mjGEOM_BOX:
        a, b, _ = sorted(float(x) for x in size)
        return 4.0 * a * b * 1e4
    if geom_type == mujoco.mjtGeom.mjGEOM_CYLINDER:
        return math.pi * float(size[0]) ** 2 * 1e4
    return None


def monitor_model(
    model: mujoco.MjModel,
    cfg: object,
    object_mass_kg: float,
    tracker_age_s: float,
    dt_s: float,
) -> MonitorModel:
    """The monitor's model of a simulated cell: `cfg` an `IsoMonitorConfig`, the true
    object's mass, the tracker's largest frame age (0 without one) and the period."""
    bodies = {model.body(b).name: b for b in range(model.nbody)}
    moving = sum(float(model.body_mass[bodies[n]]) for n in MOVING_LINKS)
    tool = sum(float(model.body_mass[bodies[n]]) for n in ("tool", *FINGER_BODIES) if n in bodies)
    return MonitorModel(
        reaction_time_s=tracker_age_s + 2.0 * dt_s + cfg.arm_response_s,  # type: ignore[attr-defined]
        stop_decel_rad_s2=cfg.stop_decel_rad_s2,  # type: ignore[attr-defined]
        stop_lag_s=cfg.stop_lag_s,  # type: ignore[attr-defined]
        contact=cfg.contact,  # type: ignore[attr-defined]
        robot_mass_kg=0.5 * moving + tool + object_mass_kg,
        robot_mass_free_kg=0.5 * moving + tool,
        person_patch_cm2=dict(cfg.person_patch_cm2),  # type: ignore[attr-defined]
        pfl_on_relative_speed=cfg.pfl_on_relative_speed,  # type: ignore[attr-defined]
    )


@dataclass
class MonitorTick:
    """The worst pair of one tick: excess (min of the SSM and PFL excesses), the speed
    and limit of the smaller of the two, the separation and which pair."""

    excess_m_s: float = -math.inf
    speed_m_s: float = math.nan
    limit_m_s: float = math.nan
    separation_m: float = math.nan
    pair: str = ""


@dataclass(frozen=True)
class WorldState:
    """What the monitor reads of a world at one tick, copied: a cell that must keep its
    period records the states and has them judged after the episode, in order."""

    qpos: np.ndarray
    qvel: np.ndarray
    mocap_pos: np.ndarray
    mocap_quat: np.ndarray

    @classmethod
    def of(cls, data: mujoco.MjData) -> WorldState:
        return cls(
            data.qpos.copy(), data.qvel.copy(), data.mocap_pos.copy(), data.mocap_quat.copy()
        )


class IsoMonitor:
    """The monitor of one world (`HandoverWorld.model`/`data`); `tick` once per period.

    Two paths give the same figures bit for bit: the compiled one (`iso_kernels`: the
    motion, the pruning and the judgement of all pairs over arrays, MuJoCo's distance
    query for the pairs that survive the pruning) and, with `reference`, the plain
    Python one it is checked against (tests/handover_closed_loop/
    test_iso_monitor_fast.py)."""

    # The relative half-width of the compiled path's brackets on `math.dist`
    # (`iso_kernels` module doc); a test widens it to send every pair to the exact test.
    dist_slack: float = K.DIST_SLACK

    def __init__(
        self,
        model: mujoco.MjModel,
        mm: MonitorModel,
        dt_s: float,
        prune: bool = True,
        reference: bool = False,
    ) -> None:
        self.model = model
        self.mm = mm
        self.dt_s = dt_s
        self.prune = prune  # skip pairs that cannot violate (bounding spheres)
        self.reference = reference
        body_of = model.geom_bodyid
        names = [model.body(int(b)).name for b in body_of]
        self.robot_geoms = [g for g in range(model.ngeom) if names[g] in ARM_BODIES + FINGER_BODIES]
        self.object_geoms = [g for g in range(model.ngeom) if names[g] == OBJECT_BODY]
        bodies = {model.body(b).name: b for b in range(model.nbody)}
        self.tool_body = bodies.get("tool", -1)
        self.object_body = bodies.get(OBJECT_BODY, -1)
        self.person_geoms = [model.geom(n).id for n in PERSON_PART_REGIONS]
        # PFL per (robot geom, person geom), held and released masses: the lowest over
        # the regions the person geom presents, A the smaller of the two faces.
        self.pfl: dict[tuple[int, int], tuple[float, float]] = {}
        for rg in self.robot_geoms + self.object_geoms:
            face = smallest_face_cm2(int(model.geom_type[rg]), model.geom_size[rg])
            for name, hg in zip(PERSON_PART_REGIONS, self.person_geoms, strict=True):
                patch = mm.person_patch_cm2.get(name)
                areas = [a for a in (face, patch) if a is not None]
                area = min(areas) if areas else None
                self.pfl[rg, hg] = tuple(  # type: ignore[assignment]
                    min(
                        pfl_speed(ISO_TS_15066_BODY_REGIONS[r], m_r, mm.contact, area)
                        for r in PERSON_PART_REGIONS[name]
                    )
                    for m_r in (mm.robot_mass_kg, mm.robot_mass_free_kg)
                )
        self.geom_body = [int(b) for b in body_of]
        self.rbound = [float(r) for r in model.geom_rbound]
        self._prev: list[tuple[np.ndarray, np.ndarray]] | None = None
        self._data = mujoco.MjData(model)
        d = self._data
        self._state = (d.qpos, d.qvel, d.mocap_pos, d.mocap_quat)
        self._res = np.zeros(6)
        self._fromto = np.zeros(6)
        # Of the last tick: the pairs MuJoCo's distance query measured, and those the
        # compiled pruning left to the exact test (`iso_kernels.PAIR_UNDECIDED`).
        self.pairs_measured = 0
        self.pairs_undecided = 0
        self._compiled_setup()

    def reset(self) -> None:
        self._prev = None
        self._has_prev = False

    def _person_motion(self, data: mujoco.MjData) -> list[tuple[list[float], ...]]:
        """Per person geom: position, linear and angular velocity (finite differences of
        its pose over one period; zero at the first tick), as float lists."""
        now = [(data.geom_xpos[g].copy(), data.geom_xmat[g].copy()) for g in self.person_geoms]
        out = []
        quat, ang = np.zeros(4), np.zeros(3)
        for i, (p, r) in enumerate(now):
            if self._prev is None:
                out.append((p.tolist(), [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]))
                continue
            p0, r0 = self._prev[i]
            dr = r.reshape(3, 3) @ r0.reshape(3, 3).T
            mujoco.mju_mat2Quat(quat, dr.ravel())
            mujoco.mju_quat2Vel(ang, quat, self.dt_s)
            out.append((p.tolist(), ((p - p0) / self.dt_s).tolist(), ang.tolist()))
        self._prev = now
        return out

    def stop_time_s(self, qvel: list[float]) -> tuple[float, float]:
        """(T_s, the share of it at speed) of a stop of the arm from joint speeds `qvel`:
        the lag at speed, then every joint braking at `stop_decel_rad_s2` together."""
        mm = self.mm
        t_brake = max((abs(v) for v in qvel), default=0.0) / mm.stop_decel_rad_s2
        return mm.stop_lag_s + t_brake, mm.stop_lag_s + 0.5 * t_brake

    def ssm_speed(self, sep: float, v_h: float, t_s: float, t_at_speed: float) -> float:
        """v_SSM of clause 5.5.4 eq. 1 with this stop, C = Z_d = Z_r = 0 (module doc)."""
        tr = self.mm.reaction_time_s
        v = (sep - v_h * (tr + t_s)) / (tr + t_at_speed)
        return v if v > 0.0 else 0.0

    def tick(
        self, world_data: mujoco.MjData | WorldState, object_held_by_robot: bool
    ) -> MonitorTick:
        """The worst pair at the world's present state (positions and velocities), or at
        a recorded one (`WorldState`: the same figures, the ticks taken in order)."""
        data = self._load(world_data)
        if self.reference:
            return self._reference_tick(data, object_held_by_robot)
        return self._compiled_tick(data, object_held_by_robot)

    def _reference_tick(self, data: mujoco.MjData, object_held_by_robot: bool) -> MonitorTick:
        """`tick` in plain Python, a pair at a time: the compiled path's reference."""
        person = self._person_motion(data)
        t_s, t_at_speed = self.stop_time_s(data.qvel[:6].tolist())
        robot = self.robot_geoms + (self.object_geoms if object_held_by_robot else [])
        which = 0 if object_held_by_robot else 1
        geoms = self._robot_motion(data, robot)
        worst = MonitorTick()
        self.pairs_measured = 0
        for j, hg in enumerate(self.person_geoms):
            ph, vh_lin, vh_ang = person[j]
            rb_h = self.rbound[hg]
            vh_max = norm3(vh_lin) + norm3(vh_ang) * rb_h  # the person geom's fastest point
            for geom in geoms:
                rg, gp, rb_r, vr_max = geom[:4]
                pfl = self.pfl[rg, hg][which]
                # A pair that cannot violate is not queried: its closing speed is within
                # PFL whatever the direction, or its robot speed within SSM at the
                # bounding spheres' separation (a lower bound of the geoms'), the limit
                # growing with the separation and falling with the person's speed.
                if self.prune and self._cannot_violate(
                    vr_max, vh_max, pfl, gp, ph, rb_r, rb_h, t_s, t_at_speed
                ):
                    continue
                self.pairs_measured += 1
                judged = self._judge(data, geom, hg, person[j], pfl, t_s, t_at_speed)
                if judged is not None and judged[0] > worst.excess_m_s:
                    worst = MonitorTick(*judged, self._pair_name(rg, hg))
        return worst

    def _load(self, world_data: mujoco.MjData | WorldState) -> mujoco.MjData:
        """The monitor's own `MjData` at the world's joint positions, velocities and the
        person's (mocap) poses: the world's data are only read, so that the monitor
        never changes what the world computes next."""
        m, data = self.model, self._data
        qpos, qvel, mocap_pos, mocap_quat = self._state  # views of `data`'s arrays
        qpos[:] = world_data.qpos
        qvel[:] = world_data.qvel
        mocap_pos[:] = world_data.mocap_pos
        mocap_quat[:] = world_data.mocap_quat
        # Positions and velocities of the present state (after a step MuJoCo's derived
        # quantities are those of the step's start; the mocap person moved since).
        mujoco.mj_kinematics(m, data)
        mujoco.mj_comPos(m, data)
        mujoco.mj_comVel(m, data)
        return data

    def _robot_motion(self, data: mujoco.MjData, robot: list[int]) -> list[tuple[Any, ...]]:
        """Per robot geom: (geom, centre, bounding radius, a bound on its points' speeds,
        its body's angular velocity, linear velocity at the body's centre of mass, that
        centre)."""
        # Each robot body's twist once (`mj_objectVelocity` of a body is taken at its
        # xipos).
        res = self._res
        twist: dict[int, tuple[list[float], list[float], list[float]]] = {}
        bodies = {self.geom_body[g] for g in self.robot_geoms} | {self.tool_body} - {-1}
        for b in bodies:
            mujoco.mj_objectVelocity(self.model, data, mujoco.mjtObj.mjOBJ_BODY, b, res, 0)
            twist[b] = (res[:3].tolist(), res[3:].tolist(), data.xipos[b].tolist())
        # The held object moves with the tool: its speed is the tool's motion at its
        # points. (An impact shakes it within the grip; that motion is the hit's, not
        # the arm's.)
        if self.tool_body >= 0:
            twist[self.object_body] = twist[self.tool_body]
        gpos, rbound = data.geom_xpos, self.rbound
        geoms = []
        for rg in robot:
            w, v0, o = twist[self.geom_body[rg]]
            gp = gpos[rg].tolist()
            vr_max = norm3(v0) + norm3(w) * (math.dist(gp, o) + rbound[rg])
            geoms.append((rg, gp, rbound[rg], vr_max, w, v0, o))
        return geoms

    def _judge(
        self,
        data: mujoco.MjData,
        geom: tuple[Any, ...],
        hg: int,
        person: tuple[list[float], ...],
        pfl: float,
        t_s: float,
        t_at_speed: float,
    ) -> tuple[float, float, float, float] | None:
        """One pair's (excess, speed, limit, separation) from MuJoCo's distance query:
        the smaller of the SSM and the PFL excess (module doc); None: beyond the query's
        range."""
        rg, _, _, _, w, v0, o = geom
        ph, vh_lin, vh_ang = person
        ft = self._fromto
        dist = mujoco.mj_geomDistance(self.model, data, rg, hg, DIST_MAX_M, ft)
        if dist >= DIST_MAX_M:
            return None  # no closest points, no concern
        cr, ch = ft[:3].tolist(), ft[3:].tolist()
        d = (ch[0] - cr[0], ch[1] - cr[1], ch[2] - cr[2])
        nd = norm3(d)
        v_rp = add3(v0, cross3(w, (cr[0] - o[0], cr[1] - o[1], cr[2] - o[2])))
        u_h = add3(vh_lin, cross3(vh_ang, (ch[0] - ph[0], ch[1] - ph[1], ch[2] - ph[2])))
        relative = self.mm.pfl_on_relative_speed
        if dist <= 0.0 or nd < 1e-9:
            # In contact, whatever the direction: the robot's speed at the contact (and
            # the two bodies' relative speed there: a hand holding the object moves with
            # it, no closing speed).
            sep, v_r, ssm = 0.0, norm3(v_rp), 0.0
            rel_v = (v_rp[0] - u_h[0], v_rp[1] - u_h[1], v_rp[2] - u_h[2])
            v_close = norm3(rel_v) if relative else v_r
        else:
            n = (d[0] / nd, d[1] / nd, d[2] / nd)
            v_r = n[0] * v_rp[0] + n[1] * v_rp[1] + n[2] * v_rp[2]
            u_n = n[0] * u_h[0] + n[1] * u_h[1] + n[2] * u_h[2]
            v_close = v_r - u_n if relative else v_r
            sep = dist
            ssm = self.ssm_speed(sep, max(-u_n, 0.0), t_s, t_at_speed)
        e_ssm, e_pfl = v_r - ssm, v_close - pfl
        if e_ssm < e_pfl:
            return e_ssm, v_r, ssm, sep
        return e_pfl, v_close, pfl, sep

    def _compiled_setup(self) -> None:
        """The compiled path's tables and buffers; its kernels compiled (or loaded from
        numba's cache) here, on this monitor's own arrays, not at the first tick."""
        self._compiled_tables()
        self._compiled_buffers()
        # Both kernels, on these very arrays (the types the ticks will pass), and the
        # matmul of a second tick.
        for _ in range(2):
            self._prepare(self._data, len(self.robot_geoms), 0)
        self._judge_listed(0, 0, 0.0, 0.0)
        self._has_prev = False

    def _compiled_tables(self) -> None:
        """What the kernels read of the model: per robot geom (the arm's, then the
        object's) its id, the body whose twist moves it, that body's root and whether
        it moves; the radii, the PFL speeds (held, released), the parameters."""
        m = self.model
        geoms = self.robot_geoms + self.object_geoms
        # The held object moves with the tool (`_robot_motion`).
        carrier = {OBJECT_BODY: self.tool_body} if self.tool_body >= 0 else {}
        bodies = [carrier.get(m.body(self.geom_body[g]).name, self.geom_body[g]) for g in geoms]
        self._table = np.array(
            [
                (g, b, m.body_rootid[b], m.body_dofnum[m.body_weldid[b]] > 0)
                for g, b in zip(geoms, bodies, strict=True)
            ],
            dtype=np.int64,
        ).reshape(len(geoms), 4)
        self._geom_ids = (geoms, list(self.person_geoms))
        self._hg = np.array(self.person_geoms, dtype=np.int64)
        self._rb_r = np.array([self.rbound[g] for g in geoms], dtype=np.float64)
        self._rb_h = np.array([self.rbound[g] for g in self.person_geoms], dtype=np.float64)
        self._pfl_rows = np.array(
            [[[self.pfl[rg, hg][w] for hg in self.person_geoms] for rg in geoms] for w in (0, 1)],
            dtype=np.float64,
        ).reshape(2, len(geoms), len(self.person_geoms))
        mm = self.mm
        params = (mm.reaction_time_s, mm.stop_lag_s, mm.stop_decel_rad_s2, self.dt_s)
        self._params = np.array([*params, self.dist_slack], dtype=np.float64)
        self._names = [[self._pair_name(rg, hg) for hg in self.person_geoms] for rg in geoms]
        self._n_arm = min(6, m.nv)  # the arm's joints of `stop_time_s`: qvel[:6]

    def _compiled_buffers(self) -> None:
        """The kernels' rows, the listed pairs and their distance queries, the person
        geoms' poses of the last tick; the data's arrays the kernels read (`_mj`)."""
        n_r, n_h = len(self.robot_geoms) + len(self.object_geoms), len(self.person_geoms)
        self._robot = np.zeros((n_r, K.ROBOT_COLUMNS))
        self._person = np.zeros((n_h, K.PERSON_COLUMNS))
        self._pairs = np.zeros((n_r * n_h, 3), dtype=np.int64)
        self._dist = np.zeros(n_r * n_h)
        self._ft = np.zeros((n_r * n_h, 6))
        self._out = np.zeros(4)
        d = self._data
        self._mj = (d.geom_xpos, d.geom_xmat, d.xipos, d.cvel, d.subtree_com, d.qvel)
        # The person geoms' poses a period ago, and R R0^T between then and now for
        # numpy's stacked matmul: the reference's `r @ r0.T`, matrix by matrix, the same
        # bits. Their rotations now: a view of the data where the geoms are in a row
        # (the simulator's person), else gathered each tick.
        self._prev_pos, self._prev_mat = np.zeros((n_h, 3)), np.zeros((n_h, 9))
        self._mat, self._dr = np.zeros((n_h, 9)), np.zeros((n_h, 9))
        first = self.person_geoms[0] if self.person_geoms else 0
        in_row = self.person_geoms == list(range(first, first + n_h))
        now = d.geom_xmat[first : first + n_h] if in_row else self._mat
        self._gather = not in_row
        self._mats = (
            now.reshape(n_h, 3, 3),
            self._prev_mat.reshape(n_h, 3, 3).transpose(0, 2, 1),
            self._dr.reshape(n_h, 3, 3),
        )
        self._has_prev = False

    def _pair_name(self, rg: int, hg: int) -> str:
        """The pair's name, `robot geom:person geom`; an unnamed robot geom by its body
        and id."""
        name = self.model.geom(rg).name or f"{self.model.body(self.geom_body[rg]).name}#{rg}"
        return f"{name}:{self.model.geom(hg).name}"

    def _prepare(self, data: mujoco.MjData, n_active: int, which: int) -> tuple[float, float, int]:
        """`iso_kernels.prepare` on the monitor's data (`self._mj`, the arrays of
        `data`)."""
        if self._has_prev:
            if self._gather:
                np.take(data.geom_xmat, self._hg, axis=0, out=self._mat)
            np.matmul(self._mats[0], self._mats[1], out=self._mats[2])
        got = K.prepare(
            *self._mj,
            self._prev_pos,
            self._prev_mat,
            self._dr,
            self._has_prev,
            self._table,
            self._hg,
            self._rb_r,
            self._rb_h,
            self._pfl_rows[which],
            self._params,
            n_active,
            self._n_arm,
            self.mm.pfl_on_relative_speed,
            self.prune,
            self._robot,
            self._person,
            self._pairs,
        )
        self._has_prev = True
        return got

    def _judge_listed(self, n: int, which: int, t_s: float, t_at_speed: float) -> int:
        """`iso_kernels.judge_pairs` on the first `n` listed pairs."""
        return K.judge_pairs(
            self._pairs,
            n,
            self._dist,
            self._ft,
            DIST_MAX_M,
            self._robot,
            self._person,
            self._pfl_rows[which],
            self.mm.pfl_on_relative_speed,
            t_s,
            t_at_speed,
            self.mm.reaction_time_s,
            self._out,
        )

    def _compiled_tick(self, data: mujoco.MjData, object_held_by_robot: bool) -> MonitorTick:
        """`tick` on arrays: the motion and the pruning in one kernel call, MuJoCo's
        distance query for each pair that survives it, their judgement in another."""
        n_active = len(self.robot_geoms) + (len(self.object_geoms) if object_held_by_robot else 0)
        which = 0 if object_held_by_robot else 1
        t_s, t_at_speed, n = self._prepare(data, n_active, which)
        self.pairs_measured = self.pairs_undecided = 0
        if n == 0:
            return MonitorTick()
        rgs, hgs = self._geom_ids
        listed = self._pairs[:n].tolist()
        for e, (i, j, state) in enumerate(listed):
            if state == K.PAIR_UNDECIDED:
                self.pairs_undecided += 1
                if self._exact_pruned(i, j, which, t_s, t_at_speed):
                    self._pairs[e, 2] = 0
                    continue
            self.pairs_measured += 1
            ft = self._ft[e]
            self._dist[e] = mujoco.mj_geomDistance(self.model, data, rgs[i], hgs[j], DIST_MAX_M, ft)
        best = self._judge_listed(n, which, t_s, t_at_speed)
        if best < 0:
            return MonitorTick()
        i, j = listed[best][:2]
        excess, speed, limit, sep = self._out.tolist()
        return MonitorTick(excess, speed, limit, sep, self._names[i][j])

    def _exact_pruned(self, i: int, j: int, which: int, t_s: float, t_at_speed: float) -> bool:
        """The reference's pruning test (`_reference_tick`, on `_robot_motion`'s speed
        bound) of robot row `i` and person row `j`, where the compiled brackets could not
        decide it (`iso_kernels` module doc); its arithmetic that of the reference, which
        tests/handover_closed_loop/test_iso_monitor_fast.py holds it to."""
        r, p = self._robot[i].tolist(), self._person[j].tolist()
        w, v0 = r[K.R_W : K.R_W + 3], r[K.R_V0 : K.R_V0 + 3]
        o, gp, ph = r[K.R_O : K.R_O + 3], r[K.R_GP : K.R_GP + 3], p[K.P_POS : K.P_POS + 3]
        rb_r, rb_h = float(self._rb_r[i]), float(self._rb_h[j])
        vr_max = norm3(v0) + norm3(w) * (math.dist(gp, o) + rb_r)
        vh_max, pfl = p[K.P_VMAX], float(self._pfl_rows[which, i, j])
        return self._cannot_violate(vr_max, vh_max, pfl, gp, ph, rb_r, rb_h, t_s, t_at_speed)

    def _cannot_violate(
        self,
        vr_max: float,
        vh_max: float,
        pfl: float,
        gp: list[float],
        ph: list[float],
        rb_r: float,
        rb_h: float,
        t_s: float,
        t_at_speed: float,
    ) -> bool:
        """The pruning rule: the pair's closing speed is within PFL whatever the
        direction, or its robot speed within SSM at the bounding spheres' separation (a
        lower bound of the geoms': centres `gp`, `ph`, radii `rb_r`, `rb_h`)."""
        if vr_max + (vh_max if self.mm.pfl_on_relative_speed else 0.0) <= pfl:
            return True
        lb = math.dist(gp, ph) - rb_r - rb_h
        return lb > 0.0 and vr_max <= self.ssm_speed(lb, vh_max, t_s, t_at_speed)
