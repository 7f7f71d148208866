"""Which training source helps unseen wearers: MotionOnly and FullModel on cumulative pools
(issue #12, item 6).

Pools, each the one before plus one source: ``cmu`` (CMU alone), ``+bandai1`` (Bandai Namco 1),
``+bandai2`` (Bandai Namco 2), ``+hdm05`` (HDM05's actors bd and bk), ``+procedural``
(procedural motion). Every pool trains MotionOnly (stage 1, ``--variant motion_only``) and
FullModel (stage 1 + stage 2) at the ``cpu`` preset; each is scored on two test sets no pool
ever trains on:

* **by-subject**: the CMU subjects a ``by-subject`` split of CMU alone puts on the test side
  (cmu:06, 07, 08, 09 on the shared data: the protocol's by-subject test side);
* **HDM05 dg**: one HDM05 actor held out of training (``--held-out-actor``, default ``dg``,
  3358 frames; bk has the most frames, 4467, and is kept for training): another studio, other
  people, floor and squat motions.

Cheap by design: **one** ``egopose synth`` holds every source once, with a ``by-subject`` split
whose test subjects are named (``--test-subjects``: the CMU test subjects plus ``acclaim:dg``);
Bandai Namco 1 and 2 and the procedural motion are ``--train-only``, Bandai Namco 2 strided by
12 and the procedural motion by 2 (``--source-stride``; HDM05 is not train-only, its dg clips
are test frames, so it is not strided). Each pool is then a training-time view of that dataset
(``egopose train --sources ...``), so no source is rendered twice. Validation is always on
cmu:05 (``--val-subjects``: the subject the CMU-alone pool holds out by itself), so the pools
differ only by what is added. **All FullModel rows share one shape net**, trained once on the
largest pool: the FullModel rows measure what each source adds to stage 1 and stage 2, not to
the masks (the MotionOnly rows need no masks at all). That is what makes them affordable: the
shape net's masks are cached per sequence (``<shape run>/mask_cache``), so each stage-1 run
predicts only the masks of the sequences the pool before it did not have; a shape net per pool
would cost 4 more shape trainings and a mask pass over every pool (~31 min more, below).

Expected wall time on the idle 2-core machine of docs/paper_protocol.md: **about 80 min** in
one lane (estimated from that run's measured jobs, before the synth got about 3× faster and the
shape net's preset grew). By default the jobs run in two lanes, one thread each
(benchmarks/protocol_jobs.py); each pool's stage 1 runs after the previous pool's, so it predicts
only the masks its pool adds. Synth ~14 min: CMU 24 562 +
Bandai 1 31 912 + Bandai 2 5444 (stride 12) + HDM05 11 119 + 16 procedural sequences ~7200
(~14 400 frames at stride 2) = ~80 200 frames at ~100 frames/s, plus ~0.1 s per sequence file.
Training, per pool of N train-side frames (18 348, 50 260, 55 704, 63 465, 70 665; the linear
fits of the protocol's CMU-only and CMU + Bandai 1 jobs at the same steps): MotionOnly ~1.5 min;
stage 1 44 s + 3.1 ms·N plus 6.1 ms per frame whose mask is not cached yet (the 4.5 min mask pass
of 44k frames; the union of the pools is 70 665 frames, ~7 min of masks in all); stage 2 166 s +
1.7 ms·N; ~1.5 min of opening sequence files in all (~11 ms per file and job): ~55 min for the
five pools; the shared shape net 61 s + 2.6 ms·N = ~4 min; the two evaluations (ten runs on
6214 + 3358 frames) ~6.5 min. A mask pass over every pool instead (no shared cache) would add
~19 min; a shape net per pool another ~12 min.

Resumable like benchmarks/paper_protocol.py (``WORK/ablation_state.json``, the helpers of
benchmarks/protocol_jobs.py). Prints the table (rows: pools; columns: MotionOnly and FullModel
keypoint error in cm on each test set) and writes it with the frame counts, the split and the
per-job times to ``benchmarks/results/pool_ablation.json``.

    .venv/bin/python benchmarks/pool_ablation.py --data ../shared/data --work out/pool_ablation

A smoke run of every step (minutes; a folder of a few clips per source, see docs/paper_protocol.md
"Pool ablation"): ``--max-steps 2 --max-frames-per-sequence 8 --procedural 2``.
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
from egopose.synthesis.sources import discover_sources, parse_source_spec  # noqa: E402
from egopose.synthesis.splits import make_split  # noqa: E402
from egopose.synthesis.strides import stored_frames  # noqa: E402
from protocol_jobs import add_lanes_option, read_state, run_jobs, select_jobs, train_common  # noqa: E402

MOCAP = (("cmu_mocap", "bvh"), ("bandai_namco_1", "bvh"), ("bandai_namco_2", "bvh"),
         ("hdm05", "amc"))  # fmt: skip
"""The mocap folders under ``--data`` and their ``--source`` kinds."""
POOLS: tuple[tuple[str, str], ...] = (
    ("cmu", "cmu_mocap"),
    ("bandai1", "bandai_namco_1"),
    ("bandai2", "bandai_namco_2"),
    ("hdm05", "hdm05"),
    ("procedural", "procedural"),
)
"""``(pool, the source it adds)``, in order: each pool holds its source and all before it."""
TRAIN_ONLY = ("bandai_namco_1", "bandai_namco_2", "procedural")
STRIDES = {"bandai_namco_2": 12, "procedural": 2}
METHODS = ("MotionOnly", "FullModel")
TESTS = (("by_subject", "cmu_mocap"), ("hdm05_held_out", "hdm05"))
"""``(test set, the source whose test side it is)``."""


def pool_sources(pool: str) -> list[str]:
    """The sources of ``pool``: its own and every one before it in :data:`POOLS`."""
    names = [p for p, _ in POOLS]
    if pool not in names:
        raise ValueError(f"unknown pool {pool!r}; pools are {names}")
    return [src for _, src in POOLS[: names.index(pool) + 1]]


def cmu_split_subjects(cmu: Path, max_frames: int | None, seed: int = 0) -> tuple[list, list]:
    """``(test, validation)`` CMU subjects: the test subjects ``egopose synth --split-method
    by-subject`` picks for CMU alone (discovery's frame estimates, the dataset seed), and the
    validation subjects ``egopose train`` would hold out of the rest by itself (the same rule
    again, on the train side)."""
    seqs, _ = discover_sources([parse_source_spec(f"bvh:{cmu}")], seed=seed, fps=30.0)
    subjects = {s.id: s.subject for s in seqs}
    frames = {s.id: stored_frames(s, max_frames) for s in seqs}
    split = make_split("by-subject", list(subjects), subjects=subjects, frames=frames, seed=seed)
    test = sorted({subjects[i] for i in split.test})
    rest = {i: subjects[i] for i in split.train}
    val = make_split("by-subject", list(rest), subjects=rest, frames=frames, seed=seed)
    return test, sorted({rest[i] for i in val.test})


def synth_job(data: Path, ds: Path, test_subjects: list[str], args: argparse.Namespace) -> dict:
    """The one ``egopose synth`` of every source (module docstring)."""
    cmd = ["synth"]
    for name, kind in MOCAP:
        cmd += ["--source", f"{kind}:{(data / name).resolve()}"]
    cmd += ["--source", f"procedural:{args.procedural}"]
    cmd += [a for name in TRAIN_ONLY for a in ("--train-only", name)]
    cmd += [a for name, k in STRIDES.items() for a in ("--source-stride", f"{name}={k}")]
    cmd += ["--split-method", "by-subject"]
    cmd += [a for s in test_subjects for a in ("--test-subjects", s)]
    cmd += ["--out", str(ds), "--workers", str(args.workers)]
    if args.max_frames_per_sequence:
        cmd += ["--max-frames-per-sequence", str(args.max_frames_per_sequence)]
    if not args.progress:
        cmd.append("--no-progress")
    return {"name": "synth", "args": cmd}


def method_name(method: str, pool: str) -> str:
    """The column name of a run in ``egopose eval``: ``MotionOnly-cmu``, ``FullModel-hdm05``."""
    return f"{method}-{pool}"


def train_jobs(ds: Path, runs: Path, val_subjects: list[str], args: argparse.Namespace) -> list:
    """The shared shape net, then per pool MotionOnly, stage 1 and stage 2 (FullModel)."""
    common = train_common(ds, args)
    val = [a for s in val_subjects for a in ("--val-subjects", s)]

    def train(name: str, stage: str, out: Path, pool: str, *extra: str) -> dict:
        sources = [a for src in pool_sources(pool) for a in ("--sources", src)]
        cmd = ["train", stage, *common, *sources, *val, "--out", str(out), *extra]
        return {"name": name, "args": cmd}

    shape = runs / "shape"
    jobs = [train("shape", "shape", shape, POOLS[-1][0])]
    for k, (pool, _) in enumerate(POOLS):
        r = runs / pool
        # Each pool's stage 1 after the one before: it then predicts only the masks it adds
        # (the shared shape run's cache), never the same ones as a stage 1 beside it.
        after = {"after": [f"{POOLS[k - 1][0]}_stage1"]} if k else {}
        jobs += [
            train(f"{pool}_motion_only", "stage1", r / "motion_only", pool,
                  "--variant", "motion_only"),
            {**train(f"{pool}_stage1", "stage1", r / "stage1", pool, "--shape-run", str(shape)),
             **after},
            train(f"{pool}_stage2", "stage2", r / "stage2", pool,
                  "--stage1-run", str(r / "stage1")),
        ]  # fmt: skip
    return jobs


def eval_jobs(ds: Path, runs: Path, eval_dir: Path, args: argparse.Namespace) -> list[dict]:
    """``egopose eval`` of every pool's two runs on each test set (a ``--sources`` view)."""
    named = [
        f"{method_name(m, pool)}={runs / pool / ('motion_only' if m == 'MotionOnly' else 'stage2')}"
        for pool, _ in POOLS
        for m in METHODS
    ]
    ev = ["--data", str(ds), "--figure-frames", "0"]
    if args.max_frames:
        ev += ["--max-frames", str(args.max_frames)]
    if not args.progress:
        ev.append("--no-progress")
    return [
        {"name": f"eval_{test}",
         "args": ["eval", *ev, "--sources", source, "--out", str(eval_dir / test),
                  "--runs", *named]}
        for test, source in TESTS
    ]  # fmt: skip


def check_held_out(manifest: dict[str, Any], subject: str) -> int:
    """The number of test frames of ``subject``; exits if any of its sequences is on the train
    side (or it has none on the test side)."""
    split = manifest["split"]
    of = {r["id"]: r for r in manifest["sequences"]}
    leaked = [i for i in split["train"] if of.get(i, {}).get("subject") == subject]
    test = [of[i] for i in split["test"] if i in of and of[i]["subject"] == subject]
    if leaked or not test:
        sys.exit(f"error: held-out {subject}: {len(leaked)} sequences on the train side, "
                 f"{len(test)} on the test side")  # fmt: skip
    return sum(int(r["frames"]) for r in test)


def table(results: dict[str, dict], train_frames: dict[str, int]) -> tuple[dict, str]:
    """Rows per pool: its train-side frames and each method's keypoint error (cm) on each test
    set (``None`` where not scored); and the same as text."""
    rows: dict[str, dict[str, Any]] = {}
    for pool, added in POOLS:
        row: dict[str, Any] = {"adds": added, "train_frames": train_frames.get(pool)}
        for test, _ in TESTS:
            methods = results.get(test, {}).get("methods", {})
            for m in METHODS:
                cell = methods.get(method_name(m, pool), {}).get("keypoints_cm", {})
                row[f"{m}/{test}"] = None if cell.get("mean") is None else round(cell["mean"], 2)
        rows[pool] = row
    cols = [f"{m}/{t}" for t, _ in TESTS for m in METHODS]
    lines = [f"{'pool':12s} {'train frames':>12s} " + " ".join(f"{c:>25s}" for c in cols)]
    for pool, row in rows.items():
        label = pool if pool == POOLS[0][0] else f"+{pool}"
        cells = " ".join(f"{'-' if row[c] is None else format(row[c], '.2f'):>25s}" for c in cols)
        frames = "-" if row["train_frames"] is None else str(row["train_frames"])
        lines.append(f"{label:12s} {frames:>12s} {cells}")
    return rows, "\n".join(lines)


def _train_frames(runs: Path) -> dict[str, int]:
    """Train-pool frames of each pool's stage-1 run (its ``config.json``), where it exists."""
    out = {}
    for pool, _ in POOLS:
        path = runs / pool / "stage1" / "config.json"
        if path.is_file():
            out[pool] = int(json.loads(path.read_text(encoding="utf-8"))["dataset"]["train_frames"])
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=Path("../shared/data"))
    ap.add_argument("--work", type=Path, default=Path("out/pool_ablation"))
    ap.add_argument("--workers", type=int, default=2, help="egopose synth --workers")
    ap.add_argument("--procedural", type=int, default=16, help="procedural sequences")
    ap.add_argument("--held-out-actor", default="dg", help="HDM05 actor held out of training")
    ap.add_argument("--max-frames", type=int, default=0, help="score at most N test frames")
    ap.add_argument("--max-steps", type=int, default=0, help="smoke run: N steps per training")
    ap.add_argument("--max-frames-per-sequence", type=int, default=0,
                    help="smoke run: egopose synth --max-frames-per-sequence")  # fmt: skip
    ap.add_argument("--only", nargs="*", default=None, help="run only these job names")
    add_lanes_option(ap)
    ap.add_argument("--progress", action=argparse.BooleanOptionalAction, default=True)
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/pool_ablation.json"))
    args = ap.parse_args()
    started = time.perf_counter()

    def log(text: str) -> None:
        print(text, flush=True)

    for name, _ in MOCAP:
        if not (args.data / name).is_dir():
            sys.exit(f"error: {args.data / name} is not a folder (pass --data DIR)")
    work = args.work
    ds, runs, eval_dir = work / "dataset", work / "runs", work / "eval"
    held_out = f"acclaim:{args.held_out_actor}"
    cap = args.max_frames_per_sequence or None
    cmu_test, val_subjects = cmu_split_subjects((args.data / "cmu_mocap").resolve(), cap)
    log(f"test subjects {', '.join(cmu_test)} and {held_out}; validation {', '.join(val_subjects)}")
    log("expected wall time: about 80 min in one lane on an idle 2-core CPU (module docstring)")
    synth = synth_job(args.data, ds, [*cmu_test, held_out], args)
    jobs = [synth, *train_jobs(ds, runs, val_subjects, args), *eval_jobs(ds, runs, eval_dir, args)]
    jobs = select_jobs(jobs, args.only)
    state_path = work / "ablation_state.json"
    run_jobs([j for j in jobs if j["name"] == "synth"], state_path, log, lanes=args.lanes)
    manifest_path = ds / "manifest.json"
    held_frames = None
    if manifest_path.is_file():  # the held-out actor must be on the test side only
        held_frames = check_held_out(json.loads(manifest_path.read_text("utf-8")), held_out)
    run_jobs([j for j in jobs if j["name"] != "synth"], state_path, log, lanes=args.lanes)
    state = read_state(state_path)

    results: dict[str, Any] = {}
    for test, _ in TESTS:
        path = eval_dir / test / "results.json"
        if path.is_file():
            results[test] = json.loads(path.read_text(encoding="utf-8"))
    rows, text = table(results, _train_frames(runs))
    seconds = {k: v["seconds"] for k, v in state.items()}
    report: dict[str, Any] = {
        "data": str(args.data.resolve()),
        "work": str(work.resolve()),
        "test_subjects": {"by_subject": cmu_test, "hdm05_held_out": [held_out]},
        "held_out_test_frames": held_frames,
        "val_subjects": val_subjects,
        "pools": {pool: pool_sources(pool) for pool, _ in POOLS},
        "shape_net": "shared: trained once on the largest pool",
        "source_strides": STRIDES,
        "table_keypoints_cm": rows,
        "test_frames": {t: r.get("n_frames") for t, r in results.items()},
        "seconds": seconds,
        "total_minutes": round(sum(seconds.values()) / 60.0, 1),
        "lanes": args.lanes,
        "wall_minutes_this_run": round((time.perf_counter() - started) / 60.0, 1),
    }
    write_json_atomic(args.out, report)
    md = ["# Pool ablation (keypoint error, cm)", "", "```", text, "```", "",
          "## Wall time per job (s)", "", "```",
          *[f"{k:24s} {v:8.1f}" for k, v in seconds.items()],
          f"{'total':24s} {sum(seconds.values()):8.1f}", "```", ""]  # fmt: skip
    with atomic_open(work / "ablation.md") as fh:
        fh.write("\n".join(md))
    print(text)
    print(f"wrote {args.out} and {work / 'ablation.md'}")


if __name__ == "__main__":
    main()
