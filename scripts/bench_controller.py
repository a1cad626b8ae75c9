"""Benchmark of the handover controller (figures for the README).

1. Controller step: one `HandoverController.step` (kinematics + admittance + safety +
   detector) per 2 ms tick through a whole handover on an ideal velocity-controlled
   arm (q <- q + u T_r): approach to a moving hand, contact with a push, release,
   retreat. Reports p50/p99/max of the step and, separately, of the detector's `push`.
2. The safety scaling alpha: the closed form (`velocity_scaling`) against the same LP
   through `scipy.optimize.linprog` (HiGHS) as the published code solved it at every
   tick, on the same random cases; median time per call of `--repeats` runs and the
   ratio.

    .venv/bin/python scripts/bench_controller.py [--detector fz-threshold|PATH] [--out F.json]
"""

from __future__ import annotations

import argparse
import json
import logging
import time

import numpy as np

from controller.config import ControllerConfig
from controller.safety import velocity_scaling, velocity_scaling_linprog
from controller.sequence import ControllerInput, HandoverController

log = logging.getLogger("bench_controller")
DT = 0.002


class TimedDetector:
    """Wraps a detector and records the time of every `push`."""

    def __init__(self, inner) -> None:
        self.inner = inner
        self.push_us: list[float] = []

    @property
    def probability(self) -> float:
        return self.inner.probability

    def reset(self) -> None:
        self.inner.reset()

    def push(self, wrench: np.ndarray) -> bool:
        t0 = time.perf_counter()
        out = self.inner.push(wrench)
        self.push_us.append((time.perf_counter() - t0) * 1e6)
        return out


def bench_step(detector_name: str, mode: str, ticks: int) -> dict[str, float]:
    from controller.replay import single_thread_inference
    from handover_ml.detector import Detector

    single_thread_inference()  # as `handover-ml replay` runs it
    det = TimedDetector(Detector.load(detector_name))
    cfg = ControllerConfig.model_validate({"mode": mode})
    ctrl = HandoverController(cfg, det)
    q = np.asarray(cfg.sequence.home_q_rad, dtype=float)
    qd = np.zeros(6)
    t_home = ctrl.kin.fk(q)
    tcp0 = t_home[:3, :3] @ ctrl.tcp_m + t_home[:3, 3]
    rng = np.random.default_rng(0)
    step_us = []
    for k in range(ticks):
        t = k * DT
        # The hand reaches over 1 s to 0.3 m from the tool, then waits; a load and
        # a pull appear from 4 s on (sensor "load" convention, flange frame).
        x = min(t / 1.0, 1.0)
        hand = tcp0 + np.array([0.15, 0.25, 0.05]) * (0.5 + 0.5 * x)
        rot = ctrl.kin.fk(q)[:3, :3]
        f_world = np.array([0.0, 0.0, -3.0]) + (np.array([6.0, 0.0, 2.0]) if t > 4.0 else 0.0)
        f = rot.T @ f_world + rng.normal(0, 0.1, 3)
        w = np.concatenate((f, np.cross(ctrl.tcp_m, f)))
        inp = ControllerInput(t, q.copy(), qd.copy(), w, t, hand, t)
        t0 = time.perf_counter()
        out = ctrl.step(inp)
        step_us.append((time.perf_counter() - t0) * 1e6)
        qd = out.qdot_cmd
        q = q + qd * DT
    s, p = np.asarray(step_us), np.asarray(det.push_us)
    return {
        "ticks": ticks,
        "step_p50_us": float(np.percentile(s, 50)),
        "step_p99_us": float(np.percentile(s, 99)),
        "step_max_us": float(s.max()),
        "detector_push_p50_us": float(np.percentile(p, 50)),
        "detector_push_p99_us": float(np.percentile(p, 99)),
        "final_phase": out.phase.value,
    }


def _lp_cases(n: int, seed: int) -> list[tuple]:
    rng = np.random.default_rng(seed)
    cases = []
    for _ in range(n):
        b = rng.normal(0, 0.5, 6)
        qd = b * rng.uniform(0.8, 1.0) + rng.normal(0, 0.001, 6)
        a = rng.normal(0, 0.3, 7)
        v = rng.uniform(0.05, 1.5, 7)
        cases.append((a, v, b, qd, np.full(6, 2.0), np.full(6, 3.0), DT))
    return cases


def bench_alpha(n_cases: int, repeats: int) -> dict[str, float]:
    cases = _lp_cases(n_cases, 1)
    agree = max(
        abs(velocity_scaling(*c) - (velocity_scaling_linprog(*c) or 0.0))
        for c in cases
        if velocity_scaling_linprog(*c) is not None
    )
    runs_cf, runs_lp = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for c in cases:
            velocity_scaling(*c)
        runs_cf.append((time.perf_counter() - t0) / n_cases * 1e6)
        t0 = time.perf_counter()
        for c in cases:
            velocity_scaling_linprog(*c)
        runs_lp.append((time.perf_counter() - t0) / n_cases * 1e6)
    cf, lp = float(np.median(runs_cf)), float(np.median(runs_lp))
    return {
        "cases": n_cases,
        "repeats": repeats,
        "closed_form_us": cf,
        "linprog_us": lp,
        "linprog_over_closed_form": lp / cf,
        "max_abs_difference": float(agree),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--detector", default="force-threshold")
    ap.add_argument("--mode", default="compliant", choices=["compliant", "stiff"])
    ap.add_argument("--ticks", type=int, default=5000)
    ap.add_argument("--lp-cases", type=int, default=300)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    result = {
        "detector": args.detector,
        "mode": args.mode,
        "step": bench_step(args.detector, args.mode, args.ticks),
        "alpha": bench_alpha(args.lp_cases, args.repeats),
    }
    text = json.dumps(result, indent=2)
    if args.out:
        with open(args.out, "w") as fh:
            fh.write(text + "\n")
    log.info("%s", text)


if __name__ == "__main__":
    main()
