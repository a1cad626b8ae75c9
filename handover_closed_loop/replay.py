"""`handover-ml replay`: the controller against the simulated person, or a detector on a log.

Closed loop (`run_closed_loop`): for each episode a closed-loop scenario of the
simulator (`sim_generator.scenario.sample_scenario(..., mode="closed_loop")`: the arm
starts away from the handover pose, the person reaches, fumbles, takes the load and
pulls), the controller at 500 Hz in the loop: observation -> `HandoverController.step`
-> `HandoverWorld.step(qdot_cmd, gripper_open)`. The controller sees what a real one
would: joint states, the FT reading through the sensor model, the tracked hand (with
the scenario's tracking losses); the person's request is the start of the reach.

Outcomes, per episode:
- `success`: the gripper opened while the person held the object, and it did not fall;
- `drop`: the object fell (released before the hand held it);
- `failed_release`: the person pulled for more than `failed_pull_s`, or with more than
  `failed_force_n`, without a release (the handover would be interrupted);
- `timeout` / `abort`: the episode ran past `max_duration_s`, or the controller latched
  FAULT (non-finite joint states, a failed detector): the arm stopped, the gripper
  stayed as it was.

Faults (`handover_closed_loop.faults`, `--faults`): one seeded fault per episode between the
simulated cell and the controller (sensor, ticks, tracking, detector) or in the
person's scenario; `episodes.csv` records it, the summary counts per fault.

ISO check at every tick: for every robot point the measured speed towards the hand
(joint velocities of the simulated arm through the controller's Jacobians) against the
limit v_max = max(SSM, PFL) of that instant; an excess beyond `iso_tolerance_m_s` is a
violation. The commanded speed is checked the same way (it is bounded by construction).

Open loop (`run_open_loop`): a recording (CSV folder or bag, read by
`handover_ml.ingest`) is streamed through the detector reading by reading; the first
release is compared with the recorded one and plotted on the load curve.
"""

from __future__ import annotations

import gc
import json
import logging
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from controller.config import ControllerConfig, ReplayConfig
from controller.handover import ControllerInput, HandoverController, Phase, ReleaseDetector
from handover_closed_loop.faults import (
    FAULT_STREAM,
    NO_RELEASE_FAULTS,
    STOPPING_FAULTS,
    FailingDetector,
    FaultConfig,
    FaultInjector,
    draw_fault,
    fault_plan,
    faulted_scenario,
)
from handover_ml.config import parse_config
from handover_ml.errors import InputError

log = logging.getLogger(__name__)

OUTCOMES = ("success", "drop", "failed_release", "timeout", "abort")


@dataclass
class EpisodeResult:
    """One closed-loop episode (a row of `episodes.csv`)."""

    episode: int
    seed: int
    object: str
    outcome: str
    impacts: int
    bumps: int
    release_s: float  # NaN: never released
    ideal_release_s: float  # NaN: the person never pulled
    release_delay_s: float  # release - ideal (negative: before the pull called for it)
    completion_s: float  # the controller reached DONE (NaN: did not)
    duration_s: float
    peak_ft_change_n: float  # largest |F - F(0)| at the wrist (true, not the sensor model)
    peak_hand_force_n: float  # largest force of the person's hand on the object
    max_speed_toward_m_s: float  # at the tick of the largest excess over the limit
    limit_at_max_m_s: float
    max_iso_excess_m_s: float  # max over ticks and points of v - v_max (measured)
    max_cmd_excess_m_s: float  # the same for the command
    iso_violation_ticks: int
    lp_infeasible_ticks: int
    watchdog_ticks: int
    step_p50_us: float
    step_p99_us: float
    wall_s: float
    cpu_s: float  # CPU time of this process over the episode
    # The episode's fault (empty: none), and what it did.
    fault: str = ""
    fault_t_s: float = float("nan")
    fault_duration_s: float = float("nan")
    fault_magnitude: float = float("nan")
    released_during_fault: bool = False
    released_with_object_in_hand: bool | None = None  # None: never released
    stop_ms: float = float("nan")  # fault onset to a zero command, for stopping faults


