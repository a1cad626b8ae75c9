"""The FT stream's rules (`controller.ft_input.FtInput`): stamps, plausibility, the
watchdog's freshness, the tare and the external force."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controller.admittance import GRAVITY_M_S2
from controller.config import ControllerConfig
from controller.ft_input import FtInput
from handover_core.config import parse_config

CFG = ControllerConfig()
SEQ = CFG.sequence


class Recorder:
    """Records every push; opens at the readings whose fx is 99."""

    probability = 0.0

    def __init__(self) -> None:
        self.pushed: list[list[float]] = []

    def reset(self) -> None:
        self.pushed = []

    def push(self, wrench: np.ndarray) -> bool:
        assert wrench.shape == (6,) and wrench.dtype == np.float64
        self.pushed.append(wrench.tolist())
        return bool(wrench[0] == 99.0)


def _w(fx: float = 0.0, tz: float = 0.0) -> list[float]:
    return [fx, 0.0, 0.0, 0.0, 0.0, tz]


def test_each_reading_reaches_the_detector_once_and_in_order():
    det = Recorder()
    ft = FtInput(CFG, det)
    assert ft.take(0.002, [(0.0, _w(1.0)), (0.001, _w(2.0))], 0.002, _w(3.0)) == (False, True)
    assert ft.take(0.004, [], 0.002, _w(3.0)) == (False, False)  # the same reading again
    assert ft.take(0.004, [(0.001, _w(2.0))], 0.003, _w(4.0)) == (False, True)  # an old one
    assert [w[0] for w in det.pushed] == [1.0, 2.0, 3.0, 4.0]
    assert ft.values() == _w(4.0) and ft.valid_t_s == 0.003


def test_a_decision_among_the_earlier_readings_counts():
    ft = FtInput(CFG, Recorder())
    decision, accepted = ft.take(0.006, [(0.002, _w(99.0))], 0.004, _w(200.0))
    assert decision and not accepted  # the latest is a 101 N step: dropped


def test_a_reading_from_the_future_is_dropped_and_does_not_block_those_after_it():
    det = Recorder()
    ft = FtInput(CFG, det)
    skew = SEQ.stamp_skew_max_s
    assert ft.take(1.0, [], 1.0 + 100.0, _w(1.0)) == (False, False)
    assert ft.future == 1 and ft.future_seen and ft.last_t_s is None
    assert not ft.fresh(1.0) and ft.stale_why == "ft_future_stamp"
    assert ft.take(1.002, [], 1.001, _w(2.0)) == (False, True)
    assert not ft.future_seen and ft.fresh(1.002) and det.pushed == [_w(2.0)]
    assert ft.take(1.004, [], 1.004 + skew / 2, _w(2.0)) == (False, True)  # within the skew
    assert ft.future == 1


def test_freshness_is_the_watchdogs_age_from_the_last_accepted_reading():
    ft = FtInput(CFG, Recorder())
    assert not ft.fresh(0.0) and ft.stale_why == "ft_stale"
    assert ft.values() == [0.0] * 6  # nothing accepted yet
    ft.take(1.0, [], 1.0, _w())
    assert ft.fresh(1.0) and ft.fresh(1.0 + SEQ.ft_max_age_s / 2)
    assert not ft.fresh(1.0 + SEQ.ft_max_age_s + 1e-6)
    assert not ft.fresh(1.0 - SEQ.stamp_skew_max_s - 1e-6)  # a clock that went back
    ft.take(1.002, [], 1.001, _w(float("nan")))  # arrived, not accepted
    assert ft.last_t_s == 1.001 and ft.valid_t_s == 1.0


def test_implausible_readings_are_dropped_until_a_step_has_lasted():
    """NaN always; a step of more than 15 N (1.5 N m) from the last accepted reading for
    `ft_max_rejected` (3) readings, then the step is taken as real."""
    assert (SEQ.ft_max_step_n, SEQ.ft_max_step_nm, SEQ.ft_max_rejected) == (15.0, 1.5, 3)
    ft = FtInput(CFG, Recorder())
    assert ft.plausible(_w(1.0))
    assert not ft.plausible(_w(float("nan"))) and ft.rejected == 1
    assert ft.plausible(_w(1.0 + 15.0))  # a step of exactly the limit
    assert [ft.plausible(_w(40.0)) for _ in range(4)] == [False, False, False, True]
    assert ft.rejected == 4 and ft.rejected_run == 0 and ft.values() == _w(40.0)
    assert not ft.plausible(_w(40.0, tz=1.6)) and ft.plausible(_w(40.0, tz=1.4))


def test_a_failing_detector_is_reported():
    class Failing(Recorder):
        def push(self, wrench):
            raise RuntimeError("gone")

    ft = FtInput(CFG, Failing())
    assert ft.take(0.0, [], 0.0, _w()) is None
    assert ft.take(0.004, [(0.002, _w())], 0.004, _w()) is None  # an earlier reading


def test_the_tare_is_the_median_of_the_waiting_arms_readings():
    """A known payload of 1 kg at the flange origin, the sensor at the identity pose
    reading its weight (load convention: along gravity) plus a 2 N offset: tared to no
    external force, whatever one impact among the readings; a pull then reads as it is."""
    cfg = parse_config(
        ControllerConfig, {"admittance": {"payload_mass_kg": 1.0, "payload_com_m": [0, 0, 0]}}
    )
    ft = FtInput(cfg, Recorder())
    assert ft.sign == -1.0  # the load convention
    weight = (1.0 * GRAVITY_M_S2).tolist()  # what the load convention reads at rest
    rest = np.array([weight[0] + 2.0, weight[1], weight[2], 0.0, 0.0, 0.0])
    n = round(SEQ.tare_window_s * cfg.rate_hz)
    for k in range(n + 10):  # the window keeps the last n
        ft.add_tare_reading(rest + (np.array([30.0, 0, 0, 0, 0, 0]) if k == n else 0.0))
    assert len(ft.tare_history) == ft.n_tare == n
    axes = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
    assert ft.external_force_n(axes, rest.tolist()) == math.inf  # before the tare
    ft.tare(np.eye(3))
    assert ft.external_force_n(axes, rest.tolist()) == pytest.approx(0.0, abs=1e-12)
    pulled = (rest + np.array([0.0, 3.0, 4.0, 0, 0, 0])).tolist()
    assert ft.external_force_n(axes, pulled) == pytest.approx(5.0, abs=1e-12)
    contact = ft.contact_wrench(axes, pulled)
    np.testing.assert_allclose(contact, [0.0, -3.0, -4.0, 0.0, 0.0, 0.0], atol=1e-12)


def test_reset_forgets_the_stream():
    ft = FtInput(CFG, Recorder())
    ft.take(0.0, [], 0.0, _w(1.0))
    ft.take(0.0, [], 5.0, _w(1.0))
    ft.add_tare_reading(np.zeros(6))
    ft.tare(np.eye(3))
    ft.reset()
    assert (ft.last_t_s, ft.valid_t_s, ft.reading, ft.payload) == (None, None, None, None)
    assert (ft.rejected, ft.future, ft.future_seen, len(ft.tare_history)) == (0, 0, False, 0)
