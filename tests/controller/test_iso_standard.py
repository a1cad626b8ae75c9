"""ISO/TS 15066 formulas and tables of `controller.safety`, checked against the standard.

Every expected number here comes from ISO/TS 15066:2016 or from hand arithmetic (shown in
the comments), never from the module's own functions or table.
"""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from controller.safety import (
    ISO_TS_15066_BODY_REGIONS,
    pfl_speed_limit,
    robot_effective_mass,
    ssm_speed_limit,
)

# ISO/TS 15066:2016 Annex A. Table A.2: quasi-static permissible force (N), transient
# multiplier (None: transient contact not permitted), and the lowest quasi-static
# permissible pressure (N/cm²) among the region's body locations. Table A.3: effective
# mass m_H (kg) and effective spring constant k (N/mm).
STANDARD: dict[str, tuple[float, float | None, float, float, float]] = {
    "skull_and_forehead": (130, None, 110, 4.4, 150),  # temple 110, mid-forehead 130
    "face": (65, None, 110, 4.4, 75),  # masticatory muscle 110
    "neck": (150, 2, 140, 1.2, 50),  # neck muscle 140, seventh neck muscle 210
    "back_and_shoulders": (210, 2, 160, 40, 35),  # shoulder joint 160, 5th lumbar 210
    "chest": (140, 2, 120, 40, 25),  # sternum 120, pectoral muscle 170
    "abdomen": (110, 2, 140, 40, 10),
    "pelvis": (180, 2, 210, 40, 25),
    "upper_arms_and_elbows": (150, 2, 190, 3, 30),  # deltoid 190, humerus 220
    "lower_arms_and_wrists": (160, 2, 180, 2, 40),  # radial bone 190, muscle/nerve 180
    "hands_and_fingers": (140, 2, 190, 0.6, 75),  # back of non-dominant hand 190
    "thighs_and_knees": (220, 2, 220, 75, 50),  # thigh muscle 250, kneecap 220
    "lower_legs": (130, 2, 210, 75, 60),  # middle of shin 220, calf muscle 210
}

# Robot effective mass by ISO/TS 15066 eq. A.6, m_R = M/2 + m_L: M = 33.1 kg, m_L = 1.225 kg
# -> 16.55 + 1.225 = 17.775 kg. A light arm (5 kg) as a second case.
M_R_ARM = 33.1 / 2 + 1.225
ROBOT_MASSES_KG = (M_R_ARM, 5.0)


def test_table_region_names():
    """ISO/TS 15066 Table A.2/A.3: exactly the twelve body regions."""
    assert set(ISO_TS_15066_BODY_REGIONS) == set(STANDARD)
    assert all(r.name == name for name, r in ISO_TS_15066_BODY_REGIONS.items())


@pytest.mark.parametrize("name", sorted(STANDARD))
def test_table_values(name: str):
    """ISO/TS 15066 Table A.2 (force, multiplier, pressure) and Table A.3 (m_H, k)."""
    r = ISO_TS_15066_BODY_REGIONS[name]
    got = (
        r.force_quasi_static_n,
        r.transient_multiplier,
        r.pressure_quasi_static_n_per_cm2,
        r.effective_mass_kg,
        r.spring_constant_n_per_mm,
    )
    assert got == STANDARD[name]


def test_robot_effective_mass_eq_a6():
    """ISO/TS 15066 A.3.3 eq. A.6: m_R = M/2 + m_L; 33.1/2 + 1.225 = 17.775 kg."""
    assert robot_effective_mass(33.1, 1.225) == pytest.approx(17.775, rel=1e-12)
    assert robot_effective_mass(0.0, 2.0) == pytest.approx(2.0, rel=1e-12)


def expected_pfl(name: str, m_r: float, contact: str, area_cm2: float | None) -> float:
    """ISO/TS 15066 Annex A.3 from the literal table: E = F²/(2k) = ½ μ v², so
    v = F / sqrt(μ k), μ = (1/m_R + 1/m_H)^-1, F = min(F_max, p_max A) where A is given;
    transient: F and p times the Table A.2 multiplier; not permitted -> 0."""
    force, mult, pressure, m_h, k_n_per_mm = STANDARD[name]
    if contact == "transient":
        if mult is None:
            return 0.0
        force, pressure = force * mult, pressure * mult
    if area_cm2 is not None:
        force = min(force, pressure * area_cm2)
    mu = 1.0 / (1.0 / m_r + 1.0 / m_h)
    return force / math.sqrt(mu * k_n_per_mm * 1000.0)