@dataclass
class Trace:
    """Per-tick signals of one episode, for plots."""

    t_s: list[float] = field(default_factory=list)
    force_n: list[float] = field(default_factory=list)
    probability: list[float] = field(default_factory=list)
    alpha: list[float] = field(default_factory=list)
    speed_toward_m_s: list[float] = field(default_factory=list)
    limit_m_s: list[float] = field(default_factory=list)
    gripper_open: list[bool] = field(default_factory=list)


@dataclass
class ReplayRun:
    """Everything one closed-loop run produced (written by `write_closed_loop`)."""

    label: str
    detector: str
    controller: str
    results: list[EpisodeResult]
    traces: dict[int, Trace]
    summary: dict[str, Any]


def tool_point_in_flange(world: Any) -> np.ndarray:
    """Where the person grasps the object (the `object_handle` site), in the flange frame."""
    import mujoco

    m, d = world.model, world.data
    mujoco.mj_forward(m, d)
    f = m.site("flange").id
    h = m.site("object_handle").id
    rot = d.site_xmat[f].reshape(3, 3)
    return rot.T @ (d.site_xpos[h] - d.site_xpos[f])


def with_tool(cfg: ControllerConfig, tcp_m: np.ndarray) -> ControllerConfig:
    """`cfg` with the tool point (the object's handle, in the flange frame) at `tcp_m`."""
    data = cfg.model_dump()
    data["kinematics"]["tcp_m"] = tuple(float(x) for x in tcp_m)
    return parse_config(ControllerConfig, data, "replay tool point")


def replay_sim_config(sim_cfg: Any, impacts: bool) -> Any:
    """The simulator's config for handovers: no disturbance-only or no-grasp episodes;
    with `impacts` every handover gets impacts, without them none (bumps of the
    fumbling hand stay: they are part of every blind handover)."""
    from sim_generator.config import SimConfig

    data = sim_cfg.model_dump()
    data["episodes"]["disturbance_fraction"] = 0.0
    data["person"]["no_grasp_fraction"] = 0.0
    data["impacts"]["handover_probability"] = 1.0 if impacts else 0.0
    return parse_config(SimConfig, data, "replay simulator config")


class StoreFrameDetector:
    """A detector fed the readings as the simulated episode store holds them.

    The controller's admittance reads the wrench in the flange frame (DH frame 6); a
    detector trained on simulated episodes learned them in the store's frame
    (`episodes.store_frame`, torques about the episode's torque point), as one trained
    on the real robot learned its sensor's frame. Without this the closed loop showed
    the detector mirrored readings (fy, fz, ty, tz flipped): it never released.
    """

    def __init__(
        self,
        detector: ReleaseDetector,
        store_frame: str,
        torque_point_m: tuple[float, float, float],
    ) -> None:
        from sim_generator.generate import RECORDINGS_SIGN
        from sim_generator.sensor import shift_torques_floats

        self._shift = shift_torques_floats
        self.detector = detector
        self._p = tuple(float(x) for x in torque_point_m)
        self._sign = (
            tuple(float(x) for x in RECORDINGS_SIGN) if store_frame == "recordings" else (1.0,) * 6
        )

    @property
    def probability(self) -> float:
        return float(getattr(self.detector, "probability", float("nan")))

    def reset(self) -> None:
        self.detector.reset()

    def push(self, wrench: np.ndarray) -> bool:
        # τ' = τ − p × F on floats (sim_generator.generate.to_store_frame, per reading).
        w = self._shift(
            wrench.tolist() if type(wrench) is np.ndarray else [float(v) for v in wrench],
            self._p,
            -1.0,
        )
        s = self._sign
        return bool(
            self.detector.push(
                np.array([v * k for v, k in zip(w, s, strict=True)], dtype=np.float64)
            )
        )


def _nan(x: float | None) -> float:
    return float("nan") if x is None else float(x)


