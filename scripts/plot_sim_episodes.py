"""Load curves of simulated episodes with their ground truth (docs/figures/sim_episodes.png).

.venv/bin/python scripts/plot_sim_episodes.py --seed 1 --episodes 0 1 2 3 4 5
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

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


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--config", type=Path, default=None)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--episodes", type=int, nargs="+", default=[0, 1, 2, 3, 4, 5])
    p.add_argument("--out", type=Path, default=Path("docs/figures/sim_episodes.png"))
    args = p.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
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
