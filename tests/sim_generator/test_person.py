"""The simulated person: its phases, the hand's motion and what it reports, and its
forces on floats against the rule on arrays."""

from __future__ import annotations

import functools
import typing
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim_generator.config import SimConfig
from sim_generator.person import (
    ABSENT_OFFSET_M,
    HELD_PHASES,
    PersonPhase,
    min_jerk,
    smoothstep,
)
from sim_generator.scenario import Pulse, Scenario, sample_scenario
from sim_generator.world import HandoverWorld, Observation
from tests.sim_generator import reference

DT_S = 0.002


def handover(cfg: SimConfig, **changes: object) -> Scenario:
    """Seed 3's first scenario as a handover without impacts or bumps, arm still."""
    sc = sample_scenario(cfg, seed=3, index=0)
    base = dict(kind="handover", impacts=(), bumps=(), q_start_rad=sc.q_handover_rad)
    return replace(sc, **{**base, "move_duration_s": 0.0, **changes})


def run(world: HandoverWorld, t_s: float, gripper_open: bool = False) -> list[Observation]:
    obs = []
    while world.t_s < t_s - 1e-9:
        obs.append(world.step(np.zeros(6), gripper_open))
    return obs


def phases(world: HandoverWorld) -> list[str]:
    return [what for _, what in world.truth.events]


def at(world: HandoverWorld, what: str) -> float:
    return next(t for t, w in world.truth.events if w == what)


def test_the_profiles() -> None:
    assert [smoothstep(x) for x in (-1.0, 0.0, 0.5, 1.0, 2.0)] == [0.0, 0.0, 0.5, 1.0, 1.0]
    assert [min_jerk(x) for x in (-1.0, 0.0, 0.5, 1.0, 2.0)] == [0.0, 0.0, 0.5, 1.0, 1.0]
    assert smoothstep(0.25) == 0.15625 and min_jerk(0.25) == 0.103515625


@given(st.floats(0.0, 1.0), st.floats(0.0, 1.0))
def test_the_profiles_rise_and_are_point_symmetric(x: float, y: float) -> None:
    lo, hi = min(x, y), max(x, y)
    for f in (smoothstep, min_jerk):
        assert 0.0 <= f(lo) <= f(hi) <= 1.0 + 1e-12  # min_jerk's polynomial rounds above 1
        assert f(1.0 - x) == pytest.approx(1.0 - f(x), abs=1e-12)


def test_a_handover_goes_through_its_phases_on_time(fast_cfg: SimConfig) -> None:
    sc = handover(fast_cfg)
    world = HandoverWorld(fast_cfg, sc)
    obs = run(world, 4.0)
    assert phases(world) == ["reaching", "waiting", "fumbling", "transfer", "loaded", "pulling"]
    assert all(o.phase in typing.get_args(PersonPhase) for o in obs)
    # Each transition on the first period at or after its time.
    reach_end = sc.reach_start_s + sc.reach_duration_s
    grasp = at(world, "transfer")
    for what, due in (
        ("reaching", sc.reach_start_s),
        ("waiting", reach_end),
        # The arm holds the handle within the grasp radius of the target: no wait.
        ("fumbling", reach_end),
        ("transfer", reach_end + sc.fumble_duration_s),
        ("loaded", grasp + sc.transfer_duration_s),
        ("pulling", at(world, "loaded") + sc.pull_delay_s),
    ):
        assert due - 1e-9 <= at(world, what) < due + DT_S, what
    # A period's transitions happen at its start: the reading at its end shows them.
    held = [o for o in obs if o.object_in_hand]
    assert held[0].t_s == pytest.approx(grasp + DT_S, abs=1e-12)
    assert all(o.phase in HELD_PHASES for o in held)
    pulling = [o for o in obs if o.phase == "pulling"]
    assert pulling[0].person_pulling_s == pytest.approx(DT_S, abs=1e-12)
    assert pulling[-1].person_pulling_s == pytest.approx(pulling[-1].t_s - at(world, "pulling"))
    assert all(o.person_pulling_s == 0.0 for o in obs if o.phase != "pulling")


