"""``egopose eval`` end to end on a tiny procedural dataset with tiny trained runs: the table, the
``results.json`` schema, scores recomputed independently, chunking and causal-RNN invariances,
and argument errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from egopose.cli import app
from egopose.data import SyntheticDataset
from egopose.evaluation.metrics import METRICS, VISIBILITY_CLASSES, mpjpe_cm
from egopose.evaluation.run_predictor import RunPredictor
from egopose.skeleton.keypoints import KEYPOINTS

runner = CliRunner()


@pytest.fixture(scope="module")
def runs(
    tmp_path_factory: pytest.TempPathFactory, tiny_dataset: Path, tiny_trainer
) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("eval_cli")
    ds = tiny_dataset
    out = {"ds": ds, "shape": root / "shape", "s1": root / "s1", "s2": root / "s2"}
    tiny_trainer(ds, "shape", out["shape"])
    tiny_trainer(ds, "stage1", out["s1"], "--shape-run", str(out["shape"]))
    tiny_trainer(ds, "stage2", out["s2"], "--stage1-run", str(out["s1"]))
    out["rnn"] = root / "rnn"
    tiny_trainer(
        ds, "stage1", out["rnn"], "--gt-mask", "--variant", "stage1_rnn", "--clip-frames", "4"
    )
    out["motion"] = root / "motion"
    tiny_trainer(ds, "stage1", out["motion"], "--variant", "motion_only")
    out["head_only"] = root / "head_only"
    tiny_trainer(ds, "head_only", out["head_only"])
    return out


def test_eval_end_to_end(runs: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "eval"
    args = ["eval", "--data", str(runs["ds"]), "--runs", str(runs["s2"]), str(runs["s1"])]
    args += ["--runs", str(runs["rnn"]), "--runs", f"Motion={runs['motion']}"]
    args += ["--out", str(out), "--no-progress", "--figure-frames", "2"]
    r = runner.invoke(app, args)
    assert r.exit_code == 0, r.output
    # Columns in the paper's order; a renamed run goes after the paper's methods.
    names = ["Stage1", "Stage1RNN-gtmask", "FullModel", "AllStand", "AllSit", "Motion"]
    lines = r.output.splitlines()
    header = next(line for line in lines if "FullModel" in line)
    assert header.split() == names
    for row in ("Keypoints", "Head V1", "Head V2"):
        (line,) = [x for x in lines if x.startswith(row)]
        assert line.count("(") == len(names)

    results = json.loads((out / "results.json").read_text())
    assert set(results) == {"dataset", "split", "n_frames", "methods"}
    ds = SyntheticDataset(str(runs["ds"]), "test", fields=())
    assert results["split"] == "test" and results["n_frames"] == len(ds)
    assert list(results["methods"]) == names
    counts = results["dataset"]["visibility_frames"]
    assert sum(counts.values()) == len(ds)
    for entry in results["methods"].values():
        for m in METRICS:
            assert set(entry[m]) == {"mean", "std"} and entry[m]["std"] >= 0
        assert set(entry["per_keypoint_cm"]) == set(KEYPOINTS)
        mean_per_kp = np.mean([entry["per_keypoint_cm"][k]["mean"] for k in KEYPOINTS])
        assert entry["keypoints_cm"]["mean"] == pytest.approx(mean_per_kp)
        by = entry["by_visibility"]
        assert [by[c]["n_frames"] for c in VISIBILITY_CLASSES] == [
            counts[c] for c in VISIBILITY_CLASSES
        ]
        assert 0 <= entry["head_f_deg"]["mean"] <= 180
        # By subject: the frames add up and the subject means recombine to the overall mean.
        subj = entry["by_subject"]
        assert sum(v["n_frames"] for v in subj.values()) == len(ds)
        assert set(subj) == {ds.records[s]["subject"] for s in range(ds.num_sequences)}
        pooled = sum(v["n_frames"] * v["keypoints_cm"]["mean"] for v in subj.values()) / len(ds)
        assert pooled == pytest.approx(entry["keypoints_cm"]["mean"])
    # The AllStand score recomputed from the train side's standing frames, independently.
    train = SyntheticDataset(str(runs["ds"]), "train", fields=())
    g = train.array("g")
    stand = train.array("keypoints_body_m")[g >= 0.95].astype(np.float64).mean(0)
    gt = ds.array("keypoints_body_m").astype(np.float64)
    expect = mpjpe_cm(np.broadcast_to(stand, gt.shape), gt)
    got = results["methods"]["AllStand"]["keypoints_cm"]
    assert got["mean"] == pytest.approx(expect.mean()) and got["std"] == pytest.approx(expect.std())
    md = (out / "results.md").read_text()
    assert "| Keypoints |" in md and "FullModel" in md and "## By subject" in md
    for fig in ("per_keypoint.png", "visibility.png", "qualitative.png"):
        assert (out / fig).stat().st_size > 5000


def test_eval_routes_baseline_runs_to_their_predictor(
    runs: dict[str, Path], tmp_path: Path
) -> None:
    out = tmp_path / "eval"
    args = ["eval", "--data", str(runs["ds"]), "--runs", str(runs["head_only"])]
    args += ["--baselines", "AllStand", "--out", str(out), "--no-progress", "--figure-frames", "0"]
    r = runner.invoke(app, args)
    assert r.exit_code == 0, r.output
    methods = json.loads((out / "results.json").read_text())["methods"]
    assert list(methods) == ["HeadOnly", "AllStand"]
    assert np.isfinite(methods["HeadOnly"]["keypoints_cm"]["mean"])


def test_eval_smooth_adds_smoothed_columns_and_the_temporal_table(
    runs: dict[str, Path], tmp_path: Path
) -> None:
    out = tmp_path / "smooth"
    args = ["eval", "--data", str(runs["ds"]), "--runs", str(runs["motion"]), "--smooth"]
    args += ["--baselines", "AllStand", "--out", str(out), "--no-progress", "--figure-frames", "0"]
    r = runner.invoke(app, args)
    assert r.exit_code == 0, r.output
    results = json.loads((out / "results.json").read_text())
    methods = results["methods"]
    assert list(methods) == ["MotionOnly", "MotionOnly+smooth", "AllStand"]
    smoothing = methods["MotionOnly+smooth"]["source"]["smoothing"]
    assert smoothing["filter"] == "one_euro+lookahead" and smoothing["latency_frames"] == 1
    terms = results["dataset"]["temporal"]["accel_terms"]
    ds = SyntheticDataset(str(runs["ds"]), "test", fields=())
    assert terms == sum(int(rec["frames"]) - 2 for rec in ds.records)
    for entry in methods.values():
        assert entry["accel_error_cm"]["mean"] >= 0 and entry["jitter_ratio"] >= 0
    assert methods["AllStand"]["jitter_cm"]["mean"] == pytest.approx(0.0, abs=1e-9)  # constant
    lines = r.output.splitlines()
    assert sum(line.startswith("Keypoints") for line in lines) == 1
    for row in ("Accel error", "Jitter", "Jitter / truth"):
        (line,) = [x for x in lines if x.split("  ")[0] == row]
        assert len(line[len(row) :].split()) in (3, 6)  # 3 ratios, or 3 "mean (std)" cells


def test_run_predictor_is_invariant_to_batching_and_causal(runs: dict[str, Path]) -> None:
    ds = SyntheticDataset(str(runs["ds"]), "test", fields=())
    idx = np.arange(len(ds))
    some = np.array([len(ds) - 1, 3, 17])
    for run in ("s2", "rnn"):
        whole = RunPredictor(runs[run], batch_size=64).predict(ds, idx)
        parts = RunPredictor(runs[run], batch_size=5).predict(ds, some)
        np.testing.assert_allclose(parts.keypoints, whole.keypoints[some], atol=1e-5)
        np.testing.assert_allclose(parts.f, whole.f[some], atol=1e-5)
        if run == "s2":  # masks shared with a stage-1 run on the same shape run: same numbers
            cache: dict = {}
            RunPredictor(runs["s1"], mask_cache=cache).predict(ds, idx)
            (memo,) = cache.values()
            shared = RunPredictor(runs[run], mask_cache=cache).predict(ds, idx)
            assert next(iter(cache.values())) is memo
            np.testing.assert_allclose(shared.keypoints, whole.keypoints, atol=1e-6)


def test_eval_argument_errors(runs: dict[str, Path], tmp_path: Path) -> None:
    base = ["eval", "--data", str(runs["ds"]), "--out", str(tmp_path / "e"), "--no-progress"]
    r = runner.invoke(app, [*base, "--runs", str(runs["shape"])])
    assert r.exit_code == 1 and "'shape'" in r.output
    r = runner.invoke(app, [*base, "--baselines", "AllFly"])
    assert r.exit_code != 0 and "AllFly" in r.output
    r = runner.invoke(app, [*base, "--runs", str(runs["s1"]), str(runs["s1"]), "--baselines", ""])
    assert r.exit_code == 1 and "appear twice" in r.output
    r = runner.invoke(app, [*base, "--subset", "train"])
    assert r.exit_code == 2 and "'test', 'all'" in r.output
    assert not (tmp_path / "e" / "results.json").exists()


def test_eval_split_all_scores_every_frame(runs: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "all"
    args = ["eval", "--data", str(runs["ds"]), "--out", str(out), "--subset", "all"]
    r = runner.invoke(app, [*args, "--baselines", "AllStand", "--no-progress", "--max-frames", "7"])
    assert r.exit_code == 0, r.output
    results = json.loads((out / "results.json").read_text())
    everything = SyntheticDataset(str(runs["ds"]), "all", fields=())
    assert results["split"] == "all" and results["n_frames"] == 7
    assert results["dataset"]["frames_in_split"] == len(everything)
    assert list(results["methods"]) == ["AllStand"]


def test_split_views_and_the_trained_on_test_warning(
    runs: dict[str, Path], tmp_path: Path, tiny_trainer
) -> None:
    ds = runs["ds"]
    # A run trained on the by-subject split's train side has seen some paper-test sequences.
    by_subject = tmp_path / "by_subject"
    view = ["--split-method", "by-subject", "--sources", "procedural"]
    tiny_trainer(ds, "stage1", by_subject, "--variant", "motion_only", *view)
    info = json.loads((by_subject / "config.json").read_text())["dataset"]
    train_side = SyntheticDataset(ds, "train", fields=(), split_method="by-subject")
    assert info["train_sequences"] == sorted(r["id"] for r in train_side.records)
    assert info["split"]["method"] == "by-subject"
    base = ["eval", "--data", str(ds), "--runs", str(by_subject), "--baselines", "AllStand"]
    base += ["--no-progress", "--figure-frames", "0"]
    # Scoring every sequence scores the ones it was trained on: a warning says how many.
    r = runner.invoke(app, [*base, "--out", str(tmp_path / "all"), "--subset", "all"])
    assert r.exit_code == 0, r.output
    n_all = len(SyntheticDataset(ds, "all", fields=()).sequence_ids)
    assert f"was trained on {len(info['train_sequences'])} of the {n_all} scored" in r.output
    # Scored on its own split's test side, nothing it was trained on is scored.
    args = [*base, "--out", str(tmp_path / "own"), "--split-method", "by-subject"]
    r = runner.invoke(app, args)
    assert r.exit_code == 0, r.output
    assert "was trained on" not in r.output
    res = json.loads((tmp_path / "own" / "results.json").read_text())
    test_side = SyntheticDataset(ds, "test", fields=(), split_method="by-subject")
    assert res["n_frames"] == len(test_side)
