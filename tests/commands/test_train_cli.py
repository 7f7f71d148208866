"""``egopose train`` end to end on a tiny procedural dataset: every entry point and variant for
a few steps, the run folder's contents, argument and resume errors, and a killed process that is
rerun and ends with the weights of an uninterrupted run."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from typer.testing import CliRunner

from egopose.cli import app
from egopose.runs import load_run

runner = CliRunner()


@pytest.fixture(scope="module")
def ds(tiny_dataset: Path) -> Path:
    return tiny_dataset


def train(ds: Path, stage: str, out: Path, *extra: str, steps: int = 3) -> object:
    args = ["train", stage, "--data", str(ds), "--out", str(out), "--preset", "cpu"]
    args += ["--max-steps", str(steps), "--batch-size", "4", "--val-every", str(steps)]
    args += ["--val-max-frames", "8"]
    return runner.invoke(app, [*args, "--no-progress", *extra])


def weights_in_channels(run: Path) -> int:
    """Input channels of a shape run's first convolution."""
    _, weights = load_run(run, stage="shape")
    return int(weights["stages.0.0.0.weight"].shape[1])


def test_shape_then_stage1_then_stage2(ds: Path, tmp_path: Path) -> None:
    r = train(ds, "shape", tmp_path / "shape")
    assert r.exit_code == 0, r.output
    assert "shape: 3 steps" in r.output and "iou" in r.output
    r = train(ds, "stage1", tmp_path / "s1", "--shape-run", str(tmp_path / "shape"))
    assert r.exit_code == 0, r.output
    r = train(ds, "stage2", tmp_path / "s2", "--stage1-run", str(tmp_path / "s1"))
    assert r.exit_code == 0, r.output

    shape_cfg, _ = load_run(tmp_path / "shape", stage="shape")
    s1, _ = load_run(tmp_path / "s1", stage="stage1")
    s2, weights = load_run(tmp_path / "s2", stage="stage2")
    manifest = json.loads((ds / "manifest.json").read_text())
    test_ids = set(manifest["split"]["test"])
    test_subjects = {r["subject"] for r in manifest["sequences"] if r["id"] in test_ids}
    for cfg in (shape_cfg, s1, s2):
        assert cfg.step == 3 and cfg.code["egopose_version"]
        assert cfg.model_config.preset == "cpu"
        d = cfg.require_dataset()
        assert not set(d.val_subjects) & set(d.train_subjects)
        assert not (set(d.val_subjects) | set(d.train_subjects)) & test_subjects
        assert d.train_frames + d.val_frames == manifest["split"]["frames"]["train"]
    assert s1.mask_source == "shape_net"
    assert s1.upstream_run("shape").sha256 == shape_cfg.weights_sha256
    assert not shape_cfg.model_config.use_coord_maps  # the cpu preset's default
    assert weights_in_channels(tmp_path / "shape") == 3
    r = train(ds, "shape", tmp_path / "shape-coords", "--coord-maps", steps=1)
    assert r.exit_code == 0, r.output
    assert load_run(tmp_path / "shape-coords", stage="shape")[0].model_config.use_coord_maps
    assert weights_in_channels(tmp_path / "shape-coords") == 5
    # Stage 1 records its shape run's coordinate maps, not the preset's.
    assert not s1.model_config.use_coord_maps
    r = train(ds, "stage1", tmp_path / "s1-coords", "--shape-run", str(tmp_path / "shape-coords"),
              steps=1)  # fmt: skip
    assert r.exit_code == 0, r.output
    assert load_run(tmp_path / "s1-coords", stage="stage1")[0].model_config.use_coord_maps
    r = train(ds, "stage1", tmp_path / "s1-bad", "--gt-mask", "--coord-maps", steps=1)
    assert r.exit_code != 0 and "--coord-maps/--no-coord-maps is for the shape net" in r.output
    assert s2.upstream_run("stage1").sha256 == s1.weights_sha256
    # q = 20 px at 256 px, scaled to the 128-pixel masks of the cpu shape net.
    assert s1.loss_weights.truncation_px == pytest.approx(10.0)
    assert s2.train.stage == "stage2" and s2.train.max_steps == 3
    assert any(k.startswith("volume_net") for k in weights)
    lines = [json.loads(x) for x in (tmp_path / "s2" / "metrics.jsonl").read_text().splitlines()]
    (val,) = [m for m in lines if m["split"] == "val"]
    assert 0 < val["mpjpe_cm"] < 500 and "stage1_mpjpe_cm" in val and "train_mpjpe_cm" in val
    assert (tmp_path / "s2" / "metrics.png").stat().st_size > 1000
    assert s2.kp1_noise_m == 0.0

    # Stage 2 with the stage-1 keypoints jittered in training: recorded, and the jitter has the
    # asked size and is a pure function of the batch (validation batches are never jittered).
    r = train(ds, "stage2", tmp_path / "s2n", "--stage1-run", str(tmp_path / "s1"),
              "--kp1-noise-cm", "5")  # fmt: skip
    assert r.exit_code == 0, r.output
    assert load_run(tmp_path / "s2n", stage="stage2")[0].kp1_noise_m == pytest.approx(0.05)
    from egopose.training.data import open_training_data
    from egopose.training.stage2_task import Stage2Task

    data = open_training_data([ds], fields=("rgb",), window=30, val_subjects=None, seed=0)
    cpu = torch.device("cpu")
    plain = Stage2Task(data, stage1_run=tmp_path / "s1", gt_mask=False, val_max_frames=8)
    noisy = Stage2Task(data, stage1_run=tmp_path / "s1", gt_mask=False, val_max_frames=8,
                       kp1_noise_m=0.05)  # fmt: skip
    idx = torch.arange(0, 40).numpy()
    flip = idx % 2 == 0
    d = noisy.train_batch(idx, flip, cpu).kp1 - plain.train_batch(idx, flip, cpu).kp1
    assert float(d.std()) == pytest.approx(0.05, rel=0.15) and abs(float(d.mean())) < 0.01
    again = noisy.train_batch(idx, flip, cpu).kp1 - plain.train_batch(idx, flip, cpu).kp1
    torch.testing.assert_close(again, d)

    # The crops design (beyond the paper): recorded in the model config, its own weights, and a
    # run that loads as the networks evaluation and streaming use.
    r = train(ds, "stage2", tmp_path / "s2c", "--stage1-run", str(tmp_path / "s1"),
              "--stage2-design", "crops")  # fmt: skip
    assert r.exit_code == 0, r.output
    s2c, weights = load_run(tmp_path / "s2c", stage="stage2")
    assert s2c.model_config.stage2_design == "crops" and s2.model_config.stage2_design == "paper"
    assert any(k.startswith("crops.crop_net") for k in weights)
    assert not any(k.startswith("regressor") for k in weights)
    from egopose.runs.networks import load_networks

    nets = load_networks(tmp_path / "s2c")
    assert nets.stage2 is not None and nets.stage2.crops is not None


