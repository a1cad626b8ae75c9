"""What the arm does under each fault kind the other closed-loop tests leave out, and the
ISO limit acting on a person moving towards the arm; the ISO figures are the
independent monitor's (`handover_closed_loop.iso_monitor`).

The episodes are those of `handover-ml replay --faults all --impacts --seed 0` with the
force threshold (episode i has fault i mod 13), where each fault acts in the phase its
assertion is about.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from controller.config import ControllerConfig
from handover_closed_loop.config import ReplayConfig
from handover_closed_loop.episode import replay_sim_config
from handover_closed_loop.loop import run_episode
from handover_ml.detector import Detector
from sim_generator.config import SimConfig

REPLAY = ReplayConfig(plot_episodes=0, mcap=False)


@pytest.fixture(scope="module")
def sim() -> SimConfig:
    return replay_sim_config(SimConfig(), impacts=True)


@pytest.fixture(scope="module")
def detector() -> Detector:
    return Detector.load("force-threshold")


def _run(sim, detector, index, fault, trace=False):
    return run_episode(
        ControllerConfig(),
        REPLAY,
        sim,
        detector,
        seed=0,
        index=index,
        trace=trace,
        fault_name=fault,
    )


def test_ft_drop_keeps_the_stream_fresh(sim, detector) -> None:
    res, _ = _run(sim, detector, 14, "ft_drop")
    assert res.fault_duration_s > 0.5 and res.watchdog_ticks == 0  # never stale
    assert res.outcome == "success" and res.iso_violation_ticks == 0


def test_ft_bias_step_is_no_release(sim, detector) -> None:
    res, _ = _run(sim, detector, 4, "ft_bias")
    assert not res.released_during_fault  # not within ft_bias_window_s of the step
    assert res.outcome == "success" and res.released_with_object_in_hand


def test_late_ticks_keep_the_iso_limit(sim, detector) -> None:
    res, _ = _run(sim, detector, 5, "tick_late")
    assert res.iso_violation_ticks == 0 and res.outcome == "success"


def test_tracking_loss_stops_within_the_tracking_age_and_resumes(sim, detector) -> None:
    res, _ = _run(sim, detector, 6, "tracking_loss")
    age_ms = ControllerConfig().sequence.tracking_max_age_s * 1e3
    assert age_ms - 2.0 <= res.stop_ms <= age_ms + 2.0  # within a tick of the age
    assert res.outcome == "success" and res.iso_violation_ticks == 0


def test_a_tracking_jump_releases_nowhere_else(sim, detector) -> None:
    res, _ = _run(sim, detector, 33, "tracking_jump")
    assert not res.released_during_fault
    assert res.outcome == "success" and res.released_with_object_in_hand


def test_an_early_pull_without_a_grasp_is_a_drop(sim, detector) -> None:
    # The wrist reads the same pull whether the hand has closed or not: the gripper
    # opens and the object falls. A grasp signal (issue: live cell) is what is missing.
    res, _ = _run(sim, detector, 9, "person_early_pull")
    assert res.outcome == "drop" and res.released_with_object_in_hand is False
    assert res.release_s >= res.fault_t_s


def test_a_person_letting_go_before_the_release_is_a_drop(sim, detector) -> None:
    res, _ = _run(sim, detector, 11, "person_let_go")
    assert res.outcome == "drop" and res.released_with_object_in_hand is False


def _alpha_and_excess(tr, t0, t1):
    t = np.asarray(tr.t_s)
    sel = (t >= t0) & (t < t1)
    alpha = np.asarray(tr.alpha)[sel]
    excess = np.asarray(tr.speed_toward_m_s)[sel] - np.asarray(tr.limit_m_s)[sel]
    return alpha, excess[np.isfinite(excess)]


def test_a_reaching_hand_slows_the_arm_within_the_limit(sim, detector) -> None:
    """While the person's hand reaches towards the approaching tool the ISO rows bind
    (alpha < 1), and the monitor's true speed stays within its limit."""
    res, tr = _run(sim, detector, 0, None, trace=True)
    assert res.outcome == "success" and res.iso_violation_ticks == 0
    alpha, excess = _alpha_and_excess(tr, 0.0, res.release_s)
    assert alpha.min() < 1.0
    assert excess.size and excess.max() <= 0.0


def test_a_lunge_during_the_approach_slows_the_arm_within_the_limit(sim, detector) -> None:
    """The whole arm of the person moves at 0.5-1.6 m/s towards the tool while the arm
    approaches: alpha drops below 1 and the true speed towards the person stays within
    the monitor's limit."""
    # Episode 73: the lunge starts during the approach, the tool still away from the hand.
    res, tr = _run(sim, detector, 73, "person_lunge", trace=True)
    t0, t1 = res.fault_t_s, res.fault_t_s + res.fault_duration_s
    assert math.isfinite(t0) and res.fault_magnitude >= 0.5 and res.outcome == "success"
    alpha, excess = _alpha_and_excess(tr, t0, t1 + 0.2)
    assert alpha.min() < 1.0
    assert res.iso_violation_ticks == 0
    assert excess.size == 0 or excess.max() <= 0.0
