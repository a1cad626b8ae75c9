"""Open-loop replay of a recording (`handover-ml replay --log`): a detector, no controller.

A recording (CSV folder or bag, read by `handover_ml.ingest`) is streamed through the
detector reading by reading; the first release is compared with the recorded one
(`open_loop.csv`) and plotted on the load curve. The closed loop (the controller
against the simulated person) is `handover_closed_loop`.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from handover_core.errors import InputError
from handover_core.files import safe_name

if TYPE_CHECKING:
    from handover_ml.detector import Detector


@dataclass
class OpenLoopRow:
    """One episode of `open_loop.csv`."""

    episode_id: str
    kind: str
    n_readings: int
    release_index: int | None  # the detector's first release
    recorded_release_index: int | None
    delta_ms: float  # detector - recorded (negative: earlier)


def run_open_loop(
    detector: Detector, log_path: Path, out_dir: Path, plots: int = 12
) -> list[OpenLoopRow]:
    """Stream every episode of a recording through the detector; write
    `open_loop.csv` and load-curve plots into `out_dir`."""
    from handover_ml.config import IngestConfig, WindowConfig
    from handover_ml.ingest import ingest

    if not Path(log_path).exists():
        raise InputError(str(log_path), "no such file or folder")
    store = ingest([Path(log_path)], IngestConfig(), WindowConfig()).store
    rows: list[OpenLoopRow] = []
    out_dir.mkdir(parents=True, exist_ok=True)
    for k in range(len(store.episodes)):
        ep = store.episode(k)
        detector.reset()
        scores = np.full(ep.n_samples, np.nan)
        first = None
        for i in range(ep.n_samples):
            fire = detector.push(ep.wrench[i])
            scores[i] = detector.probability
            if fire and first is None:
                first = i
        rec = ep.release_index
        delta = (
            (first - rec) * 1000.0 / ep.rate_hz
            if first is not None and rec is not None
            else float("nan")
        )
        rows.append(OpenLoopRow(ep.episode_id, ep.kind, ep.n_samples, first, rec, delta))
        if k < plots:
            _plot_open_loop(ep, scores, first, out_dir / f"{safe_name(ep.episode_id)}.png")
    import pandas as pd

    pd.DataFrame([asdict(r) for r in rows]).to_csv(out_dir / "open_loop.csv", index=False)
    return rows


def _plot_open_loop(ep: Any, scores: np.ndarray, first: int | None, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.arange(ep.n_samples) / ep.rate_hz
    fig, ax = plt.subplots(figsize=(8, 3.5))
    for j, name in enumerate(("fx", "fy", "fz")):
        ax.plot(t, ep.wrench[:, j], lw=0.7, label=name)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("force (N)")
    ax2 = ax.twinx()
    ax2.plot(t, scores, color="black", lw=0.7, label="score")
    ax2.set_ylabel("detector score")
    if ep.release_index is not None:
        ax.axvline(ep.release_index / ep.rate_hz, color="green", ls="--", lw=1, label="recorded")
    if first is not None:
        ax.axvline(first / ep.rate_hz, color="red", ls=":", lw=1, label="detector")
    ax.legend(loc="upper left", fontsize=7)
    ax.set_title(f"{ep.episode_id}: dashed recorded release, dotted detector release")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
