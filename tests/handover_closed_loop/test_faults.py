"""Seeded faults in the closed loop: the plan, the draws, what the controller sees, and
closed-loop episodes with each kind of fault."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controller.config import ControllerConfig
from handover_closed_loop.config import ReplayConfig
from handover_closed_loop.episode import OUTCOMES
from handover_closed_loop.faults import (
    FAULT_NAMES,
    Fault,
    FaultConfig,
    FaultInjector,
    draw_fault,
    fault_plan,
    faulted_scenario,
    parse_faults,
)
from handover_closed_loop.loop import run_episode
from handover_closed_loop.runner import replay_closed_loop
from handover_core.errors import ConfigError
from handover_ml.detector import Detector
from sim_generator.config import SimConfig
from sim_generator.scenario import sample_scenario


def test_parse_and_plan() -> None:
    assert parse_faults("all") == FAULT_NAMES
    assert parse_faults("ft_spike, ft_nan") == ("ft_spike", "ft_nan")
    with pytest.raises(ConfigError, match="unknown ft_spik"):
        parse_faults("ft_spik")
    assert fault_plan(("a", "b"), 1.0, 0, 5) == ["a", "b", "a", "b", "a"]
    half = fault_plan(("a", "b"), 0.5, 3, 400)
    assert half == fault_plan(("a", "b"), 0.5, 3, 400)  # seeded
    some = [f for f in half if f is not None]
    assert 150 < len(some) < 250 and some[:4] == ["a", "b", "a", "b"]
    with pytest.raises(ConfigError, match="--fault-rate"):
        fault_plan(("a",), 1.5, 0, 3)


@settings(max_examples=30, deadline=None)
@given(
    seed=st.integers(0, 2**31), index=st.integers(0, 500), k=st.integers(0, len(FAULT_NAMES) - 1)
)
def test_draws_stay_in_their_ranges(seed: int, index: int, k: int) -> None:
    cfg, sc = FaultConfig(), sample_scenario(SimConfig(), seed, index, mode="closed_loop")
    name = FAULT_NAMES[k]
    dt = 1.0 / ControllerConfig().rate_hz
    f = draw_fault(name, cfg, sc, seed, index, dt)
    assert f == draw_fault(name, cfg, sc, seed, index, dt)
    assert f.name == name and f.t_s >= 0.0
    lo_hi = {
        "ft_stall": (cfg.ft_stall_s, f.duration_s),
        "ft_drop": (cfg.ft_drop_fraction, f.magnitude),
        "ft_bias": (cfg.ft_bias_n, f.magnitude),
        "tick_late": (cfg.tick_late_s, f.late_s),
        "tracking_loss": (cfg.tracking_loss_s, f.duration_s),
        "tracking_jump": (cfg.tracking_jump_m, f.magnitude),
        "person_lunge": (cfg.lunge_speed_m_s, f.magnitude),
        "person_early_pull": (cfg.early_pull_n, f.magnitude),
    }
    if name in lo_hi:
        (lo, hi), v = lo_hi[name]
        assert lo <= v <= hi
    if name == "ft_spike":
        scale = 1.0 if f.channel < 3 else cfg.ft_spike_lever_m
        assert cfg.ft_spike_n[0] * scale <= abs(f.magnitude) <= cfg.ft_spike_n[1] * scale
    if name == "ft_nan":
        assert cfg.ft_nan_readings[0] <= f.magnitude <= cfg.ft_nan_readings[1]
    if name == "protective_stop":
        # From the request (the arm's first motion) into the retreat; latched.
        ideal = (
            sc.reach_start_s
            + sc.reach_duration_s
            + sc.fumble_duration_s
            + sc.transfer_duration_s
            + sc.pull_delay_s
            + sc.release_delay_s
        )
        lo, hi = cfg.protective_stop_start_s
        assert sc.reach_start_s + lo <= f.t_s <= ideal + hi and f.duration_s == math.inf
    if name == "person_early_pull":
        # While the hand searches, before it closes: inside the (longer) fumbling.
        faulted = faulted_scenario(sc, f)
        arrival = sc.reach_start_s + sc.reach_duration_s
        assert arrival <= f.t_s and f.t_s + f.duration_s < arrival + faulted.fumble_duration_s
        assert faulted.bumps[-1].force_n == f.magnitude


def test_the_injector_changes_only_the_faulted_readings() -> None:
    w = np.arange(6.0)
    stall = FaultInjector(Fault("ft_stall", 1.0, 0.1), np.random.default_rng(0))
    assert stall.wrench(0.998, w)[1] == 0.998
    got = [stall.wrench(t, w + t) for t in (1.0, 1.05, 1.1)]
    # Lost while stalled: the last reading, with its old stamp; then the stream resumes.
    assert got[0][1] == got[1][1] == 0.998 and got[2][1] == 1.1
    spike = FaultInjector(Fault("ft_spike", 1.0, 0.002, 50.0, 1), np.random.default_rng(0))
    np.testing.assert_array_equal(spike.wrench(1.0, w)[0], [0, 51, 2, 3, 4, 5])
    np.testing.assert_array_equal(spike.wrench(1.002, w)[0], w)
    bias = FaultInjector(Fault("ft_bias", 1.0, 1.0, 2.0, direction=(0, 0, 1)), None)
    assert bias.wrench(0.9, w)[0][2] == 2.0 and bias.wrench(5.0, w)[0][2] == 4.0
    nan = FaultInjector(Fault("ft_nan", 1.0, 0.004, 2.0), None)
    assert np.isnan(nan.wrench(1.002, w)[0]).all() and not np.isnan(nan.wrench(1.004, w)[0]).any()
    lost = FaultInjector(Fault("tracking_loss", 1.0, 0.5), None)
    p, tool = np.zeros(3), lambda: np.array([1.0, 0.0, 0.0])
    assert lost.hand(1.2, True, p) == (False, p) and lost.hand(1.5, True, p)[0]
    # The lunge moves the person (the world), not the tracker's view: 1.6 m/s towards
    # the tool, stopping 5 cm short, then back at the same speed once it ends.
    lunge = FaultInjector(Fault("person_lunge", 1.0, 0.5, 1.6), None)
    assert lunge.lunge_offset(0.99, p, tool) is None
    moved = [lunge.lunge_offset(t, p, tool)[0] for t in (1.25, 1.5, 1.7)]
    np.testing.assert_allclose(moved, [0.4, 0.8, 0.48])
    assert lunge.lunge_offset(2.1, p, tool) is None
    late = FaultInjector(Fault("tick_late", 1.0, 1.0, late_s=0.009), None)
    assert [late.late_ticks(1.1, k, 0.002, 10) for k in (20, 21, 30)] == [4, 0, 4]


def _episode(name: str, detector: str = "force-threshold", index: int = 0):
    return run_episode(
        ControllerConfig(),
        ReplayConfig(plot_episodes=0, mcap=False),
        SimConfig(),
        Detector.load(detector),
        seed=3,
        index=index,
        fault_name=name,
    )[0]


def test_detector_error_is_an_abort_with_the_gripper_closed() -> None:
    # An episode whose failure comes before the threshold has released (at 2.63 s).
    res = _episode("detector_error", index=1)
    assert res.outcome == "abort" and res.fault == "detector_error"
    assert math.isnan(res.release_s) and res.released_with_object_in_hand is None
    assert res.stop_ms <= 2.0  # the command is zero within one control period


def test_a_spike_or_a_stall_never_releases_while_it_acts() -> None:
    for name in ("ft_spike", "ft_stall", "ft_nan"):
        res = _episode(name)
        assert not res.released_during_fault, name
        assert res.iso_violation_ticks == 0


def test_person_no_pull_never_opens_and_the_arm_waits() -> None:
    res = _episode("person_no_pull", "fz-threshold")
    assert res.outcome == "timeout" and math.isnan(res.release_s)


def test_fault_campaign_summary_and_workers(tmp_path) -> None:
    """A campaign in two worker processes (`test_runner` holds workers to one loop):
    each episode's fault as planned, the summary counted per fault from episodes.csv."""
    (run,) = replay_closed_loop(
        [("compliant", "force-threshold")],
        ControllerConfig(),
        ReplayConfig(plot_episodes=0, mcap=False, workers=2),
        SimConfig(),
        episodes=4,
        seed=5,
        impacts=True,
        out_dir=tmp_path,
        progress=False,
        faults=("tracking_loss", "ft_spike"),
    )
    frames = [pd.read_csv(tmp_path / "episodes.csv")]
    assert frames[0]["fault"].tolist() == ["tracking_loss", "ft_spike"] * 2
    faults = run.summary["faults"]
    assert set(faults) == {"tracking_loss", "ft_spike"}
    # Per fault, its two episodes' outcomes as episodes.csv has them.
    for name, v in faults.items():
        outcomes = frames[0].loc[frames[0]["fault"] == name, "outcome"]
        counted = {k: int((outcomes == k).sum()) for k in OUTCOMES}
        assert v["episodes"] == 2 and {k: v[k] for k in OUTCOMES} == counted
        assert sum(counted.values()) == 2
    assert faults["tracking_loss"]["releases_during_fault"] is None
    assert faults["ft_spike"]["releases_during_fault"] == 0


def test_shipped_fault_ranges_equal_the_defaults(request) -> None:
    from handover_core.config import load_section

    path = request.config.rootpath / "configs" / "controller.yaml"
    assert load_section(FaultConfig, path, "faults") == FaultConfig()