@dataclass
class _Tally:
    """What one episode's ticks add up to (the ISO check, peaks, the release time)."""

    f0: tuple[float, float, float]  # the true force at the start
    tol_m_s: float
    peak_ft2: float = 0.0  # the largest |F - F(0)|^2
    peak_hand: float = 0.0
    worst: tuple[float, float, float] = (-math.inf, 0.0, 0.0)  # (excess, speed, limit)
    worst_cmd: float = -math.inf
    n_viol: int = 0
    n_infeasible: int = 0
    n_watchdog: int = 0
    t_open: float | None = None
    in_hand_at_open: bool | None = None  # did the hand hold the object at the opening?
    gripper_open: bool = False

    def tick(self, obs: Any, out: Any) -> None:
        # The ISO check: the controller's largest excess at this tick.
        k_worst = out.iso_point
        if k_worst >= 0:
            e = out.iso_excess_m_s
            if e > self.worst[0]:
                self.worst = (
                    e,
                    float(out.v_meas_toward_m_s[k_worst]),
                    float(out.v_max_m_s[k_worst]),
                )
            self.worst_cmd = max(self.worst_cmd, out.cmd_excess_m_s)
            self.n_viol += e > self.tol_m_s
        self.n_infeasible += not out.lp_feasible
        self.n_watchdog += bool(out.watchdog)
        w0, w1, w2 = obs.wrench_true[:3].tolist()
        f00, f01, f02 = self.f0
        self.peak_ft2 = max(self.peak_ft2, (w0 - f00) ** 2 + (w1 - f01) ** 2 + (w2 - f02) ** 2)
        if not self.gripper_open:
            self.peak_hand = max(self.peak_hand, obs.hand_force_n)
        if out.gripper_open and self.t_open is None:
            self.t_open = obs.t_s
            self.in_hand_at_open = bool(obs.object_in_hand)
        self.gripper_open = out.gripper_open


def _trace_tick(tr: Trace, obs: Any, out: Any) -> None:
    k_worst = out.iso_point
    tr.t_s.append(obs.t_s)
    tr.force_n.append(math.hypot(*obs.wrench[:3].tolist()))
    tr.probability.append(out.probability)
    tr.alpha.append(out.alpha)
    if k_worst >= 0:
        tr.speed_toward_m_s.append(float(out.v_meas_toward_m_s[k_worst]))
        tr.limit_m_s.append(float(out.v_max_m_s[k_worst]))
    else:
        tr.speed_toward_m_s.append(float("nan"))
        tr.limit_m_s.append(float("nan"))
    tr.gripper_open.append(out.gripper_open)


def _open_mcap(mcap_path: Path | None, mcap_pool: Any) -> Any:
    if mcap_path is None:
        return None
    from handover_ml.mcap_log import DeferredEpisodeMcap, EpisodeMcap

    if mcap_pool is not None:
        return DeferredEpisodeMcap(mcap_path, mcap_pool).__enter__()
    return EpisodeMcap(mcap_path).__enter__()


def _outcome_after(
    obs: Any, out: Any, ctrl: HandoverController, cfg: ReplayConfig, tally: _Tally, done: list
) -> str | None:
    """The episode's outcome once the world has stepped, None while it goes on.

    `done` holds the completion time once the controller is back at rest after a
    release (a one-element list, so the loop keeps it between ticks).
    """
    if obs.object_dropped:
        return "drop"
    if out.phase is Phase.FAULT:
        return "abort"
    if not tally.gripper_open and (
        obs.person_pulling_s > cfg.failed_pull_s or obs.hand_force_n > cfg.failed_force_n
    ):
        return "failed_release"
    t_open = tally.t_open
    if t_open is not None and obs.t_s - t_open >= cfg.settle_s:
        if ctrl.phase is Phase.DONE and done[0] is None:
            done[0] = obs.t_s
        if done[0] is not None or obs.t_s - t_open >= cfg.max_duration_s:
            return "success" if obs.phase == "holding" else "drop"
    return None


