"""The wire's per-tick Python work outside the controller and the simulation, each piece
the general way and the way the 500 Hz loops do it, in one run.

    python scripts/bench_wire_tick.py --rounds 3 --calls 20000

For every message the node and the cell handle at each tick: its bytes written or read
by the general function (`handover_live.cdr`, or cyclonedds' own serialize, deserialize
and take where the loop used them) and by the precompiled codec of
`handover_live.cdr_fixed`; the node's MCAP tick live (`EpisodeMcap`) and collected for
its writer process (`McapStream`). Each is timed on this
thread's CPU clock (`time.thread_time_ns`, the host's other load counts little),
`--calls` calls a round, and the median of `--rounds` rounds printed in us per call.
Both ways give the same bytes or values: checked before timing.
"""

from __future__ import annotations

import argparse
import logging
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from handover_core.mcap_log import EpisodeMcap, McapStream
from handover_core.ur import UR_JOINT_NAMES
from handover_live import cdr
from handover_live import cdr_fixed as fixed
from handover_live.msgs import Bool, DiagnosticStatus, clock
from handover_live.ur import state_fields, state_status, trajectory_points

log = logging.getLogger("bench_wire_tick")
NS = 1_700_000_000_123_456_789  # a wall-clock stamp
Q = [0.1, -1.9, 1.9, -1.57, -1.57, 0.2]
QD = [0.01, -0.02, 0.03, -0.04, 0.05, 0.06]
BODY = np.arange(18.0).reshape(6, 3)


def per_call_us(fn: Callable[[], object], calls: int, rounds: int) -> float:
    times = []
    for _ in range(rounds):
        t0 = time.thread_time_ns()
        for _ in range(calls):
            fn()
        times.append((time.thread_time_ns() - t0) / calls / 1e3)
    return statistics.median(times)


def codec_cases() -> list[tuple[str, Callable[[], object], Callable[[], object]]]:
    """(what, the general way, the loop's way): each pair checked to agree."""
    pts = trajectory_points(Q, QD, 0.002, 0.008, 0.004)
    js = cdr.encode_joint_state(UR_JOINT_NAMES, Q, QD, NS)
    traj = cdr.encode_joint_trajectory(UR_JOINT_NAMES, pts, NS)
    fields = state_fields("approach", 0.8312, 0.1234, "", 3, False)
    status = state_status(fields).serialize()
    q, qd = np.array(Q), np.array(QD)
    js_in, traj_in = fixed.JointStateDecoder(), fixed.JointTrajectoryDecoder()
    js_out = fixed.JointStateEncoder(UR_JOINT_NAMES)
    traj_out = fixed.JointTrajectoryEncoder(UR_JOINT_NAMES, len(pts))
    vel_out = fixed.Float64ArrayEncoder(6)
    wrench_out = fixed.SixDoublesEncoder("tool0")
    hand_out = fixed.SixDoublesEncoder("base", pose=True)
    body_out = fixed.PoseArrayEncoder("base", len(BODY))
    return [
        (
            "node: joint state read",
            lambda: cdr.decode_joint_state(js),
            lambda: js_in.decode(js),
        ),
        (
            "node: trajectory command written",
            lambda: cdr.encode_joint_trajectory(UR_JOINT_NAMES, pts, NS),
            lambda: traj_out.encode(pts, NS),
        ),
        (
            "node: velocity command written",
            lambda: cdr.encode_float64_multi_array(QD),
            lambda: vel_out.encode(QD),
        ),
        (
            "cell: joint state written",
            lambda: cdr.encode_joint_state(UR_JOINT_NAMES, q.tolist(), qd.tolist(), NS),
            lambda: js_out.encode(q.tolist(), qd.tolist(), NS),
        ),
        (
            "cell: wrench written",
            lambda: cdr.encode_wrench_stamped(qd.tolist(), NS, "tool0"),
            lambda: wrench_out.encode(qd.tolist(), NS),
        ),
        (
            "cell: hand pose written",
            lambda: cdr.encode_pose_stamped(q[:3].tolist(), NS, "base"),
            lambda: hand_out.encode([*q[:3].tolist(), 0.0, 0.0, 0.0, 1.0], NS),
        ),
        (
            "cell: body points written",
            lambda: cdr.encode_pose_array(BODY.tolist(), NS, "base"),
            lambda: body_out.encode(BODY.tolist(), NS),
        ),
        ("cell: /clock written", lambda: clock(NS).serialize(), lambda: fixed.encode_clock(NS)),
        ("cell: grasp written", lambda: Bool(True).serialize(), lambda: fixed.BOOL_TRUE),
        (
            "cell: trajectory command read",
            lambda: cdr.decode_joint_trajectory(traj),
            lambda: traj_in.decode(traj),
        ),
        (
            "cell: node's state read",
            lambda: _status_of(DiagnosticStatus.deserialize(status)),
            lambda: cdr.decode_diagnostic_status(status),
        ),
    ]


def _status_of(msg: DiagnosticStatus) -> tuple[object, ...]:
    pairs = [(kv.key, kv.value) for kv in msg.values]
    return msg.level, msg.name, msg.message, msg.hardware_id, pairs


def mcap_case(folder: Path) -> tuple[Callable[[], object], Callable[[], object], list]:
    """The node's MCAP tick: live, and collected for the writer process."""
    wrench, hand, t = (0.5,) * 6, np.array([0.9, 0.3, 0.4]), [1.7e9]
    live = EpisodeMcap(folder / "live.mcap", t0_ns=0).__enter__()
    stream = McapStream(folder / "stream.mcap", t0_ns=0).__enter__()

    def tick(w: EpisodeMcap | McapStream, arrays: bool) -> None:
        t[0] += 0.002
        if arrays:  # as the node gave them to EpisodeMcap
            w.tick(t[0], np.array(wrench), np.array(Q), np.array(QD), False, hand)
        else:
            w.tick(t[0], wrench, Q, QD, False, hand)

    return lambda: tick(live, True), lambda: tick(stream, False), [live, stream]


def arg_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--calls", type=int, default=20000, help="calls a round")
    ap.add_argument("--rounds", type=int, default=3, help="rounds; their median is printed")
    return ap


def main() -> None:
    args = arg_parser().parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    rows = []
    for what, general, loop in codec_cases():
        assert general() == loop(), what
        rows.append(
            (
                what,
                per_call_us(general, args.calls, args.rounds),
                per_call_us(loop, args.calls, args.rounds),
            )
        )
    with tempfile.TemporaryDirectory() as tmp:
        live, stream, writers = mcap_case(Path(tmp))
        n = args.calls // 4
        rows.append(
            (
                "node: MCAP tick",
                per_call_us(live, n, args.rounds),
                per_call_us(stream, n, args.rounds),
            )
        )
        for w in writers:
            w.__exit__(None, None, None)
    print("| per tick | the general way (us) | the loop's way (us) |\n|---|---|---|")
    for what, a, b in rows:
        print(f"| {what} | {a:.2f} | {b:.2f} |")


if __name__ == "__main__":
    main()
