"""`control` in its own process against `sim-cell` in lockstep, with the faults that stop
the arm: the same outcomes and time to a zero command as `replay`."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from controller.config import ControllerConfig
from handover_closed_loop.faults import fault_plan
from handover_closed_loop.runner import run_closed_loop
from handover_live.sim_cell import sim_cell
from handover_ml.detector import Detector
from tests.helpers.dds import domain_block
from tests.helpers.wire import REPLAY, SEEDS, cell, control_node

DOMAIN = domain_block(1)


def test_the_controllers_watchdogs_stop_the_arm_on_the_wire_as_in_replay(
    lstm_artifact: Path, sim: object, tmp_path: Path
) -> None:
    """The wrench stops, the hand is lost: the same outcomes and time to a zero command."""
    plan = fault_plan(("ft_stall", "tracking_loss"), 1.0, SEEDS[0], 2)
    det = Detector.load(lstm_artifact)
    ref = run_closed_loop(
        ControllerConfig(), REPLAY, sim, det, "d", 2, SEEDS[0], True, None, faults=plan
    ).results
    domain = DOMAIN
    with control_node(lstm_artifact, domain, tmp_path, "--command-interface", "velocity"):
        run = sim_cell(
            ControllerConfig(),
            REPLAY,
            sim,
            cell(domain, "velocity"),
            2,
            SEEDS[0],
            True,
            None,
            faults=plan,
        )
    for got, want in zip(run.results, ref, strict=True):
        assert got.fault == want.fault
        assert got.outcome == want.outcome
        np.testing.assert_array_equal(got.release_s, want.release_s)
        assert got.stop_ms == want.stop_ms and not math.isnan(got.stop_ms)
