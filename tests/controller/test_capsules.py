"""The safety layer's coverage: capsules over the whole arm and tool, the person's parts.

The property (hypothesis): for random arm poses, commands and person points, once the
command is scaled by the controller's alpha, no pair of (robot capsule, person part)
closes faster than its limit. The closing speed is measured outside the code under
test: the distance between the capsules by dense sampling of both segments (not the
closed form of `closest_segment_points`), at q and at q + h u, by finite difference.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controller.capsules import closest_segment_points, dh_segment_in_link
from controller.config import ControllerConfig
from controller.handover import HandoverController
from handover_robot.kinematics import Kinematics, point_in_frame, twist_sums
from handover_robot.robot import UR10E
from sim_generator.config import SimConfig
from sim_generator.model import LINK_RADIUS_M, build_model
from sim_generator.scenario import sample_scenario


class _Never:
    probability = 0.0

    def reset(self) -> None: ...

    def push(self, wrench) -> bool:
        return False


def _sampled_distance(a0, a1, b0, b1, n=400) -> float:
    s = np.linspace(0.0, 1.0, n)[:, None]
    pa = np.asarray(a0) + s * (np.asarray(a1) - np.asarray(a0))
    pb = np.asarray(b0) + s * (np.asarray(b1) - np.asarray(b0))
    d = pa[:, None, :] - pb[None, :, :]
    return float(np.sqrt(np.min(np.einsum("ijk,ijk->ij", d, d))))


def test_dh_segments_join_the_frame_origins():
    """Link k's capsule runs from frame k-1's origin to frame k's, whatever q."""
    kin = Kinematics(UR10E)
    rng = np.random.default_rng(0)
    for _ in range(5):
        frames = kin.chain(rng.uniform(-3, 3, 6).tolist())
        for k in range(1, 7):
            start = point_in_frame(frames[k], dh_segment_in_link(UR10E, k))
            np.testing.assert_allclose(start, frames[k - 1][3], atol=1e-12)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(-1, 1), min_size=12, max_size=12))
def test_closest_points_match_dense_sampling(xs):
    p0, p1, q0, q1 = (tuple(xs[i : i + 3]) for i in (0, 3, 6, 9))
    q1 = (q1[0], q1[1], xs[2])  # and some segments parallel-ish / degenerate
    s, t = closest_segment_points(p0, p1, q0, q1)
    a = np.asarray(p0) + s * (np.asarray(p1) - np.asarray(p0))
    b = np.asarray(q0) + t * (np.asarray(q1) - np.asarray(q0))
    assert np.linalg.norm(a - b) <= _sampled_distance(p0, p1, q0, q1, 300) + 1e-9


@pytest.mark.parametrize("fingers_open", [False, True])
def test_the_capsules_cover_the_simulated_arm(fingers_open):
    """Every geom of the simulated arm (its links' cylinders and capsules, the gripper
    and its fingers, closed and open) lies inside the controller's capsules: points
    sampled on the geoms' surfaces, a box's corners."""
    import mujoco

    cfg = SimConfig()
    sc = sample_scenario(cfg, 0, 0, mode="closed_loop")
    m = build_model(cfg, sc.obj)
    d = mujoco.MjData(m)
    ctrl = HandoverController(ControllerConfig(), _Never())
    rng = np.random.default_rng(1)
    half_stroke = 0.085 / 2  # Robotiq 2F-85: 85 mm stroke
    for _ in range(4):
        q = rng.uniform(-3, 3, 6)
        d.qpos[:6] = q
        for side in ("finger_left", "finger_right"):
            d.qpos[m.joint(side).qposadr[0]] = half_stroke if fingers_open else 0.0
        mujoco.mj_kinematics(m, d)
        frames = ctrl.kin.chain(q.tolist())
        caps = [
            (point_in_frame(frames[c.link], c.a_m), point_in_frame(frames[c.link], c.b_m), c)
            for c in ctrl.capsules
            if c.name != "object"
        ]
        for g in range(m.ngeom):
            body = m.body(int(m.geom_bodyid[g])).name
            if not (body.startswith("link") or body in ("tool", "finger_left", "finger_right")):
                continue
            # Surface points of the geom: its bounding box's corners, shrunk onto the
            # geom for cylinders and capsules (radius, half-length).
            size = m.geom_size[g]
            kind = m.geom_type[g]
            if kind == mujoco.mjtGeom.mjGEOM_CYLINDER:
                ang = np.linspace(0, 2 * np.pi, 12, endpoint=False)
                local = [
                    (size[0] * math.cos(a), size[0] * math.sin(a), z)
                    for a in ang
                    for z in (-size[1], size[1])
                ]
            elif kind == mujoco.mjtGeom.mjGEOM_CAPSULE:
                local = [
                    (size[0] * math.cos(a), size[0] * math.sin(a), z)
                    for a in np.linspace(0, 2 * np.pi, 12, endpoint=False)
                    for z in (-size[1], 0.0, size[1])
                ]
            elif kind == mujoco.mjtGeom.mjGEOM_BOX:
                local = [
                    (sx * size[0], sy * size[1], sz * size[2])
                    for sx in (-1, 1)
                    for sy in (-1, 1)
                    for sz in (-1, 1)
                ]
            else:
                continue
            rot, pos = d.geom_xmat[g].reshape(3, 3), d.geom_xpos[g]
            for p in local:
                x = pos + rot @ np.asarray(p)
                inside = min(_point_to_segment_m(x, a, b) - c.radius_m for a, b, c in caps)
                assert inside <= 1e-3, (body, g)
    assert max(LINK_RADIUS_M) < min(ControllerConfig().safety.link_radii_m)


