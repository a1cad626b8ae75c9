"""The simulated person's body around the hand: forearm, upper arm, head and torso.

The person of the scenarios is a hand that reaches, fumbles, grasps and pulls
(`sim_generator.world`); the rest of the body follows it kinematically, so that the
closed loop's independent ISO/TS 15066 monitor (`handover_closed_loop.iso_monitor`) and
the controller's tracked points see a whole arm and a head. The shoulder stands behind
the handover point, away from the robot's base, the elbow is placed
by the arm's two-link geometry (elbow down), the head and torso hang off the shoulder.

Segment lengths: adult anthropometry rounded (upper arm 0.30 m, forearm 0.26 m, wrist
to the palm's centre 0.08 m, a head of 0.11 m radius, a torso 0.30 m wide), as the
body parts of ISO/TS 15066 Figure A.1 divide the body. No part collides: the person
acts on the object through the hand's forces only (`HandoverWorld`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from handover_core.vec3 import cross3, norm3

UPPER_ARM_M = 0.30
FOREARM_M = 0.26
WRIST_TO_PALM_M = 0.08
# Where the shoulder stands from the handover point: behind it along the pull, above it.
SHOULDER_BACK_M = 0.50
SHOULDER_UP_M = 0.15
SHOULDERS_HALF_WIDTH_M = 0.18
HEAD_UP_M = 0.27
HEAD_RADIUS_M = 0.11
TORSO_RADIUS_M = 0.15  # inside the controller trunk capsule (0.17)
TORSO_TOP_M = 0.05  # below the shoulder
TORSO_BOTTOM_M = 0.55
HAND_HALF_M = (0.042, 0.015, 0.095)  # breadth, thickness, length (box about the palm)
FOREARM_RADIUS_M = 0.04
UPPER_ARM_RADIUS_M = 0.05

# Each part's geometry in `person_xml` and the ISO/TS 15066 regions it can present (the
# torso: front or back, whichever way the person turns).
PERSON_PART_REGIONS: dict[str, tuple[str, ...]] = {
    "person_hand": ("hands_and_fingers",),
    "person_forearm": ("lower_arms_and_wrists",),
    "person_upper_arm": ("upper_arms_and_elbows",),
    "person_head": ("skull_and_forehead", "face"),  # the person may face the arm
    "person_torso": ("chest", "back_and_shoulders", "abdomen"),
}


@dataclass(frozen=True)
class PersonFrame:
    """Where the person stands: shoulder, and the horizontal unit vectors away from the
    robot and sideways towards the person's other shoulder."""

    shoulder_m: np.ndarray
    away: np.ndarray
    medial: np.ndarray


def person_frame(hand_target_m: np.ndarray, away: np.ndarray) -> PersonFrame:
    """The person behind the handover point `hand_target_m` along `away` (horizontal,
    unit, away from the robot); the other shoulder on the side away from the base."""
    shoulder = hand_target_m + SHOULDER_BACK_M * away + np.array([0.0, 0.0, SHOULDER_UP_M])
    side = np.cross(np.array([0.0, 0.0, 1.0]), away)
    # The head and the torso on the side further from the robot's base (the origin).
    if np.linalg.norm((shoulder + side)[:2]) < np.linalg.norm((shoulder - side)[:2]):
        side = -side
    return PersonFrame(shoulder, away, side)


def _unit(v: np.ndarray) -> np.ndarray:
    n = norm3(v)
    return v / n if n > 1e-12 else np.array([0.0, 0.0, -1.0])


