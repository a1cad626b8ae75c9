"""The cyclic garbage collector held off while an episode ticks (`collector_held`)."""

from __future__ import annotations

import gc
from collections.abc import Iterator
from contextlib import contextmanager


@contextmanager
def collector_held() -> Iterator[None]:
    """The cyclic garbage collector off inside, the garbage collected before: a tick
    loop makes none that needs it (its objects go by reference counting; a collection
    after an episode's ticks finds 0 objects), but its allocations set the collector off
    in the middle of a tick (measured on the simulated cell in lockstep, 2 episodes: 22
    young collections of ~0.15 ms and one older of ~2.2 ms, in a 2 ms period)."""
    gc.collect()
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()