def _point_to_segment_m(x: np.ndarray, a: tuple, b: tuple) -> float:
    """|x - closest point of the segment ab|: the projection of x on the line, clamped to
    the segment."""
    a_, ab = np.asarray(a), np.asarray(b) - np.asarray(a)
    t = float(np.clip((x - a_) @ ab / max(float(ab @ ab), 1e-300), 0.0, 1.0))
    return float(np.linalg.norm(x - (a_ + t * ab)))


def _rows_and_alpha(ctrl, q, qdot_adm, person, vel):
    """The safety layer's rows with the person's speed not measured yet (ISO 13855's K
    at least), and alpha of the command `qdot_adm` (the acceleration limits off)."""
    frames = ctrl.kin.chain(q)
    layer = ctrl.safety_layer
    specs, v_max = layer.rows(frames, [0.0] * 6, person, vel, ctrl.person.speed_floor_m_s)
    sums = twist_sums(frames, qdot_adm)
    from controller.capsules import row_speed
    from controller.safety import velocity_scaling_values

    a = [row_speed(dd, r, sums[ctrl.capsules[c].link], p, sp) for c, _, dd, p, r, sp in specs]
    keep = layer.speed_keep
    alpha, _ = velocity_scaling_values(
        a, [v * keep for v in v_max], qdot_adm, qdot_adm, layer.qd_max, [1e9] * 6
    )
    return specs, v_max, alpha


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_no_part_of_the_arm_closes_on_the_person_faster_than_its_limit(seed):
    rng = np.random.default_rng(seed)
    ctrl = HandoverController(ControllerConfig(), _Never())
    q = rng.uniform(-2.5, 2.5, 6).tolist()
    qdot_adm = rng.uniform(-1.5, 1.5, 6).tolist()
    frames = ctrl.kin.chain(q)
    tool = point_in_frame(frames[6], (0.0, 0.0, 0.17))
    hand = np.asarray(tool) + rng.normal(0, 0.35, 3)
    away = rng.normal(0, 1, 3)
    away /= np.linalg.norm(away)
    up = np.array([0.0, 0.0, 1.0])
    offsets = [(0.0, 0.0), (0.08, 0.0), (0.34, 0.0), (0.55, 0.15), (0.6, 0.4), (0.7, 0.1)]
    person = [tuple(hand + a * away + b * up) for a, b in offsets]
    person.append(tuple(hand + 0.7 * away - 0.4 * up))
    vel = [tuple(rng.normal(0, 0.5, 3))] * len(person)  # the person moving as one
    specs, v_max, alpha = _rows_and_alpha(ctrl, q, qdot_adm, person, vel)
    u = alpha * np.asarray(qdot_adm)
    h = 1e-6
    frames_h = ctrl.kin.chain((np.asarray(q) + h * u).tolist())
    pts = np.asarray(person)
    limits = {}
    for (c, j, _, _, _, _), vm in zip(specs, v_max, strict=True):
        limits[(c, j)] = min(vm, limits.get((c, j), math.inf))
    assert len(limits) == len(ctrl.capsules) * len(ctrl.parts)  # every pair has a row
    for j, part in enumerate(ctrl.parts):
        for i, cap in enumerate(ctrl.capsules):
            vm = limits[(i, j)]
            ends = [point_in_frame(frames[cap.link], e) for e in (cap.a_m, cap.b_m)]
            ends_h = [point_in_frame(frames_h[cap.link], e) for e in (cap.a_m, cap.b_m)]
            b0, b1 = pts[part.points[0]], pts[part.points[-1]]
            d0 = _sampled_distance(*ends, b0, b1, 300)
            if d0 - cap.radius_m - part.radius_m <= 0.01:
                continue  # in contact: bounded in every direction (the fallback test's rule)
            # The robot's own part of the closing speed (the person's motion moves the
            # separation by the person's speed, which SSM's v_h accounts for).
            d_robot = _sampled_distance(*ends_h, b0, b1, 300)
            closing = (d0 - d_robot) / h
            assert closing <= vm + 2e-3, (cap.name, part.name, closing, vm)


