"""Impacts: found where they are, placed before the pull, added only where allowed."""

from __future__ import annotations

import numpy as np

from handover_ml.augment import (
    AugmentConfig,
    Impact,
    ImpactConfig,
    SyntheticImpacts,
    augment_windows,
    find_impacts,
    inject_impact,
    store_impacts,
    synthetic_impacts,
)


def _recording() -> np.ndarray:
    """3000 readings at a 2 N offset, two 10 N bumps on fx at 1000..1049 and 2000..2029,
    and a lasting 1 N shift of fy after the second."""
    w = np.zeros((3000, 6), dtype=np.float32)
    w[:, 2] = 2.0
    w[1000:1050, 0] += 10.0
    w[2000:2030, 0] += 10.0
    w[2030:, 1] += 1.0
    return w


def test_find_impacts_positions_and_zero_edges() -> None:
    cfg = ImpactConfig(level_n=2.0, pre_readings=50, post_readings=150, edge_readings=10)
    imps = find_impacts(_recording(), cfg, "rec")
    assert [(i.start, i.length) for i in imps] == [(950, 250), (1950, 230)]
    # Detrended: the cut starts and ends at zero (the 2 N offset is gone); the bump
    # survives at 10 N.
    first = imps[0].delta
    assert np.abs(first[:10]).max() == 0.0 and np.abs(first[-10:]).max() == 0.0
    assert [i.delta[:, 0].max() for i in imps] == [10.0, 10.0]
    # The lasting 1 N fy shift is taken out by the ramp between the two edge means
    # (what is left at the edges is the ramp's slope over half an edge, < 0.05 N).
    second = imps[1].delta
    assert np.abs(second[:10, 1]).max() < 0.05 and np.abs(second[-10:, 1]).max() < 0.05


def test_store_impacts_reads_only_disturbances(real_store) -> None:
    imps = store_impacts(real_store, ImpactConfig())
    assert len(imps) == 5
    assert {i.source for i in imps} == {"Disturbances/Test 5 - [2024-02-19 -- 15-12-40]"}
    assert [i.start for i in imps] == [1694, 2740, 4728, 5430, 6557]


def test_inject_impact_before_the_pull() -> None:
    imp = Impact(np.ones((100, 6), dtype=np.float32), "x", 0)
    w = np.zeros((2000, 6), dtype=np.float32)
    rng = np.random.default_rng(0)
    # release 1999, open_len 100, early_tol 250: the impact must end by 1650.
    for _ in range(200):
        out, start = inject_impact(w, 1999, imp, rng, 100, 250, earliest_start=500)
        assert 500 <= start <= 1550
        assert out[start : start + 100].sum() == 600.0 and out.sum() == 600.0
    assert w.sum() == 0.0  # the input is untouched
    assert inject_impact(w[:700], 699, imp, rng, 100, 250, 500) is None  # no room


def test_augment_windows_never_reaches_the_pull() -> None:
    imp = Impact(np.ones((60, 6), dtype=np.float32), "x", 0)
    cfg = AugmentConfig(probability=1.0, scale_range=(1.0, 1.0), min_overlap=10)
    rng = np.random.default_rng(3)
    b, length = 400, 100
    start = rng.integers(0, 900, size=b)
    limit = np.full(b, 800)
    w = np.zeros((b, length, 6), dtype=np.float32)
    hit = augment_windows(w, start, limit, [imp], cfg, rng)
    for j in range(b):
        rows = np.flatnonzero(w[j, :, 0])
        if not hit[j]:
            assert len(rows) == 0
            # only windows with no room for 10 impact readings before 800 miss out
            assert start[j] + 10 > 800
            continue
        assert len(rows) >= 10
        assert start[j] + rows.max() < 800  # every impact reading before the pull
    assert hit.sum() > 300


def test_synthetic_impacts_shape() -> None:
    cfg = SyntheticImpacts(
        peak_n=(5.0, 5.0),
        duration_ms=(100.0, 100.0),
        ring_ratio=(0, 0),
        ring_decay_ms=(40.0, 40.0),
        lever_m=(0.1, 0.1),
    )
    imps = synthetic_impacts(20, cfg, 500.0, np.random.default_rng(0))
    for imp in imps:
        f, t = imp.delta[:, :3].astype(np.float64), imp.delta[:, 3:].astype(np.float64)
        # Length: 100 ms pulse + 5 decay times of 40 ms at 500 Hz, plus one reading.
        assert imp.length == 151
        assert np.abs(imp.delta[[0, -1]]).max() < 1e-6
        assert np.isclose(np.linalg.norm(f, axis=1).max(), 5.0, atol=1e-3)
        # Torque of a force through a lever arm: perpendicular to the force, |τ| = |r×F|.
        assert np.abs(np.einsum("ij,ij->i", f, t)).max() < 1e-4
        assert np.linalg.norm(t, axis=1).max() <= 0.1 * 5.0 + 1e-4
