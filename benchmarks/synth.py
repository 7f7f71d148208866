"""Benchmark: synthetic dataset building (``egopose synth``) and reading (``SyntheticDataset``).

Synthesis: builds a subset of the shared CMU pool (the first ``--per-subject`` files of every
subject folder, at most ``--max-frames`` frames each) in-process with one torch thread, timing
each stage of the per-frame pipeline (load, render, shade, background, composite, augment, the
rest: visibility, JPEG, writing). Rates are reported per core from process CPU time (robust to
other load on the machine) and as wall-clock rates, and projected onto the whole pool
(discovery frame estimates) for ``--cores`` worker processes, with disk from the bytes written
per frame.

Reading: frames/s of ``SyntheticDataset.frames`` with poses + mask, + labels, + RGB (JPEG
decode), of random access (``__getitem__`` in a shuffled order) and of ``motion_windows(30)``.

    .venv/bin/python benchmarks/synth.py [--data DIR] [--per-subject 1] [--max-frames 300]
        [--image-size 256] [--cores 2] [--out benchmarks/results/synth.json]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import shutil
import tempfile
import time
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from egopose.data import SyntheticDataset
from egopose.synthesis import sequence as synth_sequence
from egopose.synthesis.backend import default_backend
from egopose.synthesis.config import SynthConfig
from egopose.synthesis.dataset import build_dataset
from egopose.synthesis.sources import discover_sources, parse_source_spec

REPO_ROOT = Path(__file__).resolve().parents[1]


def _timed(fn: Callable[..., Any], name: str, acc: dict[str, list[float]]) -> Callable[..., Any]:
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        t0, c0 = time.perf_counter(), time.process_time()
        out = fn(*args, **kwargs)
        acc[name].append(time.process_time() - c0)
        acc[name + "_wall"].append(time.perf_counter() - t0)
        return out

    return wrapper


def _subset(cmu: Path, per_subject: int, into: Path) -> list[Path]:
    chosen: list[Path] = []
    for folder in sorted(p for p in cmu.iterdir() if p.is_dir()):
        for path in sorted(folder.glob("*.bvh"))[:per_subject]:
            link = into / folder.name / path.name
            link.parent.mkdir(parents=True, exist_ok=True)
            link.symlink_to(path)
            chosen.append(path)
    shutil.copy(cmu / "MANIFEST.tsv", into / "MANIFEST.tsv")
    return chosen


def bench_synthesis(args: argparse.Namespace, work: Path) -> tuple[dict[str, Any], Path]:
    import torch

    cmu = args.data / "cmu_mocap"
    subset = work / "cmu_subset"
    files = _subset(cmu, args.per_subject, subset)
    acc: dict[str, list[float]] = defaultdict(list)
    base = default_backend()
    backend = dataclasses.replace(
        base,
        **{
            f: _timed(getattr(base, f), f, acc)
            for f in (
                "build_primitives",
                "render_self_view",
                "shade",
                "background",
                "composite",
                "photometric_augment",
            )
        },
    )
    load = synth_sequence._load_body
    synth_sequence._load_body = _timed(load, "load_body", acc)  # type: ignore[assignment]
    config = SynthConfig(
        image_size=args.image_size, max_frames_per_sequence=args.max_frames, seed=0
    )
    out = work / "ds"
    torch.set_num_threads(1)
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        report = build_dataset(
            [f"bvh:{subset}"], out, config, workers=1, progress=False, backend=backend
        )
    finally:
        synth_sequence._load_body = load  # type: ignore[assignment]
    wall_s = time.perf_counter() - t0
    cpu_s = time.process_time() - c0
    frames = report.frames
    disk = sum(p.stat().st_size for p in (out / "sequences").glob("*.npz"))

    pool, _ = discover_sources([parse_source_spec(f"bvh:{cmu}")], seed=0, fps=30.0)
    pool_frames = sum(s.estimated_frames for s in pool)
    per_core = frames / cpu_s
    stages = {
        name: {
            "cpu_ms_per_frame": 1e3 * sum(v) / frames,
            "wall_ms_per_frame": 1e3 * sum(acc[name + "_wall"]) / frames,
        }
        for name, v in acc.items()
        if not name.endswith("_wall")
    }
    other = cpu_s - sum(sum(v) for k, v in acc.items() if not k.endswith("_wall"))
    stages["other (visibility, MHI, JPEG, npz)"] = {
        "cpu_ms_per_frame": 1e3 * other / frames,
        "wall_ms_per_frame": float("nan"),
    }
    result = {
        "files": [str(p.relative_to(cmu)) for p in files],
        "image_size": args.image_size,
        "max_frames_per_sequence": args.max_frames,
        "frames": frames,
        "wall_s": wall_s,
        "cpu_s": cpu_s,
        "frames_per_s_wall_1_process": frames / wall_s,
        "frames_per_cpu_s": per_core,
        "bytes_per_frame": disk / frames,
        "stages": stages,
        "pool": {
            "sequences": len(pool),
            "frames_estimated": pool_frames,
            "cores": args.cores,
            "projected_minutes": pool_frames / (per_core * args.cores) / 60.0,
            "projected_disk_gb": pool_frames * disk / frames / 1e9,
        },
    }
    return result, out


def bench_reading(root: Path) -> dict[str, Any]:
    results: dict[str, Any] = {}
    for name, fields in (
        ("poses", ()),
        ("poses+mask", ("mask",)),
        ("poses+mask+labels", ("mask", "labels")),
        ("poses+mask+labels+rgb", ("mask", "labels", "rgb")),
    ):
        ds = SyntheticDataset(root, "all", fields=fields, window=30)
        t0 = time.perf_counter()
        n = sum(1 for _ in ds.frames())
        results[name] = n / (time.perf_counter() - t0)
    ds = SyntheticDataset(root, "all", fields=("mask",), cache_sequences=64)
    order = np.random.default_rng(0).permutation(len(ds))
    for i in order[:50]:
        ds[int(i)]  # warm the cache
    t0 = time.perf_counter()
    for i in order:
        ds[int(i)]
    results["random poses+mask (cache holds all)"] = len(order) / (time.perf_counter() - t0)
    ds = SyntheticDataset(root, "all", fields=())
    t0 = time.perf_counter()
    w = ds.motion_windows(30)
    results["motion_windows(30)"] = len(w) / (time.perf_counter() - t0)
    return results


def main() -> None:
    default_data = Path(os.environ.get("EGOPOSE_DATA", REPO_ROOT.parent / "shared" / "data"))
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=default_data)
    parser.add_argument("--per-subject", type=int, default=1)
    parser.add_argument("--max-frames", type=int, default=300)
    parser.add_argument("--image-size", type=int, default=256)
    parser.add_argument("--cores", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--out", type=Path, default=REPO_ROOT / "benchmarks/results/synth.json")
    args = parser.parse_args()
    if not (args.data / "cmu_mocap").is_dir():
        raise SystemExit(f"no CMU mocap under {args.data} (set --data or EGOPOSE_DATA)")
    with tempfile.TemporaryDirectory(prefix="egopose-synth-bench-") as tmp:
        syn, root = bench_synthesis(args, Path(tmp))
        read = bench_reading(root)
    print(
        f"synthesis: {syn['frames']} frames of {len(syn['files'])} CMU files at "
        f"{syn['image_size']}x{syn['image_size']}, one process, one torch thread"
    )
    print(f"  {'stage':40s} {'CPU ms/frame':>12s} {'wall ms/frame':>13s}")
    for name, v in syn["stages"].items():
        print(f"  {name:40s} {v['cpu_ms_per_frame']:12.1f} {v['wall_ms_per_frame']:13.1f}")
    print(
        f"  frames per CPU second: {syn['frames_per_cpu_s']:.1f}; wall (1 process): "
        f"{syn['frames_per_s_wall_1_process']:.1f} frames/s; "
        f"{syn['bytes_per_frame'] / 1e3:.1f} kB/frame"
    )
    pool = syn["pool"]
    print(
        f"  CMU pool: {pool['sequences']} sequences, ~{pool['frames_estimated']} frames -> "
        f"{pool['projected_minutes']:.1f} min on {pool['cores']} cores, "
        f"{pool['projected_disk_gb']:.2f} GB"
    )
    print("reading (frames/s):")
    for name, rate in read.items():
        print(f"  {name:40s} {rate:10.0f}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"synthesis": syn, "reading": read}, indent=1) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
