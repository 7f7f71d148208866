"""Benchmark: mocap loading (BVH, ASF/AMC) to body poses over the shared mocap.

For every CMU file, Bandai Namco clip and HDM05 clip (ASF/AMC, each on its actor's ``.asf``):
parse, map the rig, forward kinematics, resample to
30 fps, height-normalise and build :class:`~egopose.skeleton.types.BodyPoses`
(:func:`egopose.motion.bvh_loading.load_body_poses`). Prints a table per source (files, frames in
and out, seconds, output frames per second, the subjects' original standing heights) and writes
JSON.

    .venv/bin/python benchmarks/bvh_load.py [--data DIR] [--out FILE.json] [--fps 30]
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

from egopose.motion.bvh_loading import load_body_poses

REPO_ROOT = Path(__file__).resolve().parents[1]
SOURCES = {
    "cmu": ("cmu_mocap", "bvh"),
    "bandai": ("bandai_namco_1", "bvh"),
    "hdm05": ("hdm05", "amc"),
}


def run(data_root: Path, target_fps: float = 30.0) -> dict:
    results: dict = {"data_root": str(data_root), "target_fps": target_fps, "sources": {}}
    for name, (folder, ext) in SOURCES.items():
        files = sorted((data_root / folder).rglob(f"*.{ext}"))
        if not files:
            raise SystemExit(f"no *.{ext} files under {data_root / folder}")
        frames_in = frames_out = 0
        heights, head_tops = [], []
        start = time.perf_counter()
        for path in files:
            poses = load_body_poses(path, target_fps=target_fps)
            frames_in += int(poses.meta["num_frames_file"])
            frames_out += poses.num_frames
            heights.append(poses.meta["original_height_m"])
            head_tops.append(float(np.median(poses.p_world_head_top_m[:, 1])))
        seconds = time.perf_counter() - start
        h = np.array(heights)
        results["sources"][name] = {
            "files": len(files),
            "frames_in": frames_in,
            "frames_out": frames_out,
            "seconds": seconds,
            "frames_out_per_s": frames_out / seconds,
            "original_height_m": {
                "min": float(h.min()),
                "median": float(np.median(h)),
                "max": float(h.max()),
                "distinct": sorted({round(float(v), 3) for v in h}),
            },
            "median_head_top_after_m": float(np.median(head_tops)),
        }
    results["total_seconds"] = sum(s["seconds"] for s in results["sources"].values())
    return results


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    default_data = Path(os.environ.get("EGOPOSE_DATA", REPO_ROOT.parent / "shared" / "data"))
    parser.add_argument("--data", type=Path, default=default_data, help="shared data root")
    parser.add_argument(
        "--out", type=Path, default=REPO_ROOT / "benchmarks" / "results" / "bvh_load.json"
    )
    parser.add_argument("--fps", type=float, default=30.0, help="target frame rate")
    args = parser.parse_args()
    results = run(args.data, args.fps)
    print("source   files  frames in frames out       s  frames/s")
    for name, s in results["sources"].items():
        print(
            f"{name:8} {s['files']:5d} {s['frames_in']:10d} {s['frames_out']:10d} "
            f"{s['seconds']:7.2f} {s['frames_out_per_s']:9.0f}"
        )
    print(f"total {results['total_seconds']:.2f} s")
    for name, s in results["sources"].items():
        h = s["original_height_m"]
        print(
            f"{name}: original height {h['min']:.3f}..{h['max']:.3f} m (median {h['median']:.3f}),"
            f" median head top after normalisation {s['median_head_top_after_m']:.3f} m"
        )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