def test_lost_tracking_bounds_every_point_by_the_smallest_pfl():
    """Not tracked: the fallback rows bound both ends of every capsule (|v| + r |w|) by
    the smallest PFL speed over the body regions (the face, quasi-static)."""
    from controller.safety import ISO_TS_15066_BODY_REGIONS, pfl_speed_limit

    ctrl = HandoverController(ControllerConfig(), _Never())
    face = pfl_speed_limit(
        ISO_TS_15066_BODY_REGIONS["face"], ctrl.safety.robot_mass_kg, "quasi_static", 2.88
    )
    assert ctrl.fallback_m_s == pytest.approx(face)
    q = [0.3, -1.2, 1.5, -1.0, -1.57, 0.2]
    qdot_adm = [0.4, -0.3, 0.5, 0.2, 0.1, -0.2]
    specs, v_max, alpha = _rows_and_alpha(ctrl, q, qdot_adm, None, [])
    assert len(specs) == 2 * len(ctrl.capsules) and set(v_max) == {face}
    frames = ctrl.kin.chain(q)
    sums = twist_sums(frames, (alpha * np.asarray(qdot_adm)).tolist())
    for cap in ctrl.capsules:
        w = math.sqrt(sum(x * x for x in sums[cap.link][:3]))
        for e in (cap.a_m, cap.b_m):
            from handover_robot.kinematics import point_velocity

            v = point_velocity(sums[cap.link], point_in_frame(frames[cap.link], e))
            assert math.hypot(*v) + cap.radius_m * w <= face * ctrl.safety_layer.speed_keep + 1e-12


def _alpha_with_and_without_pruning(ctrl, q, qdot_adm, qdot, person, vel):
    """alpha (and the row count) of the same tick with every pair and with the pairs
    that cannot bind left out (the LP's acceleration limits off: only ISO binds), the
    person moving at `vel`, measured."""
    from controller.capsules import row_speed
    from controller.safety import velocity_scaling_values

    layer = ctrl.safety_layer
    frames = ctrl.kin.chain(list(q))
    sums_adm, sums_meas = twist_sums(frames, list(qdot_adm)), twist_sums(frames, list(qdot))

    def alpha(sums):
        specs, v_max = layer.rows(frames, list(qdot), person, vel, 0.0, sums)
        a = [row_speed(d, r, sums_adm[ctrl.capsules[c].link], p, sp) for c, _, d, p, r, sp in specs]
        lims = layer.qd_max
        got = velocity_scaling_values(a, v_max, list(qdot_adm), list(qdot), lims, [1e9] * 6)
        return got[0], len(specs)

    return alpha(None), alpha((sums_adm, sums_meas))