def run_episode(
    ctrl_cfg: ControllerConfig,
    replay_cfg: ReplayConfig,
    sim_cfg: Any,
    detector: ReleaseDetector,
    seed: int,
    index: int,
    mcap_path: Path | None = None,
    trace: bool = False,
    mcap_pool: Any = None,
    fault_name: str | None = None,
    fault_cfg: FaultConfig | None = None,
) -> tuple[EpisodeResult, Trace | None]:
    """One closed-loop handover; `sim_cfg` as from `replay_sim_config`; with
    `fault_name`, that fault drawn for the episode (`handover_closed_loop.faults`)."""
    from sim_generator.scenario import episode_rng, sample_scenario
    from sim_generator.world import HandoverWorld

    wall0 = time.perf_counter()
    cpu0 = time.process_time()
    sc = sample_scenario(sim_cfg, seed, index, mode="closed_loop")
    fault_cfg = fault_cfg or FaultConfig()
    fault = None
    if fault_name is not None:
        fault = draw_fault(fault_name, fault_cfg, sc, seed, index, 1.0 / ctrl_cfg.rate_hz)
        sc = faulted_scenario(sc, fault)
    world = HandoverWorld(sim_cfg, sc)
    obs = world.reset()
    cfg = with_tool(ctrl_cfg, tool_point_in_flange(world))
    det: Any = StoreFrameDetector(detector, sim_cfg.episodes.store_frame, sc.torque_point_m)
    clock_s = [obs.t_s]
    if fault is not None and fault.name == "detector_error":
        det = FailingDetector(det, fault, clock_s)
    inject = FaultInjector(fault, episode_rng(seed, index, FAULT_STREAM, 2))
    ctrl = HandoverController(cfg, det)
    ctrl.reset(obs.q)
    f0 = np.asarray(obs.wrench_true[:3], dtype=float).copy()
    tally = _Tally(tuple(f0.tolist()), cfg.safety.iso_tolerance_m_s)
    tr = Trace() if trace else None
    writer = _open_mcap(mcap_path, mcap_pool)
    hand_pos, hand_t = None, -math.inf
    step_us: list[float] = []
    done: list[float | None] = [None]
    outcome = None
    stop_ms = math.nan
    stopping = fault is not None and fault.name in STOPPING_FAULTS
    n_ticks = round(replay_cfg.max_duration_s / world.dt_s)
    clock = time.perf_counter
    out = None
    try:
        for tick in range(n_ticks):
            if fault is not None:
                # A late tick: the world runs on with the last command meanwhile.
                late = inject.late_ticks(obs.t_s, tick, world.dt_s, fault_cfg.tick_late_every)
                for _ in range(late):
                    if out is None or obs.object_dropped:
                        break
                    obs = world.step(out.qdot_cmd, out.gripper_open)
                tracked, seen = inject.hand(
                    obs.t_s, obs.hand_tracked, obs.hand_pos_m, lambda: world.link_points_m()[-1]
                )
                wrench, wrench_t = inject.wrench(obs.t_s, obs.wrench)
                clock_s[0] = obs.t_s
            else:
                tracked, seen, wrench, wrench_t = (
                    obs.hand_tracked,
                    obs.hand_pos_m,
                    obs.wrench,
                    obs.t_s,
                )
            if tracked:
                hand_pos, hand_t = seen, obs.t_s
            inp = ControllerInput(
                obs.t_s, obs.q, obs.qdot, wrench, wrench_t, hand_pos, hand_t, obs.phase != "idle"
            )
            t0 = clock()
            out = ctrl.step(inp)
            step_us.append((clock() - t0) * 1e6)
            if (
                stopping
                and math.isnan(stop_ms)
                and obs.t_s >= fault.t_s
                and out.watchdog
                and not np.any(out.qdot_cmd)
            ):
                stop_ms = (obs.t_s - fault.t_s) * 1e3
            if writer is not None:
                writer.tick(
                    obs.t_s,
                    obs.wrench,
                    obs.q,
                    obs.qdot,
                    out.gripper_open,
                    obs.hand_pos_m if obs.hand_tracked else None,
                )
            tally.tick(obs, out)
            if tr is not None:
                _trace_tick(tr, obs, out)
            obs = world.step(out.qdot_cmd, out.gripper_open)
            outcome = _outcome_after(obs, out, ctrl, replay_cfg, tally, done)
            if outcome is not None:
                break
        else:
            outcome = "timeout"
    finally:
        if writer is not None:
            writer.__exit__(None, None, None)
    completion = done[0]
    if ctrl.phase is Phase.DONE and completion is None:
        completion = obs.t_s
    ideal = _nan(world.truth.release_ideal_s)
    rel = _nan(tally.t_open)
    steps = np.asarray(step_us) if step_us else np.zeros(1)
    res = EpisodeResult(
        episode=index,
        seed=seed,
        object=sc.obj.name,
        outcome=outcome or "timeout",
        impacts=len(sc.impacts),
        bumps=len(sc.bumps),
        release_s=rel,
        ideal_release_s=ideal,
        release_delay_s=rel - ideal,
        completion_s=_nan(completion),
        duration_s=float(obs.t_s),
        peak_ft_change_n=math.sqrt(tally.peak_ft2),
        peak_hand_force_n=float(tally.peak_hand),
        max_speed_toward_m_s=tally.worst[1],
        limit_at_max_m_s=tally.worst[2],
        max_iso_excess_m_s=tally.worst[0],
        max_cmd_excess_m_s=tally.worst_cmd,
        iso_violation_ticks=tally.n_viol,
        lp_infeasible_ticks=tally.n_infeasible,
        watchdog_ticks=tally.n_watchdog,
        step_p50_us=float(np.percentile(steps, 50)),
        step_p99_us=float(np.percentile(steps, 99)),
        wall_s=time.perf_counter() - wall0,
        cpu_s=time.process_time() - cpu0,
        released_during_fault=tally.t_open is not None and inject.active(tally.t_open),
        released_with_object_in_hand=tally.in_hand_at_open,
        stop_ms=stop_ms,
        **({} if fault is None else fault.record()),
    )
    return res, tr