@pytest.mark.parametrize(
    "variant, extra",
    [
        ("motion_only", ()),
        ("hand_map", ()),
        ("no_height", ("--gt-mask",)),
        ("shape_only", ("--gt-mask",)),
        ("stage1_rnn", ("--gt-mask", "--clip-frames", "4")),
    ],
)
def test_stage1_variants(ds: Path, tmp_path: Path, variant: str, extra: tuple[str, ...]) -> None:
    r = train(ds, "stage1", tmp_path / variant, "--variant", variant, *extra, steps=2)
    assert r.exit_code == 0, r.output
    cfg, _ = load_run(tmp_path / variant, stage="stage1")
    assert cfg.variant == variant
    assert cfg.mask_source == ("gt" if extra else None)
    assert cfg.clip_frames == (4 if variant == "stage1_rnn" else 1)


def test_argument_and_resume_errors(ds: Path, tmp_path: Path) -> None:
    r = train(ds, "stage2", tmp_path / "x")
    assert r.exit_code == 2 and "--stage1-run" in r.output
    r = train(ds, "stage9", tmp_path / "x")
    assert r.exit_code == 2
    r = train(ds, "stage1", tmp_path / "x", "--gt-mask", "--stage2-design", "crops")
    assert r.exit_code == 2 and "--stage2-design is for stage 2" in r.output
    r = train(ds, "stage1", tmp_path / "x")
    assert r.exit_code == 1 and "--shape-run RUN" in r.output
    r = train(ds, "stage1", tmp_path / "x", "--gt-mask", "--val-subjects", "nobody")
    assert r.exit_code == 1 and "not in the train split" in r.output
    assert train(ds, "stage1", tmp_path / "run", "--gt-mask", steps=2).exit_code == 0
    r = train(ds, "stage1", tmp_path / "run", "--gt-mask", "--lr", "0.5", steps=2)
    assert r.exit_code == 1 and "train.{lr}" in r.output
    # A stage-1 run that recorded the preset's former coordinate maps (a shape-net field) still
    # resumes; a shape run does not, as its network differs.
    run_configs = [tmp_path / "run" / "config.json"]
    run_configs += sorted((tmp_path / "run" / "checkpoints").glob("step-*/config.json"))
    for path in run_configs:
        d = json.loads(path.read_text())
        d["model"]["use_coord_maps"] = True
        path.write_text(json.dumps(d))
    r = train(ds, "stage1", tmp_path / "run", "--gt-mask", steps=2)
    assert r.exit_code == 0 and "already trained" in r.output, r.output
    assert train(ds, "shape", tmp_path / "shape", steps=1).exit_code == 0
    r = train(ds, "shape", tmp_path / "shape", "--coord-maps", steps=1)
    assert r.exit_code == 1 and "model.{use_coord_maps}" in r.output, r.output
    ran = load_run(tmp_path / "shape", stage="shape")[0].train.precision
    other = {"bf16": "fp32", "fp32": "bf16"}[ran]  # the preset's is bf16 only on some CPUs
    r = train(ds, "shape", tmp_path / "shape", "--precision", other, steps=1)
    assert r.exit_code == 1 and "train.{precision}" in r.output, r.output
    r = train(ds, "shape", tmp_path / "x", "--precision", "fp16", steps=1)
    assert r.exit_code == 2 and "fp16" in r.output and "bf16" in r.output, r.output
    # The empty views' share is recorded, reaches the augmentation and is checked on resume.
    r = train(ds, "shape", tmp_path / "shape", "--shape-negative-prob", "0.5", steps=1)
    assert r.exit_code == 1 and "train.{shape_negative_prob}" in r.output, r.output
    r = train(ds, "shape", tmp_path / "empty", "--shape-negative-prob", "1", steps=1)
    assert r.exit_code == 0, r.output
    cfg, empty = load_run(tmp_path / "empty", stage="shape")
    default_cfg, default = load_run(tmp_path / "shape", stage="shape")
    assert (cfg.train.shape_negative_prob, default_cfg.train.shape_negative_prob) == (1.0, 0.08)
    assert any(not torch.equal(empty[k], default[k]) for k in empty)
    r = train(ds, "shape", tmp_path / "x", "--shape-negative-prob", "1.5", steps=1)
    assert r.exit_code == 2 and "shape_negative_prob must be in [0, 1]" in r.output, r.output
    r = train(ds, "stage1", tmp_path / "x", "--gt-mask", "--shape-negative-prob", "0.2")
    assert r.exit_code == 2 and "--shape-negative-prob is for the shape net" in r.output
    r = train(
        ds, "shape", tmp_path / "x", "--shape-negative-prob", "0.2", "--shape-augment", "none"
    )
    assert r.exit_code == 2 and "needs the negatives step" in r.output, r.output
    r = train(ds, "stage1", tmp_path / "rnn", "--gt-mask", "--variant", "stage1_rnn", steps=1)
    assert r.exit_code == 0, r.output
    r = train(ds, "stage2", tmp_path / "s2", "--stage1-run", str(tmp_path / "rnn"))
    assert r.exit_code == 1 and "stage1_rnn" in r.output


