"""The impacts: half-sine pulses at their scheduled times, on the object or the gripper;
their forces on floats against the rule on arrays."""

from __future__ import annotations

import functools
import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim_generator.config import SimConfig
from sim_generator.impacts import GRIPPER_HIT_Z_M, Impacts, half_sine
from sim_generator.scenario import Pulse, Scenario, sample_scenario
from sim_generator.world import HandoverWorld
from tests.sim_generator import reference

UP = (0.0, 0.0, 1.0)
SIDE = (0.0, 1.0, 0.0)


def disturbance(cfg: SimConfig, *pulses: Pulse) -> Scenario:
    sc = sample_scenario(cfg, seed=3, index=0)
    return replace(sc, kind="disturbance", impacts=pulses, bumps=(), q_start_rad=sc.q_handover_rad)


def never_loose() -> bool:
    return False


def test_a_half_sine_pulse() -> None:
    p = Pulse(1.0, 0.2, 30.0, UP, "object")
    assert half_sine(p, -1e-9) == 0.0 and half_sine(p, 0.0) == 0.0
    assert half_sine(p, 0.1) == 30.0  # the peak at half its duration
    assert half_sine(p, 0.05) == pytest.approx(30.0 * math.sqrt(0.5), abs=1e-12)
    assert half_sine(p, 0.2) == 0.0 and half_sine(p, 5.0) == 0.0


@given(st.floats(0.0, 1.0))
def test_a_pulse_is_symmetric_and_bounded(x: float) -> None:
    p = Pulse(0.0, 0.3, 12.0, UP, "gripper")
    f = half_sine(p, 0.3 * x)
    assert 0.0 <= f <= 12.0
    if 0.0 < x < 1.0:
        assert f == pytest.approx(half_sine(p, 0.3 * (1.0 - x)), abs=1e-9)


def test_handover_impacts_are_timed_from_the_scheduled_arrival(fast_cfg: SimConfig) -> None:
    sc = sample_scenario(fast_cfg, seed=3, index=0)
    pulses = (Pulse(0.25, 0.1, 5.0, UP, "object"), Pulse(-0.5, 0.1, 5.0, UP, "gripper"))
    world = HandoverWorld(fast_cfg, replace(sc, kind="handover", impacts=pulses))
    arrival = sc.reach_start_s + sc.reach_duration_s
    assert world.impact_times_s == [arrival + 0.25, arrival - 0.5]
    assert world.impacts.next_s == arrival - 0.5
    world = HandoverWorld(fast_cfg, disturbance(fast_cfg, *pulses[:1]))
    assert world.impact_times_s == [0.25]


def test_forces_of_overlapping_pulses_on_both_targets(fast_cfg: SimConfig) -> None:
    on_obj = Pulse(0.5, 0.1, 20.0, UP, "object")
    on_tool = Pulse(0.52, 0.2, 10.0, SIDE, "gripper")
    world = HandoverWorld(fast_cfg, disturbance(fast_cfg, on_obj, on_tool))
    imp = Impacts(world.scenario, world.data, world.ix)
    obj, tool = imp.forces(0.4, never_loose)
    assert obj is None and tool is None and imp.force_n == 0.0 and imp.next_s == 0.5
    obj, tool = imp.forces(0.55, never_loose)
    f_tool = 10.0 * math.sin(math.pi * 0.03 / 0.2)
    np.testing.assert_allclose(obj, [0.0, 0.0, 20.0], atol=1e-12)
    np.testing.assert_allclose(tool, [0.0, f_tool, 0.0], atol=1e-12)
    assert imp.force_n == pytest.approx(20.0 + f_tool, abs=1e-12)
    # An object knocked out of the gripper is no longer hit; the gripper still is.
    obj, tool = imp.forces(0.55, lambda: True)
    assert obj is None and imp.force_n == pytest.approx(f_tool, abs=1e-12)
    np.testing.assert_allclose(tool, [0.0, f_tool, 0.0], atol=1e-12)
    # After both: nothing more to come.
    assert imp.forces(0.8, never_loose) == (None, None) and imp.next_s == math.inf


def test_between_pulses_the_next_start_is_known(fast_cfg: SimConfig) -> None:
    first = Pulse(0.5, 0.1, 20.0, UP, "gripper")
    second = Pulse(1.0, 0.1, 20.0, UP, "gripper")
    world = HandoverWorld(fast_cfg, disturbance(fast_cfg, first, second))
    imp = world.impacts

    def not_asked() -> bool:
        raise AssertionError("asked whether the object is loose without a hit on it")

    imp.forces(0.55, not_asked)
    assert imp.next_s == 0.5
    assert imp.forces(0.7, not_asked) == (None, None) and imp.next_s == 1.0
    imp.reset()
    assert imp.next_s == 0.5 and imp.force_n == 0.0


