"""Datasets verified, not trusted: the manifest schema, damaged sequence files named by the
readers, ``verify_dataset`` and ``egopose check`` (output, exit codes)."""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "synthesis"))

from synth_fake_backend import fake_backend  # noqa: E402
from test_integrity import flip_compressed_byte  # noqa: E402

from egopose.cli import app  # noqa: E402
from egopose.data import DamagedSequenceError, DatasetError, SyntheticDataset  # noqa: E402
from egopose.data.verify import verify_dataset  # noqa: E402
from egopose.synthesis.config import SynthConfig  # noqa: E402
from egopose.synthesis.dataset import build_dataset  # noqa: E402

CONFIG = SynthConfig(image_size=48, max_frames_per_sequence=5, batch_frames=5, seed=2)
runner = CliRunner()


@pytest.fixture(scope="module")
def built(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("ds") / "ds"
    build_dataset(["procedural:3"], root, CONFIG, backend=fake_backend(), progress=False)
    return root


@pytest.fixture
def ds(tmp_path: Path, built: Path) -> Path:
    """A fresh copy of the built dataset, free to damage."""
    return Path(shutil.copytree(built, tmp_path / "ds"))


def _edit_manifest(root: Path, edit) -> None:
    path = root / "manifest.json"
    manifest = json.loads(path.read_text())
    edit(manifest)
    path.write_text(json.dumps(manifest))


def _seq(root: Path, k: int) -> Path:
    return root / "sequences" / f"procedural-0000{k}.npz"


# -- the manifest schema ------------------------------------------------------------------------


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda m: m.pop("split"), "manifest.json: missing key 'split' (an object)"),
        (lambda m: m["sequences"][1].pop("frames"), "sequences[1]: missing key 'frames'"),
        (
            lambda m: m["sequences"][0].update(frames="5"),
            "sequences[0].frames is '5' (str), want an integer",
        ),
        (lambda m: m.update(sequences={}), ".sequences is {} (dict), want a list"),
        (lambda m: m["config"].update(fps=None), "config.fps is None (NoneType), want a number"),
        (
            lambda m: m["sequences"][2].update(file="../../etc/passwd"),
            "sequences[2].file '../../etc/passwd' is not a path inside the dataset folder",
        ),
        (
            lambda m: m["sequences"][2].update(file="/tmp/x.npz"),
            "sequences[2].file '/tmp/x.npz' is not a path inside the dataset folder",
        ),
        (
            lambda m: m["sequences"][0].update(file_sha256="abc"),
            "sequences[0].file_sha256 'abc' is not a sha256 hex digest",
        ),
        (
            lambda m: m["sequences"].append(m["sequences"][0]),
            "sequences[3]: sequence id 'procedural-00000' is listed twice",
        ),
        (lambda m: m["split"].update(train=[1]), "split.train holds a non-string id"),
        (lambda m: m.update(format="other"), "format 'other', want 'egopose-synth'"),
    ],
)
def test_manifest_schema_errors_name_the_manifest_and_the_key(ds: Path, edit, message) -> None:
    _edit_manifest(ds, edit)
    with pytest.raises(DatasetError) as info:
        SyntheticDataset(ds, "all")
    assert str(info.value).startswith(str(ds / "manifest.json")), info.value
    assert message in str(info.value)
    result = runner.invoke(app, ["check", "--data", str(ds)])
    assert result.exit_code == 1 and message in result.stderr


@pytest.mark.parametrize("text, message", [("", r"empty \(0 bytes\)"), ("{", "not valid JSON")])
def test_an_unparsable_manifest_is_named(ds: Path, text: str, message: str) -> None:
    (ds / "manifest.json").write_text(text)
    with pytest.raises(DatasetError, match=message) as info:
        SyntheticDataset(ds, "all")
    assert str(ds / "manifest.json") in str(info.value)


# -- damaged sequence files in the readers ------------------------------------------------------


