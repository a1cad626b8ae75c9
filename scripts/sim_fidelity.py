"""The fidelity table: the handover signal of the recordings beside the simulator's.

    .venv/bin/python scripts/sim_fidelity.py --real data/processed/real \
        --sim data/processed/sim --out docs/figures/sim_fidelity.png --table runs/fidelity.md

Every statistic of `handover_ml.fidelity` (what a detector can see of the pull, the
key press, the fumbling, the sensor's noise and drift, the impacts), measured on every
handover and impact of both stores: the Markdown table of docs/notes/sim-fidelity.md (medians,
5-95% ranges, two-sample Kolmogorov-Smirnov D), the pull's direction and torques per
tool below it, and one empirical-CDF panel per statistic.
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from handover_ml.fidelity import (  # noqa: E402
    HANDOVER_STATISTICS,
    IMPACT_STATISTICS,
    compare,
    compare_by_object,
    markdown,
    signal_statistics,
)
from handover_ml.store import read_store  # noqa: E402

log = logging.getLogger("sim_fidelity")


def arg_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--real", type=Path, required=True)
    ap.add_argument("--sim", type=Path, required=True)
    ap.add_argument("--out", type=Path, required=True, help="PNG of the ECDF panels")
    ap.add_argument("--table", type=Path, required=True, help="Markdown table to write")
    return ap


def main() -> None:
    args = arg_parser().parse_args()
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    real, sim = signal_statistics(read_store(args.real)), signal_statistics(read_store(args.sim))
    table = compare(real, sim)
    args.table.parent.mkdir(parents=True, exist_ok=True)
    # The grasp statistics per tool below the whole table.
    args.table.write_text(markdown(table) + "\n" + markdown(compare_by_object(real, sim)))
    log.info("wrote %s", args.table)

    stats = [("handovers", *s) for s in HANDOVER_STATISTICS] + [
        ("impacts", *s) for s in IMPACT_STATISTICS
    ]
    cols = 4
    rows = (len(stats) + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 2.8 * rows))
    d = dict(zip(table["statistic"], table["ks_d"], strict=True))
    for ax, (part, key, label) in zip(axes.ravel(), stats, strict=False):
        for name, st, color in (("real", real, "k"), ("simulated", sim, "tab:orange")):
            x = np.sort(getattr(st, part)[key].dropna().to_numpy())
            if len(x):
                ax.step(x, np.arange(1, len(x) + 1) / len(x), where="post", color=color, label=name)
        ax.set_title(f"{label}\nKS D = {d[key]:.2f}", fontsize=8)
        ax.tick_params(labelsize=7)
    for ax in axes.ravel()[len(stats) :]:
        ax.axis("off")
    axes.ravel()[0].legend(fontsize=7)
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=90)
    log.info("wrote %s", args.out)


if __name__ == "__main__":
    main()
