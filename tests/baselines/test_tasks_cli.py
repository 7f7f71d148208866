"""``egopose train xr_egopose|pd_egopose|head_only`` end to end on a tiny procedural dataset: the
run folder, held-out subjects, and a loaded predictor that reproduces the logged validation error
on the held-out frames; mirrored training inputs match the mirror rules."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from egopose.baselines import BASELINE_STAGES, SPECS, BaselineTask, load_baseline
from egopose.cli import app
from egopose.data import SyntheticDataset
from egopose.runs import CheckpointError, load_run
from egopose.training import augment
from egopose.training.data import open_training_data

runner = CliRunner()


@pytest.fixture(scope="module")
def ds(tiny_dataset: Path) -> Path:
    return tiny_dataset


def _train(ds: Path, stage: str, out: Path, steps: int = 3) -> object:
    args = ["train", stage, "--data", str(ds), "--out", str(out), "--preset", "cpu"]
    args += ["--max-steps", str(steps), "--batch-size", "4", "--val-every", str(steps)]
    return runner.invoke(app, [*args, "--val-max-frames", "1000", "--no-progress"])


@pytest.mark.parametrize("stage", BASELINE_STAGES)
def test_train_then_predict(ds: Path, tmp_path: Path, stage: str) -> None:
    out = tmp_path / stage
    r = _train(ds, stage, out)
    assert r.exit_code == 0, r.output
    assert f"{stage}: 3 steps" in r.output and "mpjpe_cm" in r.output
    cfg, weights = load_run(out, stage=stage)
    assert cfg.method == SPECS[stage].name and cfg.step == 3
    d = cfg.require_dataset()
    assert d.val_subjects and not set(d.val_subjects) & set(d.train_subjects)
    assert (out / "metrics.png").is_file() and weights

    lines = [json.loads(x) for x in (out / "metrics.jsonl").read_text().splitlines()]
    (val,) = [m for m in lines if m["split"] == "val"]
    assert {"loss", "mpjpe_cm", "f_deg", "u_deg", "train_mpjpe_cm"} <= set(val)

    # the predictor, on the held-out sequences of the train side, is what validation scored
    predictor = load_baseline(out)
    assert predictor.name == SPECS[stage].name
    train_side = SyntheticDataset(str(ds), "train", fields=())
    held = {r["id"] for r in train_side.records if r["subject"] in d.val_subjects}
    idx = np.concatenate([
        np.arange(train_side._starts[s], train_side._starts[s + 1])
        for s, r in enumerate(train_side.records) if r["id"] in held
    ])  # fmt: skip
    pred = predictor.predict(train_side, idx)
    gt = train_side.array("keypoints_body_m")[idx]
    mpjpe_cm = 100 * np.linalg.norm(pred.keypoints - gt, axis=-1).mean()
    assert mpjpe_cm == pytest.approx(val["mpjpe_cm"], rel=1e-4)
    # any order, any split
    rev = predictor.predict(train_side, idx[::-1])
    np.testing.assert_allclose(rev.keypoints, pred.keypoints[::-1], atol=1e-5)
    test_side = SyntheticDataset(str(ds), "test", fields=())
    p = predictor.predict(test_side, np.arange(len(test_side)))
    assert p.keypoints.shape == (len(test_side), 17, 3) and np.isfinite(p.keypoints).all()


def test_mirrored_inputs_follow_the_mirror_rules(ds: Path) -> None:
    data = open_training_data([ds], fields=(), window=None, val_subjects=None, seed=0)
    frames = np.arange(6)
    flags = np.ones(6, bool)
    cpu = torch.device("cpu")
    xr = BaselineTask("xr_egopose", SPECS["xr_egopose"].config(), data, val_max_frames=8)
    a = xr._batch(data.train, frames, ~flags, cpu)
    b = xr._batch(data.train, frames, flags, cpu)
    # 64-px images and heat maps: the mirror is an exact flip with left/right swapped
    expected = a.inputs[:, augment.MIRRORED_KEYPOINT_ORDER].flip(-1)
    torch.testing.assert_close(b.inputs, expected, atol=1e-6, rtol=0)
    np.testing.assert_allclose(
        b.target.keypoints_body_m.numpy(),
        augment.mirror_keypoints(a.target.keypoints_body_m.numpy()),
    )
    pd = BaselineTask("pd_egopose", SPECS["pd_egopose"].config(), data, val_max_frames=8)
    a, b = pd._batch(data.train, frames, ~flags, cpu), pd._batch(data.train, frames, flags, cpu)
    assert a.target.keypoints_body_m.shape == (6 * 8, 17, 3)
    np.testing.assert_allclose(b.inputs.numpy(), augment.mirror_mhi(a.inputs.numpy()))


def test_a_baseline_trains_on_the_view_it_is_given(tmp_path: Path) -> None:
    """A view whose train side holds a sequence the stored split puts in the test side (here the
    paper split of a dataset stored by subject; in the protocol, the by-subject view of a
    paper-split pool): the baseline's inputs are read from that view (it once reopened the
    stored split and failed on that sequence with a KeyError)."""
    from egopose.synthesis.config import SynthConfig
    from egopose.synthesis.dataset import build_dataset

    ds = tmp_path / "ds"
    config = SynthConfig(image_size=32, max_frames_per_sequence=40, seed=1)
    build_dataset(["procedural:5"], ds, config, progress=False, split="by-subject",
                  test_subjects=["procedural:1"])  # fmt: skip
    stored = SyntheticDataset(ds, "train", fields=()).sequence_ids
    view = SyntheticDataset(ds, "train", fields=(), split_method="paper")
    assert "procedural-00001" in view.sequence_ids and "procedural-00001" not in stored
    out = tmp_path / "h"
    args = ["train", "head_only", "--data", str(ds), "--out", str(out), "--preset", "cpu",
            "--max-steps", "2", "--batch-size", "4", "--val-every", "2", "--val-max-frames",
            "8", "--split-method", "paper", "--no-progress"]  # fmt: skip
    r = runner.invoke(app, args)
    assert r.exit_code == 0, r.output
    d = load_run(out, stage="head_only")[0].require_dataset()
    assert d.train_frames + d.val_frames == sum(int(r["frames"]) for r in view.records)


def test_errors(ds: Path, tmp_path: Path) -> None:
    r = _train(ds, "xr_pose", tmp_path / "x")
    assert r.exit_code == 2 and "head_only" in r.output
    assert _train(ds, "head_only", tmp_path / "h", steps=1).exit_code == 0
    r = _train(ds, "head_only", tmp_path / "h", steps=2)  # another schedule in the same folder
    assert r.exit_code == 1 and "train.{max_steps" in r.output
    with pytest.raises(CheckpointError, match="no run config"):
        load_baseline(tmp_path / "missing")
    r = runner.invoke(app, ["train", "stage1", "--data", str(ds), "--out", str(tmp_path / "s"),
                            "--gt-mask", "--max-steps", "1", "--batch-size", "4",
                            "--val-max-frames", "4", "--no-progress"])  # fmt: skip
    assert r.exit_code == 0, r.output
    with pytest.raises(CheckpointError, match="want one of"):
        load_baseline(tmp_path / "s")
