"""How alike two stores' handover signals are, statistic by statistic (real vs simulated).

`signal_statistics(store)` measures every handover (and every impact of its disturbance
episodes) by what a detector can see in the wrist force; `compare(a, b)` sets the two
distributions side by side with the two-sample Kolmogorov–Smirnov statistic
(`scipy.stats.ks_2samp`: D = the largest gap between the empirical CDFs; 0 = alike,
1 = disjoint). `scripts/sim_fidelity.py` writes the table of docs/notes/sim-fidelity.md.

Per handover, with the pull onset t₀ of `handover_ml.pull` (the force has left its mean
of 1 s earlier by 8 N) and its reference F_ref (that mean), g(t) = |F(t) − F_ref| (N):
- `pull_peak_n`: max g from 0.5 s before t₀ to the release (the key press);
- `pull_rise_s`: 10% → 90% of that peak;
- `pull_relaxation`: (peak − g at the release) / peak: the overshoot relaxed by the press;
- `release_level_n`: g at the release; `onset_to_release_s`: t₀ → the release;
- `onset_to_peak_s`, `peak_to_release_s`: t₀ → the peak, the peak → the release (where
  the pull stands when the key press comes: still rising, or long relaxed);
- `pull_ty_per_fx_m`, `pull_tz_per_fx_m`: the torque change per newton of the force
  change along x at the release (the lever and the twist of the pull, m);
- `pull_yaw_deg`: the horizontal direction of the force change at the release, from +x;
- `pull_fz_per_horizontal`: its z part per newton of its horizontal part (how steeply
  up or down the hand pulls);
- `pre_pull_range_n`: max − min of g over the second before t₀ − 0.25 s (fumbling);
- `drift_n_per_s`: |slope| of the force over the first 2 s (the offset's slow drift);
- `noise_std_n`, `noise_lag1`, `noise_hf_share`: over the first 0.5 s (the arm still,
  nobody touching), per force channel after removing a line, averaged: standard
  deviation, lag-1 autocorrelation, and the share of the variance above 50 Hz;
  `noise_std_nm` the standard deviation of the torque channels the same way (a
  detector reads them too, and a model that adds its noise at the wrong point gets
  them wrong while the forces agree).
Handovers with impacts in them (the simulator's `n_impacts` column) are left out: the
recordings' handovers have none, and an impact would pass for the pull's onset.
`compare_by_object` sets the pull's direction and torques side by side per tool (the
store's `object` column): the hand grasps each tool its own way.
Per impact (`handover_ml.augment.find_impacts` on the disturbance episodes):
`impact_peak_n` and `impact_duration_s` (readings more than 2 N off the running median).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy.stats import ks_2samp

from handover_ml.augment import ImpactConfig, find_impacts
from handover_ml.pull import PullOnsetConfig, pull_onset
from handover_ml.store import EpisodeStore

HANDOVER_STATISTICS = (
    ("pull_peak_n", "pull peak (N)"),
    ("pull_rise_s", "pull rise time 10-90% (s)"),
    ("pull_relaxation", "relaxation from the peak at the key press (share of the peak)"),
    ("release_level_n", "force change at the key press (N)"),
    ("onset_to_release_s", "pull onset to key press (s)"),
    ("onset_to_peak_s", "pull onset to its peak (s)"),
    ("peak_to_release_s", "pull peak to key press (s)"),
    ("pull_ty_per_fx_m", "torque ty per N of fx at the key press (m)"),
    ("pull_tz_per_fx_m", "torque tz per N of fx at the key press (m)"),
    ("pull_yaw_deg", "pull direction from +x at the key press (°)"),
    ("pull_fz_per_horizontal", "fz per N of horizontal force at the key press"),
    ("pre_pull_range_n", "force range before the pull (fumbling, N)"),
    ("drift_n_per_s", "offset drift over the first 2 s (N/s)"),
    ("noise_std_n", "noise std of a still segment (N)"),
    ("noise_std_nm", "torque noise std of a still segment (N·m)"),
    ("noise_lag1", "noise lag-1 autocorrelation"),
    ("noise_hf_share", "noise variance above 50 Hz (share)"),
)
# What differs by tool (the grasp): `compare_by_object`.
PER_OBJECT_STATISTICS = (
    "pull_ty_per_fx_m",
    "pull_tz_per_fx_m",
    "pull_yaw_deg",
    "pull_fz_per_horizontal",
)
IMPACT_STATISTICS = (
    ("impact_peak_n", "impact peak (N)"),
    ("impact_duration_s", "impact duration above 2 N (s)"),
)


def _still_noise(w: np.ndarray, n: int, rate_hz: float) -> dict[str, float]:
    """The sensor's noise in the first 0.5 s (the arm still): its std after a linear
    detrend, its lag-1 autocorrelation, its share of power above 50 Hz."""
    n_still = int(0.5 * rate_hz)
    if n < n_still:
        return {}
    seg = w[:n_still].astype(np.float64)
    x = np.arange(n_still)
    detrended = (
        seg - np.polynomial.polynomial.polyval(x, np.polynomial.polynomial.polyfit(x, seg, 1)).T
    )
    resid = detrended[:, :3]
    std = resid.std(axis=0)
    lag1 = [
        np.corrcoef(r[:-1], r[1:])[0, 1] if s > 0 else np.nan
        for r, s in zip(resid.T, std, strict=True)
    ]
    spec = np.abs(np.fft.rfft(resid, axis=0)) ** 2
    freqs = np.fft.rfftfreq(n_still, 1.0 / rate_hz)
    hf = spec[freqs > 50.0].sum(axis=0) / np.maximum(spec[1:].sum(axis=0), 1e-300)
    return dict(
        noise_std_n=float(std.mean()),
        noise_std_nm=float(detrended[:, 3:].std(axis=0).mean()),
        noise_lag1=float(np.nanmean(lag1)),
        noise_hf_share=float(hf.mean()),
    )


def _handover_row(w: np.ndarray, release: int, rate_hz: float, onset_cfg: PullOnsetConfig) -> dict:
    f = w[:, :3].astype(np.float64)
    row: dict[str, float] = {k: np.nan for k, _ in HANDOVER_STATISTICS}
    row.update(_still_noise(w, len(f), rate_hz))
    n_drift = int(2.0 * rate_hz)
    if len(f) >= n_drift:
        t = np.arange(n_drift) / rate_hz
        slopes = np.polynomial.polynomial.polyfit(t, f[:n_drift], 1)[1]
        row["drift_n_per_s"] = float(np.linalg.norm(slopes))
    onset = pull_onset(f[: release + 1], onset_cfg)
    if onset is None:
        return row
    lag, k = onset_cfg.lag_readings, onset_cfg.ref_readings
    ref = w[onset - lag : onset - lag + k].astype(np.float64).mean(axis=0)  # all six channels
    g = np.linalg.norm(f - ref[:3], axis=1)
    lo = max(0, onset - int(0.5 * rate_hz))
    peak_i = lo + int(np.argmax(g[lo : release + 1]))
    peak = float(g[peak_i])
    start = max(0, onset - lag)
    before = g[start : peak_i + 1]
    t10 = (
        start + int(np.flatnonzero(before <= 0.1 * peak)[-1])
        if (before <= 0.1 * peak).any()
        else start
    )
    t90 = t10 + int(np.flatnonzero(g[t10 : peak_i + 1] >= 0.9 * peak)[0])
    pre = g[max(0, onset - int(1.25 * rate_hz)) : max(1, onset - int(0.25 * rate_hz))]
    change = w[release].astype(np.float64) - ref
    if abs(change[0]) > 1.0:
        row.update(pull_ty_per_fx_m=change[4] / change[0], pull_tz_per_fx_m=change[5] / change[0])
    horizontal = float(np.hypot(change[0], change[1]))
    if horizontal > 1.0:
        row["pull_yaw_deg"] = float(np.degrees(np.arctan2(change[1], change[0])))
        row["pull_fz_per_horizontal"] = change[2] / horizontal
    row.update(
        pull_peak_n=peak,
        pull_rise_s=(t90 - t10) / rate_hz,
        pull_relaxation=(peak - float(g[release])) / peak if peak > 0 else np.nan,
        release_level_n=float(g[release]),
        onset_to_release_s=(release - onset) / rate_hz,
        onset_to_peak_s=(peak_i - onset) / rate_hz,
        peak_to_release_s=(release - peak_i) / rate_hz,
        pre_pull_range_n=float(pre.max() - pre.min()) if len(pre) else np.nan,
    )
    return row


@dataclass(frozen=True)
class SignalStatistics:
    handovers: pd.DataFrame  # one row per handover, HANDOVER_STATISTICS columns
    impacts: pd.DataFrame  # one row per impact, IMPACT_STATISTICS columns


def signal_statistics(
    store: EpisodeStore,
    onset_cfg: PullOnsetConfig | None = None,
    impact_cfg: ImpactConfig | None = None,
) -> SignalStatistics:
    """The statistics of every handover and every impact of `store` (module docstring)."""
    onset_cfg = onset_cfg or PullOnsetConfig()
    impact_cfg = impact_cfg or ImpactConfig()
    rate = store.rate_hz
    rows, impacts = [], []
    eps = store.episodes
    hit = (
        eps["n_impacts"].fillna(0).to_numpy() > 0
        if "n_impacts" in eps
        else np.zeros(len(eps), bool)
    )
    for i in range(len(eps)):
        ep = store.episode(i)
        if ep.kind == "handover" and ep.release_index is not None and not hit[i]:
            rows.append(
                {"episode_id": ep.episode_id, "object": ep.object}
                | _handover_row(ep.wrench, ep.release_index, rate, onset_cfg)
            )
        elif ep.kind == "disturbance":
            for imp in find_impacts(ep.wrench, impact_cfg, ep.episode_id):
                mag = np.linalg.norm(imp.delta[:, :3].astype(np.float64), axis=1)
                impacts.append(
                    {
                        "episode_id": ep.episode_id,
                        "impact_peak_n": float(mag.max()),
                        "impact_duration_s": float((mag > impact_cfg.level_n).sum()) / rate,
                    }
                )
    cols = ["episode_id", *(k for k, _ in IMPACT_STATISTICS)]
    return SignalStatistics(pd.DataFrame(rows), pd.DataFrame(impacts, columns=cols))


def compare(
    a: SignalStatistics, b: SignalStatistics, statistics: tuple[str, ...] | None = None
) -> pd.DataFrame:
    """One row per statistic (all, or those named in `statistics`): both medians with
    their 5-95% range, the sample sizes, the Kolmogorov–Smirnov D and its p-value."""
    out = []
    for table, stats in (("handovers", HANDOVER_STATISTICS), ("impacts", IMPACT_STATISTICS)):
        for key, label in stats:
            if statistics is not None and key not in statistics:
                continue
            xa = (
                getattr(a, table)[key].dropna().to_numpy()
                if len(getattr(a, table))
                else np.array([])
            )
            xb = (
                getattr(b, table)[key].dropna().to_numpy()
                if len(getattr(b, table))
                else np.array([])
            )
            row = {"statistic": key, "label": label, "n_a": len(xa), "n_b": len(xb)}
            for name, x in (("a", xa), ("b", xb)):
                q = np.percentile(x, [5, 50, 95]) if len(x) else [np.nan] * 3
                row |= {f"p05_{name}": q[0], f"median_{name}": q[1], f"p95_{name}": q[2]}
            if len(xa) and len(xb):
                res = ks_2samp(xa, xb)
                row |= {"ks_d": float(res.statistic), "ks_p": float(res.pvalue)}
            else:
                row |= {"ks_d": np.nan, "ks_p": np.nan}
            out.append(row)
    return pd.DataFrame(out)


def compare_by_object(
    a: SignalStatistics, b: SignalStatistics, statistics: tuple[str, ...] = PER_OBJECT_STATISTICS
) -> pd.DataFrame:
    """`compare` of `statistics` for each tool both stores hold, the tool in the label."""
    objects = sorted(set(a.handovers.get("object", [])) & set(b.handovers.get("object", [])))
    parts = []
    for obj in objects:
        sub = [
            SignalStatistics(s.handovers[s.handovers["object"] == obj], s.impacts) for s in (a, b)
        ]
        t = compare(*sub, statistics=statistics)
        t["label"] = t["label"] + f": {obj}"
        parts.append(t.assign(object=obj))
    return pd.concat(parts, ignore_index=True) if parts else pd.DataFrame()


def markdown(table: pd.DataFrame, name_a: str = "real", name_b: str = "simulated") -> str:
    """`compare`'s table as Markdown (docs/notes/sim-fidelity.md)."""

    def rng(r: pd.Series, s: str) -> str:
        if np.isnan(r[f"median_{s}"]):
            return "–"
        return f"{r[f'median_{s}']:.3g} ({r[f'p05_{s}']:.3g}–{r[f'p95_{s}']:.3g})"

    lines = [
        f"| statistic | {name_a}: median (5–95%) | {name_b}: median (5–95%) | n | KS D |",
        "|---|---|---|---|---|",
    ]
    for _, r in table.iterrows():
        d = "–" if np.isnan(r["ks_d"]) else f"{r['ks_d']:.2f}"
        lines.append(
            f"| {r['label']} | {rng(r, 'a')} | {rng(r, 'b')} | {r['n_a']} / {r['n_b']} | {d} |"
        )
    return "\n".join(lines) + "\n"