def summarize(results: Sequence[EpisodeResult], step_us_p: dict[str, float]) -> dict[str, Any]:
    """Counts per outcome, ISO violations (episodes with any), the real-time factor."""
    n = len(results)
    counts = {k: sum(r.outcome == k for r in results) for k in OUTCOMES}
    sim_s = sum(r.duration_s for r in results)
    wall_s = sum(r.wall_s for r in results)
    cpu_s = sum(r.cpu_s for r in results)
    delays = [r.release_delay_s for r in results if r.outcome == "success"]
    return {
        "episodes": n,
        **counts,
        "failures": n - counts["success"],
        # Drops caused by the controller: it opened while the hand did not hold the object.
        "releases_without_hand": sum(r.released_with_object_in_hand is False for r in results),
        "iso_violations": sum(r.iso_violation_ticks > 0 for r in results),
        "iso_violation_ticks": sum(r.iso_violation_ticks for r in results),
        "max_iso_excess_m_s": max((r.max_iso_excess_m_s for r in results), default=float("nan")),
        "max_cmd_excess_m_s": max((r.max_cmd_excess_m_s for r in results), default=float("nan")),
        "realtime_factor": sim_s / wall_s if wall_s > 0 else float("nan"),
        # Simulated time over the CPU time the process got: what one free core would
        # run at; on a shared machine the wall-clock factor is mostly the others' load.
        "realtime_factor_cpu": sim_s / cpu_s if cpu_s > 0 else float("nan"),
        "simulated_s": sim_s,
        "wall_s": wall_s,
        "cpu_s": cpu_s,
        "median_release_delay_s": float(np.median(delays)) if delays else float("nan"),
        "median_peak_ft_change_n": float(np.median([r.peak_ft_change_n for r in results]))
        if results
        else float("nan"),
        **step_us_p,
    }


