"""The plots of closed-loop runs: outcomes per run, one episode's signals, the
comparison's failures (files named by `handover_closed_loop.results`)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from handover_closed_loop.episode import OUTCOMES, EpisodeResult, Trace

if TYPE_CHECKING:
    from handover_closed_loop.results import ReplayRun


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_outcomes(run: ReplayRun, path: Path) -> None:
    """Episodes per outcome of one run."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(5, 3))
    ax.bar(OUTCOMES, [run.summary[k] for k in OUTCOMES], color="tab:blue")
    ax.set_title(f"{run.label}: {run.summary['episodes']} episodes")
    ax.set_ylabel("episodes")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_trace(tr: Trace, res: EpisodeResult, path: Path) -> None:
    """One episode: the sensed force and the detector's score, the ISO monitor's worst pair
    (the true speed towards the person against its limit; gaps: no pair near enough to
    matter), the scaling α and the gripper; the ideal and actual release."""
    plt = _pyplot()
    t = np.asarray(tr.t_s)
    fig, axes = plt.subplots(3, 1, figsize=(8, 6.5), sharex=True)
    axes[0].plot(t, tr.force_n, lw=0.8)
    axes[0].set_ylabel("|F| sensor (N)")
    ax2 = axes[0].twinx()
    ax2.plot(t, tr.probability, color="tab:orange", lw=0.8)
    ax2.set_ylabel("detector score")
    axes[1].plot(t, tr.speed_toward_m_s, lw=0.8, label="true speed towards the person (worst pair)")
    axes[1].plot(t, tr.limit_m_s, lw=0.8, label="ISO limit max(SSM, PFL)")
    axes[1].set_ylabel("m/s")
    axes[1].legend(loc="upper right", fontsize=7)
    axes[2].plot(t, tr.alpha, lw=0.8, label="alpha")
    axes[2].plot(t, np.asarray(tr.gripper_open, dtype=float), lw=0.8, label="gripper open")
    axes[2].set_xlabel("t (s)")
    axes[2].legend(loc="upper right", fontsize=7)
    for ax in axes:
        if math.isfinite(res.ideal_release_s):
            ax.axvline(res.ideal_release_s, color="green", ls="--", lw=0.8)
        if math.isfinite(res.release_s):
            ax.axvline(res.release_s, color="red", ls=":", lw=0.8)
    axes[0].set_title(
        f"episode {res.episode} ({res.object}): {res.outcome}; dashed: ideal release, "
        "dotted: release"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_failures(runs: Sequence[ReplayRun], path: Path) -> None:
    """The failures of several runs on the same episodes, stacked per outcome."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 3.5))
    bottom = np.zeros(len(runs))
    for k, colour in zip(OUTCOMES[1:], ("tab:red", "tab:orange", "tab:gray", "black"), strict=True):
        vals = np.array([r.summary[k] for r in runs], dtype=float)
        ax.bar([r.label for r in runs], vals, bottom=bottom, label=k, color=colour)
        bottom += vals
    ax.set_ylabel(f"failures of {runs[0].summary['episodes']} handovers")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
