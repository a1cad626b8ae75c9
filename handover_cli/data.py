"""The episode store's commands: `ingest`, `merge`, `split`, `info`."""

from __future__ import annotations

from pathlib import Path

import typer

from handover_cli.common import handle_errors, log
from handover_core.config import load_section, with_overrides


@handle_errors
def ingest(
    sources: list[Path] = typer.Argument(
        ...,
        help="Test folders of the published CSV layout (or their root folder), ROS 1 "
        ".bag files, ROS 2 bag folders (sqlite3 or mcap) and bare .mcap files, in any mix.",
    ),
    out: Path = typer.Option(
        ...,
        "--out",
        help="Episode store folder to write (replaced atomically; left untouched on any error).",
    ),
    config: Path | None = typer.Option(
        None,
        "--config",
        help="YAML file; its `ingest` section and its `window` (or `train.window`) are used.",
    ),
    rate: float | None = typer.Option(None, "--rate", help="Output rate in Hz [500]."),
    max_gap_ms: float | None = typer.Option(
        None, "--max-gap-ms", help="Largest gap between readings inside an episode [20]."
    ),
    time_source: str | None = typer.Option(
        None,
        "--time-source",
        help="header|receive: "
        "stamps from message headers or bag receive "
        "time [header where the type has one].",
    ),
    wrench_topic: str | None = typer.Option(
        None, "--wrench-topic", help="WrenchStamped or Wrench topic [the only one in the bag]."
    ),
    joint_topic: str | None = typer.Option(
        None, "--joint-topic", help="JointState topic for joint velocities [the only one, if any]."
    ),
    release_topic: str | None = typer.Option(
        None,
        "--release-topic",
        help="std_msgs/Bool or std_msgs/Empty topic of the gripper; each opening ends a "
        "handover [none: the end of the bag is the release].",
    ),
    release_min_gap_s: float | None = typer.Option(
        None,
        "--release-min-gap-s",
        help="Quiet time on the release topic after which a repeated true is a new "
        "opening (event topics) [2.0].",
    ),
    open_len: int | None = typer.Option(
        None, "--open-len", help="Readings labelled 1 up to the release [100 = 200 ms at 500 Hz]."
    ),
    object_name: str | None = typer.Option(
        None, "--object", help="Object name for inputs without an episodes.csv table."
    ),
    disturbance: bool = typer.Option(
        False, "--disturbance", help="Mark every input as a disturbance episode (all labels 0)."
    ),
    skip_invalid: bool = typer.Option(
        False,
        "--skip-invalid",
        help="Skip defective inputs (each is listed with its reason) instead of failing.",
    ),
) -> None:
    """Read handover logs into the episode store (samples/episodes parquet + meta.json)."""
    from handover_ml.config import IngestConfig, LabelRule, load_window
    from handover_ml.ingest import ingest as run_ingest
    from handover_ml.store import write_store

    cfg = load_section(IngestConfig, config, "ingest")
    window = load_window(config)
    label = cfg.label if open_len is None else LabelRule(open_len=open_len)
    cfg = with_overrides(
        cfg,
        rate_hz=rate,
        max_gap_ms=max_gap_ms,
        time_source=time_source,
        wrench_topic=wrench_topic,
        joint_topic=joint_topic,
        release_topic=release_topic,
        release_min_gap_s=release_min_gap_s,
        object=object_name,
        disturbance=disturbance or None,
        label=label.model_dump(),
    )
    result = run_ingest(sources, cfg, window, skip_invalid=skip_invalid, progress=True)
    write_store(result.store, out)
    c = result.store.meta["counts"]
    log.info(
        "wrote %s: %d episodes (%d handover, %d disturbance), %d readings, %d positive",
        out,
        c["episodes"],
        c["handover"],
        c["disturbance"],
        c["readings"],
        c["positive"],
    )
    for s in result.skipped:
        typer.echo(f"skipped {s.source}: {s.reason}", err=True)


@handle_errors
def merge(
    stores: list[Path] = typer.Argument(
        ..., help="Episode stores to merge, e.g. the shards of `simulate --shard i/n`."
    ),
    out: Path = typer.Option(..., "--out", help="Merged store folder (written atomically)."),
) -> None:
    """Merge episode stores with the same rate and label rule into one."""
    from handover_ml.store import concat_stores, read_store, write_store

    merged = concat_stores([read_store(s) for s in stores], [str(s) for s in stores])
    write_store(merged, out)
    log.info("wrote %s: %d episodes from %d stores", out, len(merged.episodes), len(stores))


@handle_errors
def split(
    store_dir: Path = typer.Argument(..., help="Episode store to split."),
    out_train: Path = typer.Option(..., "--out-train", help="Store of the training episodes."),
    out_test: Path = typer.Option(..., "--out-test", help="Store of the held-out episodes."),
    test_fraction: float = typer.Option(
        0.2,
        "--test-fraction",
        help="Share of each kind's episodes held out (a lone episode stays in train).",
    ),
    seed: int = typer.Option(0, "--seed", help="Seeds the episode draw."),
    cut_disturbances: bool = typer.Option(
        False,
        "--cut-disturbances",
        help="Cut each disturbance recording between its middle impacts: the first part "
        "trains, the second is held out (its impacts unseen in training).",
    ),
) -> None:
    """Split a store by episode (never by window), stratified by kind, seeded."""
    from handover_ml.split import split_store
    from handover_ml.store import read_store, write_store

    store = read_store(store_dir)
    parts = split_store(store, test_fraction, seed, cut_disturbances)
    split_meta = {
        "of": str(store_dir),
        "seed": seed,
        "test_fraction": test_fraction,
        "cut_disturbances": cut_disturbances,
    }
    for part, out in zip(parts, (out_train, out_test), strict=True):
        meta = {**part.meta, "split": split_meta}
        write_store(type(part)(part.samples, part.episodes, meta), out)
    log.info(
        "%s: %d training, %d held-out episodes",
        store_dir,
        len(parts[0].episodes),
        len(parts[1].episodes),
    )


@handle_errors
def info(
    store_dir: Path = typer.Argument(..., help="Episode store folder."),
    config: Path | None = typer.Option(
        None,
        "--config",
        help="YAML file; its `window` (or `train.window`) sets the windows counted.",
    ),
) -> None:
    """Summarize an episode store: episodes, objects, readings, labels and windows (JSON)."""
    import json

    from handover_ml.config import load_window
    from handover_ml.store import read_store
    from handover_ml.summary import summarize_store

    window = load_window(config)
    typer.echo(json.dumps(summarize_store(read_store(store_dir), window), indent=2))
