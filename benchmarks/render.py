"""Throughput of the fisheye self-view renderer (egopose.synthesis.render) on the CPU.

Scenes: procedural everyday motion (walking, sitting, looking around, ...; the body usually covers
a few per cent of the image) and frames of reaching / waving / pointing / picking up in which the
hands are in view. Every configuration is timed ``--repeats`` times (after a warm-up) and the
best and median frames/s are reported, single process, torch's default thread count.

Run: ``.venv/bin/python benchmarks/render.py`` (prints a table, writes
``benchmarks/results/render.json``).
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time
from pathlib import Path

import numpy as np
import torch

from egopose.camera import FisheyeCamera, head_camera
from egopose.motion.procedural import generate_script, generate_sequence
from egopose.skeleton.body import body_poses
from egopose.synthesis.body_model import build_primitives
from egopose.synthesis.body_shape import body_shape_bank
from egopose.synthesis.primitives import PART_NAMES
from egopose.synthesis.render import render_self_view

RESULTS = Path(__file__).resolve().parent / "results" / "render.json"
_HANDS = [PART_NAMES.index("left_hand"), PART_NAMES.index("right_hand")]


def _scene(body, shape, camera, frames: int, *, hands: bool):
    prims = build_primitives(body, shape)
    Ts = head_camera(body).Ts_world_cam
    idx = np.arange(body.num_frames)
    if hands:
        out = render_self_view(prims, Ts, camera, normals=False)
        in_view = torch.isin(out.labels.flatten(1), torch.tensor(_HANDS, dtype=torch.uint8))
        idx = idx[in_view.any(dim=1).numpy()]
    if idx.size == 0:
        raise RuntimeError("no frames for the scene")
    idx = np.resize(idx, frames)
    return prims, Ts[idx], idx


def _time(prims, Ts, idx, camera, *, normals: bool, chunk: int, repeats: int) -> list[float]:
    render_self_view(prims, Ts[:chunk], camera, frames=idx[:chunk], normals=normals)  # warm-up
    fps = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        render_self_view(prims, Ts, camera, frames=idx, normals=normals, chunk_frames=chunk)
        fps.append(idx.size / (time.perf_counter() - t0))
    return fps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=480, help="frames per timed run")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--size", type=int, default=256, help="image width = height (px)")
    args = parser.parse_args()

    camera = FisheyeCamera.from_fov(args.size, args.size, 180.0)
    shape = body_shape_bank(8, seed=0)[5]
    everyday = body_poses(generate_sequence(3, 20.0))
    reaching = body_poses(
        generate_script(["reach", "wave", "point", "pick_up", "reach", "wave"], seed=4)
    )
    scenes = {
        "procedural (everyday)": _scene(everyday, shape, camera, args.frames, hands=False),
        "hands in view": _scene(reaching, shape, camera, args.frames, hands=True),
    }
    rows = []
    for name, (prims, Ts, idx) in scenes.items():
        out = render_self_view(prims, Ts, camera, frames=idx, normals=False)
        fg = float(out.foreground_fraction.mean())
        for normals in (False, True):
            for chunk in (8, 16):
                fps = _time(
                    prims, Ts, idx, camera, normals=normals, chunk=chunk, repeats=args.repeats
                )
                rows.append(
                    {
                        "scene": name,
                        "outputs": "mask+depth+labels" + ("+normals" if normals else ""),
                        "chunk_frames": chunk,
                        "frames": int(idx.size),
                        "foreground_pct": round(100 * fg, 2),
                        "fps_best": round(max(fps), 1),
                        "fps_median": round(statistics.median(fps), 1),
                    }
                )
    header = (
        f"{'scene':24s} {'outputs':28s} {'chunk':>5s} {'fg %':>6s} {'fps best':>9s} {'median':>8s}"
    )
    print(
        f"renderer, {args.size}x{args.size} 180° equidistant, "
        f"torch threads {torch.get_num_threads()}"
    )
    print(header)
    print("-" * len(header))
    for r in rows:
        print(
            f"{r['scene']:24s} {r['outputs']:28s} {r['chunk_frames']:5d} "
            f"{r['foreground_pct']:6.2f} {r['fps_best']:9.1f} {r['fps_median']:8.1f}"
        )
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(
        json.dumps(
            {
                "benchmark": "render",
                "image_size": args.size,
                "torch_threads": torch.get_num_threads(),
                "torch": torch.__version__,
                "machine": platform.processor() or platform.machine(),
                "rows": rows,
            },
            indent=2,
        )
        + "\n"
    )
    print(f"wrote {RESULTS}")


if __name__ == "__main__":
    main()
