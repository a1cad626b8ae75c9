"""Load curves of simulated episodes with their ground truth (docs/figures/sim_episodes.png).

.venv/bin/python scripts/plot_sim_episodes.py --seed 1 --episodes 0 1 2 3 4 5

`--release REAL_STORE SIM_STORE` draws instead the force change |F(t) - F_ref| over the
last 1.6 s before the release of every handover of two stores (median and 10-90%
band; F_ref: the mean 3-2 s before the release), real beside simulated
(docs/figures/sim_vs_real_release.png):

.venv/bin/python scripts/plot_sim_episodes.py --release data/processed/real sim300 \
    --out docs/figures/sim_vs_real_release.png
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from handover_ml.store import EpisodeStore, read_store  # noqa: E402
from sim_generator.config import load_sim_config  # noqa: E402
from sim_generator.generate import simulate_episode  # noqa: E402

log = logging.getLogger("plot_sim_episodes")
MARKS = (
    ("t_first_contact_s", "first contact", "tab:gray"),
    ("t_grasp_s", "grasp", "tab:green"),
    ("t_load_taken_s", "load taken", "tab:olive"),
    ("t_pull_s", "pull", "tab:purple"),
    ("t_release_ideal_s", "release", "tab:red"),
)


def release_curves(store: EpisodeStore, before: int) -> np.ndarray:
    """(handovers, before) force change |F - F_ref| over the last `before` readings."""
    w = store.wrench().astype(np.float64)
    offs = store.offsets
    rows = []
    for i, kind in enumerate(store.episodes["kind"]):
        e = w[offs[i] : offs[i + 1], :3]
        n = len(e)
        if kind == "handover" and n >= max(1600, before):
            rows.append(np.linalg.norm(e[n - before :] - e[n - 1500 : n - 1000].mean(0), axis=1))
    return np.array(rows)


def release_figure(real: Path, sim: Path, out: Path, before: int = 800) -> None:
    fig, ax = plt.subplots(figsize=(8, 4))
    t = np.arange(-before + 1, 1)
    for path, label, color in (
        (real, "real recordings", "tab:blue"),
        (sim, "simulated", "tab:red"),
    ):
        c = release_curves(read_store(path), before)
        lo, mid, hi = np.percentile(c, (10, 50, 90), axis=0)
        ax.fill_between(t, lo, hi, color=color, alpha=0.2)
        ax.plot(t, mid, color=color, label=f"{label} ({len(c)} handovers): median, 10-90%")
    ax.axvline(-350, color="k", ls=":", lw=1, label="earliest on-time release")
    ax.axvspan(-99, 0, color="tab:green", alpha=0.1, label="label window (100 readings)")
    ax.set_xlabel("readings before the release (500 Hz)")
    ax.set_ylabel("|F - F_ref| (N)")
    ax.legend(fontsize=8, loc="upper left")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=90)
    plt.close(fig)


def arg_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--config", type=Path, default=None)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--episodes", type=int, nargs="+", default=[0, 1, 2, 3, 4, 5])
    p.add_argument("--out", type=Path, default=Path("docs/figures/sim_episodes.png"))
    p.add_argument("--release", type=Path, nargs=2, metavar=("REAL_STORE", "SIM_STORE"))
    return p


def main() -> None:
    args = arg_parser().parse_args()
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    if args.release:
        release_figure(*args.release, args.out)
        log.info("wrote %s", args.out)
        return
    cfg = load_sim_config(args.config)
    n = len(args.episodes)
    fig, axes = plt.subplots((n + 1) // 2, 2, figsize=(13, 2.6 * ((n + 1) // 2)), squeeze=False)
    for ax, i in zip(axes.ravel(), args.episodes, strict=False):
        e = simulate_episode(cfg, args.seed, i)
        t = np.arange(e.n_samples) / e.rate_hz
        for j, c in enumerate(("fx", "fy", "fz")):
            ax.plot(t, e.wrench[:, j], lw=0.6, label=c)
        x = e.extra
        for key, label, color in MARKS:
            if np.isfinite(x[key]):
                ax.axvline(x[key], color=color, lw=1, ls="--", label=label)
        if np.isfinite(x["first_impact_s"]):
            ax.axvline(x["first_impact_s"], color="k", lw=1, ls=":", label="impact")
        moving = ", arm moving" if x["moving"] else ""
        ax.set_title(
            f"{e.episode_id}: {x['scenario']}, {e.object} {x['object_mass_kg']:.2f} kg{moving}",
            fontsize=9,
        )
        ax.set_xlabel("t (s)")
        ax.set_ylabel("N")
    axes[0, 0].legend(fontsize=7, ncol=3)
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=90)
    log.info("wrote %s", args.out)


if __name__ == "__main__":
    main()