def test_a_bf16_shape_run_resumes_to_the_uninterrupted_weights(ds: Path, tmp_path: Path) -> None:
    """The channels-last net and its AdamW state come back from a checkpoint (written
    contiguous) and end where the uninterrupted run ends; an fp32 run of the same steps does
    not (bf16 ran)."""
    args = ("--precision", "bf16", "--checkpoint-every", "2")
    r = train(ds, "shape", tmp_path / "ref", *args, steps=4)
    assert r.exit_code == 0, r.output
    cfg, ref = load_run(tmp_path / "ref", stage="shape")
    assert cfg.train.precision == "bf16"
    run = tmp_path / "run"
    shutil.copytree(tmp_path / "ref", run)
    shutil.rmtree(run / "checkpoints" / "step-00000004")  # killed before step 4's checkpoint
    for name in ("model.safetensors", "config.json"):
        shutil.copyfile(run / "checkpoints" / "step-00000002" / name, run / name)
    r = train(ds, "shape", run, *args, steps=4)
    assert r.exit_code == 0 and "resumed at step 2" in r.output, r.output
    resumed = load_run(run, stage="shape")[1]
    assert all(torch.equal(ref[k], resumed[k]) for k in ref)
    r = train(ds, "shape", tmp_path / "fp32", "--precision", "fp32", steps=4)
    assert r.exit_code == 0, r.output
    fp32 = load_run(tmp_path / "fp32", stage="shape")[1]
    floats = [k for k in ref if ref[k].is_floating_point()]
    assert max(float((ref[k] - fp32[k]).abs().max()) for k in floats) > 1e-5
    r = train(ds, "stage1", tmp_path / "s1", "--gt-mask", "--precision", "bf16", steps=1)
    assert r.exit_code == 2 and "--precision is for the shape net" in r.output, r.output


