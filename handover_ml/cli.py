"""The `handover-ml` command line: parse, load config, call the stage, report.

Thin by design: every command calls one stage function that the tests and `dvc.yaml`
call too. Our own errors become a one-line message and exit status 2; anything else
is a bug and keeps its traceback.
"""

from __future__ import annotations

import functools
import logging
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, TypeVar

import typer

from handover_core.config import load_section, with_overrides
from handover_core.errors import HandoverError

log = logging.getLogger("handover_ml")

app = typer.Typer(
    name="handover-ml",
    help=(
        "Robot-to-human blind handover: ingest wrist force/torque logs, train and "
        "evaluate release detectors, simulate handovers and replay the controller."
    ),
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    # Help texts are plain text: they write defaults and topics in brackets
    # (`[/ft_sensor/wrench]`), which rich markup would read as tags.
    rich_markup_mode=None,
)

F = TypeVar("F", bound=Callable[..., Any])


def handle_errors(fn: F) -> F:
    """Turn the project's errors into `error: <message>` on stderr and exit status 2."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except HandoverError as err:
            typer.echo(f"error: {err}", err=True)
            raise typer.Exit(code=2) from None

    return wrapper  # type: ignore[return-value]


def _given(**options: Any) -> dict[str, Any]:
    """The options given on the command line (not None), for a nested config section."""
    return {k: v for k, v in options.items() if v is not None}


def _seconds(ms: float | None) -> float | None:
    """An option given in ms, for a config key in s (None: not given)."""
    return None if ms is None else ms / 1e3


def _device_option() -> Any:
    return typer.Option("cpu", "--device", help="auto|cpu|cuda: where torch runs the LSTM [cpu].")


def _print_version(value: bool) -> None:
    if value:
        from handover_ml import __version__

        typer.echo(f"handover-ml {__version__}")
        raise typer.Exit()


@app.callback()
def main(
    version: bool = typer.Option(
        False,
        "--version",
        callback=_print_version,
        is_eager=True,
        help="Print the version and exit.",
    ),
    verbose: bool = typer.Option(False, "--verbose", "-v", help="Log debug messages."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="Log warnings and errors only."),
) -> None:
    """Configure logging for every command."""
    level = logging.DEBUG if verbose else logging.WARNING if quiet else logging.INFO
    logging.basicConfig(
        level=level, format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr, force=True
    )


@app.command()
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
    from handover_core.config import load_section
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


@app.command()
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


@app.command()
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


def _named_paths(values: list[str] | None, option: str) -> dict[str, Path]:
    """`NAME=PATH` (or bare `PATH`, named after its folder) → {name: path}."""
    from handover_core.errors import ConfigError

    out: dict[str, Path] = {}
    for v in values or []:
        name, sep, path = v.partition("=")
        if not sep:
            name, path = Path(v).name, v
        if not name or not path:
            raise ConfigError(f"{option} {v!r}: expected NAME=PATH")
        out[name] = Path(path)
    return out


@app.command()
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
        stores=_named_paths(store, "--store"),
        train=_named_paths(train, "--train"),
        evals=_named_paths(eval_dir, "--eval"),
        replays=_named_paths(replay, "--replay"),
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


@app.command()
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


@app.command("train")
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
    device: str = _device_option(),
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


@app.command("eval")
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
    device: str = _device_option(),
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


@app.command()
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


def _parse_pairs(detectors: Sequence[str], controllers: Sequence[str]) -> list[tuple[str, str]]:
    """`replay`'s (controller, detector) runs: equal-length lists pair up, a single value
    broadcasts."""
    from handover_core.errors import ConfigError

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


@app.command()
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
    device: str = _device_option(),
) -> None:
    """Run the handover controller against the simulated person, or a detector on a log."""
    from controller.config import load_controller_config
    from handover_closed_loop.config import load_replay_config
    from handover_closed_loop.faults import FaultConfig, parse_faults
    from handover_closed_loop.runner import replay_closed_loop
    from handover_ml.device import resolve_device
    from handover_ml.open_loop import run_open_loop

    torch_device = resolve_device(device)
    fault_names = None if faults is None else parse_faults(faults)
    fault_cfg = load_section(FaultConfig, config, "faults")
    ctrl_cfg = load_controller_config(config)
    replay_cfg = load_replay_config(config)
    replay_cfg = with_overrides(replay_cfg, workers=workers)
    pairs = _parse_pairs(detector, controller)
    if log_path is not None:
        from handover_ml.detector import Detector

        for _, name in pairs:
            run_out = out if len(pairs) == 1 else out / Path(name).name
            rows = run_open_loop(Detector.load(name, device=torch_device), log_path, run_out)
            released = sum(r.release_index is not None for r in rows)
            log.info("%s on %s: %d episodes, %d released", name, log_path, len(rows), released)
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


@app.command()
@handle_errors
def serve(
    detector: str = typer.Option(
        ..., "--detector", help="Artifact folder or fz-threshold / force-threshold."
    ),
    wrench_topic: str | None = typer.Option(
        None, "--wrench-topic", help="geometry_msgs/WrenchStamped input [/ft_sensor/wrench]."
    ),
    start_topic: str | None = typer.Option(
        None, "--start-topic", help="std_msgs/Empty or Bool: a handover starts [/handover/start]."
    ),
    release_topic: str | None = typer.Option(
        None, "--release-topic", help="std_msgs/Bool true: open the gripper [/gripper/release]."
    ),
    probability_topic: str | None = typer.Option(
        None, "--probability-topic", help="std_msgs/Float64 score per decision [/handover/p_open]."
    ),
    domain_id: int | None = typer.Option(None, "--domain-id", help="ROS_DOMAIN_ID [0]."),
    qos: str | None = typer.Option(
        None, "--qos", help="reliable|sensor-data, for the wrench and score topics [reliable]."
    ),
    max_age_ms: float | None = typer.Option(
        None, "--max-age-ms", help="No reading for this long: stale, no release until a start [10]."
    ),
    max_stamp_gap_ms: float | None = typer.Option(
        None, "--max-stamp-gap-ms", help="Header stamps further apart: readings lost [10]."
    ),
    max_handovers: int | None = typer.Option(
        None, "--max-handovers", help="Stop after this many handovers [run until Ctrl-C]."
    ),
    events_out: Path | None = typer.Option(
        None, "--events-out", help="JSON lines: start, release (reading, stamp_ns, latency_us)."
    ),
    config: Path | None = typer.Option(None, "--config", help="YAML with a `serve` section."),
    device: str = _device_option(),
) -> None:
    """Run a release detector as a ROS 2 node over DDS (no ROS installation needed)."""
    from handover_live.config_serve import ServeConfig
    from handover_live.serve import serve as run_serve
    from handover_ml.detector import Detector
    from handover_ml.device import resolve_device

    cfg = load_section(ServeConfig, config, "serve")
    topics = _given(
        wrench=wrench_topic, start=start_topic, release=release_topic, probability=probability_topic
    )
    node = _given(max_age_s=_seconds(max_age_ms), max_stamp_gap_s=_seconds(max_stamp_gap_ms))
    cfg = with_overrides(
        cfg,
        topics=(cfg.topics.model_dump() | topics) if topics else None,
        node=(cfg.node.model_dump() | node) if node else None,
        domain_id=domain_id,
        qos=qos,
        max_handovers=max_handovers,
    )
    det = Detector.load(detector, device=resolve_device(device))
    summary = run_serve(det, cfg, events_out, progress=sys.stderr.isatty())
    typer.echo(
        f"{summary.handovers} handovers, {summary.releases} releases, {summary.readings} readings"
    )


_INTERFACE_HELP = "trajectory (scaled_joint_trajectory_controller) or velocity [trajectory]."


@app.command()
@handle_errors
def control(
    detector: str = typer.Option(
        ..., "--detector", help="Artifact folder or fz-threshold / force-threshold."
    ),
    config: Path | None = typer.Option(
        None, "--config", help="YAML with `controller` and `control` sections."
    ),
    command_interface: str | None = typer.Option(None, "--command-interface", help=_INTERFACE_HELP),
    joint_states_topic: str | None = typer.Option(
        None, "--joint-states-topic", help="sensor_msgs/JointState [/joint_states]."
    ),
    wrench_topic: str | None = typer.Option(
        None,
        "--wrench-topic",
        help="geometry_msgs/WrenchStamped [/force_torque_sensor_broadcaster/wrench].",
    ),
    hand_topic: str | None = typer.Option(
        None, "--hand-topic", help="geometry_msgs/PoseStamped, base frame [/hand/pose]."
    ),
    body_topic: str | None = typer.Option(
        None,
        "--body-topic",
        help="geometry_msgs/PoseArray, the other tracked points [/person/points].",
    ),
    start_topic: str | None = typer.Option(
        None, "--start-topic", help="std_msgs/Empty or Bool: a handover starts [/handover/start]."
    ),
    command_topic: str | None = typer.Option(
        None, "--command-topic", help="[the interface's controller topic]."
    ),
    release_topic: str | None = typer.Option(
        None, "--release-topic", help="std_msgs/Bool true: open the gripper [/gripper/release]."
    ),
    state_topic: str | None = typer.Option(
        None, "--state-topic", help="diagnostic_msgs/DiagnosticStatus [/handover/state]."
    ),
    grasp_topic: str | None = typer.Option(
        None, "--grasp-topic", help="std_msgs/Bool grasp signal: release only while true."
    ),
    tool_topic: str | None = typer.Option(
        None, "--tool-topic", help="std_msgs/String tool description, latched [/handover/tool]."
    ),
    domain_id: int | None = typer.Option(None, "--domain-id", help="ROS_DOMAIN_ID [0]."),
    max_handovers: int | None = typer.Option(
        None, "--max-handovers", help="Stop after this many handovers [run until Ctrl-C]."
    ),
    events_out: Path | None = typer.Option(
        None, "--events-out", help="JSON lines: start, release, end, joint-state timeouts."
    ),
    mcap: Path | None = typer.Option(None, "--mcap", help="Record what the node saw and sent."),
    device: str = _device_option(),
) -> None:
    """Run the handover controller as a ROS 2 node on a UR arm's topics."""
    from controller.config import load_controller_config
    from handover_live.config_control import ControlConfig
    from handover_live.control import control as run_control
    from handover_ml.detector import Detector
    from handover_ml.device import resolve_device

    cfg = load_section(ControlConfig, config, "control")
    topics = _given(
        joint_states=joint_states_topic,
        wrench=wrench_topic,
        hand=hand_topic,
        body=body_topic,
        start=start_topic,
        command=command_topic,
        release=release_topic,
        state=state_topic,
        grasp=grasp_topic,
        tool=tool_topic,
    )
    cfg = with_overrides(
        cfg,
        topics=(cfg.topics.model_dump() | topics) if topics else None,
        command_interface=command_interface,
        domain_id=domain_id,
        max_handovers=max_handovers,
    )
    ctrl_cfg = load_controller_config(config)
    det = Detector.load(detector, device=resolve_device(device))
    summary = run_control(det, ctrl_cfg, cfg, events_out, mcap, progress=sys.stderr.isatty())
    typer.echo(
        f"{summary.handovers} handovers, {summary.releases} releases, {summary.ticks} ticks "
        f"({summary.skipped_ticks} skipped, {summary.timeouts} joint-state timeouts)"
    )


