"""The release detectors' commands: `train`, `eval`, `report`."""

from __future__ import annotations

import sys
from pathlib import Path

import typer

from handover_cli.common import device_option, handle_errors, log, named_paths


@handle_errors
def train_cmd(
    data: Path = typer.Option(..., "--data", help="Episode store to train on."),
    config: Path | None = typer.Option(
        None,
        "--config",
        help="Training config YAML, e.g. configs/gbt.yaml, configs/paper.yaml "
        "[the default detector, lstm-cpu: configs/cpu.yaml's train section].",
    ),
    out: Path = typer.Option(..., "--out", help="Artifact folder to write (atomically)."),
    seed: int = typer.Option(0, "--seed", help="Seeds the split, sampling, augmentation."),
    section: str | None = typer.Option(
        None,
        "--section",
        help="Top-level key of the YAML that holds the training config (params files).",
    ),
    device: str = device_option(),
) -> None:
    """Train a release detector: artifact, train_metrics.json, training_curve.png in OUT."""
    from handover_ml import distributed
    from handover_ml.device import resolve_device
    from handover_ml.store import read_store
    from handover_ml.train import default_train_config, load_train_config, train, write_training

    if config is None and section is not None:
        raise typer.BadParameter("--section needs --config", param_hint="--section")
    # Config errors before any work.
    cfg = default_train_config() if config is None else load_train_config(config, section)
    torch_device = resolve_device(device)
    store = read_store(data)
    ctx = distributed.init_from_env()  # torchrun: one process of a DDP group
    try:
        show = sys.stderr.isatty() and ctx.is_main
        result = train(store, cfg, seed=seed, progress=show, device=torch_device)
    finally:
        distributed.shutdown(ctx)
    if not ctx.is_main:
        return
    write_training(result, out)
    log.info("wrote %s: %s, threshold %.4f", out, cfg.name, result.spec.threshold)


@handle_errors
def eval_cmd(
    detector: list[str] = typer.Option(
        ...,
        "--detector",
        help="Artifact folder or built-in name (fz-threshold, force-threshold); repeatable.",
    ),
    data: Path = typer.Option(..., "--data", help="Episode store to evaluate on."),
    out: Path = typer.Option(..., "--out", help="Folder for metrics.json, events.csv, plots."),
    inject_impacts: Path | None = typer.Option(
        None,
        "--inject-impacts",
        help="Episode store "
        "whose disturbance episodes give the impacts "
        "added, one per handover, before the pull.",
    ),
    seed: int = typer.Option(0, "--seed", help="Seeds the impact choice and placement."),
    early_tol: int = typer.Option(
        250,
        "--early-tol",
        min=0,
        help="Readings a release may precede the label window and still be on time.",
    ),
    include_training: bool = typer.Option(
        False, "--include-training", help="Also score episodes the detector was trained on."
    ),
    device: str = device_option(),
) -> None:
    """Evaluate detectors on a store: window metrics, release events, plots."""
    from handover_ml.augment import ImpactConfig, store_impacts
    from handover_ml.detector import Detector
    from handover_ml.device import resolve_device
    from handover_ml.evaluate import evaluate, write_evaluation
    from handover_ml.events import outcome_lines
    from handover_ml.store import read_store

    torch_device = resolve_device(device)
    dets = [Detector.load(d, device=torch_device) for d in detector]
    store = read_store(data)
    impacts = None
    if inject_impacts is not None:
        impacts = store_impacts(read_store(inject_impacts), ImpactConfig())
    result = evaluate(
        dets,
        store,
        impacts=impacts,
        seed=seed,
        early_tol=early_tol,
        exclude_training=not include_training,
        progress=sys.stderr.isatty(),
    )
    write_evaluation(result, out)
    for line in outcome_lines(result.metrics):
        log.info("%s", line)


@handle_errors
def report(
    out: Path = typer.Option(..., "--out", help="HTML file to write."),
    store: list[str] = typer.Option(
        None, "--store", help="NAME=STORE, repeatable: dataset summary rows."
    ),
    train: list[str] = typer.Option(
        None, "--train", help="NAME=ARTIFACT, repeatable: training metrics and curves."
    ),
    eval_dir: list[str] = typer.Option(
        None,
        "--eval",
        help="NAME=DIR of `handover-ml eval`, repeatable: detector comparison and load curves.",
    ),
    replay: list[str] = typer.Option(
        None,
        "--replay",
        help="NAME=DIR of `handover-ml replay`, repeatable: closed-loop outcomes, ISO check.",
    ),
    title: str = typer.Option("handover-ml study report", "--title", help="Page title."),
    summary_md: Path | None = typer.Option(
        None,
        "--summary-md",
        help="Also write the headline tables as Markdown, with the machine and date "
        "(`make results` copies them into the README).",
    ),
) -> None:
    """Write the self-contained HTML study report (plots embedded)."""
    import datetime

    from handover_ml.report import (
        ReportInputs,
        build_report,
        machine_description,
        results_markdown,
        results_tables,
    )

    inputs = ReportInputs(
        stores=named_paths(store, "--store"),
        train=named_paths(train, "--train"),
        evals=named_paths(eval_dir, "--eval"),
        replays=named_paths(replay, "--replay"),
        title=title,
    )
    page = build_report(inputs)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(page)
    log.info("wrote %s (%.0f kB)", out, len(page) / 1e3)
    if summary_md is not None:
        today = datetime.datetime.now(datetime.timezone.utc).date().isoformat()
        text = results_markdown(results_tables(inputs), machine_description(), today)
        summary_md.parent.mkdir(parents=True, exist_ok=True)
        summary_md.write_text(text)
        log.info("wrote %s", summary_md)
