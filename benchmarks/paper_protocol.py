"""The paper's benchmark protocol on the shared mocap (issue: evaluation, section 4).

1. Synthesise the shared pool: the CMU sequences with the ``paper`` split (3:1 random
   sequences) and three more studios as **extra training data only**: Bandai Namco 1 and 2
   (BVH) and HDM05 (ASF/AMC, ``amc:DIR``), each ``egopose synth --train-only NAME``: always on
   the train side, so the test side is exactly the CMU test split of a CMU-only pool
   (tests/data/test_split_views.py). Bandai Namco 2 and HDM05 are thinned with a per-source
   frame stride (``--source-stride bandai_namco_2=12 --source-stride hdm05=3``: every k-th
   frame of each loaded 30 fps sequence is a sample; the motion windows stay at 30 fps,
   docs/dataset.md "Strides").
2. Train every method at the ``cpu`` preset on the train side: the shape net, Stage1 (full
   variant), FullModel (stage 2), the ablations Stage1RNN, ShapeOnly, MotionOnly, NoHeight and
   HandMap, and the baselines xr-egopose, pd-egopose and HeadOnly. Validation is on whole CMU
   subjects held out of the train side (never a train-only source, never the test split).
   Stage1RNN, pd-egopose and HeadOnly, whose inputs span consecutive frames, train on the
   unstrided sequences only (CMU and Bandai Namco 1).
3. Stage 1 and stage 2 again on the CMU train side alone (``--sources cmu_mocap``): what the
   extra motion does to them. They use the pool's shape net (as the FullModel rows of
   benchmarks/pool_ablation.py do), whose masks of the CMU train side are already cached
   (``<shape run>/mask_cache``): no second shape training, no second mask pass (~15 min).
4. FullModel, MotionOnly and ShapeOnly on the ``by-subject`` split of the same pool
   (``--split-method by-subject``: CMU subjects disjoint between train and test, the extra
   sources still train-only), against AllStand / AllSit.
5. With ``--beyond-paper`` (issue #14, "The headline"), beyond the paper's Table 1: the recipe
   of the shipped models, FullModel with the head's attitude (stage 1 ``--attitude head
   --attitude-snap``, its head snapped to gravity, column ``Stage1+attitude``; stage 2 on it for
   4000 steps, column ``FullModel+attitude``), on both splits, and the baselines xr-egopose,
   pd-egopose and HeadOnly on the by-subject split too; and Stage1 trained and scored on the
   rendered masks (``--gt-mask``, column ``Stage1-gtmask``) on both splits, which measures what
   the shape net's masks cost stage 1. Nine more training jobs, timed apart from the paper's;
   the report's ``refinement`` is what stage 2 gains over its own stage 1 (issue #14 item 1: at
   least 0.5 cm on both splits), its ``image_branch`` issue #13 item 4's three targets
   (ShapeOnly over AllStand, Stage1 against Stage1-gtmask, FullModel ahead of MotionOnly).
6. ``egopose eval`` on the CMU test split (and on the by-subject test side); the tables, the
   target checks of the issues (benchmarks/protocol_report.py), the per-job wall times, to
   ``benchmarks/results/paper_protocol.json`` and ``WORK/protocol.md``.

Every step is an ``egopose`` command run as a user would type it (printed before it runs).
Resumable: finished jobs are recorded in ``WORK/protocol_state.json`` and skipped on a rerun
(benchmarks/protocol_jobs.py); an interrupted ``egopose train`` continues from its last
checkpoint and ``egopose synth`` reuses the sequences it already wrote.

Run::

    .venv/bin/python benchmarks/paper_protocol.py --data ../shared/data --work out/paper_protocol

Cost. With CMU + Bandai Namco 1 only the protocol took 79.8 min on the idle 2-core CPU (synth
560 s of it; docs/paper_protocol.md). The strides are chosen to keep the bigger pool within
90 min. Frames at 30 fps (discovery's header estimates): Bandai Namco 2 63 142 in 400 clips,
HDM05 11 119 in 188 clips (bd 3294, bk 4467, dg 3358); at strides 12 and 3 (``ceil`` per clip)
5444 + 3770 = 9214 more frames in 588 more sequence files. What an added train-side frame
costs, from the measured run: synth 9.9 ms (560 s / 56 474 frames, ~100 frames/s on 2 workers);
per shape net trained on the pool (``shape`` and ``bys_shape``) the growth with the pool between
the CMU-only and the CMU + Bandai 1 jobs at the same steps: shape 2.6 ms, stage1 9.2 ms (its
mask pass), stage2 1.7 ms, twice; ~0.5 ms for each of the ten other training jobs (loading the
pool) — 42 ms in all; what an added sequence file costs: ~11 ms to open in each of the ~15 jobs
that read the train side (measured: 174 Bandai files load in 7.4 s with their 31 914 frames on
a busy machine) and 0.1 s of synth (its 8 backgrounds on 2 workers) — 0.27 s. Estimate: 9214 x
42 ms + 588 x 0.27 s = 546 s = 9.1 min, so about **89 min**. Without strides the new sources
would add 74 261 frames, about 55 min. ``--source-stride NAME=K`` overrides a default
(``NAME=1``: no stride).

Choices: the ``stage1_rnn`` variant trains on 16 clips of 16 frames per step (256 frames, as
the other stage-1 runs' 64 frames cost about the same then); everything else is the preset.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

from egopose.atomic import atomic_open, write_json_atomic  # noqa: E402
from egopose.evaluation.table import PAPER_ROWS, format_subject_table, format_table  # noqa: E402
from egopose.synthesis.strides import parse_source_strides  # noqa: E402
from protocol_jobs import add_lanes_option, run_jobs, select_jobs, train_common  # noqa: E402
from protocol_report import (  # noqa: E402
    ATTITUDE_ROW,
    ATTITUDE_STAGE1_ROW,
    GTMASK_ROW,
    headline,
    image_branch,
    refinement,
    targets,
)

TEST_SOURCE = ("cmu_mocap", "bvh")
"""The source the test split is made of."""
EXTRA_SOURCES = (("bandai_namco_1", "bvh"), ("bandai_namco_2", "bvh"), ("hdm05", "amc"))
"""Folders under ``--data`` used as train-only data, with their ``--source`` kinds."""
DEFAULT_STRIDES = {"bandai_namco_2": 12, "hdm05": 3}
"""Per-source frame strides (module docstring, "Cost")."""
ATTITUDE = ("--attitude", "head", "--attitude-snap")
"""The stage-1 options of the shipped models beyond the paper (benchmarks/train_release.py)."""
ATTITUDE_RUNS = "attitude-snap"
"""The folder of their runs under ``WORK/runs`` (and ``WORK/runs/bys``), named by the recipe so
that the runs of an earlier one (``attitude``: without the snap, a 1000-step stage 2) stay."""
ATTITUDE_STAGE2_STEPS = 4000
"""Stage 2's steps on the attitude stage 1 (the ``cpu`` preset's 1000 gain 0.55 / 0.22 cm on the
two splits, 4000 gain 0.90 / 0.48: docs/training.md, "The head snapped to gravity")."""
BEYOND_PAPER_JOBS = (
    "attitude_stage1",
    "attitude_stage2",
    "bys_attitude_stage1",
    "bys_attitude_stage2",
    "bys_xr_egopose",
    "bys_pd_egopose",
    "bys_head_only",
    "stage1_gtmask",
    "bys_stage1_gtmask",
)
"""The training jobs of ``--beyond-paper`` (timed apart from the paper's)."""

# The paper's Table 1 (synthetic data; ../shared/paper, table "tab:syn"): per method, mean and
# std of the keypoint error (cm), head V1 (f) and head V2 (u) (degrees); None where it has "--".
_Cell = tuple[float, float] | None
PAPER_TABLE_1: dict[str, tuple[_Cell, _Cell, _Cell]] = {
    "Stage1":     ((12.53, 21.00), (11.26, 14.71), (13.04, 13.57)),
    "Stage1RNN":  ((12.52, 19.13), (11.72, 13.96), (14.00, 13.61)),
    "FullModel":  ((11.76, 16.25), (11.26, 14.71), (13.04, 13.57)),
    "ShapeOnly":  ((13.89, 16.27), (13.03, 17.25), (14.19, 17.39)),
    "MotionOnly": ((14.55, 16.28), (15.36, 13.14), (16.51, 13.13)),
    "NoHeight":   ((14.52, 33.36), (13.01, 16.34), (14.83, 18.51)),
    "HandMap":    ((26.10, 18.78), (16.26, 16.99), (16.38, 14.12)),
    "xr-egopose": ((13.26, 16.60), None, None),
    "pd-egopose": ((14.46, 15.32), None, None),
    "AllStand":   ((23.23, 19.00), (67.84, 25.04), (83.17, 33.15)),
    "AllSit":     ((29.81, 20.78), (76.04, 15.56), (84.70, 26.80)),
}  # fmt: skip


def _paper_results() -> dict[str, Any]:
    """The paper's Table 1 as a ``results.json``-like document (``methods`` only)."""
    keys = [key for _, key in PAPER_ROWS]
    return {
        "methods": {
            m: {
                k: {"mean": c[0], "std": c[1]} if c else {"mean": None}
                for k, c in zip(keys, cells, strict=True)
            }
            for m, cells in PAPER_TABLE_1.items()
        }
    }


def _jobs(ds: Path, runs: Path, eval_dir: Path, args: argparse.Namespace) -> list[dict]:
    """Every job of the protocol, in order: ``name`` and the ``egopose`` arguments."""
    common = train_common(ds, args)
    cmu = ["--sources", "cmu_mocap"]
    bys = ["--split-method", "by-subject"]

    def train(name: str, stage: str, out: Path, *extra: str) -> dict:
        return {"name": name, "args": ["train", stage, *common, "--out", str(out), *extra]}

    def stage1(name: str, out: Path, shape: Path, *extra: str) -> dict:
        return train(name, "stage1", out, "--shape-run", str(shape), *extra)

    r = runs
    jobs = [
        train("shape", "shape", r / "shape"),
        stage1("stage1", r / "stage1", r / "shape"),
        train("stage2", "stage2", r / "stage2", "--stage1-run", str(r / "stage1")),
        stage1("shape_only", r / "shape_only", r / "shape", "--variant", "shape_only"),
        stage1("motion_only", r / "motion_only", r / "shape", "--variant", "motion_only"),
        stage1("no_height", r / "no_height", r / "shape", "--variant", "no_height"),
        stage1("hand_map", r / "hand_map", r / "shape", "--variant", "hand_map"),
        stage1("stage1_rnn", r / "stage1_rnn", r / "shape", "--variant", "stage1_rnn",
               "--batch-size", "4" if args.max_steps else "16", "--clip-frames", "16"),
        train("xr_egopose", "xr_egopose", r / "xr_egopose"),
        train("pd_egopose", "pd_egopose", r / "pd_egopose"),
        train("head_only", "head_only", r / "head_only"),
        # FullModel on the CMU train side alone, with the pool's shape net (module docstring, 3).
        stage1("cmu_stage1", r / "cmu" / "stage1", r / "shape", *cmu),
        train("cmu_stage2", "stage2", r / "cmu" / "stage2", *cmu,
              "--stage1-run", str(r / "cmu" / "stage1")),
        # The by-subject split of the same pool.
        train("bys_shape", "shape", r / "bys" / "shape", *bys),
        stage1("bys_stage1", r / "bys" / "stage1", r / "bys" / "shape", *bys),
        train("bys_stage2", "stage2", r / "bys" / "stage2", *bys,
              "--stage1-run", str(r / "bys" / "stage1")),
        stage1("bys_motion_only", r / "bys" / "motion_only", r / "bys" / "shape", *bys,
               "--variant", "motion_only"),
        stage1("bys_shape_only", r / "bys" / "shape_only", r / "bys" / "shape", *bys,
               "--variant", "shape_only"),
    ]  # fmt: skip
    if args.beyond_paper:  # module docstring, 5; the names are BEYOND_PAPER_JOBS
        s2 = () if args.max_steps else ("--max-steps", str(ATTITUDE_STAGE2_STEPS))
        jobs += [
            stage1("attitude_stage1", r / ATTITUDE_RUNS / "stage1", r / "shape", *ATTITUDE),
            train("attitude_stage2", "stage2", r / ATTITUDE_RUNS / "stage2",
                  "--stage1-run", str(r / ATTITUDE_RUNS / "stage1"), *s2),
            stage1("bys_attitude_stage1", r / "bys" / ATTITUDE_RUNS / "stage1", r / "bys" / "shape",
                   *bys, *ATTITUDE),
            train("bys_attitude_stage2", "stage2", r / "bys" / ATTITUDE_RUNS / "stage2", *bys,
                  "--stage1-run", str(r / "bys" / ATTITUDE_RUNS / "stage1"), *s2),
            train("bys_xr_egopose", "xr_egopose", r / "bys" / "xr_egopose", *bys),
            train("bys_pd_egopose", "pd_egopose", r / "bys" / "pd_egopose", *bys),
            train("bys_head_only", "head_only", r / "bys" / "head_only", *bys),
            train("stage1_gtmask", "stage1", r / "stage1_gtmask", "--gt-mask"),
            train("bys_stage1_gtmask", "stage1", r / "bys" / "stage1_gtmask", *bys, "--gt-mask"),
        ]  # fmt: skip
    ev = ["--data", str(ds), "--figure-frames", "6"]
    if args.max_frames:
        ev += ["--max-frames", str(args.max_frames)]
    if not args.progress:
        ev.append("--no-progress")
    named = {
        "FullModel": r / "stage2", "Stage1": r / "stage1", "Stage1RNN": r / "stage1_rnn",
        "ShapeOnly": r / "shape_only", "MotionOnly": r / "motion_only",
        "NoHeight": r / "no_height", "HandMap": r / "hand_map",
        "xr-egopose": r / "xr_egopose", "pd-egopose": r / "pd_egopose",
        "HeadOnly": r / "head_only", "FullModel-CMUonly": r / "cmu" / "stage2",
    }  # fmt: skip
    if args.beyond_paper:
        named[ATTITUDE_STAGE1_ROW] = r / ATTITUDE_RUNS / "stage1"
        named[ATTITUDE_ROW] = r / ATTITUDE_RUNS / "stage2"
        named[GTMASK_ROW] = r / "stage1_gtmask"
    jobs.append(
        {
            "name": "eval_paper",
            "args": ["eval", *ev, "--out", str(eval_dir / "paper"), "--runs",
                     *[f"{k}={v}" for k, v in named.items()]],
        }
    )  # fmt: skip
    by_subject = {
        "FullModel": r / "bys" / "stage2",
        "Stage1": r / "bys" / "stage1",
        "MotionOnly": r / "bys" / "motion_only",
        "ShapeOnly": r / "bys" / "shape_only",
    }
    if args.beyond_paper:
        by_subject |= {
            ATTITUDE_STAGE1_ROW: r / "bys" / ATTITUDE_RUNS / "stage1",
            ATTITUDE_ROW: r / "bys" / ATTITUDE_RUNS / "stage2",
            "xr-egopose": r / "bys" / "xr_egopose",
            "pd-egopose": r / "bys" / "pd_egopose",
            "HeadOnly": r / "bys" / "head_only",
            GTMASK_ROW: r / "bys" / "stage1_gtmask",
        }
    jobs.append(
        {
            "name": "eval_by_subject",
            "args": ["eval", *ev, *bys, "--out", str(eval_dir / "by_subject"), "--runs",
                     *[f"{k}={v}" for k, v in by_subject.items()]],
        }
    )  # fmt: skip
    return jobs


def synth_job(data: Path, ds: Path, args: argparse.Namespace) -> dict:
    """The ``egopose synth`` job: the CMU folder with the ``paper`` split and every extra
    source as train-only, with its stride (``args.source_stride`` over :data:`DEFAULT_STRIDES`)."""
    strides = {**DEFAULT_STRIDES, **parse_source_strides(args.source_stride or [])}
    unknown = sorted(set(strides) - {name for name, _ in EXTRA_SOURCES})
    if unknown:
        names = [n for n, _ in EXTRA_SOURCES]
        sys.exit(f"error: --source-stride {unknown}: strides are for the extra sources {names}")
    sources = [f"{kind}:{(data / name).resolve()}" for name, kind in (TEST_SOURCE, *EXTRA_SOURCES)]
    cmd = ["synth", *[a for src in sources for a in ("--source", src)]]
    cmd += [a for name, _ in EXTRA_SOURCES for a in ("--train-only", name)]
    cmd += [a for name, k in strides.items() if k != 1 for a in ("--source-stride", f"{name}={k}")]
    cmd += ["--split-method", "paper", "--out", str(ds), "--workers", str(args.workers)]
    if args.max_frames_per_sequence:
        cmd += ["--max-frames-per-sequence", str(args.max_frames_per_sequence)]
    if not args.progress:
        cmd.append("--no-progress")
    return {"name": "synth", "args": cmd}


def _pool(ds: Path) -> dict[str, Any]:
    """What the synthesised pool holds: per source its sequences and frames, and the strides
    (from the dataset's manifest; empty before the synth has run)."""
    path = ds / "manifest.json"
    if not path.is_file():
        return {}
    m = json.loads(path.read_text(encoding="utf-8"))
    return {
        "source_strides": m.get("source_strides", {}),
        "by_source": {
            name: {k: row[k] for k in ("sequences", "frames")}
            for name, row in m.get("window_padding", {}).get("by_source", {}).items()
        },
        "split_frames": m["split"].get("frames", {}),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=Path("../shared/data"))
    ap.add_argument("--work", type=Path, default=Path("out/paper_protocol"))
    ap.add_argument("--workers", type=int, default=2, help="egopose synth --workers")
    ap.add_argument("--max-frames", type=int, default=0, help="score at most N test frames")
    ap.add_argument("--max-steps", type=int, default=0, help="smoke run: N steps per training")
    ap.add_argument(
        "--max-frames-per-sequence",
        type=int,
        default=0,
        help="smoke run: egopose synth --max-frames-per-sequence",
    )
    ap.add_argument(
        "--source-stride",
        action="append",
        metavar="NAME=K",
        help=f"override a default stride {DEFAULT_STRIDES} (repeatable)",
    )
    ap.add_argument(
        "--beyond-paper",
        action="store_true",
        help=f"also {ATTITUDE_ROW} on both splits and the baselines on the by-subject split",
    )
    ap.add_argument("--only", nargs="*", default=None, help="run only these job names")
    add_lanes_option(ap)
    ap.add_argument("--progress", action=argparse.BooleanOptionalAction, default=True)
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/paper_protocol.json"))
    args = ap.parse_args()
    started = time.perf_counter()

    def log(text: str) -> None:
        print(text, flush=True)

    for name, _ in (TEST_SOURCE, *EXTRA_SOURCES):
        if not (args.data / name).is_dir():
            sys.exit(f"error: {args.data / name} is not a folder (pass --data DIR)")
    work = args.work
    ds, runs, eval_dir = work / "dataset", work / "runs", work / "eval"
    jobs = select_jobs(
        [synth_job(args.data, ds, args), *_jobs(ds, runs, eval_dir, args)], args.only
    )
    state = run_jobs(jobs, work / "protocol_state.json", log, lanes=args.lanes)

    results: dict[str, Any] = {}
    for key in ("paper", "by_subject"):
        path = eval_dir / key / "results.json"
        if path.is_file():
            results[key] = json.loads(path.read_text(encoding="utf-8"))
    seconds = {k: v["seconds"] for k, v in state.items()}
    beyond = set(BEYOND_PAPER_JOBS)
    paper_table = _paper_results()
    report: dict[str, Any] = {
        "data": str(args.data.resolve()),
        "work": str(work.resolve()),
        "pool": _pool(ds),
        "seconds": seconds,
        "total_minutes": round(sum(seconds.values()) / 60.0, 1),
        "lanes": args.lanes,
        "wall_minutes_this_run": round((time.perf_counter() - started) / 60.0, 1),
        "paper_minutes": round(sum(v for k, v in seconds.items() if k not in beyond) / 60.0, 1),
        "beyond_paper_minutes": round(sum(v for k, v in seconds.items() if k in beyond) / 60, 1),
        "paper_table_1": paper_table["methods"],
        "results": results,
    }
    if "paper" in results:
        report["targets"] = targets(results["paper"])
    if results:
        report["headline"] = headline(results)
        report["refinement"] = refinement(results)
        report["image_branch"] = image_branch(results)
    write_json_atomic(args.out, report)

    lines = ["# Paper protocol", ""]
    for key, title in (("paper", "CMU test split (paper split; Bandai 1, 2, HDM05 train-only)"),
                       ("by_subject", "by-subject split (CMU subjects disjoint)")):  # fmt: skip
        if key in results:
            r = results[key]
            lines += [f"## {title}: {r['n_frames']} frames", "", "```",
                      format_table(r, extra_rows=True), "```", ""]  # fmt: skip
            for metric, label in (("keypoints_cm", "keypoint error (cm)"),
                                  ("head_f_deg", "head V1 (degrees)")):  # fmt: skip
                table = format_subject_table(r, metric)
                if table:
                    lines += [f"By subject, {label}:", "", "```", table, "```", ""]
    lines += ["## The paper's Table 1 (synthetic data), for reference", "", "```",
              format_table(paper_table), "```", ""]  # fmt: skip
    if "targets" in report:
        lines += ["## Targets", "", "```", json.dumps(report["targets"], indent=2), "```", ""]
    if "headline" in report:
        lines += ["## Headline (issue #14)", "", "```", json.dumps(report["headline"], indent=2),
                  "```", ""]  # fmt: skip
    if report.get("refinement"):
        lines += ["## Stage 2 over its stage 1 (issue #14 item 1)", "", "```",
                  json.dumps(report["refinement"], indent=2), "```", ""]  # fmt: skip
    if report.get("image_branch"):
        lines += ["## The image branch (issue #13 item 4)", "", "```",
                  json.dumps(report["image_branch"], indent=2), "```", ""]  # fmt: skip
    lines += ["## Wall time per job (s)", "", "```"]
    lines += [f"{k:18s} {v:8.1f}" for k, v in seconds.items()]
    lines += [f"{'total':18s} {sum(seconds.values()):8.1f}"]
    lines += [f"{'paper jobs':18s} {60 * report['paper_minutes']:8.1f}", "```", ""]
    text = "\n".join(lines)
    with atomic_open(work / "protocol.md") as fh:
        fh.write(text)
    print(text)
    print(f"wrote {args.out} and {work / 'protocol.md'}")


if __name__ == "__main__":
    main()
