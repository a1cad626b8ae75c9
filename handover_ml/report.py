"""The study report: one self-contained HTML page (plots embedded as base64 PNG).

`build_report(inputs)` reads what the pipeline stages wrote (episode stores, training
artifacts, evaluation and replay folders) and lays out: the headline results
(`results_tables`, also written as Markdown by `results_markdown` for the README), the
dataset summary, training
curves, the detector comparison (window and event level, clean and with impacts),
example load curves with release marks, the closed-loop outcomes beside the paper's
(2/60 failures for the compliant controller with the LSTM, 16/60 for PD + force
threshold; Ferrari et al., Sec. VI-B) and the ISO/TS 15066 check.
"""

from __future__ import annotations

import base64
import html
import json
import os
import platform
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from handover_core.errors import StoreError
from handover_ml import __version__
from handover_ml.config import WindowConfig
from handover_ml.store import read_store
from handover_ml.summary import summarize_store

# Ferrari, Pupa, Secchi, Sec. VI-B ("Handover Fails"): failures out of 60 handovers.
PAPER_FAILURES = {"compliant + LSTM (paper)": (2, 60), "PD + force threshold (paper)": (16, 60)}

EVENT_COLUMNS = (
    ("on_time_rate", "on time"),
    ("premature_rate", "premature"),
    ("missed_rate", "missed"),
    ("false_release", "false releases"),
    ("latency_ms_median", "latency median (ms)"),
)
WINDOW_COLUMNS = (
    ("accuracy", "accuracy"),
    ("precision", "precision"),
    ("recall", "recall"),
    ("f1", "F1"),
    ("roc_auc", "ROC-AUC"),
)


@dataclass(frozen=True)
class ReportInputs:
    """Named folders written by the pipeline stages."""

    stores: Mapping[str, Path] = field(default_factory=dict)
    train: Mapping[str, Path] = field(default_factory=dict)
    evals: Mapping[str, Path] = field(default_factory=dict)
    replays: Mapping[str, Path] = field(default_factory=dict)
    title: str = "handover-ml study report"


def _read_json(path: Path) -> dict[str, Any]:
    try:
        return json.loads(Path(path).read_text())
    except (OSError, ValueError) as err:
        raise StoreError(f"{path}: cannot read report input ({err})") from None


def _img(path: Path, alt: str) -> str:
    data = base64.b64encode(Path(path).read_bytes()).decode()
    return (
        f'<figure><img alt="{html.escape(alt)}" src="data:image/png;base64,{data}">'
        f"<figcaption>{html.escape(alt)}</figcaption></figure>"
    )


def _fmt(v: Any, pct: bool = False) -> str:
    if v is None:
        return "–"
    if isinstance(v, float):
        return f"{100 * v:.1f}%" if pct else f"{v:.3g}" if abs(v) < 1000 else f"{v:.0f}"
    return html.escape(str(v))


def _table(header: list[str], rows: list[list[str]]) -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{c}</td>" for c in r) + "</tr>" for r in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


Table = tuple[str, list[str], list[list[str]]]  # caption, header, rows of plain text


def _outcome(e: dict[str, Any]) -> str:
    return f"{e['on_time']} / {e['premature']} / {e['missed']}"


def results_tables(inputs: ReportInputs) -> list[Table]:
    """The headline: each evaluation's detectors (release outcomes per condition) and
    the closed-loop runs beside the paper's failures."""
    tables: list[Table] = []
    for run, path in inputs.evals.items():
        m = _read_json(Path(path) / "metrics.json")
        conds: list[str] = []
        rows, n_hand, n_dist = [], 0, 0
        for det, dm in m.get("detectors", {}).items():
            cells = {
                c: cm["events"] for c, cm in dm.items() if isinstance(cm, dict) and "events" in cm
            }
            conds = conds or list(cells)
            clean = cells.get("clean", next(iter(cells.values())))
            n_hand, n_dist = clean["handover_episodes"], clean["disturbance_episodes"]
            fr = f"{clean['false_release']}/{n_dist}" if n_dist else "–"
            rows.append([det, *[_outcome(cells[c]) for c in conds], fr])
        caption = f"{run}: release on time / premature / missed, of {n_hand} handovers"
        header = ["detector", *conds, "false releases (disturbance)"]
        tables.append((caption, header, rows))
    if inputs.replays:
        rows = []
        n_eps = set()
        for run, path in inputs.replays.items():
            sm = _read_json(Path(path) / "summary.json")
            n = int(sm["episodes"])
            n_eps.add(n)
            fails = int(sm.get("failures", n - int(sm["success"])))
            rows.append([run, f"{fails}/{n}", str(sm["iso_violations"])])
        for name, (f, n) in PAPER_FAILURES.items():
            rows.append([name, f"{f}/{n}", "–"])
        each = f"{n_eps.pop()} handovers each" if len(n_eps) == 1 else "handovers"
        tables.append(
            (
                f"closed loop ({each}): failures",
                ["run", "failures", "ISO/TS 15066 violations"],
                rows,
            )
        )
    return tables


