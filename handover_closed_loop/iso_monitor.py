"""An ISO/TS 15066 monitor outside the controller: the simulator's true state, every tick.

The controller bounds the speeds it believes safe from what it sees (its capsules, the
tracked points, their age). This monitor judges the motion from the world itself: for
every pair of a robot geom (the arm's links, the gripper and its fingers, the object
while the gripper holds it) and a geom of the person (`sim_generator.person_body`:
hand, forearm, upper arm, head, torso), MuJoCo's distance query (`mj_geomDistance`)
gives the separation S and the closest points; their true velocities (the arm's from
its joint velocities, the held object's as the tool's at its points, the person's from
its geometry between ticks) give the robot's
speed towards the person v_r = n . v(c_r) and the person's towards the robot
v_h = -n . v(c_h). The limit is the standard's (paper eq. 4): v_max = max(v_SSM, v_PFL),
SSM for an arm that stops at its joint deceleration limits from its true joint speeds
(or at the constant deceleration of the paper's eq. 2), PFL for the person geom's body
regions (the smallest, `PERSON_PART_REGIONS`). In contact (S <= 0) v_r is the robot
point's whole speed. A violation is v_r > v_max + tolerance, tracked or not.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from controller.safety import (
    ISO_TS_15066_BODY_REGIONS,
    SafetyParams,
    joint_stop_time_s,
    pfl_speed_limit,
    ssm_limit,
)
from sim_generator.person_body import PERSON_PART_REGIONS

ARM_BODIES = ("link1", "link2", "link3", "link4", "link5", "link6", "tool")
FINGER_BODIES = ("finger_left", "finger_right")
OBJECT_BODY = "object"
# Pairs farther apart than this are not queried: MuJoCo returns distmax for them.
DIST_MAX_M = 5.0


@dataclass
class MonitorTick:
    """The worst pair of one tick: excess v_r - v_max, v_r, v_max, and which pair."""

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
    """The monitor of one world (`HandoverWorld.model`/`data`); `tick` once per period."""

    def __init__(
        self,
        model: mujoco.MjModel,
        params: SafetyParams,
        qdd_max_rad_s2: tuple[float, ...],
        stopping: str,
        dt_s: float,
        prune: bool = True,
    ) -> None:
        self.model = model
        self.params = params
        self.qdd = list(qdd_max_rad_s2)
        self.stopping = stopping
        self.dt_s = dt_s
        self.prune = prune  # skip pairs that cannot violate (bounding spheres)
        body_of = model.geom_bodyid
        names = [model.body(int(b)).name for b in body_of]
        self.robot_geoms = [g for g in range(model.ngeom) if names[g] in ARM_BODIES + FINGER_BODIES]
        self.object_geoms = [g for g in range(model.ngeom) if names[g] == OBJECT_BODY]
        bodies = {model.body(b).name: b for b in range(model.nbody)}
        self.tool_body = bodies.get("tool", -1)
        self.object_body = bodies.get(OBJECT_BODY, -1)
        self.person_geoms = [model.geom(n).id for n in PERSON_PART_REGIONS]
        self.person_pfl = [
            min(
                pfl_speed_limit(
                    ISO_TS_15066_BODY_REGIONS[r],
                    params.robot_mass_kg,
                    params.contact,
                    params.contact_area_cm2,
                )
                for r in regions
            )
            for regions in PERSON_PART_REGIONS.values()
        ]
        self.geom_body = [int(b) for b in body_of]
        self.rbound = [float(r) for r in model.geom_rbound]
        self._prev: list[tuple[np.ndarray, np.ndarray]] | None = None
        self._data = mujoco.MjData(model)
        self._res = np.zeros(6)
        self._fromto = np.zeros(6)

    def reset(self) -> None:
        self._prev = None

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

    def _limit(self, sep: float, v_h: float, t_stop: float, pfl: float) -> float:
        """v_max = max(SSM, PFL) at separation `sep` with the person at `v_h` towards."""
        ssm = ssm_limit(self.params, self.stopping, sep, v_h, t_stop)
        return ssm if ssm > pfl else pfl

    def tick(
        self, world_data: mujoco.MjData | WorldState, object_held_by_robot: bool
    ) -> MonitorTick:
        """The worst pair at the world's present state (positions and velocities), or at
        a recorded one (`WorldState`: the same figures, the ticks taken in order).

        The world's data are only read: the monitor works on its own `MjData`, given the
        world's joint positions, velocities and the person's (mocap) poses, so that it
        never changes what the world computes next."""
        m = self.model
        data = self._data
        data.qpos[:] = world_data.qpos
        data.qvel[:] = world_data.qvel
        data.mocap_pos[:] = world_data.mocap_pos
        data.mocap_quat[:] = world_data.mocap_quat
        # Positions and velocities of the present state (after a step MuJoCo's derived
        # quantities are those of the step's start; the mocap person moved since).
        mujoco.mj_kinematics(m, data)
        mujoco.mj_comPos(m, data)
        mujoco.mj_comVel(m, data)
        person = self._person_motion(data)
        t_stop = joint_stop_time_s(data.qvel[:6].tolist(), self.qdd)
        robot = self.robot_geoms + (self.object_geoms if object_held_by_robot else [])
        # Each robot body's twist once: (angular, linear at its centre of mass, that
        # centre: `mj_objectVelocity` of a body is taken at its xipos).
        res = self._res
        twist: dict[int, tuple[list[float], list[float], list[float]]] = {}
        bodies = {self.geom_body[g] for g in self.robot_geoms} | {self.tool_body} - {-1}
        for b in bodies:
            mujoco.mj_objectVelocity(m, data, mujoco.mjtObj.mjOBJ_BODY, b, res, 0)
            twist[b] = (res[:3].tolist(), res[3:].tolist(), data.xipos[b].tolist())
        # The held object moves with the tool: its speed is the tool's motion at its
        # points. (An impact shakes it within the grip; that motion is the hit's, not
        # the arm's.)
        if self.tool_body >= 0:
            twist[self.object_body] = twist[self.tool_body]
        gpos = data.geom_xpos
        rbound = self.rbound
        # Per robot geom: its centre, bounding radius and a bound on its points' speeds.
        geoms = []
        for rg in robot:
            w, v0, o = twist[self.geom_body[rg]]
            gp = gpos[rg].tolist()
            vr_max = _norm(v0) + _norm(w) * (math.dist(gp, o) + rbound[rg])
            geoms.append((rg, gp, rbound[rg], vr_max, w, v0, o))
        worst = MonitorTick()
        ft = self._fromto
        for j, hg in enumerate(self.person_geoms):
            ph, vh_lin, vh_ang = person[j]
            pfl = self.person_pfl[j]
            # Bounds on the person geom's points' speeds.
            rb_h = rbound[hg]
            vh_max = _norm(vh_lin) + _norm(vh_ang) * rb_h
            for rg, gp, rb_r, vr_max, w, v0, o in geoms:
                # A pair that cannot violate is not queried: its separation is at least
                # that of the bounding spheres, and the limit (>= PFL) grows with it.
                if self.prune and vr_max <= pfl:
                    continue
                lb = math.dist(gp, ph) - rb_r - rb_h
                if self.prune and lb > 0.0 and vr_max <= self._limit(lb, vh_max, t_stop, pfl):
                    continue
                dist = mujoco.mj_geomDistance(m, data, rg, hg, DIST_MAX_M, ft)
                cr, ch = ft[:3].tolist(), ft[3:].tolist()
                rel = (cr[0] - o[0], cr[1] - o[1], cr[2] - o[2])
                v_r = _add(v0, _cross(w, rel))
                d = (ch[0] - cr[0], ch[1] - cr[1], ch[2] - cr[2])
                nd = _norm(d)
                if dist <= 0.0 or nd < 1e-9:
                    speed, v_h = _norm(v_r), 0.0
                else:
                    n = (d[0] / nd, d[1] / nd, d[2] / nd)
                    u_h = _add(
                        vh_lin, _cross(vh_ang, (ch[0] - ph[0], ch[1] - ph[1], ch[2] - ph[2]))
                    )
                    speed = n[0] * v_r[0] + n[1] * v_r[1] + n[2] * v_r[2]
                    v_h = max(-(n[0] * u_h[0] + n[1] * u_h[1] + n[2] * u_h[2]), 0.0)
                sep = dist if dist > 0.0 else 0.0
                limit = self._limit(sep, v_h, t_stop, pfl)
                if speed - limit > worst.excess_m_s:
                    name = m.geom(rg).name or f"{m.body(self.geom_body[rg]).name}#{rg}"
                    pair = f"{name}:{m.geom(hg).name}"
                    worst = MonitorTick(speed - limit, speed, limit, sep, pair)
        return worst


def _norm(v: tuple[float, ...] | list[float]) -> float:
    return math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])


def _cross(a: list[float] | tuple[float, ...], b: tuple[float, ...]) -> tuple[float, float, float]:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _add(a: list[float] | tuple[float, ...], b: tuple[float, ...]) -> tuple[float, float, float]:
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])
