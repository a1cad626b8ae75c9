"""Sim-to-real: detectors trained on simulated episodes, scored on the real recordings.

    .venv/bin/python scripts/sim2real.py --real data/processed/real --sim data/processed/sim \
        --config configs/cpu.yaml --out runs/sim2real [--folds 5] [--only-folds 0 1]

1. Sim only: each `--config` detector is trained on the whole simulated store and
   evaluated (`handover_ml.evaluate.evaluate`) on every real handover, clean and with
   one impact each cut from the real disturbance recording, and on the disturbance
   recording itself (false releases). No real reading is used for training.
   `--rule P,HOLD` also scores each at that decision rule instead of its own.
2. Sim added to real (skipped with `--folds 0`): episode-grouped k-fold
   cross-validation on the real handovers; each fold trains twice, on its real
   training handovers (plus one half of the disturbance recording) alone and with the
   simulated episodes added, and both are scored on the fold's test handovers, clean
   and with impacts from the other half, as `scripts/crossval.py` does.

Writes OUT/sim2real.json and OUT/sim2real.md (the tables for the README).
"""

from __future__ import annotations

import argparse
import json
import logging
import time
from pathlib import Path

import numpy as np
import pandas as pd
from pydantic import ValidationError

from handover_ml.augment import ImpactConfig, find_impacts
from handover_ml.detector import Detector
from handover_ml.evaluate import evaluate
from handover_ml.events import markdown_table, pool_events
from handover_ml.split import share_disturbances
from handover_ml.store import Episode, EpisodeStore, build_store, read_store
from handover_ml.train import FixedRule, TrainConfig, load_train_config, train
from handover_ml.windowing import grouped_kfold

log = logging.getLogger("sim2real")


def episodes_of(store: EpisodeStore, kind: str | None = None) -> list[Episode]:
    return [
        store.episode(i) for i, k in enumerate(store.episodes["kind"]) if kind is None or k == kind
    ]


def strip(e: Episode) -> Episode:
    """The episode without producer columns (stores of mixed producers share a schema),
    but for the pull's recorded start, which the pull target searches its onset from."""
    keep = {k: e.extra[k] for k in ("t_pull_s",) if k in e.extra}
    return Episode(
        episode_id=e.episode_id,
        source=e.source,
        kind=e.kind,
        wrench=e.wrench,
        rate_hz=e.rate_hz,
        input_rate_hz=e.input_rate_hz,
        release_index=e.release_index,
        object=e.object,
        extra=keep,
    )


def store_of(eps: list[Episode], like: EpisodeStore) -> EpisodeStore:
    return build_store([strip(e) for e in eps], like.label_rule, like.rate_hz, producer="sim2real")


def sim_only(
    real: EpisodeStore,
    sim: EpisodeStore,
    cfgs: list[TrainConfig],
    seed: int,
    early_tol: int,
    rules: tuple[FixedRule, ...] = (),
) -> tuple[dict, dict]:
    dets, train_s = [], {}
    for cfg in cfgs:
        t0 = time.perf_counter()
        res = train(sim, cfg, seed=seed, progress=False)
        train_s[cfg.name] = time.perf_counter() - t0
        log.info("sim only: trained %s in %.0f s", cfg.name, train_s[cfg.name])
        spec = res.spec
        dets.append(Detector(spec, res.weights))
        # The same network at other decision rules: how much of the figure is the rule
        # tuned on the simulated validation split.
        for rule in rules:
            name = f"{spec.name} [P > {rule.threshold:g}, {rule.hold_decisions}]"
            upd = {"name": name, **rule.model_dump()}
            dets.append(Detector(spec.model_copy(update=upd), res.weights))
    impacts = [
        i
        for ep in episodes_of(real, "disturbance")
        for i in find_impacts(ep.wrench, ImpactConfig())
    ]
    ev = evaluate(dets, real, impacts=impacts, seed=seed + 100, early_tol=early_tol, progress=False)
    return pool_events(ev.events), {"train_s": train_s, "impacts": len(impacts)}


