"""The smoke pipeline end to end through DVC: `dvc repro` with configs/smoke.yaml.

Runs every stage of dvc.yaml (simulate → ingest → split → train → eval → replay →
report) in a temporary git workspace holding a copy of the project's code and
pipeline files, then checks that a second `dvc repro` does nothing, that a training
parameter reruns only training and what follows it, and that the README's experiment
commands run there exactly as written.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

COPY = (
    "dvc.yaml",
    "configs",
    "handover_core",
    "handover_ml",
    "sim_generator",
    "controller",
    "handover_robot",
    "handover_closed_loop",
)


GIT_ID = {
    "GIT_AUTHOR_NAME": "pipeline test",
    "GIT_AUTHOR_EMAIL": "test@example.invalid",
    "GIT_COMMITTER_NAME": "pipeline test",
    "GIT_COMMITTER_EMAIL": "test@example.invalid",
}


def _run(ws: Path, args: list[str], path: bool = True) -> str:
    env = {**os.environ, **GIT_ID}
    if path:
        env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"
    res = subprocess.run(args, cwd=ws, env=env, capture_output=True, text=True, timeout=1800)
    assert res.returncode == 0, res.stdout + res.stderr
    return res.stdout + res.stderr


def _dvc(ws: Path, *args: str) -> str:
    return _run(ws, [str(Path(sys.executable).parent / "dvc"), *args])


# Every fifth handover recording of each object's tests (50 of 250) and the
# disturbance recording: the pipeline's stages are the same, at a fifth of their cost.
SMOKE_EVERY = 5


def smoke_recordings(shared: Path, out: Path) -> Path:
    """A recordings root of links into the shared one: its episodes.csv, its
    Disturbances/ and every SMOKE_EVERY-th test folder."""
    out.mkdir()
    table = (shared / "episodes.csv").read_text().splitlines()
    keep = [table[0]] + [
        row for k, row in enumerate(table[1:]) if k % SMOKE_EVERY == 0 or "disturbance" in row
    ]
    (out / "episodes.csv").write_text("\n".join(keep) + "\n")
    for child in shared.iterdir():
        if child.name == "Disturbances" or any(row.startswith(child.name + ",") for row in keep):
            (out / child.name).symlink_to(child)
    return out


@pytest.fixture(scope="module")
def workspace(tmp_path_factory, pytestconfig, shared_data) -> Path:
    root = pytestconfig.rootpath
    ws = tmp_path_factory.mktemp("pipeline")
    for name in COPY:
        src = root / name
        if src.is_dir():
            shutil.copytree(src, ws / name, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            shutil.copy(src, ws / name)
    params = yaml.safe_load((root / "configs" / "smoke.yaml").read_text())
    params["data"]["real"] = str(smoke_recordings(shared_data, ws.parent / "recordings"))
    (ws / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))
    # The tree detector at smoke size too (its stage reads configs/gbt.yaml): its
    # settings but for 20 trees on 500 augmented windows instead of 300 on 20,000, and
    # windows every 50 readings.
    gbt_path = ws / "configs" / "gbt.yaml"
    gbt = yaml.safe_load(gbt_path.read_text())
    gbt["gbt"] |= {"max_iter": 20, "augmented_windows": 500}
    gbt["window"] |= {"stride": 50}  # a fifth of the windows to turn into features
    gbt_path.write_text(yaml.safe_dump(gbt, sort_keys=False))
    shutil.copy(root / ".gitignore", ws / ".gitignore")
    _run(ws, ["git", "init", "-q"])
    _dvc(ws, "init", "-q")
    shutil.copy(root / ".dvcignore", ws / ".dvcignore")
    _run(ws, ["git", "add", "-A"])
    _run(ws, ["git", "commit", "-q", "-m", "workspace"])
    _dvc(ws, "repro")
    return ws


def test_smoke_pipeline_produces_the_report(workspace) -> None:
    page = (workspace / "results" / "report.html").read_text()
    for heading in (
        "Dataset",
        "Training",
        "Detector comparison",
        "Closed loop",
        "ISO/TS 15066 check",
    ):
        assert f"<h2>{heading}</h2>" in page
    assert "<td>real</td><td>51</td><td>50</td><td>1</td>" in page
    assert page.count("data:image/png;base64,") >= 5
    for run in (
        "compliant-lstm",
        "compliant-lstm-sim",
        "stiff-fz-threshold",
        "stiff-force-threshold-sim",
    ):
        summary = yaml.safe_load(
            (workspace / "results" / "replay" / run / "summary.json").read_text()
        )
        assert summary["episodes"] == 1
        assert summary["iso_violations"] == 0
        assert list((workspace / "results" / "replay" / run / "mcap").glob("*.mcap"))


def test_second_repro_does_nothing_and_train_param_reruns_train_onwards(workspace) -> None:
    out = _dvc(workspace, "repro")
    assert "Running stage" not in out
    # Bytecode and compiled kernels written beside a stage's code by a later run (its own
    # or another stage's) are no change of that code (.dvcignore).
    cache = workspace / "controller" / "__pycache__"
    cache.mkdir(exist_ok=True)
    (cache / "safety_kernel.scale_kernel-1.py311.nbi").write_bytes(b"a later run's kernel")
    assert "Running stage" not in _dvc(workspace, "repro")
    params = workspace / "params.yaml"
    original = params.read_text()
    cfg = yaml.safe_load(original)
    cfg["train"]["optim"]["learning_rate"] = cfg["train"]["optim"]["learning_rate"] / 2
    params.write_text(yaml.safe_dump(cfg, sort_keys=False))
    try:
        status = _dvc(workspace, "status")
        changed = {
            line.strip().rstrip(":")
            for line in status.splitlines()
            if line and not line.startswith((" ", "\t"))
        }
        # The simulated detector's section takes `train` as its base but sets its own
        # optimizer: only the real detector retrains.
        assert changed == {"train"}, status
    finally:
        params.write_text(original)


def test_readme_experiment_commands_run_as_written(workspace, pytestconfig) -> None:
    # The README's block after the "experiments" marker, in a shell that has only what a
    # fresh clone has after `make demo` (.venv; no PATH set up by the test).
    readme = (pytestconfig.rootpath / "README.md").read_text()
    block = re.search(r"<!-- experiments -->\n```bash\n(.*?)```", readme, flags=re.S)
    assert block is not None, "README: no experiments block"
    (workspace / ".venv").symlink_to(Path(sys.prefix))
    setting = re.search(r"-S ([\w.]+)=(\S+)", block.group(1))
    assert setting is not None, "README: the experiment sets no parameter"
    key, value = setting.groups()
    out = _run(workspace, ["bash", "-e", "-c", block.group(1)], path=False)
    # The experiment's parameter is applied to the workspace and shown with its value.
    got = yaml.safe_load((workspace / "params.yaml").read_text())
    for part in key.split("."):
        got = got[part]
    assert str(got) == value and key in out and value in out, out
