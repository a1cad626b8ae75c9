"""What the safety layer checks: capsules over the whole arm and tool, parts of the person.

The arm is covered by one capsule per link around its DH segment (the origin of frame
k-1 to the origin of frame k, both fixed in link k; `arm_capsules`) and by capsules of
the tool in the flange frame (gripper body, fingers, the held object). The person is a
set of parts, spheres around one tracked point or capsules between two (hand, forearm,
head, ...), each with its ISO/TS 15066 body region.

For every pair (robot capsule, person part) the rule of `pair_rows` gives one row of the
paper's LP (eq. 7): the closest points c_r (robot segment) and c_h (person segment),
the separation s = |c_h - c_r| - r_r - r_h and the unit direction n = (c_h - c_r)/|...|.
The separation of the two capsules shrinks at n . v(c_r) - n . v(c_h): the closest
points of convex bodies govern their distance (its derivative is that of the closest
pair, whatever the bodies' rotation), so bounding n . v(c_r) for every pair bounds how
fast the capsules close. The real arm and person lie inside them: the rows bound
max(n . v(c_r), 0) + s |v(c_r)| + r_r |w|, s = (r_r + r_h) / |c_h - c_r| the sine of the
widest angle between n and the real bodies' normal, r_r |w| for the points within r_r
of c_r turning with the link; the person's speed towards the robot takes the same
spread. In contact (s <= 0) no
direction is safe and any point of the capsule may be the one touching: two rows bound
the speed |v(e)| + r_r |w| at both ends e of the capsule's segment (the fastest point
of a rigid capsule is within r_r of one of them), whatever the direction.

With the person not tracked, the controller bounds every capsule's ends the same way
(|v| + r |w|; the fastest point of a rigid segment is one of its ends) by the smallest
PFL speed of the regions that can be reached.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from handover_core.vec3 import norm3
from handover_robot.kinematics import Frame, Vec3, point_in_frame, point_velocity
from handover_robot.robot import RobotParams

# (W_k, C_k) of `handover_robot.kinematics.twist_sums`: a link's velocity sums.
TwistSum = tuple[float, float, float, float, float, float]


@dataclass(frozen=True)
class RobotCapsule:
    """A capsule fixed to link `link` (DH frame index 1..n): ends in that frame."""

    name: str
    link: int
    a_m: Vec3
    b_m: Vec3
    radius_m: float


@dataclass(frozen=True)
class PersonPart:
    """A part of the person: a sphere around tracked point `points[0]`, or a capsule from
    `points[0]` to `points[1]` (indices into the tracked points), in one body region."""

    name: str
    points: tuple[int, ...]
    radius_m: float
    region: str
    pfl_m_s: float  # the region's PFL speed for this robot (`pfl_speed_limit`)


@dataclass(frozen=True)
class PairRow:
    """One LP row of a (capsule, part) pair: where and along which direction
    `row_speed` measures the speed it bounds, and what its limit depends on."""

    capsule: int
    part: int
    separation_m: float
    direction: Vec3  # (0, 0, 0): contact, the row bounds the speed in every direction
    point_m: Vec3  # c_r, the robot capsule's closest point
    human_speed_m_s: float  # the person's speed towards the robot at c_h (>= 0)
    # sin of the widest angle between n and the normal of the real bodies inside the two
    # capsules, min(1, (r_r + r_h) / |c_h - c_r|) (1 in contact).
    spread: float = 1.0


def dh_segment_in_link(robot: RobotParams, k: int) -> Vec3:
    """The origin of DH frame k-1 in frame k's coordinates (k = 1..n).

    Frame k = frame k-1 Rot_z(q) Trans_z(d) Trans_x(a) Rot_x(alpha), so frame k-1's
    origin in frame k is Rot_x(-alpha) (-a, 0, -d) = (-a, -d sin(alpha), -d cos(alpha)),
    whatever q: both ends of the segment are fixed in link k.
    """
    a, d, al = robot.dh_a_m[k - 1], robot.dh_d_m[k - 1], robot.dh_alpha_rad[k - 1]
    return (-a, -d * math.sin(al), -d * math.cos(al))


def arm_capsules(robot: RobotParams, radii_m: Sequence[float]) -> list[RobotCapsule]:
    """One capsule per link around its DH segment, `radii_m[k-1]` for link k."""
    if len(radii_m) != robot.n_joints:
        raise ValueError(f"expected {robot.n_joints} link radii, got {len(radii_m)}")
    return [
        RobotCapsule(f"link{k}", k, dh_segment_in_link(robot, k), (0.0, 0.0, 0.0), radii_m[k - 1])
        for k in range(1, robot.n_joints + 1)
    ]


def closest_segment_points(p0: Vec3, p1: Vec3, q0: Vec3, q1: Vec3) -> tuple[float, float]:
    """Parameters (s, t) in [0, 1] of the closest points p0 + s (p1 - p0), q0 + t (q1 - q0)
    of two segments (Ericson, Real-Time Collision Detection, sec. 5.1.9); a segment may
    be a point."""
    d1 = (p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2])
    d2 = (q1[0] - q0[0], q1[1] - q0[1], q1[2] - q0[2])
    r = (p0[0] - q0[0], p0[1] - q0[1], p0[2] - q0[2])
    a = d1[0] * d1[0] + d1[1] * d1[1] + d1[2] * d1[2]
    e = d2[0] * d2[0] + d2[1] * d2[1] + d2[2] * d2[2]
    f = d2[0] * r[0] + d2[1] * r[1] + d2[2] * r[2]
    eps = 1e-18
    if a <= eps and e <= eps:
        return 0.0, 0.0
    if a <= eps:
        return 0.0, min(max(f / e, 0.0), 1.0)
    c = d1[0] * r[0] + d1[1] * r[1] + d1[2] * r[2]
    if e <= eps:
        return min(max(-c / a, 0.0), 1.0), 0.0
    b = d1[0] * d2[0] + d1[1] * d2[1] + d1[2] * d2[2]
    denom = a * e - b * b
    s = min(max((b * f - c * e) / denom, 0.0), 1.0) if denom > eps else 0.0
    t = (b * s + f) / e
    if t < 0.0:
        t, s = 0.0, min(max(-c / a, 0.0), 1.0)
    elif t > 1.0:
        t, s = 1.0, min(max((b - c) / a, 0.0), 1.0)
    return s, t


def _dist(p: Vec3, q: Vec3) -> float:
    """|p - q| as the square root of the sum of squares (not `math.dist`, whose
    extended-precision sum can differ in the last bit from the compiled kernel's)."""
    d0, d1, d2 = p[0] - q[0], p[1] - q[1], p[2] - q[2]
    return math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)


