"""ASF/AMC on the command line: ``egopose synth --source amc:DIR`` builds a dataset from a folder of
actor sub-folders (a bad clip and a MANIFEST.tsv mismatch skipped with their reasons), and
``egopose bvh inspect`` shows AMC and ASF files as it shows BVH."""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "skeleton"))

from acclaim_files import write_actor  # noqa: E402

from egopose.cli import app  # noqa: E402

runner = CliRunner()


@pytest.fixture(scope="module")
def hdm(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Two actors (``aa``: two clips and a broken one, ``bb``: one clip whose MANIFEST.tsv sha256
    is wrong, one fine), a MANIFEST.tsv with an ``actor`` column as HDM05's."""
    root = tmp_path_factory.mktemp("hdm") / "mini_hdm"
    clips = write_actor(root, "aa", {"walk_001": 20, "walk_002": 16})
    clips += write_actor(root, "bb", {"walk_001": 12, "walk_002": 12})
    bad = root / "aa" / "HDM_aa_broken_001_120.amc"
    bad.write_bytes(clips[0].read_bytes().replace(b"ltibia 20.0", b"ltibia 20.0 1.0", 1))
    rows = ["file\tactor\tmotion_class\tsha256\tbytes"]
    for path in [*clips, bad]:
        sha = hashlib.sha256(path.read_bytes()).hexdigest()
        sha = "0" * 64 if path == clips[3] else sha
        rows.append(f"{path.relative_to(root).as_posix()}\t{path.parent.name}\twalk\t{sha}\t0")
    (root / "MANIFEST.tsv").write_text("\n".join(rows) + "\n")
    return root


def test_synth_builds_a_dataset_from_amc_folders(hdm: Path, tmp_path: Path) -> None:
    out = tmp_path / "ds"
    args = ["synth", "--source", f"amc:{hdm}", "--out", str(out), "--image-size", "32"]
    args += ["--max-frames-per-sequence", "3", "--split-method", "by-subject", "--no-progress"]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    assert "3 sequences, 9 frames (3 built, 0 reused, 2 skipped)" in result.output
    manifest = json.loads((out / "manifest.json").read_text())
    seqs = {r["id"]: r for r in manifest["sequences"]}
    assert sorted(seqs) == ["mini_hdm-aa-HDM_aa_walk_001_120", "mini_hdm-aa-HDM_aa_walk_002_120",
                            "mini_hdm-bb-HDM_bb_walk_001_120"]  # fmt: skip
    assert {r["subject"] for r in seqs.values()} == {"acclaim:aa", "acclaim:bb"}
    skipped = {Path(s["source"]).name: s["reason"] for s in manifest["skipped"]}
    assert "differs from MANIFEST.tsv" in skipped["HDM_bb_walk_002_120.amc"]
    broken = skipped["HDM_aa_broken_001_120.amc"]
    assert "AsfAmcError" in broken and "HDM_aa_broken_001_120.amc:" in broken
    assert "bone 'ltibia' has 2 values" in broken
    assert f"skipped {hdm / 'aa' / 'HDM_aa_broken_001_120.amc'}: AsfAmcError" in result.output
    asf = str(hdm / "aa" / "HDM_aa.asf")
    assert manifest["source_files"][asf] == hashlib.sha256(Path(asf).read_bytes()).hexdigest()
    seq = np.load(out / "sequences" / "mini_hdm-aa-HDM_aa_walk_001_120.npz")
    meta = json.loads(seq["meta_json"].tobytes())
    assert meta["kind"] == "amc" and meta["skeleton"] == asf and meta["rig"] == "acclaim"
    assert seq["keypoints_body_m"].shape == (3, 17, 3)
    assert np.isfinite(seq["keypoints_body_m"]).all()
    # a standing body normalised to 1.70 m: the head camera 1.5-1.7 m above the floor
    assert np.all((seq["cam_height_m"] > 1.5) & (seq["cam_height_m"] < 1.7))


def test_inspect_shows_amc_and_asf_files(hdm: Path) -> None:
    clip = hdm / "aa" / "HDM_aa_walk_001_120.amc"
    result = runner.invoke(app, ["bvh", "inspect", str(clip), "--json"])
    assert result.exit_code == 0, result.output
    report = json.loads(result.output)
    assert report["rig"] == "acclaim" and report["skeleton"] == str(hdm / "aa" / "HDM_aa.asf")
    assert (report["source_fps"], report["frames_in_file"], report["frames"]) == (120.0, 20, 20)
    assert report["num_joints"] == 34 and report["head_top_source"] == "joint"
    assert report["keypoints"]["left_wrist"] == "lhand"
    assert 1.6 < report["original_height_m"] < 1.7
    text = runner.invoke(app, ["bvh", "inspect", str(hdm / "bb" / "HDM_bb.asf")])
    assert text.exit_code == 0, text.output
    assert "frames: none (a skeleton file" in text.output and "rig: acclaim" in text.output
    bad = runner.invoke(app, ["bvh", "inspect", str(hdm / "aa" / "HDM_aa_broken_001_120.amc")])
    assert bad.exit_code == 1
    assert f"error: {hdm / 'aa' / 'HDM_aa_broken_001_120.amc'}:" in bad.output
