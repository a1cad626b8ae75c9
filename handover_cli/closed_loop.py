"""`replay`: the controller against the simulated person, or a detector on a log."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import typer

from handover_cli.common import device_option, handle_errors, log, parse_pairs
from handover_core.config import load_section, with_overrides

if TYPE_CHECKING:
    import torch


@handle_errors
def replay(
    detector: list[str] = typer.Option(
        ..., "--detector", help="Artifact folder or fz-threshold / force-threshold (repeatable)."
    ),
    controller: list[str] = typer.Option(
        ["compliant"], "--controller", help="compliant or stiff (repeatable, pairs up)."
    ),
    episodes: int = typer.Option(60, "--episodes", help="Closed-loop episodes per run."),
    seed: int = typer.Option(0, "--seed", help="Episode i is the simulator's (seed, i)."),
    impacts: bool = typer.Option(False, "--impacts", help="Impacts in every handover."),
    out: Path = typer.Option(..., "--out", help="Output folder."),
    log_path: Path | None = typer.Option(
        None, "--log", help="Open loop: stream this recording (CSV folder or bag) instead."
    ),
    config: Path | None = typer.Option(
        None, "--config", help="YAML with `controller` and `replay` sections."
    ),
    sim_config: Path | None = typer.Option(None, "--sim-config", help="Simulator YAML."),
    workers: int | None = typer.Option(
        None, "--workers", help="Episodes side by side in this many processes (replay.workers)."
    ),
    faults: str | None = typer.Option(
        None,
        "--faults",
        help="all or NAME[,NAME...]: one seeded fault per episode (sensor, ticks, tracking, "
        "person, detector, protective stop); the summary counts per fault.",
    ),
    fault_rate: float = typer.Option(
        1.0, "--fault-rate", help="Share of the episodes with a fault (1: every episode)."
    ),
    device: str = device_option(),
) -> None:
    """Run the handover controller against the simulated person, or a detector on a log."""
    from controller.config import load_controller_config
    from handover_closed_loop.config import load_replay_config
    from handover_closed_loop.faults import FaultConfig, parse_faults
    from handover_closed_loop.runner import replay_closed_loop
    from handover_ml.device import resolve_device

    # Every input is checked before either loop starts, the open one included.
    torch_device = resolve_device(device)
    fault_names = None if faults is None else parse_faults(faults)
    fault_cfg = load_section(FaultConfig, config, "faults")
    ctrl_cfg = load_controller_config(config)
    replay_cfg = load_replay_config(config)
    replay_cfg = with_overrides(replay_cfg, workers=workers)
    pairs = parse_pairs(detector, controller)
    if log_path is not None:
        replay_open_loop([name for _, name in pairs], log_path, out, torch_device)
        return
    from sim_generator.config import load_sim_config

    replay_closed_loop(
        pairs,
        ctrl_cfg,
        replay_cfg,
        load_sim_config(sim_config),
        episodes,
        seed,
        impacts,
        out,
        progress=True,
        faults=fault_names,
        fault_rate=fault_rate,
        fault_cfg=fault_cfg,
        device=torch_device,
    )


def replay_open_loop(detectors: list[str], log_path: Path, out: Path, device: torch.device) -> None:
    """`replay --log`: stream one recording through each detector, no controller in the
    loop; a single detector writes into OUT, several each into OUT/<its folder name>."""
    from handover_ml.detector import Detector
    from handover_ml.open_loop import run_open_loop

    for name in detectors:
        run_out = out if len(detectors) == 1 else out / Path(name).name
        rows = run_open_loop(Detector.load(name, device=device), log_path, run_out)
        released = sum(r.release_index is not None for r in rows)
        log.info("%s on %s: %d episodes, %d released", name, log_path, len(rows), released)
