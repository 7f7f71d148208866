"""Out-of-fold stage 2: folds dealt by sequence, stage-1 fold runs that leave their fold out, and
a stage 2 whose training frames get the outputs of the fold run that never saw them."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from egopose.cli import app
from egopose.models import ModelConfig
from egopose.runs import read_run_config
from egopose.runs.networks import load_networks, load_stage1
from egopose.runs.tensors import CheckpointError
from egopose.training.data import open_training_data
from egopose.training.folds import Fold, deal_folds, parse_fold
from egopose.training.stage2_task import Stage2Task

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.integers(1, 500), min_size=3, max_size=40),
    st.integers(2, 5),
    st.randoms(use_true_random=False),
)
def test_folds_are_balanced_and_do_not_depend_on_the_order_of_ids(
    lengths: list[int], n: int, rnd
) -> None:
    ids = [f"src-{i:03d}" for i in range(len(lengths))]
    frames = dict(zip(ids, lengths, strict=True))
    if len(ids) < n:
        with pytest.raises(ValueError, match=f"{n} folds need at least {n}"):
            deal_folds(frames, ids, n)
        return
    dealt = deal_folds(frames, ids, n)
    shuffled = list(ids)
    rnd.shuffle(shuffled)
    assert deal_folds(frames, shuffled, n) == dealt
    assert set(dealt) == set(ids) and set(dealt.values()) <= set(range(1, n + 1))
    load = [sum(frames[i] for i in ids if dealt[i] == k) for k in range(1, n + 1)]
    # longest-first to the lightest fold: no fold exceeds another by more than one sequence
    assert max(load) - min(load) <= max(lengths)
    assert min(load) > 0


def test_parse_fold_and_its_errors() -> None:
    assert parse_fold("2/3") == Fold(2, 3) and str(parse_fold(" 1 / 2 ")) == "1/2"
    for bad, match in (("3", "want K/N"), ("a/b", "want K/N"), ("0/3", "k must be in 1..3"),
                       ("4/3", "k must be in 1..3"), ("1/1", "n >= 2")):  # fmt: skip
        with pytest.raises(ValueError, match=match):
            parse_fold(bad)
    with pytest.raises(ValueError, match="no frame count"):
        deal_folds({"a": 3}, ["a", "b"], 2)


@pytest.fixture(scope="module")
def fold_runs(tiny_dataset: Path, tiny_trainer, tmp_path_factory: pytest.TempPathFactory):
    """The stage-1 run, its two fold runs (rendered masks) and an out-of-fold stage 2."""
    root = tmp_path_factory.mktemp("folds")
    common = ("--gt-mask", "--val-subjects", "procedural:1")
    tiny_trainer(tiny_dataset, "stage1", root / "s1", *common)
    for k in (1, 2):
        tiny_trainer(
            tiny_dataset, "stage1", root / f"f{k}", *common, "--fold", f"{k}/2", "--seed", str(k)
        )
    folds = ("--fold-run", str(root / "f1"), "--fold-run", str(root / "f2"))
    tiny_trainer(
        tiny_dataset, "stage2", root / "s2", *common, "--stage1-run", str(root / "s1"), *folds
    )
    return root


def test_fold_runs_leave_out_complementary_sequences(fold_runs: Path) -> None:
    main = read_run_config(fold_runs / "s1").require_dataset()
    f1, f2 = (read_run_config(fold_runs / f"f{k}").require_dataset() for k in (1, 2))
    assert main.fold is None and (f1.fold, f2.fold) == ((1, 2), (2, 2))
    assert f1.fold_sequences and f2.fold_sequences
    assert not set(f1.fold_sequences) & set(f2.fold_sequences)
    assert f1.val_subjects == f2.val_subjects == main.val_subjects == ("procedural:1",)
    assert f1.train_frames + f2.train_frames == main.train_frames  # each trains on the other fold
    saved = json.loads((fold_runs / "f1" / "config.json").read_text())["dataset"]
    assert saved["fold"] == [1, 2] and saved["fold_sequences"] == list(f1.fold_sequences)


def test_out_of_fold_stage2_trains_on_each_frame_from_the_run_that_left_it_out(
    fold_runs: Path, tiny_dataset: Path
) -> None:
    config = read_run_config(fold_runs / "s2")
    assert [u.path for u in config.fold_runs] == [(fold_runs / f"f{k}").resolve() for k in (1, 2)]
    assert config.model_config.stage2_motion_feature is False
    assert load_networks(fold_runs / "s2").stage2.uses_motion is False  # type: ignore[union-attr]
    data = open_training_data([tiny_dataset], fields=("mask",), window=30,
                              val_subjects=["procedural:1"], seed=0)  # fmt: skip
    task = Stage2Task(data, stage1_run=fold_runs / "s1", gt_mask=True, val_max_frames=4,
                      fold_runs=[fold_runs / "f1", fold_runs / "f2"])  # fmt: skip
    pool = data.train
    left_out = {
        sid: k for k in (1, 2)
        for sid in read_run_config(fold_runs / f"f{k}").require_dataset().fold_sequences
    }  # fmt: skip
    nets = {k: load_stage1(fold_runs / f"f{k}")[0] for k in (1, 2)}
    main = load_stage1(fold_runs / "s1")[0]
    rng = np.random.default_rng(0)
    fold = np.array([left_out[pool.sequence_ids[s]] for s in pool.sequence_of_frame])
    first = rng.permutation(len(pool))[: len(pool) // 2]
    for idx in (first, rng.permutation(len(pool))[: 3 * len(pool) // 4]):  # the memo, partly
        mirror = rng.random(len(idx)) < 0.5
        batch = task._batch(pool, idx, mirror)
        pb = task.inputs.build(pool.batch(idx, mirror), 1, pool.width)
        with torch.no_grad():
            want = {k: net(pb.mhi, pb.shape_input).keypoints for k, net in nets.items()}
            own = main(pb.mhi, pb.shape_input).keypoints
        for k in (1, 2):
            at = torch.from_numpy(np.flatnonzero(fold[idx] == k))
            assert len(at) > 0
            torch.testing.assert_close(batch.kp1[at], want[k][at], atol=1e-6, rtol=0)
            assert (batch.kp1[at] - own[at]).abs().max() > 1e-4  # not the stage-1 run's own
    assert batch.motion_feature is None
    val = task._batch(data.val, np.arange(4), np.zeros(4, bool))  # validation: the stage-1 run
    vpb = task.inputs.build(data.val.batch(np.arange(4), np.zeros(4, bool)), 1, data.val.width)
    with torch.no_grad():
        torch.testing.assert_close(val.kp1, main(vpb.mhi, vpb.shape_input).keypoints)


def test_fold_run_mistakes_are_named(fold_runs: Path, tiny_dataset: Path) -> None:
    data = open_training_data([tiny_dataset], fields=("mask",), window=30,
                              val_subjects=["procedural:1"], seed=0)  # fmt: skip

    def task(*runs: Path, stage1: Path = fold_runs / "s1") -> Stage2Task:
        return Stage2Task(data, stage1_run=stage1, gt_mask=True, val_max_frames=4, fold_runs=runs)

    with pytest.raises(ValueError, match=r"folds 1/n \.\. n/n once each, got 1/2"):
        task(fold_runs / "f1")
    with pytest.raises(CheckpointError, match="fold 2/2 twice"):
        task(fold_runs / "f2", fold_runs / "f2")
    with pytest.raises(ValueError, match="s1/config.json: not a fold run"):
        task(fold_runs / "s1", fold_runs / "f2")
    with pytest.raises(ValueError, match="itself the run of fold 1/2"):
        task(fold_runs / "f1", fold_runs / "f2", stage1=fold_runs / "f1")
    other = open_training_data([tiny_dataset], fields=("mask",), window=30,
                               val_subjects=["procedural:2"], seed=0)  # fmt: skip
    with pytest.raises(CheckpointError, match="validation subjects"):
        Stage2Task(other, stage1_run=fold_runs / "s1", gt_mask=True, val_max_frames=4,
                   fold_runs=[fold_runs / "f1", fold_runs / "f2"])  # fmt: skip


def test_fold_options_belong_to_their_stage(tiny_dataset: Path, tmp_path: Path) -> None:
    base = ["train", "stage2", "--data", str(tiny_dataset), "--no-progress", "--out"]
    r = CliRunner().invoke(app, [*base, str(tmp_path / "a"), "--stage1-run", "x", "--fold", "1/2"])
    assert r.exit_code == 2 and "--fold is for stage 1" in r.output
    r = CliRunner().invoke(app, ["train", "stage1", "--data", str(tiny_dataset), "--no-progress",
                                 "--out", str(tmp_path / "b"), "--fold", "3/2"])  # fmt: skip
    assert r.exit_code == 2 and "k must be in 1..2" in r.output
    r = CliRunner().invoke(app, ["train", "stage1", "--data", str(tiny_dataset), "--no-progress",
                                 "--out", str(tmp_path / "c"), "--fold-run", "x"])  # fmt: skip
    assert r.exit_code == 2 and "--fold-run is for stage 2" in r.output


def test_an_out_of_fold_stage2_evaluates(fold_runs: Path, tiny_dataset: Path) -> None:
    out = fold_runs / "eval"
    r = CliRunner().invoke(app, ["eval", "--data", str(tiny_dataset), "--runs",
                                 f"OOF={fold_runs / 's2'}", "--max-frames", "8", "--figure-frames",
                                 "0", "--no-progress", "--out", str(out)])  # fmt: skip
    assert r.exit_code == 0, r.output
    cell = json.loads((out / "results.json").read_text())["methods"]["OOF"]["keypoints_cm"]
    assert np.isfinite(cell["mean"]) and cell["mean"] > 0


def test_fold_records_are_checked_on_load() -> None:
    from egopose.runs.config import DatasetIdentity, RunConfig, UpstreamRun

    base = {"roots": ["/d"], "manifest_hash": "h", "camera": {}}
    base["head_to_camera_m"] = [0.0, 0.0, 0.0]
    assert DatasetIdentity.from_dict({**base, "fold": [2, 3]}).fold == (2, 3)
    for bad in ("12", [1.7, 2], [1, 1], [0, 2], [3, 2], [True, 2], [1, 2, 3]):
        with pytest.raises(ValueError, match="DatasetIdentity.fold"):
            DatasetIdentity.from_dict({**base, "fold": bad})
    ref = UpstreamRun("stage1", Path("/r"), "0" * 64)
    with pytest.raises(ValueError, match="only a stage-2 run"):
        RunConfig(stage="stage1", model=ModelConfig(), fold_runs=(ref,))
    assert RunConfig(stage="stage2", model=ModelConfig(), fold_runs=(ref,)).fold_runs == (ref,)
