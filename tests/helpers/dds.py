"""DDS domains for the tests: a block of its own for each test module, the xdist workers
in disjoint halves of ROS 2's 0-232, so that no two tests that run at once share one."""

from __future__ import annotations

import os

FIRST, LAST = 1, 232  # ROS 2's domain ids (0, the default, left to the user's nodes)
_next: dict[str, int] = {}


def domain_block(n: int) -> int:
    """The first of `n` consecutive domains no other module of this worker uses."""
    worker = int(os.environ.get("PYTEST_XDIST_WORKER", "gw0").removeprefix("gw"))
    workers = max(int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1")), 1)
    span = (LAST - FIRST + 1) // workers
    lo = FIRST + worker * span
    first = _next.get("next", lo)
    if first + n > lo + span:
        raise RuntimeError(f"no {n} DDS domains left in {lo}-{lo + span - 1}")
    _next["next"] = first + n
    return first
