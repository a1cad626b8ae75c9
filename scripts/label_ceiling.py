"""How well can any pull-keyed detector score against key-press labels? An upper bound.

The shared recordings end when the operator pressed a key (the gripper opened at the
last reading); the label window is the last `open_len` readings and a release counts
as on time from `early_tol` readings before it. A detector that reads only the wrist
force can at best react to the pull. This script finds each handover's pull onset
(the first reading where the force has left its value of ~1 s before by more than
`level` N, for `hold` readings) and scores the oracle family "release a fixed delay D
after the onset" with the evaluation's rule, for every D: the best D gives the share
of recordings that any detector keyed to the pull onset can release on time.

    .venv/bin/python scripts/label_ceiling.py --data data/processed/real --out runs/ceiling
"""

from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path

import numpy as np

from handover_ml.events import on_time_start
from handover_ml.pull import PullOnsetConfig, pull_onset
from handover_ml.store import read_store

log = logging.getLogger("label_ceiling")


def score_delays(
    onsets: list[int | None], releases: list[int], open_len: int, early_tol: int, delays: range
) -> list[dict[str, int]]:
    """Outcomes of "release D readings after the onset" for every D in `delays`."""
    out = []
    for d in delays:
        on = pre = miss = 0
        for o, r in zip(onsets, releases, strict=True):
            first_ok = on_time_start(r, open_len, early_tol)
            if o is None or o + d > r:
                miss += 1
            elif o + d < first_ok:
                pre += 1
            else:
                on += 1
        out.append({"delay": d, "on_time": on, "premature": pre, "missed": miss})
    return out


def arg_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--levels", type=float, nargs="+", default=[3.0, 5.0, 8.0])
    ap.add_argument("--hold", type=int, default=5, help="readings above the level")
    ap.add_argument("--lag", type=int, default=500, help="reference this many readings back")
    ap.add_argument("--early-tol", type=int, default=250)
    ap.add_argument("--premature-budget", type=float, default=0.02)
    return ap


def main() -> None:
    args = arg_parser().parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    store = read_store(args.data)
    open_len = store.label_rule.open_len
    wrench = store.wrench()
    eps = store.episodes
    forces, releases = [], []
    for i in range(len(eps)):
        r = eps["release_index"].iloc[i]
        if eps["kind"].iloc[i] != "handover" or r != r:  # NaN: a disturbance recording
            continue
        a, b = store.offsets[i], store.offsets[i + 1]
        forces.append(wrench[a:b, :3].astype(np.float64))
        releases.append(int(r))
    n = len(forces)
    result: dict[str, object] = {"handovers": n, "open_len": open_len, "early_tol": args.early_tol}
    rows = []
    for level in args.levels:
        cfg = PullOnsetConfig(level_n=level, hold_readings=args.hold, lag_readings=args.lag)
        onsets = [pull_onset(f, cfg) for f in forces]
        lead_ms = [
            (r - o) * 1000.0 / store.rate_hz
            for o, r in zip(onsets, releases, strict=True)
            if o is not None
        ]
        scored = score_delays(onsets, releases, open_len, args.early_tol, range(0, 401, 5))
        best = max(scored, key=lambda s: (s["on_time"], -s["premature"]))
        cap = int(np.floor(args.premature_budget * n))
        within = [s for s in scored if s["premature"] <= cap]
        best_cap = max(within, key=lambda s: s["on_time"]) if within else None
        row = {
            "level_n": level,
            "no_onset": sum(o is None for o in onsets),
            "onset_to_press_ms": {
                q: float(np.percentile(lead_ms, q)) for q in (5, 10, 25, 50, 75, 90, 95)
            },
            "over_700ms": int(
                sum(v > (open_len + args.early_tol) * 1000 / store.rate_hz for v in lead_ms)
            ),
            "best": best,
            "best_within_budget": best_cap,
        }
        rows.append(row)
        log.info(
            "level %.0f N: onset→press median %.0f ms (5–95%%: %.0f–%.0f), %d of %d longer "
            "than the on-time window; best fixed delay %d readings: %d on time, %d premature, "
            "%d missed; within %d premature: %s",
            level,
            row["onset_to_press_ms"][50],
            row["onset_to_press_ms"][5],
            row["onset_to_press_ms"][95],
            row["over_700ms"],
            n,
            best["delay"],
            best["on_time"],
            best["premature"],
            best["missed"],
            cap,
            best_cap,
        )
    result["levels"] = rows
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "ceiling.json").write_text(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
