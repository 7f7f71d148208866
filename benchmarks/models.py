"""Size and CPU cost of every network (egopose.models) at both presets, batch 1 (one frame).

For each preset and network: parameters, FLOPs per frame (``torch.utils.flop_counter``: 2 per
multiply-add of convolutions and matrix products; pooling, upsampling and element-wise ops are not
counted) and the eager PyTorch CPU forward time per frame (eval mode, ``torch.inference_mode``,
batch 1, after a warm-up; best and median of ``--repeats`` calls) at each ``--threads`` setting.
The ``pipeline`` row times one whole frame: shape net → mask downsampling → stage 1 → pose volume
(:func:`egopose.features.pose_volume.pose_volume` from the stage-1 head pose) → stage 2; its FLOPs
are the networks'. The target is ≤ 20 ms per frame on a 2-core CPU (with onnxruntime later).

The best time is the figure to compare on a machine shared with other jobs: the median shows how
much the load inflated it (the JSON records the load average).

Run: ``.venv/bin/python benchmarks/models.py`` (prints a table, writes
``benchmarks/results/models.json``).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch
from torch import nn
from torch.utils.flop_counter import FlopCounterMode

from egopose.camera import FisheyeCamera
from egopose.features.pose_volume import camera_pose_from_head, pose_volume
from egopose.models import (
    ModelConfig,
    MotionFeatureNet,
    ShapeFeatureNet,
    ShapeNet,
    Stage1,
    Stage1RNN,
    Stage2,
    mask_to_shape_input,
)
from egopose.models.config import PRESETS
from egopose.skeleton.keypoints import HEAD

RESULTS = Path(__file__).resolve().parent / "results" / "models.json"


def _params(*modules: nn.Module) -> int:
    return sum(p.numel() for m in modules for p in m.parameters())


def _flops(fn: Callable[[], Any]) -> int:
    with FlopCounterMode(display=False) as counter:
        fn()
    return int(counter.get_total_flops())


def _time_ms(fn: Callable[[], Any], repeats: int) -> tuple[float, float]:
    for _ in range(5):
        fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(1e3 * (time.perf_counter() - t0))
    return min(times), statistics.median(times)


def _cases(preset: str) -> list[tuple[str, tuple[nn.Module, ...], Callable[[], Any]]]:
    """(name, modules, one-frame call) for every network of the preset and the whole frame."""
    cfg = ModelConfig.preset(preset)
    torch.manual_seed(0)
    shape_net, motion_net = ShapeNet(cfg).eval(), MotionFeatureNet(cfg).eval()
    shape_features, stage1 = ShapeFeatureNet(cfg).eval(), Stage1(cfg).eval()
    rnn = Stage1RNN(ModelConfig.preset(preset, variant="stage1_rnn")).eval()
    stage2 = Stage2(cfg).eval()
    n, s = cfg.image_size, cfg.mask_size
    camera = FisheyeCamera.from_fov(n, n, 180.0)
    rgb = torch.rand(1, 3, n, n)
    mhi = 0.3 * torch.randn(1, cfg.mhi_rows, cfg.mhi_window)
    shape_input = (torch.rand(1, 1, s, s) > 0.8).float()
    volume = (torch.rand(1, 1, cfg.volume_size, cfg.volume_size, cfg.volume_size) > 0.9).float()
    feature, kp = torch.rand(1, cfg.motion_feature_dim), 0.4 * torch.randn(1, 17, 3)
    hidden = torch.zeros(1, 1, rnn.cfg.rnn_hidden)

    def frame() -> torch.Tensor:
        mask = shape_net.predict_mask(rgb)
        out = stage1(mhi, mask_to_shape_input(mask, s))
        R_body_cam, p_body_cam = camera_pose_from_head(out.keypoints[:, HEAD], out.f, out.u)
        vol = pose_volume(
            mask, R_body_cam, p_body_cam, camera, size=cfg.volume_size, extent_m=cfg.volume_extent_m
        )
        return stage2(vol, out.motion_feature, out.keypoints)

    return [
        ("ShapeNet", (shape_net,), lambda: shape_net(rgb)),
        ("MotionFeatureNet", (motion_net,), lambda: motion_net(mhi)),
        ("ShapeFeatureNet+balancer", (shape_features,), lambda: shape_features(shape_input)),
        ("Stage1 (both branches)", (stage1,), lambda: stage1(mhi, shape_input)),
        (
            "Stage1RNN (one step)",
            (rnn,),
            lambda: rnn.forward_with_state(mhi[:, None], shape_input[:, None], hidden),
        ),
        ("Stage2", (stage2,), lambda: stage2(volume, feature, kp)),
        ("pipeline (one frame)", (shape_net, stage1, stage2), frame),
    ]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=50, help="timed calls per row")
    parser.add_argument(
        "--threads", type=int, nargs="+", default=[1, 2], help="torch intra-op thread counts"
    )
    args = parser.parse_args()
    threads_before = torch.get_num_threads()
    rows = []
    with torch.inference_mode():
        for preset in PRESETS:
            cfg = ModelConfig.preset(preset)
            for name, modules, fn in _cases(preset):
                row: dict[str, Any] = {
                    "preset": preset,
                    "image_size": cfg.image_size,
                    "network": name,
                    "params": _params(*modules),
                    "mflops": round(_flops(fn) / 1e6, 2),
                }
                for t in args.threads:
                    torch.set_num_threads(t)
                    best, median = _time_ms(fn, args.repeats)
                    row[f"ms_best_{t}t"] = round(best, 3)
                    row[f"ms_median_{t}t"] = round(median, 3)
                torch.set_num_threads(threads_before)
                rows.append(row)
    cols = [f"ms_{k}_{t}t" for t in args.threads for k in ("best", "median")]
    header = f"{'preset':6s} {'network':26s} {'params':>9s} {'MFLOPs':>8s} " + " ".join(
        f"{c[3:]:>13s}" for c in cols
    )
    print(f"egopose.models, batch 1, eager torch {torch.__version__}, {os.cpu_count()} CPUs")
    print(header)
    print("-" * len(header))
    for r in rows:
        print(
            f"{r['preset']:6s} {r['network']:26s} {r['params']:9d} {r['mflops']:8.1f} "
            + " ".join(f"{r[c]:13.2f}" for c in cols)
        )
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(
        json.dumps(
            {
                "benchmark": "models",
                "torch": torch.__version__,
                "machine": platform.processor() or platform.machine(),
                "cpu_count": os.cpu_count(),
                "load_average_1_5_15": [round(x, 2) for x in os.getloadavg()],
                "repeats": args.repeats,
                "rows": rows,
            },
            indent=2,
        )
        + "\n"
    )
    print(f"wrote {RESULTS}")


if __name__ == "__main__":
    main()
