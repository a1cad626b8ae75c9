"""numpy's matrix-vector products on a 3x3 rotation row of MuJoCo (`xmat`, `ximat`:
(n, 9), row-major), to the bit, inside kernels (`handover_core.jit`).

numpy sends `r @ v` for a row-major 3x3 `r` to OpenBLAS's dgemv (transposed, three by
three), which is compiled with fused multiply-adds: each row comes out as
0 + fma(r2, v2, fma(r0, v0, r1 v1)). `r.T @ v` runs numpy's own loop, a plain sum from
0 in index order. The tests hold both to numpy's results on every kind of input (zeros
of either sign, tiny and huge values), so a numpy whose BLAS rounds otherwise fails them.
"""

from __future__ import annotations

import numpy as np

from handover_core.jit import fma, kernel
from handover_core.vec3 import Vec3


@kernel
def mat_vec(m: np.ndarray, i: int, v0: float, v1: float, v2: float) -> Vec3:
    """numpy's `m[i].reshape(3, 3) @ v`."""
    return (
        0.0 + fma(m[i, 2], v2, fma(m[i, 0], v0, m[i, 1] * v1)),
        0.0 + fma(m[i, 5], v2, fma(m[i, 3], v0, m[i, 4] * v1)),
        0.0 + fma(m[i, 8], v2, fma(m[i, 6], v0, m[i, 7] * v1)),
    )


@kernel
def mat_t_vec(m: np.ndarray, i: int, v0: float, v1: float, v2: float) -> Vec3:
    """numpy's `m[i].reshape(3, 3).T @ v`."""
    return (
        0.0 + m[i, 0] * v0 + m[i, 3] * v1 + m[i, 6] * v2,
        0.0 + m[i, 1] * v0 + m[i, 4] * v1 + m[i, 7] * v2,
        0.0 + m[i, 2] * v0 + m[i, 5] * v1 + m[i, 8] * v2,
    )
