"""The outcome rule of a closed-loop episode (`episode_outcome`), from hand-built inputs,
and `failed_release` produced end to end by the closed loop.

The expected outcomes are the rules of `episode_outcome`'s docstring (and
docs/controller.md, "Outcomes"), in its order of precedence: drop, abort,
failed_release, success, timeout; None while none holds. The stand-ins carry exactly
the fields the rule reads: a missing one is an AttributeError.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import pytest
from hypothesis import given
from hypothesis import strategies as st

from controller.config import ControllerConfig
from controller.handover import Phase
from handover_closed_loop.config import ReplayConfig
from handover_closed_loop.episode import episode_outcome, replay_sim_config
from handover_closed_loop.loop import run_episode
from sim_generator.config import SimConfig
from sim_generator.scenario import sample_scenario

# Values unlike the defaults and unlike each other, so that a rule reading the wrong
# one fails; all exact in binary floating point.
CFG = ReplayConfig(max_duration_s=4.0, failed_pull_s=1.5, failed_force_n=40.0, settle_s=0.5)
T_OPEN_S = 2.0  # the release of the released cases
DT_S = 0.002  # one tick


def _obs(
    t_s: float = 3.0,
    *,
    dropped: bool = False,
    pulling_s: float = 0.0,
    hand_force_n: float = 10.0,
    phase: str = "pulling",
) -> SimpleNamespace:
    """The world's observation after its step: the person's phase, pull and force."""
    return SimpleNamespace(
        t_s=t_s,
        object_dropped=dropped,
        person_pulling_s=pulling_s,
        hand_force_n=hand_force_n,
        phase=phase,
    )


def _out(phase: Phase = Phase.CONTACT) -> SimpleNamespace:
    """The controller's output of the tick: its phase."""
    return SimpleNamespace(phase=phase)


def _tally(t_open: float | None = None, t_done: float | None = None) -> SimpleNamespace:
    """The tally: closed until `t_open` (None: never opened); `t_done`: back at rest."""
    return SimpleNamespace(gripper_open=t_open is not None, t_open=t_open, t_done=t_done)


def _released(t_s: float, *, done: bool, phase: str = "holding", **kw) -> tuple:
    """A release at T_OPEN_S, observed at `t_s`; at rest since `t_s` when `done`."""
    return _obs(t_s, phase=phase, **kw), _tally(T_OPEN_S, t_s if done else None)


def _outcome(obs, tally, out=None, out_of_time: bool = False) -> str | None:
    return episode_outcome(obs, out or _out(), tally, CFG, out_of_time)


# --- each outcome, and the boundaries of its rule ---------------------------------------


def test_while_nothing_holds_the_episode_goes_on_and_its_last_tick_is_a_timeout() -> None:
    # Pulling for less than failed_pull_s, with less than failed_force_n, not released.
    obs = _obs(pulling_s=1.0, hand_force_n=39.0)
    assert _outcome(obs, _tally()) is None
    assert _outcome(obs, _tally(), out_of_time=True) == "timeout"
    # Nobody pulling yet (the person's phase before the grasp).
    assert _outcome(_obs(0.5, pulling_s=0.0, phase="reaching"), _tally()) is None


def test_a_fallen_object_is_a_drop() -> None:
    assert _outcome(_obs(dropped=True), _tally()) == "drop"  # with the gripper closed
    # Released before the hand held it: it falls at once, before settle_s.
    obs, tally = _released(T_OPEN_S + DT_S, done=False, dropped=True, phase="missed")
    assert _outcome(obs, tally) == "drop"


def test_an_object_not_in_the_hand_once_settled_is_a_drop() -> None:
    # Not fallen (the object's flag), but the person does not hold it settle_s after the
    # release, the controller at rest.
    for phase in ("withdrawing", "missed", "gone"):
        obs, tally = _released(T_OPEN_S + CFG.settle_s, done=True, phase=phase)
        assert _outcome(obs, tally) == "drop", phase


def test_a_latched_fault_is_an_abort() -> None:
    assert _outcome(_obs(), _tally(), _out(Phase.FAULT)) == "abort"
    obs, tally = _released(T_OPEN_S + 0.1, done=False)
    assert _outcome(obs, tally, _out(Phase.FAULT)) == "abort"  # after the release too


