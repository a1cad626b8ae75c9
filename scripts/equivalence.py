"""Before/after check for a restructuring: the closed-loop outputs of a tree, digested.

    python scripts/equivalence.py --detector models/lstm --out runs/eq_before
    ... change the code ...
    python scripts/equivalence.py --detector models/lstm --out runs/eq_after \
        --compare runs/eq_before/digest.json

Runs, on fixed seeds:
- `handover-ml replay` without faults (4 episodes, impacts) and with `--faults all`
  (15 episodes, one of each kind, 2 workers);
- `handover-ml sim-cell --lockstep` against `handover-ml control` on the velocity
  interface (3 episodes, impacts), each in its own process on a DDS domain of its own;
then writes `digest.json`: every output file's SHA-256 (MCAP logs and plots as they are;
`episodes.csv` and `summary.json` with their timing fields left out: wall and CPU time,
step and latency percentiles, real-time factors, the commands a node sent, the DDS
domain). With `--compare` it exits 1 and names the files that differ.
"""

from __future__ import annotations

import argparse
import hashlib
import importlib.util
import json
import logging
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pandas as pd

log = logging.getLogger("equivalence")
# The command line of the tree under test (`handover_ml.cli` before it was a package).
CLI = [
    sys.executable,
    "-m",
    "handover_cli" if importlib.util.find_spec("handover_cli") else "handover_ml.cli",
]
# Fields that measure the machine, not the run: times, and the commands a node sent
# (beside each tick's answer, its timer's zero when a joint state comes late); the DDS
# domain the run chose.
TIMING = ("wall", "cpu", "_us", "realtime", "throughput", "latency", "overrun")
MACHINE = ("commands", "commands_per_tick", "domain_id")


def _timing(name: str) -> bool:
    return name in MACHINE or any(t in name for t in TIMING)


def _strip(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _strip(v) for k, v in obj.items() if not _timing(k)}
    if isinstance(obj, list):
        return [_strip(v) for v in obj]
    return obj


def digest_file(path: Path) -> str:
    """SHA-256 of a run's file, timing fields left out of CSV and JSON."""
    if path.suffix == ".csv":
        df = pd.read_csv(path)
        data = df[[c for c in df.columns if not _timing(c)]].to_csv(index=False).encode()
    elif path.suffix == ".json":
        data = json.dumps(_strip(json.loads(path.read_text())), sort_keys=True).encode()
    else:
        data = path.read_bytes()
    return hashlib.sha256(data).hexdigest()


def digest_dir(root: Path) -> dict[str, str]:
    return {
        str(p.relative_to(root)): digest_file(p)
        for p in sorted(root.rglob("*"))
        if p.is_file() and p.name != "digest.json" and not p.name.endswith(".log")
    }


def _replays(detector: str, out: Path) -> None:
    base = [*CLI, "replay", "--detector", detector, "--impacts"]
    subprocess.run(
        [*base, "--episodes", "4", "--seed", "5", "--out", str(out / "replay")], check=True
    )
    subprocess.run(
        [*base, "--episodes", "15", "--seed", "7", "--faults", "all", "--workers", "2"]
        + ["--out", str(out / "faults")],
        check=True,
    )


def _lockstep(detector: str, out: Path, domain: int) -> None:
    dom = ["--domain-id", str(domain)]
    err = (out / "control.log").open("w")
    node = subprocess.Popen([*CLI, "control", "--detector", detector, *dom], stderr=err)
    deadline = time.monotonic() + 120
    while "controlling" not in (out / "control.log").read_text():
        if node.poll() is not None or time.monotonic() > deadline:
            raise SystemExit("control did not start: see " + str(out / "control.log"))
        time.sleep(0.05)
    try:
        cmd = [*CLI, "sim-cell", *dom, "--lockstep", "--episodes", "3", "--seed", "9"]
        subprocess.run([*cmd, "--impacts", "--out", str(out / "cell")], check=True)
    finally:
        node.send_signal(signal.SIGINT)
        node.wait(timeout=30)


def arg_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--detector", required=True)
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--compare", type=Path, help="a digest.json to compare with")
    ap.add_argument("--domain-id", type=int, default=230, help="0-232")
    return ap


def main() -> None:
    args = arg_parser().parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    args.out.mkdir(parents=True, exist_ok=True)
    _replays(args.detector, args.out)
    _lockstep(args.detector, args.out, args.domain_id)
    digest = digest_dir(args.out)
    (args.out / "digest.json").write_text(json.dumps(digest, indent=1, sort_keys=True))
    log.info("%d files digested into %s", len(digest), args.out / "digest.json")
    if args.compare is None:
        return
    ref = json.loads(args.compare.read_text())
    differ = sorted(k for k in ref.keys() | digest.keys() if ref.get(k) != digest.get(k))
    for k in differ:
        log.error("differs: %s", k)
    log.info("%d of %d files identical", len(digest) - len(differ), len(ref.keys() | digest.keys()))
    sys.exit(1 if differ else 0)


if __name__ == "__main__":
    main()