def _lerp(p: Vec3, q: Vec3, s: float) -> Vec3:
    return (p[0] + s * (q[0] - p[0]), p[1] + s * (q[1] - p[1]), p[2] + s * (q[2] - p[2]))


def capsule_ends(
    capsules: Sequence[RobotCapsule], frames: Sequence[Frame]
) -> list[tuple[Vec3, Vec3]]:
    """Each capsule's two ends in the base frame at the configuration of `frames`."""
    return [
        (point_in_frame(frames[c.link], c.a_m), point_in_frame(frames[c.link], c.b_m))
        for c in capsules
    ]


def pair_rows(
    capsules: Sequence[RobotCapsule],
    ends: Sequence[tuple[Vec3, Vec3]],
    parts: Sequence[PersonPart],
    points_m: Sequence[Vec3],
    velocities_m_s: Sequence[Vec3],
    speed_bounds_m_s: Sequence[tuple[float, float]] | None = None,
    limit: Callable[[float, float, float], float] | None = None,
) -> list[PairRow]:
    """The rows of the (capsule, part) pairs (the module's rule).

    With `speed_bounds_m_s` (per capsule (v, r |w|): a bound v on the speed of its
    segment's points and r |w| its turning term, `end_speed_bounds`, a rigid segment's
    velocity being linear along it) and `limit(separation, human_speed, pfl)`, a pair
    that cannot bind is left out: one whose every row is within its limit whatever the
    row's closest points. A row bounds max(n . v, 0) + spread |v| + r |w| <=
    (1 + spread) v + r |w| (`row_speed`), with spread <= 1, and <= (r_r + r_h) / (lb +
    r_r + r_h) where the bounding spheres are apart by lb > 0 (the axes are then at
    least lb + r_r + r_h apart); the person's speed towards it is at most (1 + spread)
    times the part's fastest point's speed; the limit grows with the separation (>= lb)
    and falls with the person's speed (the lowest at separation 0). So the same rows
    bind with and without the pruning: alpha is unchanged."""
    prune = speed_bounds_m_s is not None and limit is not None
    if prune:
        mids = [_lerp(e0, e1, 0.5) for e0, e1 in ends]
        halves = [
            0.5 * _dist(e0, e1) + c.radius_m for (e0, e1), c in zip(ends, capsules, strict=True)
        ]
    rows: list[PairRow] = []
    for j, part in enumerate(parts):
        h0 = points_m[part.points[0]]
        h1 = points_m[part.points[-1]]
        u0 = velocities_m_s[part.points[0]]
        u1 = velocities_m_s[part.points[-1]]
        if prune:
            h_mid = _lerp(h0, h1, 0.5)
            h_half = 0.5 * _dist(h0, h1) + part.radius_m
            uh_max = max(norm3(u0), norm3(u1))
            # Spread <= 1: within the limit at any separation (the lowest, at 0).
            anywhere = limit(0.0, 2.0 * uh_max, part.pfl_m_s)  # type: ignore[misc]
        for i, cap in enumerate(capsules):
            if prune:
                v_b, turn_b = speed_bounds_m_s[i]  # type: ignore[index]
                if 2.0 * v_b + turn_b <= anywhere:
                    continue
                lb = _dist(mids[i], h_mid) - halves[i] - h_half
                if lb > 0.0:
                    radii = cap.radius_m + part.radius_m
                    sp = radii / (lb + radii)
                    bound = (1.0 + sp) * v_b + turn_b
                    vh_b = (1.0 + sp) * uh_max
                    if bound <= limit(lb, vh_b, part.pfl_m_s):  # type: ignore[misc]
                        continue
            _append_pair_rows(rows, i, j, cap, part, ends[i], (h0, h1), (u0, u1))
    return rows


