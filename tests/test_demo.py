"""The demo runs end to end on procedural motion and writes what it promises."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import egopose.demo.cli_runner
from egopose.cli import app
from egopose.demo import DemoConfig, PretrainedDemoConfig, run_demo, run_pretrained_demo


def test_demo_end_to_end_with_tiny_training(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # The commands run in this interpreter (the demo starts one per command: 3-4 s each here).
    commands: list[list[str]] = []

    def in_process(args: list[str], log) -> None:
        commands.append(args)
        app(args, standalone_mode=False)

    monkeypatch.setattr(egopose.demo.cli_runner, "run_egopose", in_process)
    config = DemoConfig(
        sequences=4,
        duration_s=4.0,
        seed=4,
        image_size=64,
        shape_steps=2,
        stage1_steps=2,
        stage2_steps=2,
        baseline_steps=2,
        baseline_batch_size=4,
    )
    summary = run_demo(tmp_path, config, log=lambda _: None)
    assert [c[:2] for c in commands] == [
        ["train", "shape"], ["train", "stage1"], ["train", "stage2"], ["train", "stage1"],
        ["train", "stage1"], ["train", "xr_egopose"], ["train", "pd_egopose"],
        ["train", "head_only"], ["eval", "--data"],
    ]  # fmt: skip
    on_disk = json.loads((tmp_path / "summary.json").read_text())
    assert on_disk == json.loads(json.dumps(summary))
    assert len(on_disk["sequences"]) == 4
    entry = on_disk["sequences"][0]
    assert entry["frames"] == 120 and entry["rig"] == "mixamo"
    assert (tmp_path / entry["file"]).is_file()
    # Standing still keeps the camera at its standing height.
    assert abs(entry["actions"]["idle"]["g_mean"] - 1.0) < 0.03
    # The head camera looks forward: the head keypoint itself is never in view.
    assert entry["keypoint_in_view_fraction"]["head"] == 0.0
    # Each procedural seed is its own subject in the dataset (MANIFEST.tsv next to the BVH).
    manifest = json.loads((tmp_path / "dataset" / "manifest.json").read_text())
    subjects = {s["subject"] for s in manifest["sequences"]}
    assert subjects == {f"mixamo:procedural:{k}" for k in range(4, 8)}
    assert on_disk["dataset"]["frames"] == 480
    # Evaluation: results.json in the documented schema, with the paper's method names.
    results = json.loads((tmp_path / "results.json").read_text())
    assert set(results) == {"dataset", "split", "n_frames", "methods"}
    assert list(results["methods"]) == [
        "Stage1",
        "FullModel",
        "ShapeOnly",
        "MotionOnly",
        "xr-egopose",
        "pd-egopose",
        "HeadOnly",
        "AllStand",
        "AllSit",
    ]  # the paper's column order
    for baseline in ("xr_egopose", "pd_egopose", "head_only"):
        run_config = json.loads((tmp_path / "runs" / baseline / "config.json").read_text())
        assert run_config["train"]["batch_size"] == 4 and run_config["step"] == 2
    for method in results["methods"].values():
        assert np.isfinite(method["keypoints_cm"]["mean"]) and method["keypoints_cm"]["mean"] > 0
    for name in ("mhi.png", "self_view.png", "sample.png", "dataset/stats.png"):
        image = np.asarray(Image.open(tmp_path / name).convert("L"), dtype=float)
        assert image.shape[0] > 300 and image.shape[1] > 600 and image.std() > 10


def test_demo_config_refuses_too_few_sequences_to_train() -> None:
    with pytest.raises(ValueError, match="sequences must be >= 4"):
        DemoConfig(sequences=2)
    with pytest.raises(ValueError, match="workers must be >= 1"):
        DemoConfig(workers=0)


def test_quick_demo_scores_the_shipped_model_on_an_unseen_video(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """``egopose demo``: render-video through a 200-degree lens, infer with the shipped model
    (no --run: the default) and its two shipped ablations, and a results.json where the full
    model beats each ablation and standing and sitting still."""
    commands: list[list[str]] = []

    def in_process(args: list[str], log) -> None:
        commands.append(args)
        app(args, standalone_mode=False)

    monkeypatch.setattr(egopose.demo.cli_runner, "run_egopose", in_process)
    summary = run_pretrained_demo(tmp_path, PretrainedDemoConfig(frames=150), log=lambda _: None)
    assert [c[0] for c in commands] == ["render-video", "infer", "infer", "infer"]
    assert "--run" not in commands[1]  # the shipped model is infer's default
    for args, variant in zip(commands[2:], ("motion_only", "shape_only"), strict=True):
        assert args[args.index("--run") + 1] == f"pretrained:{variant}"
        assert "--no-overlay" in args
    results = json.loads((tmp_path / "results.json").read_text())
    assert set(results) == {"dataset", "split", "n_frames", "methods"}
    methods = ["FullModel", "MotionOnly", "ShapeOnly", "AllStand", "AllSit"]
    assert list(results["methods"]) == methods
    # 150 ticks, the first 29 warming up the 30-frame motion window.
    assert results["n_frames"] == 121 and results["dataset"]["ticks"] == 150
    kp = {m: e["keypoints_cm"]["mean"] for m, e in results["methods"].items()}
    assert kp["FullModel"] <= 0.6 * kp["AllStand"], kp
    assert kp["FullModel"] < kp["AllSit"], kp
    # The wearer's body in view pays on this unseen video, and so does the head's motion
    # (150 frames: FullModel 3.03, MotionOnly 7.30, ShapeOnly 5.72 cm).
    assert kp["FullModel"] + 1.0 < min(kp["MotionOnly"], kp["ShapeOnly"]), kp
    assert summary["fullmodel_gain_cm"] == pytest.approx(
        {m: kp[m] - kp["FullModel"] for m in ("MotionOnly", "ShapeOnly")}, abs=1e-3
    )
    assert summary["fullmodel_over_allstand"] == pytest.approx(
        kp["FullModel"] / kp["AllStand"], abs=1e-3
    )
    for name in ("infer/overlay.mp4", "infer/trajectory.png", "infer/poses.npz", "results.md"):
        assert (tmp_path / name).stat().st_size > 1000, name
    # The shipped model takes the head's attitude from the (gravity-aligned) trajectory.
    infer_summary = json.loads((tmp_path / "infer" / "summary.json").read_text())
    assert infer_summary["attitude"]["used"] is True
    head = {m: e["head_u_deg"]["mean"] for m, e in results["methods"].items()}
    assert head["FullModel"] <= 0.5 * head["AllStand"], head


def test_quick_demo_config_refuses_bad_values() -> None:
    with pytest.raises(ValueError, match="frames must be >= 60"):
        PretrainedDemoConfig(frames=10)
    with pytest.raises(ValueError, match="backend must be torch or onnx"):
        PretrainedDemoConfig(backend="tpu")