def machine_description() -> str:
    """OS, architecture, CPU count and model: where a run's figures come from."""
    model = ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = f", {line.split(':', 1)[1].strip()}"
                break
    except OSError:
        pass
    return f"{platform.system()} {platform.machine()}, {os.cpu_count()} CPUs{model}"


def cpu_steal_total() -> tuple[int, int] | None:
    """(steal, all) CPU time in ticks since boot, from /proc/stat's `cpu` line (Linux):
    the time a virtual machine's CPUs were runnable but the hypervisor ran something else
    (proc(5)). None where there is no /proc/stat."""
    try:
        fields = Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]
    except OSError:
        return None
    ticks = [int(x) for x in fields]
    return ticks[7] if len(ticks) > 7 else 0, sum(ticks[:8])


def results_markdown(tables: list[Table], machine: str, date: str) -> str:
    """The headline tables as Markdown, with the machine and date they ran on."""
    out = []
    for caption, header, rows in tables:
        out += [f"**{caption}**", "", "| " + " | ".join(header) + " |"]
        out.append("|" + "---|" * len(header))
        out += ["| " + " | ".join(r) + " |" for r in rows]
        out.append("")
    out.append(f"Generated by the pipeline's `report` stage on {machine}, {date}.")
    return "\n".join(out) + "\n"


def splice_results(readme: str, results: str, name: str = "results") -> str:
    """`readme` with the text between `<!-- name:begin -->` and `<!-- name:end -->`
    replaced by `results`; StoreError when the markers are missing."""
    begin, end = f"<!-- {name}:begin -->", f"<!-- {name}:end -->"
    i, j = readme.find(begin), readme.find(end)
    if i < 0 or j < i:
        raise StoreError(f"README: no {begin} ... {end} markers")
    return readme[: i + len(begin)] + "\n" + results + readme[j:]


def _results_section(inputs: ReportInputs) -> str:
    parts = ["<h2>Results</h2>"]
    for caption, header, rows in results_tables(inputs):
        parts.append(f"<h3>{html.escape(caption)}</h3>")
        parts.append(_table(header, [[html.escape(c) for c in r] for r in rows]))
    return "".join(parts)


def _dataset_section(stores: Mapping[str, Path]) -> str:
    rows = []
    for name, path in stores.items():
        store = read_store(path)
        s = summarize_store(store, WindowConfig())
        objects = ", ".join(f"{o} {n}" for o, n in s["objects"].items())
        rows.append(
            [
                html.escape(name),
                str(s["episodes"]),
                str(s["handover"]),
                str(s["disturbance"]),
                html.escape(objects),
                f"{s['readings']:,}",
                f"{s['positive_readings']:,}",
                f"{s['duration_s']['total']:.0f}",
                html.escape(str(store.meta.get("producer", ""))),
            ]
        )
    table = _table(
        [
            "store",
            "episodes",
            "handover",
            "disturbance",
            "objects",
            "readings",
            "positive readings",
            "duration (s)",
            "producer",
        ],
        rows,
    )
    return f"<h2>Dataset</h2>{table}"


def _train_section(train: Mapping[str, Path]) -> str:
    """Each detector's own training record: its decision rule and what the rule was
    chosen on, its members' losses, and its training curve where it has one."""
    parts = ["<h2>Training</h2>"]
    for name, path in train.items():
        path = Path(path)
        spec = _read_json(path / "detector.json")
        record = path / "train_metrics.json"
        m = _read_json(record) if record.is_file() else {"metrics": spec.get("metrics", {})}
        metrics = m.get("metrics", {})
        parts.append(f"<h3>{html.escape(name)}</h3>")
        parts.append(
            _table(["", ""], [[html.escape(k), v] for k, v in _summary_rows(spec, metrics)])
        )
        parts.append(_tuning_table(spec, metrics))
        members = metrics.get("members")
        if members:
            rows = [
                [
                    str(j),
                    _fmt(x.get("best_epoch")),
                    _fmt(x.get("train_loss")),
                    _fmt(x.get("train_time_s")),
                ]
                for j, x in enumerate(members)
            ]
            parts.append(_table(["member", "best epoch", "training loss", "time (s)"], rows))
        for png in sorted(path.glob("*.png")):
            parts.append(_img(png, f"{name}: {png.stem.replace('_', ' ')}"))
    return "".join(parts)


