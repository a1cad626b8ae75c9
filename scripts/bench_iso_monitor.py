"""Benchmark of the closed loop's ISO monitor: the compiled `IsoMonitor.tick` against its
plain-Python reference (`IsoMonitor(..., reference=True)`) on the same recorded ticks.

1. Records `WorldState.of(world.data)` and the held flag at every tick of `--episodes`
   closed-loop episodes (`replay --impacts --seed SEED`, the force threshold, the
   default controller), as the loop hands them to the monitor.
2. Times `tick` over all those ticks, a fresh monitor per episode, both paths in the
   same run, interleaved (the order swapped every run), `--runs` times: p50/p99/mean of
   the per-tick time per run, wall clock and the thread's CPU time (the tick's own cost
   without the time slices of other processes), the medians over the runs, the ratios;
   and checks that the two paths gave the same figures at every tick.
3. The pairs per tick that survive the pruning (MuJoCo's distance query measures each)
   and those the compiled brackets left to the exact test.
4. The kernels' compilation: a fresh process constructing a monitor with an empty numba
   cache (cold: compiled) and again on that cache (warm: loaded), and its first tick.

    .venv/bin/python scripts/bench_iso_monitor.py [--episodes 2] [--seed 0] [--runs 3]
        [--out F.json]
"""

from __future__ import annotations

import argparse
import gc
import json
import logging
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from handover_closed_loop.iso_monitor import IsoMonitor, MonitorTick, WorldState

log = logging.getLogger("bench_iso_monitor")


@dataclass
class Episode:
    monitor: IsoMonitor  # the episode's own (for its model and monitor model)
    states: list[tuple[WorldState, bool]]


class _Recorder:
    def __init__(self, monitor: IsoMonitor) -> None:
        self.monitor = monitor
        self.states: list[tuple[WorldState, bool]] = []

    def tick(self, world_data: Any, held: bool) -> MonitorTick:
        self.states.append((WorldState.of(world_data), held))
        return self.monitor.tick(world_data, held)


def record(n_episodes: int, seed: int) -> list[Episode]:
    """The monitor's inputs at every tick of `n_episodes` closed-loop episodes."""
    from controller.config import ControllerConfig
    from handover_closed_loop.config import ReplayConfig
    from handover_closed_loop.episode import replay_sim_config, start_episode
    from handover_closed_loop.faults import FaultConfig
    from handover_closed_loop.loop import ControllerSource, run_ticks
    from handover_ml.detector import Detector
    from sim_generator.config import SimConfig

    sim = replay_sim_config(SimConfig(), impacts=True)
    det = Detector.load("force-threshold")
    replay = ReplayConfig(plot_episodes=0, mcap=False)
    out = []
    for index in range(n_episodes):
        ep = start_episode(
            ControllerConfig(), sim, det, seed, index, None, FaultConfig(), False, replay.monitor
        )
        rec = _Recorder(ep.tally.monitor)
        ep.tally.monitor = rec
        run_ticks(ep, ControllerSource(ep), replay, FaultConfig())
        out.append(Episode(rec.monitor, rec.states))
    return out


def _run(episodes: list[Episode], reference: bool) -> tuple[dict, list[Any], np.ndarray]:
    """Per-tick wall and thread CPU times (us), figures, and pairs measured and left
    undecided, of one path over the episodes."""
    wall, cpu, figures, pairs = [], [], [], []
    for ep in episodes:
        m = ep.monitor
        mon = IsoMonitor(m.model, m.mm, m.dt_s, reference=reference)
        for state, held in ep.states:
            c0 = time.thread_time_ns()
            t0 = time.perf_counter_ns()
            mt = mon.tick(state, held)
            wall.append((time.perf_counter_ns() - t0) * 1e-3)
            cpu.append((time.thread_time_ns() - c0) * 1e-3)
            figures.append((mt.excess_m_s, mt.speed_m_s, mt.limit_m_s, mt.separation_m, mt.pair))
            pairs.append((mon.pairs_measured, mon.pairs_undecided))
    return {"wall": wall, "cpu": cpu}, figures, np.array(pairs)


def _stats(times: dict[str, list[float]]) -> dict[str, float]:
    out = {}
    for clock, x in times.items():
        a = np.asarray(x)
        out[f"{clock}_p50_us"] = float(np.percentile(a, 50))
        out[f"{clock}_p99_us"] = float(np.percentile(a, 99))
        out[f"{clock}_mean_us"] = float(a.mean())
    return out


