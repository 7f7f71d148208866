"""``egopose infer`` on a self-rendered fisheye video, scored against its ground truth.

Renders a video bundle the model has never seen (``egopose render-video``: a procedural wearer
under a seed no training set uses, a 384-px 200° equidistant lens, i.e. not the training
camera, or another by ``--image-size`` and ``--fov-deg``; a 90 Hz TUM trajectory on a device
clock starting at 1000 s), runs ``egopose infer`` on it with a trained run, and compares the
poses of the ``ok`` frames with the truth: keypoint error in the body-local frame (cm, as the
paper's table), in the world after global repositioning (cm), head angles (deg)
(:func:`egopose.evaluation.video_score.score_video`: ``egopose eval``'s schema, with AllStand /
AllSit for a shipped model), and the per-frame latency of the whole path (decode + remap +
estimator + overlay) and of the estimator alone.

Run::

    .venv/bin/python benchmarks/infer_video.py [--run pretrained|out/paper_protocol/runs/stage2]

(prints a table, writes ``benchmarks/results/infer_video.json``).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from egopose.atomic import write_json_atomic
from egopose.evaluation.run_predictor import method_name
from egopose.evaluation.table import format_table, format_temporal_table
from egopose.evaluation.video_score import score_video
from egopose.runs.folder import read_run_config
from egopose.runs.pretrained import pretrained_constants, pretrained_names, resolve_run
from egopose.synthesis.primitives import PART_NAMES


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", default="pretrained", help="a shipped model's name or a run folder")
    ap.add_argument("--work", type=Path, default=Path("out/infer_video"))
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--sequence-index", type=int, default=0)
    ap.add_argument("--max-frames", type=int, default=300)
    ap.add_argument("--image-size", type=int, default=384, help="the video lens' size (px)")
    ap.add_argument("--fov-deg", type=float, default=200.0, help="its field of view")
    ap.add_argument("--backend", default="onnx")
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/infer_video.json"))
    args = ap.parse_args()

    egopose = [sys.executable, "-m", "egopose.cli"]
    bundle = args.work / "video"
    t0 = time.perf_counter()
    subprocess.run(
        [*egopose, "render-video", "--out", str(bundle), "--seed", str(args.seed),
         "--sequence-index", str(args.sequence_index), "--max-frames", str(args.max_frames),
         "--image-size", str(args.image_size), "--fov-deg", str(args.fov_deg)],
        check=True,
    )  # fmt: skip
    render_s = time.perf_counter() - t0
    out = args.work / "infer"
    t0 = time.perf_counter()
    subprocess.run(
        [*egopose, "infer", "--video", str(bundle / "video.mkv"),
         "--trajectory", str(bundle / "trajectory.txt"), "--metric", "--up-axis", "y",
         "--camera", str(bundle / "camera.json"), "--time-offset-s", "1000",
         "--run", str(args.run), "--out", str(out), "--backend", args.backend],
        check=True,
    )  # fmt: skip
    infer_s = time.perf_counter() - t0

    with np.load(bundle / "ground_truth.npz") as g, np.load(out / "poses.npz") as p:
        gt, pr = dict(g), dict(p)
    # The body-local metrics as egopose eval scores them (and egopose demo), with the AllStand /
    # AllSit poses of a shipped model's training data when --run names one.
    model = str(args.run).partition(":")[0]  # a shipped ablation scores against its model's
    shipped = model in pretrained_names()
    results = score_video(
        {method_name(read_run_config(resolve_run(args.run))): pr},
        gt,
        part_names=PART_NAMES,
        constants=pretrained_constants(model) if shipped else None,
        info={"roots": [str(bundle)], "run": str(args.run)},
    )
    k, ok = pr["video_frame"], pr["valid"]
    w_err = 100 * np.linalg.norm(pr["keypoints_world_m"] - gt["keypoints_world_m"][k], axis=-1)
    summary = json.loads((out / "summary.json").read_text())
    report = {
        "run": str(args.run),
        "bundle": str(bundle.resolve()),
        "seed": args.seed,
        "sequence_index": args.sequence_index,
        "lens": {"image_size": args.image_size, "fov_deg": args.fov_deg},
        "frames": int(len(k)),
        "ok_frames": int(ok.sum()),
        "status_counts": summary["status_counts"],
        "results": results,
        "keypoints_world_cm": {"mean": float(w_err[ok].mean(1).mean())},
        "render_s": round(render_s, 1),
        "infer_wall_s": round(infer_s, 1),
        "infer_frames_per_s": summary.get("frames_per_s"),
        "estimator_latency_ms": summary["latency_ms"],
        "remap": summary["remap"],
        "backend": args.backend,
    }
    print(format_table(results))
    print(format_temporal_table(results))
    print(
        f"keypoints in the world after global repositioning: "
        f"{report['keypoints_world_cm']['mean']:.2f} cm; wall {infer_s:.1f} s for {len(k)} "
        f"frames ({summary.get('frames_per_s')} frames/s in infer's loop); estimator median "
        f"{summary['latency_ms']['median']:.1f} ms"
    )
    write_json_atomic(args.out, report)
    print(f"wrote {args.out}; outputs in {out}")


if __name__ == "__main__":
    main()