@pytest.mark.parametrize(
    ("pulling_s", "expected"),
    [
        (1.5 - DT_S, None),
        (1.5, None),  # exactly failed_pull_s: not more than it
        (1.5 + DT_S, "failed_release"),  # one tick more
        (math.nextafter(1.5, math.inf), "failed_release"),
    ],
)
def test_a_pull_longer_than_failed_pull_s_without_a_release(pulling_s, expected) -> None:
    assert _outcome(_obs(pulling_s=pulling_s, hand_force_n=20.0), _tally()) == expected


@pytest.mark.parametrize(
    ("force_n", "expected"),
    [
        (39.9, None),
        (40.0, None),  # exactly failed_force_n: not more than it
        (math.nextafter(40.0, math.inf), "failed_release"),
        (60.0, "failed_release"),
    ],
)
def test_a_force_over_failed_force_n_without_a_release(force_n, expected) -> None:
    # Whatever the pull's duration (here just begun).
    assert _outcome(_obs(pulling_s=0.1, hand_force_n=force_n), _tally()) == expected


def test_a_long_or_hard_pull_after_the_release_is_no_failed_release() -> None:
    # Released, not yet settled: the pull's figures no longer count.
    obs, tally = _released(T_OPEN_S + 0.1, done=False, pulling_s=5.0, hand_force_n=80.0)
    assert _outcome(obs, tally) is None


@pytest.mark.parametrize(
    ("since_open_s", "expected"),
    [
        (0.5 - DT_S, None),  # one tick short of settle_s
        (0.5, "success"),  # settle_s reached
        (0.5 + DT_S, "success"),
    ],
)
def test_success_settle_s_after_the_release_once_at_rest(since_open_s, expected) -> None:
    obs = _obs(T_OPEN_S + since_open_s, phase="holding")
    # At rest already (the tally's rest may come before settle_s: it still waits).
    tally = _tally(T_OPEN_S, T_OPEN_S + 0.2)
    assert _outcome(obs, tally) == expected


def test_without_rest_success_waits_max_duration_s_after_the_release() -> None:
    # Settled and held, the controller not at rest: on until max_duration_s after the
    # release (4 s), counted from the release, not from the episode's start.
    for since_open_s, expected in [(0.5, None), (4.0 - DT_S, None), (4.0, "success")]:
        obs, tally = _released(T_OPEN_S + since_open_s, done=False)
        assert _outcome(obs, tally) == expected, since_open_s
    # The episode's own 4 s have passed (t = 4.5 s), the release's not (2.5 s): on.
    obs, tally = _released(T_OPEN_S + 2.5, done=False)
    assert obs.t_s > CFG.max_duration_s and _outcome(obs, tally) is None
    # The same once the person no longer holds it: a drop.
    obs, tally = _released(T_OPEN_S + 4.0, done=False, phase="withdrawing")
    assert _outcome(obs, tally) == "drop"


def test_released_but_not_settled_by_the_last_tick_is_a_timeout() -> None:
    obs, tally = _released(T_OPEN_S + 0.25, done=False)
    assert _outcome(obs, tally, out_of_time=True) == "timeout"
    obs, tally = _released(T_OPEN_S + 0.25, done=True)  # at rest, settle_s not reached
    assert _outcome(obs, tally, out_of_time=True) == "timeout"


# --- precedence: drop, abort, failed_release, success, timeout ---------------------------


def test_a_drop_comes_before_every_other_outcome() -> None:
    pulled = _obs(dropped=True, pulling_s=3.0, hand_force_n=80.0)
    assert _outcome(pulled, _tally(), _out(Phase.FAULT), out_of_time=True) == "drop"
    obs, tally = _released(T_OPEN_S + 0.5, done=True, dropped=True)  # else a success
    assert _outcome(obs, tally, _out(Phase.FAULT)) == "drop"
    assert _outcome(obs, tally, out_of_time=True) == "drop"


