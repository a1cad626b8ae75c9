"""The person's soft grip on the object after the release (`HandHold`), and its kernel
against the rule on arrays."""

from __future__ import annotations

import functools
import math
from dataclasses import replace

import mujoco
import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from sim_generator.config import SimConfig
from sim_generator.hand_hold import HandHold
from sim_generator.person import GRAVITY_M_S2
from sim_generator.scenario import sample_scenario
from sim_generator.world import HandoverWorld
from tests.sim_generator import reference

AWAY = np.array([0.0, 1.0, 0.0])
PULL = np.array([1.0, 0.0, 0.0])


def held(cfg: SimConfig, capacity: float, pull_n: float) -> tuple[HandoverWorld, HandHold]:
    """A world at rest (no velocities) with a grip started at t = 1 s."""
    sc = sample_scenario(cfg, seed=3, index=0)
    world = HandoverWorld(cfg, replace(sc, kind="handover", impacts=(), bumps=()))
    m, d = world.model, world.data
    d.qvel[:] = 0.0
    mujoco.mj_forward(m, d)
    weight = np.array([0.0, 0.0, sc.obj.mass_kg * GRAVITY_M_S2])
    hold = HandHold(cfg.person, m, d, world.ix, weight)
    hold.start(1.0, capacity, pull_n, PULL, AWAY)
    return world, hold


def grip_torque(world: HandoverWorld, hold: HandHold, f: np.ndarray) -> np.ndarray:
    """The wrench's torque less the moment of the force at the handle."""
    d, ix = world.data, world.ix
    arm = d.site_xpos[ix.handle_site] - d.xipos[ix.object_body]
    return hold.wrench[3:] - np.cross(arm, f)


def test_without_capacity_only_the_fading_pull_acts(fast_cfg: SimConfig) -> None:
    cfg = fast_cfg.person
    world, hold = held(fast_cfg, capacity=0.0, pull_n=12.0)
    f = hold.force(1.0 + cfg.release_force_decay_s)
    np.testing.assert_allclose(f, 12.0 * math.exp(-1.0) * PULL, atol=1e-12)
    np.testing.assert_array_equal(hold.wrench[:3], f)
    np.testing.assert_allclose(grip_torque(world, hold, f), np.zeros(3), atol=1e-15)


def test_the_grip_carries_the_weight_and_retracts(fast_cfg: SimConfig) -> None:
    cfg = fast_cfg.person
    world, hold = held(fast_cfg, capacity=0.5, pull_n=0.0)
    weight_n = world.scenario.obj.mass_kg * GRAVITY_M_S2
    # At the release: the anchor is at the handle and starts to retract.
    f = hold.force(1.0)
    v = cfg.retract_speed_m_s
    np.testing.assert_allclose(
        f, 0.5 * (cfg.hand_damping_ns_per_m * v * AWAY + [0.0, 0.0, weight_n]), atol=1e-12
    )
    # Past one second the anchor stands still, retract_speed_m_s * 1 s away: the spring.
    f = hold.force(3.0)
    np.testing.assert_allclose(
        f, 0.5 * (cfg.hand_stiffness_n_per_m * v * AWAY + [0.0, 0.0, weight_n]), atol=1e-9
    )


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_the_grip_holds_the_orientation_with_one_bandwidth(fast_cfg: SimConfig, axis: int) -> None:
    # Turned by θ about a principal axis k of its inertia, the object feels the grip's
    # torque -c I_k (2π f)² θ about that axis, whichever axis (a long tool's too).
    cfg = fast_cfg.person
    world, hold = held(fast_cfg, capacity=0.8, pull_n=0.0)
    m, d, ob = world.model, world.data, world.ix.object_body
    u = d.ximat[ob].reshape(3, 3)[:, axis].copy()
    theta = 1e-3
    turn, q = np.zeros(4), np.zeros(4)
    mujoco.mju_axisAngle2Quat(turn, u, theta)
    a = world.ix.object_qpos
    mujoco.mju_mulQuat(q, turn, d.qpos[a + 3 : a + 7].copy())
    d.qpos[a + 3 : a + 7] = q
    mujoco.mj_forward(m, d)
    f = hold.force(3.0)
    w = 2 * math.pi * cfg.hand_rot_bandwidth_hz
    want = -0.8 * m.body_inertia[ob][axis] * w * w * theta * u
    np.testing.assert_allclose(grip_torque(world, hold, f), want, rtol=1e-6, atol=1e-12)


def test_reset_forgets_the_grip(fast_cfg: SimConfig) -> None:
    _, hold = held(fast_cfg, capacity=1.0, pull_n=5.0)
    hold.force(1.5)
    hold.reset()
    assert hold.capacity == 0.0
    np.testing.assert_array_equal(hold.wrench, np.zeros(6))


@functools.cache
def one_hold() -> tuple[HandoverWorld, HandHold]:
    return held(SimConfig(), capacity=1.0, pull_n=0.0)


def unit(v: np.ndarray) -> np.ndarray:
    return v / max(float(np.linalg.norm(v)), 1e-12)


@settings(max_examples=200, deadline=None)
@given(
    st.integers(0, 2**32 - 1),
    st.floats(0.0, 1.0),
    st.floats(0.0, 40.0),
    st.one_of(st.sampled_from([0.0, 1.0, 2.0]), st.floats(0.0, 3.0)),
)
@example(0, 0.0, 0.0, 1.0)
def test_the_grip_kernel_is_the_rule_on_arrays(
    seed: int, capacity: float, pull_n: float, since: float
) -> None:
    """`HandHold.force` (`grip_wrench`) against the rule on arrays it replaced
    (`reference.hold_force`), force and wrench to the last bit, in drawn states of the
    world (the object turned and moving anyhow), before, at and after the retreat's end."""
    world, hold = one_hold()
    rng = np.random.default_rng(seed)
    reference.shake(world, rng)
    away = unit(np.array([*rng.normal(size=2), 0.0]))
    hold.start(1.0, capacity, pull_n, unit(rng.normal(size=3)), away)
    f = hold.force(1.0 + since).tobytes()
    wrench = hold.wrench.tobytes()
    assert reference.hold_force(hold, 1.0 + since).tobytes() == f
    assert hold.wrench.tobytes() == wrench
