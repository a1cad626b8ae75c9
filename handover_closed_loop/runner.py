"""Many closed-loop episodes: a run (`run_closed_loop`) and the stage behind
`handover-ml replay` (`replay_closed_loop`: every (controller, detector) run on the
same episodes).

Episode i of a run seeded S is the simulator's closed-loop scenario (S, i)
(`handover_closed_loop.loop.run_episode`), and the detector is reset at every
episode, so the episodes run one after the other in this process (the MCAP files
written by a writer process beside it) or side by side in worker processes
(`replay.workers`) with the same results.

Faults (`handover_closed_loop.faults`, `--faults`): one seeded fault per episode between
the simulated cell and the controller (sensor, ticks, tracking, detector) or in the
person's scenario (`fault_plan`: the same in every run); `episodes.csv` records it, the
summary counts per fault.
"""

from __future__ import annotations

import gc
import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from controller.config import ControllerConfig
from controller.handover import ReleaseDetector
from handover_closed_loop.config import ReplayConfig
from handover_closed_loop.episode import EpisodeResult, Trace, replay_sim_config
from handover_closed_loop.faults import FaultConfig, fault_plan
from handover_closed_loop.loop import run_episode
from handover_closed_loop.results import (
    ReplayRun,
    run_summary,
    write_closed_loop,
    write_comparison,
)
from handover_core.config import parse_config
from handover_core.files import safe_name

log = logging.getLogger(__name__)

Found = list[tuple[EpisodeResult, Trace | None]]


def run_closed_loop(
    ctrl_cfg: ControllerConfig,
    replay_cfg: ReplayConfig,
    sim_cfg: Any,
    detector: ReleaseDetector,
    detector_name: str,
    episodes: int,
    seed: int,
    impacts: bool,
    out_dir: Path | None,
    progress: Callable[[int, EpisodeResult], None] | None = None,
    faults: Sequence[str | None] | None = None,
    fault_cfg: FaultConfig | None = None,
) -> ReplayRun:
    """`episodes` closed-loop handovers; MCAP files go to `out_dir/mcap` when given;
    `faults`: each episode's fault (`handover_closed_loop.faults.fault_plan`)."""
    scfg = replay_sim_config(sim_cfg, impacts)
    mcap_dir = None
    if out_dir is not None and replay_cfg.mcap:
        mcap_dir = out_dir / "mcap"
        mcap_dir.mkdir(parents=True, exist_ok=True)

    def mcap_path(i: int) -> Path | None:
        return mcap_dir / f"episode_{i:03d}.mcap" if mcap_dir is not None else None

    plan = list(faults) if faults is not None else [None] * episodes
    jobs = [
        EpisodeJob(ctrl_cfg, replay_cfg, scfg, seed, i, mcap_path(i), plan[i], fault_cfg)
        for i in range(episodes)
    ]
    t_run = time.perf_counter()
    workers = min(replay_cfg.workers, episodes)
    if workers > 1:
        found = _run_side_by_side(jobs, detector, workers, progress)
    else:
        found = _run_one_loop(jobs, detector, progress)
    run_wall_s = time.perf_counter() - t_run
    results = [res for res, _ in found]
    traces = {r.episode: tr for r, tr in found if tr is not None}
    # The loop's own speed is `realtime_factor` (its episodes' wall time); with workers
    # the run as a whole takes less: simulated time over the run's wall time.
    summary = run_summary(
        results,
        {
            "step_p50_us": float(np.median([r.step_p50_us for r in results])),
            "step_p99_us": float(np.median([r.step_p99_us for r in results])),
        },
        detector=detector_name,
        controller=ctrl_cfg.mode,
        seed=seed,
        impacts=impacts,
        with_faults=faults is not None,
        run_wall_s=run_wall_s,
        configs={"controller": ctrl_cfg, "replay": replay_cfg, "sim": scfg},
    )
    summary["workers"] = workers
    summary["throughput_factor"] = summary["simulated_s"] / run_wall_s
    return ReplayRun(
        f"{ctrl_cfg.mode}-{Path(detector_name).name}",
        detector_name,
        ctrl_cfg.mode,
        results,
        traces,
        summary,
    )


@dataclass(frozen=True)
class EpisodeJob:
    """One episode of a run: everything `run_episode` needs but the detector."""

    ctrl_cfg: ControllerConfig
    replay_cfg: ReplayConfig
    sim_cfg: Any
    seed: int
    index: int
    mcap_path: Path | None
    fault: str | None = None
    fault_cfg: FaultConfig | None = None

    def run(
        self, detector: ReleaseDetector, mcap_pool: Any = None
    ) -> tuple[EpisodeResult, Trace | None]:
        return run_episode(
            self.ctrl_cfg,
            self.replay_cfg,
            self.sim_cfg,
            detector,
            self.seed,
            self.index,
            self.mcap_path,
            trace=self.index < self.replay_cfg.plot_episodes,
            mcap_pool=mcap_pool,
            fault_name=self.fault,
            fault_cfg=self.fault_cfg,
        )


def _run_one_loop(
    jobs: Sequence[EpisodeJob],
    detector: ReleaseDetector,
    progress: Callable[[int, EpisodeResult], None] | None,
) -> Found:
    """The episodes one after the other in this process; MCAP files by a writer process."""
    found: Found = []
    pool = None
    if any(job.mcap_path is not None for job in jobs):
        from handover_core.mcap_log import McapWriterPool

        pool = McapWriterPool()
    try:
        for job in jobs:
            res, tr = job.run(detector, pool)
            found.append((res, tr))
            if progress is not None:
                progress(job.index, res)
    except BaseException:
        if pool is not None:
            try:
                pool.close()  # the files of the episodes before
            except Exception as err:  # the episode's error is the one to report
                log.warning("MCAP writer failed too: %s", err)
        raise
    t_flush = time.perf_counter()
    if pool is not None:
        pool.close()
    flush_s = time.perf_counter() - t_flush
    if found:
        # The wait for the last files counts: the run is not done before they are.
        res, tr = found[-1]
        found[-1] = (replace(res, wall_s=res.wall_s + flush_s), tr)
    return found


