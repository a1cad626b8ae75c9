"""How the kernels of the 500 Hz path are compiled (numba), in one place.

A kernel is a function on floats and float arrays whose Python body is also its
reference: `kernel(fn)` compiles it at its first call and caches the machine code
beside its module (`__pycache__`; numba's user cache where that folder is not
writable), so a machine compiles it once and later runs load it. `fastmath` stays off:
each kernel's floating point is IEEE, operation for operation, that of the same body run
by Python (`reference(fn)`), which the tests compare it with.

`fma(a, b, c)` is IEEE 754's fused multiply-add (one rounding) in both: LLVM's
`llvm.fma` in a kernel, exact rational arithmetic in Python. It is there for kernels
that must give what a library computes with fused multiply-adds (numpy's `@` on a 3x3
matrix goes to OpenBLAS, whose kernels use them: `handover_core.mat3`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from fractions import Fraction
from typing import Any, TypeVar

import numba
from llvmlite import ir
from numba.core import types
from numba.extending import intrinsic, overload

F = TypeVar("F", bound=Callable[..., Any])


def kernel(fn: F) -> F:
    """`fn` compiled (nopython, cached, IEEE floating point, released GIL); its Python
    body stays reachable as `reference(compiled)`."""
    return numba.njit(cache=True, nogil=True, fastmath=False)(fn)  # type: ignore[return-value]


def reference(compiled: Callable[..., Any]) -> Callable[..., Any]:
    """The Python function a `kernel` compiles: the plain reference path."""
    return compiled.py_func  # type: ignore[attr-defined]


def fma(a: float, b: float, c: float) -> float:
    """a * b + c rounded once (IEEE 754 fusedMultiplyAdd), for finite a, b, c."""
    exact = Fraction(a) * Fraction(b) + Fraction(c)
    if exact == 0:
        return a * b + c  # an exact zero: its sign as IEEE gives it (a * b exact then)
    try:
        return float(exact)  # Fraction rounds to the nearest double, ties to even
    except OverflowError:
        return math.copysign(math.inf, exact)


@intrinsic
def _llvm_fma(typingctx: Any, a: Any, b: Any, c: Any) -> Any:
    sig = types.float64(types.float64, types.float64, types.float64)

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        d = ir.DoubleType()
        fn = builder.module.declare_intrinsic("llvm.fma", [d], ir.FunctionType(d, [d, d, d]))
        return builder.call(fn, args)

    return sig, codegen


@overload(fma)
def _fma_in_kernels(a: Any, b: Any, c: Any) -> Any:
    if not all(isinstance(x, types.Float | types.Integer) for x in (a, b, c)):
        return None

    def impl(a: Any, b: Any, c: Any) -> Any:
        return _llvm_fma(float(a), float(b), float(c))

    return impl
