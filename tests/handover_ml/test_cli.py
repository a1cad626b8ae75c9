"""The command line as the README shows it: every documented command parses, the
version, the default training config, and a plain `pytest` in the venv."""

from __future__ import annotations

import re
import shlex
import subprocess
import sys
from pathlib import Path

import click
import pytest
import tomllib
import typer
from typer.testing import CliRunner

from handover_ml import __version__
from handover_ml.cli import app
from handover_ml.store import write_store
from handover_ml.train import TrainConfig, default_train_config, load_train_config

runner = CliRunner()


def readme_commands(readme: Path) -> list[list[str]]:
    """Every `handover-ml ...` line of the README's shell blocks, continuations joined."""
    blocks = re.findall(r"```(?:bash|sh|console)\n(.*?)```", readme.read_text(), flags=re.S)
    commands = []
    for block in blocks:
        for line in block.replace("\\\n", " ").splitlines():
            words = shlex.split(line, comments=True)
            if words and words[0] in ("handover-ml", ".venv/bin/handover-ml"):
                commands.append(words[1:])
    return commands


def test_every_readme_command_parses(pytestconfig) -> None:
    commands = readme_commands(pytestconfig.rootpath / "README.md")
    group = typer.main.get_command(app)
    names = set()
    for args in commands:
        words = [w for w in args if w not in ("-v", "--verbose", "-q", "--quiet")]
        if words == ["--version"]:
            continue
        name, rest = words[0], words[1:]
        sub = group.commands.get(name)
        assert sub is not None, f"README: handover-ml {shlex.join(args)}: no such command"
        try:
            sub.make_context(name, rest)
        except click.UsageError as err:
            pytest.fail(f"README: handover-ml {shlex.join(args)}: {err.format_message()}")
        names.add(name)
    # Each command has its example in the README.
    assert names == set(group.commands), sorted(set(group.commands) - names)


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

    def fake_train(store, cfg, seed, progress):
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
    # `tests/handover_ml` must not shadow the package when pytest runs without `-m`.
    exe = Path(sys.executable).parent / "pytest"
    r = subprocess.run(
        [str(exe), "--collect-only", "tests/handover_ml/test_windowing.py"],
        cwd=pytestconfig.rootpath,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stdout + r.stderr
