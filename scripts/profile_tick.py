"""What each part of a closed-loop tick costs (the table of docs/notes/tick-cost.md).

Runs `handover_closed_loop.runner.run_closed_loop` (one worker, in this process, no MCAP
files, impacts on) with a timer around each part below, and reports per part its calls
per tick, its mean cost per tick and the p50 / p99 of one call, in wall-clock µs (the
timers are inclusive: a part's figure contains the parts it calls, listed under it).
A timer adds ~0.3 µs a call. Alternating with it (`--runs` times), the closed loop
without timers on `--episodes` episodes: its real-time factor and replay's step p50 /
p99. The floor is what the physics (`mj_step`) and the detector's `push` alone cost a
tick, from the timed run.

    .venv/bin/python scripts/profile_tick.py --detector models/lstm --episodes 60 \
        --profile-episodes 6 --seed 3 [--runs 3] [--out F.json]
"""

from __future__ import annotations

import argparse
import gc
import importlib
import json
import logging
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

log = logging.getLogger("profile_tick")

# (label, "module:attribute.path"), in the order of a tick; indented labels are inside
# the part above them.
PARTS: list[tuple[str, str]] = [
    ("controller step", "controller.handover:HandoverController.step"),
    ("  FT input (incl. detector)", "controller.ft_input:FtInput.take"),
    ("    detector push", "handover_ml.detector:Detector.push"),
    ("  person tracker", "controller.person:PersonTracker.update"),
    ("  forward kinematics (chain)", "handover_robot.kinematics:Kinematics.chain"),
    ("  link twists (twist_sums)", "handover_robot.kinematics:twist_sums"),
    ("  DLS by SVD (near singularities)", "handover_robot.kinematics:dls_solve"),
    ("  trajectory (follow)", "controller.planning:HandoverPlanner.follow"),
    ("  plans (approach/replan)", "controller.planning:HandoverPlanner.approach"),
    ("  admittance", "controller.admittance_state:AdmittanceState.command"),
    ("    its kernel", "controller.admittance_kernel:admittance_kernel"),
    ("  safety scale", "controller.safety_layer:SafetyLayer.scale"),
    ("    its kernel (rows, limits, alpha)", "controller.safety_kernel:scale_kernel"),
    # The Python path's pieces (`SafetyLayer.scale_reference`; absent from a tree that
    # runs the kernel): "—" where the tree does not call them.
    ("    LP rows (distances, limits)", "controller.safety_layer:SafetyLayer.rows"),
    ("      capsule-part pairs", "controller.capsules:pair_rows"),
    ("    LP (alpha)", "controller.safety:velocity_scaling_values"),
    ("ISO monitor", "handover_closed_loop.iso_monitor:IsoMonitor.tick"),
    ("world step", "sim_generator.world:HandoverWorld.step"),
    ("  physics (mj_step)", "mujoco:mj_step"),
    ("  person body", "sim_generator.person:Person.place_body"),
    ("  sensor model", "sim_generator.sensor:SensorModel.step"),
]


class Timers:
    """Wall-clock ns of every call of the wrapped parts, per label."""

    def __init__(self) -> None:
        self.calls: dict[str, list[int]] = {}
        self._undo: list[tuple[Any, str, Any]] = []

    def wrap(self, label: str, target: str) -> None:
        """Time every call of `target` ("module:attr.path"); one that this tree does not
        have is left out (its row reads "—")."""
        mod_name, path = target.split(":")
        try:
            owner: Any = importlib.import_module(mod_name)
            *parents, attr = path.split(".")
            for p in parents:
                owner = getattr(owner, p)
            getattr(owner, attr)
        except (ImportError, AttributeError):
            return
        original = owner.__dict__[attr] if isinstance(owner, type) else getattr(owner, attr)
        record = self.calls.setdefault(label, [])
        clock = time.perf_counter_ns

        def timed(*args: Any, **kwargs: Any) -> Any:
            t0 = clock()
            try:
                return original(*args, **kwargs)
            finally:
                record.append(clock() - t0)

        self._set(owner, attr, original, timed)
        if not isinstance(owner, type):
            # A function imported by name elsewhere (`from m import f`) is patched there too.
            for mod in list(sys.modules.values()):
                if mod is not owner and getattr(mod, attr, None) is original:
                    self._set(mod, attr, original, timed)

    def _set(self, owner: Any, attr: str, original: Any, new: Callable[..., Any]) -> None:
        setattr(owner, attr, new)
        self._undo.append((owner, attr, original))

    def restore(self) -> None:
        for owner, attr, original in reversed(self._undo):
            setattr(owner, attr, original)
        self._undo.clear()


