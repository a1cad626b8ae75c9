"""The person's tracked points, their stamp and age rules, and their speed filter
(`controller.person.PersonTracker`)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from controller.config import ControllerConfig
from controller.person import PersonTracker
from handover_core.config import parse_config

CFG = ControllerConfig()
N_BODY = len(CFG.safety.tracked_points) - 1  # wrist, elbow, ... behind the hand


def _body(offset: float = 0.0) -> list[np.ndarray]:
    return [np.array([1.0 + offset, 0.1 * k, 0.5]) for k in range(N_BODY)]


def test_a_frame_counts_only_fresh_complete_and_not_from_the_future():
    tr = PersonTracker(CFG)
    hand = [0.8, 0.0, 0.4]
    skew, age = CFG.sequence.stamp_skew_max_s, CFG.sequence.tracking_max_age_s
    pts = tr.points(1.0, 1.0, hand, _body())
    assert pts == [(0.8, 0.0, 0.4)] + [(1.0, 0.1 * k, 0.5) for k in range(N_BODY)]
    assert all(type(x) is float for p in pts for x in p)
    assert tr.points(1.0, 1.0 - age, hand, _body()) is not None  # at the age: fresh
    assert tr.points(1.0, 1.0 - age - 1e-6, hand, _body()) is None and tr.why == "tracking_lost"
    assert tr.points(1.0, 1.0 + skew / 2, hand, _body()) is not None  # within the skew
    assert tr.points(1.0, 1.0 + skew + 1e-6, hand, _body()) is None
    assert tr.why == "tracking_future_stamp"
    assert tr.points(1.0, 1.0, None, _body()) is None and tr.why == "tracking_lost"
    assert tr.points(1.0, 1.0, hand, None) is None  # the body not tracked
    assert tr.points(1.0, 1.0, hand, _body()[:-1]) is None  # a point missing


def test_with_the_hand_alone_tracked_the_body_is_not_needed():
    part = {"name": "h", "points": ["hand"], "radius_m": 0.1, "body_region": "hands_and_fingers"}
    cfg = parse_config(
        ControllerConfig, {"safety": {"tracked_points": ["hand"], "person_parts": [part]}}
    )
    tr = PersonTracker(cfg)
    assert tr.points(0.0, 0.0, [0.5, 0.5, 0.5], None) == [(0.5, 0.5, 0.5)]
    assert tr.points(0.0, 0.0, [0.5, 0.5, 0.5], _body()) == [(0.5, 0.5, 0.5)]


def test_the_filter_starts_at_the_first_difference_then_smooths():
    """a = 1 at the first difference (no step from zero), then a = dt / (tau + dt)."""
    tr = PersonTracker(CFG)
    tau = CFG.safety.person_speed_filter_s
    tr.filter(0.0, [(0.0, 0.0, 0.0)])
    assert tr.velocities == [(0.0, 0.0, 0.0)] and tr.vel_t0_s is None
    tr.filter(0.01, [(0.01, 0.0, 0.0)])  # 1 m/s
    assert tr.velocities == [(0.01 / 0.01, 0.0, 0.0)] and tr.vel_t0_s == 0.0
    tr.filter(0.02, [(0.03, 0.0, 0.0)])  # 2 m/s over the next 10 ms
    a = 0.01 / (tau + 0.01)
    assert tr.velocities[0][0] == 1.0 + a * ((0.03 - 0.01) / (0.02 - 0.01) - 1.0)
    # A frame with the same stamp again changes nothing.
    before = list(tr.velocities)
    tr.filter(0.02, [(0.5, 0.0, 0.0)])
    assert tr.velocities == before and tr.prev[1] == [(0.03, 0.0, 0.0)]
    # Lost: everything restarts.
    tr.filter(0.03, None)
    assert tr.velocities == [] and tr.prev is None and tr.vel_t0_s is None


def test_the_speed_counts_once_the_differences_span_the_time_constant():
    """ISO 13855's K until the filter has differenced frames spanning its 20 ms."""
    tr = PersonTracker(CFG)
    assert CFG.safety.person_speed_filter_s == 0.02
    k = CFG.safety.unmeasured_human_speed_m_s
    assert k == 1.6
    hand = [0.8, 0.0, 0.4]
    for i in range(11):  # frames 2 ms apart: 0 ... 20 ms
        t = i * 0.002
        assert tr.speed_floor_m_s == k and not tr.speed_measured
        assert tr.update(t, t, hand, _body()) is not None
    assert tr.vel_t_s - tr.vel_t0_s == pytest.approx(0.02)
    assert tr.speed_measured and tr.speed_floor_m_s == 0.0
    tr.update(0.024, 0.024, None, None)  # lost
    assert not tr.speed_measured and tr.speed_floor_m_s == k
    tr.update(0.026, 0.026, hand, _body())
    assert not tr.speed_measured  # one frame since: no difference yet


@given(
    st.lists(st.floats(1e-4, 0.05), min_size=2, max_size=20),
    st.tuples(*[st.floats(-2.0, 2.0)] * 3),
)
def test_a_steady_motion_is_measured_at_its_speed(dts, v):
    """The filter of a constant velocity is that velocity, whatever the frame rate."""
    tr = PersonTracker(CFG)
    t = 0.0
    p0 = np.array([0.5, -0.2, 1.0])
    for dt in [0.0, *dts]:
        t += dt
        tr.filter(t, [tuple((p0 + np.asarray(v) * t).tolist())])
    np.testing.assert_allclose(tr.velocities[0], v, atol=1e-7)


def test_reset_forgets_the_person():
    tr = PersonTracker(CFG)
    tr.update(0.0, 0.0, [0.8, 0.0, 0.4], _body())
    tr.update(0.1, 0.1, [0.8, 0.0, 0.4], _body())
    assert tr.speed_measured
    tr.reset()
    assert tr.prev is None and tr.velocities == [] and not tr.speed_measured
    assert tr.why == "tracking_lost"
