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


# -- one error style (egopose.commands.errors) -------------------------------------------------


def _stderr_line(result: object) -> str:
    lines = [ln for ln in result.stderr.splitlines() if ln.strip()]  # type: ignore[attr-defined]
    assert len(lines) == 1, lines
    return lines[0]


def test_bad_choice_is_exit_2_with_one_line_and_the_help_hint(tmp_path) -> None:
    result = runner.invoke(app, ["synth", "--source", "procedural:2", "--out", str(tmp_path),
                                 "--split-method", "random"])  # fmt: skip
    assert result.exit_code == 2
    assert _stderr_line(result) == (
        "error: invalid value for '--split-method': 'random' is not one of 'paper', 'by-subject' "
        "(see 'egopose synth --help')"
    )


def test_value_a_config_refuses_is_exit_2(tmp_path) -> None:
    result = runner.invoke(app, ["synth", "--source", "procedural:2", "--out", str(tmp_path / "d"),
                                 "--image-size", "4", "--no-progress"])  # fmt: skip
    assert result.exit_code == 2
    line = _stderr_line(result)
    assert line.startswith("error: SynthConfig.image_size must be")
    assert line.endswith("(see 'egopose synth --help')")
    assert not (tmp_path / "d").exists()


def test_missing_input_file_is_exit_2(tmp_path) -> None:
    result = runner.invoke(app, ["bvh", "inspect", str(tmp_path / "nope.bvh")])
    assert result.exit_code == 2
    assert _stderr_line(result) == (
        f"error: {tmp_path / 'nope.bvh'}: no such file (see 'egopose bvh inspect --help')"
    )


def test_bad_data_file_is_exit_1_naming_the_file_and_line(tmp_path) -> None:
    bad = tmp_path / "traj.txt"
    bad.write_text("0 0 0 0 0 0 0 1\n1 0 0\n")
    result = runner.invoke(app, ["calibrate", "--trajectory", str(bad), "--format", "tum",
                                 "--segment", "0", "1"])  # fmt: skip
    assert result.exit_code == 1
    assert _stderr_line(result) == (
        f"error: {bad}:2: expected 8 values (t tx ty tz qx qy qz qw), got 3 "
        "(check --format and its options; docs/trajectories.md)"
    )
    assert "Traceback" not in result.output


def test_debug_shows_the_traceback(tmp_path, monkeypatch) -> None:
    bad = tmp_path / "traj.txt"
    bad.write_text("1 0 0\n")
    args = ["calibrate", "--trajectory", str(bad), "--format", "tum", "--segment", "0", "1"]
    result = runner.invoke(app, ["--debug", *args])
    assert result.exit_code == 1 and result.exception is not None  # raised, not reported
    monkeypatch.setenv("EGOPOSE_DEBUG", "1")
    result = runner.invoke(app, args)
    assert result.exception is not None and not isinstance(result.exception, SystemExit)
    monkeypatch.delenv("EGOPOSE_DEBUG")
    result = runner.invoke(app, args)
    assert isinstance(result.exception, SystemExit) and result.exit_code == 1


def test_error_line_format() -> None:
    from egopose.commands.errors import error_line

    assert error_line("bad value.", hint="do this") == "error: bad value (do this)"
    assert error_line("bad row", file="a.txt", line=3) == "error: a.txt:3: bad row"
    assert error_line("bad", file="a.txt") == "error: a.txt: bad"
