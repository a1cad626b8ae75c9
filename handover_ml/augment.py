"""Impacts: cut from disturbance recordings, added to handover episodes.

A person who cannot see the object fumbles for it: bumps on the object or the sensor
that must not open the gripper (paper Sec. V, the disturbance recordings). An impact
is found where the force leaves its running median (a `median_readings` window) by
more than `level_n`; it is cut from `pre_readings` before the first to `post_readings`
after the last reading above the level (readings closer than `merge_readings` belong
to one impact). What is added to an episode is the change the impact causes: the cut
minus the straight line between its first and last `edge_readings` means, so it starts
and ends at zero and a lasting offset of the recording does not leak in.

Impacts are placed before the pull: they end at least `early_tol` readings before the
label window starts, so a release they trigger is premature by the evaluation's rule.

Held pulls (`HoldConfig`): a handover continued past its key press, the person still
pulling, labelled open. The recordings end at the key press (the gripper opened there),
so without them a detector has never seen a pull that lasts, and in closed loop a
release missed at the start of the pull is never made: the person keeps pulling, the
windows leave everything the detector was trained on and its output falls.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from pydantic import Field, model_validator
from scipy.ndimage import median_filter

from handover_core.config import StrictModel
from handover_ml.events import on_time_start
from handover_ml.store import EpisodeStore

log = logging.getLogger(__name__)


class ImpactConfig(StrictModel):
    """How impacts are found in disturbance recordings and placed into handovers."""

    level_n: float = Field(2.0, gt=0, description="force deviation that marks an impact, N")
    median_readings: int = Field(251, ge=3, description="running-median window, readings")
    merge_readings: int = Field(100, ge=1, description="gaps shorter than this join impacts")
    pre_readings: int = Field(50, ge=0, description="readings kept before an impact")
    post_readings: int = Field(150, ge=0, description="readings kept after an impact")
    edge_readings: int = Field(10, ge=1, description="readings averaged at each cut edge")
    earliest_start: int = Field(
        500, ge=0, description="first reading an injected impact may start at"
    )


class SyntheticImpacts(StrictModel):
    """Bumps drawn at random, to widen the few recorded impacts.

    A half-sine force pulse of peak `peak_n` and duration `duration_ms` in a random
    direction, followed by a damped ringing (`ring_hz`, decay `ring_decay_ms`, relative
    amplitude `ring_ratio`); the torque is r × F for a random lever arm of `lever_m`.
    Ranges are uniform; they bracket the recorded impacts (peaks 8–18 N, about 0.2 s
    above 2 N).
    """

    peak_n: tuple[float, float] = (4.0, 22.0)
    duration_ms: tuple[float, float] = (30.0, 300.0)
    ring_hz: tuple[float, float] = (4.0, 15.0)
    ring_decay_ms: tuple[float, float] = (30.0, 150.0)
    ring_ratio: tuple[float, float] = (0.0, 0.4)
    lever_m: tuple[float, float] = (0.0, 0.15)


class HoldConfig(StrictModel):
    """Held pulls added to the positive training windows (module docstring).

    A held window ends `hold` readings (drawn from `duration_s`, and short enough for the
    window to keep `keep_before_readings` before the first open label) after the
    episode's key press; the held part is the wrench change at the key press (mean of its last
    `level_readings`, from the episode's reference), relaxing by `relax_fraction` with
    time constant `relax_tau_s`, plus the sensor noise of the episode's own start (its
    first `still_readings`, detrended), so the noise keeps the recording's spectrum. The
    relaxation continues the recordings' own: at the key press they are 18% (0.5-51%)
    below their peak (docs/notes/sim-fidelity.md).
    """

    probability: float = Field(
        0.0, ge=0, le=1, description="share of positive training windows made held pulls"
    )
    duration_s: tuple[float, float] = Field(
        (0.0, 1.5), description="how long after the key press a held window ends, s"
    )
    relax_fraction: tuple[float, float] = Field(
        (0.0, 0.4), description="share of the key-press force change the hold loses"
    )
    relax_tau_s: tuple[float, float] = Field((0.2, 1.0), description="relaxation time, s")
    keep_before_readings: int = Field(
        100,
        ge=0,
        description="a held window still shows this many readings before the episode's "
        "first open label (the pull's rise and the quiet before it), so that it shows a "
        "pull that lasts, not only a force change that lasts",
    )
    level_readings: int = Field(10, ge=1, description="readings averaged for the held level")
    still_readings: int = Field(1000, ge=50, description="episode start used as noise")

    @model_validator(mode="after")
    def _ranges(self) -> HoldConfig:
        for name in ("duration_s", "relax_fraction", "relax_tau_s"):
            lo, hi = getattr(self, name)
            if not 0 <= lo <= hi:
                raise ValueError(f"hold.{name} must be 0 <= low <= high")
        if self.relax_fraction[1] > 1:
            raise ValueError("hold.relax_fraction must be at most 1")
        if self.relax_tau_s[0] <= 0:
            raise ValueError("hold.relax_tau_s must be positive")
        return self


class DriftConfig(StrictModel):
    """Slow drift of the sensor offset added to training windows.

    The recordings drift (offset slope over the first 2 s: median 0.17 N/s, 5-95%
    0.039-1.65 N/s, docs/notes/sim-fidelity.md) and a detector referenced to the
    episode start must not take a drift for the load moving to the hand. A drifted
    window gets, per channel, a constant rate drawn from a normal of `rate_std_per_s`
    (the simulated sensor's spread, `configs/sim.yaml`, fitted to the recordings'
    per-channel slopes over their first 3 s: 0.10/0.10/0.17 N/s, 0.010/0.013/0.043
    N·m/s by `scripts/sim_sensor_vs_real.py`), accumulated from the episode's start,
    so the episode reference stays as it was.
    """

    probability: float = Field(0.0, ge=0, le=1, description="share of windows drifted")
    rate_std_per_s: tuple[float, float, float, float, float, float] = Field(
        (0.09, 0.09, 0.16, 0.009, 0.012, 0.04),
        description="per channel: N/s for the forces, N·m/s for the torques",
    )


class AugmentConfig(StrictModel):
    """Training augmentation: impacts added to training windows, seeded per batch."""

    impacts: bool = Field(True, description="add impacts from the training disturbances")
    probability: float = Field(0.5, ge=0, le=1, description="share of windows that get one")
    scale_range: tuple[float, float] = Field((0.6, 1.4), description="random impact gain")
    min_overlap: int = Field(25, ge=1, description="impact readings that must fall inside")
    rotate: bool = Field(
        False, description="turn each added impact by a random rotation (force and torque)"
    )
    stretch_range: tuple[float, float] = Field(
        (1.0, 1.0), description="random time stretch of each added impact"
    )
    synthetic: int = Field(
        0, ge=0, description="synthetic impacts added to the cut ones (see SyntheticImpacts)"
    )
    synthetic_impacts: SyntheticImpacts = Field(default_factory=lambda: SyntheticImpacts())
    hold: HoldConfig = Field(default_factory=lambda: HoldConfig())
    drift: DriftConfig = Field(default_factory=lambda: DriftConfig())

    @model_validator(mode="after")
    def _range(self) -> AugmentConfig:
        for name in ("scale_range", "stretch_range"):
            lo, hi = getattr(self, name)
            if not 0 < lo <= hi:
                raise ValueError(f"{name} must be 0 < low <= high")
        return self


@dataclass(frozen=True)
class Impact:
    """The wrench change of one impact, (m, 6) float32, and where it came from."""

    delta: np.ndarray
    source: str
    start: int  # first reading of the cut in its episode

    @property
    def length(self) -> int:
        return int(self.delta.shape[0])


def find_impacts(wrench: np.ndarray, cfg: ImpactConfig, source: str = "") -> list[Impact]:
    """Impacts in one disturbance recording (module docstring)."""
    f = wrench[:, :3].astype(np.float64)
    med = median_filter(f, size=(cfg.median_readings, 1), mode="nearest")
    dev = np.linalg.norm(f - med, axis=1)
    above = np.flatnonzero(dev > cfg.level_n)
    if not len(above):
        return []
    groups = np.split(above, np.flatnonzero(np.diff(above) > cfg.merge_readings) + 1)
    out = []
    n = wrench.shape[0]
    e = cfg.edge_readings
    for g in groups:
        lo, hi = max(0, g[0] - cfg.pre_readings), min(n, g[-1] + cfg.post_readings + 1)
        cut = wrench[lo:hi].astype(np.float64)
        if cut.shape[0] < 2 * e + 1:
            continue
        a, b = cut[:e].mean(axis=0), cut[-e:].mean(axis=0)
        ramp = np.linspace(0.0, 1.0, cut.shape[0])[:, None]
        delta = cut - (a + ramp * (b - a))
        out.append(Impact(delta.astype(np.float32), source, int(lo)))
    return out


def store_impacts(store: EpisodeStore, cfg: ImpactConfig) -> list[Impact]:
    """Every impact of every disturbance episode of `store`."""
    offs = store.offsets
    wrench = store.wrench()
    out: list[Impact] = []
    for i, (eid, kind) in enumerate(
        zip(store.episodes["episode_id"], store.episodes["kind"], strict=True)
    ):
        if kind == "disturbance":
            out += find_impacts(wrench[offs[i] : offs[i + 1]], cfg, str(eid))
    log.info(
        "found %d impacts in %d disturbance episodes",
        len(out),
        int((store.episodes["kind"] == "disturbance").sum()),
    )
    return out


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """A uniformly random 3-D rotation (QR of a Gaussian matrix, sign-fixed)."""
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


def synthetic_impacts(
    n: int, cfg: SyntheticImpacts, rate_hz: float, rng: np.random.Generator
) -> list[Impact]:
    """`n` random bumps (see `SyntheticImpacts`), as wrench changes starting at zero."""
    out = []
    for k in range(n):
        u = lambda r: rng.uniform(*r)  # noqa: E731
        dur = u(cfg.duration_ms) / 1000.0
        decay = u(cfg.ring_decay_ms) / 1000.0
        length = int(round((dur + 5 * decay) * rate_hz)) + 1
        t = np.arange(length) / rate_hz
        pulse = np.where(t < dur, np.sin(np.pi * np.clip(t / dur, 0, 1)), 0.0)
        tail = t - dur
        ring = np.where(
            tail > 0, np.sin(2 * np.pi * u(cfg.ring_hz) * tail) * np.exp(-tail / decay), 0.0
        )
        shape = u(cfg.peak_n) * (pulse + u(cfg.ring_ratio) * ring)
        shape -= np.linspace(shape[0], shape[-1], length)  # start and end at zero
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        force = shape[:, None] * direction[None, :]
        lever = rng.normal(size=3)
        lever *= u(cfg.lever_m) / max(np.linalg.norm(lever), 1e-9)
        torque = np.cross(lever[None, :], force)
        delta = np.concatenate([force, torque], axis=1).astype(np.float32)
        out.append(Impact(delta, f"synthetic-{k}", 0))
    return out


def _vary(delta: np.ndarray, cfg: AugmentConfig, rng: np.random.Generator) -> np.ndarray:
    """Random rotation and time stretch of one impact (per `cfg`)."""
    out = delta
    lo, hi = cfg.stretch_range
    if hi > lo or lo != 1.0:
        f = rng.uniform(lo, hi)
        m = max(2, int(round(out.shape[0] * f)))
        src = np.linspace(0, out.shape[0] - 1, m)
        out = np.stack(
            [np.interp(src, np.arange(out.shape[0]), out[:, c]) for c in range(6)], axis=1
        )
    if cfg.rotate:
        r = random_rotation(rng)
        out = np.concatenate([out[:, :3] @ r.T, out[:, 3:] @ r.T], axis=1)
    return out.astype(np.float32, copy=False)


def inject_impact(
    wrench: np.ndarray,
    release_index: int | None,
    impact: Impact,
    rng: np.random.Generator,
    open_len: int,
    early_tol: int,
    earliest_start: int,
    scale: float = 1.0,
) -> tuple[np.ndarray, int] | None:
    """A copy of `wrench` with `impact` added at a random time before the pull.

    Returns (new wrench, impact start) or None when the episode has no room for it.
    """
    n = wrench.shape[0]
    # Impacts end before the on-time window, so a release they cause is premature.
    last_end = n if release_index is None else on_time_start(release_index, open_len, early_tol)
    hi = last_end - impact.length  # latest start
    if hi < earliest_start:
        return None
    start = int(rng.integers(earliest_start, hi + 1))
    out = wrench.copy()
    out[start : start + impact.length] += scale * impact.delta
    return out, start


def inject_random_impact(
    wrench: np.ndarray,
    release_index: int | None,
    impacts: Sequence[Impact],
    rng: np.random.Generator,
    open_len: int,
    early_tol: int,
    earliest_start: int,
) -> tuple[np.ndarray, int] | None:
    """One impact drawn from `impacts` with `rng`, then placed by `inject_impact`.

    The one rule for "this handover with an impact" that the evaluation's impact
    condition and the threshold tuning's impact copies share: the same draws from the
    same generator give the same episode in both.
    """
    imp = impacts[int(rng.integers(len(impacts)))]
    return inject_impact(wrench, release_index, imp, rng, open_len, early_tol, earliest_start)


def augment_windows(
    windows: np.ndarray,
    window_start: np.ndarray,
    last_allowed_end: np.ndarray,
    impacts: Sequence[Impact],
    cfg: AugmentConfig,
    rng: np.random.Generator,
) -> np.ndarray:
    """Add impacts, in place, to a random share of a batch of windows.

    `windows` (B, L, 6); `window_start` the episode reading of each window's first row;
    `last_allowed_end` per window the first reading an impact may not reach (the
    episode's pull start for handovers, its length for disturbances). An impact may
    begin before the window (only its tail inside), with at least `min_overlap` of its
    readings inside. Returns the mask of windows that got one.
    """
    b, length, _ = windows.shape
    hit = np.zeros(b, dtype=bool)
    if not impacts or cfg.probability <= 0:
        return hit
    pick = np.flatnonzero(rng.random(b) < cfg.probability)
    which = rng.integers(0, len(impacts), size=len(pick))
    gains = rng.uniform(cfg.scale_range[0], cfg.scale_range[1], size=len(pick))
    varied = cfg.rotate or cfg.stretch_range != (1.0, 1.0)
    for j, k, g in zip(pick, which, gains, strict=True):
        delta = _vary(impacts[k].delta, cfg, rng) if varied else impacts[k].delta
        m = delta.shape[0]
        w0 = int(window_start[j])
        # impact end (exclusive) e: w0 + min_overlap <= e <= min(w0 + L + m - min_overlap,
        # last_allowed_end), so that it overlaps the window and ends before the pull.
        lo = w0 + min(cfg.min_overlap, m)
        hi = min(w0 + length + m - min(cfg.min_overlap, m), int(last_allowed_end[j]))
        if hi < lo:
            continue
        e = int(rng.integers(lo, hi + 1))
        s = e - m  # impact start in episode readings
        a, z = max(s, w0), min(e, w0 + length)
        if z <= a:
            continue
        windows[j, a - w0 : z - w0] += g * delta[a - s : z - s]
        hit[j] = True
    return hit


def still_noise(episode: np.ndarray, release_index: int, cfg: HoldConfig) -> np.ndarray:
    """The sensor noise a held pull of `episode` carries: its first `still_readings`
    (up to the key press `release_index`) less their straight-line trend, float64."""
    still = episode[: max(2, min(cfg.still_readings, int(release_index) + 1))]
    still = still.astype(np.float64)
    x = np.arange(still.shape[0])
    trend = np.polynomial.polynomial.polyfit(x, still, 1)
    return still - (trend[0] + x[:, None] * trend[1])


def held_window(
    episode: np.ndarray,
    release_index: int,
    reference: np.ndarray,
    noise: np.ndarray,
    hold: int,
    length: int,
    cfg: HoldConfig,
    rate_hz: float,
    rng: np.random.Generator,
) -> np.ndarray:
    """The `length` readings that end `hold` readings after the key press of `episode`.

    `episode` (n, 6) is the handover up to its key press `release_index`; `reference`
    (6,) the wrench the detector measures changes from (its episode reference);
    `noise` the episode's `still_noise`. The held readings follow `HoldConfig`; the
    window is float32.
    """
    r = int(release_index)
    k = min(cfg.level_readings, r + 1)
    change = episode[r - k + 1 : r + 1].astype(np.float64).mean(axis=0) - reference
    t_s = np.arange(1, hold + 1) / rate_hz
    frac = rng.uniform(*cfg.relax_fraction)
    tau = rng.uniform(*cfg.relax_tau_s)
    level = reference + change * (1.0 - frac * (1.0 - np.exp(-t_s / tau)))[:, None]
    if hold > noise.shape[0]:  # longer than the still start: mirrored copies, no jumps
        noise = np.concatenate([noise, noise[::-1]] * (hold // (2 * noise.shape[0]) + 1))
    s = int(rng.integers(0, noise.shape[0] - hold + 1))
    held = level + noise[s : s + hold]
    keep = max(0, length - hold)
    out = np.empty((length, episode.shape[1]), dtype=np.float32)
    out[:keep] = episode[r + 1 - keep : r + 1]
    out[keep:] = held[hold - (length - keep) :]
    return out


def hold_windows(
    windows: np.ndarray,
    labels: np.ndarray,
    episodes: Sequence[np.ndarray],
    releases: Sequence[int | None],
    open_from: Sequence[int | None],
    references: np.ndarray,
    noises: Sequence[np.ndarray | None],
    cfg: HoldConfig,
    rate_hz: float,
    rng: np.random.Generator,
) -> np.ndarray:
    """Replace, in place, a random share of the positive windows by held pulls.

    `windows` (B, L, 6); per window its `labels`, its episode's wrench (`episodes`), key
    press (`releases`, None for disturbances), first open label (`open_from`),
    reference (`references`, (B, 6)) and `still_noise` (`noises`). Returns per window
    the readings held after the key press (0: not replaced); the label of a replaced
    window stays open.
    """
    b, length, _ = windows.shape
    held = np.zeros(b, dtype=np.int64)
    if cfg.probability <= 0:
        return held
    lo, hi = (round(d * rate_hz) for d in cfg.duration_s)
    for j in np.flatnonzero((labels > 0) & (rng.random(b) < cfg.probability)):
        r, first = releases[j], open_from[j]
        if r is None or first is None or r + 1 < length:
            continue
        longest = min(hi, length - 1 - (r - first) - cfg.keep_before_readings)
        if longest < 1:
            continue
        hold = int(rng.integers(min(max(1, lo), longest), longest + 1))
        windows[j] = held_window(
            episodes[j], r, references[j], noises[j], hold, length, cfg, rate_hz, rng
        )
        held[j] = hold
    return held


def drift_windows(
    windows: np.ndarray,
    window_start: np.ndarray,
    cfg: DriftConfig,
    rate_hz: float,
    rng: np.random.Generator,
) -> np.ndarray:
    """Add, in place, a drift from the episode start to a random share of the windows.

    `window_start` is the episode reading of each window's first row. Returns the mask
    of windows drifted.
    """
    b, length, channels = windows.shape
    hit = rng.random(b) < cfg.probability
    if not hit.any():
        return hit
    rate = rng.normal(size=(int(hit.sum()), channels)) * np.asarray(cfg.rate_std_per_s)
    t_s = (window_start[hit, None] + np.arange(length)[None, :]) / rate_hz
    windows[hit] += (t_s[:, :, None] * rate[:, None, :]).astype(windows.dtype)
    return hit