def _rule_text(spec: dict[str, Any]) -> str:
    """The decision rule the artifact deploys, in words."""
    kind = spec["detector"]
    if kind == "force-threshold":
        f = spec["force"]
        return f"|F − F0| > {f['tau_n']:.2f} N for {f['hold']} readings"
    if kind == "fz-threshold":
        return f"Fz > {spec['threshold']:.2f} N"
    members = len(spec.get("member_logit_offsets") or []) or 1
    score = "P(open)" if members == 1 else f"P(open) of {members} members' mean logit"
    return f"{score} > {spec['threshold']:.4g} for {spec['hold_decisions']} decisions"


def _summary_rows(spec: dict[str, Any], metrics: dict[str, Any]) -> list[tuple[str, str]]:
    rows = [
        ("detector", html.escape(spec["detector"])),
        ("decision rule", html.escape(_rule_text(spec))),
    ]
    tuning = metrics.get("threshold_tuning") or {}
    if tuning.get("split") == "fixed":
        rows.append(("rule chosen", "fixed in the config (cross-validation's held-out folds)"))
    elif tuning:
        rows.append(
            (
                "rule chosen",
                html.escape(f"tuned on {tuning['episodes']} episodes ({tuning['split']})"),
            )
        )
    elif "tuning" in metrics:
        t = metrics["tuning"]
        rows.append(
            (
                "rule chosen",
                html.escape(
                    f"τ and h tuned on {t['episodes']} training episodes, "
                    f"clean and with {t['impacts']} impacts"
                ),
            )
        )
    for key, label in (
        ("train_windows", "training windows"),
        ("trees", "trees"),
        ("impacts", "impacts cut from its disturbances"),
        ("epochs", "epochs"),
        ("best_epoch", "best epoch"),
        ("train_loss", "training loss (best epoch)"),
        ("device", "device"),
        ("train_time_s", "training time (s)"),
    ):
        if key in metrics:
            rows.append((label, _fmt(metrics[key])))
    return rows


def _tuning_table(spec: dict[str, Any], metrics: dict[str, Any]) -> str:
    """The figures a tuned rule was chosen on: per hold, its threshold and outcomes."""
    force = metrics.get("tuning", {}).get("per_hold")
    if force:
        rows = [
            [h, _fmt(x["tau_n"]), str(x["on_time"]), str(x["premature"])] for h, x in force.items()
        ]
        return _table(["hold (readings)", "τ (N)", "on time", "premature"], rows)
    per_hold = (metrics.get("threshold_tuning") or {}).get("per_hold")
    if not per_hold:
        return ""
    rows = []
    for h, x in per_hold.items():
        for j, y in enumerate(x if isinstance(x, list) else [x]):
            label = h if not isinstance(x, list) else f"{h} (member {j})"
            rows.append([label, _fmt(y["threshold"]), str(y["on_time"]), str(y["premature"])])
    return _table(["hold (decisions)", "threshold", "on time", "premature"], rows)


def _eval_section(evals: Mapping[str, Path]) -> str:
    parts = [
        "<h2>Detector comparison</h2>",
        "<p>Event level: every episode streamed through <code>Detector.push</code> "
        "from its first reading; <em>on time</em> = released no earlier than "
        "<code>early_tol</code> readings before the label window. Window level: "
        "windows of episodes not used for training.</p>",
    ]
    for run, path in evals.items():
        m = _read_json(Path(path) / "metrics.json")
        ev_rows, win_rows = [], []
        for det, dm in m.get("detectors", {}).items():
            for cond, cm in dm.items():
                if not isinstance(cm, dict) or "events" not in cm:
                    continue
                e, w = cm["events"], cm.get("windows", {})
                ev_rows.append(
                    [
                        html.escape(det),
                        html.escape(cond),
                        str(e.get("handover_episodes", "")),
                        *[_fmt(e.get(k), pct=k.endswith("_rate")) for k, _ in EVENT_COLUMNS],
                    ]
                )
                win_rows.append(
                    [
                        html.escape(det),
                        html.escape(cond),
                        str(w.get("windows", "")),
                        *[_fmt(w.get(k)) for k, _ in WINDOW_COLUMNS],
                    ]
                )
        parts.append(f"<h3>{html.escape(run)} (early_tol {m.get('early_tol')} readings)</h3>")
        if "impacts" in m:
            src = ", ".join(m["impacts"]["sources"]) or "–"
            parts.append(
                f"<p>Condition <em>impacts</em>: one of {m['impacts']['count']} impacts cut "
                f"from {html.escape(src)} added to every handover before the pull.</p>"
            )
        parts.append(
            _table(["detector", "condition", "handovers", *[h for _, h in EVENT_COLUMNS]], ev_rows)
        )
        parts.append(
            _table(["detector", "condition", "windows", *[h for _, h in WINDOW_COLUMNS]], win_rows)
        )
        for png in sorted(Path(path).glob("*.png")):
            parts.append(_img(png, f"{run}: {png.stem.replace('_', ' ')}"))
    return "".join(parts)