def _run(detector: Any, name: str, episodes: int, seed: int) -> tuple[int, float, dict]:
    from controller.config import ControllerConfig
    from handover_closed_loop.config import ReplayConfig
    from handover_closed_loop.runner import run_closed_loop
    from sim_generator.config import SimConfig

    cfg = ControllerConfig()
    rcfg = ReplayConfig(mcap=False, plot_episodes=0, workers=1)
    with tempfile.TemporaryDirectory() as tmp:
        run = run_closed_loop(
            cfg, rcfg, SimConfig(), detector, name, episodes, seed, True, Path(tmp)
        )
    s = run.summary
    ticks = int(round(s["simulated_s"] * cfg.rate_hz))
    return ticks, float(s["wall_s"]), s


def arg_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--detector", default="models/lstm")
    ap.add_argument("--episodes", type=int, default=60, help="of the closed loop's figures")
    ap.add_argument("--profile-episodes", type=int, default=6, help="of the parts' figures")
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--out", default=None)
    return ap


def main() -> None:
    args = arg_parser().parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    logging.getLogger("handover_closed_loop").setLevel(logging.WARNING)

    from handover_closed_loop.runner import single_thread_inference
    from handover_ml.detector import Detector

    single_thread_inference()
    detector = Detector.load(args.detector)
    gc.freeze()
    _run(detector, args.detector, 1, args.seed)  # imports, compiles and caches first
    plain, timed = [], []
    per_part: dict[str, list[dict[str, float]]] = {label: [] for label, _ in PARTS}
    for r in range(args.runs):
        ticks, wall_s, s = _run(detector, args.detector, args.episodes, args.seed)
        plain.append(
            {
                "us_per_tick": 1e6 * wall_s / ticks,
                "realtime_factor": s["realtime_factor"],
                "step_p50_us": s["step_p50_us"],
                "step_p99_us": s["step_p99_us"],
            }
        )
        timers = Timers()
        for label, target in PARTS:
            timers.wrap(label, target)
        try:
            ticks_t, wall_t, _ = _run(detector, args.detector, args.profile_episodes, args.seed)
        finally:
            timers.restore()
        timed.append({"us_per_tick": 1e6 * wall_t / ticks_t})
        for label, _ in PARTS:
            ns = np.asarray(timers.calls.get(label, []), dtype=float)
            per_part[label].append(
                {
                    "calls_per_tick": ns.size / ticks_t,
                    "us_per_tick": ns.sum() / 1e3 / ticks_t,
                    "p50_us": float(np.percentile(ns, 50)) / 1e3 if ns.size else 0.0,
                    "p99_us": float(np.percentile(ns, 99)) / 1e3 if ns.size else 0.0,
                }
            )
        log.info(
            "run %d/%d: %.0f us a tick (%.1fx real time)",
            r + 1,
            args.runs,
            plain[-1]["us_per_tick"],
            plain[-1]["realtime_factor"],
        )

    def med(rows: list[dict[str, float]], key: str) -> float:
        return float(np.median([x[key] for x in rows]))

    lines = ["| part | calls / tick | µs / tick | one call p50 / p99 µs |", "|---|---|---|---|"]
    for label, _ in PARTS:
        rows = per_part[label]
        name = label.strip()
        depth = (len(label) - len(label.lstrip())) // 2
        if med(rows, "calls_per_tick") == 0.0:
            lines.append(f"| {'· ' * depth}{name} | — | — | — |")
            continue
        lines.append(
            f"| {'· ' * depth}{name} | {med(rows, 'calls_per_tick'):.2f} | "
            f"{med(rows, 'us_per_tick'):.1f} | "
            f"{med(rows, 'p50_us'):.1f} / {med(rows, 'p99_us'):.1f} |"
        )
    lines.append(f"| **the whole tick (no timers)** | 1 | **{med(plain, 'us_per_tick'):.1f}** | |")
    lines.append(f"| the whole tick (timers on) | 1 | {med(timed, 'us_per_tick'):.1f} | |")
    floor = med(per_part["  physics (mj_step)"], "us_per_tick") + med(
        per_part["    detector push"], "us_per_tick"
    )
    lines.append(f"| the floor: physics + detector push | | {floor:.1f} | |")
    table = "\n".join(lines)
    sys.stdout.write(table + "\n")
    from controller.config import ControllerConfig

    period_us = 1e6 * ControllerConfig().dt_s
    log.info(
        "closed loop (%d episodes, 1 worker): %.1fx real time (%.0f us a tick); the floor "
        "%.0f us a tick (%.1fx real time), the loop %.2fx the floor; step p50 / p99 "
        "%.0f / %.0f us (replay's figures)",
        args.episodes,
        med(plain, "realtime_factor"),
        med(plain, "us_per_tick"),
        floor,
        period_us / floor,
        med(plain, "us_per_tick") / floor,
        med(plain, "step_p50_us"),
        med(plain, "step_p99_us"),
    )
    if args.out:
        Path(args.out).write_text(
            json.dumps(
                {
                    "args": vars(args),
                    "plain": plain,
                    "timed": timed,
                    "parts": per_part,
                    "table": table,
                },
                indent=1,
            )
        )


if __name__ == "__main__":
    main()
