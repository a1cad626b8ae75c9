"""End-to-end latency and lost readings of `handover-ml serve` over loopback DDS.

    .venv/bin/python scripts/bench_serve.py --detector models/lstm \
        --data data/processed/real --seconds 60 --out runs/bench-serve.json

Starts `handover-ml serve` in its own process, then publishes handovers of the store at
500 Hz for about `--seconds` (a start message, the readings, a pause after each) and
subscribes to the release and score topics. Measured, in this process's monotonic
clock: from the publication of the reading a decision is taken on to the receipt of
its score (every decision), and to the receipt of the release (every handover that
releases); readings lost = published minus those `serve` counted.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader

from handover_live.dds import Transport, close, matched
from handover_live.msgs import Bool, Empty, Float64, WrenchStamped, wrench_stamped
from handover_ml.detector import Detector
from handover_ml.store import Episode, read_store

log = logging.getLogger("bench_serve")


def percentiles(x: list[float]) -> dict[str, float]:
    a = np.asarray(x, dtype=float)
    if not len(a):
        return {"n": 0}
    return {
        "n": len(a),
        "p50": float(np.percentile(a, 50)),
        "p99": float(np.percentile(a, 99)),
        "max": float(a.max()),
    }


def arg_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--detector", required=True)
    ap.add_argument("--data", type=Path, required=True, help="episode store to publish")
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--qos", default="reliable", choices=["reliable", "sensor-data"])
    ap.add_argument("--domain-id", type=int, default=150 + os.getpid() % 50)
    ap.add_argument("--gap-s", type=float, default=0.2)
    ap.add_argument("--out", type=Path, default=None)
    return ap


def wait_for_serve(
    serve: subprocess.Popen, writers: list[DataWriter], readers: list[DataReader]
) -> None:
    """Until `serve` matches every writer and reader (60 s at most)."""
    deadline = time.monotonic() + 60
    while not all(matched(w) for w in writers) or not all(
        r.get_matched_publications() for r in readers
    ):
        if time.monotonic() > deadline or serve.poll() is not None:
            raise SystemExit(f"serve did not come up: {serve.stderr.read()}")
        time.sleep(0.01)


@dataclass
class HandoverRun:
    """One handover published, in this process's perf_counter ns."""

    pub_ns: np.ndarray  # each reading's publication time (0: not published)
    released_ns: int | None  # receipt of the release (None: none)
    score_ns: list[int]  # receipt of each score
    sent: int  # readings published


def publish_handover(
    ep: Episode,
    wrench_w: DataWriter,
    start_w: DataWriter,
    release_r: DataReader,
    score_r: DataReader,
    period_ns: int,
    gap_s: float,
) -> HandoverRun:
    """A start message, then the episode's readings at their rate until the release
    arrives, then `gap_s` of silence, receiving the scores and the release all along."""
    start_w.write(Empty())
    times = np.zeros(ep.n_samples, dtype=np.int64)
    got: list[int] = []
    rel: int | None = None
    sent = 0
    t0 = time.perf_counter_ns() + 50_000_000
    stamp0 = time.time_ns() + 50_000_000
    for i in range(ep.n_samples):
        due = t0 + i * period_ns
        while (now := time.perf_counter_ns()) < due:
            for _ in score_r.take(N=64):
                got.append(now)
            if release_r.take(N=4):
                rel = rel or now
            if due - now > 300_000:
                time.sleep(1e-4)
        times[i] = time.perf_counter_ns()
        wrench_w.write(wrench_stamped(ep.wrench[i], stamp0 + i * period_ns))
        sent += 1
        if rel is not None:
            break
    settle = time.perf_counter_ns() + int(gap_s * 1e9)
    while (now := time.perf_counter_ns()) < settle:
        got += [now for _ in score_r.take(N=64)]
        if release_r.take(N=4):
            rel = rel or now
        time.sleep(1e-4)
    return HandoverRun(times, rel, got, sent)


def latencies(
    det: Detector, runs: list[HandoverRun], releases: list[dict]
) -> tuple[list[float], list[float]]:
    """Release and score latencies (us): from the publication of the reading a decision
    is taken on to the receipt of the release (each handover `serve` released) and of
    the score (every decision)."""
    by_handover = {r["handover"]: r for r in releases}
    release_lat, score_lat = [], []
    for h, run in enumerate(runs, 1):
        times, rel, got = run.pub_ns, run.released_ns, run.score_ns
        dec = det.decision_readings(len(times))
        if h in by_handover and rel is not None:
            release_lat.append((rel - times[by_handover[h]["reading"]]) / 1e3)
        # The j-th score of a handover is the j-th decision's (reliable: none lost).
        n = min(len(got), int(np.sum(times[dec] > 0)))
        score_lat += [(got[j] - times[dec[j]]) / 1e3 for j in range(n)]
    return release_lat, score_lat


def main() -> None:
    args = arg_parser().parse_args()
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")
    store = read_store(args.data)
    kinds = store.episodes["kind"].tolist()
    episodes = [store.episode(i) for i, k in enumerate(kinds) if k == "handover"]
    det = Detector.load(args.detector)
    events = Path(os.environ.get("TMPDIR", "/tmp")) / f"bench-serve-{os.getpid()}.jsonl"
    cmd = [sys.executable, "-m", "handover_cli", "-q", "serve", "--detector", args.detector]
    cmd += ["--domain-id", str(args.domain_id), "--qos", args.qos, "--events-out", str(events)]
    serve = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    transport = Transport(args.domain_id)
    runs: list[HandoverRun] = []
    try:
        wrench_w = transport.writer("/ft_sensor/wrench", WrenchStamped, args.qos)
        start_w = transport.writer("/handover/start", Empty)
        release_r = transport.reader("/gripper/release", Bool)
        score_r = transport.reader("/handover/p_open", Float64, args.qos, depth=1000)
        wait_for_serve(serve, [wrench_w, start_w], [release_r, score_r])
        time.sleep(0.3)
        period_ns = int(1e9 / store.rate_hz)
        t_end = time.monotonic() + args.seconds
        k = 0
        while time.monotonic() < t_end:
            ep = episodes[k % len(episodes)]
            k += 1
            runs.append(
                publish_handover(ep, wrench_w, start_w, release_r, score_r, period_ns, args.gap_s)
            )
        wrench_w.wait_for_acks(2_000_000_000)
    finally:
        close(transport)
        time.sleep(0.5)
        serve.send_signal(2)
        out, err = serve.communicate(timeout=30)
    counted = int(out.split(",")[2].split()[0])
    recs = [json.loads(x) for x in events.read_text().splitlines()]
    events.unlink()
    releases = [r for r in recs if r["event"] == "release"]
    release_lat, score_lat = latencies(det, runs, releases)
    sent = sum(run.sent for run in runs)
    result = {
        "detector": args.detector,
        "qos": args.qos,
        "seconds": args.seconds,
        "handovers": len(runs),
        "releases": len(releases),
        "readings_published": sent,
        "readings_counted_by_serve": counted,
        "readings_lost": sent - counted,
        "release_latency_us": percentiles(release_lat),
        "score_latency_us": percentiles(score_lat),
        "serve_latency_us": percentiles([r["latency_us"] for r in releases]),
        "stale_or_gap_events": sum(r["event"] in ("stale", "stamp_gap", "rate") for r in recs),
    }
    print(json.dumps(result, indent=2))
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
