"""Safety layer: ISO/TS 15066 data, SSM and PFL limits, and the closed-form LP for alpha."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog

from controller.safety import (
    ISO_TS_15066_BODY_REGIONS,
    HumanPoint,
    SafetyParams,
    pfl_speed_limit,
    point_limits,
    speeds_towards,
    ssm_speed_limit,
    velocity_scaling,
    velocity_scaling_detail,
    velocity_scaling_linprog,
)

HANDS = ISO_TS_15066_BODY_REGIONS["hands_and_fingers"]


SSM = dict(
    max_decel_m_s2=2.5,
    reaction_time_s=0.1,
    intrusion_m=0.0,
    human_uncertainty_m=0.03,
    robot_uncertainty_m=0.01,
)


@given(st.floats(0.05, 5.0), st.floats(0.0, 2.0))
def test_ssm_limit_makes_the_protective_distance_equal_the_separation(sep, vh):
    # ISO/TS 15066 eq. 1-2: S_p = vh Tr + vh v/a + v Tr + v^2/(2a) + C + Zd + Zr.
    v = ssm_speed_limit(sep, vh, **SSM)
    a, tr = SSM["max_decel_m_s2"], SSM["reaction_time_s"]
    s_p = vh * tr + vh * v / a + v * tr + v**2 / (2 * a) + 0.04
    if v > 0:
        assert s_p == pytest.approx(sep, rel=1e-9, abs=1e-12)
    else:
        assert s_p >= sep - 1e-12
    assert ssm_speed_limit(sep + 0.01, vh, **SSM) >= v  # farther: never slower


def test_point_limits_take_the_larger_of_ssm_and_pfl():
    params = SafetyParams(**SSM, contact="quasi_static", contact_area_cm2=None, robot_mass_kg=16.0)
    pfl = pfl_speed_limit(HANDS, 16.0, "quasi_static")
    hand = HumanPoint(np.array([1.0, 0.0, 0.0]), np.zeros(3), 0.05, HANDS)
    pts = np.array([[0.0, 0.0, 0.0], [0.96, 0.0, 0.0], [1.0, 0.0, 0.0]])
    lim = point_limits(pts, np.array([0.05, 0.0, 0.0]), [hand], params)
    np.testing.assert_allclose(lim.separation_m, [0.9, 0.0, 0.0], atol=1e-15)
    assert lim.v_max_m_s[0] == pytest.approx(ssm_speed_limit(0.9, 0.0, **SSM))
    assert lim.v_max_m_s[1] == lim.v_max_m_s[2] == pytest.approx(pfl)
    np.testing.assert_allclose(lim.directions[0], [1, 0, 0])
    np.testing.assert_array_equal(lim.directions[1:], 0.0)  # touching: in contact
    vel = np.array([[0.3, 0.4, 0.0], [-0.2, 0.0, 0.0], [0.3, 0.0, 0.4]])
    np.testing.assert_allclose(speeds_towards(lim.directions, vel), [0.3, 0.2, 0.5])


# ---- the LP --------------------------------------------------------------------------
N = 6
QD_MAX = np.full(N, 2.0)
QDD_MAX = np.full(N, 3.0)
DT = 0.002


def test_alpha_hand_made_cases():
    qd = np.zeros(N)
    small = np.full(N, 0.001)
    # Nothing binds: alpha = 1.
    assert (
        velocity_scaling(np.array([0.1]), np.array([1.0]), small, small, QD_MAX, QDD_MAX, DT) == 1.0
    )
    # ISO binds: 0.5 / 2.0.
    b = np.full(N, 0.004)
    assert velocity_scaling(np.array([2.0]), np.array([0.5]), b, b, QD_MAX, QDD_MAX, DT) == 0.25
    # Moving away from the person (J_r q_dot_adm < 0) never binds.
    assert velocity_scaling(np.array([-2.0]), np.array([0.0]), b, b, QD_MAX, QDD_MAX, DT) == 1.0
    # Acceleration binds: from rest, |b alpha| <= 3 * 0.002 with b = 0.012 -> 0.5.
    b = np.zeros(N)
    b[2] = 0.012
    assert velocity_scaling(np.zeros(0), np.zeros(0), b, qd, QD_MAX, QDD_MAX, DT) == 0.5
    # Joint speed binds: 2.0 / 4.0, acceleration satisfied since q_dot is already 2.0.
    b = np.zeros(N)
    b[0], qd2 = 4.0, np.zeros(N)
    qd2[0] = 2.0
    assert velocity_scaling(np.zeros(0), np.zeros(0), b, qd2, QD_MAX, QDD_MAX, DT) == 0.5


def test_alpha_infeasible_prefers_iso_and_speed_limits():
    # Joint 0 runs at 1.0 rad/s, the person requires alpha <= 0.2 (v = 0.1 m/s, J_r q_dot_adm
    # = 0.5): with b = 1 the acceleration bound needs alpha >= 1 - 0.006 = 0.994.
    b = np.zeros(N)
    b[0] = 1.0
    qd = np.zeros(N)
    qd[0] = 1.0
    res = velocity_scaling_detail(np.array([0.5]), np.array([0.1]), b, qd, QD_MAX, QDD_MAX, DT)
    assert res == (0.2, False) or (res.alpha == pytest.approx(0.2) and not res.feasible)
    assert (
        velocity_scaling_linprog(np.array([0.5]), np.array([0.1]), b, qd, QD_MAX, QDD_MAX, DT)
        is None
    )


def test_alpha_non_finite_input_stops():
    b = np.full(N, 0.001)
    for bad in (np.nan, np.inf):
        v = np.array([bad])
        res = velocity_scaling_detail(np.array([0.1]), v, b, b, QD_MAX, QDD_MAX, DT)
        assert (res.alpha, res.feasible) == (0.0, False)


def test_alpha_rejects_a_negative_limit():
    b = np.full(N, 0.001)
    with pytest.raises(ValueError):
        velocity_scaling(np.array([0.1]), np.array([-0.1]), b, b, QD_MAX, QDD_MAX, DT)


def _excess(b, qd, acc, alpha):
    """Worst normalised acceleration excess over the joints with b != 0."""
    nz = b != 0
    return float(np.max((np.abs(b[nz] * alpha - qd[nz]) - acc[nz]) / acc[nz]))


def _minimax_linprog(a, v, b, qd, qd_max, acc):
    """min t over (alpha, t): hard constraints, |b alpha - qd| <= acc (1 + t), b != 0."""
    nz = b != 0
    bz, qz, az = b[nz], qd[nz], acc[nz]
    rows = [np.c_[a, np.zeros(a.size)], np.c_[np.abs(b), np.zeros(N)]]
    rhs = [v, qd_max]
    rows += [np.c_[bz, -az], np.c_[-bz, -az]]
    rhs += [qz + az, az - qz]
    res = linprog(
        c=[0.0, 1.0],
        A_ub=np.vstack(rows),
        b_ub=np.concatenate(rhs),
        bounds=[(0.0, 1.0), (None, None)],
        method="highs",
    )
    assert res.status == 0
    return res.fun


lp_case = st.tuples(
    st.integers(0, 8),  # robot points
    st.integers(0, 2**32 - 1),  # seed
    st.sampled_from([0.0, 0.05, 0.5, 3.0]),  # scale of the current speed relative to the command
)


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(lp_case)
def test_alpha_equals_a_generic_lp_solver(case):
    m, seed, mix = case
    rng = np.random.default_rng(seed)
    b = rng.normal(0, rng.choice([0.01, 0.3, 3.0]), N)
    b[rng.random(N) < 0.1] = 0.0
    qd = b * rng.uniform(0, 1.2) + rng.normal(0, 0.02, N) * mix
    a = rng.normal(0, 0.5, m)
    v = rng.uniform(0, 1.0, m) * (rng.random(m) > 0.1)
    qd_max = rng.uniform(0.5, 3.2, N)
    qdd_max = rng.uniform(0.5, 10.0, N)
    res = velocity_scaling_detail(a, v, b, qd, qd_max, qdd_max, DT)
    ref = velocity_scaling_linprog(a, v, b, qd, qd_max, qdd_max, DT)
    acc = qdd_max * DT
    # Hard constraints always hold at the returned alpha.
    assert 0.0 <= res.alpha <= 1.0
    assert np.all(a * res.alpha <= v + 1e-12)
    assert np.all(np.abs(b * res.alpha) <= qd_max + 1e-12)
    if res.feasible:
        assert ref is not None
        assert res.alpha == pytest.approx(ref, abs=1e-7)
        assert np.all(np.abs(b * res.alpha - qd) <= acc + 1e-12)
    elif ref is not None and np.any(b != 0):
        # Only the borderline: linprog accepts within its feasibility tolerance.
        assert _excess(b, qd, acc, ref) <= 1e-6
    if not res.feasible and np.any(b != 0) and _excess(b, qd, acc, res.alpha) > 1e-9:
        # The documented safe choice: least worst acceleration excess under hard limits.
        best = _minimax_linprog(a, v, b, qd, qd_max, acc)
        assert _excess(b, qd, acc, res.alpha) == pytest.approx(best, abs=1e-7)


def test_every_human_point_limits_the_motion_towards_it():
    """The review's failing case: two human points, the robot point moving at 1 m/s
    straight at the second (the less restrictive) one. Keeping only the first one's
    direction left that motion unbounded; every pair is a row, so alpha caps it."""
    params = SafetyParams(**SSM, contact="quasi_static", contact_area_cm2=None, robot_mass_kg=16.0)
    near = HumanPoint(np.array([0.2, 0.0, 0.0]), np.zeros(3), 0.05, HANDS, 0.3)
    far = HumanPoint(np.array([0.0, 0.35, 0.0]), np.zeros(3), 0.05, HANDS, 0.3)
    pts = np.zeros((1, 3))
    lim = point_limits(pts, np.zeros(1), [near, far], params)
    np.testing.assert_array_equal(lim.robot_index, [0, 0])
    v_far = lim.v_max_m_s[1]
    assert 0.3 < v_far < 1.0  # SSM at 0.30 m: less restrictive than the near point
    vel = np.array([[0.0, 1.0, 0.0]])
    toward = speeds_towards(lim.directions, vel[lim.robot_index])
    np.testing.assert_allclose(toward, [0.0, 1.0], atol=1e-15)
    qdot_adm = np.array([1.0])  # one joint moving the point at 1 m/s
    alpha = velocity_scaling(toward, lim.v_max_m_s, qdot_adm, qdot_adm, 10.0, 1e6, DT)
    assert alpha == pytest.approx(v_far)


@settings(max_examples=100, deadline=None)
@given(st.integers(0, 2**32 - 1), st.booleans())
def test_capsule_rows_of_points_equal_the_array_ones(seed, touching):
    """`controller.capsules.pair_rows` (the controller's floats) on zero-length capsules
    and sphere parts gives `point_limits`'s directions and separations."""
    from controller.capsules import PersonPart, RobotCapsule, pair_rows

    rng = np.random.default_rng(seed)
    params = SafetyParams(contact="quasi_static", contact_area_cm2=None, robot_mass_kg=15.8, **SSM)
    pts = rng.normal(0, 0.4, (7, 3))
    radii = rng.uniform(0, 0.08, 7)
    hand, vel = rng.normal(0, 0.4, 3), rng.normal(0, 0.6, 3)
    if touching:
        pts[3] = hand  # a point at the hand: no direction, speed bounded in all of them
    ref = point_limits(pts, radii, [HumanPoint(hand, vel, 0.05, HANDS, 0.672)], params)
    caps = [RobotCapsule(str(i), 1, (0, 0, 0), (0, 0, 0), float(r)) for i, r in enumerate(radii)]
    ends = [(tuple(p), tuple(p)) for p in pts.tolist()]
    rows = pair_rows(
        caps, ends, [PersonPart("hand", (0,), 0.05, "h", 0.672)], [tuple(hand)], [tuple(vel)]
    )
    np.testing.assert_allclose([r.direction for r in rows], ref.directions, atol=1e-12)
    np.testing.assert_allclose([r.separation_m for r in rows], ref.separation_m, atol=1e-12)
    # The person's speed towards each point, widened by the spread of the normal:
    # max(-n . u, 0) + (r_p + r_h) / |h - p| |u| (contact: 0).
    dist = np.linalg.norm(hand[None, :] - pts, axis=1)
    spread = (radii + 0.05) / np.maximum(dist, 1e-12)
    v_h = np.maximum(-(ref.directions @ vel), 0.0) + spread * np.linalg.norm(vel)
    v_h[~ref.directions.any(axis=1)] = 0.0
    np.testing.assert_allclose([r.human_speed_m_s for r in rows], v_h, atol=1e-12)


def test_ssm_with_the_arms_stopping_limits_takes_the_larger_stop():
    """The pendant's Stopping Time Limit 0.3 s and Stopping Distance Limit 0.2 m, plus the
    UR e-Series tolerances (50 ms, 40 mm): T_s = 0.35 s, S_s >= 0.24 m. Worked by hand
    with eq. 1 (S_p = v_h (T_r + T_s) + v_r T_r + S_s + C + Z_d + Z_r), T_r = 0.1 s,
    C + Z_d + Z_r = 0.04 m, the joint-limited stop T_s = 0.2 s (S_s = v_r 0.1 s):

    - S = 0.6 m, v_h = 0: own (0.6 - 0.04) / (0.1 + 0.1) = 2.8; limits (0.6 - 0.04 -
      0.24) / 0.1 = 3.2: 2.8 m/s.
    - S = 0.4 m, v_h = 0: own 1.8; limits (0.4 - 0.04 - 0.24) / 0.1 = 1.2 m/s.
    - S = 0.6 m, v_h = 0.5: the person moves on for 0.35 s: own (0.6 - 0.04 - 0.5 (0.1 +
      0.35)) / 0.2 = 1.675; limits (0.6 - 0.04 - 0.5 x 0.45 - 0.24) / 0.1 = 0.95 m/s.
    - S = 0.25 m: (0.25 - 0.04 - 0.24) < 0: 0.
    """
    from controller.config import ControllerConfig
    from controller.handover import HandoverController
    from controller.safety import ssm_limit
    from handover_core.config import parse_config

    cfg = parse_config(
        ControllerConfig, {"safety": {"stopping_limits": {"time_s": 0.3, "distance_m": 0.2}}}
    )
    lim = cfg.safety.stopping_limits
    assert (lim.time_tolerance_s, lim.distance_tolerance_m) == (0.05, 0.04)
    p = HandoverController(cfg, _NeverOpens()).safety
    assert p.stop_time_limit_s == pytest.approx(0.35) and p.stop_distance_limit_m == pytest.approx(
        0.24
    )
    p = SafetyParams(
        **SSM,
        contact="quasi_static",
        contact_area_cm2=None,
        robot_mass_kg=16.0,
        stop_time_limit_s=0.35,
        stop_distance_limit_m=0.24,
    )
    assert ssm_limit(p, "joint_limits", 0.6, 0.0, 0.2) == pytest.approx(2.8)
    assert ssm_limit(p, "joint_limits", 0.4, 0.0, 0.2) == pytest.approx(1.2)
    assert ssm_limit(p, "joint_limits", 0.6, 0.5, 0.2) == pytest.approx(0.95)
    assert ssm_limit(p, "joint_limits", 0.25, 0.0, 0.2) == 0.0
    # Without the limits: the stopping model alone.
    own = SafetyParams(**SSM, contact="quasi_static", contact_area_cm2=None, robot_mass_kg=16.0)
    assert ssm_limit(own, "joint_limits", 0.4, 0.0, 0.2) == pytest.approx(1.8)


class _NeverOpens:
    probability = 0.0

    def reset(self) -> None: ...

    def push(self, wrench) -> bool:
        return False
