"""What the wire tests share: `control` in its own process, the cell's lockstep config."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from handover_closed_loop.config import ReplayConfig
from handover_live.sim_cell import SimCellConfig

CLI = [sys.executable, "-m", "handover_cli"]
REPLAY = ReplayConfig(mcap=False, plot_episodes=0)
SEEDS = (3, 11)
# Two episodes a seed: the second starts from the first's end (the clock's gap, the node's
# reset), and the velocity interface is held to replay bit for bit, so more add nothing.
EPISODES = 2
VELOCITY = "/forward_velocity_controller/commands"


@contextmanager
def control_node(
    detector: Path | str, domain: int, tmp: Path, *extra: str
) -> Iterator[subprocess.Popen]:
    """`handover-ml control` in its own process, ready (its endpoints open)."""
    err = tmp / "control.err"
    cmd = [*CLI, "control", "--detector", str(detector), "--domain-id", str(domain), *extra]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=err.open("w"), text=True)
    deadline = time.monotonic() + 120
    while "controlling" not in err.read_text():
        assert proc.poll() is None and time.monotonic() < deadline, err.read_text()
        time.sleep(0.05)
    try:
        yield proc
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.communicate(timeout=30)
            finally:
                proc.kill()


def cell(domain: int, interface: str, **kw: object) -> SimCellConfig:
    return SimCellConfig(
        domain_id=domain, lockstep=True, command_interface=interface, wait_controller_s=60, **kw
    )


# A person 1 m out along x facing the robot, the right hand held out: the hand, then the
# wrist, elbow, shoulder, head, chest, pelvis behind it (`safety.tracked_points[1:]`).
HAND = [0.9, 0.3, 0.4]
BODY = [
    [0.95, 0.3, 0.4],
    [1.15, 0.3, 0.35],
    [1.35, 0.25, 0.6],
    [1.4, 0.05, 0.85],
    [1.4, 0.05, 0.55],
    [1.4, 0.05, 0.2],
]
