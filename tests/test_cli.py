"""The console script: ``--version``, and ``--help`` on every subcommand of the tree."""

from __future__ import annotations

import pytest
import typer
from typer.testing import CliRunner

import egopose
from egopose.cli import app

runner = CliRunner()


def _command_paths() -> list[list[str]]:
    root = typer.main.get_command(app)
    paths: list[list[str]] = []

    def walk(cmd: object, prefix: list[str]) -> None:
        paths.append(prefix)
        for name, sub in getattr(cmd, "commands", {}).items():
            walk(sub, [*prefix, name])

    walk(root, [])
    return paths


def test_version_prints_package_version() -> None:
    result = runner.invoke(app, ["--version"])
    assert result.exit_code == 0
    assert result.output.strip() == f"egopose {egopose.__version__}"


def test_foundation_commands_are_mounted() -> None:
    paths = {" ".join(p) for p in _command_paths()}
    for expected in ("bvh inspect", "show mhi", "motion generate", "demo"):
        assert expected in paths


@pytest.mark.parametrize("path", _command_paths(), ids=lambda p: " ".join(p) or "egopose")
def test_every_command_has_help(path: list[str]) -> None:
    result = runner.invoke(app, [*path, "--help"])
    assert result.exit_code == 0, result.output
    assert "Usage" in result.output
