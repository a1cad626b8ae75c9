"""The monitor judges with its own model: a controller told a wrong one is caught.

The controller below is configured wrong as a user could configure it: the arm stops
ten times harder than it can (SSM with the paper's eq. 2 at 25 m/s² instead of 2.5), the
tool's smallest face is 100 cm², no part of the person has a patch smaller than that
(the hand's fingertip, 0.5 cm², left out: its PFL speed 0.67 m/s instead of 0.46), and
the trunk is the pelvis (180 N instead of the chest's 140 N). Its own check, made with
that model, finds nothing wrong in the episode; the monitor, with the simulator's true
stop, faces and regions (`handover_closed_loop.iso_monitor.MonitorModel`), counts
violations: a finger pad pressing on the person's hand faster than a fingertip allows.
The same episode with the right controller: none.
"""

from __future__ import annotations

import pytest

from controller.config import ControllerConfig
from handover_closed_loop.config import ReplayConfig
from handover_closed_loop.episode import replay_sim_config
from handover_closed_loop.loop import run_episode
from handover_core.config import parse_config
from handover_ml.detector import Detector
from sim_generator.config import SimConfig

REPLAY = ReplayConfig(plot_episodes=0, mcap=False)


def _wrong() -> ControllerConfig:
    parts = [p.model_dump() for p in ControllerConfig().safety.person_parts]
    for p in parts:
        p["contact_area_cm2"] = None
    trunk = next(p for p in parts if p["name"] == "trunk")
    trunk["body_region"] = "pelvis"
    wrong = {
        "stopping": "constant_decel",
        "max_decel_m_s2": 25.0,
        "tool_contact_area_cm2": 100.0,
        "person_parts": parts,
    }
    return parse_config(ControllerConfig, {"safety": wrong})


@pytest.fixture(scope="module")
def runs():
    # Episode 0 of `replay --impacts --seed 0` with the force threshold.
    sim = replay_sim_config(SimConfig(), impacts=True)
    det = Detector.load("force-threshold")
    return {
        name: run_episode(cfg, REPLAY, sim, det, seed=0, index=0)[0]
        for name, cfg in (("right", ControllerConfig()), ("wrong", _wrong()))
    }


def test_a_controller_with_a_wrong_model_passes_its_own_check_and_fails_the_monitor(runs):
    wrong = runs["wrong"]
    # Its own figures: the measured and the commanded speeds within its limits.
    assert wrong.ctrl_max_iso_excess_m_s <= 0.0 and wrong.max_cmd_excess_m_s <= 0.0
    assert wrong.iso_violation_ticks > 0 and wrong.max_iso_excess_m_s > 0.0
    assert wrong.iso_worst_pair.endswith(":person_hand")


def test_the_right_controller_passes_the_monitor(runs):
    right = runs["right"]
    assert right.iso_violation_ticks == 0 and right.max_iso_excess_m_s <= 0.0
