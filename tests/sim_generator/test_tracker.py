"""The tracker model between the simulated cell and the controller (`TrackerModel`).

Expected values come from the configuration and the tick grid: a frame captured at tick
time τ (the first tick at or after `phase + k / rate_hz`) is first delivered at the first
tick at or after τ + latency and is stamped τ; the noise's and the dropouts' statistics
are the configured ones.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydantic import ValidationError

from sim_generator.config import SimConfig
from sim_generator.sensing_config import TrackerConfig
from sim_generator.tracker import TRACKER_STREAM, TrackerModel, episode_tracker

DT_S = 0.002  # the closed loop's 500 Hz tick
SEED = 11
# Six body points a fixed offset from the hand (wrist, elbow, shoulder, head, chest, pelvis).
BODY_OFFSETS_M = np.array(
    [[0.0, 0.0, -0.08], [0.25, 0.0, -0.1], [0.5, 0.1, 0.0], [0.5, 0.3, 0.3]]
    + [[0.55, 0.35, 0.1], [0.55, 0.35, -0.3]]
)


def moving(t_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Points that name their tick: the hand's x is the time."""
    hand = np.array([t_s, 2.0 * t_s, 3.0 * t_s])
    return hand, hand + BODY_OFFSETS_M


def still(_t_s: float) -> tuple[np.ndarray, np.ndarray]:
    hand = np.array([0.1, 0.2, 0.3])
    return hand, hand + BODY_OFFSETS_M


def cfg(**kw: object) -> TrackerConfig:
    base: dict[str, object] = {
        "enabled": True,
        "rate_hz": 30.0,
        "latency_s": 0.05,
        "noise_m": 0.0,
        "dropout_probability": 0.0,
        "dropout_burst_frames": None,
    }
    return TrackerConfig.model_validate(base | kw)


def run(model: TrackerModel, n_ticks: int, points=moving, visible=lambda t: True) -> list:
    out = []
    for k in range(n_ticks):
        t = k * DT_S
        hand, body = points(t)
        out.append(model.observe(t, hand, body, visible(t)))
    return out


def capture_ticks(phase_s: float, rate_hz: float, n_ticks: int) -> list[int]:
    """Tick index of every capture: the first tick at or after phase + k / rate."""
    ticks, k = [], 0
    while True:
        j = math.ceil((phase_s + k / rate_hz) / DT_S - 1e-6)
        if j >= n_ticks:
            return ticks
        ticks.append(j)
        k += 1


def frames(out: list) -> list:
    """The distinct frames delivered, in order."""
    seen, last = [], None
    for f in out:
        if f is not None and f is not last:
            seen.append(f)
            last = f
    return seen


def test_the_phase_is_the_streams_first_draw_within_one_frame_period():
    m = TrackerModel(cfg(), np.random.default_rng(SEED), DT_S)
    assert m.phase_s == np.random.default_rng(SEED).uniform(0.0, 1.0 / 30.0)
    assert 0.0 <= m.phase_s < 1.0 / 30.0


@pytest.mark.parametrize(("latency_s", "latency_ticks"), [(0.05, 25), (0.045, 23), (0.0, 0)])
def test_a_frame_captured_at_t_is_delivered_at_t_plus_the_latency_stamped_t(
    latency_s, latency_ticks
):
    n = 1500  # 3 s
    m = TrackerModel(cfg(latency_s=latency_s), np.random.default_rng(SEED), DT_S)
    out = run(m, n)
    caps = capture_ticks(m.phase_s, 30.0, n)
    # At tick i the newest frame is that of the last capture j with j + latency <= i.
    for i, f in enumerate(out):
        delivered = [j for j in caps if j + latency_ticks <= i]
        if not delivered:
            assert f is None, i
            continue
        j = delivered[-1]
        assert f.stamp_s == j * DT_S
        hand, body = moving(j * DT_S)  # the points of the capture's tick, not of i
        np.testing.assert_array_equal(f.hand_m, hand)
        np.testing.assert_array_equal(f.body_m, body)
    # The first frame reaches the controller exactly `latency` after its capture.
    first = next(i for i, f in enumerate(out) if f is not None)
    assert first == caps[0] + latency_ticks


def test_frames_come_at_the_configured_rate():
    n = 15001  # 0 .. 30 s
    m = TrackerModel(cfg(latency_s=0.0), np.random.default_rng(SEED), DT_S)
    got = frames(run(m, n))
    # Captures at phase + k/30 <= 30 s, 0 < phase < 1/30 s: k = 0 .. 899.
    assert len(got) == 900
    # 1/30 s on a 2 ms grid: 16 or 17 ticks apart (16.67 on average).
    gaps = np.diff([round(f.stamp_s / DT_S) for f in got])
    assert set(gaps.tolist()) <= {16, 17}
    assert (got[-1].stamp_s - got[0].stamp_s) / (len(got) - 1) == pytest.approx(
        1 / 30, abs=DT_S / len(got)
    )