def test_the_hand_reaches_on_a_minimum_jerk_path_then_searches(fast_cfg: SimConfig) -> None:
    sc = handover(fast_cfg, fumble_duration_s=0.3)
    world = HandoverWorld(fast_cfg, sc)
    person = world.person
    rest, target = person.hand_rest_m.copy(), person.hand_target_m.copy()
    obs = run(world, sc.reach_start_s + sc.reach_duration_s + 0.31)
    np.testing.assert_array_equal(obs[0].hand_pos_m, rest)
    for o in obs:
        if o.phase == "reaching":
            x = min_jerk((o.t_s - sc.reach_start_s) / sc.reach_duration_s)
            np.testing.assert_allclose(o.hand_pos_m, rest + x * (target - rest), atol=1e-15)
    # Searching from the target towards the handle: one period (of 150) in, near the target.
    fumbling = [o for o in obs if o.phase == "fumbling"]
    assert np.linalg.norm(fumbling[0].hand_pos_m - target) < 1e-3
    handle = world.data.site_xpos[world.model.site("object_handle").id]
    # The hand closed on the handle; the rest point is below and behind the target.
    assert obs[-1].phase == "transfer"
    np.testing.assert_array_equal(obs[-1].hand_pos_m, handle)
    assert rest[2] == pytest.approx(target[2] - 0.3)


def test_a_hand_waits_for_the_object_to_come_within_reach(fast_cfg: SimConfig) -> None:
    cfg = fast_cfg
    sc = handover(cfg, mode="closed_loop")
    q = np.array(sc.q_handover_rad)
    q[0] += 0.5  # the handle far from where the hand reaches to
    world = HandoverWorld(cfg, replace(sc, q_start_rad=tuple(q)))
    run(world, sc.reach_start_s + sc.reach_duration_s + 0.5)
    assert world.phase == "waiting" and world.truth.arrival_s is None
    assert world.person.next_event_s(world.t_s) is None  # every period: is it close yet?


def test_a_no_grasp_hand_withdraws_and_goes(fast_cfg: SimConfig) -> None:
    sc = handover(fast_cfg, kind="no_grasp")
    world = HandoverWorld(fast_cfg, sc)
    obs = run(world, 3.0)
    assert phases(world) == ["reaching", "waiting", "fumbling", "withdrawing", "gone"]
    assert at(world, "gone") - at(world, "withdrawing") == pytest.approx(
        sc.reach_duration_s, abs=DT_S
    )
    assert world.truth.grasp_s is None and not any(o.object_in_hand for o in obs)
    np.testing.assert_array_equal(obs[-1].hand_pos_m, world.person.hand_rest_m)
    assert world.person.next_event_s(world.t_s) == np.inf


def test_a_person_who_lets_go_leaves_the_object_in_the_gripper(fast_cfg: SimConfig) -> None:
    world = HandoverWorld(fast_cfg, handover(fast_cfg, let_go_after_grasp_s=0.2))
    obs = run(world, 3.0)
    assert phases(world)[3:] == ["transfer", "withdrawing", "gone"]
    assert at(world, "withdrawing") - world.truth.grasp_s == pytest.approx(0.2, abs=DT_S)
    assert world.truth.pull_s is None and not obs[-1].object_dropped
    assert obs[-1].hand_force_n == 0.0


def test_a_gripper_opening_before_the_grasp_is_a_miss(fast_cfg: SimConfig) -> None:
    sc = handover(fast_cfg, fumble_duration_s=1.0)
    world = HandoverWorld(fast_cfg, sc)
    while world.phase != "fumbling":
        world.step(np.zeros(6), False)
    world.step(np.zeros(6), False)
    hand = world.step(np.zeros(6), False).hand_pos_m
    world.step(np.zeros(6), True)
    obs = run(world, world.t_s + 0.5, gripper_open=True)
    assert phases(world)[-3:] == ["gripper_open", "missed", "dropped"]
    # The hand stops where it was when the gripper opened (one period on).
    assert np.linalg.norm(obs[-1].hand_pos_m - hand) < 0.01
    assert all(np.array_equal(o.hand_pos_m, obs[-1].hand_pos_m) for o in obs)
    assert world.person.next_event_s(world.t_s) == np.inf


def test_bumps_push_the_object_while_fumbling(fast_cfg: SimConfig) -> None:
    bump = Pulse(0.05, 0.1, 1.0, (0.0, 0.0, 1.0), "object")
    sc = handover(fast_cfg, bumps=(bump,), fumble_duration_s=0.3)
    world = HandoverWorld(fast_cfg, sc)
    obs = run(world, sc.reach_start_s + sc.reach_duration_s + 0.3)
    arrival = world.truth.arrival_s
    assert world.truth.first_contact_s == arrival + 0.05
    forces = {round(o.t_s - arrival, 3): o.hand_force_n for o in obs if o.phase == "fumbling"}
    # A reading reports the force of the period that ended with it: the peak at 0.1 s.
    assert forces[0.102] == pytest.approx(1.0, abs=1e-9)
    assert forces[0.05] == 0.0 and forces[0.154] == 0.0 and 0.0 < forces[0.054] < 0.2


