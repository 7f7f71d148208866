"""Foreground IoU of shape nets on self-rendered videos through another lens (issue #13).

``benchmarks/shape_iou.py`` scores a shape net on a dataset's frames, which are rendered through
the training camera itself. A user's frames come through their own lens and are remapped into
the training camera first (``egopose infer``, ``egopose show mask``), which resamples them. This
scores that path: ``egopose render-video`` bundles (a procedural wearer under seeds no training
set uses, by default the demo's 384-px 200° equidistant lens), every ``--stride``-th frame
remapped into each run's training camera and segmented as ``show mask`` does
(:class:`~egopose.device.lens.LensRemap`, :func:`egopose.runtime.frame_mask.shape_net_mask`),
and compared with the bundle's rendered mask (``ground_truth.npz``'s ``mask_bits``) remapped the
same way (bilinear, then > 1/2) and reduced to the net's input size
(:func:`egopose.runs.inputs.resize_mask`, as ``shape_iou.py``). IoU is pooled over the frames of
a video (intersection over union of all its pixels) by ``shape_iou.py``'s own scorer
(:func:`egopose.evaluation.mask_metrics.mask_summary`); ``mean_iou`` is the mean of the videos'
IoUs.

Run (prints a table, writes ``benchmarks/results/video_iou.json``)::

    python benchmarks/video_iou.py --run pretrained --run out/release/runs/pretrained/shape-6000
    python benchmarks/video_iou.py --run RUN --seeds 2026 2027 --fov-deg 190 --image-size 512

A bundle already in ``--work`` with the same settings (and a ``mask_bits`` truth) is reused.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from egopose.atomic import write_json_atomic
from egopose.camera import FisheyeCamera
from egopose.device.lens import LensRemap
from egopose.device.video import iter_video
from egopose.evaluation.mask_metrics import MaskCounts, mask_counts, mask_summary
from egopose.runs import RunShapeNet, load_run_shape_net
from egopose.runs.inputs import resize_mask
from egopose.runs.pretrained import resolve_run
from egopose.runtime.frame_mask import shape_net_mask
from egopose.synthesis import storage
from egopose.synthesis.video import render_self_video

DEFAULT_SEEDS = (2026, 2027, 2028, 2029, 2030, 2031, 2032)


def bundle(work: Path, seed: int, frames: int, image_size: int, fov_deg: float) -> Path:
    """The ``render-video`` bundle of ``seed`` in ``work`` (rendered when missing)."""
    out = work / f"seed{seed}-{image_size}px-{fov_deg:g}deg-{frames}f"
    truth = out / "ground_truth.npz"
    reuse = False
    if truth.is_file():
        with np.load(truth) as g:
            reuse = "mask_bits" in g.files  # bundles before the masks: render again
    if not reuse:
        render_self_video(out, seed=seed, max_frames=frames, image_size=image_size, fov_deg=fov_deg)
    return out


def video_mask_iou(shape: RunShapeNet, video: Path, stride: int) -> dict[str, Any]:
    """Pooled IoU (and the no-body frames' marked fraction) of a run's shape net on every
    ``stride``-th frame of the bundle ``video``."""
    camera = FisheyeCamera.from_dict(json.loads((video / "camera.json").read_text()))
    with np.load(video / "ground_truth.npz") as g:
        truth_bits = g["mask_bits"]
    remap = LensRemap.between(camera, shape.camera)
    counts, none = [], []
    for k, _t, rgb in iter_video(video / "video.mkv"):
        if k % stride:
            continue
        pred = shape_net_mask(shape.net, np.ascontiguousarray(remap(rgb)), shape.camera)
        full = storage.unpack_masks(truth_bits[k], camera.height, camera.width)
        remapped = remap(full[..., None].astype(np.uint8) * 255)[..., 0] > 127
        truth = resize_mask(torch.from_numpy(remapped[None]), pred.shape[0])[0].numpy()
        counts.append(mask_counts(pred[None], truth[None]))
        none.append(not truth.any())
    summary = mask_summary(MaskCounts.concat(counts), np.asarray(none, bool))
    return {
        "frames": summary["frames"],
        "iou": summary["iou"],
        "no_body_frames": summary["none_frames"],
        "none_fg_percent": summary["none_fg_percent"],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--run",
        action="append",
        required=True,
        help="a shipped model's name or a run folder (repeatable)",
    )
    ap.add_argument("--seeds", type=int, nargs="+", default=list(DEFAULT_SEEDS))
    ap.add_argument("--frames", type=int, default=300, help="frames per video")
    ap.add_argument("--stride", type=int, default=5, help="score every k-th frame")
    ap.add_argument("--image-size", type=int, default=384)
    ap.add_argument("--fov-deg", type=float, default=200.0)
    ap.add_argument("--work", type=Path, default=Path("out/video_iou"))
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/video_iou.json"))
    args = ap.parse_args()  # fmt: skip
    if args.stride < 1 or args.frames < 1:
        sys.exit("error: --stride and --frames must be >= 1")
    t0 = time.perf_counter()
    videos = {
        s: bundle(args.work, s, args.frames, args.image_size, args.fov_deg) for s in args.seeds
    }
    runs: dict[str, Any] = {}
    for run in args.run:
        shape = load_run_shape_net(resolve_run(run))
        per = {str(s): video_mask_iou(shape, v, args.stride) for s, v in videos.items()}
        ious = [p["iou"] for p in per.values() if p["iou"] is not None]
        runs[run] = {"videos": per, "mean_iou": float(np.mean(ious)) if ious else None}
    seeds = [str(s) for s in args.seeds]
    write_json_atomic(args.out, {
        "command": "python benchmarks/video_iou.py " + " ".join(sys.argv[1:]),
        "lens": {"image_size": args.image_size, "fov_deg": args.fov_deg},
        "frames": args.frames, "stride": args.stride, "seeds": args.seeds,
        "runs": runs, "seconds": round(time.perf_counter() - t0, 1),
    })  # fmt: skip

    def cell(v: float | None) -> str:
        return "     -" if v is None else f"{v:6.3f}"

    lens = f"{args.image_size}-px {args.fov_deg:g}° lens"
    print(f"IoU on {len(seeds)} videos through a {lens}, every {args.stride}th of "
          f"{args.frames} frames, remapped into the training camera")  # fmt: skip
    print(f"{'run':60s} " + " ".join(f"{s:>6s}" for s in seeds) + "   mean")
    for run, r in runs.items():
        cells = " ".join(cell(r["videos"][s]["iou"]) for s in seeds)
        print(f"{run[-60:]:60s} {cells} {cell(r['mean_iou'])}")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