def test_killed_run_resumes_to_the_uninterrupted_weights(ds: Path, tmp_path: Path) -> None:
    """Stage 1 killed after its first checkpoint, resumed in-process: the uninterrupted weights.
    (tests/training/test_kill.py kills at random points and mid-checkpoint.)"""

    def command(out: Path) -> list[str]:
        return [
            "train", "stage1", "--data", str(ds), "--out", str(out), "--gt-mask",
            "--max-steps", "20", "--batch-size", "4", "--val-every", "10",
            "--checkpoint-every", "5", "--val-max-frames", "8", "--no-progress",
        ]  # fmt: skip

    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "egopose.cli", *command(tmp_path / "run")],
        env=env,
        stderr=subprocess.PIPE,
    )
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # as the subprocess, so float reductions run in the same order
    try:
        ref = runner.invoke(app, command(tmp_path / "ref"))
        assert ref.exit_code == 0, ref.output
        deadline = time.monotonic() + 60
        # A checkpoint folder is renamed into place before the run's own config.json is written.
        while not (
            list((tmp_path / "run" / "checkpoints").glob("step-*"))
            and (tmp_path / "run" / "config.json").is_file()
        ):
            assert proc.poll() is None and time.monotonic() < deadline
            time.sleep(0.01)
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        done = json.loads((tmp_path / "run" / "config.json").read_text())["step"]
        assert done < 20  # killed mid-run
        rerun = runner.invoke(app, command(tmp_path / "run"))
    finally:
        torch.set_num_threads(threads)
    assert rerun.exit_code == 0, rerun.output
    assert "resumed at step" in rerun.output
    a, b = load_run(tmp_path / "ref")[1], load_run(tmp_path / "run")[1]
    assert all(torch.equal(a[k], b[k]) for k in a)
    again = runner.invoke(app, command(tmp_path / "run"))  # a finished run: nothing to train
    assert again.exit_code == 0, again.output
    assert "already trained, nothing left to do" in again.output and "nan" not in again.output