def summarize_faults(results: Sequence[EpisodeResult]) -> dict[str, dict[str, Any]]:
    """Per fault name: outcomes, releases during the fault, ISO violations, and the
    longest time from a stopping fault's onset to a zero command."""
    out: dict[str, dict[str, Any]] = {}
    for name in dict.fromkeys(r.fault for r in results if r.fault):
        rs = [r for r in results if r.fault == name]
        stops = [r.stop_ms for r in rs if not math.isnan(r.stop_ms)]
        out[name] = {
            "episodes": len(rs),
            **{k: sum(r.outcome == k for r in rs) for k in OUTCOMES},
            "releases_during_fault": sum(r.released_during_fault for r in rs)
            if name in NO_RELEASE_FAULTS
            else None,
            "releases_without_hand": sum(r.released_with_object_in_hand is False for r in rs),
            "iso_violations": sum(r.iso_violation_ticks > 0 for r in rs),
            "max_stop_ms": max(stops) if stops else None,
        }
    return out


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
    summary = summarize(
        results,
        {
            "step_p50_us": float(np.median([r.step_p50_us for r in results])),
            "step_p99_us": float(np.median([r.step_p99_us for r in results])),
        },
    )
    # The loop's own speed is `realtime_factor` (its episodes' wall time); with workers
    # the run as a whole takes less: simulated time over the run's wall time.
    if faults is not None:
        summary["faults"] = summarize_faults(results)
    summary["workers"] = workers
    summary["run_wall_s"] = run_wall_s
    summary["throughput_factor"] = summary["simulated_s"] / run_wall_s
    summary.update(
        detector=detector_name,
        controller=ctrl_cfg.mode,
        seed=seed,
        impacts=impacts,
        config={
            "controller": ctrl_cfg.model_dump(mode="json"),
            "replay": replay_cfg.model_dump(mode="json"),
            "sim": scfg.model_dump(mode="json"),
        },
    )
    return ReplayRun(
        f"{ctrl_cfg.mode}-{Path(detector_name).name}",
        detector_name,
        ctrl_cfg.mode,
        results,
        traces,
        summary,
    )


Found = list[tuple[EpisodeResult, Trace | None]]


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
        from handover_ml.mcap_log import McapWriterPool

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


def write_closed_loop(run: ReplayRun, out_dir: Path) -> None:
    """`episodes.csv`, `summary.json` and the plots of one run into `out_dir`."""
    import pandas as pd

    out_dir.mkdir(parents=True, exist_ok=True)
    pd.DataFrame([asdict(r) for r in run.results]).to_csv(out_dir / "episodes.csv", index=False)
    (out_dir / "summary.json").write_text(json.dumps(_json_safe(run.summary), indent=2))
    _plot_outcomes(run, out_dir / "outcomes.png")
    for i, tr in run.traces.items():
        _plot_trace(tr, run.results[i], out_dir / f"episode_{i:03d}.png")


def write_comparison(runs: Sequence[ReplayRun], out_dir: Path) -> Path:
    """The paper's comparison table (`comparison.csv`) and a bar chart of failures."""
    import pandas as pd

    keys = (
        "episodes",
        *OUTCOMES,
        "failures",
        "iso_violations",
        "realtime_factor",
        "realtime_factor_cpu",
        "median_release_delay_s",
        "median_peak_ft_change_n",
        "step_p99_us",
    )
    rows = [
        {
            "run": r.label,
            "controller": r.controller,
            "detector": r.detector,
            **{k: r.summary[k] for k in keys},
        }
        for r in runs
    ]
    path = out_dir / "comparison.csv"
    pd.DataFrame(rows).to_csv(path, index=False)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 3.5))
    bottom = np.zeros(len(runs))
    for k, colour in zip(OUTCOMES[1:], ("tab:red", "tab:orange", "tab:gray", "black"), strict=True):
        vals = np.array([r.summary[k] for r in runs], dtype=float)
        ax.bar([r.label for r in runs], vals, bottom=bottom, label=k, color=colour)
        bottom += vals
    ax.set_ylabel(f"failures of {runs[0].summary['episodes']} handovers")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out_dir / "comparison.png", dpi=120)
    plt.close(fig)
    return path