@pytest.mark.parametrize("name", sorted(STANDARD))
def test_pfl_all_regions(name: str):
    """ISO/TS 15066 Annex A.3 (eq. A.2-A.5) with Table A.2/A.3, every region in every case:
    both contacts (a transient one not permitted for the head), two robot masses, no
    contact area and areas where the pressure caps the force or does not."""
    for m_r in ROBOT_MASSES_KG:
        for contact in ("quasi_static", "transient"):
            for area_cm2 in (None, 0.5, 1.0, 2.0):
                got = pfl_speed_limit(ISO_TS_15066_BODY_REGIONS[name], m_r, contact, area_cm2)
                want = expected_pfl(name, m_r, contact, area_cm2)
                assert got == pytest.approx(want, rel=1e-12), (m_r, contact, area_cm2)


def test_pfl_hands_worked_example():
    """ISO/TS 15066 A.3, hands (F = 140 N, m_H = 0.6 kg, k = 75 N/mm), m_R = 20 kg.

    μ = 1/(1/20 + 1/0.6) = 1/(103/60) = 60/103 = 0.582524 kg; μ k = 4.5e6/103 = 43689.32;
    sqrt = 209.020; v = 140 / 209.020 = 0.669793 m/s.
    """
    hands = ISO_TS_15066_BODY_REGIONS["hands_and_fingers"]
    assert pfl_speed_limit(hands, 20.0, "quasi_static") == pytest.approx(0.669793, rel=1e-3)


def test_pfl_hands_pressure_limited():
    """ISO/TS 15066 Table A.2 pressure cap: hands at A = 0.5 cm², m_R = 20 kg.

    F = min(140, 190 · 0.5) = 95 N; v = 95 / 209.020 = 0.454502 m/s.
    """
    hands = ISO_TS_15066_BODY_REGIONS["hands_and_fingers"]
    got = pfl_speed_limit(hands, 20.0, "quasi_static", 0.5)
    assert got == pytest.approx(0.454502, rel=1e-3)


def test_pfl_chest_transient():
    """ISO/TS 15066 Table A.2 transient (x2): chest, F = 2 · 140 = 280 N, m_R = 17.775 kg.

    μ = 17.775 · 40 / 57.775 = 12.30636 kg; k = 25000 N/m; μ k = 307659.0;
    sqrt = 554.670; v = 280 / 554.670 = 0.504804 m/s (quasi-static: half, 0.252402).
    """
    chest = ISO_TS_15066_BODY_REGIONS["chest"]
    assert pfl_speed_limit(chest, 17.775, "transient") == pytest.approx(0.504804, rel=1e-3)
    assert pfl_speed_limit(chest, 17.775, "quasi_static") == pytest.approx(0.252402, rel=1e-3)


def test_pfl_lower_arm_transient_with_area():
    """ISO/TS 15066 Table A.2: lower arm, transient, A = 1 cm², m_R = 17.775 kg.

    F = min(2 · 160, 2 · 180 · 1) = 320 N; μ = 17.775 · 2 / 19.775 = 1.797724 kg;
    μ k = 1.797724 · 40000 = 71908.98; sqrt = 268.158; v = 320 / 268.158 = 1.193324 m/s.
    """
    arm = ISO_TS_15066_BODY_REGIONS["lower_arms_and_wrists"]
    assert pfl_speed_limit(arm, 17.775, "transient", 1.0) == pytest.approx(1.193324, rel=1e-3)


@pytest.mark.parametrize("name", ["skull_and_forehead", "face"])
def test_pfl_head_transient_not_permitted(name: str):
    """ISO/TS 15066 Table A.2: no transient contact permitted with skull/forehead, face."""
    assert pfl_speed_limit(ISO_TS_15066_BODY_REGIONS[name], 17.775, "transient") == 0.0
    assert pfl_speed_limit(ISO_TS_15066_BODY_REGIONS[name], 17.775, "transient", 1.0) == 0.0