def bench_ticks(episodes: list[Episode], runs: int) -> dict[str, Any]:
    """Both paths over the same ticks, interleaved; medians over the runs."""
    per_run: dict[str, list[dict[str, float]]] = {"reference": [], "compiled": []}
    figures: dict[str, list[Any]] = {}
    pairs = np.zeros((0, 2))
    for r in range(runs):
        order = ("reference", "compiled") if r % 2 == 0 else ("compiled", "reference")
        for path in order:
            times, figs, counts = _run(episodes, reference=path == "reference")
            per_run[path].append(_stats(times))
            figures[path] = figs
            if path == "compiled":
                pairs = counts
    same = [
        repr(a) == repr(b) for a, b in zip(figures["reference"], figures["compiled"], strict=True)
    ]
    median = {
        path: {k: float(np.median([s[k] for s in stats])) for k in stats[0]}
        for path, stats in per_run.items()
    }
    measured = pairs[:, 0]
    return {
        "ticks": len(same),
        "ticks_equal": int(sum(same)),
        "median": median,
        "speedup": {k: median["reference"][k] / median["compiled"][k] for k in median["compiled"]},
        "runs": per_run,
        "pairs_measured_per_tick": {
            "mean": float(measured.mean()),
            "p50": float(np.percentile(measured, 50)),
            "p99": float(np.percentile(measured, 99)),
            "max": int(measured.max()),
            "share_of_ticks_with_none": float((measured == 0).mean()),
        },
        "pairs_undecided": int(pairs[:, 1].sum()),
    }


# A small cell for the compilation figures: the kernels' types do not depend on it.
_CELL = """<mujoco><worldbody>
  <body name="link1"><joint type="hinge"/><geom type="capsule" size="0.05 0.2"/></body>
  <body name="person_hand" mocap="true"><geom name="person_hand" type="box"
    size="0.04 0.02 0.1"/></body>
  <body name="person_forearm" mocap="true"><geom name="person_forearm" type="sphere"
    size="0.04"/></body>
  <body name="person_upper_arm" mocap="true"><geom name="person_upper_arm"
    type="sphere" size="0.05"/></body>
  <body name="person_head" mocap="true"><geom name="person_head" type="sphere"
    size="0.11"/></body>
  <body name="person_torso" mocap="true"><geom name="person_torso" type="sphere"
    size="0.15"/></body>
</worldbody></mujoco>"""
_CONSTRUCT = f"""
import json, time
t0 = time.perf_counter()
import mujoco
from handover_closed_loop.iso_monitor import IsoMonitor, MonitorModel
t1 = time.perf_counter()
m = mujoco.MjModel.from_xml_string('''{_CELL}''')
d = mujoco.MjData(m)
mm = MonitorModel(0.1, 3.0, 0.0, "quasi_static", 20.0, 20.0, {{}})
t2 = time.perf_counter()
mon = IsoMonitor(m, mm, 0.002)
t3 = time.perf_counter()
mon.tick(d, False)
t4 = time.perf_counter()
print(json.dumps({{"import_s": t1 - t0, "construct_s": t3 - t2, "first_tick_us": (t4 - t3) * 1e6}}))
"""


def bench_compile() -> dict[str, Any]:
    """A fresh process constructing a monitor: with an empty numba cache, then on it."""
    out = {}
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        for label in ("cold", "warm"):
            run = subprocess.run(
                [sys.executable, "-c", _CONSTRUCT], env=env, capture_output=True, text=True
            )
            run.check_returncode()
            out[label] = json.loads(run.stdout.strip().splitlines()[-1])
    return out


def arg_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--out", default=None, help="write the figures to this JSON file")
    return ap


def main() -> None:
    args = arg_parser().parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    load_before = os.getloadavg()
    episodes = record(args.episodes, args.seed)
    gc.collect()
    gc.freeze()  # as `handover-ml replay` does after loading (handover_closed_loop.runner)
    result = {
        "load_before": load_before,
        "episodes": args.episodes,
        "seed": args.seed,
        "tick": bench_ticks(episodes, args.runs),
        "compile": bench_compile(),
        "load_after": os.getloadavg(),
    }
    text = json.dumps(result, indent=2)
    if args.out:
        with open(args.out, "w") as f:
            f.write(text + "\n")
    log.info("%s", text)


if __name__ == "__main__":
    main()
