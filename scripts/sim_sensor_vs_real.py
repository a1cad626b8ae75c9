"""FT noise and spectra of still segments: the real recordings beside the simulator.

A still segment is the first 0.8 s of a handover recording (the robot holds the object
at the handover pose; nobody touches it yet), linear trend removed. For each channel:
standard deviation, lag-1 and lag-2 autocorrelation, the fraction of readings equal
to the previous one, the spread of the slow drift (slope over the first 3 s), and the
Welch power spectral density in bands. Prints both side by side and saves the spectra
as a figure (default docs/figures/sim_sensor_psd.png). The simulator's episodes are
the default config's, seeded `--seed`; only handovers without an impact in the first
3 s are used.

    .venv/bin/python scripts/sim_sensor_vs_real.py --data ../shared/datasets/blind_handover

`--signature REAL_STORE SIM_STORE` compares instead what happens before the release
in two episode stores (e.g. `data/processed/real` and a `handover-ml simulate` store):
per handover, the force change |F(t) - F_ref| (F_ref: mean of the readings 3-2 s
before the release) at 350 ... 50 readings before the release (percentiles), the
largest change in the last 350 readings and before them (from the first 50
readings), the per-channel change at the release, the pull's horizontal direction
and the lever of its torque; and the impacts of the disturbance episodes (peak, time
above 30% of the peak, direction), found as training finds them
(`handover_ml.augment.find_impacts`).

    .venv/bin/python scripts/sim_sensor_vs_real.py --signature data/processed/real sim300
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from scipy.signal import welch  # noqa: E402

from handover_core.progress import progress_bar  # noqa: E402
from handover_ml.augment import ImpactConfig, find_impacts  # noqa: E402
from handover_ml.config import IngestConfig, WindowConfig  # noqa: E402
from handover_ml.ingest import ingest  # noqa: E402
from handover_ml.store import WRENCH_CHANNELS, EpisodeStore, read_store  # noqa: E402
from sim_generator.config import load_sim_config  # noqa: E402
from sim_generator.generate import simulate_episode  # noqa: E402

log = logging.getLogger("sim_sensor_vs_real")
RATE_HZ = 500.0
STILL = 400  # readings: 0.8 s
DRIFT = 1500  # readings: 3 s
BANDS_HZ = ((0, 10), (10, 50), (50, 100), (100, 150), (150, 250.1))


def detrend(x: np.ndarray) -> np.ndarray:
    t = np.arange(len(x))
    coef = np.polynomial.polynomial.polyfit(t, x, 1)
    return x - (coef[0] + np.outer(t, coef[1]))


def segment_stats(segments: list[np.ndarray], drifts: list[np.ndarray]) -> dict[str, np.ndarray]:
    still = [detrend(s) for s in segments]
    std = np.median([s.std(axis=0) for s in still], axis=0)

    def lag(k: int) -> np.ndarray:
        return np.median(
            [[np.corrcoef(s[k:, j], s[:-k, j])[0, 1] for j in range(6)] for s in still], axis=0
        )

    repeats = np.mean([(np.diff(s, axis=0) == 0).all(axis=1).mean() for s in segments])
    t = np.arange(DRIFT) / RATE_HZ
    slopes = np.array([np.polynomial.polynomial.polyfit(t, d, 1)[1] for d in drifts])
    freq, psd = welch(np.stack(still), fs=RATE_HZ, nperseg=128, axis=1)
    return {
        "std": std,
        "lag1": lag(1),
        "lag2": lag(2),
        "repeat": np.array([repeats]),
        "drift_std": slopes.std(axis=0),
        "freq": freq,
        "psd": np.median(psd, axis=0),
    }


def real_segments(root: Path, every: int) -> tuple[list[np.ndarray], list[np.ndarray]]:
    table = pd.read_csv(root / "episodes.csv")
    folders = [root / f for f in table.loc[table["kind"] == "handover", "folder"]][::every]
    store = ingest(folders, IngestConfig(), WindowConfig(), progress=True).store
    w = store.wrench().astype(np.float64)
    offs = store.offsets
    segs = [w[offs[i] : offs[i] + STILL] for i in range(len(offs) - 1)]
    drifts = [w[offs[i] : offs[i] + DRIFT] for i in range(len(offs) - 1)]
    return segs, drifts


def sim_segments(config: Path | None, n: int, seed: int) -> tuple[list[np.ndarray], list]:
    cfg = load_sim_config(config)
    segs, drifts = [], []
    with progress_bar() as bar:
        task = bar.add_task("simulate", total=n, status="")
        i = 0
        while len(segs) < n:
            e = simulate_episode(cfg, seed, i)
            i += 1
            first = e.extra["first_impact_s"]
            if e.kind == "handover" and (np.isnan(first) or first > DRIFT / RATE_HZ):
                w = e.wrench.astype(np.float64)
                segs.append(w[:STILL])
                drifts.append(w[:DRIFT])
                bar.advance(task)
    return segs, drifts


def report(real: dict[str, np.ndarray], sim: dict[str, np.ndarray]) -> str:
    rows = ["channel   std real/sim        lag-1 real/sim   lag-2 real/sim   drift real/sim (/s)"]
    for j, c in enumerate(WRENCH_CHANNELS):
        rows.append(
            f"{c:7s} {real['std'][j]:8.4f} {sim['std'][j]:8.4f}     "
            f"{real['lag1'][j]:6.3f} {sim['lag1'][j]:6.3f}    "
            f"{real['lag2'][j]:6.3f} {sim['lag2'][j]:6.3f}    "
            f"{real['drift_std'][j]:7.4f} {sim['drift_std'][j]:7.4f}"
        )
    rows.append(f"repeated readings: real {real['repeat'][0]:.4f}, sim {sim['repeat'][0]:.4f}")
    rows.append("PSD band means, dB re 1 unit²/Hz (real / sim):")
    rows.append("band Hz    " + "  ".join(f"{c:>13s}" for c in WRENCH_CHANNELS))
    for lo, hi in BANDS_HZ:
        m = (real["freq"] >= lo) & (real["freq"] < hi)
        db_real = 10 * np.log10(real["psd"][m].mean(axis=0))
        db_sim = 10 * np.log10(sim["psd"][m].mean(axis=0))
        cells = [f"{a:6.1f}/{b:6.1f}" for a, b in zip(db_real, db_sim, strict=True)]
        rows.append(f"{lo:3.0f}-{min(hi, 250):3.0f}    " + "  ".join(f"{c:>13s}" for c in cells))
    return "\n".join(rows)


def figure(real: dict[str, np.ndarray], sim: dict[str, np.ndarray], out: Path) -> None:
    fig, axes = plt.subplots(2, 3, figsize=(12, 6), sharex=True)
    for j, (ax, c) in enumerate(zip(axes.ravel(), WRENCH_CHANNELS, strict=True)):
        ax.semilogy(real["freq"], real["psd"][:, j], label="real (still)")
        ax.semilogy(sim["freq"], sim["psd"][:, j], label="simulated", ls="--")
        unit = "N²/Hz" if j < 3 else "(N·m)²/Hz"
        ax.set_title(c)
        ax.set_ylabel(unit)
        ax.grid(True, which="both", alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("frequency (Hz)")
    axes[0, 0].legend()
    fig.suptitle("FT noise spectra of still segments (first 0.8 s), median over episodes")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)


SIGNATURE_AT = (350, 250, 200, 150, 100, 50)


def _pct(x: list[float] | np.ndarray, q: tuple[int, ...] = (10, 50, 90)) -> str:
    return "/".join(f"{v:.1f}" for v in np.percentile(np.asarray(x, dtype=float), q))


def release_signature(store: EpisodeStore) -> dict[str, str]:
    """What the force does before the release, over the store's handovers (see module
    docstring); values are "p10/p50/p90" strings (p5/p50/p95 for directions)."""
    w = store.wrench().astype(np.float64)
    offs = store.offsets
    at: dict[int, list[float]] = {k: [] for k in SIGNATURE_AT}
    out: dict[str, list] = {k: [] for k in ("final", "max350", "before", "end", "yaw", "lever")}
    for i, kind in enumerate(store.episodes["kind"]):
        e = w[offs[i] : offs[i + 1]]
        n = len(e)
        if kind != "handover" or n < 1600:
            continue
        ref = e[n - 1500 : n - 1000].mean(axis=0)
        d = np.linalg.norm(e[:, :3] - ref[:3], axis=1)
        for k in SIGNATURE_AT:
            at[k].append(d[n - 1 - k])
        out["final"].append(d[-1])
        out["max350"].append(d[n - 350 :].max())
        out["before"].append(np.linalg.norm(e[: n - 350, :3] - e[:50, :3].mean(0), axis=1).max())
        dv = e[-100:].mean(axis=0) - ref
        out["end"].append(dv)
        out["yaw"].append(np.degrees(np.arctan2(dv[1], dv[0])))
        f, t = dv[:3], dv[3:]
        # The point r (least squares) whose r × F gives the torque change.
        skew = np.array([[0, -f[2], f[1]], [f[2], 0, -f[0]], [-f[1], f[0], 0]])
        out["lever"].append(np.linalg.lstsq(-skew, t, rcond=None)[0])
    rows = {f"|dF| at -{k}": _pct(v) for k, v in at.items()}
    rows["|dF| at the release"] = _pct(out["final"])
    rows["max |dF|, last 350"] = _pct(out["max350"])
    rows["max change from the start, before -350"] = _pct(out["before"])
    end = np.array(out["end"])
    for j, c in enumerate(WRENCH_CHANNELS):
        rows[f"{c} change at the release"] = _pct(end[:, j])
    rows["pull direction (deg from +x, p5/50/95)"] = _pct(out["yaw"], (5, 50, 95))
    lever = np.array(out["lever"])
    rows["torque lever z (m, p5/50/95)"] = "/".join(
        f"{v:.3f}" for v in np.percentile(lever[:, 2], (5, 50, 95))
    )
    peaks, spans, horiz, back = [], [], [], []
    for i, kind in enumerate(store.episodes["kind"]):
        if kind != "disturbance":
            continue
        for imp in find_impacts(w[offs[i] : offs[i + 1]], ImpactConfig()):
            f = imp.delta[:, :3].astype(np.float64)
            mag = np.linalg.norm(f, axis=1)
            above = np.flatnonzero(mag > 0.3 * mag.max())
            peaks.append(mag.max())
            spans.append((above[-1] - above[0]) * 1000.0 / store.rate_hz)
            top = f[int(np.argmax(mag))]
            horiz.append(abs(top[2]) / np.linalg.norm(top))
            back.append(float(top[0] < 0))
    if peaks:
        rows["impacts: count"] = str(len(peaks))
        rows["impacts: peak N"] = _pct(peaks)
        rows["impacts: time above 30% of peak, ms"] = _pct(spans)
        rows["impacts: |z| / |F| at the peak"] = _pct(horiz)
        rows["impacts: pushing -x (away from the person)"] = f"{np.mean(back):.0%}"
    return rows


def signature_report(real: EpisodeStore, sim: EpisodeStore) -> str:
    a, b = release_signature(real), release_signature(sim)
    keys = list(dict.fromkeys([*a, *b]))
    width = max(len(k) for k in keys)
    lines = [f"{'':{width}s}  {'real':>22s}  {'simulated':>22s}"]
    lines += [f"{k:{width}s}  {a.get(k, '-'):>22s}  {b.get(k, '-'):>22s}" for k in keys]
    return "\n".join(lines)


def arg_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--data", type=Path, default=Path("../shared/datasets/blind_handover"))
    p.add_argument("--config", type=Path, default=None)
    p.add_argument("--every", type=int, default=5, help="use every n-th real handover")
    p.add_argument("--episodes", type=int, default=40, help="simulated still segments")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--figure", type=Path, default=Path("docs/figures/sim_sensor_psd.png"))
    p.add_argument(
        "--signature",
        type=Path,
        nargs=2,
        metavar=("REAL_STORE", "SIM_STORE"),
        help="compare the last second before the release of two episode stores instead",
    )
    return p


def main() -> None:
    args = arg_parser().parse_args()
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    if args.signature:
        real_store, sim_store = (read_store(x) for x in args.signature)
        log.info(
            "before the release, real vs simulated\n%s", signature_report(real_store, sim_store)
        )
        return
    real = segment_stats(*real_segments(args.data, args.every))
    sim = segment_stats(*sim_segments(args.config, args.episodes, args.seed))
    log.info("still segments: sensor noise and spectra, real vs simulated\n%s", report(real, sim))
    figure(real, sim, args.figure)
    log.info("wrote %s", args.figure)


if __name__ == "__main__":
    main()
