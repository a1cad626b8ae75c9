"""`handover_core.collector.collector_held`: the collector off inside, as it was after."""

from __future__ import annotations

import gc
import weakref

import pytest

from handover_core.collector import collector_held


@pytest.mark.parametrize("enabled", [True, False])
def test_the_collector_is_off_inside_and_restored_after(enabled):
    was = gc.isenabled()
    try:
        (gc.enable if enabled else gc.disable)()
        with collector_held():
            assert not gc.isenabled()
        assert gc.isenabled() is enabled
        with pytest.raises(RuntimeError), collector_held():
            raise RuntimeError("an episode that fails")
        assert gc.isenabled() is enabled
    finally:
        (gc.enable if was else gc.disable)()


def test_garbage_from_before_is_collected_on_entry():
    class Node:
        other: object

    a, b = Node(), Node()
    a.other, b.other = b, a  # a cycle only the collector frees
    gone = weakref.ref(a)
    del a, b
    was = gc.isenabled()
    gc.disable()
    try:
        assert gone() is not None  # not freed by reference counting
        with collector_held():
            assert gone() is None
    finally:
        (gc.enable if was else gc.disable)()