def test_an_abort_comes_before_a_failed_release_a_success_and_a_timeout() -> None:
    fault = _out(Phase.FAULT)
    assert _outcome(_obs(pulling_s=3.0, hand_force_n=80.0), _tally(), fault) == "abort"
    obs, tally = _released(T_OPEN_S + 0.5, done=True)
    assert _outcome(obs, tally, fault) == "abort"
    assert _outcome(_obs(), _tally(), fault, out_of_time=True) == "abort"


def test_a_failed_release_comes_before_a_timeout() -> None:
    obs = _obs(pulling_s=1.6)
    assert _outcome(obs, _tally(), out_of_time=True) == "failed_release"


def test_a_success_on_the_last_tick_is_no_timeout() -> None:
    obs, tally = _released(T_OPEN_S + 0.5, done=True)
    assert _outcome(obs, tally, out_of_time=True) == "success"


@given(
    pulling_s=st.floats(0.0, 10.0),
    force_n=st.floats(0.0, 100.0),
    t_open=st.one_of(st.none(), st.floats(0.0, 10.0)),
    since_open_s=st.floats(0.0, 10.0),
    done=st.booleans(),
    phase=st.sampled_from(Phase),
    person=st.sampled_from(["pulling", "holding", "withdrawing", "missed"]),
    out_of_time=st.booleans(),
)
def test_a_fall_is_a_drop_and_a_fault_an_abort_whatever_else_holds(
    pulling_s, force_n, t_open, since_open_s, done, phase, person, out_of_time
) -> None:
    t_s = since_open_s if t_open is None else t_open + since_open_s
    tally = _tally(t_open, t_s if done and t_open is not None else None)
    kw = {"pulling_s": pulling_s, "hand_force_n": force_n, "phase": person}
    fell = _outcome(_obs(t_s, dropped=True, **kw), tally, _out(phase), out_of_time)
    assert fell == "drop"
    faulted = _outcome(_obs(t_s, **kw), tally, _out(Phase.FAULT), out_of_time)
    assert faulted == "abort"


# --- end to end -------------------------------------------------------------------------


class _NeverReleases:
    """A release detector that never opens the gripper."""

    probability = float("nan")

    def reset(self) -> None:
        pass

    def push(self, wrench) -> bool:
        return False


def test_a_detector_that_never_releases_is_a_failed_release() -> None:
    """The person grasps and pulls; the gripper never opens: the episode ends as a
    failed release at the first tick the pull has lasted more than failed_pull_s."""
    sim = replay_sim_config(SimConfig(), impacts=False)
    # The force rule out of the way (the simulated pulls peak at 10-22 N).
    replay = ReplayConfig(
        plot_episodes=0, mcap=False, failed_pull_s=1.5, failed_force_n=500.0, max_duration_s=25.0
    )
    seed, index = 3, 0
    res, _ = run_episode(ControllerConfig(), replay, sim, _NeverReleases(), seed, index)
    assert res.outcome == "failed_release"
    assert math.isnan(res.release_s) and res.released_with_object_in_hand is None
    assert math.isnan(res.completion_s)
    # The person's pull began release_delay_s before the ideal release (the simulator's
    # release definition, `sim_generator.generate.RELEASE_DEFINITION`).
    sc = sample_scenario(sim, seed, index, mode="closed_loop")
    pull_s = res.ideal_release_s - sc.release_delay_s
    assert math.isfinite(pull_s)
    assert pull_s + 1.5 < res.duration_s <= pull_s + 1.5 + DT_S + 1e-9


def test_a_hand_force_over_failed_force_n_without_a_release_is_a_failed_release() -> None:
    """The same episode with the pull's duration out of the way (longer than the
    episode) and 12 N for the force (the simulated pulls peak at 10-22 N,
    `person.pull_force_max_n_range`): it ends at the first tick over 12 N, so that every
    tick tallied before it (the tally's peak) is at most 12 N."""
    sim = replay_sim_config(SimConfig(), impacts=False)
    replay = ReplayConfig(
        plot_episodes=0, mcap=False, failed_pull_s=30.0, failed_force_n=12.0, max_duration_s=25.0
    )
    res, _ = run_episode(ControllerConfig(), replay, sim, _NeverReleases(), 3, 0)
    assert res.outcome == "failed_release" and math.isnan(res.release_s)
    assert 0.0 < res.peak_hand_force_n <= 12.0
    assert res.duration_s < replay.max_duration_s
