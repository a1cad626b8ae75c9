"""The command line: the version, the default training config, and a plain `pytest` in
the venv (every documented command parses: tests/test_docs.py)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import tomllib
from typer.testing import CliRunner

from handover_cli.app import app
from handover_ml import __version__
from handover_ml.store import write_store
from handover_ml.train import TrainConfig, default_train_config, load_train_config

runner = CliRunner()


def test_version() -> None:
    r = runner.invoke(app, ["--version"])
    assert r.exit_code == 0 and r.output == f"handover-ml {__version__}\n"


def test_version_is_pyproject_s(pytestconfig) -> None:
    # The installed distribution's version, written only in pyproject.toml.
    with (pytestconfig.rootpath / "pyproject.toml").open("rb") as f:
        assert __version__ == tomllib.load(f)["project"]["version"]


def test_default_train_config_is_the_pipelines(pytestconfig) -> None:
    cpu = load_train_config(pytestconfig.rootpath / "configs" / "cpu.yaml")
    assert default_train_config() == cpu
    assert cpu.name == "lstm-cpu" and cpu.members == 3 and cpu.use_threshold == "fixed"


def test_train_without_config_trains_the_default(monkeypatch, few_store, tmp_path) -> None:
    seen: list[TrainConfig] = []

    def fake_train(store, cfg, seed, progress, device):
        seen.append(cfg)
        raise SystemExit(0)  # the config is what is checked; training is tested elsewhere

    monkeypatch.setattr("handover_ml.train.train", fake_train)
    data = write_store(few_store, tmp_path / "store")
    r = runner.invoke(app, ["train", "--data", str(data), "--out", str(tmp_path / "m")])
    assert r.exit_code == 0, r.output
    assert seen == [default_train_config()]
    r = runner.invoke(
        app, ["train", "--data", str(data), "--out", str(tmp_path / "m"), "--section", "train"]
    )
    assert r.exit_code == 2 and "--section needs --config" in r.output


def test_plain_pytest_finds_the_package(pytestconfig) -> None:
    # `tests/handover_ml` and `tests/handover_cli` must not shadow their packages when
    # pytest runs without `-m`.
    exe = Path(sys.executable).parent / "pytest"
    files = ["tests/handover_ml/test_windowing.py", "tests/handover_cli/test_common.py"]
    r = subprocess.run(
        [str(exe), "--collect-only", *files],
        cwd=pytestconfig.rootpath,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stdout + r.stderr