def person_points(frame: PersonFrame, hand_m: np.ndarray) -> dict[str, np.ndarray]:
    """hand (the palm's centre), wrist, elbow, shoulder, head, torso_top, torso_bottom."""
    s = frame.shoulder_m
    to_hand = _unit(hand_m - s)
    wrist = hand_m - WRIST_TO_PALM_M * to_hand
    sw = wrist - s
    d = norm3(sw)
    e_sw = _unit(sw)
    # Elbow down: in the plane of the shoulder-wrist line and the vertical.
    down = np.array([0.0, 0.0, -1.0])
    perp = down - float(down @ e_sw) * e_sw
    perp = _unit(perp) if norm3(perp) > 1e-6 else _unit(np.array(cross3(e_sw, frame.medial)))
    reach = min(d, UPPER_ARM_M + FOREARM_M - 1e-9)
    cos_b = (UPPER_ARM_M**2 + reach**2 - FOREARM_M**2) / (2.0 * UPPER_ARM_M * max(reach, 1e-9))
    b = math.acos(min(1.0, max(-1.0, cos_b)))
    elbow = s + UPPER_ARM_M * (math.cos(b) * e_sw + math.sin(b) * perp)
    mid = s + SHOULDERS_HALF_WIDTH_M * frame.medial
    up = np.array([0.0, 0.0, 1.0])
    return {
        "hand": hand_m,
        "wrist": wrist,
        "elbow": elbow,
        "shoulder": s,
        "head": mid + HEAD_UP_M * up,
        "torso_top": mid - TORSO_TOP_M * up,
        "torso_bottom": mid - TORSO_BOTTOM_M * up,
    }


def segment_pose(p0: np.ndarray, p1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(centre, quaternion w x y z) of a body whose z axis runs from p0 to p1."""
    z0, z1, z2 = _unit(p1 - p0).tolist()
    # x = unit(ref x z), y = z x x, on floats (the same products and differences as on
    # arrays; each array operation costs ~1 us, and the person is placed every tick).
    if abs(z0) < 0.9:  # ref = (1, 0, 0)
        c = (0.0 * z2 - 0.0 * z1, 0.0 * z0 - 1.0 * z2, 1.0 * z1 - 0.0 * z0)
    else:  # ref = (0, 1, 0)
        c = (1.0 * z2 - 0.0 * z1, 0.0 * z0 - 0.0 * z2, 0.0 * z1 - 1.0 * z0)
    x0, x1, x2 = _unit(np.array(c)).tolist()
    y0, y1, y2 = z1 * x2 - z2 * x1, z2 * x0 - z0 * x2, z0 * x1 - z1 * x0
    quat = np.zeros(4)
    # The rotation's rows (its columns are x, y, z).
    mujoco.mju_mat2Quat(quat, np.array((x0, y0, z0, x1, y1, z1, x2, y2, z2)))
    return 0.5 * (p0 + p1), quat


def part_poses(pts: dict[str, np.ndarray]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Pose of each mocap body of `person_xml` from the points of `person_points`."""
    hand_dir = _unit(pts["hand"] - pts["wrist"])
    return {
        "person_hand": (pts["hand"], segment_pose(pts["wrist"], pts["hand"] + hand_dir)[1]),
        "person_forearm": segment_pose(pts["elbow"], pts["wrist"]),
        "person_upper_arm": segment_pose(pts["shoulder"], pts["elbow"]),
        "person_head": (pts["head"], np.array([1.0, 0.0, 0.0, 0.0])),
        "person_torso": segment_pose(pts["torso_bottom"], pts["torso_top"]),
    }


def person_xml() -> str:
    """Mocap bodies of the person's parts (visual, no collision; the monitor's geoms)."""
    skin = 'contype="0" conaffinity="0" rgba="0.9 0.7 0.6 0.5"'
    hx, hy, hz = HAND_HALF_M
    half_fore = FOREARM_M / 2
    half_upper = UPPER_ARM_M / 2
    half_torso = (TORSO_BOTTOM_M - TORSO_TOP_M) / 2
    return (
        '<body name="person_hand" mocap="true" pos="1 0 0">'
        f'<geom name="person_hand" type="box" size="{hx} {hy} {hz}" {skin}/></body>'
        '<body name="person_forearm" mocap="true" pos="1 0 0">'
        f'<geom name="person_forearm" type="capsule" size="{FOREARM_RADIUS_M} {half_fore}" '
        f"{skin}/></body>"
        '<body name="person_upper_arm" mocap="true" pos="1 0 0">'
        f'<geom name="person_upper_arm" type="capsule" size="{UPPER_ARM_RADIUS_M} '
        f'{half_upper}" {skin}/></body>'
        '<body name="person_head" mocap="true" pos="1 0 0">'
        f'<geom name="person_head" type="sphere" size="{HEAD_RADIUS_M}" {skin}/></body>'
        '<body name="person_torso" mocap="true" pos="1 0 0">'
        f'<geom name="person_torso" type="capsule" size="{TORSO_RADIUS_M} {half_torso}" '
        f"{skin}/></body>"
    )
