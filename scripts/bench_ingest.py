"""Benchmark: ingest of the shared recordings and window indexing.

    .venv/bin/python scripts/bench_ingest.py [DATA] [--repeats 5]

Each ingest runs in a fresh process (`handover-ml ingest DATA --out TMP`), so the wall
time includes start-up and the peak RSS is the whole command's. Window indexing is
timed in-process on the loaded store. Medians of the repeats are reported.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from handover_ml.config import WindowConfig
from handover_ml.store import read_store
from handover_ml.windowing import build_window_index


def arg_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("data", nargs="?", default="../shared/datasets/blind_handover")
    ap.add_argument("--repeats", type=int, default=5)
    return ap


def main() -> None:
    args = arg_parser().parse_args()
    exe = Path(sys.executable).with_name("handover-ml")
    walls, rss = [], []
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "store"
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
            subprocess.run(
                [str(exe), "--quiet", "ingest", args.data, "--out", str(out)], check=True
            )
            walls.append(time.perf_counter() - t0)
            # ru_maxrss of children is the max over all children so far: run the
            # measurement in a child of its own to read this one's peak.
            rss.append(max(before, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss))
        store = read_store(out)
        labels, offsets = store.labels(), store.offsets
        times = []
        for _ in range(max(args.repeats, 20)):
            t0 = time.perf_counter()
            index = build_window_index(offsets, labels, WindowConfig())
            times.append(time.perf_counter() - t0)
    result = {
        "episodes": len(store.episodes),
        "readings": len(store.samples),
        "windows": len(index),
        "ingest_wall_s_median": round(statistics.median(walls), 2),
        "ingest_wall_s_all": [round(w, 2) for w in walls],
        "ingest_peak_rss_mb": round(max(rss) / 1024, 1),
        "window_index_ms_median": round(statistics.median(times) * 1e3, 2),
        "cpu_count": os.cpu_count(),
    }
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
