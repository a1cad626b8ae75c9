"""The kernels' arithmetic: `fma` rounds once in both paths, and `handover_core.mat3`'s
products are numpy's to the bit."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from handover_core.jit import fma, kernel, reference
from handover_core.mat3 import mat_t_vec, mat_vec


@kernel
def fused(a: float, b: float, c: float) -> float:
    return fma(a, b, c)


# Finite doubles of every kind: zeros of either sign, subnormals, up to where products
# of three stay finite.
FLOATS = st.floats(-1e100, 1e100, allow_nan=False, allow_infinity=False, allow_subnormal=True)
SPECIAL = np.array([0.0, -0.0, 1.0, -1.0, 3.0, 1e-300, -1e-300, 5e-324, 1e100, 0.1])


def same(a: float | np.ndarray, b: float | np.ndarray) -> bool:
    """Equal to the bit (a zero's sign too)."""
    return np.asarray(a, dtype=np.float64).tobytes() == np.asarray(b, dtype=np.float64).tobytes()


def test_fma_rounds_once() -> None:
    # 0.1 * 10 rounds to 1 exactly; fused, the product's tail 2^-54 survives.
    assert 0.1 * 10.0 - 1.0 == 0.0
    assert fused(0.1, 10.0, -1.0) == reference(fused)(0.1, 10.0, -1.0) == 2.0**-54
    assert same(fused(-0.0, 1.0, -0.0), -0.0) and same(reference(fused)(-0.0, 1.0, -0.0), -0.0)
    assert same(fused(1.0, -1.0, 1.0), 0.0) and same(reference(fused)(1.0, -1.0, 1.0), 0.0)


@given(FLOATS, FLOATS, FLOATS)
def test_fma_is_the_same_in_a_kernel_and_in_python(a: float, b: float, c: float) -> None:
    assert same(fused(a, b, c), reference(fused)(a, b, c))


@settings(max_examples=300)
@given(arrays(np.float64, (4, 9), elements=FLOATS), arrays(np.float64, 3, elements=FLOATS))
def test_mat3_products_are_numpys(m: np.ndarray, v: np.ndarray) -> None:
    with np.errstate(all="ignore"):
        r = m[2].reshape(3, 3)
        assert same(mat_vec(m, 2, *v.tolist()), r @ v)
        assert same(mat_t_vec(m, 2, *v.tolist()), r.T @ v)
    assert same(reference(mat_vec)(m, 2, *v.tolist()), mat_vec(m, 2, *v.tolist()))
    assert same(reference(mat_t_vec)(m, 2, *v.tolist()), mat_t_vec(m, 2, *v.tolist()))


def test_mat3_products_are_numpys_on_many_draws() -> None:
    """A rounding rule other than numpy's shows on a fraction of the draws (the plain sum
    for `r @ v`: 70% of them); 30 000 draws, rotations and special values alike."""
    rng = np.random.default_rng(41)
    for i in range(30_000):
        if i % 3 == 0:
            m, v = rng.choice(SPECIAL, size=(1, 9)), rng.choice(SPECIAL, size=3)
        elif i % 3 == 1:
            q = np.linalg.qr(rng.normal(size=(3, 3)))[0]
            m, v = q.reshape(1, 9), rng.normal(size=3)
        else:
            m, v = rng.normal(size=(1, 9)) * 10.0 ** rng.integers(-8, 8), rng.normal(size=3)
        r = m[0].reshape(3, 3)
        assert same(mat_vec(m, 0, *v.tolist()), r @ v), (m, v)
        assert same(mat_t_vec(m, 0, *v.tolist()), r.T @ v), (m, v)
