"""Per-frame latency of the shape net under onnxruntime (issue #13: ≤ 4 ms per frame, 2 cores).

Exports the shape net of each configuration (the ``cpu`` preset with the ``unet`` decoder, and
the paper decoder at the first ``cpu`` preset's widths, for comparison) or of a trained shape run
(``--run``) with ``torch.onnx.export`` (the exporter egopose uses), runs it on one 128×128 frame
with ``--threads`` intra-op threads, and reports the median, 90th percentile and best of
``--repeats`` calls after a warm-up. Prints a table and writes JSON.

Run: ``python benchmarks/shape_latency.py [--run RUN] [--threads 2]``
(``benchmarks/results/shape_latency.json``). The numbers depend on what else the machine runs:
say so beside them.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np
import onnxruntime as ort
import torch

from egopose.atomic import write_json_atomic
from egopose.models import ModelConfig, ShapeNet
from egopose.runs.networks import load_shape_net


def _nets(runs: list[Path]) -> dict[str, ShapeNet]:
    torch.manual_seed(0)
    nets = {
        "cpu preset (unet decoder)": ShapeNet(ModelConfig.preset("cpu")),
        "paper decoder, first cpu widths": ShapeNet(
            ModelConfig.preset("cpu", shape_net_decoder="paper", shape_net_widths=(12, 24, 32, 48))
        ),
    }
    for run in runs:
        nets[str(run)] = load_shape_net(run)[0]
    return nets


def time_onnx(net: ShapeNet, threads: int, repeats: int) -> dict[str, float]:
    """Export ``net`` and time onnxruntime on one frame (ms)."""
    n = net.cfg.image_size
    x = torch.rand(1, 3, n, n)
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "shape_net.onnx")
        with warnings.catch_warnings(), torch.no_grad():
            warnings.simplefilter("ignore")
            torch.onnx.export(
                net.eval(), (x,), path, input_names=["rgb"], output_names=["logits"],
                dynamo=True, external_data=False, verbose=False,
            )  # fmt: skip
        options = ort.SessionOptions()
        options.intra_op_num_threads = threads
        session = ort.InferenceSession(path, options, providers=["CPUExecutionProvider"])
    feed = {"rgb": x.numpy()}
    for _ in range(10):
        session.run(None, feed)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        session.run(None, feed)
        times.append((time.perf_counter() - t0) * 1e3)
    return {
        "params": int(sum(p.numel() for p in net.parameters())),
        "median_ms": float(np.median(times)),
        "p90_ms": float(np.percentile(times, 90)),
        "best_ms": float(min(times)),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", type=Path, action="append", default=[], help="a shape run")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=300)
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/shape_latency.json"))
    args = ap.parse_args()
    rows = {
        name: time_onnx(net, args.threads, args.repeats) for name, net in _nets(args.run).items()
    }
    print(f"{'shape net':40s} {'params':>8s} {'median':>8s} {'p90':>8s} {'best':>8s}  (ms)")
    for name, r in rows.items():
        print(
            f"{name:40s} {r['params']:8d} {r['median_ms']:8.2f} {r['p90_ms']:8.2f} "
            f"{r['best_ms']:8.2f}"
        )
    target = rows["cpu preset (unet decoder)"]["median_ms"]
    print(f"target median <= 4 ms: {target:.2f} {'met' if target <= 4.0 else 'MISSED'}")
    write_json_atomic(args.out, {"threads": args.threads, "repeats": args.repeats, "nets": rows})
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
