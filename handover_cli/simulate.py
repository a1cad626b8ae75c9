"""`simulate`: handovers in MuJoCo into an episode store."""

from __future__ import annotations

from pathlib import Path

import typer

from handover_cli.common import handle_errors, log


@handle_errors
def simulate(
    episodes: int = typer.Option(..., "--episodes", help="Episodes in the whole run."),
    seed: int = typer.Option(..., "--seed", help="Run seed; episode i is seeded by (seed, i)."),
    out: Path = typer.Option(..., "--out", help="Episode store folder to write (atomically)."),
    workers: int = typer.Option(
        1, "--workers", help="Worker processes (the store does not depend on it)."
    ),
    shard: str = typer.Option(
        "0/1",
        "--shard",
        help="i/n: simulate only block i of n of the "
        "run's episodes; `handover-ml merge` joins the shards.",
    ),
    config: Path | None = typer.Option(
        None, "--config", help="YAML file (configs/sim.yaml); its `sim` section, or the whole file."
    ),
    mcap: Path | None = typer.Option(
        None,
        "--mcap",
        help="Also write one ROS 2 MCAP per episode here (disturbances in "
        "disturbances/); `handover-ml ingest` reads them back to the same values.",
    ),
) -> None:
    """Simulate handovers in MuJoCo (UR10e, gripper, FT sensor, a person, impacts)."""
    from handover_ml.store import write_store
    from sim_generator.config import load_sim_config, parse_shard
    from sim_generator.generate import generate_store

    cfg = load_sim_config(config)
    store = generate_store(
        cfg, episodes, seed, parse_shard(shard), workers, progress=True, mcap_dir=mcap
    )
    write_store(store, out)
    c = store.meta["counts"]
    log.info(
        "wrote %s: %d episodes (%d handover, %d disturbance), %d readings",
        out,
        c["episodes"],
        c["handover"],
        c["disturbance"],
        c["readings"],
    )
