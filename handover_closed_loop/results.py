"""What closed-loop runs produced: the summaries and the files of `handover-ml replay`.

Per run (`write_closed_loop`): `episodes.csv` (one `EpisodeResult` per episode),
`summary.json` (`summarize_episodes`: counts per outcome, ISO violations, the real-time
factor; with faults, `summarize_faults`: the counts per fault) and the plots
(`handover_closed_loop.plots`). For several runs on the same episodes
(`write_comparison`): the paper's comparison table, `comparison.csv`.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from handover_closed_loop.episode import OUTCOMES, EpisodeResult, Trace
from handover_closed_loop.faults import NO_RELEASE_FAULTS
from handover_closed_loop.plots import plot_failures, plot_outcomes, plot_trace


@dataclass
class ReplayRun:
    """Everything one closed-loop run produced (written by `write_closed_loop`)."""

    label: str
    detector: str
    controller: str
    results: list[EpisodeResult]
    traces: dict[int, Trace]
    summary: dict[str, Any]


def run_summary(
    results: Sequence[EpisodeResult],
    step_us_p: dict[str, float],
    *,
    detector: str,
    controller: str,
    seed: int,
    impacts: bool,
    with_faults: bool,
    run_wall_s: float,
    configs: dict[str, Any],
) -> dict[str, Any]:
    """The `summary.json` of a run, of `replay` and of `sim-cell` alike: the episodes'
    summary (`summarize_episodes`), with faults the counts per fault, what ran, and every
    config that shaped it (`configs`: name -> pydantic model)."""
    summary = summarize_episodes(results, step_us_p)
    if with_faults:
        summary["faults"] = summarize_faults(results)
    summary["run_wall_s"] = run_wall_s
    summary.update(
        detector=detector,
        controller=controller,
        seed=seed,
        impacts=impacts,
        config={name: cfg.model_dump(mode="json") for name, cfg in configs.items()},
    )
    return summary


def summarize_episodes(
    results: Sequence[EpisodeResult], step_us_p: dict[str, float]
) -> dict[str, Any]:
    """Counts per outcome, ISO violations (episodes with any), the real-time factor."""
    n = len(results)
    counts = {k: sum(r.outcome == k for r in results) for k in OUTCOMES}
    sim_s = sum(r.duration_s for r in results)
    wall_s = sum(r.wall_s for r in results)
    cpu_s = sum(r.cpu_s for r in results)
    delays = [r.release_delay_s for r in results if r.outcome == "success"]
    return {
        "episodes": n,
        **counts,
        "failures": n - counts["success"],
        # Drops caused by the controller: it opened while the hand did not hold the object.
        "releases_without_hand": sum(r.released_with_object_in_hand is False for r in results),
        "iso_violations": sum(r.iso_violation_ticks > 0 for r in results),
        "iso_violation_ticks": sum(r.iso_violation_ticks for r in results),
        "max_iso_excess_m_s": max((r.max_iso_excess_m_s for r in results), default=float("nan")),
        "max_cmd_excess_m_s": max((r.max_cmd_excess_m_s for r in results), default=float("nan")),
        "realtime_factor": sim_s / wall_s if wall_s > 0 else float("nan"),
        # Simulated time over the CPU time the process got: what one free core would
        # run at; on a shared machine the wall-clock factor is mostly the others' load.
        "realtime_factor_cpu": sim_s / cpu_s if cpu_s > 0 else float("nan"),
        "simulated_s": sim_s,
        "wall_s": wall_s,
        "cpu_s": cpu_s,
        "median_release_delay_s": float(np.median(delays)) if delays else float("nan"),
        "median_peak_ft_change_n": float(np.median([r.peak_ft_change_n for r in results]))
        if results
        else float("nan"),
        **step_us_p,
    }


def _max_measured(values: Iterable[float]) -> float | None:
    """The largest of the values measured (not NaN); None when none was."""
    got = [v for v in values if not math.isnan(v)]
    return max(got) if got else None


def summarize_faults(results: Sequence[EpisodeResult]) -> dict[str, dict[str, Any]]:
    """Per fault name: outcomes, releases during the fault, ISO violations, the
    longest time from a stopping fault's onset to a zero command, and for protective
    stops the worst measured-over-assumed stopping time and distance (SSM's T_s and S_s
    at the stop's start, `handover_closed_loop.stops`; over 1: SSM assumed too little)."""
    out: dict[str, dict[str, Any]] = {}
    for name in dict.fromkeys(r.fault for r in results if r.fault):
        rs = [r for r in results if r.fault == name]
        out[name] = {
            "episodes": len(rs),
            **{k: sum(r.outcome == k for r in rs) for k in OUTCOMES},
            "releases_during_fault": sum(r.released_during_fault for r in rs)
            if name in NO_RELEASE_FAULTS
            else None,
            "releases_without_hand": sum(r.released_with_object_in_hand is False for r in rs),
            "iso_violations": sum(r.iso_violation_ticks > 0 for r in rs),
            "max_stop_ms": _max_measured(r.stop_ms for r in rs),
            "max_stop_time_ratio": _max_measured(r.stop_time_ratio for r in rs),
            "max_stop_distance_ratio": _max_measured(r.stop_distance_ratio for r in rs),
            "max_stop_distance_excess_m": _max_measured(r.stop_distance_excess_m for r in rs),
        }
    return out


def write_closed_loop(run: ReplayRun, out_dir: Path) -> None:
    """`episodes.csv`, `summary.json` and the plots of one run into `out_dir`."""
    import pandas as pd

    out_dir.mkdir(parents=True, exist_ok=True)
    pd.DataFrame([asdict(r) for r in run.results]).to_csv(out_dir / "episodes.csv", index=False)
    (out_dir / "summary.json").write_text(json.dumps(_json_safe(run.summary), indent=2))
    plot_outcomes(run, out_dir / "outcomes.png")
    for i, tr in run.traces.items():
        plot_trace(tr, run.results[i], out_dir / f"episode_{i:03d}.png")


def write_comparison(runs: Sequence[ReplayRun], out_dir: Path) -> Path:
    """The paper's comparison table (`comparison.csv`) and a bar chart of failures."""
    import pandas as pd

    keys = (
        "episodes",
        *OUTCOMES,
        "failures",
        "iso_violations",
        "realtime_factor",
        "realtime_factor_cpu",
        "median_release_delay_s",
        "median_peak_ft_change_n",
        "step_p99_us",
    )
    rows = [
        {
            "run": r.label,
            "controller": r.controller,
            "detector": r.detector,
            **{k: r.summary[k] for k in keys},
        }
        for r in runs
    ]
    path = out_dir / "comparison.csv"
    pd.DataFrame(rows).to_csv(path, index=False)
    plot_failures(runs, out_dir / "comparison.png")
    return path


def _json_safe(o: Any) -> Any:
    if isinstance(o, dict):
        return {k: _json_safe(v) for k, v in o.items()}
    if isinstance(o, list | tuple):
        return [_json_safe(v) for v in o]
    if isinstance(o, float) and not math.isfinite(o):
        return None
    if isinstance(o, np.generic):
        return _json_safe(o.item())
    return o
