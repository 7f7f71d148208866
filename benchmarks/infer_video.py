"""``egopose infer`` on a self-rendered fisheye video, scored against its ground truth.

Renders a video bundle the model has never seen (``egopose render-video``: a procedural wearer
under a seed no training set uses, a 384-px 200° equidistant lens, i.e. not the training
camera, a 90 Hz TUM trajectory on a device clock starting at 1000 s), runs ``egopose infer`` on
it with a trained run, and compares the poses of the ``ok`` frames with the truth: keypoint
error in the body-local frame (cm, as the paper's table), in the world after global
repositioning (cm), head angles (deg), and the per-frame latency of the whole path (decode +
remap + estimator + overlay) and of the estimator alone.

Run::

    .venv/bin/python benchmarks/infer_video.py --run out/paper_protocol/runs/stage2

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


def _angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    a = a / np.linalg.norm(a, axis=-1, keepdims=True)
    b = b / np.linalg.norm(b, axis=-1, keepdims=True)
    return np.degrees(np.arccos(np.clip((a * b).sum(-1), -1.0, 1.0)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", type=Path, required=True)
    ap.add_argument("--work", type=Path, default=Path("out/infer_video"))
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--sequence-index", type=int, default=0)
    ap.add_argument("--max-frames", type=int, default=300)
    ap.add_argument("--backend", default="torch")
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/infer_video.json"))
    args = ap.parse_args()

    egopose = [sys.executable, "-m", "egopose.cli"]
    bundle = args.work / "video"
    t0 = time.perf_counter()
    subprocess.run(
        [*egopose, "render-video", "--out", str(bundle), "--seed", str(args.seed),
         "--sequence-index", str(args.sequence_index), "--max-frames", str(args.max_frames)],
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

    gt = np.load(bundle / "ground_truth.npz")
    pr = np.load(out / "poses.npz")
    k = pr["video_frame"]
    ok = pr["valid"]
    kp_err = 100 * np.linalg.norm(pr["keypoints_body_m"] - gt["keypoints_body_m"][k], axis=-1)
    w_err = 100 * np.linalg.norm(pr["keypoints_world_m"] - gt["keypoints_world_m"][k], axis=-1)
    f_err = _angle_deg(pr["f_body"], gt["f_body"][k])
    u_err = _angle_deg(pr["u_body"], gt["u_body"][k])
    summary = json.loads((out / "summary.json").read_text())
    rows = {
        "keypoints_cm (body-local)": kp_err[ok].mean(1),
        "keypoints_cm (world)": w_err[ok].mean(1),
        "head_f_deg": f_err[ok],
        "head_u_deg": u_err[ok],
    }
    report = {
        "run": str(args.run.resolve()),
        "bundle": str(bundle.resolve()),
        "frames": int(len(k)),
        "ok_frames": int(ok.sum()),
        "status_counts": summary["status_counts"],
        "metrics": {
            name: {"mean": float(v.mean()), "std": float(v.std())} for name, v in rows.items()
        },
        "render_s": round(render_s, 1),
        "infer_wall_s": round(infer_s, 1),
        "infer_ms_per_frame_wall": round(1000 * infer_s / max(len(k), 1), 1),
        "estimator_latency_ms": summary["latency_ms"],
        "remap": summary["remap"],
        "backend": args.backend,
    }
    print(f"{'metric':28s} {'mean':>8s} {'std':>8s}   ({report['ok_frames']} ok frames)")
    for name, m in report["metrics"].items():
        print(f"{name:28s} {m['mean']:8.2f} {m['std']:8.2f}")
    print(
        f"wall {infer_s:.1f} s for {len(k)} frames ({report['infer_ms_per_frame_wall']} ms/frame "
        f"incl. decode, remap, overlay); estimator median "
        f"{summary['latency_ms']['median']:.1f} ms"
    )
    write_json_atomic(args.out, report)
    print(f"wrote {args.out}; outputs in {out}")


if __name__ == "__main__":
    main()
