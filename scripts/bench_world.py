"""Benchmark of the closed-loop world's tick: µs per `HandoverWorld.step`, and its parts.

Drives closed-loop scenarios of the scenario sampler (default: seed 1, episodes 1, 2 and
3, each with impacts) through `HandoverWorld.step` with a fixed command sequence: a
quintic joint motion from the start pose to the handover pose over 0.1-1.6 s, then a
small joint-velocity wobble (`commands`, computed before the episode); the gripper
opens 4 ms after the ideal release and the episode ends 1 s later (the closed loop's
`replay.settle_s`), or at 6 s.

Per tree, in one process: a warm-up pass (the kernels' cache loads), a timed pass (each
`step` call alone on the wall clock) and an instrumented pass that times
`person.place_body`, `sensor.step`, `advance` and `mujoco.mj_step` inside the steps
(their wrappers add ~0.1 µs a call, so the parts come from that pass and the total
from the timed one). `mj_step` is the floor: the physics alone, per tick.

With `--before REV`, that revision of the repository (`git archive`) is benchmarked as
well, the two trees alternating process by process (`--runs` each), so that other work
on the CPU slows both alike; every figure is the median over the runs.

    .venv/bin/python scripts/bench_world.py --before c436d51 [--runs 3] [--out F.json]
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from io import BytesIO
from pathlib import Path
from typing import Any

import numpy as np

log = logging.getLogger("bench_world")
PARTS = ("place_body", "sensor.step", "advance", "mj_step")


def commands(world: Any) -> np.ndarray:
    """The joint-velocity command of each tick of an episode (module docstring)."""
    sc = world.scenario
    dq = np.array(sc.q_handover_rad) - np.array(sc.q_start_rad)
    t = np.arange(round(6.0 / world.dt_s) + 1)[:, None] * world.dt_s
    x = np.clip((t - 0.1) / 1.5, 0.0, 1.0)
    quintic = dq * (30 * x * x * (1 - x) * (1 - x) / 1.5)
    wobble = 0.02 * np.sin(np.arange(6) + 7.0 * t)
    return np.where((t >= 0.1) & (t < 1.6), quintic, wobble)


def drive(world: Any, cmds: np.ndarray, timer: Any = None) -> int:
    """One episode through `world.step` from its reset, commanded `cmds`; `timer(ns)`
    gets each step's wall time. Returns the number of steps."""
    open_at = None
    n = 0
    clock = time.perf_counter_ns
    while world.t_s < 6.0:
        t = world.t_s
        if open_at is None and world.truth.release_ideal_s is not None:
            open_at = world.truth.release_ideal_s + 0.004
        grip_open = open_at is not None and t >= open_at
        a = clock()
        world.step(cmds[n], grip_open)
        if timer is not None:
            timer(clock() - a)
        n += 1
        if open_at is not None and t >= open_at + 1.0:
            break
    return n


def instrument(world: Any, mujoco: Any, acc: dict[str, int]) -> None:
    """Time the parts of `world`'s steps into `acc` (ns, summed); `mujoco.mj_step` for
    the whole process (the worlds' resets are done before)."""
    clock = time.perf_counter_ns

    def wrap(fn: Any, key: str) -> Any:
        def timed(*args: Any, **kw: Any) -> Any:
            a = clock()
            out = fn(*args, **kw)
            acc[key] += clock() - a
            return out

        return timed

    world.person.place_body = wrap(world.person.place_body, "place_body")
    world.sensor.step = wrap(world.sensor.step, "sensor.step")
    world.advance = wrap(world.advance, "advance")
    if not hasattr(mujoco.mj_step, "__wrapped_by_bench__"):
        mujoco.mj_step = wrap(mujoco.mj_step, "mj_step")
        mujoco.mj_step.__wrapped_by_bench__ = True