FAULT_COLUMNS = (
    ("episodes", "episodes"),
    ("success", "success"),
    ("drop", "drop"),
    ("failed_release", "failed release"),
    ("timeout", "timeout"),
    ("abort", "abort"),
    ("releases_during_fault", "releases during the fault"),
    ("releases_without_hand", "releases without the hand"),
    ("iso_violations", "ISO violations"),
    ("max_stop_ms", "longest stop (ms)"),
    ("max_stop_time_ratio", "protective stop: time / T_s"),
    ("max_stop_distance_ratio", "protective stop: distance / S_s"),
)


def _fault_tables(replays: Mapping[str, Path]) -> str:
    """Per run with `--faults`: the outcomes per fault."""
    parts = []
    for run, path in replays.items():
        faults = _read_json(Path(path) / "summary.json").get("faults")
        if not faults:
            continue
        rows = [
            [html.escape(name), *[_fmt(v.get(k)) for k, _ in FAULT_COLUMNS]]
            for name, v in faults.items()
        ]
        parts.append(f"<h3>{html.escape(run)}: faults</h3>")
        parts.append(_table(["fault", *[h for _, h in FAULT_COLUMNS]], rows))
    return "".join(parts)


def _replay_section(replays: Mapping[str, Path]) -> str:
    rows, iso_rows, figs = [], [], []
    for run, path in replays.items():
        s = _read_json(Path(path) / "summary.json")
        n = int(s["episodes"])
        other = int(s.get("timeout", 0)) + int(s.get("abort", 0))
        failures = int(s.get("failures", int(s["drop"]) + int(s["failed_release"]) + other))
        rows.append(
            [
                html.escape(run),
                str(n),
                str(s["success"]),
                str(s["drop"]),
                str(s["failed_release"]),
                str(other),
                f"{failures}/{n}",
                _fmt(float(s.get("realtime_factor", 0.0))),
            ]
        )
        iso_rows.append(
            [
                html.escape(run),
                str(s["iso_violations"]),
                "pass" if int(s["iso_violations"]) == 0 else "FAIL",
            ]
        )
        figs += [
            _img(p, f"{run}: {p.stem.replace('_', ' ')}") for p in sorted(Path(path).glob("*.png"))
        ]
    for name, (f, n) in PAPER_FAILURES.items():
        rows.append([html.escape(name), str(n), str(n - f), "–", "–", "–", f"{f}/{n}", "–"])
    header = ["run", "episodes", "success", "drop", "failed release", "timeout/abort"]
    table = _table([*header, "failures", "real-time factor"], rows)
    table += _fault_tables(replays)
    iso = _table(["run", "speed-limit violations", "ISO/TS 15066 check"], iso_rows)
    return (
        f"<h2>Closed loop</h2>{table}<h2>ISO/TS 15066 check</h2>"
        f"<p>The closed loop's independent monitor, every control tick: the simulator's "
        f"true speed of every robot geom (arm, gripper, held object) towards every geom of "
        f"the person's body against the SSM/PFL limit at that instant, tracked or not; any "
        f"excess is a violation.</p>{iso}" + "".join(figs)
    )


STYLE = """
body{font-family:system-ui,sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222}
table{border-collapse:collapse;margin:.8em 0;font-size:.9em}
th,td{border:1px solid #ccc;padding:.25em .6em;text-align:right}
th{background:#f3f3f3} td:first-child,td:nth-child(2){text-align:left}
img{max-width:100%} figure{margin:1em 0} figcaption{font-size:.8em;color:#666}
"""


def build_report(inputs: ReportInputs) -> str:
    """The report as one HTML string."""
    sections = []
    if inputs.evals or inputs.replays:
        sections.append(_results_section(inputs))
    if inputs.stores:
        sections.append(_dataset_section(inputs.stores))
    if inputs.train:
        sections.append(_train_section(inputs.train))
    if inputs.evals:
        sections.append(_eval_section(inputs.evals))
    if inputs.replays:
        sections.append(_replay_section(inputs.replays))
    if not sections:
        raise StoreError("nothing to report: give at least one store, artifact, eval or replay")
    return (
        f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(inputs.title)}"
        f"</title><style>{STYLE}</style></head><body><h1>{html.escape(inputs.title)}</h1>"
        f"<p>handover-ml {__version__}</p>{''.join(sections)}</body></html>"
    )