@settings(max_examples=150, deadline=None)
@given(st.integers(0, 2**32 - 1), st.floats(0.02, 0.6), st.floats(0.1, 2.0))
def test_leaving_out_pairs_that_cannot_bind_keeps_alpha(seed, person_spread_m, speed_scale):
    """The controller leaves out the pairs whose bounding spheres are far enough apart
    for the capsule's speed: alpha is the same as with every pair, to 1e-9, for persons
    near and far and speeds around the PFL limits (where pairs are at the edge of
    binding)."""
    rng = np.random.default_rng(seed)
    ctrl = HandoverController(ControllerConfig(), _Never())
    q = rng.uniform(-2.5, 2.5, 6).tolist()
    qdot_adm = (speed_scale * rng.uniform(-1.0, 1.0, 6)).tolist()
    qdot = (np.asarray(qdot_adm) * rng.uniform(0.5, 1.0)).tolist()
    frames = ctrl.kin.chain(q)
    tool = np.asarray(point_in_frame(frames[6], (0.0, 0.0, 0.17)))
    hand = tool + rng.normal(0, person_spread_m, 3)
    person = [tuple(hand)] + [tuple(hand + rng.normal(0, 0.3, 3)) for _ in range(6)]
    vel = [tuple(rng.normal(0, 0.5, 3)) for _ in range(7)]
    (full, n_full), (pruned, n_pruned) = _alpha_with_and_without_pruning(
        ctrl, q, qdot_adm, qdot, person, vel
    )
    assert pruned == pytest.approx(full, abs=1e-9) and n_pruned <= n_full


def test_a_tool_driven_at_the_hand_keeps_its_alpha_when_pairs_are_pruned():
    """The tool driven at 0.45 m/s straight at the hand, 5 cm from it (the object's
    capsule to the hand's sphere), the person still: the hand's PFL speed is 0.456 m/s,
    the rows bound max(n . v, 0) + spread |v| + r |w| = 0.45 (1 + spread) > 0.456, so the
    object's row binds. Pruned on the ends' speed alone (0.45 < 0.456) every row would go
    and alpha would be 1."""
    ctrl = HandoverController(ControllerConfig(), _Never())
    q = np.asarray(ctrl.cfg.sequence.home_q_rad)
    frames = ctrl.kin.chain(q.tolist())
    # Object capsule (0, 0, 0.14)-(0, 0, 0.17), r 0.05; hand sphere r 0.11; 5 cm apart
    # along the flange's z axis.
    obj = next(c for c in ctrl.cfg.safety.tool_capsules if c.name == "object")
    hand_part = next(p for p in ctrl.cfg.safety.person_parts if p.name == "hand")
    reach = obj.b_m[2] + obj.radius_m + 0.05 + hand_part.radius_m
    hand = np.asarray(point_in_frame(frames[6], (0.0, 0.0, reach)))
    z = np.asarray(frames[6][2])
    from handover_robot.kinematics import point_jacobian_rows

    jac = np.array(point_jacobian_rows(frames, 6, point_in_frame(frames[6], (0.0, 0.0, 0.17))))
    qdot = np.linalg.solve(jac, np.concatenate((0.45 * z, np.zeros(3))))
    away = np.asarray(frames[0][3]) - hand
    away[2] = 0.0
    away = -away / np.linalg.norm(away)
    person = [tuple(hand)] + [tuple(hand + 0.3 * (k + 1) * away) for k in range(6)]
    still = [(0.0, 0.0, 0.0)] * 7
    (full, n_full), (pruned, n_pruned) = _alpha_with_and_without_pruning(
        ctrl, q, qdot, qdot, person, still
    )
    assert full < 1.0  # the object's row binds
    assert pruned == pytest.approx(full, abs=1e-9)
    assert n_pruned < n_full


def test_in_contact_both_ends_of_the_capsule_are_bounded():
    """A part touching a capsule: two rows, at the segment's two ends, with no direction
    (the speed in every direction), the part's PFL speed as their limit."""
    from controller.capsules import PersonPart, RobotCapsule, pair_rows

    cap = RobotCapsule("c", 1, (0.0, 0.0, 0.0), (0.5, 0.0, 0.0), 0.05)
    ends = [((0.0, 0.0, 0.0), (0.5, 0.0, 0.0))]
    part = PersonPart("hand", (0,), 0.1, "hands_and_fingers", 0.45)
    rows = pair_rows([cap], ends, [part], [(0.3, 0.12, 0.0)], [(0.0, 0.0, 0.0)])
    assert [r.point_m for r in rows] == [(0.0, 0.0, 0.0), (0.5, 0.0, 0.0)]
    assert all(r.direction == (0.0, 0.0, 0.0) and r.separation_m == 0.0 for r in rows)
    apart = pair_rows([cap], ends, [part], [(0.3, 0.2, 0.0)], [(0.0, 0.0, 0.0)])
    assert len(apart) == 1 and apart[0].separation_m == pytest.approx(0.05)
    assert apart[0].direction == pytest.approx((0.0, 1.0, 0.0))