def protective_separation(
    v_r: float, v_h: float, a: float, t_r: float, c: float, z_d: float, z_r: float
) -> float:
    """ISO/TS 15066 clause 5.5.4 eq. 1-2 with a constant deceleration a:
    S_p = v_h (T_r + T_s) + v_r T_r + B + C + Z_d + Z_r, T_s = v_r/a, B = v_r²/(2a)."""
    t_s = v_r / a
    return v_h * (t_r + t_s) + v_r * t_r + v_r**2 / (2 * a) + c + z_d + z_r


# Worked by hand: v_r²/(2a) + v_r (T_r + v_h/a) + v_h T_r + C + Z_d + Z_r - S = 0.
#  (1) S = 1.085, v_h = 1.6, a = 4, T_r = 0.1, C = 0.2, Z_d = Z_r = 0.05:
#      v²/8 + 0.5 v + 0.16 + 0.3 - 1.085 = 0 -> v² + 4v - 5 = 0 -> (v+5)(v-1) = 0 -> v = 1.
#  (2) as (1) with S = 1.0: v² + 4v - 4.32 = 0 -> v = (-4 + sqrt(33.28))/2
#      = (-4 + 5.7688820)/2 = 0.8844410.
#  (3) S = 0.5, v_h = 0, a = 2, T_r = 0.2, C = 0.05, Z_d = 0.03, Z_r = 0.02:
#      v²/4 + 0.2 v + 0.1 - 0.5 = 0 -> v² + 0.8 v - 1.6 = 0 -> v = (-0.8 + sqrt(7.04))/2
#      = (-0.8 + 2.6532998)/2 = 0.9266499.
@pytest.mark.parametrize(
    ("args", "expected"),
    [
        ((1.085, 1.6, 4.0, 0.1, 0.2, 0.05, 0.05), 1.0),
        ((1.0, 1.6, 4.0, 0.1, 0.2, 0.05, 0.05), 0.8844410),
        ((0.5, 0.0, 2.0, 0.2, 0.05, 0.03, 0.02), 0.9266499),
    ],
)
def test_ssm_worked_examples(args: tuple[float, ...], expected: float):
    """ISO/TS 15066 clause 5.5.4: S_p(v_r) = S solved for v_r, by hand."""
    assert ssm_speed_limit(*args) == pytest.approx(expected, rel=1e-6)


def test_ssm_person_moving_away_counts_as_standing():
    """ISO/TS 15066 clause 5.5.4: v_h is the speed towards the robot; moving away -> 0.
    Example (3) with v_h = -0.5 gives example (3)'s 0.9266499."""
    got = ssm_speed_limit(0.5, -0.5, 2.0, 0.2, 0.05, 0.03, 0.02)
    assert got == pytest.approx(0.9266499, rel=1e-6)


@pytest.mark.parametrize("separation_m", [0.0, 0.2, 0.4, 0.46])
def test_ssm_inside_margin_is_zero(separation_m: float):
    """ISO/TS 15066 clause 5.5.4: S <= S_p(0) = v_h T_r + C + Z_d + Z_r -> the robot must
    stand still. Example (1)'s parameters: S_p(0) = 0.16 + 0.3 = 0.46 m."""
    assert ssm_speed_limit(separation_m, 1.6, 4.0, 0.1, 0.2, 0.05, 0.05) == 0.0


@given(
    separation=st.floats(0.0, 5.0),
    v_h=st.floats(-2.0, 2.5),
    a=st.floats(0.5, 10.0),
    t_r=st.floats(0.0, 0.5),
    c=st.floats(0.0, 0.3),
    z_d=st.floats(0.0, 0.1),
    z_r=st.floats(0.0, 0.1),
)
def test_ssm_plug_back(
    separation: float, v_h: float, a: float, t_r: float, c: float, z_d: float, z_r: float
):
    """ISO/TS 15066 clause 5.5.4: S_p(v_SSM) = S where v_SSM > 0; else S <= S_p(0)."""
    v = ssm_speed_limit(separation, v_h, a, t_r, c, z_d, z_r)
    v_h = max(v_h, 0.0)
    assert v >= 0.0
    s_p = protective_separation(v, v_h, a, t_r, c, z_d, z_r)
    if v > 0.0:
        assert s_p == pytest.approx(separation, rel=1e-9, abs=1e-12)
    else:
        assert separation <= s_p + 1e-12
