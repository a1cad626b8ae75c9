"""The closed loop's and the live node's MCAP files: written in a writer process,
byte-identical."""

from __future__ import annotations

import numpy as np
import pytest

from handover_core.errors import HandoverError
from handover_core.mcap_log import DeferredEpisodeMcap, EpisodeMcap, McapStream, McapWriterPool


def _ticks(n: int):
    rng = np.random.default_rng(0)
    for k in range(n):
        hand = rng.normal(size=3) if k % 3 else None  # tracking lost now and then
        if k == 7:
            hand = np.full(3, np.nan)  # tracked, but no number: written as it came
        yield k * 0.002, rng.normal(size=6), rng.normal(size=6), rng.normal(size=6), k > 40, hand


def test_deferred_files_equal_the_live_ones(tmp_path) -> None:
    live, deferred = tmp_path / "live.mcap", tmp_path / "deferred.mcap"
    with EpisodeMcap(live) as w:
        for t in _ticks(60):
            w.tick(*t)
    pool = McapWriterPool()
    try:
        with DeferredEpisodeMcap(deferred, pool) as w:
            for t in _ticks(60):
                w.tick(*t)
    finally:
        pool.close()
    assert deferred.read_bytes() == live.read_bytes()
    assert live.stat().st_size > 60 * 4 * 20


def test_a_streamed_file_equals_the_live_one(tmp_path) -> None:
    """A live node's recording: chunks to a writer process (a last one shorter), the same
    bytes as written tick by tick, on the wire's time line (t0 = 0, stamps as times)."""
    live, streamed = tmp_path / "live.mcap", tmp_path / "streamed.mcap"
    stamp_s = 1_700_000_000.123456789  # a wall-clock stamp as the node passes it
    ticks = [(stamp_s + t, *rest) for t, *rest in _ticks(60)]
    with EpisodeMcap(live, t0_ns=0) as w:
        for t in ticks:
            w.tick(*t)
    with McapStream(streamed, t0_ns=0, chunk_ticks=7) as w:
        for t in ticks:
            # The node's inputs come as tuples and lists, not arrays.
            w.tick(t[0], tuple(t[1].tolist()), t[2].tolist(), t[3].tolist(), t[4], t[5])
    assert streamed.read_bytes() == live.read_bytes()


def test_a_streamed_file_that_cannot_be_written_is_an_error(tmp_path) -> None:
    path = tmp_path / "no" / "such" / "folder" / "x.mcap"
    with (
        pytest.raises(HandoverError, match="writer process ended with 1"),
        McapStream(path, chunk_ticks=2) as w,
    ):
        for t in _ticks(5):
            w.tick(*t)
