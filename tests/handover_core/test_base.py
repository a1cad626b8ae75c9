"""The base package's helpers, against numpy and by hand."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from handover_core.files import safe_name
from handover_core.stats import p50_p99
from handover_core.vec3 import add3, cross3, dot3, norm3

finite = st.floats(-1e6, 1e6, allow_nan=False)
vec = st.tuples(finite, finite, finite)


@given(vec, vec)
def test_vec3_is_numpys(a: tuple, b: tuple) -> None:
    assert cross3(a, b) == tuple(np.cross(a, b))
    assert math.isclose(norm3(a), float(np.linalg.norm(a)), rel_tol=1e-15, abs_tol=1e-300)
    assert add3(a, b) == tuple(np.add(a, b))
    assert dot3(a, b) == a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def test_vec3_by_hand() -> None:
    assert cross3((1.0, 0.0, 0.0), (0.0, 1.0, 0.0)) == (0.0, 0.0, 1.0)
    assert norm3((3.0, 4.0, 12.0)) == 13.0


def test_p50_p99() -> None:
    # numpy's linear interpolation over 0..100: rank 0.99 * 100 = 99.
    assert p50_p99(list(range(101))) == (50.0, 99.0)
    assert p50_p99([2.0, 4.0]) == (3.0, 2.0 + 0.99 * 2.0)
    p50, p99 = p50_p99([])
    assert math.isnan(p50) and math.isnan(p99)


def test_safe_name() -> None:
    assert safe_name("test 1/2:a.b-c_d") == "test_1_2_a.b-c_d"
