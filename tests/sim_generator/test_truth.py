"""The ground truth record of an episode (`GroundTruth`)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from sim_generator.config import SimConfig
from sim_generator.scenario import sample_scenario
from sim_generator.truth import GroundTruth
from sim_generator.world import HandoverWorld


def test_a_new_record_has_no_events() -> None:
    tr = GroundTruth()
    times = (tr.arrival_s, tr.first_contact_s, tr.grasp_s, tr.load_taken_s, tr.pull_s)
    assert times == (None,) * 5
    assert (tr.release_ideal_s, tr.gripper_open_s, tr.dropped_s) == (None, None, None)
    assert tr.events == [] and GroundTruth().events is not tr.events


def test_events_are_kept_in_the_order_they_happen() -> None:
    tr = GroundTruth()
    tr.record(0.5, "reaching")
    tr.record(0.25, "gripper_open")
    tr.record(0.5, "dropped")
    assert tr.events == [(0.5, "reaching"), (0.25, "gripper_open"), (0.5, "dropped")]


def test_the_times_of_a_handover_are_those_of_its_events(fast_cfg: SimConfig) -> None:
    sc = sample_scenario(fast_cfg, seed=3, index=0)
    sc = replace(sc, kind="handover", impacts=(), bumps=(), q_start_rad=sc.q_handover_rad)
    world = HandoverWorld(fast_cfg, replace(sc, move_duration_s=0.0))
    tr = world.truth
    while tr.release_ideal_s is None or world.t_s < tr.release_ideal_s:
        world.step(np.zeros(6), False)
    world.step(np.zeros(6), True)
    at = {what: t for t, what in tr.events}
    assert [what for _, what in tr.events] == [
        "reaching",
        "waiting",
        "fumbling",
        "transfer",
        "loaded",
        "pulling",
        "gripper_open",
        "holding",
    ]
    assert tr.arrival_s == at["fumbling"]
    # No bumps: the first contact is the grasp.
    assert tr.first_contact_s == tr.grasp_s == at["transfer"]
    assert tr.load_taken_s == at["loaded"] and tr.pull_s == at["pulling"]
    assert tr.gripper_open_s == at["gripper_open"] == at["holding"]
    assert tr.release_ideal_s == pytest.approx(tr.pull_s + sc.release_delay_s, abs=1e-12)
    assert tr.dropped_s is None
