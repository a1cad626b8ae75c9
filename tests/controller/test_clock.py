"""The control periods a tick integrates over (`controller.clock.TickClock`)."""

from __future__ import annotations

from hypothesis import given
from hypothesis import strategies as st

from controller.clock import TickClock

DT = 0.002


def test_the_ft_watchdogs_age_in_periods_bounds_the_bridge():
    # 10 ms / 2 ms: five whole periods (the guard keeps 4.999... from flooring to 4).
    assert TickClock(DT, 0.010).max_periods == 5
    assert TickClock(DT, 0.0099).max_periods == 4
    assert TickClock(DT, 0.001).max_periods == 1  # at least the tick's own period


def test_ticks_advance_by_the_periods_since_the_last_one():
    clock = TickClock(DT, 0.010)
    assert clock.step_dt_s == DT  # before any tick
    assert clock.tick(0.0) == DT  # the first: one period
    assert clock.tick(0.002) == DT
    assert clock.tick(0.008) == 3 * DT  # two skipped
    assert clock.tick(0.009) == DT  # early: still one
    assert clock.tick(0.009) == DT  # the same time again
    assert clock.tick(0.005) == DT  # a clock that went back
    assert clock.tick(0.105) == 5 * DT  # a longer gap is not bridged
    assert clock.step_dt_s == 5 * DT
    clock.reset()
    assert clock.step_dt_s == DT and clock.last_t_s is None
    assert clock.tick(7.0) == DT


def test_the_step_is_the_periods_times_the_period_exactly():
    clock = TickClock(DT, 0.010)
    clock.tick(0.0)
    assert clock.tick(0.006) == 3 * DT  # int * float, as the path and the admittance use
    assert clock.tick(0.014) == 4 * DT


@given(st.lists(st.floats(-1.0, 1.0, allow_nan=False), min_size=1, max_size=30))
def test_the_periods_stay_between_one_and_the_bridge(times):
    clock = TickClock(DT, 0.010)
    for t in times:
        n = clock.periods_since(t)
        assert 1 <= n <= clock.max_periods
        assert clock.last_t_s == t