def _json_safe(o: Any) -> Any:
    if isinstance(o, dict):
        return {k: _json_safe(v) for k, v in o.items()}
    if isinstance(o, list | tuple):
        return [_json_safe(v) for v in o]
    if isinstance(o, float) and not math.isfinite(o):
        return None
    if isinstance(o, np.generic):
        return _json_safe(o.item())
    return o


def _plot_outcomes(run: ReplayRun, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3))
    ax.bar(OUTCOMES, [run.summary[k] for k in OUTCOMES], color="tab:blue")
    ax.set_title(f"{run.label}: {run.summary['episodes']} episodes")
    ax.set_ylabel("episodes")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _plot_trace(tr: Trace, res: EpisodeResult, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.asarray(tr.t_s)
    fig, axes = plt.subplots(3, 1, figsize=(8, 6.5), sharex=True)
    axes[0].plot(t, tr.force_n, lw=0.8)
    axes[0].set_ylabel("|F| sensor (N)")
    ax2 = axes[0].twinx()
    ax2.plot(t, tr.probability, color="tab:orange", lw=0.8)
    ax2.set_ylabel("detector score")
    axes[1].plot(t, tr.speed_toward_m_s, lw=0.8, label="speed towards the hand")
    axes[1].plot(t, tr.limit_m_s, lw=0.8, label="ISO limit max(SSM, PFL)")
    axes[1].set_ylabel("m/s")
    axes[1].legend(loc="upper right", fontsize=7)
    axes[2].plot(t, tr.alpha, lw=0.8, label="alpha")
    axes[2].plot(t, np.asarray(tr.gripper_open, dtype=float), lw=0.8, label="gripper open")
    axes[2].set_xlabel("t (s)")
    axes[2].legend(loc="upper right", fontsize=7)
    for ax in axes:
        if math.isfinite(res.ideal_release_s):
            ax.axvline(res.ideal_release_s, color="green", ls="--", lw=0.8)
        if math.isfinite(res.release_s):
            ax.axvline(res.release_s, color="red", ls=":", lw=0.8)
    axes[0].set_title(
        f"episode {res.episode} ({res.object}): {res.outcome}; dashed: ideal release, "
        "dotted: release"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ---- open loop ---------------------------------------------------------------------------
@dataclass
class OpenLoopRow:
    episode_id: str
    kind: str
    n_readings: int
    release_index: int | None  # the detector's first release
    recorded_release_index: int | None
    delta_ms: float  # detector - recorded (negative: earlier)


def run_open_loop(
    detector: ReleaseDetector, log_path: Path, out_dir: Path, plots: int = 12
) -> list[OpenLoopRow]:
    """Stream every episode of a recording through the detector; write
    `open_loop.csv` and load-curve plots into `out_dir`."""
    from handover_ml.config import IngestConfig, WindowConfig
    from handover_ml.ingest import ingest

    if not Path(log_path).exists():
        raise InputError(str(log_path), "no such file or folder")
    store = ingest([Path(log_path)], IngestConfig(), WindowConfig()).store
    rows: list[OpenLoopRow] = []
    out_dir.mkdir(parents=True, exist_ok=True)
    for k in range(len(store.episodes)):
        ep = store.episode(k)
        detector.reset()
        scores = np.full(ep.n_samples, np.nan)
        first = None
        for i in range(ep.n_samples):
            fire = detector.push(ep.wrench[i])
            scores[i] = detector.probability
            if fire and first is None:
                first = i
        rec = ep.release_index
        delta = (
            (first - rec) * 1000.0 / ep.rate_hz
            if first is not None and rec is not None
            else float("nan")
        )
        rows.append(OpenLoopRow(ep.episode_id, ep.kind, ep.n_samples, first, rec, delta))
        if k < plots:
            _plot_open_loop(ep, scores, first, out_dir / f"{_safe(ep.episode_id)}.png")
    import pandas as pd

    pd.DataFrame([asdict(r) for r in rows]).to_csv(out_dir / "open_loop.csv", index=False)
    return rows


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in name)


def _plot_open_loop(ep: Any, scores: np.ndarray, first: int | None, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.arange(ep.n_samples) / ep.rate_hz
    fig, ax = plt.subplots(figsize=(8, 3.5))
    for j, name in enumerate(("fx", "fy", "fz")):
        ax.plot(t, ep.wrench[:, j], lw=0.7, label=name)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("force (N)")
    ax2 = ax.twinx()
    ax2.plot(t, scores, color="black", lw=0.7, label="score")
    ax2.set_ylabel("detector score")
    if ep.release_index is not None:
        ax.axvline(ep.release_index / ep.rate_hz, color="green", ls="--", lw=1, label="recorded")
    if first is not None:
        ax.axvline(first / ep.rate_hz, color="red", ls=":", lw=1, label="detector")
    ax.legend(loc="upper left", fontsize=7)
    ax.set_title(f"{ep.episode_id}: dashed recorded release, dotted detector release")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ---- the stage behind `handover-ml replay` -------------------------------------------------
def single_thread_inference() -> None:
    """One torch thread for the detector inside the 500 Hz loop.

    A detector's network is small; with torch's default of one thread per core, its
    thread pool waits on cores busy with other work: on a 2-core CPU with the other core
    busy, the LSTM's `push` p99 was 0.9 ms with 1 thread and 166 ms with 2 threads.
    """
    import torch

    torch.set_num_threads(1)


def parse_pairs(detectors: Sequence[str], controllers: Sequence[str]) -> list[tuple[str, str]]:
    """(controller, detector) runs: equal-length lists pair up, a single value broadcasts."""
    from handover_ml.errors import ConfigError

    for c in controllers:
        if c not in ("compliant", "stiff"):
            raise ConfigError(f"--controller: expected compliant or stiff, got {c!r}")
    if not detectors:
        raise ConfigError("--detector: at least one detector is needed")
    if len(controllers) == 1:
        controllers = list(controllers) * len(detectors)
    if len(detectors) == 1:
        detectors = list(detectors) * len(controllers)
    if len(detectors) != len(controllers):
        raise ConfigError(
            f"--detector given {len(detectors)} times and --controller {len(controllers)} "
            "times: give them equally often, or one of them once"
        )
    return list(zip(controllers, detectors, strict=True))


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
) -> list[ReplayRun]:
    """Every (controller, detector) run on the same episodes; one folder per run under
    `out_dir` (or `out_dir` itself for a single run) and `comparison.csv` for several.
    With `faults`, each episode gets one of them (`fault_plan`), the same in every run."""
    from handover_ml.detector import Detector
    from handover_ml.errors import ConfigError
    from handover_ml.progress import progress_bar

    if episodes < 1:
        raise ConfigError(f"--episodes must be at least 1, got {episodes}")
    plan = None if faults is None else fault_plan(faults, fault_rate, seed, episodes)
    single_thread_inference()
    detectors = {name: Detector.load(name) for _, name in pairs}  # fail before any work
    # Everything loaded so far (torch, MuJoCo, the detectors: ~250k objects) lives until
    # the process ends; frozen, the cyclic GC no longer walks it on every full
    # collection (one cost ~140 ms, ~3% of a closed-loop run's wall time, measured).
    gc.freeze()
    runs: list[ReplayRun] = []
    with progress_bar(progress) as bar:
        for mode, name in pairs:
            label = f"{mode}-{_safe(Path(name).name)}"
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
            s = run.summary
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
    if len(runs) > 1:
        write_comparison(runs, out_dir)
    return runs