def cross_validation(
    real: EpisodeStore,
    sim: EpisodeStore,
    cfgs: list[TrainConfig],
    folds: int,
    only: list[int] | None,
    seed: int,
    early_tol: int,
) -> tuple[dict, list]:
    hand = episodes_of(real, "handover")
    # The disturbance recording cut in two as the pipeline's split cuts it.
    half = share_disturbances(real, cfgs[0].impacts)
    sim_eps = episodes_of(sim)
    events, per_fold = [], []
    for f, (tr, te) in enumerate(grouped_kfold(len(hand), folds, seed)):
        if only is not None and f not in only:
            continue
        train_dist, test_dist = half[f % 2], half[1 - f % 2]
        base = [hand[i] for i in tr] + train_dist
        test = store_of([hand[i] for i in te] + test_dist, real)
        impacts = [i for ep in test_dist for i in find_impacts(ep.wrench, ImpactConfig())]
        dets, fold = [], {"fold": f, "train_s": {}}
        for cfg in cfgs:
            for tag, eps in (("real", base), ("real+sim", base + sim_eps)):
                t0 = time.perf_counter()
                res = train(store_of(eps, real), cfg, seed=seed + f, progress=False)
                name = f"{cfg.name} [{tag}]"
                fold["train_s"][name] = time.perf_counter() - t0
                log.info("fold %d: trained %s in %.0f s", f, name, fold["train_s"][name])
                spec = res.spec.model_copy(update={"name": name})
                dets.append(Detector(spec, res.weights))
        ev = evaluate(
            dets, test, impacts=impacts, seed=seed + 100 + f, early_tol=early_tol, progress=False
        )
        ev.events["fold"] = f
        events.append(ev.events)
        per_fold.append(fold)
    return pool_events(pd.concat(events, ignore_index=True)), per_fold


def decision_rule(text: str) -> FixedRule:
    """`P,HOLD` of `--rule`: P(open) > P for HOLD consecutive decisions."""
    try:
        p, hold = text.split(",")
        return FixedRule(threshold=float(p), hold_decisions=int(hold))
    except ValidationError:
        raise argparse.ArgumentTypeError(f"{text!r}: P in (0, 1), HOLD at least 1") from None
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected P,HOLD, e.g. 0.5,1") from None


def arg_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--real", type=Path, required=True)
    ap.add_argument("--sim", type=Path, required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--config", type=Path, action="append", default=[])
    ap.add_argument(
        "--section",
        default=None,
        help="section of the configs to read (default: train, or the whole file)",
    )
    ap.add_argument("--folds", type=int, default=5, help="0: sim-only part alone")
    ap.add_argument("--only-folds", type=int, nargs="*", default=None)
    ap.add_argument("--no-sim-only", action="store_true")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--early-tol", type=int, default=250)
    ap.add_argument(
        "--rule",
        action="append",
        default=[],
        type=decision_rule,
        metavar="P,HOLD",
        help="sim only: also score each detector at P(open) > P for HOLD decisions",
    )
    return ap


def main() -> None:
    args = arg_parser().parse_args()
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")
    cfgs = [load_train_config(p, args.section) for p in args.config or [Path("configs/cpu.yaml")]]
    real, sim = read_store(args.real), read_store(args.sim)
    args.out.mkdir(parents=True, exist_ok=True)
    result: dict = {"args": {k: str(v) for k, v in vars(args).items()}}
    md = []
    if not args.no_sim_only:
        pooled, info = sim_only(real, sim, cfgs, args.seed, args.early_tol, tuple(args.rule))
        result["sim_only"] = {"pooled": pooled, **info}
        md += [
            "Trained on simulated episodes only, scored on the real recordings:",
            "",
            markdown_table(pooled),
            "",
        ]
        log.info("sim only\n%s", markdown_table(pooled))
    if args.folds > 0:
        pooled, folds = cross_validation(
            real, sim, cfgs, args.folds, args.only_folds, args.seed, args.early_tol
        )
        result["cross_validation"] = {"pooled": pooled, "folds": folds}
        md += [
            f"Real-data {args.folds}-fold cross-validation, without and with the "
            "simulated episodes in the training folds:",
            "",
            markdown_table(pooled),
            "",
        ]
        log.info("cross-validation\n%s", markdown_table(pooled))
    (args.out / "sim2real.json").write_text(json.dumps(result, indent=2, default=float))
    (args.out / "sim2real.md").write_text("\n".join(md))
    np.set_printoptions()


if __name__ == "__main__":
    main()
