"""Every command that writes checks its ``--out`` before any work: a file where a folder is
wanted, or a path below a file, is a bad argument (exit 2, one ``error:`` line naming
``--out``, no traceback), even when the other inputs do not exist."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from egopose.cli import app

MISSING = "no_such_input"

# (command line before --out, whether --out is a folder)
_COMMANDS = {
    "synth": (["synth", "--source", "procedural:1"], True),
    "train": (["train", "shape", "--data", MISSING], True),
    "eval": (["eval", "--data", MISSING, "--runs", MISSING], True),
    "export-onnx": (["export-onnx", "--run", MISSING], True),
    "motion generate": (["motion", "generate"], True),
    "show stats": (["show", "stats", "--data", MISSING], True),
    "infer": (
        ["infer", "--video", MISSING, "--trajectory", MISSING, "--camera", MISSING]
        + ["--run", MISSING],
        True,
    ),
    "render-video": (["render-video"], True),
    "demo": (["demo"], True),
    "show mhi": (["show", "mhi"], False),
    "show sample": (["show", "sample", "--data", MISSING], False),
    "calibrate": (
        ["calibrate", "--trajectory", MISSING, "--format", "tum", "--segment", "0", "1"],
        False,
    ),
    "bench latency": (["bench", "latency", "--run", MISSING], False),
}


def _run(args: list[str], cwd: Path | None = None) -> tuple[int, str]:
    r = CliRunner().invoke(app, args, catch_exceptions=True)
    assert r.exception is None or isinstance(r.exception, SystemExit), r.exception
    return r.exit_code, r.output


@pytest.mark.parametrize("name", sorted(_COMMANDS))
def test_out_is_an_existing_file(name: str, tmp_path: Path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    head, wants_folder = _COMMANDS[name]
    existing = tmp_path / "existing.txt"
    existing.write_text("keep me\n")
    # a folder output on a file; a file output below a file (its folder cannot be made)
    out = existing if wants_folder else existing / "out.json"
    code, output = _run([*head, "--out", str(out)], tmp_path)
    lines = [line for line in output.splitlines() if line.strip()]
    assert code == 2, output
    assert len(lines) == 1 and lines[0].startswith("error: "), output
    assert "--out" in lines[0] and str(existing) in lines[0], output
    assert "Traceback" not in output
    assert existing.read_text() == "keep me\n"


def test_output_checks(tmp_path: Path) -> None:
    from egopose.commands.errors import BadArgument
    from egopose.commands.outputs import check_output_dir, check_output_file

    (tmp_path / "f").write_text("x")
    check_output_dir(tmp_path / "new" / "deeper")  # can be created
    check_output_file(tmp_path / "new" / "out.json")
    check_output_file(tmp_path / "f")  # an existing file is overwritten
    with pytest.raises(BadArgument, match="is a file, want a folder"):
        check_output_dir(tmp_path / "f")
    with pytest.raises(BadArgument, match="is a folder, want a file"):
        check_output_file(tmp_path)
    with pytest.raises(BadArgument, match="is a file, not a folder"):
        check_output_dir(tmp_path / "f" / "sub" / "run")


@pytest.mark.skipif(
    not hasattr(__import__("os"), "geteuid") or __import__("os").geteuid() == 0,
    reason="root may write anywhere",
)
def test_output_not_writable(tmp_path: Path) -> None:
    from egopose.commands.errors import BadArgument
    from egopose.commands.outputs import check_output_dir

    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        with pytest.raises(BadArgument, match="not writable"):
            check_output_dir(locked / "run")
    finally:
        locked.chmod(0o700)


def _full_disk(*args, **kwargs):
    import errno

    raise OSError(errno.ENOSPC, "No space left on device", str(args[0]) if args else None)


def test_eval_on_a_full_disk_keeps_the_previous_results(
    tiny_dataset: Path, tmp_path: Path, monkeypatch
) -> None:
    args = ["eval", "--data", str(tiny_dataset), "--baselines", "AllStand", "--max-frames", "8"]
    args += ["--figure-frames", "0", "--no-progress", "--out", str(tmp_path / "ev")]
    assert _run(args, tmp_path)[0] == 0
    before = (tmp_path / "ev" / "results.json").read_bytes()
    monkeypatch.setattr("egopose.atomic.write_json_atomic", _full_disk)
    code, output = _run(args, tmp_path)
    assert code == 1 and "results.json: could not write: No space left on device" in output
    assert "intact" in output and "Traceback" not in output, output
    assert (tmp_path / "ev" / "results.json").read_bytes() == before


def test_train_on_a_full_disk_says_the_checkpoint_is_intact(
    tiny_dataset: Path, tmp_path: Path, monkeypatch
) -> None:
    monkeypatch.setattr("egopose.runs.checkpoint.save_tensors_atomic", _full_disk)
    args = ["train", "head_only", "--data", str(tiny_dataset), "--out", str(tmp_path / "run")]
    args += ["--max-steps", "1", "--batch-size", "2", "--val-max-frames", "2", "--no-progress"]
    code, output = _run(args, tmp_path)
    assert code == 1 and "could not write: No space left on device" in output, output
    assert "checkpoint is intact" in output and "Traceback" not in output
