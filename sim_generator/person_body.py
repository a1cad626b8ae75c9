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

`person_points`, `segment_pose` and `part_poses` are the rule on arrays; the world places
the person every 2 ms tick through `place_arm`, a kernel of the same arithmetic, operation
for operation, on floats (the tests compare the two bit for bit).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from handover_core.jit import kernel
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
# As `person_points` computes them (CPython's `**`), frozen into `place_arm`.
_UPPER_ARM_SQ_M2 = UPPER_ARM_M**2
_FOREARM_SQ_M2 = FOREARM_M**2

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


@kernel
def _unit3(v0: float, v1: float, v2: float) -> tuple[float, float, float]:
    """`_unit` on floats (`norm3`'s sum, numpy's division per element)."""
    n = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
    if n > 1e-12:
        return v0 / n, v1 / n, v2 / n
    return 0.0, 0.0, -1.0


@kernel
def _segment_rotation(
    a0: float, a1: float, a2: float, b0: float, b1: float, b2: float, mat: np.ndarray
) -> None:
    """The rotation of `segment_pose(a, b)`, its rows into `mat` (9,)."""
    z0, z1, z2 = _unit3(b0 - a0, b1 - a1, b2 - a2)
    if abs(z0) < 0.9:  # ref = (1, 0, 0)
        x0, x1, x2 = _unit3(0.0 * z2 - 0.0 * z1, 0.0 * z0 - 1.0 * z2, 1.0 * z1 - 0.0 * z0)
    else:  # ref = (0, 1, 0)
        x0, x1, x2 = _unit3(1.0 * z2 - 0.0 * z1, 0.0 * z0 - 0.0 * z2, 0.0 * z1 - 1.0 * z0)
    mat[0], mat[1], mat[2] = x0, z1 * x2 - z2 * x1, z0
    mat[3], mat[4], mat[5] = x1, z2 * x0 - z0 * x2, z1
    mat[6], mat[7], mat[8] = x2, z0 * x1 - z1 * x0, z2


@kernel
def _put(pos: np.ndarray, k: int, v0: float, v1: float, v2: float) -> None:
    pos[k, 0], pos[k, 1], pos[k, 2] = v0, v1, v2


