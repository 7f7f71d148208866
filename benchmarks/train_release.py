"""Train the models the package ships (``egopose infer --run pretrained``; docs/model_card.md).

One resumable command, every step an ``egopose`` command a user could type (printed first):

1. ``egopose synth`` of every source we may train on: all CMU sequences, Bandai Namco 1 and 2,
   HDM05 and 24 procedural sequences, the ``by-subject`` split with **named test subjects held
   out of every model**: CMU 07 and 08, the HDM05 actor dg and procedural 0 and 1. Bandai Namco
   1 and 2 are train-only (their actor is not given per file, so no subject can be held out),
   Bandai Namco 2 at a frame stride of 12 (its 400 clips are much alike).
2. ``pretrained`` (the default model): the shape net, stage 1 and stage 2 on the train side,
   validated on the whole CMU subject 06 (held out of training), with the ``cpu`` preset's
   architecture and shape-net recipe (10000 steps × 16 in bf16, with the coordinate maps the
   preset leaves out) and longer downstream stages: stage 1 4000 × 64 (preset 2000), stage 2
   4000 × 32 (1000). Stage 1 takes the head's attitude against gravity
   (``--attitude head``, beyond the paper: :mod:`egopose.features.attitude`, the f and u heads
   only) and snaps its head to it (``--attitude-snap``: :mod:`egopose.models.attitude_snap`).
   The run folders name the recipe: ``shape-10000-bf16``,
   ``stage1-attitude-head-snap-shape-10000-bf16`` and ``stage2-attitude-head-snap-shape-10000-bf16``
   (the release before: ``*-shape-6000``, 6000 fp32 steps), so an earlier recipe's runs in the
   same work folder stay beside them as the comparison (docs/model_card.md).
3. ``pretrained-permissive``: the same on CMU and procedural motion only (``--sources``), for
   users who may not use weights made from CC BY-NC or CC BY-SA data (docs/model_card.md).
4. ``egopose eval`` of both on the held-out test side (whole subjects neither model saw), with
   AllStand / AllSit, per subject.
5. Package: both models into ``src/egopose/pretrained/`` (:func:`egopose.runs.bundle.write_bundle`:
   weights, configs with relative upstream paths, the AllStand / AllSit poses of each model's
   own training side, every file's sha256 in ``models.json``) with their held-out numbers.

The shipped model is the one the model card scores: it never saw the test subjects, so its
numbers are held-out numbers of the very weights a user runs (no twin needed), at the price of
those subjects' frames (docs/model_card.md, "Choices").

Run (resumable: finished jobs are recorded in ``WORK/release_state.json``; an interrupted
``egopose train`` continues from its checkpoint)::

    .venv/bin/python benchmarks/train_release.py --data ../shared/data --work out/release

``--lanes 2`` (the default) runs two jobs at once, one thread each (benchmarks/protocol_jobs.py);
``--lanes 1`` runs them in order on every thread. Then ``--package-only`` rewrites
``src/egopose/pretrained`` from the finished runs.
``--ablation`` also trains ``pretrained``'s MotionOnly and ShapeOnly stage 1 (its recipe with one
branch removed) and scores them beside FullModel and Stage1 in ``WORK/eval/ablation``
(docs/model_card.md, "What each branch gives"); packaging ships them beside ``pretrained``
(``--run pretrained:motion_only``, ``pretrained:shape_only``; ``egopose demo`` scores them).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from egopose.atomic import write_json_atomic  # noqa: E402
from protocol_jobs import add_lanes_option, run_jobs, select_jobs  # noqa: E402

SOURCES = (
    ("cmu_mocap", "bvh"),
    ("bandai_namco_1", "bvh"),
    ("bandai_namco_2", "bvh"),
    ("hdm05", "amc"),
)
PROCEDURAL = 24
TRAIN_ONLY = ("bandai_namco_1", "bandai_namco_2")
STRIDES = {"bandai_namco_2": 12}
TEST_SUBJECTS = ("cmu:07", "cmu:08", "acclaim:dg", "procedural:0", "procedural:1")
VAL_SUBJECTS = ("cmu:06",)
STEPS = {"shape": 10000, "stage1": 4000, "stage2": 4000}
ATTITUDE = "head"
"""Where stage 1 of the shipped models takes the attitude (``egopose train stage1 --attitude``;
``"off"`` for the paper's input)."""
SNAP = True
"""Whether stage 1 snaps its head to the attitude's gravity (``--attitude-snap``)."""


ATTITUDE_ARGS = (
    ["--attitude", ATTITUDE, *(["--attitude-snap"] if SNAP else [])] if ATTITUDE != "off" else []
)
ATTITUDE_SUFFIX = f"-attitude-{ATTITUDE}{'-snap' if SNAP else ''}" if ATTITUDE != "off" else ""
"""The stage-1 arguments and the run-folder suffix of :data:`ATTITUDE`."""
COORD_MAPS = True
"""Whether the shipped shape nets take the coordinate maps, which the ``cpu`` preset leaves out
(docs/training.md, "Coordinate maps"). A release without them (``False``: 2026-12-24, its runs
in the ``*-nocoord`` folders beside these) scored better on the held-out mocap but not on videos
through an unseen lens, so it was not shipped (docs/model_card.md, "Without the coordinate
maps")."""
PRECISION = "bf16"
"""The number format of the shipped shape nets' training (``--precision``): bf16, as the ``cpu``
preset's shape net (docs/training.md, "bf16"); the release before trained 6000 steps in fp32.
On a CPU without native bf16 it is emulated and slower than fp32 (the release's times are the
development machine's, AVX-512 BF16)."""
SHAPE_ARGS = ("--coord-maps" if COORD_MAPS else "--no-coord-maps", "--precision", PRECISION)
SHAPE_SUFFIX = (
    f"-shape-{STEPS['shape']}{'' if PRECISION == 'fp32' else '-' + PRECISION}"
    f"{'' if COORD_MAPS else '-nocoord'}"
)
"""The run-folder suffix of the shape net's recipe (its steps, the number format unless fp32,
``-nocoord`` without the maps), on every run trained on it."""


def run_folders(runs: Path) -> dict[str, Path]:
    """The run folder of each stage of a model, named by its recipe (attitude, shape steps)."""
    suffix = ATTITUDE_SUFFIX + SHAPE_SUFFIX
    return {
        "shape": runs / SHAPE_SUFFIX[1:],
        "stage1": runs / f"stage1{suffix}",
        "stage2": runs / f"stage2{suffix}",
    }


MODELS: dict[str, dict[str, Any]] = {
    "pretrained": {
        "sources": None,
        "description": "The default model: FullModel (shape net, stage 1, stage 2) at the cpu "
        "preset's architecture, trained on CMU, Bandai Namco 1 and 2, HDM05 and procedural "
        "motion.",
        "licences": {
            "cmu_mocap": "CMU Graphics Lab Motion Capture Database: free for research and "
            "commercial use",
            "bandai_namco_1": "CC BY-NC 4.0 (non-commercial)",
            "bandai_namco_2": "CC BY-NC 4.0 (non-commercial)",
            "hdm05": "CC BY-SA 3.0 (share-alike)",
            "procedural": "egopose's own motion (MIT)",
        },
        "use": "research and other non-commercial use (trained on CC BY-NC 4.0 data)",
    },
    "pretrained-permissive": {
        "sources": ("cmu_mocap", "procedural"),
        "description": "FullModel at the cpu preset's architecture trained on CMU and "
        "procedural motion only.",
        "licences": {
            "cmu_mocap": "CMU Graphics Lab Motion Capture Database: free for research and "
            "commercial use",
            "procedural": "egopose's own motion (MIT)",
        },
        "use": "any use, commercial included (no CC BY-NC or CC BY-SA data)",
    },
}


def synth_args(data: Path, ds: Path, progress: bool, procedural: int = PROCEDURAL) -> list[str]:
    args = ["synth"]
    for name, kind in SOURCES:
        args += ["--source", f"{kind}:{data / name}"]
    args += ["--source", f"procedural:{procedural}"]
    for name in TRAIN_ONLY:
        args += ["--train-only", name]
    for name, k in STRIDES.items():
        args += ["--source-stride", f"{name}={k}"]
    args += ["--split-method", "by-subject"]
    for subject in TEST_SUBJECTS:
        args += ["--test-subjects", subject]
    args += ["--workers", "2", "--out", str(ds)]
    return args if progress else [*args, "--no-progress"]


def ablation_folders(runs: Path) -> dict[str, Path]:
    """``pretrained``'s ablation run folders by variant (``--ablation``)."""
    return {
        "motion_only": runs / f"motion_only{ATTITUDE_SUFFIX}",
        "shape_only": runs / f"shape_only{SHAPE_SUFFIX}",  # no motion window, so no attitude
    }


def ablation_jobs(work: Path, args: argparse.Namespace) -> list[dict]:
    """``pretrained``'s MotionOnly and ShapeOnly stage 1 and one evaluation of the branches."""
    ds, runs = work / "dataset", work / "runs" / "pretrained"
    folders = run_folders(runs)
    common = ["--data", str(ds), "--preset", "cpu", "--max-steps", str(STEPS["stage1"])]
    for s in VAL_SUBJECTS:
        common += ["--val-subjects", s]
    if not args.progress:
        common.append("--no-progress")
    motion_only, shape_only = ablation_folders(runs).values()
    score = ["eval", "--data", str(ds)]
    for method, run in (
        ("FullModel", folders["stage2"]),
        ("Stage1", folders["stage1"]),
        ("MotionOnly", motion_only),
        ("ShapeOnly", shape_only),
    ):
        score += ["--runs", f"{method}={run}"]
    score += ["--out", str(work / "eval" / "ablation")]
    if not args.progress:
        score.append("--no-progress")
    return [
        {"name": "ablation:motion_only", "args": ["train", "stage1", *common, "--out",
         str(motion_only), "--variant", "motion_only", *ATTITUDE_ARGS]},
        {"name": "ablation:shape_only", "args": ["train", "stage1", *common, "--out",
         str(shape_only), "--variant", "shape_only", "--shape-run", str(folders["shape"])]},
        {"name": "ablation:eval", "args": score},
    ]  # fmt: skip


def jobs(data: Path, work: Path, args: argparse.Namespace) -> list[dict]:
    ds = work / "dataset"
    out = [{"name": "synth", "args": synth_args(data, ds, args.progress, args.procedural)}]
    for name, model in MODELS.items():
        runs = work / "runs" / name
        common = ["--data", str(ds), "--preset", "cpu"]
        for s in VAL_SUBJECTS:
            common += ["--val-subjects", s]
        for src in model["sources"] or ():
            common += ["--sources", src]
        if not args.progress:
            common.append("--no-progress")

        folders = run_folders(runs)

        def train(
            stage: str,
            *extra: str,
            name: str = name,
            folders: dict = folders,
            common: list = common,
        ) -> dict:
            steps = str(args.max_steps or STEPS[stage])
            cmd = ["train", stage, *common, "--max-steps", steps, "--out", str(folders[stage])]
            if args.max_steps:
                cmd += ["--val-every", steps, "--val-max-frames", "16"]
            return {"name": f"{name}:{stage}", "args": [*cmd, *extra]}

        out += [
            train("shape", *SHAPE_ARGS),
            train("stage1", "--shape-run", str(folders["shape"]), *ATTITUDE_ARGS),
            train("stage2", "--stage1-run", str(folders["stage1"])),
        ]
    for name in MODELS:
        stage2 = run_folders(work / "runs" / name)["stage2"]
        cmd = ["eval", "--data", str(ds), "--runs", f"FullModel={stage2}",
               "--out", str(work / "eval" / name)]  # fmt: skip
        if args.max_frames:
            cmd += ["--max-frames", str(args.max_frames)]
        if not args.progress:
            cmd.append("--no-progress")
        out.append({"name": f"{name}:eval", "args": cmd})
    return out


def _pooled(by_subject: dict[str, Any], prefix: str, metric: str) -> dict[str, float] | None:
    """Mean and std of ``metric`` over the frames of the subjects named ``prefix:*``."""
    parts = [(v["n_frames"], v[metric]) for k, v in by_subject.items() if k.startswith(prefix)]
    parts = [(n, m) for n, m in parts if n and m["mean"] is not None]
    if not parts:
        return None
    n = np.array([p[0] for p in parts], float)
    mu = np.array([p[1]["mean"] for p in parts])
    sd = np.array([p[1]["std"] for p in parts])
    mean = float((n * mu).sum() / n.sum())
    var = float((n * (sd**2 + (mu - mean) ** 2)).sum() / n.sum())
    return {"mean": round(mean, 3), "std": round(var**0.5, 3), "n_frames": int(n.sum())}


SOURCE_PREFIXES = {"cmu_mocap": "cmu:", "hdm05": "acclaim:", "procedural": "procedural:"}
METRICS = ("keypoints_cm", "head_f_deg", "head_u_deg", "pa_mpjpe_cm")


def measured(results: dict[str, Any]) -> dict[str, Any]:
    """What the model card quotes from an eval's ``results.json``: per method overall and per
    held-out source."""
    out: dict[str, Any] = {"frames": results["n_frames"], "methods": {}}
    for method, entry in results["methods"].items():
        row: dict[str, Any] = {m: entry[m] for m in METRICS}
        row["accel_error_cm"] = entry.get("accel_error_cm")
        row["jitter_cm"] = entry.get("jitter_cm")
        row["by_source"] = {
            src: {m: _pooled(entry["by_subject"], pre, m) for m in METRICS}
            for src, pre in SOURCE_PREFIXES.items()
        }
        out["methods"][method] = row
    return out


def ablation_runs(work: Path, name: str) -> dict[str, Path]:
    """``pretrained``'s trained ablation runs (``--ablation``) by variant, ``{}`` when it has
    none or for another model."""
    if name != "pretrained":
        return {}
    found = ablation_folders(work / "runs" / name)
    done = {v: run for v, run in found.items() if (run / "model.safetensors").is_file()}
    if done and len(done) != len(found):
        raise SystemExit(f"{work}: only {sorted(done)} of the ablations are trained; rerun them")
    return done


def branch_results(work: Path, runs: dict[str, Path], ablations: dict[str, Path]) -> dict:
    """``WORK/eval/ablation/results.json``, checked to score these very runs (weights sha256)."""
    from egopose.runs.folder import read_run_config

    path = work / "eval" / "ablation" / "results.json"
    if not path.is_file():
        raise SystemExit(f"{path}: missing; rerun the ablation:eval job (--ablation)")
    results = json.loads(path.read_text(encoding="utf-8"))
    scored = {
        "FullModel": runs["stage2"], "Stage1": runs["stage1"],
        "MotionOnly": ablations["motion_only"], "ShapeOnly": ablations["shape_only"],
    }  # fmt: skip
    for method, run in scored.items():
        got = (results["methods"].get(method) or {}).get("source", {}).get("weights_sha256")
        if got != read_run_config(run).weights_sha256:
            raise SystemExit(f"{path}: its {method} is not {run}; rerun the ablation:eval job")
    return results


def package(work: Path, root: Path, log: Any) -> dict[str, Any]:
    """Write both models into ``root`` with their constants and held-out numbers."""
    from egopose.data import SyntheticDataset
    from egopose.evaluation.constant import all_sit, all_stand
    from egopose.runs.bundle import write_bundle

    ds = work / "dataset"
    entries = {}
    for name, model in MODELS.items():
        runs = run_folders(work / "runs" / name)
        # As egopose eval makes them: from the train side of the model's view.
        train = SyntheticDataset(str(ds), "train", fields=(), sources=model["sources"])
        consts = {}
        for pred in (all_stand(train), all_sit(train)):
            consts[pred.name] = {
                "keypoints_m": np.round(pred.keypoints, 6).tolist(),
                "f": np.round(pred.f, 6).tolist(),
                "u": np.round(pred.u, 6).tolist(),
                "info": pred.info,
            }
        results = json.loads((work / "eval" / name / "results.json").read_text())
        info = {k: model[k] for k in ("description", "licences", "use")}
        info["held_out_subjects"] = list(TEST_SUBJECTS)
        info["validation_subjects"] = list(VAL_SUBJECTS)
        info["steps"] = dict(STEPS)
        info["measured"] = measured(results)
        ablations = ablation_runs(work, name)
        if ablations:  # shipped beside the model, scored by `egopose eval` in eval/ablation
            info["measured_branches"] = measured(branch_results(work, runs, ablations))
        entries[name] = write_bundle(
            root, name, runs, constants=consts, info=info,
            dataset_names={str(ds.resolve()): "out/release/dataset"}, ablations=ablations,
        )  # fmt: skip
        log(f"packaged {name}: {sum(1 for _ in entries[name]['files'])} files")
    return entries


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=Path("../shared/data"))
    ap.add_argument("--work", type=Path, default=Path("out/release"))
    ap.add_argument("--package-to", type=Path, default=Path("src/egopose/pretrained"))
    ap.add_argument("--only", nargs="*", help="Run only these jobs (names as printed).")
    ap.add_argument("--package-only", action="store_true", help="Only write the package files.")
    ap.add_argument("--no-package", action="store_true", help="Train and score, do not package.")
    ap.add_argument("--max-steps", type=int, help="Smoke run: this many steps per stage.")
    ap.add_argument("--max-frames", type=int, help="Score at most N test frames.")
    ap.add_argument("--procedural", type=int, default=PROCEDURAL, help="Procedural sequences.")
    ap.add_argument("--ablation", action="store_true", help="Also MotionOnly and ShapeOnly.")
    add_lanes_option(ap)
    ap.add_argument("--progress", action=argparse.BooleanOptionalAction, default=True)
    args = ap.parse_args()

    def log(msg: str) -> None:
        print(msg, flush=True)

    t0 = time.perf_counter()
    if not args.package_only:
        every = jobs(args.data, args.work, args)
        if args.ablation:
            every += ablation_jobs(args.work, args)
        todo = select_jobs(every, args.only)
        state = run_jobs(todo, args.work / "release_state.json", log, lanes=args.lanes)
        write_json_atomic(args.work / "release_times.json", state)
    if not args.no_package and not args.only:
        entries = package(args.work, args.package_to, log)
        report = {n: e["measured"] for n, e in entries.items()}
        write_json_atomic(Path("benchmarks/results/train_release.json"), report)
        for name, m in report.items():
            log(f"\n{name}: held-out test side, {m['frames']} frames")
            log(f"{'method':12s} {'kp cm':>7s} {'f deg':>7s} {'u deg':>7s}  per source (kp cm)")
            for method, row in m["methods"].items():
                per = ", ".join(
                    f"{s} {v['keypoints_cm']['mean']:.2f}"
                    for s, v in row["by_source"].items()
                    if v["keypoints_cm"]
                )
                log(
                    f"{method:12s} {row['keypoints_cm']['mean']:7.2f} "
                    f"{row['head_f_deg']['mean']:7.2f} {row['head_u_deg']['mean']:7.2f}  {per}"
                )
    log(f"done in {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
