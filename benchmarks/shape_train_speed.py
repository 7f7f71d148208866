"""Steps per second of the shape net's training, fp32 against bf16 (``--precision``).

Issue #13's 20 minutes for the shape net buy a number of images seen, and images seen are what
its held-out IoU grows with (docs/training.md, "5000 steps"), so the training's throughput is
a lever on the IoU. This runs ``egopose train shape --preset cpu`` as a user would (a
subprocess per arm, the preset's batch, fresh composites and validation cadence) for
``--steps`` steps with ``--precision fp32`` and ``--precision bf16``, ``--threads`` torch
threads each, one arm after the other (``--repeats`` rounds, alternating), and reads each run's
``metrics.jsonl``: the median of its logged ``step_time_s`` (the training step, the batch of the
next step built meanwhile in the loop's background thread) and the wall time of the whole
command. Prints a table and writes JSON.

Run (on an otherwise idle machine; say so beside the numbers)::

    python benchmarks/shape_train_speed.py --data out/pp_s18/dataset --work out/shape_speed

The dataset is any ``egopose synth`` folder with part labels (the protocol's, or ``egopose
synth --source procedural:8 --out DIR``). Each arm's run folder is made anew.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from egopose.atomic import write_json_atomic

ARMS = ("fp32", "bf16")


def _run_arm(data: Path, out: Path, precision: str, steps: int, threads: int) -> dict[str, Any]:
    shutil.rmtree(out, ignore_errors=True)
    cmd = [sys.executable, "-m", "egopose.cli", "train", "shape", "--data", str(data),
           "--preset", "cpu", "--precision", precision, "--max-steps", str(steps),
           "--val-every", str(steps), "--val-max-frames", "64", "--no-progress",
           "--out", str(out)]  # fmt: skip
    env = {**os.environ, "OMP_NUM_THREADS": str(threads), "MKL_NUM_THREADS": str(threads)}
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, env=env, stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    lines = [json.loads(x) for x in (out / "metrics.jsonl").read_text().splitlines() if x]
    step_times = [m["step_time_s"] for m in lines if m["split"] == "train"][1:]  # warm-up out
    return {"step_ms": 1000.0 * statistics.median(step_times), "wall_s": wall}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, required=True, help="an egopose synth folder")
    ap.add_argument("--work", type=Path, default=Path("out/shape_speed"), help="run folders")
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/shape_train_speed.json"))
    args = ap.parse_args(argv)
    if args.steps < 30:
        ap.error("--steps must be >= 30 (the step times are logged every 10 steps)")
    rounds: dict[str, list[dict[str, Any]]] = {a: [] for a in ARMS}
    for r in range(args.repeats):
        for arm in ARMS if r % 2 == 0 else ARMS[::-1]:
            rounds[arm].append(_run_arm(args.data, args.work / arm, arm, args.steps, args.threads))
    rows = {}
    for arm in ARMS:
        step_ms = statistics.median(x["step_ms"] for x in rounds[arm])
        rows[arm] = {
            "step_ms": step_ms,
            "images_per_s": 16 * 1000.0 / step_ms,
            "wall_s": statistics.median(x["wall_s"] for x in rounds[arm]),
            "rounds": rounds[arm],
        }
    speedup = rows["fp32"]["step_ms"] / rows["bf16"]["step_ms"]
    print(f"shape net, cpu preset (batch 16, 128 px), {args.steps} steps, "
          f"{args.threads} thread(s), median of {args.repeats}")  # fmt: skip
    print(f"{'precision':<10} {'ms/step':>8} {'images/s':>9} {'wall s':>8}")
    for arm, row in rows.items():
        print(f"{arm:<10} {row['step_ms']:8.1f} {row['images_per_s']:9.1f} {row['wall_s']:8.1f}")
    print(f"bf16 speed-up: {speedup:.2f}x")
    write_json_atomic(
        args.out,
        {
            "steps": args.steps,
            "threads": args.threads,
            "repeats": args.repeats,
            "data": str(args.data),
            "arms": rows,
            "speedup": speedup,
        },  # fmt: skip
    )
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