@kernel
def place_arm(
    hand: np.ndarray,
    frame: np.ndarray,
    absent: bool,
    two: float,
    still: np.ndarray,
    mocap_pos: np.ndarray,
    mocap_quat: np.ndarray,
    rows: np.ndarray,
    body: np.ndarray,
    mats: np.ndarray,
) -> None:
    """`person_points` and `part_poses` of the palm's centre `hand` (3,) on floats, into
    MuJoCo's mocap arrays at `rows` (the hand, its part, the forearm, the upper arm, the
    head, the torso) and `body` (6, 3) (the world's `BODY_POINTS`). `frame` (3, 3): the
    shoulder, the medial direction and the offset added to every point when `absent`;
    `still` (5, 4): the head, the torso's top, bottom and centre (3 columns) and its
    quaternion, which do not move with the hand. The three moving parts' rotations go
    to `mats` (3, 9) for `mju_mat2Quat`. `two` is 2.0 passed at run time: CPython's
    `reach**2` is libm's pow, which differs from reach * reach in the last bit (157 of
    200 000 draws), and LLVM would turn a constant pow(x, 2.0) into that product."""
    s0, s1, s2 = frame[0, 0], frame[0, 1], frame[0, 2]
    m0, m1, m2 = frame[1, 0], frame[1, 1], frame[1, 2]
    h0, h1, h2 = hand[0], hand[1], hand[2]
    _put(mocap_pos, rows[0], h0, h1, h2)
    u0, u1, u2 = _unit3(h0 - s0, h1 - s1, h2 - s2)
    w0, w1, w2 = h0 - WRIST_TO_PALM_M * u0, h1 - WRIST_TO_PALM_M * u1, h2 - WRIST_TO_PALM_M * u2
    v0, v1, v2 = w0 - s0, w1 - s1, w2 - s2
    d = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
    e0, e1, e2 = _unit3(v0, v1, v2)
    # Elbow down: `down - (down @ e_sw) e_sw`, down = (0, 0, -1).
    dot = 0.0 + 0.0 * e0 + 0.0 * e1 + -1.0 * e2  # numpy's dot: a sum from 0 in order
    p0, p1, p2 = 0.0 - dot * e0, 0.0 - dot * e1, -1.0 - dot * e2
    if math.sqrt(p0 * p0 + p1 * p1 + p2 * p2) > 1e-6:
        p0, p1, p2 = _unit3(p0, p1, p2)
    else:
        p0, p1, p2 = _unit3(e1 * m2 - e2 * m1, e2 * m0 - e0 * m2, e0 * m1 - e1 * m0)
    longest = UPPER_ARM_M + FOREARM_M - 1e-9
    reach = longest if longest < d else d  # Python's min(d, longest)
    den = 1e-9 if reach < 1e-9 else reach  # max(reach, 1e-9)
    cos_b = (_UPPER_ARM_SQ_M2 + math.pow(reach, two) - _FOREARM_SQ_M2) / (2.0 * UPPER_ARM_M * den)
    cos_b = cos_b if cos_b > -1.0 else -1.0
    b = math.acos(cos_b if cos_b < 1.0 else 1.0)
    cb, sb = math.cos(b), math.sin(b)
    l0 = s0 + UPPER_ARM_M * (cb * e0 + sb * p0)
    l1 = s1 + UPPER_ARM_M * (cb * e1 + sb * p1)
    l2 = s2 + UPPER_ARM_M * (cb * e2 + sb * p2)
    if absent:
        f0, f1, f2 = frame[2, 0], frame[2, 1], frame[2, 2]
        h0, h1, h2, w0, w1, w2 = h0 + f0, h1 + f1, h2 + f2, w0 + f0, w1 + f1, w2 + f2
        l0, l1, l2, s0, s1, s2 = l0 + f0, l1 + f1, l2 + f2, s0 + f0, s1 + f1, s2 + f2
    _put(body, 0, w0, w1, w2)
    _put(body, 1, l0, l1, l2)
    _put(body, 2, s0, s1, s2)
    for i in range(3):
        _put(body, 3 + i, still[i, 0], still[i, 1], still[i, 2])
    # The hand's box along wrist -> palm, centred on the palm.
    a0, a1, a2 = _unit3(h0 - w0, h1 - w1, h2 - w2)
    _put(mocap_pos, rows[1], h0, h1, h2)
    _segment_rotation(w0, w1, w2, h0 + a0, h1 + a1, h2 + a2, mats[0])
    _put(mocap_pos, rows[2], 0.5 * (l0 + w0), 0.5 * (l1 + w1), 0.5 * (l2 + w2))
    _segment_rotation(l0, l1, l2, w0, w1, w2, mats[1])
    _put(mocap_pos, rows[3], 0.5 * (s0 + l0), 0.5 * (s1 + l1), 0.5 * (s2 + l2))
    _segment_rotation(s0, s1, s2, l0, l1, l2, mats[2])
    _put(mocap_pos, rows[4], still[0, 0], still[0, 1], still[0, 2])
    mocap_quat[rows[4], 0], mocap_quat[rows[4], 1] = 1.0, 0.0
    mocap_quat[rows[4], 2], mocap_quat[rows[4], 3] = 0.0, 0.0
    _put(mocap_pos, rows[5], still[3, 0], still[3, 1], still[3, 2])
    for j in range(4):
        mocap_quat[rows[5], j] = still[4, j]


def arm_rows(frame: PersonFrame, offset: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """`place_arm`'s `frame` and `still` for a person standing at `frame` (every point
    moved by `offset` if given): what does not move with the hand, from `person_points`
    and `part_poses` themselves."""
    pts = person_points(frame, frame.shoulder_m + frame.away)
    if offset is not None:
        pts = {k: v + offset for k, v in pts.items()}
    still = np.zeros((5, 4))
    for i, k in enumerate(("head", "torso_top", "torso_bottom")):
        still[i, :3] = pts[k]
    still[3, :3], still[4] = part_poses(pts)["person_torso"]
    moved = np.zeros(3) if offset is None else offset
    return np.array([frame.shoulder_m, frame.medial, moved], dtype=np.float64), still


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
