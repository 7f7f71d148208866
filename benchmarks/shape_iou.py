"""Foreground IoU of trained shape nets on a dataset's test split (the paper's Fig. 6 comparison).

For each ``--run`` (an ``egopose train shape`` run folder), the shape net predicts the mask of
every test frame (or ``--max-frames`` evenly spaced ones) from the composite, at the net's input
resolution; the rendered mask, area-resampled to that resolution, is the truth. IoU is
accumulated over all pixels of all frames (intersection / union), and also reported per frame
(mean over frames whose true or predicted mask is non-empty). Only the test split is read.

Run: ``.venv/bin/python benchmarks/shape_iou.py --data DATASET --run runs/shape
--run runs/shape-nocoord`` (prints a table, writes ``benchmarks/results/shape_iou.json``).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from egopose.data import SyntheticDataset, collate_samples
from egopose.runs.inputs import resize_mask, resize_rgb
from egopose.runs.networks import load_shape_net


def score_run(
    run: Path, dataset: SyntheticDataset, indices: np.ndarray, batch: int
) -> dict[str, float]:
    net, config = load_shape_net(run)
    size = net.cfg.image_size
    inter = union = 0.0
    per_frame: list[float] = []
    t0 = time.perf_counter()
    with torch.inference_mode():
        for start in range(0, len(indices), batch):
            b = collate_samples([dataset[int(i)] for i in indices[start : start + batch]])
            assert b.rgb is not None and b.mask is not None
            pred = net(resize_rgb(b.rgb, size))[:, 0] > 0
            mask = resize_mask(b.mask, size)
            i = (pred & mask).flatten(1).sum(1).double()
            u = (pred | mask).flatten(1).sum(1).double()
            inter += float(i.sum())
            union += float(u.sum())
            per_frame += (i[u > 0] / u[u > 0]).tolist()
    return {
        "coord_maps": config.model_config.use_coord_maps,
        "image_size": int(size),
        "frames": int(len(indices)),
        "iou": inter / union if union else 1.0,
        "mean_frame_iou": float(np.mean(per_frame)) if per_frame else 1.0,
        "seconds": time.perf_counter() - t0,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, nargs="+", required=True)
    ap.add_argument("--run", type=Path, action="append", required=True)
    ap.add_argument("--max-frames", type=int, default=None)
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/shape_iou.json"))
    args = ap.parse_args()

    dataset = SyntheticDataset([str(d) for d in args.data], "test", fields=("rgb", "mask"))
    n = len(dataset)
    indices = np.arange(n)
    if args.max_frames is not None and args.max_frames < n:
        indices = np.linspace(0, n - 1, args.max_frames).round().astype(int)
    results = {str(run): score_run(run, dataset, indices, args.batch) for run in args.run}

    header = ("run", "coord maps", "px", "frames", "IoU", "frame IoU")
    print(
        f"{header[0]:40s} {header[1]:>10s} {header[2]:>4s} {header[3]:>7s} {header[4]:>6s} "
        f"{header[5]:>9s}"
    )
    for run, r in results.items():
        print(
            f"{run:40s} {str(r['coord_maps']):>10s} {r['image_size']:4d} {r['frames']:7d} "
            f"{r['iou']:6.3f} {r['mean_frame_iou']:9.3f}"
        )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    payload = {"data": [str(d) for d in args.data], "split": "test", "runs": results}
    tmp = args.out.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(payload, indent=2) + "\n")
    tmp.replace(args.out)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