def _append_pair_rows(
    rows: list[PairRow],
    i: int,
    j: int,
    cap: RobotCapsule,
    part: PersonPart,
    ends: tuple[Vec3, Vec3],
    points_m: tuple[Vec3, Vec3],
    velocities_m_s: tuple[Vec3, Vec3],
) -> None:
    """The rows of capsule `i` (its two `ends`) against part `j` (the segment between its
    two `points_m`, moving at `velocities_m_s`), appended to `rows` (`pair_rows`)."""
    e0, e1 = ends
    h0, h1 = points_m
    s, t = closest_segment_points(e0, e1, h0, h1)
    cr, ch = _lerp(e0, e1, s), _lerp(h0, h1, t)
    d = (ch[0] - cr[0], ch[1] - cr[1], ch[2] - cr[2])
    dist = math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
    sep = dist - cap.radius_m - part.radius_m
    if sep <= 0.0 or dist < 1e-9:
        # In contact any point of the capsule may be the one touching: bound the
        # fastest, at one of its ends (a rigid segment's velocity is linear along it),
        # in every direction.
        rows.append(PairRow(i, j, 0.0, (0.0, 0.0, 0.0), e0, 0.0))
        if e1 != e0:
            rows.append(PairRow(i, j, 0.0, (0.0, 0.0, 0.0), e1, 0.0))
        return
    n = (d[0] / dist, d[1] / dist, d[2] / dist)
    spread = (cap.radius_m + part.radius_m) / dist
    uh = _lerp(velocities_m_s[0], velocities_m_s[1], t)
    vh = max(-(n[0] * uh[0] + n[1] * uh[1] + n[2] * uh[2]), 0.0) + spread * norm3(uh)
    rows.append(PairRow(i, j, sep, n, cr, vh, spread))


def end_speed_bounds(
    capsules: Sequence[RobotCapsule],
    ends: Sequence[tuple[Vec3, Vec3]],
    sums: Sequence[Sequence[TwistSum]],
) -> list[tuple[float, float]]:
    """Per capsule, over the link motions `sums` (each a `twist_sums` list: the
    command's, the measured): (the larger speed of its two ends, the larger r |w|), the
    parts of `pair_rows`' bound on its rows' speeds (`row_speed`)."""
    out = []
    for c, (e0, e1) in zip(capsules, ends, strict=True):
        v_b, turn_b = 0.0, 0.0
        for sm in sums:
            tw = sm[c.link]
            w = math.sqrt(tw[0] * tw[0] + tw[1] * tw[1] + tw[2] * tw[2])
            ends_v = max(norm3(point_velocity(tw, e0)), norm3(point_velocity(tw, e1)))
            v_b = max(v_b, ends_v)
            turn_b = max(turn_b, c.radius_m * w)
        out.append((v_b, turn_b))
    return out


def row_speed(
    row_dir: Vec3, radius_m: float, sums: TwistSum, p: Vec3, spread: float = 1.0
) -> float:
    """The speed a row bounds for the link motion `sums`: max(n . v(p), 0) +
    spread |v(p)| + r |w|, or in contact (n = 0) |v(p)| + r |w|.

    The real arm and person lie inside their capsules, so the normal between them is
    within an angle of n whose sine is `spread` (the radii over the axes' distance):
    their closing speed n' . v is at most max(n . v, 0) + spread |v|. The r |w| term
    bounds the points within r of p, turning with the link about it."""
    v = point_velocity(sums, p)
    w = math.sqrt(sums[0] * sums[0] + sums[1] * sums[1] + sums[2] * sums[2])
    speed = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    n0, n1, n2 = row_dir
    if n0 == 0.0 and n1 == 0.0 and n2 == 0.0:
        return speed + radius_m * w
    along = n0 * v[0] + n1 * v[1] + n2 * v[2]
    return (along if along > 0.0 else 0.0) + spread * speed + radius_m * w