def test_the_noise_is_gaussian_with_the_configured_std_independent_per_point_and_frame():
    sigma = 0.003
    m = TrackerModel(cfg(latency_s=0.0, noise_m=sigma), np.random.default_rng(SEED), DT_S)
    got = frames(run(m, 100_000, points=still))  # 200 s: 6000 frames of 7 points
    hand, body = still(0.0)
    err = np.array([np.vstack([f.hand_m - hand, f.body_m - body]) for f in got])
    assert err.shape == (6000, 7, 3)
    flat = err.reshape(len(got), 21)
    # 126000 samples: the std's standard error is 0.2 %, the mean's 8.5 µm.
    assert flat.std() == pytest.approx(sigma, rel=0.015)
    assert abs(flat.mean()) < 3e-5
    # Every axis of every point (6000 samples each: standard error 0.9 %).
    np.testing.assert_allclose(flat.std(axis=0), sigma, rtol=0.05)
    # Gaussian: 68.3 % within one std, 95.4 % within two (N(0, 1) table).
    assert np.mean(np.abs(flat) < sigma) == pytest.approx(0.6827, abs=0.006)
    assert np.mean(np.abs(flat) < 2 * sigma) == pytest.approx(0.9545, abs=0.003)
    # Independent over points and axes, and from frame to frame (correlations' standard
    # error 1/sqrt(6000) = 0.013).
    corr = np.corrcoef(flat.T)
    assert np.abs(corr[~np.eye(21, dtype=bool)]).max() < 0.06
    lag1 = [np.corrcoef(flat[1:, c], flat[:-1, c])[0, 1] for c in range(21)]
    assert np.abs(lag1).max() < 0.06


def lost_flags(model: TrackerModel, n_ticks: int) -> np.ndarray:
    """For every capture, whether its frame never came (latency 0: it comes at once)."""
    got = {round(f.stamp_s / DT_S) for f in frames(run(model, n_ticks, points=still))}
    return np.array([j not in got for j in capture_ticks(model.phase_s, 30.0, n_ticks)])


def test_frames_are_lost_independently_at_the_configured_rate():
    m = TrackerModel(cfg(latency_s=0.0, dropout_probability=0.1), np.random.default_rng(SEED), DT_S)
    lost = lost_flags(m, 300_000)  # 600 s: 18000 captures
    assert len(lost) == 18000 and m.captured == 18000 and m.dropped == lost.sum()
    # Standard error sqrt(0.1 * 0.9 / 18000) = 0.0022.
    assert lost.mean() == pytest.approx(0.1, abs=0.01)
    # Independent: a loss after a loss as likely as any (standard error 0.007).
    assert lost[1:][lost[:-1]].mean() == pytest.approx(0.1, abs=0.03)


def run_lengths(lost: np.ndarray) -> np.ndarray:
    edges = np.diff(np.concatenate([[0], lost.astype(int), [0]]))
    return np.flatnonzero(edges == -1) - np.flatnonzero(edges == 1)


def test_bursts_of_losses_have_the_configured_mean_length_and_rate():
    m = TrackerModel(
        cfg(latency_s=0.0, dropout_probability=0.1, dropout_burst_frames=3.0),
        np.random.default_rng(SEED),
        DT_S,
    )
    lost = lost_flags(m, 300_000)
    # Gilbert's chain: the stationary loss rate is the configured one (runs of mean 3
    # inflate its standard error about sqrt(5) times, to 0.005).
    assert lost.mean() == pytest.approx(0.1, abs=0.02)
    # Run lengths geometric with mean 3 (std sqrt(6); ~600 runs: standard error 0.1).
    runs = run_lengths(lost)
    assert runs.mean() == pytest.approx(3.0, abs=0.35)
    # After a loss, the next frame is lost with probability 1 - 1/3.
    assert lost[1:][lost[:-1]].mean() == pytest.approx(2 / 3, abs=0.04)


