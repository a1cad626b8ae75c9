"""What the host takes from a 2 ms loop: the floor under any real-time figure on it.

    python scripts/bench_host.py --seconds 20 --runs 3
    python scripts/bench_host.py --seconds 20 --runs 3 --processes 2

Each process does nothing but read the monotonic clock for `--seconds`; a gap between two
reads is time the process did not run (the kernel ran something else, or the hypervisor
took the virtual CPU: steal, proc(5)). Printed per run: the gaps longer than 0.5, 1 and 2 ms
per 1000 periods of `--period-ms`, the longest gap, the share of the time lost, and the
steal share of all CPUs' time from /proc/stat over the run. A node that answers each
joint state within its period cannot answer while it does not run: a gap longer than the
period misses a tick whatever the node computes, so the missed-tick fraction of
`bench_cell.py` on the same host is at least about the gaps over 2 ms per period.
`--processes 2` runs two such loops at once, as the cell and the node occupy both CPUs.
"""

from __future__ import annotations

import argparse
import logging
import multiprocessing as mp
import statistics
import time

from handover_ml.report import cpu_steal_total

log = logging.getLogger("bench_host")
THRESHOLDS_MS = (0.5, 1.0, 2.0)
MIN_GAP_S = 1e-4  # a clock read takes ~0.05 us: anything this long is not the loop's


def gaps_s(seconds: float) -> tuple[list[float], int]:
    """The gaps (s) longer than `MIN_GAP_S` between consecutive clock reads, and the
    number of reads, over `seconds` of reading."""
    clock = time.perf_counter
    last = t0 = clock()
    end = t0 + seconds
    out: list[float] = []
    n = 0
    while last < end:
        now = clock()
        if now - last > MIN_GAP_S:
            out.append(now - last)
        last = now
        n += 1
    return out, n


def _probe(seconds: float, q: mp.Queue) -> None:
    q.put(gaps_s(seconds)[0])


def one_run(seconds: float, period_ms: float, processes: int) -> dict:
    """One run: `processes` loops at once; their gaps counted per period of each."""
    s0 = cpu_steal_total()
    q: mp.Queue = mp.Queue()
    procs = [mp.Process(target=_probe, args=(seconds, q)) for _ in range(processes)]
    for p in procs:
        p.start()
    all_gaps = [q.get() for _ in procs]
    for p in procs:
        p.join()
    s1 = cpu_steal_total()
    periods = processes * seconds / (period_ms / 1e3)
    gaps = [g for per in all_gaps for g in per]
    row = {
        f"gaps_over_{t}ms_per_1000": 1e3 * sum(g > t / 1e3 for g in gaps) / periods
        for t in THRESHOLDS_MS
    }
    row["longest_gap_ms"] = 1e3 * max(gaps, default=0.0)
    row["time_lost_fraction"] = sum(gaps) / (processes * seconds)
    row["steal_fraction"] = (
        (s1[0] - s0[0]) / (s1[1] - s0[1]) if s0 and s1 and s1[1] > s0[1] else float("nan")
    )
    return row


def arg_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--period-ms", type=float, default=2.0)
    ap.add_argument("--processes", type=int, default=1, help="loops at once (2: both CPUs)")
    return ap


def main() -> None:
    args = arg_parser().parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    rows = []
    for k in range(args.runs):
        rows.append(one_run(args.seconds, args.period_ms, args.processes))
        log.info("run %d of %d: %s", k + 1, args.runs, rows[-1])
    keys = list(rows[0])
    print("| run | " + " | ".join(k.replace("_", " ") for k in keys) + " |")
    print("|---" * (len(keys) + 1) + "|")
    for k, r in enumerate(rows, 1):
        print(f"| {k} | " + " | ".join(f"{r[c]:.4g}" for c in keys) + " |")
    med = {c: statistics.median(r[c] for r in rows) for c in keys}
    print("| median | " + " | ".join(f"{med[c]:.4g}" for c in keys) + " |")


if __name__ == "__main__":
    main()