def test_an_off_centre_hit_turns_about_the_centre_of_mass(fast_cfg: SimConfig) -> None:
    offset = (0.01, -0.02, 0.03)
    on_obj = Pulse(0.5, 0.1, 20.0, UP, "object", offset)
    on_tool = Pulse(0.5, 0.1, 20.0, SIDE, "gripper", offset)
    world = HandoverWorld(fast_cfg, disturbance(fast_cfg, on_obj, on_tool))
    m, d, imp = world.model, world.data, world.impacts
    force = np.array([1.0, -2.0, 3.0])
    xf = np.zeros(6)
    imp.add_object_wrench(xf, force, 0.55)
    # On the object, the hit lands `offset_m` (object axes) from its centre of mass.
    obj = m.body("object").id
    point = d.xipos[obj] + d.xmat[obj].reshape(3, 3) @ np.array(offset)
    np.testing.assert_array_equal(xf[:3], force)
    np.testing.assert_allclose(xf[3:], np.cross(point - d.xipos[obj], force), atol=1e-15)
    # On the gripper, the hit lands GRIPPER_HIT_Z_M along the tool axis from the flange.
    flange = m.site("flange").id
    r = d.site_xmat[flange].reshape(3, 3)
    point = d.site_xpos[flange] + r @ (np.array(offset) + [0.0, 0.0, GRIPPER_HIT_Z_M])
    tool = m.body("tool").id
    tf = imp.tool_wrench(force, 0.55)
    np.testing.assert_array_equal(tf[:3], force)
    np.testing.assert_allclose(tf[3:], np.cross(point - d.xipos[tool], force), atol=1e-15)
    # Outside the pulse there is no offset; without a force, no wrench.
    xf = np.zeros(6)
    imp.add_object_wrench(xf, force, 0.65)
    np.testing.assert_array_equal(xf[3:], np.zeros(3))
    np.testing.assert_array_equal(imp.tool_wrench(None, 0.55), np.zeros(6))


@functools.cache
def one_world() -> HandoverWorld:
    cfg = SimConfig()
    return HandoverWorld(cfg, disturbance(cfg))


VEC = st.tuples(*[st.floats(-1.0, 1.0, allow_subnormal=True)] * 3)
PULSE = st.builds(
    Pulse,
    st.floats(0.0, 0.3),
    st.floats(0.01, 0.2),
    st.floats(0.0, 60.0),
    VEC,
    st.sampled_from(["object", "gripper"]),
    st.one_of(st.just((0.0, 0.0, 0.0)), st.tuples(*[st.floats(-0.05, 0.05)] * 3)),
)


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 2**32 - 1), st.lists(PULSE, min_size=1, max_size=4), st.floats(0.0, 0.5))
def test_the_impacts_on_floats_are_the_rule_on_arrays(
    seed: int, pulses: list[Pulse], t: float
) -> None:
    """`Impacts.forces`, `add_object_wrench` and `tool_wrench` against their array forms
    (`reference`), to the last bit: overlapping pulses on both targets, off-centre, in
    drawn states of the world."""
    world = one_world()
    reference.shake(world, np.random.default_rng(seed))
    imp = Impacts(replace(world.scenario, impacts=tuple(pulses)), world.data, world.ix)
    new = imp.forces(t, never_loose)
    new_n, new_next = imp.force_n, imp.next_s
    imp.reset()
    old = reference.impacts_forces(imp, t, never_loose)
    assert (imp.force_n, imp.next_s) == (new_n, new_next)
    for a, b in zip(new, old, strict=True):
        assert (a is None) == (b is None)
        if a is not None:
            assert np.array(a).tobytes() == b.tobytes()
    force = (1.5, -0.0, 2.0e-3)
    xf, xf_old = [0.0] * 6, np.zeros(6)
    imp.add_object_wrench(xf, force, t)
    reference.add_object_wrench(imp, xf_old, np.array(force), t)
    assert np.array(xf).tobytes() == xf_old.tobytes()
    tool = np.array(imp.tool_wrench(force, t))
    assert tool.tobytes() == reference.tool_wrench(imp, np.array(force), t).tobytes()