def worker(seed: int, episodes: list[int]) -> dict[str, Any]:
    """The figures of the tree that `sim_generator` imports from (its own process)."""
    import mujoco

    import sim_generator
    from sim_generator.config import SimConfig
    from sim_generator.scenario import sample_scenario
    from sim_generator.world import HandoverWorld

    cfg = SimConfig()
    worlds = [
        HandoverWorld(cfg, sample_scenario(cfg, seed, i, mode="closed_loop")) for i in episodes
    ]
    cmds = [commands(w) for w in worlds]
    for w, c in zip(worlds, cmds, strict=True):  # warm-up (the constructor reset them)
        drive(w, c)
    step_ns: list[int] = []
    cpu_ns = 0
    for w, c in zip(worlds, cmds, strict=True):
        w.reset()
        cpu0 = time.thread_time_ns()
        drive(w, c, step_ns.append)
        cpu_ns += time.thread_time_ns() - cpu0
    for w in worlds:
        w.reset()
    acc = dict.fromkeys(PARTS, 0)
    for w in worlds:
        instrument(w, mujoco, acc)
    ticks = sum(drive(w, c) for w, c in zip(worlds, cmds, strict=True))
    us = {k: v / ticks / 1e3 for k, v in acc.items()}
    return {
        "tree": str(Path(sim_generator.__file__).parents[1]),
        "ticks": len(step_ns),
        "step_us": sum(step_ns) / len(step_ns) / 1e3,
        "step_p50_us": statistics.median(step_ns) / 1e3,
        # The timed pass's own CPU time a step (the loop's bookkeeping with it).
        "step_cpu_us": cpu_ns / len(step_ns) / 1e3,
        "place_body_us": us["place_body"],
        "sensor_step_us": us["sensor.step"],
        "advance_minus_mj_step_us": us["advance"] - us["mj_step"],
        "mj_step_us": us["mj_step"],
        "load_average": os.getloadavg()[0],
    }


def export(rev: str, root: Path, into: Path) -> Path:
    """The tree of git revision `rev` of the repository at `root`, written under `into`."""
    tar = subprocess.run(
        ["git", "-C", str(root), "archive", rev], check=True, capture_output=True
    ).stdout
    with tarfile.open(fileobj=BytesIO(tar)) as t:
        t.extractall(into, filter="data")
    return into


def run_tree(tree: Path, seed: int, episodes: list[int]) -> dict[str, Any]:
    """`worker` in a fresh process importing from `tree`."""
    env = {**os.environ, "PYTHONPATH": str(tree)}
    args = [sys.executable, __file__, "--worker", "--seed", str(seed)]
    args += ["--episodes", ",".join(map(str, episodes))]
    out = subprocess.run(args, env=env, cwd=tree, check=True, capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def medians(runs: list[dict[str, Any]]) -> dict[str, Any]:
    keys = [k for k, v in runs[0].items() if isinstance(v, float)]
    return {"ticks": runs[0]["ticks"], **{k: statistics.median(r[k] for r in runs) for k in keys}}


def arg_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--before", default=None, help="a git revision to compare with")
    p.add_argument("--runs", type=int, default=3)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--episodes", default="1,2,3")
    p.add_argument("--out", type=Path, default=None)
    p.add_argument(
        "--worker", action="store_true", help="time one tree in this process (the runs' child)"
    )
    return p


def main() -> None:
    args = arg_parser().parse_args()
    episodes = [int(x) for x in args.episodes.split(",")]
    if args.worker:
        sys.stdout.write(json.dumps(worker(args.seed, episodes)) + "\n")
        return
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    root = Path(__file__).resolve().parents[1]
    with tempfile.TemporaryDirectory() as tmp:
        trees = {"after": root}
        if args.before is not None:
            trees = {"before": export(args.before, root, Path(tmp)), **trees}
        runs: dict[str, list[dict[str, Any]]] = {k: [] for k in trees}
        for r in range(args.runs):
            for name, tree in trees.items():
                runs[name].append(run_tree(tree, args.seed, episodes))
                log.info("run %d %s: %.1f µs/step", r + 1, name, runs[name][-1]["step_us"])
    result = {name: medians(rs) for name, rs in runs.items()}
    for name, m in result.items():
        log.info(
            "%s (%d ticks, medians of %d): step %.1f µs (p50 %.1f, CPU %.1f): place_body "
            "%.1f, sensor.step %.1f, advance - mj_step %.1f, mj_step %.1f (the floor); "
            "load %.2f",
            name,
            m["ticks"],
            args.runs,
            m["step_us"],
            m["step_p50_us"],
            m["step_cpu_us"],
            m["place_body_us"],
            m["sensor_step_us"],
            m["advance_minus_mj_step_us"],
            m["mj_step_us"],
            m["load_average"],
        )
    if args.out is not None:
        args.out.write_text(json.dumps({"runs": runs, "medians": result}, indent=1) + "\n")


if __name__ == "__main__":
    main()
