"""The safety layer of Algorithm 1 (`controller.safety_layer.SafetyLayer`): the LP's
ISO rows and their limits, the fallback while the person is not tracked, alpha and the
scaled command, against hand-worked values and the functions they are built from."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controller.capsules import RobotCapsule, capsule_ends, pair_rows, row_speed
from controller.config import ControllerConfig
from controller.safety import (
    ISO_TS_15066_BODY_REGIONS,
    pfl_speed_limit,
    ssm_speed_limit_stop_time,
    velocity_scaling_values,
)
from controller.safety_layer import SafetyLayer
from handover_core.config import parse_config
from handover_robot.kinematics import Kinematics, twist_sums
from handover_robot.robot import ROBOTIQ_2F85, UR10E

CFG = ControllerConfig()
KIN = Kinematics(UR10E)
Q0 = list(CFG.sequence.home_q_rad)


def _person_near(q: list[float], dx: tuple[float, float, float]) -> list[tuple[float, ...]]:
    """A hand `dx` from the tool point at `q` and the body behind it."""
    tool = np.asarray(KIN.fk(np.asarray(q))[:3, 3]) + np.asarray(dx)
    away = np.array([tool[0], tool[1], 0.0]) / np.hypot(tool[0], tool[1])
    up = np.array([0.0, 0.0, 1.0])
    offsets = [(0.0, 0.0), (0.08, 0.0), (0.34, 0.0), (0.55, 0.15), (0.6, 0.4), (0.7, 0.1)]
    pts = [tuple(tool + a * away + b * up) for a, b in offsets]
    return [*pts, tuple(tool + 0.7 * away - 0.4 * up)]


def test_the_lp_limits_are_the_configs_as_floats():
    layer = SafetyLayer(CFG, UR10E, ROBOTIQ_2F85)
    qd = np.asarray(UR10E.qd_max_rad_s) * CFG.limits.qd_fraction
    assert layer.qd_max == qd.tolist() and all(type(x) is float for x in layer.qd_max)
    assert layer.accel_step == (np.asarray(CFG.limits.qdd_max_rad_s2) * CFG.dt_s).tolist()
    assert layer.speed_keep == 1.0 - CFG.safety.speed_margin
    assert len(layer.capsules) == UR10E.n_joints + len(CFG.safety.tool_capsules)
    assert [p.name for p in layer.parts] == [p.name for p in CFG.safety.person_parts]


def test_the_fallback_is_the_smallest_pfl_speed_of_the_reachable_regions():
    layer = SafetyLayer(CFG, UR10E, ROBOTIQ_2F85)
    m_r = layer.params.robot_mass_kg
    every = min(
        pfl_speed_limit(r, m_r, "quasi_static", CFG.safety.tool_contact_area_cm2)
        for r in ISO_TS_15066_BODY_REGIONS.values()
    )
    assert layer.fallback_m_s == every
    cfg = parse_config(
        ControllerConfig, {"safety": {"fallback_regions": ["chest", "thighs_and_knees"]}}
    )
    some = SafetyLayer(cfg, UR10E, ROBOTIQ_2F85)
    assert some.fallback_m_s == min(
        some.pfl(ISO_TS_15066_BODY_REGIONS[r], None) for r in ("chest", "thighs_and_knees")
    )
    assert some.fallback_m_s > every
    # Not tracked: both ends of every capsule, in any direction, at the fallback speed.
    frames = KIN.chain(Q0)
    specs, v_max = layer.rows(frames, [0.0] * 6, None, [], 0.0)
    assert len(specs) == 2 * len(layer.capsules) and set(v_max) == {every}
    assert all(d == (0.0, 0.0, 0.0) and part == -1 for _, part, d, *_ in specs)


def test_the_person_approaches_at_the_speed_floor_at_least():
    """A person standing still, their speed not measured: SSM takes them to approach at
    ISO 13855's K (1.6 m/s); measured, at 0. Each row's limit by hand: max(SSM (clause
    5.5.4, eq. 1 with a linear stop; the arm at rest: T_s one period), the part's PFL)."""
    layer = SafetyLayer(CFG, UR10E, ROBOTIQ_2F85)
    frames = KIN.chain(Q0)
    person = _person_near(Q0, (0.3, 0.3, 0.0))
    still = [(0.0, 0.0, 0.0)] * len(person)
    rows = pair_rows(
        layer.capsules, capsule_ends(layer.capsules, frames), layer.parts, person, still
    )
    margin = 0.0 + 0.03 + 0.01  # C + Z_d + Z_r
    tr = CFG.reaction_time_s

    def by_hand(vh: float) -> list[float]:
        return [
            max(
                ssm_speed_limit_stop_time(r.separation_m, vh, CFG.dt_s, tr, margin),
                layer.parts[r.part].pfl_m_s,
            )
            for r in rows
        ]

    _, v_floor = layer.rows(frames, [0.0] * 6, person, still, 1.6)
    _, v_meas = layer.rows(frames, [0.0] * 6, person, still, 0.0)
    np.testing.assert_allclose(v_floor, by_hand(1.6), rtol=1e-12)
    np.testing.assert_allclose(v_meas, by_hand(0.0), rtol=1e-12)
    pairs = list(zip(v_floor, v_meas, strict=True))
    assert all(lo <= hi for lo, hi in pairs) and any(lo < hi for lo, hi in pairs)


@pytest.mark.parametrize("method", ["scale", "scale_reference"])
def test_the_scaled_command_and_its_check_follow_from_the_rows(method):
    """u = alpha q_dot_adm with alpha from the LP against (1 - margin) v_max; the
    commanded speeds are alpha times the command's; the worst measured excess is the
    first of the largest."""
    layer = SafetyLayer(CFG, UR10E, ROBOTIQ_2F85)
    rng = np.random.default_rng(3)
    q = (np.asarray(Q0) + rng.normal(0.0, 0.2, 6)).tolist()
    frames = KIN.chain(q)
    person = _person_near(q, (0.15, 0.1, 0.05))
    vel = [tuple(rng.normal(0.0, 0.3, 3)) for _ in person]
    qdot_adm = rng.uniform(-0.8, 0.8, 6).tolist()
    qdot = (0.7 * np.asarray(qdot_adm)).tolist()
    sums_adm, sums_meas = twist_sums(frames, qdot_adm), twist_sums(frames, qdot)
    got = getattr(layer, method)(q, qdot, qdot_adm, person, vel, 0.0)

    specs, v_max = layer.rows(frames, qdot, person, vel, 0.0, (sums_adm, sums_meas))
    assert got.v_max_m_s == v_max
    link = [layer.capsules[c].link for c, *_ in specs]
    rows = list(zip(specs, link, strict=True))
    adm = [row_speed(d, r, sums_adm[k], p, sp) for (_, _, d, p, r, sp), k in rows]
    meas = [row_speed(d, r, sums_meas[k], p, sp) for (_, _, d, p, r, sp), k in rows]
    alpha, feasible = velocity_scaling_values(
        adm, [v * layer.speed_keep for v in v_max], qdot_adm, qdot, layer.qd_max, layer.accel_step
    )
    assert (got.alpha, got.feasible) == (alpha, feasible) and 0.0 <= alpha < 1.0
    assert got.u == [alpha * x for x in qdot_adm]
    assert got.v_cmd_toward_m_s == [alpha * a for a in adm]
    assert got.v_meas_toward_m_s == meas
    excess = [m - v for m, v in zip(meas, v_max, strict=True)]
    assert got.iso_excess_m_s == max(excess) and got.iso_point == excess.index(max(excess))
    assert got.cmd_excess_m_s == max(alpha * a - v for a, v in zip(adm, v_max, strict=True))


@pytest.mark.parametrize("method", ["scale", "scale_reference"])
def test_with_no_row_nothing_is_checked(method):
    """A person far away with every pair pruned: alpha is the joint limits' alone, and no
    excess is reported."""
    layer = SafetyLayer(CFG, UR10E, ROBOTIQ_2F85)
    person = [(30.0 + k, 0.0, 0.0) for k in range(7)]
    still = [(0.0, 0.0, 0.0)] * 7
    qdot_adm = [0.01] * 6  # the arm moving so already: no acceleration limit
    got = getattr(layer, method)(list(Q0), qdot_adm, qdot_adm, person, still, 0.0)
    assert got.v_max_m_s == [] and got.iso_point == -1
    assert got.iso_excess_m_s == -math.inf and got.cmd_excess_m_s == -math.inf
    assert got.alpha == 1.0 and got.u == qdot_adm


def test_the_rows_for_several_parts_worked_by_hand():
    """The production path (`SafetyLayer.rows` over `pair_rows`) for one robot
    point and three of the person's parts, every limit worked by hand.

    The robot: a point capsule of radius 0.05 m at the base's origin, at rest (T_s = one
    period, 2 ms). T_r = 0.1 + 0.02 + 0.002 + 0.016 = 0.138 s; C + Z_d + Z_r = 0.04 m.
    SSM (clause 5.5.4, eq. 1, a linear stop): v = (S - 0.04 - v_h (T_r + T_s)) / (T_r +
    T_s / 2), T_r + T_s = 0.140 s, T_r + T_s / 2 = 0.139 s.

    - hand, a sphere of 0.11 m at (0.5, 0, 0) coming at 0.2 m/s along -x: S = 0.5 - 0.16
      = 0.34 m, n = +x, v_h = 0.2 + (0.16 / 0.5) 0.2 = 0.264 m/s (the spread of the
      normal): v = (0.30 - 0.03696) / 0.139 = 1.892374 m/s;
    - forearm, wrist (0, 3, 0) to elbow (0, 0.4, 0), radius 0.05 m, still: S = 0.4 - 0.10
      = 0.30 m, n = +y: v = 0.26 / 0.139 = 1.870504 m/s;
    - upper arm, elbow to shoulder (0, 0.4, 0.3), radius 0.06 m, still: S = 0.4 - 0.11 =
      0.29 m, n = +y: v = 0.25 / 0.139 = 1.798561 m/s.
    """
    cfg = CFG
    assert cfg.reaction_time_s == pytest.approx(0.138)
    layer = SafetyLayer(cfg, UR10E, ROBOTIQ_2F85)
    layer.capsules = [RobotCapsule("point", 0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.05)]
    person = [
        (0.5, 0.0, 0.0),  # hand
        (0.0, 3.0, 0.0),  # wrist
        (0.0, 0.4, 0.0),  # elbow
        (0.0, 0.4, 0.3),  # shoulder
        (3.0, 0.0, 0.0),  # head
        (-3.0, 0.0, 0.0),  # chest
        (-3.0, 0.0, -1.0),  # pelvis
    ]
    vel = [(-0.2, 0.0, 0.0)] + [(0.0, 0.0, 0.0)] * 6
    frames = Kinematics(UR10E).chain([0.0] * 6)
    specs, v_max = layer.rows(frames, [0.0] * 6, person, vel, 0.0)  # a measured speed
    by_part = {
        layer.parts[part].name: (d, vm)
        for (_, part, d, _, _, _), vm in zip(specs, v_max, strict=True)
    }
    expected = {
        "hand": ((1.0, 0.0, 0.0), 1.892374),
        "forearm": ((0.0, 1.0, 0.0), 1.870504),
        "upper_arm": ((0.0, 1.0, 0.0), 1.798561),
    }
    for name, (direction, v) in expected.items():
        got_d, got_v = by_part[name]
        assert got_d == pytest.approx(direction, abs=1e-12)
        assert got_v == pytest.approx(v, abs=1e-6)


def test_pfl_on_the_relative_speed_leaves_the_arm_what_the_person_does_not_take():
    """`safety.pfl_on_relative_speed`: near the hand, where SSM allows nothing, the arm's
    limit is the hand's PFL speed less the hand's speed towards it (Annex A: PFL bounds
    the relative speed).

    The robot point (radius 0.05 m) at the origin, the hand's sphere (0.11 m) at 0.18 m
    along +x, coming at 0.2 m/s: S = 0.02 m < C + Z_d + Z_r, SSM 0; v_h = 0.2 + (0.16 /
    0.18) 0.2 = 0.377778 m/s. The hand's PFL speed: a fingertip's 0.5 cm² at 190 N/cm²
    caps 140 N at 95 N (Table A.2), mu = 1 / (1 / m_R + 1 / 0.6 kg) with m_R = 29.104 /
    2 + 0.925 + 0.3 kg (eq. A.6), k = 75 N/mm (Table A.3): 95 / sqrt(mu 75000).
    """
    m_r = 29.104 / 2 + 0.925 + 0.3
    mu = 1.0 / (1.0 / m_r + 1.0 / 0.6)
    pfl_hand = 95.0 / math.sqrt(mu * 75e3)
    v_h = 0.2 + (0.16 / 0.18) * 0.2
    person = [(0.18, 0.0, 0.0), (0.0, 3.0, 0.0), (0.0, 3.2, 0.0), (0.0, 3.2, 0.3)]
    person += [(3.0, 0.0, 0.0), (-3.0, 0.0, 0.0), (-3.0, 0.0, -1.0)]

    def hand_limit(relative: bool) -> float:
        cfg = parse_config(ControllerConfig, {"safety": {"pfl_on_relative_speed": relative}})
        layer = SafetyLayer(cfg, UR10E, ROBOTIQ_2F85)
        layer.capsules = [RobotCapsule("point", 0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.05)]
        vel = [(-0.2, 0.0, 0.0)] + [(0.0, 0.0, 0.0)] * 6
        frames = Kinematics(UR10E).chain([0.0] * 6)
        specs, v_max = layer.rows(frames, [0.0] * 6, person, vel, 0.0)
        hand = [vm for (_, part, *_), vm in zip(specs, v_max, strict=True) if part == 0]
        assert len(hand) == 1
        return hand[0]

    assert hand_limit(False) == pytest.approx(pfl_hand, rel=1e-3)
    assert hand_limit(True) == pytest.approx(pfl_hand - v_h, rel=1e-3)
    assert 0.07 < pfl_hand - v_h < 0.09
