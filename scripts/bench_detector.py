"""Cost per reading of `Detector.push` (p50/p99, µs) for the detectors on CPU.

    .venv/bin/python scripts/bench_detector.py --detector runs/cpu --detector runs/paper \
        --detector fz-threshold --readings 20000 --threads 1

Streams real readings (a store's first handover, repeated) or, without --data, a
synthetic load curve through `push`, timing every call with perf_counter_ns. Reports
per reading (what the 500 Hz loop pays each tick: p50, p99, max) and per decision
(the readings that run the model). Back to back by default; with --pace-hz 500 the
readings come at their rate and the thread sleeps in between, as in a node, so each
reading starts on a core that has idled (colder caches: slower on most machines). An
untrained LSTM of a config's shape can be timed with --config (weights do not change
the cost).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import numpy as np
import torch

from handover_ml.detector import Detector


def untrained(config: Path) -> Detector:
    from handover_ml.artifact import ArtifactSpec
    from handover_ml.train import load_train_config

    cfg = load_train_config(config)
    model = cfg.lstm.build(cfg.window.sequence_length)
    spec = ArtifactSpec(
        detector="lstm",
        name=f"{cfg.name} (untrained)",
        lstm=cfg.lstm,
        window=cfg.window,
        decision_period=cfg.decision_period,
        baseline_readings=cfg.baseline_readings,
        threshold=2.0,
    )
    return Detector(spec, {k: v.numpy() for k, v in model.state_dict().items()})


def readings(data: Path | None, n: int) -> np.ndarray:
    if data is not None:
        from handover_ml.store import read_store

        store = read_store(data)
        i = int(np.flatnonzero(store.episodes["kind"].to_numpy() == "handover")[0])
        w = store.episode(i).wrench
    else:
        t = np.arange(5000) / 500.0
        w = np.zeros((5000, 6), dtype=np.float32)
        w[:, 2] = -3.0 + np.clip(t - 8.0, 0, None) * 5.0
        w += np.random.default_rng(0).normal(0, 0.2, w.shape).astype(np.float32)
    return np.resize(w, (n, 6)).astype(np.float32)


def bench(det: Detector, w: np.ndarray, pace_hz: float | None = None) -> dict:
    det.threshold = np.inf  # never open: every reading keeps streaming
    det.reset()
    t = np.empty(len(w), dtype=np.int64)
    c = np.empty(len(w), dtype=np.int64)
    rows = list(w)  # numpy rows, as a node would hand them over
    period_ns = int(1e9 / pace_hz) if pace_hz else 0
    due = time.perf_counter_ns()
    for i, r in enumerate(rows):
        if period_ns:  # sleep until the reading is due, as a node waits for the next one
            due += period_ns
            time.sleep(max(due - time.perf_counter_ns(), 0) / 1e9)
        c0, t0 = time.thread_time_ns(), time.perf_counter_ns()
        det.push(r)
        t[i] = time.perf_counter_ns() - t0
        c[i] = time.thread_time_ns() - c0
    dec_idx = det.decision_readings(len(w))
    dec_idx = dec_idx[dec_idx >= det.min_readings]

    def us(a: np.ndarray, q: float) -> float:
        return float(np.percentile(a, q)) / 1000.0

    def stats(a: np.ndarray) -> dict:
        warm = a[det.min_readings :]
        d = a[dec_idx]
        return {
            "per_reading_us": {
                "p50": us(warm, 50),
                "p99": us(warm, 99),
                "mean": float(warm.mean()) / 1000.0,
            },
            "per_decision_us": {"p50": us(d, 50), "p99": us(d, 99)},
        }

    # Wall time includes the scheduler: on a loaded machine its p99 measures the load.
    # Thread CPU time is the detector's own cost (its resolution is the kernel's clock).
    return {
        "detector": det.name,
        "decision_period": det.decision_period,
        "wall": stats(t),
        "thread_cpu": stats(c),
        "readings": len(w) - det.min_readings,
    }


def arg_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--detector", action="append", default=[], help="artifact or built-in")
    ap.add_argument(
        "--config",
        type=Path,
        action="append",
        default=[],
        help="time an untrained LSTM of this config's shape",
    )
    ap.add_argument("--data", type=Path, default=None, help="store to take readings from")
    ap.add_argument("--readings", type=int, default=20000)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument(
        "--pace-hz",
        type=float,
        default=None,
        help="push at this rate, sleeping between readings (default: back to back)",
    )
    ap.add_argument("--out", type=Path, default=None, help="write the results as JSON")
    return ap


def main() -> None:
    args = arg_parser().parse_args()
    torch.set_num_threads(args.threads)
    w = readings(args.data, args.readings)
    dets = [Detector.load(d) for d in args.detector] + [untrained(c) for c in args.config]
    results = []
    for det in dets:
        n = (
            args.readings
            if det.spec.lstm is None or det.spec.lstm.pool > 1
            else min(args.readings, det.min_readings + 200)
        )
        r = bench(det, w[:n], args.pace_hz)
        results.append(r)
        for clock in ("wall", "thread_cpu"):
            pr, pd_ = r[clock]["per_reading_us"], r[clock]["per_decision_us"]
            print(
                f"{r['detector']:24s} {clock:10s} period {r['decision_period']:3d} | per "
                f"reading p50 {pr['p50']:9.1f} p99 {pr['p99']:9.1f} mean {pr['mean']:9.1f} µs"
                f" | per decision p50 {pd_['p50']:9.1f} p99 {pd_['p99']:9.1f} µs"
            )
    meta = {
        "cpu": platform.processor() or platform.machine(),
        "threads": args.threads,
        "pace_hz": args.pace_hz,
        "torch": torch.__version__,
        "load_average_1_5_15_min": list(os.getloadavg()),
    }
    print(f"load average (1, 5, 15 min): {meta['load_average_1_5_15_min']}")
    if args.out:
        args.out.write_text(json.dumps({"meta": meta, "results": results}, indent=2))


if __name__ == "__main__":
    main()
