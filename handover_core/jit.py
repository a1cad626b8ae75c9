"""How the kernels of the 500 Hz path are compiled (numba), in one place.

A kernel is a function on floats and float arrays whose Python body is also its
reference: `kernel(fn)` compiles it at its first call and caches the machine code
beside its module (`__pycache__`; numba's user cache where that folder is not
writable), so a machine compiles it once and later runs load it. `fastmath` stays off:
each kernel's floating point is IEEE, operation for operation, that of the same body run
by Python (`reference(fn)`), which the tests compare it with.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar

import numba

F = TypeVar("F", bound=Callable[..., Any])


def kernel(fn: F) -> F:
    """`fn` compiled (nopython, cached, IEEE floating point, released GIL); its Python
    body stays reachable as `reference(compiled)`."""
    return numba.njit(cache=True, nogil=True, fastmath=False)(fn)  # type: ignore[return-value]


def reference(compiled: Callable[..., Any]) -> Callable[..., Any]:
    """The Python function a `kernel` compiles: the plain reference path."""
    return compiled.py_func  # type: ignore[attr-defined]