def test_no_frame_is_captured_while_the_person_is_not_visible():
    n = 1500
    lo, hi = 1.0, 1.5  # s: the tracking loss
    m = TrackerModel(cfg(latency_s=0.05), np.random.default_rng(SEED), DT_S)
    out = run(m, n, visible=lambda t: not lo <= t < hi)
    stamps = [f.stamp_s for f in frames(out)]
    assert not [s for s in stamps if lo <= s < hi]
    caps = [j * DT_S for j in capture_ticks(m.phase_s, 30.0, n)]
    before = max(c for c in caps if c < lo)
    after = min(c for c in caps if c >= hi)
    # The frame captured just before the loss still arrives during it (latency), then
    # the controller's newest frame stays that one until the first capture after it.
    i_before = round((before + 0.05) / DT_S)
    assert out[i_before].stamp_s == before
    i_after = round((after + 0.05) / DT_S)
    assert all(f.stamp_s == before for f in out[i_before:i_after])
    assert out[i_after].stamp_s == after


def test_a_tracking_loss_does_not_move_the_later_draws():
    kw = {"latency_s": 0.0, "noise_m": 0.003, "dropout_probability": 0.2}
    seen = frames(run(TrackerModel(cfg(**kw), np.random.default_rng(SEED), DT_S), 1500))
    lossy = frames(
        run(
            TrackerModel(cfg(**kw), np.random.default_rng(SEED), DT_S),
            1500,
            visible=lambda t: not 1.0 <= t < 1.5,
        )
    )
    after_seen = [f for f in seen if f.stamp_s >= 1.5]
    after_lossy = [f for f in lossy if f.stamp_s >= 1.5]
    assert len(after_seen) == len(after_lossy) > 0
    for a, b in zip(after_seen, after_lossy, strict=True):
        assert a.stamp_s == b.stamp_s
        np.testing.assert_array_equal(a.hand_m, b.hand_m)
        np.testing.assert_array_equal(a.body_m, b.body_m)


def as_arrays(out: list) -> tuple[np.ndarray, np.ndarray]:
    got = frames(out)
    return np.array([f.stamp_s for f in got]), np.array([f.body_m for f in got])


def test_the_same_seed_gives_the_same_frames_and_reset_restarts_them():
    kw = {"noise_m": 0.003, "dropout_probability": 0.1, "dropout_burst_frames": 2.0}
    a = TrackerModel(cfg(**kw), np.random.default_rng(SEED), DT_S)
    first = as_arrays(run(a, 2000))
    again = as_arrays(run(TrackerModel(cfg(**kw), np.random.default_rng(SEED), DT_S), 2000))
    a.reset()
    after_reset = as_arrays(run(a, 2000))
    for x in (again, after_reset):
        np.testing.assert_array_equal(x[0], first[0])
        np.testing.assert_array_equal(x[1], first[1])
    other = as_arrays(run(TrackerModel(cfg(**kw), np.random.default_rng(SEED + 1), DT_S), 2000))
    assert other[0].shape != first[0].shape or not np.array_equal(other[1], first[1])


def test_disabled_is_the_truth_at_every_visible_tick_stamped_with_it():
    # Whatever the other fields say: the closed loop as it was before the tracker.
    off = cfg(enabled=False, latency_s=0.1, noise_m=0.01, dropout_probability=0.5)
    m = TrackerModel(off, np.random.default_rng(SEED), DT_S)
    assert m.observe(0.0, *moving(0.0), False) is None  # nothing seen yet
    last = None
    for k in range(1, 500):
        t = k * DT_S
        hand, body = moving(t)
        visible = not 200 <= k < 300
        f = m.observe(t, hand, body, visible)
        if visible:
            # The very arrays handed in, stamped with the tick.
            assert f.stamp_s == t and f.hand_m is hand and f.body_m is body
            last = f
        else:
            assert f is last  # the last one seen, as the loop kept it


def test_an_episodes_tracker_draws_from_its_own_stream():
    sim = SimConfig.model_validate({"tracker": {"enabled": True}})
    m = episode_tracker(sim, 3, 5)
    rng = np.random.default_rng(np.random.SeedSequence([3, 5, TRACKER_STREAM]))
    assert m.phase_s == rng.uniform(0.0, 1.0 / sim.tracker.rate_hz)
    assert m.dt_s == 1.0 / sim.physics.control_rate_hz
    assert TRACKER_STREAM not in (0, 1, 7)  # the scenario's, the sensor's, the faults'


def test_impossible_tracker_configs_are_rejected():
    with pytest.raises(ValidationError, match="control_rate_hz"):
        SimConfig.model_validate({"tracker": {"rate_hz": 1000.0}})
    # P(lost | delivered) = 0.9 / (0.1 * 1) = 9 > 1: no chain has that rate.
    with pytest.raises(ValidationError, match="bursts"):
        TrackerConfig(dropout_probability=0.9, dropout_burst_frames=1.0)
    with pytest.raises(ValidationError):
        TrackerConfig(dropout_probability=1.0)
