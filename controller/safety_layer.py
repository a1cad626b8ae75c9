"""The safety layer of Algorithm 1: the ISO/TS 15066 limits and the scaling alpha.

    SSM_lim, PFL_lim <- computeSafetyLimits();  v_lim = max(SSM_lim, PFL_lim)
    alpha <- optimize(q_dot_adm, v_lim);        u = alpha q_dot_adm

One LP row per (robot capsule, person part) pair (`controller.capsules.pair_rows`), its
limit max(SSM, PFL of the part's body region) (paper eq. 4); alpha from the LP (paper
eq. 7) against (1 - `speed_margin`) of the limits, the joint speed limits and the
acceleration limits. With the person not tracked both ends of every capsule are bounded,
in any direction, by the smallest PFL speed of the regions the arm can reach (contact
anywhere on the body stays within limits); docs/safety.md.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from controller.capsules import (
    PersonPart,
    RobotCapsule,
    arm_capsules,
    capsule_ends,
    end_speed_bounds,
    pair_rows,
    row_speed,
)
from controller.config import ControllerConfig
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
from handover_robot.kinematics import Frame, Vec3, twist_sums
from handover_robot.robot import GripperParams, RobotParams

# An LP row: (capsule, part (-1: none), direction, point, radius, spread).
RowSpec = tuple[int, int, Vec3, Vec3, float, float]


class Scaling(NamedTuple):
    """A command scaled by the safety layer, and the ISO check of it, one entry per LP
    row: the limits and the speeds they bound, commanded and measured."""

    u: list[float]  # alpha q_dot_adm
    alpha: float
    feasible: bool
    v_max_m_s: list[float]
    v_cmd_toward_m_s: list[float]
    v_meas_toward_m_s: list[float]
    # The largest measured excess (speed towards the person minus its limit; -inf: no
    # row), its row (the first of the largest), and the largest commanded excess.
    iso_excess_m_s: float
    iso_point: int
    cmd_excess_m_s: float


def safety_params(
    cfg: ControllerConfig, robot: RobotParams, gripper: GripperParams
) -> SafetyParams:
    """SSM's and PFL's parameters for `robot` with `gripper` and the payload."""
    sc = cfg.safety
    moving_mass = float(sum(robot.link_mass_kg))
    limits = sc.stopping_limits
    return SafetyParams(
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
        stop_time_limit_s=None if limits is None else limits.time_s + limits.time_tolerance_s,
        stop_distance_limit_m=(
            None if limits is None else limits.distance_m + limits.distance_tolerance_m
        ),
    )


class SafetyLayer:
    """The capsules of the arm and tool, the person's parts, and the limits of one arm."""

    def __init__(self, cfg: ControllerConfig, robot: RobotParams, gripper: GripperParams) -> None:
        sc = cfg.safety
        self.params = safety_params(cfg, robot, gripper)
        self.stopping = sc.stopping
        self.capsules = arm_capsules(robot, sc.link_radii_m) + [
            RobotCapsule(c.name, robot.n_joints, c.a_m, c.b_m, c.radius_m) for c in sc.tool_capsules
        ]
        index = {name: i for i, name in enumerate(sc.tracked_points)}
        self.parts = [
            PersonPart(
                p.name,
                tuple(index[x] for x in p.points),
                p.radius_m,
                p.body_region,
                self.pfl(ISO_TS_15066_BODY_REGIONS[p.body_region], p.contact_area_cm2),
            )
            for p in sc.person_parts
        ]
        self.fallback_m_s = min(
            self.pfl(ISO_TS_15066_BODY_REGIONS[r], None)
            for r in (sc.fallback_regions or tuple(ISO_TS_15066_BODY_REGIONS))
        )
        # The LP's limits as floats: q_dot_max, and q_ddot_max T_r, the acceleration
        # constraint per period (paper eq. 7).
        self.dt_s = cfg.dt_s
        qdd_max = np.asarray(cfg.limits.qdd_max_rad_s2)
        self.qdd_max = qdd_max.tolist()
        self.qd_max = (np.asarray(robot.qd_max_rad_s) * cfg.limits.qd_fraction).tolist()
        self.accel_step = (qdd_max * self.dt_s).tolist()
        self.speed_keep = 1.0 - sc.speed_margin
        self.pfl_relative = sc.pfl_on_relative_speed

    def pfl(self, region: BodyRegion, part_area_cm2: float | None) -> float:
        """The PFL speed of `region` for this arm: the force capped by the pressure on the
        smaller of the tool's contact face and the part's own patch."""
        area = self.params.contact_area_cm2
        if part_area_cm2 is not None and area is not None:
            area = min(area, part_area_cm2)
        return pfl_speed_limit(region, self.params.robot_mass_kg, self.params.contact, area)

    def ssm(self, separation_m: float, human_speed_m_s: float, t_stop_s: float) -> float:
        """v_SSM by the configured stopping model (`SafetyConfig.stopping`)."""
        return ssm_limit(self.params, self.stopping, separation_m, human_speed_m_s, t_stop_s)

    def rows(
        self,
        frames: Sequence[Frame],
        qdot: list[float],
        person: list[Vec3] | None,
        velocities: Sequence[Vec3],
        speed_floor_m_s: float,
        sums: tuple[Sequence[Sequence[float]], Sequence[Sequence[float]]] | None = None,
    ) -> tuple[list[RowSpec], list[float]]:
        """The LP's ISO rows and each one's v_max.

        Tracked (`person`, the points moving at `velocities`, taken to approach at
        `speed_floor_m_s` at least): a row per (capsule, part) pair, v_max = max(SSM, PFL
        of the part's region); given the link motions `sums` (the command's and the
        measured `twist_sums`), the pairs that cannot bind are left out. Not tracked:
        both ends of every capsule, their speed in any direction within `fallback_m_s`."""
        caps = self.capsules
        ends = capsule_ends(caps, frames)
        zero: Vec3 = (0.0, 0.0, 0.0)
        if person is None:
            specs = [
                (i, -1, zero, e, caps[i].radius_m, 1.0) for i, pair in enumerate(ends) for e in pair
            ]
            return specs, [self.fallback_m_s] * len(specs)
        # The command of this tick can raise the joint speeds by q''_max T_r at most.
        t_stop = joint_stop_time_s(qdot, self.qdd_max) + self.dt_s
        vh_floor = speed_floor_m_s
        relative = self.pfl_relative

        def limit(sep: float, v_h: float, pfl: float) -> float:
            vh = v_h if v_h > vh_floor else vh_floor
            ssm = self.ssm(sep, vh, t_stop)
            if relative:  # PFL bounds the relative speed: the arm's share of it
                pfl = pfl - vh if pfl > vh else 0.0
            return ssm if ssm > pfl else pfl

        bounds = None if sums is None else end_speed_bounds(caps, ends, sums)  # type: ignore[arg-type]
        rows = pair_rows(caps, ends, self.parts, person, velocities, bounds, limit)
        specs = [
            (r.capsule, r.part, r.direction, r.point_m, caps[r.capsule].radius_m, r.spread)
            for r in rows
        ]
        v_max = [limit(r.separation_m, r.human_speed_m_s, self.parts[r.part].pfl_m_s) for r in rows]
        return specs, v_max

    def scale(
        self,
        frames: Sequence[Frame],
        qdot: list[float],
        sums_meas: Sequence[Sequence[float]],
        qdot_adm: list[float],
        person: list[Vec3] | None,
        velocities: Sequence[Vec3],
        speed_floor_m_s: float,
    ) -> Scaling:
        """The command `qdot_adm` scaled by alpha, the measured motion (`qdot`, its link
        motions `sums_meas`) checked against the same limits (`rows`)."""
        sums_adm = twist_sums(frames, qdot_adm)
        specs, v_max = self.rows(
            frames, qdot, person, velocities, speed_floor_m_s, (sums_adm, sums_meas)
        )
        toward_adm, toward_meas, iso_v = [], [], []
        worst, worst_i = -math.inf, -1
        keep = self.speed_keep
        caps = self.capsules
        for i, ((c, _, d, p, r, sp), vm) in enumerate(zip(specs, v_max, strict=True)):
            k = caps[c].link
            a = row_speed(d, r, sums_adm[k], p, sp)  # type: ignore[arg-type]
            toward_adm.append(a)
            m = row_speed(d, r, sums_meas[k], p, sp)  # type: ignore[arg-type]
            toward_meas.append(m)
            if m - vm > worst or worst_i < 0:
                worst, worst_i = m - vm, i
            iso_v.append(vm * keep)
        alpha, feasible = velocity_scaling_values(
            toward_adm, iso_v, qdot_adm, qdot, self.qd_max, self.accel_step
        )
        u = [alpha * x for x in qdot_adm]
        v_cmd = [alpha * x for x in toward_adm]
        cmd_excess = max([c - vm for c, vm in zip(v_cmd, v_max, strict=True)], default=-math.inf)
        return Scaling(u, alpha, feasible, v_max, v_cmd, toward_meas, worst, worst_i, cmd_excess)
