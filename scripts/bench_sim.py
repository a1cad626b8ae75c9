"""Simulator benchmark: generator steps/s against bare `mj_step`, and a 300-episode run.

1. Per episode, the generator (`run_episode` + the sensor model: person, impacts,
   gripper, recording) against bare `mujoco.mj_step` for as many steps on the same
   model from the same state, interleaved episode by episode so that other work on the
   CPU slows both alike. Overhead = generator time / bare time - 1.
2. `generate_store` of `--episodes` episodes (default 300) with `--workers` processes
   (default 2): wall time, simulated seconds, real-time factor.

    .venv/bin/python scripts/bench_sim.py [--config configs/sim.yaml] [--skip-store]
"""

from __future__ import annotations

import argparse
import logging
import time
from pathlib import Path

import mujoco

from sim_generator.config import load_sim_config
from sim_generator.generate import generate_store, run_episode
from sim_generator.scenario import sample_scenario
from sim_generator.world import HandoverWorld

log = logging.getLogger("bench_sim")


def step_overhead(cfg_path: Path | None, n: int, seed: int) -> None:
    cfg = load_sim_config(cfg_path)
    gen_s = bare_s = 0.0
    steps = 0
    for i in range(n):
        sc = sample_scenario(cfg, seed, i)
        t0 = time.perf_counter()
        run = run_episode(cfg, sc)
        run.world.sensor.apply(run.wrench)
        t1 = time.perf_counter()
        k = len(run.wrench) - 1
        # Bare: the same model, from the same start (object in the closed gripper).
        bare = HandoverWorld(cfg, sc)
        m, d = bare.model, bare.data
        nsub = cfg.physics.substeps
        t2 = time.perf_counter()
        for _ in range(k):
            mujoco.mj_step(m, d, nsub)
        t3 = time.perf_counter()
        gen_s += t1 - t0
        bare_s += t3 - t2
        steps += k
    log.info(
        "%d episodes, %d control steps (%d physics steps each): generator %.0f steps/s "
        "(%.1f µs/step), bare mj_step %.0f steps/s (%.1f µs/step): overhead %.1f%%",
        n,
        steps,
        cfg.physics.substeps,
        steps / gen_s,
        1e6 * gen_s / steps,
        steps / bare_s,
        1e6 * bare_s / steps,
        100 * (gen_s / bare_s - 1),
    )


def store_run(cfg_path: Path | None, n: int, seed: int, workers: int) -> None:
    cfg = load_sim_config(cfg_path)
    t0 = time.perf_counter()
    store = generate_store(cfg, n, seed, workers=workers, progress=True)
    wall = time.perf_counter() - t0
    sim_s = len(store.samples) / cfg.physics.control_rate_hz
    dur = store.episodes["n_samples"].to_numpy() / cfg.physics.control_rate_hz
    log.info(
        "%d episodes (mean %.1f s, %.1f-%.1f s; %.0f simulated s) with %d workers in "
        "%.1f s wall: %.1fx real time",
        n,
        dur.mean(),
        dur.min(),
        dur.max(),
        sim_s,
        workers,
        wall,
        sim_s / wall,
    )


def arg_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--config", type=Path, default=None)
    p.add_argument("--overhead-episodes", type=int, default=20)
    p.add_argument("--episodes", type=int, default=300)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--skip-store", action="store_true")
    return p


def main() -> None:
    args = arg_parser().parse_args()
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    log.info(
        "load average at start: %s", " ".join(f"{x:.2f}" for x in __import__("os").getloadavg())
    )
    step_overhead(args.config, args.overhead_episodes, args.seed)
    if not args.skip_store:
        store_run(args.config, args.episodes, args.seed, args.workers)


if __name__ == "__main__":
    main()
