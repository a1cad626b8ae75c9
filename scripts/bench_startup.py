"""How long `replay` and `control` take to start, with the compiled kernels' cache cold and
warm, beside another tree of the project (the figures of docs/notes/tick-cost.md).

- replay: the wall time of `handover-ml replay --episodes 1` (one closed-loop episode,
  no MCAP, no plots), from the process's start to its end;
- control: from the process's start to the node's endpoints being open (`on_ready`),
  the detector loaded and the controller built.

Cold: numba's cache in an empty folder (`NUMBA_CACHE_DIR`), so every kernel compiles;
warm: a folder the first run filled. `--baseline PATH` runs the same in the tree at
PATH (`PYTHONPATH`), interleaved with this one. Medians of `--runs`.

    .venv/bin/python scripts/bench_startup.py --detector models/lstm --runs 3 \\
        [--baseline ../before]
"""

from __future__ import annotations

import argparse
import logging
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

log = logging.getLogger("bench_startup")

CONTROL_READY = """
import sys, threading, time
t0 = float(sys.argv[1])
from handover_live.config_control import ControlConfig
from handover_live.control import control
from handover_ml.detector import Detector
from controller.config import ControllerConfig
stop = threading.Event()
ready = []
def on_ready():
    ready.append(time.time() - t0)
    stop.set()
control(Detector.load(sys.argv[2]), ControllerConfig(),
        ControlConfig(domain_id=int(sys.argv[3])), stop=stop, on_ready=on_ready)
print(f"{ready[0]:.3f}")
"""


def _env(tree: Path, cache: Path) -> dict[str, str]:
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache), PYTHONPATH=str(tree))
    return env


def replay_s(tree: Path, cache: Path, detector: str, out: Path) -> float:
    cmd = [sys.executable, "-m", "handover_cli", "replay", "--detector", detector]
    cmd += ["--episodes", "1", "--workers", "1", "--out", str(out)]
    t0 = time.time()
    subprocess.run(cmd, cwd=tree, env=_env(tree, cache), check=True, capture_output=True)
    return time.time() - t0


def control_s(tree: Path, cache: Path, detector: str, domain_id: int) -> float:
    t0 = time.time()
    cmd = [sys.executable, "-c", CONTROL_READY, repr(t0), detector, str(domain_id)]
    done = subprocess.run(
        cmd, cwd=tree, env=_env(tree, cache), check=True, capture_output=True, text=True
    )
    return float(done.stdout.strip().splitlines()[-1])


def arg_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--detector", default="models/lstm")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--baseline", default=None, help="another tree of the project")
    ap.add_argument("--domain-id", type=int, default=77)
    return ap


def main() -> None:
    args = arg_parser().parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    detector = str(Path(args.detector).resolve())
    trees = {"this tree": Path.cwd()}
    if args.baseline:
        trees["baseline"] = Path(args.baseline).resolve()
    figures: dict[tuple[str, str, str], list[float]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        warm = {name: root / f"warm-{i}" for i, name in enumerate(trees)}
        for name, tree in trees.items():  # fill the warm caches
            replay_s(tree, warm[name], detector, root / "out")
        for r in range(args.runs):
            for name, tree in trees.items():
                for state in ("cold", "warm"):
                    cache = warm[name] if state == "warm" else root / f"cold-{name}-{r}"
                    figures.setdefault((name, state, "replay"), []).append(
                        replay_s(tree, cache, detector, root / "out")
                    )
                    cache = warm[name] if state == "warm" else root / f"cold2-{name}-{r}"
                    figures.setdefault((name, state, "control"), []).append(
                        control_s(tree, cache, detector, args.domain_id)
                    )
            log.info("run %d/%d done", r + 1, args.runs)
    lines = [
        "| tree | cache | replay, 1 episode (s) | control, to ready (s) |",
        "|---|---|---|---|",
    ]
    for name in trees:
        for state in ("cold", "warm"):
            rp = float(np.median(figures[name, state, "replay"]))
            ct = float(np.median(figures[name, state, "control"]))
            lines.append(f"| {name} | {state} | {rp:.1f} | {ct:.1f} |")
    sys.stdout.write("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
