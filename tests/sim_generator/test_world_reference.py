"""The world's fast tick against the rules on arrays it replaced, over whole episodes.

Each episode runs twice, in the world as it is and in the world of `reference_world`
(every replaced rule put back: `tests/sim_generator/reference.py`), driven alike: every
observation, every mocap pose, the applied forces and MuJoCo's state must agree to the
last bit, tick by tick; the generator's episodes (`run_episode`: its quiet stretches in
MuJoCo) likewise, reading by reading.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
import pytest

from sim_generator.config import SimConfig
from sim_generator.generate import run_episode
from sim_generator.scenario import Scenario, sample_scenario
from sim_generator.world import HandoverWorld
from tests.sim_generator.reference import reference_world


def ticks(cfg: SimConfig, sc: Scenario, early_open_s: float | None, lunge: bool) -> list[Any]:
    """One episode through `step`: the arm to the handover pose (a quintic), then a
    wobble; the gripper opens just after the ideal release (or at `early_open_s`) and
    the episode ends 0.6 s later or at 6 s; `lunge` moves the person's arm (the fault's
    offset). Every tick's observation and MuJoCo state, as bytes, then the events."""
    world = HandoverWorld(cfg, sc)
    d = world.data
    state = (d.mocap_pos, d.mocap_quat, d.xfrc_applied, d.qpos, d.qvel, d.ctrl)
    out = [tick(world.reset(), state)]
    dq = np.array(sc.q_handover_rad) - np.array(sc.q_start_rad)
    open_at = early_open_s
    while world.t_s < 6.0:
        t = world.t_s
        x = min(1.0, max(0.0, (t - 0.1) / 1.2))
        cmd = dq * (30 * x * x * (1 - x) * (1 - x) / 1.2) + 0.02 * np.sin(np.arange(6) + 7 * t)
        if open_at is None and world.truth.release_ideal_s is not None:
            open_at = world.truth.release_ideal_s + 0.004
        if lunge:
            world.person_offset_m = np.array([0.0, 0.05 * np.sin(3 * t), 0.0])
        out.append(tick(world.step(cmd, open_at is not None and t >= open_at), state))
        if open_at is not None and t >= open_at + 0.6:
            break
    return [*out, world.truth.events]


def tick(obs: Any, state: tuple[np.ndarray, ...]) -> tuple[Any, ...]:
    """An observation's fields (values, shapes, types) and MuJoCo's `state`, as bytes."""
    fields = tuple(
        (v.tobytes(), v.shape, v.dtype.str) if isinstance(v, np.ndarray) else (repr(v), type(v))
        for v in obs
    )
    return fields + tuple(a.tobytes() for a in state)


def cases() -> dict[str, tuple[SimConfig, Scenario, float | None, bool]]:
    cfg = SimConfig()
    base = sample_scenario(cfg, seed=1, index=1, mode="closed_loop")  # an impact, a bump
    out = {
        f"closed_loop-{i}": (
            cfg,
            sample_scenario(cfg, seed=1, index=i, mode="closed_loop"),
            None,
            False,
        )
        for i in (1, 2, 3, 6, 10)  # handovers, a disturbance (six impacts), no grasp
    }
    out["pull_offset"] = (cfg, replace(base, pull_offset_m=(0.01, -0.02, 0.005)), None, False)
    out["let_go"] = (cfg, replace(base, let_go_after_grasp_s=0.3), None, False)
    out["tracking_loss_lunge"] = (cfg, replace(base, tracking_lost_s=(0.5, 1.0)), None, True)
    out["early_open"] = (cfg, base, 1.4, False)  # a miss: the object falls
    fast = SimConfig.model_validate({"person": {"reach_start_s_range": (0.3, 0.5)}})
    out["episode_mode"] = (fast, sample_scenario(fast, seed=2, index=4), None, False)
    return out


CASES = cases()


@pytest.mark.parametrize("name", sorted(CASES))
def test_the_fast_tick_is_the_rule_on_arrays_over_an_episode(name: str) -> None:
    cfg, sc, early, lunge = CASES[name]
    with reference_world():
        want = ticks(cfg, sc, early, lunge)
    got = ticks(cfg, sc, early, lunge)
    assert len(got) == len(want) and len(got) > 500
    for k, (a, b) in enumerate(zip(got, want, strict=True)):
        assert a == b, f"{name}: tick {k - 1}"


@pytest.mark.parametrize("index", [0, 1, 2, 3])
def test_the_generators_episodes_are_those_of_the_rule_on_arrays(
    fast_cfg: SimConfig, index: int
) -> None:
    sc = sample_scenario(fast_cfg, seed=11, index=index)
    with reference_world():
        want = run_episode(fast_cfg, sc)
    got = run_episode(fast_cfg, sc)
    assert got.release == want.release
    for a, b in ((got.wrench, want.wrench), (got.qdot, want.qdot), (got.q, want.q)):
        assert a.tobytes() == b.tobytes()
    assert got.world.truth == want.world.truth