@app.command("sim-cell")
@handle_errors
def sim_cell(
    episodes: int = typer.Option(6, "--episodes", help="Handovers to run."),
    seed: int = typer.Option(0, "--seed", help="Episode i is the simulator's (seed, i)."),
    impacts: bool = typer.Option(False, "--impacts", help="Impacts in every handover."),
    faults: str | None = typer.Option(
        None, "--faults", help="all or NAME[,NAME...]: one seeded fault per episode."
    ),
    lockstep: bool = typer.Option(
        False, "--lockstep", help="Step when the command arrives; simulated time on /clock."
    ),
    command_interface: str | None = typer.Option(None, "--command-interface", help=_INTERFACE_HELP),
    command_timeout_ms: float | None = typer.Option(
        None, "--command-timeout-ms", help="Velocity interface: zero after this long [none]."
    ),
    grasp_signal: bool = typer.Option(
        False, "--grasp-signal", help="Publish the simulated hand's grasp (std_msgs/Bool)."
    ),
    out: Path | None = typer.Option(
        None, "--out", help="episodes.csv, summary.json and MCAP files here."
    ),
    domain_id: int | None = typer.Option(None, "--domain-id", help="ROS_DOMAIN_ID [0]."),
    joint_states_topic: str | None = typer.Option(None, "--joint-states-topic"),
    wrench_topic: str | None = typer.Option(None, "--wrench-topic"),
    hand_topic: str | None = typer.Option(None, "--hand-topic"),
    command_topic: str | None = typer.Option(None, "--command-topic"),
    release_topic: str | None = typer.Option(None, "--release-topic"),
    state_topic: str | None = typer.Option(None, "--state-topic"),
    grasp_topic: str | None = typer.Option(None, "--grasp-topic"),
    config: Path | None = typer.Option(
        None, "--config", help="YAML with `controller`, `replay`, `faults`, `sim_cell` sections."
    ),
    sim_config: Path | None = typer.Option(None, "--sim-config", help="Simulator YAML."),
) -> None:
    """Run the simulated cell (UR10e, gripper, wrist sensor, person) on the UR topics."""
    from controller.config import load_controller_config
    from handover_closed_loop.config import load_replay_config
    from handover_closed_loop.faults import FAULT_NAMES, FaultConfig, fault_plan, parse_faults
    from handover_live.sim_cell import CONTROLLER_FAULTS, SimCellConfig
    from handover_live.sim_cell import sim_cell as run_cell
    from sim_generator.config import load_sim_config

    cfg = load_section(SimCellConfig, config, "sim_cell")
    topics = _given(
        joint_states=joint_states_topic,
        wrench=wrench_topic,
        hand=hand_topic,
        command=command_topic,
        release=release_topic,
        state=state_topic,
        grasp=grasp_topic,
    )
    cfg = with_overrides(
        cfg,
        topics=(cfg.topics.model_dump() | topics) if topics else None,
        command_interface=command_interface,
        command_timeout_ms=command_timeout_ms,
        lockstep=lockstep or None,
        grasp_signal=grasp_signal or None,
        domain_id=domain_id,
    )
    plan = None
    if faults is not None:
        names = (
            tuple(n for n in FAULT_NAMES if n not in CONTROLLER_FAULTS)
            if faults == "all"
            else parse_faults(faults)
        )
        plan = fault_plan(names, 1.0, seed, episodes)
    run = run_cell(
        load_controller_config(config),
        load_replay_config(config),
        load_sim_config(sim_config),
        cfg,
        episodes,
        seed,
        impacts,
        out,
        faults=plan,
        fault_cfg=load_section(FaultConfig, config, "faults"),
        progress=sys.stderr.isatty(),
    )
    s = run.summary
    w = s["wire"]
    typer.echo(
        f"{s['episodes']} episodes: {s['success']} success, {s['failures']} failures, "
        f"{s['iso_violations']} ISO violations; {w['missed_ticks']} missed ticks of "
        f"{w['ticks']}, command latency p99 {w['latency_p99_us_max']:.0f} us (worst episode)"
    )


