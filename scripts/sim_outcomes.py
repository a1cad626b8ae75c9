"""A detector's release outcomes on a simulated store, by the conditions the simulator adds.

The recordings have the arm still and no impact during a handover; the simulator also
starts some handovers with the arm moving and hits the tool before the grasp
(`moving`, `n_impacts` in its episode table). This splits `handover-ml eval`'s clean
release events on such a store by those two conditions, and describes the pulls
behind each outcome from the scenario's ground truth (`pull_force_max_n`,
`release_delay_s`: the key press after the pull began) and from the signal (how long
after the pull onset of `handover_ml.pull` the detector opened, on-time releases).

    .venv/bin/python scripts/sim_outcomes.py --events results/eval_sim/events.csv \
        --store data/processed/sim --detector lstm-cpu
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from handover_core.errors import HandoverError
from handover_ml.events import HANDOVER_OUTCOMES, summarize_outcomes
from handover_ml.pull import PullOnsetConfig, pull_onset
from handover_ml.store import EpisodeStore, read_store

log = logging.getLogger("sim_outcomes")


def handover_events(events: pd.DataFrame, store: EpisodeStore, detector: str) -> pd.DataFrame:
    """The detector's clean handover events joined with the store's episode table."""
    e = events[
        (events["detector"] == detector)
        & (events["condition"] == "clean")
        & events["outcome"].isin(HANDOVER_OUTCOMES)
    ]
    if e.empty:
        raise HandoverError(f"events: no clean handover events of detector {detector!r}")
    eps = store.episodes
    missing = {"moving", "n_impacts", "pull_force_max_n", "release_delay_s"} - set(eps.columns)
    if missing:
        raise HandoverError(f"store: not a simulated store (no {', '.join(sorted(missing))})")
    cols = ["episode_id", "moving", "n_impacts", "pull_force_max_n", "release_delay_s"]
    out = e.merge(eps[cols], on="episode_id", how="inner", validate="one_to_one")
    if len(out) != len(e):
        raise HandoverError("events: episodes not in the store (another store's events?)")
    return out.reset_index(drop=True)


def onset_delays_s(h: pd.DataFrame, store: EpisodeStore) -> pd.Series:
    """Seconds from the pull onset to the detector's release, for on-time releases."""
    index = {eid: i for i, eid in enumerate(store.episodes["episode_id"])}
    cfg = PullOnsetConfig()
    out = pd.Series(np.nan, index=h.index)
    for i, row in h[h["outcome"] == "on_time"].iterrows():
        ep = store.episode(index[row["episode_id"]])
        onset = pull_onset(ep.wrench[: ep.release_index + 1, :3].astype(np.float64), cfg)
        if onset is not None:
            out[i] = (row["release_index"] - onset) / store.rate_hz
    return out


def condition_table(h: pd.DataFrame) -> str:
    arm = np.where(h["moving"].astype(bool), "moving", "still")
    hits = np.where(h["n_impacts"].fillna(0) > 0, "1-2 impacts", "no impact")
    rows = ["| arm | impacts | handovers | on time | premature | missed |", "|---" * 6 + "|"]
    groups = [(a, b) for a in ("still", "moving") for b in ("no impact", "1-2 impacts")]
    for a, b in [*groups, ("all", "all")]:
        sel = h if a == "all" else h[(arm == a) & (hits == b)]
        st = summarize_outcomes(sel["outcome"].tolist(), [None] * len(sel))
        n = st["handover_episodes"]
        cells = [f"{st[o]} ({st[o + '_rate']:.1%})" if n else "0" for o in HANDOVER_OUTCOMES]
        rows.append(f"| {a} | {b} | {n} | " + " | ".join(cells) + " |")
    return "\n".join(rows)


def pull_table(h: pd.DataFrame) -> str:
    rows = [
        "| outcome | pull peak (N) | key press after the pull began (s) |"
        " release after the pull onset (s) |",
        "|---|---|---|---|",
    ]
    for o in HANDOVER_OUTCOMES:
        sel = h[h["outcome"] == o]
        if sel.empty:
            continue
        delay = sel["onset_delay_s"].dropna()
        rows.append(
            f"| {o} ({len(sel)}) | {sel['pull_force_max_n'].median():.1f} | "
            f"{sel['release_delay_s'].median():.2f} | "
            + (f"{delay.median():.3f}" if len(delay) else "–")
            + " |"
        )
    return "\n".join(rows)


def arg_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--events", type=Path, required=True, help="handover-ml eval's events.csv")
    ap.add_argument("--store", type=Path, required=True, help="the simulated store it scored")
    ap.add_argument("--detector", default="lstm-cpu")
    return ap


def main() -> int:
    args = arg_parser().parse_args()
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    try:
        events = pd.read_csv(args.events)
        store = read_store(args.store)
        h = handover_events(events, store, args.detector)
    except (OSError, HandoverError) as err:
        log.error("%s", err)
        return 2
    still = ~h["moving"].astype(bool) & (h["n_impacts"].fillna(0) == 0)
    h["onset_delay_s"] = np.nan
    # The onset rule takes an impact or the end of an arm motion for a pull: only the
    # still-arm, impact-free handovers give the detector's delay after the real onset.
    h.loc[still, "onset_delay_s"] = onset_delays_s(h[still], store)
    log.info(
        "%s on %s, clean handovers by condition\n%s\n\nthe pulls behind each outcome "
        "(medians; the last column: still arm, no impact)\n%s",
        args.detector,
        args.store,
        condition_table(h),
        pull_table(h),
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
