"""``egopose synth`` end to end with the real renderer and appearance, then ``show sample`` and
``show stats`` on the result; argument errors fail before any work."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from matplotlib.image import imread
from typer.testing import CliRunner

from egopose.cli import app

runner = CliRunner()


@pytest.fixture(scope="module")
def built(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("synth") / "ds"
    args = ["synth", "--source", "procedural:2", "--out", str(out), "--image-size", "64"]
    args += ["--max-frames-per-sequence", "8", "--seed", "3", "--no-progress"]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    assert "2 sequences, 16 frames (2 built, 0 reused, 0 skipped)" in result.output
    # 8-frame clips: every frame's 30-frame window starts before its clip (padded, counted)
    assert "30-frame motion window starts before the clip" in result.output
    assert "procedural 16 of 16 (2 clips shorter than the window)" in result.output
    again = runner.invoke(app, args)
    assert again.exit_code == 0 and "(0 built, 2 reused, 0 skipped)" in again.output
    return out


def test_synth_writes_a_readable_dataset(built: Path) -> None:
    from egopose.data import SyntheticDataset

    manifest = json.loads((built / "manifest.json").read_text())
    assert manifest["config"]["image_size"] == 64 and manifest["seed"] == 3
    assert manifest["code"]["egopose_version"]
    assert [r["frames"] for r in manifest["sequences"]] == [8, 8]
    assert manifest["split"]["method"] == "paper"
    ds = SyntheticDataset(built, "all", window=30)
    s = ds[3]
    assert s.rgb.shape == (64, 64, 3) and s.mask.shape == (64, 64)
    # The composite is black outside the fisheye's image circle.
    corner = s.rgb[:4, :4].astype(int)
    assert corner.max() <= 8  # JPEG ringing only
    # Standing or walking procedural motion: the camera is near its standing height.
    assert 0.5 < s.g < 1.1
    np.testing.assert_allclose(np.linalg.norm(s.f_body), 1.0, atol=1e-5)
    np.testing.assert_allclose(float(s.f_body @ s.u_body), 0.0, atol=1e-5)
    # Mask and labels agree: the renderer labels every body pixel.
    assert np.array_equal(s.mask, s.labels > 0)


def test_show_sample_and_stats(built: Path, tmp_path: Path) -> None:
    png = tmp_path / "sample.png"
    result = runner.invoke(
        app, ["show", "sample", "--data", str(built), "--frame-index", "5", "--out", str(png)]
    )
    assert result.exit_code == 0, result.output
    image = imread(png)
    assert image.shape[:2] == (500, 1500)
    assert image[..., :3].std() > 0.05  # not blank
    result = runner.invoke(app, ["show", "stats", "--data", str(built), "--out", str(tmp_path)])
    assert result.exit_code == 0, result.output
    stats = json.loads((tmp_path / "stats.json").read_text())
    assert stats["frames"] == 16 and stats["sequences"] == 2
    assert 0.0 <= stats["any_part_visible"] <= 1.0
    assert sum(stats["g_histogram"]["counts"]) == 16
    assert imread(tmp_path / "stats.png").shape[:2] == (500, 1500)
    bad = runner.invoke(
        app, ["show", "sample", "--data", str(built), "--frame-index", "99", "--out", str(png)]
    )
    assert bad.exit_code == 2 and "out of range" in bad.output


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--source", "procedural:abc"], "integer"),
        (["--source", "bvh:/no/such/folder"], "is not a folder"),
        (["--source", "mocap:3"], "bvh:DIR, amc:DIR or procedural:N"),
        (["--source", "procedural:2", "--shard", "2/2"], "0 <= I < N"),
        (["--source", "procedural:2", "--shard", "x"], "I/N"),
        (["--source", "procedural:2", "--split-method", "random"], "by-subject"),
        (["--source", "procedural:2", "--image-size", "4"], "image_size"),
        (["--source", "procedural:2", "--workers", "0"], ">= 1"),
        (["--source", "procedural:2", "--phases", "0"], "phases must be"),
        (["--source", "procedural:2", "--speeds", "0.9,fast"], "not a number"),
        (["--source", "procedural:2", "--speeds", "2.5"], "outside [0.5, 2.0]"),
        (["--source", "procedural:2", "--speeds", "1,1.0"], "given twice"),
    ],
)
def test_bad_arguments_fail_before_any_work(tmp_path: Path, args: list[str], message: str) -> None:
    out = tmp_path / "ds"
    result = runner.invoke(app, ["synth", *args, "--out", str(out), "--no-progress"])
    assert result.exit_code == 2, result.output
    assert message in result.output.replace("\n", " ").replace("│", " ") or message in str(
        result.output
    )
    assert not out.exists()


def test_strict_fails_on_a_bad_bvh(tmp_path: Path) -> None:
    src = tmp_path / "bvh"
    src.mkdir()
    (src / "bad.bvh").write_text("HIERARCHY\nROOT Hips\n{\n")
    out = tmp_path / "ds"
    result = runner.invoke(
        app, ["synth", "--source", f"bvh:{src}", "--out", str(out), "--strict", "--no-progress"]
    )
    assert result.exit_code == 1
    assert "--strict" in result.output and "bad.bvh" in result.output


def test_synth_variants_from_the_command_line(tmp_path: Path) -> None:
    out = tmp_path / "ds"
    args = ["synth", "--source", "procedural:1", "--out", str(out), "--image-size", "32"]
    args += ["--max-frames-per-sequence", "4", "--phases", "2", "--speeds", "1.0,0.5"]
    result = runner.invoke(app, [*args, "--no-progress"])
    assert result.exit_code == 0, result.output
    assert "2 sequences, 8 frames (2 built" in result.output
    assert "1 sources have fewer than --phases 2 phases" in result.output
    manifest = json.loads((out / "manifest.json").read_text())
    assert [r["id"] for r in manifest["sequences"]] == ["procedural-00000@s0.5", "procedural-00000"]
    assert {r["group"] for r in manifest["sequences"]} == {"procedural-00000"}
    assert manifest["config"]["speeds"] == [0.5, 1.0] and manifest["config"]["phases"] == 2