@app.command()
@handle_errors
def play(
    sources: list[Path] = typer.Argument(
        ..., help="Recordings or bags (anything `ingest` reads) or episode stores."
    ),
    episode: list[str] = typer.Option(
        [], "--episode", help="Play only these episode ids, in this order (repeatable)."
    ),
    rate_factor: float | None = typer.Option(
        None, "--rate-factor", help="1: the recording's rate; 2: twice as fast [1.0]."
    ),
    wrench_topic: str | None = typer.Option(
        None, "--wrench-topic", help="geometry_msgs/WrenchStamped output [/ft_sensor/wrench]."
    ),
    start_topic: str | None = typer.Option(
        None, "--start-topic", help="Start message before each handover [/handover/start]."
    ),
    start_type: str | None = typer.Option(
        None, "--start-type", help="empty|bool: std_msgs/Empty or Bool true [empty]."
    ),
    domain_id: int | None = typer.Option(None, "--domain-id", help="ROS_DOMAIN_ID [0]."),
    qos: str | None = typer.Option(None, "--qos", help="reliable|sensor-data [reliable]."),
    gap_s: float | None = typer.Option(
        None, "--gap-s", help="Silence after each handover, in seconds [1.0]."
    ),
    config: Path | None = typer.Option(None, "--config", help="YAML with a `play` section."),
) -> None:
    """Publish recordings as a ROS 2 FT driver would, a start message before each handover."""
    from handover_live.play import PlayConfig, load_episodes
    from handover_live.play import play as run_play

    cfg = load_section(PlayConfig, config, "play")
    topics = _given(wrench=wrench_topic, start=start_topic)
    cfg = with_overrides(
        cfg,
        topics=(cfg.topics.model_dump() | topics) if topics else None,
        rate_factor=rate_factor,
        start_type=start_type,
        domain_id=domain_id,
        qos=qos,
        gap_s=gap_s,
    )
    episodes = load_episodes(sources, episode)
    summary = run_play(episodes, cfg, progress=sys.stderr.isatty())
    typer.echo(
        f"played {summary.handovers} handovers, {summary.readings} readings in "
        f"{summary.wall_s:.1f} s ({summary.late_readings} late)"
    )


if __name__ == "__main__":  # `python -m handover_ml.cli`, as torchrun runs it
    app()
