"""Event-level scoring: when did a detector open, and was that in time?

For a handover whose label window starts at s = release_index − open_len + 1:

- ``on_time``: the first release r satisfies r ≥ s − early_tol (default 250 readings =
  500 ms: the human object-transfer time is 300–700 ms, so opening up to half a
  second before the labelled instant still hands the object to a hand that holds it);
- ``premature``: r < s − early_tol, the object may fall;
- ``missed``: no release before the recording ends (the operator opened the gripper).

latency_ms = (r − s) / rate · 1000 (negative: before the label window). On a
disturbance episode any release is a ``false_release``, none is ``no_release``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd

HANDOVER_OUTCOMES = ("on_time", "premature", "missed")
DISTURBANCE_OUTCOMES = ("false_release", "no_release")


def first_true(decisions: np.ndarray) -> int | None:
    """Index of the first true (non-zero) entry, None where there is none."""
    hits = np.flatnonzero(decisions)
    return int(hits[0]) if len(hits) else None


def label_window_start(release_index: int, open_len: int) -> int:
    """s: the first of the last `open_len` readings up to the release (the label rule,
    `handover_ml.config.LabelRule`); it may be negative in an episode shorter than that."""
    return release_index - open_len + 1


def on_time_start(release_index: int, open_len: int, early_tol: int) -> int:
    """s − early_tol: the first reading at which a release is on time (module docstring).

    The one definition of the on-time window: `score_event` scores against it, the
    threshold tuning (`handover_ml.thresholds.event_extremes`) and the label bound
    (`scripts/label_ceiling.py`) split an episode at it, and injected impacts end
    before it (`handover_ml.augment.inject_impact`).
    """
    return label_window_start(release_index, open_len) - early_tol


def score_event(
    release: int | None,
    release_index: int | None,
    open_len: int,
    early_tol: int,
    rate_hz: float,
) -> tuple[str, float | None]:
    """(outcome, latency_ms) of one episode (module docstring)."""
    if release_index is None:
        return ("no_release" if release is None else "false_release"), None
    if release is None:
        return "missed", None
    s = label_window_start(release_index, open_len)
    latency_ms = (release - s) / rate_hz * 1000.0
    premature = release < on_time_start(release_index, open_len, early_tol)
    return ("premature" if premature else "on_time"), latency_ms


def summarize_outcomes(outcomes: Sequence[str], latencies_ms: Sequence[float | None]) -> dict:
    """Counts and rates; rates of handover outcomes are over handover episodes."""
    out: dict = {
        k: int(sum(o == k for o in outcomes)) for k in HANDOVER_OUTCOMES + DISTURBANCE_OUTCOMES
    }
    n_h = sum(out[k] for k in HANDOVER_OUTCOMES)
    n_d = sum(out[k] for k in DISTURBANCE_OUTCOMES)
    out["handover_episodes"] = n_h
    out["disturbance_episodes"] = n_d
    for k in HANDOVER_OUTCOMES:
        out[f"{k}_rate"] = out[k] / n_h if n_h else None
    out["false_release_rate"] = out["false_release"] / n_d if n_d else None
    lat = np.array(
        [x for o, x in zip(outcomes, latencies_ms, strict=True) if o == "on_time" and x is not None]
    )
    out["latency_ms_median"] = float(np.median(lat)) if len(lat) else None
    out["latency_ms_p05"] = float(np.percentile(lat, 5)) if len(lat) else None
    out["latency_ms_p95"] = float(np.percentile(lat, 95)) if len(lat) else None
    return out


def outcome_lines(metrics: dict) -> list[str]:
    """One line per detector and condition of `evaluate`'s metrics: its outcome counts."""
    lines = []
    for name, dm in metrics["detectors"].items():
        for cond in ("clean", "impacts"):
            if cond in dm:
                s = dm[cond]["events"]
                lines.append(
                    f"{name} [{cond}]: on time {s['on_time']}/{s['handover_episodes']}, "
                    f"premature {s['premature']}, missed {s['missed']}, "
                    f"false releases {s['false_release']}"
                )
    return lines


def pool_events(events: pd.DataFrame) -> dict:
    """Outcome summary per detector and condition over every fold's events."""
    out: dict = {}
    for (name, cond), g in events.groupby(["detector", "condition"], sort=False):
        lat = [None if pd.isna(x) else float(x) for x in g["latency_ms"]]
        out.setdefault(name, {})[cond] = summarize_outcomes(g["outcome"].tolist(), lat)
    return out


def markdown_table(pooled: dict) -> str:
    """`pool_events` output as a Markdown table (README, docs)."""
    lines = [
        "| detector | condition | on time | premature | missed | false release "
        "(disturbance) | median latency (ms) |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, conds in pooled.items():
        for cond, s in conds.items():
            n = s["handover_episodes"]
            fr = (
                f"{s['false_release']}/{s['disturbance_episodes']}"
                if s["disturbance_episodes"]
                else "–"
            )
            lat = "–" if s["latency_ms_median"] is None else f"{s['latency_ms_median']:.0f}"
            lines.append(
                f"| {name} | {cond} | {s['on_time_rate']:.1%} ({s['on_time']}/{n}) | "
                f"{s['premature_rate']:.1%} ({s['premature']}) | {s['missed_rate']:.1%} "
                f"({s['missed']}) | {fr} | {lat} |"
            )
    return "\n".join(lines)
