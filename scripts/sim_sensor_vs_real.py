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

from handover_ml.config import IngestConfig, WindowConfig  # noqa: E402
from handover_ml.ingest import ingest  # noqa: E402
from handover_ml.progress import progress_bar  # noqa: E402
from handover_ml.store import WRENCH_CHANNELS  # noqa: E402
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


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--data", type=Path, default=Path("../shared/datasets/blind_handover"))
    p.add_argument("--config", type=Path, default=None)
    p.add_argument("--every", type=int, default=5, help="use every n-th real handover")
    p.add_argument("--episodes", type=int, default=40, help="simulated still segments")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--figure", type=Path, default=Path("docs/figures/sim_sensor_psd.png"))
    args = p.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    real = segment_stats(*real_segments(args.data, args.every))
    sim = segment_stats(*sim_segments(args.config, args.episodes, args.seed))
    log.info("still segments: sensor noise and spectra, real vs simulated\n%s", report(real, sim))
    figure(real, sim, args.figure)
    log.info("wrote %s", args.figure)


if __name__ == "__main__":
    main()
