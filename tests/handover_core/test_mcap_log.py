"""The closed loop's MCAP files: written in a writer process, byte-identical."""

from __future__ import annotations

import numpy as np

from handover_core.mcap_log import DeferredEpisodeMcap, EpisodeMcap, McapWriterPool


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
