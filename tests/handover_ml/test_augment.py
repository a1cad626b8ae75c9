"""Impacts: found where they are, placed before the pull, added only where allowed;
held pulls and offset drift: the values they add, exactly, and where."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from handover_core.config import parse_config
from handover_core.errors import ConfigError
from handover_ml.augment import (
    AugmentConfig,
    DriftConfig,
    HoldConfig,
    Impact,
    ImpactConfig,
    SyntheticImpacts,
    augment_windows,
    drift_windows,
    find_impacts,
    held_window,
    hold_windows,
    inject_impact,
    still_noise,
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


def _handover(n: int = 2000, noise: bool = False) -> np.ndarray:
    """A handover of `n` readings: 1 N on fz with a slow 0.5 N/s drift on fx, then
    from reading n - 200 a 10 N pull on fy (ty 0.5 N·m) up to the key press, the last
    reading; with `noise`, ±0.1 N alternating on fz throughout."""
    w = np.zeros((n, 6), dtype=np.float64)
    w[:, 2] = 1.0
    w[:, 0] = 0.5 * np.arange(n) / 500.0
    w[n - 200 :, 1] = 10.0
    w[n - 200 :, 4] = 0.5
    if noise:
        w[:, 2] += np.where(np.arange(n) % 2, 0.1, -0.1)
    return w.astype(np.float32)


def test_held_window_continues_the_key_press_level_and_relaxes() -> None:
    w = _handover()
    ref = w[:50].astype(np.float64).mean(axis=0)
    cfg = HoldConfig(relax_fraction=(0.5, 0.5), relax_tau_s=(0.2, 0.2), level_readings=10)
    out = held_window(
        w, 1999, ref, still_noise(w, 1999, cfg), 100, 500, cfg, 500.0, np.random.default_rng(0)
    )
    assert out.shape == (500, 6) and out.dtype == np.float32
    # The first 400 readings are the episode's last 400, up to the key press.
    np.testing.assert_array_equal(out[:400], w[1600:2000])
    # Held: the change at the key press (mean of the last 10 readings, from the
    # reference) loses half of itself with a 0.2 s time constant; the still start is a
    # straight line (the drift), so after detrending there is no noise to add.
    change = w[1990:2000].astype(np.float64).mean(axis=0) - ref
    t = np.arange(1, 101) / 500.0
    expect = ref + change * (1 - 0.5 * (1 - np.exp(-t / 0.2)))[:, None]
    np.testing.assert_allclose(out[400:], expect, atol=2e-5)
    assert out[-1, 1] == pytest.approx(10.0 * (1 - 0.5 * (1 - np.exp(-1.0))), abs=1e-4)


def test_held_window_noise_is_the_episodes_still_start() -> None:
    w = _handover(noise=True)
    ref = w[:50].astype(np.float64).mean(axis=0)
    cfg = HoldConfig(relax_fraction=(0.0, 0.0), still_readings=1000)
    out = held_window(
        w, 1999, ref, still_noise(w, 1999, cfg), 300, 500, cfg, 500.0, np.random.default_rng(1)
    )
    level = w[1990:2000].astype(np.float64).mean(axis=0)
    held = out[200:].astype(np.float64) - level
    # fz carries the still start's alternating ±0.1 N (detrended: its mean, 1 N, and
    # the fx drift are gone; the line fitted through an alternating run is off by
    # < 0.001 N); every other channel holds its level exactly.
    np.testing.assert_allclose(np.abs(held[:, 2]), 0.1, atol=1e-3)
    assert np.all(held[1:, 2] * held[:-1, 2] < 0)  # still alternating: one copied run
    np.testing.assert_allclose(held[:, [0, 1, 3, 4, 5]], 0.0, atol=1e-4)
    # A hold longer than the window: the window is all hold.
    long = held_window(
        w, 1999, ref, still_noise(w, 1999, cfg), 800, 500, cfg, 500.0, np.random.default_rng(2)
    )
    assert np.abs(long[:, 1] - 10.0).max() < 1e-4


@settings(max_examples=60, deadline=None)
@given(
    release=st.integers(600, 3000),
    rise=st.integers(1, 450),
    keep=st.integers(0, 200),
    seed=st.integers(0, 2**16),
)
def test_hold_windows_keep_the_rise_in_view(release: int, rise: int, keep: int, seed: int) -> None:
    length, n = 500, release + 1
    w = _handover(n)
    first = release - rise  # first open label
    cfg = HoldConfig(probability=1.0, duration_s=(0.0, 1.5), keep_before_readings=keep)
    b = 16
    labels = np.array([1, 0] * (b // 2))
    windows = np.zeros((b, length, 6), dtype=np.float32)
    episodes = [w] * b
    releases = [release] * (b - 2) + [None, None]  # the last two: disturbances
    held = hold_windows(
        windows,
        labels,
        episodes,
        releases,
        [first] * b,
        np.zeros((b, 6)),
        [still_noise(w, release, cfg)] * b,
        cfg,
        500.0,
        np.random.default_rng(seed),
    )
    longest = min(750, length - 1 - rise - keep)
    for j in range(b):
        if labels[j] == 0 or releases[j] is None or longest < 1:
            assert held[j] == 0 and not windows[j].any()
            continue
        assert 1 <= held[j] <= longest
        # The window starts at or before `keep` readings ahead of the first open label.
        start = release + held[j] - length + 1
        assert start <= first - keep
        np.testing.assert_array_equal(windows[j, : length - held[j]], w[start : release + 1])


def test_drift_windows_accumulate_from_the_episode_start() -> None:
    cfg = DriftConfig(probability=1.0, rate_std_per_s=(1.0, 1.0, 1.0, 0.1, 0.1, 0.1))
    b, length = 32, 50
    start = np.arange(b) * 100
    w = np.zeros((b, length, 6), dtype=np.float32)
    hit = drift_windows(w, start, cfg, 500.0, np.random.default_rng(0))
    assert hit.all()
    t_s = (start[:, None] + np.arange(length)) / 500.0
    for j in range(b):
        rate = w[j, -1] / t_s[j, -1]
        # A straight line through zero at the episode's first reading, per channel.
        np.testing.assert_allclose(w[j], t_s[j][:, None] * rate[None, :], atol=1e-5)
    rates = np.stack([w[j, -1] / t_s[j, -1] for j in range(1, b)])
    assert np.abs(rates[:, :3]).mean() > 5 * np.abs(rates[:, 3:]).mean()
    none = np.zeros((b, length, 6), dtype=np.float32)
    assert not drift_windows(none, start, DriftConfig(), 500.0, np.random.default_rng(0)).any()
    assert not none.any()


@pytest.mark.parametrize(
    ("hold", "message"),
    [
        ({"duration_s": [1.0, 0.5]}, "duration_s"),
        ({"relax_fraction": [0.0, 1.5]}, "at most 1"),
        ({"relax_tau_s": [0.0, 1.0]}, "positive"),
        ({"probability": 1.5}, "probability"),
    ],
)
def test_hold_config_errors(hold: dict, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        parse_config(AugmentConfig, {"hold": hold})
