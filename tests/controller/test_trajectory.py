"""Quintic planning, spline interpolation and path-velocity decomposition."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from controller.trajectory import (
    PathFollower,
    SplinePath,
    quintic_coefficients,
    quintic_duration,
)

vec = arrays(np.float64, 6, elements=st.floats(-2, 2))


def _eval(c, t, der=0):
    coef = c.copy()
    for _ in range(der):
        coef = coef[1:] * np.arange(1, coef.shape[0])[:, None]
    return (t ** np.arange(coef.shape[0])) @ coef


@settings(max_examples=50, deadline=None)
@given(vec, vec, vec, vec, st.floats(0.2, 5.0))
def test_quintic_boundary_conditions(q0, qf, v0, a0, t):
    c = quintic_coefficients(q0, qf, t, v0, a0)
    np.testing.assert_allclose(_eval(c, 0.0), q0, atol=1e-9)
    np.testing.assert_allclose(_eval(c, 0.0, 1), v0, atol=1e-9)
    np.testing.assert_allclose(_eval(c, 0.0, 2), a0, atol=1e-9)
    np.testing.assert_allclose(_eval(c, t), qf, atol=1e-8)
    np.testing.assert_allclose(_eval(c, t, 1), 0.0, atol=1e-7)
    np.testing.assert_allclose(_eval(c, t, 2), 0.0, atol=1e-6)


def test_rest_to_rest_quintic_is_the_classic_polynomial():
    c = quintic_coefficients(np.zeros(1), np.ones(1), 1.0)
    np.testing.assert_allclose(c[:, 0], [0, 0, 0, 10, -15, 6], atol=1e-12)


def test_duration_respects_the_binding_limit():
    q0, qf = np.zeros(6), np.array([1.0, 0, 0, 0, 0, 0.1])
    qd_max, qdd_max = np.full(6, 1.0), np.full(6, 100.0)
    t = quintic_duration(q0, qf, qd_max, qdd_max, 0.1)
    assert t == pytest.approx(15 / 8)  # peak speed 15/8 h/T = 1 rad/s
    ts = np.linspace(0, t, 2001)
    c = quintic_coefficients(q0, qf, t)
    peak = np.max(np.abs(np.stack([_eval(c, x, 1) for x in ts])), axis=0)
    assert peak[0] == pytest.approx(1.0, rel=1e-6)
    t_acc = quintic_duration(q0, qf, np.full(6, 100.0), np.full(6, 1.0), 0.1)
    assert t_acc == pytest.approx(np.sqrt(10 / np.sqrt(3)))
    assert quintic_duration(q0, q0, qd_max, qdd_max, 0.7) == 0.7


def test_spline_interpolates_the_quintic():
    q0, qf = np.zeros(6), np.linspace(-1, 1, 6)
    path = SplinePath.quintic(q0, qf, 2.0, 50)
    c = path.coefficients
    for s in np.linspace(0, 2.0, 50)[:-1]:  # at the knots: exact
        np.testing.assert_allclose(path.sample(s).q, _eval(c, s), atol=1e-12)
    for s in np.linspace(0.01, 1.99, 37):  # in between: within the spline's error
        smp = path.sample(s)
        np.testing.assert_allclose(smp.q, _eval(c, s), atol=1e-6)
        np.testing.assert_allclose(smp.dq_ds, _eval(c, s, 1), atol=1e-4)
        np.testing.assert_allclose(smp.d2q_ds2, _eval(c, s, 2), atol=2e-2)
    end = path.sample(2.5)
    assert end.finished
    np.testing.assert_allclose(end.q, qf, atol=1e-12)
    np.testing.assert_array_equal(end.dq_ds, np.zeros(6))


@settings(max_examples=25, deadline=None)
@given(vec, vec, vec, st.floats(0.3, 4.0))
def test_float_samples_equal_the_array_samples(qf, v0, a0, t):
    path = SplinePath.quintic(np.zeros(6), qf, t, 50, v0, a0)
    for s in [-0.1, 0.0, *np.linspace(0.0, t, 23).tolist(), t * 0.999, t, t + 1.0]:
        smp = path.sample(s)
        q, dq, d2q, fin = path.sample_values(s)
        assert fin == smp.finished
        np.testing.assert_array_equal(q, smp.q)
        np.testing.assert_array_equal(dq, smp.dq_ds)
        np.testing.assert_array_equal(d2q, smp.d2q_ds2)


def test_path_velocity_decomposition_with_alpha():
    path = SplinePath.quintic(np.zeros(6), np.ones(6), 1.0, 50)
    f = PathFollower(path)
    f.advance(0.5, 0.002)
    assert f.s == pytest.approx(0.001)  # s <- s + alpha T_r (Euler)
    q, qd, qdd, fin = f.desired()
    smp = path.sample(0.001)
    np.testing.assert_array_equal(q, smp.q)
    np.testing.assert_array_equal(qd, smp.dq_ds)  # nominal rate; alpha scales the command
    np.testing.assert_array_equal(qdd, smp.d2q_ds2)
    # alpha = 0.5 throughout: the path takes twice its nominal time.
    f = PathFollower(path)
    ticks = 0
    while not f.desired()[3]:
        f.advance(0.5, 0.002)
        ticks += 1
    assert ticks == 1000


@settings(max_examples=25, deadline=None)
@given(vec, st.floats(0.05, 0.95))
def test_replanning_is_continuous(q_new, frac):
    path = SplinePath.quintic(np.zeros(6), np.ones(6), 2.0, 50)
    f = PathFollower(path)
    f.s = frac * 2.0
    before = path.sample(f.s)
    f.replan(q_new, np.full(6, 2.0), np.full(6, 3.0), 0.5, 50)
    after = f.path.sample(0.0)
    np.testing.assert_allclose(after.q, before.q, atol=1e-12)
    np.testing.assert_allclose(after.dq_ds, before.dq_ds, atol=1e-9)
    # The new quintic starts with the old path acceleration exactly; its spline within
    # the interpolation error of 50 knots.
    np.testing.assert_allclose(2 * f.path.coefficients[2], before.d2q_ds2, atol=1e-12)
    np.testing.assert_allclose(after.d2q_ds2, before.d2q_ds2, atol=5e-2)
    np.testing.assert_allclose(f.path.sample(1e9).q, q_new, atol=1e-9)
