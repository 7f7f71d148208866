"""``egopose motion generate``: BVH files + manifest that read back to the generated motion."""

from __future__ import annotations

import json

import numpy as np
from typer.testing import CliRunner

from egopose.cli import app
from egopose.motion import generate_sequence
from egopose.skeleton.bvh_reader import load_bvh

runner = CliRunner()


def test_generate_writes_bvh_and_manifest(tmp_path):
    out = tmp_path / "motion"
    res = runner.invoke(
        app,
        [
            "motion",
            "generate",
            "--out",
            str(out),
            "--count",
            "2",
            "--seed",
            "4",
            "--duration-s",
            "6",
            "--actions",
            "wave,squat",
        ],
    )
    assert res.exit_code == 0, res.output
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["count"] == 2 and manifest["actions"] == ["wave", "squat"]
    assert [e["file"] for e in manifest["files"]] == ["procedural_0000.bvh", "procedural_0001.bvh"]
    entry = manifest["files"][0]
    assert entry["frames"] == 180 and entry["fps"] == 30.0
    assert {s["action"] for s in entry["segments"]} <= {"wave", "squat", "idle"}
    assert entry["foot_slide"]["mean_mps"] < 0.01
    # The file is the motion of the recorded seed.
    back = load_bvh(out / entry["file"], units_to_m=0.01, drop_root_jumps=False)
    ref = generate_sequence(entry["seed"], 6.0, 30.0, ["wave", "squat"])
    assert np.abs(back.forward_kinematics()[1] - ref.forward_kinematics()[1]).max() < 1e-5
    assert manifest["files"][0]["height_m"] != manifest["files"][1]["height_m"]


def test_generate_rejects_unknown_action(tmp_path):
    res = runner.invoke(app, ["motion", "generate", "--out", str(tmp_path), "--actions", "fly"])
    assert res.exit_code == 2
    assert "unknown actions ['fly']" in res.output