# The detector of a `_run_side_by_side` worker process (set once by its initializer).
_worker_detector: ReleaseDetector | None = None


def _init_worker(detector: ReleaseDetector) -> None:
    global _worker_detector
    single_thread_inference()
    _worker_detector = detector


def _worker_episode(job: EpisodeJob) -> tuple[EpisodeResult, Trace | None]:
    assert _worker_detector is not None  # set by _init_worker
    return job.run(_worker_detector)


def _run_side_by_side(
    jobs: Sequence[EpisodeJob],
    detector: ReleaseDetector,
    workers: int,
    progress: Callable[[int, EpisodeResult], None] | None,
) -> Found:
    """The episodes in `workers` processes, each with its own copy of the detector
    (reset at every episode, as in one loop: the same results), each writing its
    episodes' MCAP files itself."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    found: dict[int, tuple[EpisodeResult, Trace | None]] = {}
    with ProcessPoolExecutor(
        workers,
        mp_context=multiprocessing.get_context("spawn"),  # the parent holds torch threads
        initializer=_init_worker,
        initargs=(detector,),
    ) as pool:
        futures = {pool.submit(_worker_episode, job): job.index for job in jobs}
        try:
            for f in as_completed(futures):
                found[futures[f]] = f.result()
                if progress is not None:
                    progress(futures[f], found[futures[f]][0])
        except BaseException:
            for f in futures:  # an episode failed (or ^C): do not start the rest
                f.cancel()
            raise
    return [found[job.index] for job in jobs]


def single_thread_inference() -> None:
    """One torch thread for the detector inside the 500 Hz loop.

    A detector's network is small; with torch's default of one thread per core, its
    thread pool waits on cores busy with other work: on a 2-core CPU with the other core
    busy, the LSTM's `push` p99 was 0.9 ms with 1 thread and 166 ms with 2 threads.
    """
    import torch

    torch.set_num_threads(1)


def replay_closed_loop(
    pairs: Sequence[tuple[str, str]],
    ctrl_cfg: ControllerConfig,
    replay_cfg: ReplayConfig,
    sim_cfg: Any,
    episodes: int,
    seed: int,
    impacts: bool,
    out_dir: Path,
    progress: bool = True,
    faults: tuple[str, ...] | None = None,
    fault_rate: float = 1.0,
    fault_cfg: FaultConfig | None = None,
    device: Any = "cpu",
) -> list[ReplayRun]:
    """Every (controller, detector) run on the same episodes; one folder per run under
    `out_dir` (or `out_dir` itself for a single run) and `comparison.csv` for several.
    With `faults`, each episode gets one of them (`fault_plan`), the same in every run.
    The detectors' torch windows run on `device` (one process only)."""
    from handover_core.errors import ConfigError
    from handover_core.progress import progress_bar
    from handover_ml.detector import Detector

    if episodes < 1:
        raise ConfigError(f"--episodes must be at least 1, got {episodes}")
    if str(device) != "cpu" and replay_cfg.workers > 1:
        raise ConfigError("--device: episodes side by side (--workers > 1) run on the CPU")
    plan = None if faults is None else fault_plan(faults, fault_rate, seed, episodes)
    single_thread_inference()
    # Loaded before any work, so that a bad one fails first.
    detectors = {name: Detector.load(name, device=device) for _, name in pairs}
    # Everything loaded so far (torch, MuJoCo, the detectors: ~250k objects) lives until
    # the process ends; frozen, the cyclic GC no longer walks it on every full
    # collection (one cost ~140 ms, ~3% of a closed-loop run's wall time, measured).
    gc.freeze()
    runs: list[ReplayRun] = []
    with progress_bar(progress) as bar:
        for mode, name in pairs:
            label = f"{mode}-{safe_name(Path(name).name)}"
            run_dir = out_dir if len(pairs) == 1 else out_dir / label
            cfg = parse_config(ControllerConfig, ctrl_cfg.model_dump() | {"mode": mode})
            task = bar.add_task(label, total=episodes, status="")

            def tick(i: int, res: EpisodeResult, task: Any = task) -> None:
                bar.update(task, advance=1, status=f"{res.outcome} ({res.duration_s:.1f} s)")

            run = run_closed_loop(
                cfg,
                replay_cfg,
                sim_cfg,
                detectors[name],
                name,
                episodes,
                seed,
                impacts,
                run_dir,
                tick,
                plan,
                fault_cfg,
            )
            write_closed_loop(run, run_dir)
            runs.append(run)
            _log_run(label, run.summary)
    if len(runs) > 1:
        write_comparison(runs, out_dir)
    return runs


def _log_run(label: str, s: dict[str, Any]) -> None:
    log.info(
        "%s: %d episodes: %d success, %d drop, %d failed_release, %d timeout, "
        "%d abort; ISO violations in %d; %.1fx real time (%.1fx per CPU second; "
        "the run %.1fx with %d worker(s))",
        label,
        s["episodes"],
        s["success"],
        s["drop"],
        s["failed_release"],
        s["timeout"],
        s["abort"],
        s["iso_violations"],
        s["realtime_factor"],
        s["realtime_factor_cpu"],
        s["throughput_factor"],
        s["workers"],
    )
