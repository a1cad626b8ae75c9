"""Evaluation stage: detectors + episode store → window and event metrics, plots.

    result = evaluate(detectors, store, impacts=impacts, seed=0)
    write_evaluation(result, out_dir)   # metrics.json, events.csv, PNG plots

Per detector, on the store's episodes that the detector did not see in training
(its artifact lists them; built-in thresholds saw none):

- window level: windows of the detector's training window config (500 readings,
  stride 10), label = label of the last reading, prediction = the decision the
  streaming detector holds at that reading; accuracy, precision, recall, F1, ROC-AUC
  and the confusion matrix (scikit-learn);
- event level: the first release of every episode and its outcome
  (`handover_ml.events`). Scores come from `Detector.scores`, which equals pushing the
  episode reading by reading through `Detector.push` (tested).

With `impacts`, every handover episode also gets one impact (seeded, the same for
every detector) before the pull, and is scored again under condition ``impacts``.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from sklearn.metrics import (
    accuracy_score,
    confusion_matrix,
    f1_score,
    precision_score,
    recall_score,
    roc_auc_score,
)

from handover_core.errors import StoreError
from handover_core.progress import progress_bar
from handover_ml.augment import Impact, inject_random_impact
from handover_ml.detector import Detector, episode_baseline
from handover_ml.events import first_true, label_window_start, score_event, summarize_outcomes
from handover_ml.store import EpisodeStore
from handover_ml.thresholds import force_change_n

log = logging.getLogger(__name__)

EVENT_COLUMNS = ("episode_id", "detector", "release_index", "outcome", "latency_ms")


@dataclass(frozen=True)
class Condition:
    """One version of the episodes: clean, or with an injected impact each."""

    name: str
    wrench: list[np.ndarray]
    impact_start: list[int | None]


@dataclass
class EvalResult:
    metrics: dict[str, Any]
    events: pd.DataFrame
    traces: dict[str, list[dict[str, Any]]] = field(default_factory=dict)  # for plots
    confusion: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)


def injected_condition(
    store: EpisodeStore,
    impacts: Sequence[Impact],
    seed: int,
    early_tol: int,
    earliest_start: int = 500,
) -> Condition:
    """Each handover of `store` with one impact, drawn and placed with `seed`."""
    if not impacts:
        raise StoreError("no impacts to inject (the disturbance store has none)")
    rule = store.label_rule
    offs, wrench = store.offsets, store.wrench()
    rng = np.random.default_rng(seed)
    ws, starts, skipped = [], [], 0
    for i, r in enumerate(store.episodes["release_index"]):
        w = wrench[offs[i] : offs[i + 1]]
        rel = None if pd.isna(r) else int(r)
        inj = None
        if rel is not None:
            inj = inject_random_impact(
                w, rel, impacts, rng, rule.open_len, early_tol, earliest_start
            )
            skipped += inj is None
        ws.append(w if inj is None else inj[0])
        starts.append(None if inj is None else inj[1])
    if skipped:
        log.warning("%d handover episodes too short for an impact before the pull", skipped)
    return Condition("impacts", ws, starts)


def _window_metrics(y: np.ndarray, score: np.ndarray, pred: np.ndarray) -> dict[str, Any]:
    finite = np.where(
        np.isfinite(score),
        score,
        np.nanmin(score[np.isfinite(score)]) if np.isfinite(score).any() else 0.0,
    )
    both = len(np.unique(y)) == 2
    return {
        "windows": int(len(y)),
        "positive": int(y.sum()),
        "accuracy": float(accuracy_score(y, pred)),
        "precision": float(precision_score(y, pred, zero_division=0)),
        "recall": float(recall_score(y, pred, zero_division=0)),
        "f1": float(f1_score(y, pred, zero_division=0)),
        "roc_auc": float(roc_auc_score(y, finite)) if both else None,
        "confusion_matrix": confusion_matrix(y, pred, labels=[0, 1]).tolist(),
    }


def evaluate(
    detectors: Sequence[Detector],
    store: EpisodeStore,
    impacts: Sequence[Impact] | None = None,
    seed: int = 0,
    early_tol: int = 250,
    exclude_training: bool = True,
    progress: bool = True,
    trace_episodes: int = 6,
) -> EvalResult:
    """Score `detectors` on `store` (module docstring)."""
    if not detectors:
        raise StoreError("no detectors to evaluate")
    offs, wrench = store.offsets, store.wrench()
    n = len(store.episodes)
    conditions = [Condition("clean", [wrench[offs[i] : offs[i + 1]] for i in range(n)], [None] * n)]
    if impacts is not None:
        conditions.append(injected_condition(store, impacts, seed, early_tol))
    metrics: dict[str, Any] = {
        "early_tol": early_tol,
        "rate_hz": store.rate_hz,
        "open_len": store.label_rule.open_len,
        "seed": seed,
        "detectors": {},
    }
    if impacts is not None:
        # Where the injected impacts were cut: a reader checks they are not the
        # training disturbances (the artifact lists those).
        metrics["impacts"] = {
            "count": len(impacts),
            "sources": sorted({i.source for i in impacts}),
        }
    run = _Run(store, early_tol, trace_episodes, exclude_training)
    with progress_bar(progress) as prog:
        task = prog.add_task("evaluating", total=len(detectors) * len(conditions) * n, status="")

        def advance(description: str) -> None:
            prog.update(task, advance=1, description=description)

        for det in detectors:
            metrics["detectors"][det.name] = run.detector(det, conditions, advance)
    events = pd.DataFrame(run.rows, columns=[*EVENT_COLUMNS, "condition", "impact_start"])
    events["release_index"] = events["release_index"].astype("Int64")
    events["impact_start"] = events["impact_start"].astype("Int64")
    return EvalResult(metrics, events, run.traces, run.confusion)


@dataclass
class _Run:
    """What `evaluate` gathers over its detectors: event rows, traces, confusion."""

    store: EpisodeStore
    early_tol: int
    trace_episodes: int
    exclude_training: bool
    rows: list[dict[str, Any]] = field(default_factory=list)
    traces: dict[str, list[dict[str, Any]]] = field(default_factory=dict)
    confusion: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        eps = self.store.episodes
        self.ids = [str(x) for x in eps["episode_id"]]
        self.releases = [None if pd.isna(r) else int(r) for r in eps["release_index"]]
        self.labels = self.store.labels()

    def episodes_for(self, det: Detector) -> list[int]:
        """The store's episodes `det` never saw in training (all with exclude_training off)."""
        ids = self.ids
        seen = set(det.spec.train_episodes) | set(det.spec.val_episodes)
        use = [i for i in range(len(ids)) if not (self.exclude_training and ids[i] in seen)]
        if not use:
            raise StoreError(f"{det.name}: every episode of the store was used in training")
        if len(use) < len(ids):
            log.info("%s: skipping %d episodes it was trained on", det.name, len(ids) - len(use))
        return use

    def detector(
        self, det: Detector, conditions: Sequence[Condition], advance: Callable[[str], None]
    ) -> dict[str, Any]:
        """The metrics of one detector under every condition."""
        use = self.episodes_for(det)
        dm: dict[str, Any] = {
            "threshold": det.threshold,
            "episodes": len(use),
            "decision_period": det.decision_period,
        }
        k = self.trace_episodes
        sample_ids = set(use[:: max(1, len(use) // k)][:k])
        for cond in conditions:
            outcomes, lats, ys, ss = [], [], [], []
            for i in use:
                advance(f"{det.name} [{cond.name}]")
                if cond.name != "clean" and self.releases[i] is None:
                    continue  # disturbances are scored once, clean
                outcome, lat, y, held = self.episode(det, cond, i, i in sample_ids)
                outcomes.append(outcome)
                lats.append(lat)
                ys.append(y)
                ss.append(held)
            y, sc = np.concatenate(ys), np.concatenate(ss)
            wm = _window_metrics(y, sc, sc > det.threshold)
            self.confusion.setdefault(det.name, {})[cond.name] = np.array(wm["confusion_matrix"])
            dm[cond.name] = {"events": summarize_outcomes(outcomes, lats), "windows": wm}
        return dm

    def episode(
        self, det: Detector, cond: Condition, i: int, trace: bool
    ) -> tuple[str, float | None, np.ndarray, np.ndarray]:
        """One episode: its event row (recorded), outcome and latency, and the window
        labels with the score the detector holds at each window's last reading."""
        rule, rate = self.store.label_rule, self.store.rate_hz
        w = cond.wrench[i]
        s = det.scores(w)
        r = first_true(np.nan_to_num(s, nan=-np.inf) > det.threshold)
        outcome, lat = score_event(r, self.releases[i], rule.open_len, self.early_tol, rate)
        self.rows.append(
            {
                "episode_id": self.ids[i],
                "detector": det.name,
                "release_index": r,
                "outcome": outcome,
                "latency_ms": lat,
                "condition": cond.name,
                "impact_start": cond.impact_start[i],
            }
        )
        if trace:
            self.traces.setdefault(f"{cond.name}", []).append(
                {
                    "episode_id": self.ids[i],
                    "detector": det.name,
                    "scores": s,
                    "wrench": w,
                    "release": r,
                    "release_index": self.releases[i],
                    "threshold": det.threshold,
                    "impact_start": cond.impact_start[i],
                    "baseline_readings": det.baseline_readings or 50,
                }
            )
        win_cfg = det.spec.window
        ends = np.arange(win_cfg.sequence_length - 1, len(w), win_cfg.stride)
        held = pd.Series(s).ffill().to_numpy()[ends]
        y = self.labels[self.store.offsets[i] + ends]
        return outcome, lat, y, np.nan_to_num(held, nan=-np.inf)


def write_evaluation(result: EvalResult, out: Path) -> Path:
    """`out/metrics.json`, `out/events.csv` and the PNG plots."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "metrics.json").write_text(json.dumps(result.metrics, indent=2))
    result.events.to_csv(out / "events.csv", index=False, float_format="%.1f")
    _plots(result, out)
    return out


def _plots(result: EvalResult, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")

    for cond, traces in result.traces.items():
        if traces:
            _plot_load_curves(cond, traces, result.metrics, out / f"load_curves_{cond}.png")
    if result.confusion:
        _plot_confusion(result.confusion, out / "confusion_matrices.png")
    _plot_latency(result.events, out / "latency_histogram.png")


def _plot_load_curves(
    cond: str, traces: list[dict[str, Any]], metrics: dict[str, Any], path: Path
) -> None:
    """Per traced episode: |F − F0|, the label window, the impact, each detector's score
    and release."""
    import matplotlib.pyplot as plt

    by_ep: dict[str, list[dict[str, Any]]] = {}
    for t in traces:
        by_ep.setdefault(t["episode_id"], []).append(t)
    n = len(by_ep)
    fig, axes = plt.subplots(n, 1, figsize=(10, 2.4 * n), squeeze=False)
    for ax, (eid, ts) in zip(axes[:, 0], by_ep.items(), strict=True):
        _load_curve(ax, ts, metrics)
        ax.set_title(f"{eid} [{cond}]", fontsize=8)
    axes[-1, 0].set_xlabel("time (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _load_curve(ax: Any, ts: list[dict[str, Any]], metrics: dict[str, Any]) -> None:
    rate = metrics["rate_hz"]
    w = ts[0]["wrench"]
    t_s = np.arange(len(w)) / rate
    b = ts[0]["baseline_readings"]
    d = force_change_n(w[:, :3].astype(np.float64), episode_baseline(w, b)[:3])
    ax.plot(t_s, d, color="0.4", lw=0.8, label="|F − F0| (N)")
    ax.set_ylabel("N")
    rel = ts[0]["release_index"]
    if rel is not None:
        s0 = label_window_start(rel, metrics["open_len"]) / rate
        ax.axvspan(s0, rel / rate, color="g", alpha=0.2, label="label window")
    if ts[0]["impact_start"] is not None:
        ax.axvline(ts[0]["impact_start"] / rate, color="r", ls=":", label="injected impact")
    ax2 = ax.twinx()
    for k, tr in enumerate(ts):
        s = tr["scores"]
        m = np.isfinite(s)
        color = f"C{k}"
        # Thresholds on a force (N) share the force axis; probabilities get their own.
        if tr["detector"] in ("fz-threshold", "force-threshold") or np.nanmax(np.abs(s)) > 1.0:
            label = f"{tr['detector']} score"
            ax.plot(t_s[m], s[m], color=color, lw=0.8, alpha=0.7, label=label)
        else:
            ax2.plot(t_s[m], s[m], color=color, lw=0.9, label=tr["detector"])
        if tr["release"] is not None:
            ax.axvline(tr["release"] / rate, color=color, lw=1.5)
    ax2.set_ylim(-0.05, 1.05)
    ax2.set_ylabel("P(open)")
    ax.legend(fontsize=6, loc="upper left")
    if ax2.get_legend_handles_labels()[0]:
        ax2.legend(fontsize=6, loc="center left")


def _plot_confusion(confusion: dict[str, dict[str, np.ndarray]], path: Path) -> None:
    import matplotlib.pyplot as plt

    names = list(confusion)
    conds = sorted({c for v in confusion.values() for c in v})
    fig, axes = plt.subplots(
        len(conds), len(names), figsize=(3 * len(names), 3 * len(conds)), squeeze=False
    )
    for j, name in enumerate(names):
        for k, cond in enumerate(conds):
            ax = axes[k, j]
            cm = confusion[name].get(cond)
            if cm is None:
                ax.axis("off")
                continue
            ax.imshow(cm, cmap="Blues")
            for (a, b), v in np.ndenumerate(cm):
                ax.text(b, a, str(v), ha="center", va="center", fontsize=8)
            ax.set_xticks([0, 1], ["keep", "open"])
            ax.set_yticks([0, 1], ["keep", "open"])
            ax.set_title(f"{name} [{cond}]", fontsize=8)
            ax.set_xlabel("predicted")
            ax.set_ylabel("label")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _plot_latency(events: pd.DataFrame, path: Path) -> None:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 3.5))
    for (name, cond), g in events.groupby(["detector", "condition"]):
        lat = g.loc[g["outcome"] == "on_time", "latency_ms"].dropna()
        if len(lat):
            ax.hist(lat, bins=30, alpha=0.5, label=f"{name} [{cond}]")
    ax.set_xlabel("latency from the label window start (ms), on-time releases")
    ax.set_ylabel("episodes")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