def _damage(path: Path, how: str) -> None:
    data = path.read_bytes()
    if how == "zero":
        path.write_bytes(b"")
    elif how == "truncate":
        path.write_bytes(data[: len(data) * 2 // 3])
    elif how == "flip":
        flip_compressed_byte(path, "keypoints_body_m.npy")
    elif how == "delete":
        path.unlink()


@pytest.mark.parametrize("how", ["zero", "truncate", "flip", "delete"])
@pytest.mark.parametrize("hashed", [True, False], ids=["hash", "no-hash"])
def test_reader_refuses_a_damaged_sequence_naming_it(ds: Path, how: str, hashed: bool) -> None:
    if not hashed:
        _edit_manifest(ds, lambda m: [r.pop("file_sha256") for r in m["sequences"]])
    _damage(_seq(ds, 1), how)
    dataset = SyntheticDataset(ds, "all", fields=())
    assert dataset.sequence(0).num_frames == 5  # the undamaged ones read
    with pytest.raises(DamagedSequenceError) as info:
        dataset.array("keypoints_body_m")
    text = str(info.value)
    assert text.startswith(f"{_seq(ds, 1)}: "), text
    assert "egopose check" in text
    assert not isinstance(info.value.__cause__, EOFError | KeyError)


def test_zero_byte_sequence_in_show_stats_is_named_not_aborted(ds: Path) -> None:
    _damage(_seq(ds, 2), "zero")
    result = runner.invoke(app, ["show", "stats", "--data", str(ds), "--out", str(ds / "st")])
    assert result.exit_code == 1
    assert result.stderr.strip() == (
        f"error: {_seq(ds, 2)}: damaged sequence file: empty file (0 bytes) "
        "(run 'egopose check --data DATASET'; 'egopose synth' again rebuilds it)"
    )
    assert "Aborted" not in result.output


def test_an_eof_error_that_reaches_click_is_not_a_users_abort() -> None:
    import typer

    from egopose.commands.errors import report

    try:
        try:
            raise EOFError("No data left in file")
        except EOFError as exc:
            raise typer.Abort() from exc
    except typer.Abort as abort:
        code, line = report(abort)
    assert code == 1 and line.startswith("error: a file ends early (No data left in file)")


# -- verify_dataset and egopose check ----------------------------------------------------------


def test_a_clean_dataset_checks_clean(built: Path) -> None:
    result = verify_dataset(built)
    assert len(result.checks) == 3 and result.frames == 15 and not result.damaged
    assert not result.unhashed
    cli = runner.invoke(app, ["check", "--data", str(built)])
    assert cli.exit_code == 0, cli.output
    assert cli.stdout.startswith("checked 3 sequences (15 frames, ")
    assert cli.stdout.rstrip().endswith(": 0 damaged")


def test_check_lists_every_damaged_sequence_and_exits_1(ds: Path) -> None:
    _damage(_seq(ds, 0), "flip")
    _damage(_seq(ds, 2), "zero")
    result = verify_dataset(ds)
    assert sorted(result.damaged) == ["procedural-00000", "procedural-00002"]
    cli = runner.invoke(app, ["check", "--data", str(ds)])
    assert cli.exit_code == 1
    lines = cli.stdout.splitlines()
    assert lines[0].startswith(f"damaged procedural-00000: {_seq(ds, 0)}: sha256 ")
    assert lines[1] == f"damaged procedural-00002: {_seq(ds, 2)}: empty file (0 bytes)"
    assert lines[2].endswith(": 2 damaged")
    assert cli.stderr.strip() == (
        f"error: {ds}: 2 of 3 sequences damaged "
        "(rerun 'egopose synth' with the same options: it rebuilds exactly these)"
    )


def test_check_of_a_dataset_without_hashes_uses_the_crc(ds: Path) -> None:
    _edit_manifest(
        ds, lambda m: [(r.pop("file_sha256"), r.pop("file_bytes")) for r in m["sequences"]]
    )
    assert not verify_dataset(ds).damaged
    flip_compressed_byte(_seq(ds, 1), "labels.npy")
    result = verify_dataset(ds)
    assert list(result.damaged) == ["procedural-00001"]
    assert "array 'labels' is corrupt" in result.damaged["procedural-00001"].problems[0]
    cli = runner.invoke(app, ["check", "--data", str(ds)])
    assert "3 with no hash recorded (checked by CRC)" in cli.stdout and cli.exit_code == 1
