"""The job lists of benchmarks/pool_ablation.py and benchmarks/paper_protocol.py: cumulative pools
selected at training time, the held-out actor never on a train side, one shared shape net, the
extra sources train-only and strided (the subprocess plumbing itself is the smoke run's)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))

import paper_protocol  # noqa: E402
import pool_ablation as pa  # noqa: E402
import protocol_jobs  # noqa: E402
import protocol_report  # noqa: E402
from egopose.motion import generate_sequence  # noqa: E402
from egopose.motion.folder import write_motion_folder  # noqa: E402


def _args(**kw: object) -> argparse.Namespace:
    base = {"max_steps": 0, "progress": False, "workers": 2, "procedural": 16, "max_frames": 0,
            "max_frames_per_sequence": 0, "source_stride": None, "beyond_paper": False}  # fmt: skip
    return argparse.Namespace(**{**base, **kw})


def _values(args: list[str], flag: str) -> list[str]:
    return [args[k + 1] for k, a in enumerate(args) if a == flag]


def test_pools_are_cumulative_and_selected_at_training_time(tmp_path: Path) -> None:
    assert pa.pool_sources("cmu") == ["cmu_mocap"]
    assert pa.pool_sources("hdm05") == ["cmu_mocap", "bandai_namco_1", "bandai_namco_2", "hdm05"]
    assert len(pa.pool_sources("procedural")) == 5
    with pytest.raises(ValueError, match="unknown pool 'x'"):
        pa.pool_sources("x")
    jobs = pa.train_jobs(tmp_path / "ds", tmp_path / "runs", ["cmu:05"], _args())
    assert len(jobs) == 1 + 3 * len(pa.POOLS)
    shape = str(tmp_path / "runs" / "shape")
    for job in jobs:
        args = job["args"]
        pool = job["name"].split("_")[0]
        want = pa.pool_sources("procedural" if pool == "shape" else pool)
        assert _values(args, "--sources") == want, job["name"]
        assert _values(args, "--val-subjects") == ["cmu:05"]
        assert _values(args, "--data") == [str(tmp_path / "ds")]
        if job["name"].endswith("_stage1"):
            assert _values(args, "--shape-run") == [shape]  # one shape net for every pool
        if job["name"].endswith("_motion_only"):
            assert "--shape-run" not in args and _values(args, "--variant") == ["motion_only"]
    evals = pa.eval_jobs(tmp_path / "ds", tmp_path / "runs", tmp_path / "eval", _args())
    assert [_values(j["args"], "--sources") for j in evals] == [["cmu_mocap"], ["hdm05"]]
    runs = evals[0]["args"][evals[0]["args"].index("--runs") + 1 :]
    assert (
        len(runs) == 10
        and runs[0].startswith("MotionOnly-cmu=")
        and runs[-1].endswith(str(Path("procedural") / "stage2"))
    )


def test_one_synth_with_named_test_subjects(tmp_path: Path) -> None:
    job = pa.synth_job(tmp_path, tmp_path / "ds", ["cmu:06", "acclaim:dg"], _args())
    args = job["args"]
    assert _values(args, "--test-subjects") == ["cmu:06", "acclaim:dg"]
    assert _values(args, "--split-method") == ["by-subject"]
    assert _values(args, "--train-only") == ["bandai_namco_1", "bandai_namco_2", "procedural"]
    strided = [v.split("=")[0] for v in _values(args, "--source-stride")]
    assert set(strided) <= set(_values(args, "--train-only")) and "hdm05" not in strided
    assert _values(args, "--source")[-1] == "procedural:16"


def test_the_held_out_actor_is_checked_and_the_table_reads_the_results() -> None:
    seqs = [{"id": "a", "subject": "acclaim:dg", "frames": 7},
            {"id": "b", "subject": "acclaim:bd", "frames": 5}]  # fmt: skip
    good = {"split": {"train": ["b"], "test": ["a"]}, "sequences": seqs}
    assert pa.check_held_out(good, "acclaim:dg") == 7
    for split in ({"train": ["a", "b"], "test": []}, {"train": ["b"], "test": []}):
        with pytest.raises(SystemExit, match="held-out acclaim:dg"):
            pa.check_held_out({"split": split, "sequences": seqs}, "acclaim:dg")
    results = {"by_subject": {"methods": {"FullModel-cmu": {"keypoints_cm": {"mean": 12.345}}}}}
    rows, text = pa.table(results, {"cmu": 1000})
    assert rows["cmu"]["FullModel/by_subject"] == 12.35 and rows["cmu"]["train_frames"] == 1000
    assert rows["cmu"]["MotionOnly/by_subject"] is None and rows["bandai1"]["train_frames"] is None
    assert "12.35" in text and "+procedural" in text


def test_cmu_split_subjects(tmp_path: Path) -> None:
    folder = tmp_path / "cmu"
    seeds = [10, 11, 12, 13, 14]
    subjects = ["01", "01", "05", "06", "07"]
    write_motion_folder([generate_sequence(s, 1.0, 30.0) for s in seeds], folder,
                        [f"t{s}.bvh" for s in seeds], subjects)  # fmt: skip
    test, val = pa.cmu_split_subjects(folder, None)
    names = {s.split(":")[1] for s in [*test, *val]}
    assert test and val and not set(test) & set(val) and names <= set(subjects)
    assert "01" not in {s.split(":")[1] for s in test}  # 40 % of the frames: not a quarter


def test_paper_protocol_extra_sources_are_train_only_and_strided(tmp_path: Path) -> None:
    args = paper_protocol.synth_job(tmp_path, tmp_path / "ds", _args())["args"]
    extra = [name for name, _ in paper_protocol.EXTRA_SOURCES]
    assert _values(args, "--train-only") == extra == ["bandai_namco_1", "bandai_namco_2", "hdm05"]
    sources = _values(args, "--source")
    assert len(sources) == 4 and sources[0] == f"bvh:{(tmp_path / 'cmu_mocap').resolve()}"
    assert sources[3] == f"amc:{(tmp_path / 'hdm05').resolve()}"
    assert _values(args, "--source-stride") == ["bandai_namco_2=12", "hdm05=3"]
    over = paper_protocol.synth_job(tmp_path, tmp_path / "ds", _args(source_stride=["hdm05=1"]))
    assert _values(over["args"], "--source-stride") == ["bandai_namco_2=12"]
    with pytest.raises(SystemExit, match="strides are for the extra sources"):
        paper_protocol.synth_job(tmp_path, tmp_path / "ds", _args(source_stride=["cmu_mocap=2"]))


def test_jobs_resume_and_a_new_dataset_reruns_the_rest(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    ran: list[str] = []
    monkeypatch.setattr(protocol_jobs, "run_job", lambda job, log: ran.append(job["name"]) or 1.0)
    state = tmp_path / "state.json"
    jobs = [{"name": "synth", "args": ["synth", "a"]}, {"name": "train", "args": ["train"]}]
    protocol_jobs.run_jobs(jobs, state, lambda _: None)
    protocol_jobs.run_jobs(jobs, state, lambda _: None)  # all done: nothing runs
    assert ran == ["synth", "train"]
    jobs[1]["args"] = ["train", "--lr", "1"]  # one job changed: only it reruns
    protocol_jobs.run_jobs(jobs, state, lambda _: None)
    assert ran == ["synth", "train", "train"]
    jobs[0]["args"] = ["synth", "b"]  # another dataset: everything after it reruns
    protocol_jobs.run_jobs(jobs, state, lambda _: None)
    assert ran[3:] == ["synth", "train"]
    assert set(protocol_jobs.read_state(state)) == {"synth", "train"}
    assert protocol_jobs.select_jobs(jobs, ["train"]) == [jobs[1]]
    with pytest.raises(SystemExit, match="unknown jobs"):
        protocol_jobs.select_jobs(jobs, ["nope"])


def test_paper_protocol_jobs_share_the_pool_shape_net_and_add_the_beyond_paper_rows(
    tmp_path: Path,
) -> None:
    ds, runs, ev = tmp_path / "ds", tmp_path / "runs", tmp_path / "eval"
    jobs = {j["name"]: j["args"] for j in paper_protocol._jobs(ds, runs, ev, _args())}
    assert "cmu_shape" not in jobs  # FullModel-CMUonly uses the pool's shape net and its masks
    assert _values(jobs["cmu_stage1"], "--shape-run") == [str(runs / "shape")]
    assert _values(jobs["cmu_stage1"], "--sources") == ["cmu_mocap"]
    assert not set(paper_protocol.BEYOND_PAPER_JOBS) & set(jobs)
    more = {
        j["name"]: j["args"] for j in paper_protocol._jobs(ds, runs, ev, _args(beyond_paper=True))
    }
    assert set(more) - set(jobs) == set(paper_protocol.BEYOND_PAPER_JOBS)
    for name in ("attitude_stage1", "bys_attitude_stage1"):
        assert _values(more[name], "--attitude") == ["head"] and "--attitude-snap" in more[name]
    for name in ("attitude_stage2", "bys_attitude_stage2"):  # stage 2 longer than the preset's
        assert _values(more[name], "--max-steps") == [str(paper_protocol.ATTITUDE_STAGE2_STEPS)]
    smoke = paper_protocol._jobs(ds, runs, ev, _args(beyond_paper=True, max_steps=2))
    assert [_values(j["args"], "--max-steps") for j in smoke if j["name"] == "attitude_stage2"] == [
        ["2"]
    ]  # a smoke run's steps are the only ones
    assert _values(more["bys_attitude_stage1"], "--shape-run") == [str(runs / "bys" / "shape")]
    for name in ("bys_attitude_stage1", "bys_attitude_stage2", "bys_xr_egopose", "bys_head_only"):
        assert _values(more[name], "--split-method") == ["by-subject"]

    def runs_of(args: list[str]) -> list[str]:  # --runs takes every argument after it
        return args[args.index("--runs") + 1 :]

    scored = runs_of(more["eval_by_subject"])
    att = runs / "bys" / paper_protocol.ATTITUDE_RUNS
    assert f"{paper_protocol.ATTITUDE_ROW}={att / 'stage2'}" in scored
    assert {r.split("=")[0] for r in scored} >= {"xr-egopose", "pd-egopose", "HeadOnly"}
    assert f"{paper_protocol.ATTITUDE_STAGE1_ROW}={att / 'stage1'}" in scored
    assert f"Stage1={runs / 'bys' / 'stage1'}" in runs_of(jobs["eval_by_subject"])
    assert len(runs_of(more["eval_paper"])) == len(runs_of(jobs["eval_paper"])) + 3
    # Stage 1 on the rendered masks, on each split (issue #13 item 4), reads no shape run.
    gt = paper_protocol.GTMASK_ROW
    assert f"{gt}={runs / 'stage1_gtmask'}" in runs_of(more["eval_paper"])
    assert f"{gt}={runs / 'bys' / 'stage1_gtmask'}" in scored
    for name in ("stage1_gtmask", "bys_stage1_gtmask"):
        assert "--gt-mask" in more[name] and "--shape-run" not in more[name]
    assert _values(more["bys_stage1_gtmask"], "--split-method") == ["by-subject"]


def _cells(**cm: float) -> dict:
    """A results.json of these keypoint errors (cm) only."""
    return {"methods": {k: {"keypoints_cm": {"mean": v}} for k, v in cm.items()}}


def test_paper_protocol_image_branch_targets_of_issue_13() -> None:
    results = {
        "paper": _cells(**{"FullModel": 16.0, "MotionOnly": 16.9, "ShapeOnly": 15.0,
                          "AllStand": 20.0, "Stage1": 16.5, "Stage1-gtmask": 16.0}),
        "by_subject": _cells(**{"FullModel": 11.5, "MotionOnly": 12.0, "ShapeOnly": 14.0,
                               "AllStand": 16.0}),
    }  # fmt: skip
    b = protocol_report.image_branch(results)
    paper, bys = b["paper"], b["by_subject"]
    assert paper["shape_only_over_allstand"]["value"] == 0.75
    assert paper["shape_only_over_allstand"]["met"]  # at the line
    assert paper["mask_gap_cm"]["value"] == pytest.approx(0.5) and paper["mask_gap_cm"]["met"]
    assert paper["ahead_of_motion_only_cm"]["value"] == pytest.approx(0.9)
    assert not paper["ahead_of_motion_only_cm"]["met"]  # the paper split asks 1 cm
    assert bys["ahead_of_motion_only_cm"]["met"]  # 0.5 cm by subject
    assert bys["shape_only_over_allstand"]["value"] == 0.875
    assert not bys["shape_only_over_allstand"]["met"]
    assert "mask_gap_cm" not in bys  # no Stage1-gtmask scored there


def test_paper_protocol_refinement_is_stage_2_over_its_own_stage_1() -> None:
    results = {
        "by_subject": _cells(**{"FullModel": 11.9, "Stage1": 12.0, "FullModel+attitude": 11.6,
                               "Stage1+attitude": 12.1}),
        "paper": _cells(**{"FullModel+attitude": 16.0, "Stage1+attitude": 16.49}),
    }  # fmt: skip
    r = protocol_report.refinement(results)
    assert r["by_subject"]["FullModel"]["gain_cm"] == pytest.approx(0.1)
    assert not r["by_subject"]["FullModel"]["met"]
    assert r["by_subject"]["FullModel+attitude"]["gain_cm"] == pytest.approx(0.5)
    assert r["by_subject"]["FullModel+attitude"]["met"]
    assert "FullModel" not in r["paper"]  # no Stage1 row: nothing to compare
    assert r["paper"]["FullModel+attitude"]["gain_cm"] == pytest.approx(0.49)
    assert not r["paper"]["FullModel+attitude"]["met"]


def test_paper_protocol_headline_ratio_and_baseline_margins() -> None:
    results = {
        "by_subject": _cells(**{"FullModel": 9.0, "FullModel+attitude": 8.0, "AllStand": 14.0,
                               "xr-egopose": 8.6, "pd-egopose": 10.0, "HeadOnly": 12.0}),
        "paper": _cells(FullModel=9.0, AllStand=12.0, **{"xr-egopose": 9.5}),
    }  # fmt: skip
    h = protocol_report.headline(results)
    full, att = h["by_subject"]["FullModel"], h["by_subject"]["FullModel+attitude"]
    assert full["over_allstand"] == pytest.approx(9 / 14, abs=1e-3) and not full["met"]
    assert att["over_allstand"] == pytest.approx(8 / 14, abs=1e-3)
    assert att["ahead_of_xr-egopose_cm"] == pytest.approx(0.6) and att["met"]
    paper = h["paper"]["FullModel"]  # 0.75 > 0.70 although ahead of xr-egopose
    assert paper["ahead_of_xr-egopose_cm"] == pytest.approx(0.5) and not paper["met"]
    assert "FullModel+attitude" not in h["paper"]
    results["by_subject"]["methods"]["xr-egopose"]["keypoints_cm"]["mean"] = 8.5  # exactly 0.5
    assert protocol_report.headline(results)["by_subject"]["FullModel+attitude"]["met"]
    del results["paper"]["methods"]["AllStand"]
    assert "paper" not in protocol_report.headline(results)


def test_dependencies_follow_outputs_runs_and_the_first_user_of_a_shape_run() -> None:
    jobs = [
        {"name": "synth", "args": ["synth", "--out", "/w/ds"]},
        {"name": "shape", "args": ["train", "shape", "--data", "/w/ds", "--out", "/w/shape"]},
        {"name": "xr", "args": ["train", "xr_egopose", "--data", "/w/ds", "--out", "/w/xr"]},
        {"name": "s1", "args": ["train", "stage1", "--data", "/w/ds", "--shape-run", "/w/shape",
                                "--out", "/w/s1"]},
        {"name": "mo", "args": ["train", "stage1", "--data", "/w/ds", "--shape-run", "/w/shape",
                                "--out", "/w/mo"]},
        {"name": "s2", "args": ["train", "stage2", "--data", "/w/ds", "--stage1-run", "/w/s1",
                                "--out", "/w/s2"]},
        {"name": "eval", "args": ["eval", "--data", "/w/ds", "--runs", "A=/w/s2", "B=/w/xr",
                                  "--out", "/w/eval"]},
    ]  # fmt: skip
    deps = protocol_jobs.dependencies(jobs)
    assert deps["synth"] == set() and deps["shape"] == deps["xr"] == {"synth"}
    assert deps["s1"] == {"synth", "shape"}
    assert deps["mo"] == {"synth", "shape", "s1"}  # s1 fills the shape run's mask cache first
    assert deps["s2"] == {"synth", "s1"} and deps["eval"] == {"synth", "s2", "xr"}
    jobs[4]["after"] = ["xr", "later"]  # named earlier jobs only
    assert protocol_jobs.dependencies(jobs)["mo"] == {"synth", "shape", "s1", "xr"}
    chain = protocol_jobs.dependencies(pa.train_jobs(Path("/ds"), Path("/r"), ["cmu:05"], _args()))
    stage1 = [f"{p}_stage1" for p, _ in pa.POOLS]
    for before, job in zip(stage1, stage1[1:], strict=False):
        assert before in chain[job]  # each pool's stage 1 after the previous pool's


def test_lanes_run_independent_jobs_together_and_dependents_after(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import subprocess

    marks = tmp_path / "marks"

    def fake_command(job: dict) -> list[str]:  # sleeps; prints its thread count; may fail
        name, fails = job["name"], "boom" in job["args"]
        code = "\n".join([
            "import os, sys, time",
            f"open({str(marks)!r}, 'a').write('start {name} %f\\n' % time.time())",
            f"time.sleep({0.3 if name == 'b' else 0.6})",  # b ends well before a
            f"print('{name} done', os.environ['OMP_NUM_THREADS'])",
            f"open({str(marks)!r}, 'a').write('end {name} %f\\n' % time.time())",
            f"sys.exit({3 if fails else 0})",
        ])  # fmt: skip
        return [sys.executable, "-c", code]

    monkeypatch.setattr(protocol_jobs, "_command", fake_command)
    jobs = [
        {"name": "a", "args": ["train", "--out", "/w/a"]},
        {"name": "b", "args": ["train", "--out", "/w/b"]},
        {"name": "c", "args": ["eval", "--runs", "X=/w/a", "--out", "/w/c"]},
    ]
    lines: list[str] = []
    state = protocol_jobs.run_jobs(jobs, tmp_path / "state.json", lines.append, lanes=2)
    # a and b start together on one thread each; c, the only job left, takes both lanes
    assert set(state) == {"a", "b", "c"} and state["a"]["threads"] == state["b"]["threads"] == 1
    assert state["c"]["threads"] == 2
    t = {}
    for line in marks.read_text().splitlines():
        what, name, when = line.split()
        t[what, name] = float(when)
    assert t["start", "b"] < t["end", "a"] and t["start", "a"] < t["end", "b"]  # side by side
    assert t["start", "c"] >= t["end", "a"]  # after the run it scores
    assert any(ln.startswith("[a]") and "a done 1" in ln for ln in lines)  # its last line
    assert any(ln.startswith("[c]") and "c done 2" in ln for ln in lines)
    lines.clear()
    protocol_jobs.run_jobs(jobs, tmp_path / "state.json", lines.append, lanes=2)
    assert [ln.split(" (")[0] for ln in lines] == ["[done] a", "[done] b", "[done] c"]
    broken = [{"name": "d", "args": ["boom", "--out", "/w/d"]},
              {"name": "e", "args": ["train", "--out", "/w/e"]},
              {"name": "f", "args": ["eval", "--runs", "X=/w/d", "--out", "/w/f"]}]  # fmt: skip
    with pytest.raises(subprocess.CalledProcessError, match=r"\['d'\]"):
        protocol_jobs.run_jobs(broken, tmp_path / "s2.json", lines.append, lanes=2)
    recorded = protocol_jobs.read_state(tmp_path / "s2.json")
    assert set(recorded) == {"e"}  # the job beside the failure finished; its dependent never ran


def test_lanes_option_refuses_fewer_than_one(capsys: pytest.CaptureFixture[str]) -> None:
    ap = argparse.ArgumentParser()
    protocol_jobs.add_lanes_option(ap)
    assert ap.parse_args([]).lanes == 2 and ap.parse_args(["--lanes", "1"]).lanes == 1
    with pytest.raises(SystemExit):
        ap.parse_args(["--lanes", "0"])
    assert "--lanes: must be >= 1, got 0" in capsys.readouterr().err