def test_nobody_is_in_the_cell_in_a_disturbance_episode(fast_cfg: SimConfig) -> None:
    world = HandoverWorld(fast_cfg, handover(fast_cfg, kind="disturbance"))
    obs = run(world, 1.0)
    assert world.truth.events == [] and all(o.phase == "absent" for o in obs)
    assert world.person.next_event_s(0.5) == np.inf
    assert np.all(obs[-1].body_m[:, 0] > ABSENT_OFFSET_M[0] - 10.0)


def test_the_hand_is_untracked_during_the_tracking_loss(fast_cfg: SimConfig) -> None:
    sc = handover(fast_cfg, tracking_lost_s=(0.1, 0.3))
    world = HandoverWorld(fast_cfg, sc)
    obs = run(world, 1.5)
    lost = [o.t_s for o in obs if not o.hand_tracked]
    assert lost[0] == pytest.approx(sc.reach_start_s + 0.1, abs=DT_S)
    assert lost[-1] == pytest.approx(sc.reach_start_s + 0.3, abs=DT_S)
    assert len(lost) == pytest.approx(0.2 / DT_S, abs=1)


def test_the_phases_quiet_times(fast_cfg: SimConfig) -> None:
    # With no force acting: when the person can next change by itself.
    sc = handover(fast_cfg)
    world = HandoverWorld(fast_cfg, sc)
    person = world.person
    assert person.phase == "idle" and person.next_event_s(0.0) == sc.reach_start_s
    run(world, sc.reach_start_s + 0.01)
    assert person.phase == "reaching"
    assert person.next_event_s(world.t_s) == sc.reach_start_s + sc.reach_duration_s


# ---------------------------------------------------------------- the forces on floats
VEC = st.tuples(*[st.floats(-50.0, 50.0, allow_subnormal=True)] * 3)


@functools.cache
def one_world() -> HandoverWorld:
    cfg = SimConfig()
    return HandoverWorld(cfg, sample_scenario(cfg, seed=1, index=1, mode="closed_loop"))


@settings(max_examples=200, deadline=None)
@given(
    st.integers(0, 2**32 - 1),
    st.one_of(st.none(), VEC),
    st.booleans(),
    st.one_of(st.none(), st.tuples(*[st.floats(-0.05, 0.05)] * 3)),
)
def test_the_hands_wrench_on_floats_is_the_rule_on_arrays(
    seed: int, hand: tuple[float, float, float] | None, holding: bool, offset: tuple | None
) -> None:
    """`Person.add_wrench` against `reference.add_wrench` (numpy's): the hand's force at
    the handle or off it, the grip's wrench once holding, in drawn states of the world."""
    world = one_world()
    person = world.person
    rng = np.random.default_rng(seed)
    reference.shake(world, rng)
    person.phase = "holding" if holding else "pulling"
    person.hold.wrench = rng.normal(size=6)
    person._pull_offset = offset
    new = [0.0] * 6
    person.add_wrench(new, hand)
    old = np.zeros(6)
    reference.add_wrench(person, old, None if hand is None else np.array(hand))
    assert np.array(new).tobytes() == old.tobytes()


@settings(max_examples=200, deadline=None)
@given(
    st.integers(0, 2**32 - 1),
    st.floats(0.0, 1.0),
    st.floats(0.0, 3.0),
    st.lists(st.tuples(st.floats(-0.1, 0.0), st.floats(0.01, 0.2), VEC), max_size=3),
)
def test_the_hands_forces_on_floats_are_the_rule_on_arrays(
    seed: int, load_s: float, pulled_s: float, bumps: list
) -> None:
    """The pull of `_grasp_force` and the bumps of `_fumble` against their array forms
    (`reference`): load and pull at drawn times, overlapping bumps in drawn directions."""
    world = one_world()
    person, sc = world.person, world.scenario
    rng = np.random.default_rng(seed)
    reference.shake(world, rng)
    person.pull_dir_world = rng.normal(size=3)
    person.phase, person.truth.grasp_s, person.truth.pull_s = "pulling", 0.0, 1.0
    t = 1.0 + pulled_s
    person.truth.grasp_s = t - load_s * sc.transfer_duration_s
    new = person._grasp_force(t)
    assert np.array(new).tobytes() == reference.grasp_force(person, t).tobytes()
    # Bumps that started up to 0.1 s ago, the fumbling not over.
    person.phase, person._t_phase = "fumbling", t
    person._bump_times = [
        (t + start, Pulse(0.0, length, 10.0, tuple(np.array(d) / 50.0), "object"))
        for start, length, d in bumps
    ]
    new = person._fumble(t)
    old = reference.fumble(person, t)
    assert (new is None) == (old is None)
    if new is not None:
        assert np.array(new).tobytes() == old.tobytes()
