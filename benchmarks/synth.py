"""Benchmark: synthetic dataset building (``egopose synth``) and reading (``SyntheticDataset``).

Stages: builds a subset of the shared CMU pool (the first ``--per-subject`` files of every
subject folder, at most ``--max-frames`` frames each) in-process with one thread per native pool
(as a worker does), timing each stage of the per-frame pipeline (load, render, shade, background,
composite, augment, the rest: visibility, MHI, JPEG, writing). Rates are reported per core from
process CPU time (robust to other load on the machine) and as wall-clock rates, projected onto
the whole pool (discovery frame estimates) for ``--cores`` worker processes, with disk from the
bytes written per frame.

End to end (``--end-to-end``): runs the ``egopose synth`` command itself with ``--workers``
processes on the CMU + Bandai Namco 1 pool as the paper protocol builds it (``--train-only
bandai_namco_1``): ``pool`` is the whole pool (56k frames, ~3-10 min), ``subset`` the first
``--e2e-per-subject`` CMU files of every subject and every ``--e2e-bandai-every``-th Bandai clip
(a minute or less), ``none`` skips it. It reports the wall-clock frames/s (what the issue's
target is stated in) and, from the CPU time of the command's processes, the CPU time per frame
and the rate projected for ``--cores`` cores when nothing else runs (``cores / CPU s per frame``).

Reading: frames/s of ``SyntheticDataset.frames`` with poses + mask, + labels, + RGB (JPEG
decode), of random access (``__getitem__`` in a shuffled order) and of ``motion_windows(30)``.

    .venv/bin/python benchmarks/synth.py [--data DIR] [--per-subject 1] [--max-frames 300]
        [--image-size 256] [--cores 2] [--end-to-end subset|pool|none] [--workers 2]
        [--out benchmarks/results/synth.json]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import resource
import shutil
import subprocess
import sys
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
from egopose.synthesis.threads import single_threaded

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
            link.symlink_to(path.resolve())  # a relative --data would leave it dangling
            chosen.append(path)
    shutil.copy(cmu / "MANIFEST.tsv", into / "MANIFEST.tsv")
    return chosen


def bench_synthesis(args: argparse.Namespace, work: Path) -> tuple[dict[str, Any], Path]:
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
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        with single_threaded():  # as a worker process (build_dataset does it too)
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


def _link_pool_subset(data: Path, per_subject: int, bandai_every: int, into: Path) -> list[Path]:
    """Symlinked CMU + Bandai Namco 1 folders holding a subset of the pool (with their
    MANIFEST.tsv, so subjects and hashes are read as for the real folders)."""
    cmu, bandai = into / "cmu_mocap", into / "bandai_namco_1"
    _subset(data / "cmu_mocap", per_subject, cmu)
    bandai.mkdir(parents=True)
    for path in sorted((data / "bandai_namco_1").glob("*.bvh"))[::bandai_every]:
        (bandai / path.name).symlink_to(path.resolve())  # as in _subset
    shutil.copy(data / "bandai_namco_1" / "MANIFEST.tsv", bandai / "MANIFEST.tsv")
    return [cmu, bandai]


def bench_end_to_end(args: argparse.Namespace, work: Path) -> dict[str, Any]:
    """``egopose synth`` on the pool (or a subset), ``--workers`` processes: wall-clock rate,
    the CPU time of its processes per frame and the rate that projects to ``--cores`` cores."""
    if args.end_to_end == "pool":
        folders = [args.data / "cmu_mocap", args.data / "bandai_namco_1"]
    else:
        folders = _link_pool_subset(
            args.data, args.e2e_per_subject, args.e2e_bandai_every, work / "pool_subset"
        )
    out = work / "e2e"
    cmd = [sys.executable, "-m", "egopose.cli", "synth"]
    for folder in folders:
        cmd += ["--source", f"bvh:{folder.resolve()}"]
    cmd += ["--train-only", "bandai_namco_1", "--split-method", "paper"]
    cmd += ["--workers", str(args.workers), "--image-size", str(args.image_size)]
    cmd += ["--out", str(out), "--no-progress"]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    run = subprocess.run(cmd, capture_output=True, text=True, check=False)
    wall_s = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if run.returncode != 0:
        raise SystemExit(f"egopose synth failed ({run.returncode}):\n{run.stderr[-2000:]}")
    cpu_s = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    manifest = json.loads((out / "manifest.json").read_text(encoding="utf-8"))
    frames = int(manifest["totals"]["frames"])
    return {
        "scope": args.end_to_end,
        "command": " ".join(cmd[1:]),
        "workers": args.workers,
        "sequences": int(manifest["totals"]["sequences"]),
        "frames": frames,
        "wall_s": wall_s,
        "frames_per_s_wall": frames / wall_s,
        "cpu_s": cpu_s,
        "cpu_ms_per_frame": 1e3 * cpu_s / frames,
        "cores": args.cores,
        "frames_per_s_projected": args.cores * frames / cpu_s,
        "load_average_1min": os.getloadavg()[0],
    }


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
    parser.add_argument("--end-to-end", choices=("subset", "pool", "none"), default="subset")
    parser.add_argument("--workers", type=int, default=2, help="egopose synth --workers")
    parser.add_argument("--e2e-per-subject", type=int, default=1)
    parser.add_argument("--e2e-bandai-every", type=int, default=8)
    parser.add_argument("--out", type=Path, default=REPO_ROOT / "benchmarks/results/synth.json")
    args = parser.parse_args()
    if not (args.data / "cmu_mocap").is_dir():
        raise SystemExit(f"no CMU mocap under {args.data} (set --data or EGOPOSE_DATA)")
    with tempfile.TemporaryDirectory(prefix="egopose-synth-bench-") as tmp:
        syn, root = bench_synthesis(args, Path(tmp))
        read = bench_reading(root)
        e2e = bench_end_to_end(args, Path(tmp)) if args.end_to_end != "none" else None
    print(
        f"synthesis: {syn['frames']} frames of {len(syn['files'])} CMU files at "
        f"{syn['image_size']}x{syn['image_size']}, one process, one torch thread"
    )
    print(f"  {'stage':40s} {'CPU ms/frame':>12s} {'wall ms/frame':>13s}")
    total = 0.0
    for name, v in syn["stages"].items():
        total += v["cpu_ms_per_frame"]
        print(f"  {name:40s} {v['cpu_ms_per_frame']:12.2f} {v['wall_ms_per_frame']:13.2f}")
    print(f"  {'total':40s} {total:12.2f}")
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
    print(
        f"  projected to {args.cores} cores (CPU time): "
        f"{args.cores * syn['frames_per_cpu_s']:.0f} frames/s"
    )
    print("reading (frames/s):")
    for name, rate in read.items():
        print(f"  {name:40s} {rate:10.0f}")
    if e2e is not None:
        print(
            f"end to end: egopose synth --workers {e2e['workers']} on the {e2e['scope']} "
            f"(CMU + Bandai Namco 1), {e2e['sequences']} sequences, {e2e['frames']} frames"
        )
        print(
            f"  {'wall-clock':40s} {e2e['wall_s']:8.1f} s {e2e['frames_per_s_wall']:8.1f} frames/s"
        )
        print(
            f"  {'CPU time of its processes':40s} {e2e['cpu_s']:8.1f} s "
            f"{e2e['cpu_ms_per_frame']:8.2f} ms/frame"
        )
        print(
            f"  {'projected to ' + str(e2e['cores']) + ' idle cores':40s} "
            f"{e2e['frames_per_s_projected']:19.1f} frames/s "
            f"(load average now {e2e['load_average_1min']:.1f})"
        )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    results = {"synthesis": syn, "reading": read, "end_to_end": e2e}
    args.out.write_text(json.dumps(results, indent=1) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
