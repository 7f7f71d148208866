"""Per-frame latency and memory of the streaming estimator, per stage (``egopose bench latency``).

Design. The bench drives :meth:`egopose.runtime.streaming.StreamingEstimator.step` — the real
per-frame path, not the networks alone — over a synthetic stream at the run camera's size:
noise RGB inside the image circle and a walking, slowly turning camera at 30 fps
(:func:`synthetic_stream`). Every step records its stages in ``last_timings_s`` (image
conversion, shape net, motion history image, stage 1, pose volume, stage 2, repositioning, the
smoother when the stream config has one, and the total); ``egopose bench latency`` adds, by
default, the lens remap from a 384-px 200° lens (``egopose render-video``'s) into the training
camera and the smoother ``egopose infer`` runs, so its total is the whole per-frame path.
After ``warmup`` frames the bench takes the median, p99 and mean of each over ``frames`` frames.
Timings on CUDA synchronise the device around each stage.

Memory: ``peak_rss_mb`` is the process's peak resident set (``resource.getrusage``; it includes
the interpreter, torch, onnxruntime and the weights); ``step_python_peak_mb`` is the peak of
Python/numpy allocations inside the steps (``tracemalloc``, measured on a separate pass so that it
does not slow the timed one; torch and onnxruntime allocate natively and are not seen by it);
``cuda_peak_mb`` is ``torch.cuda.max_memory_allocated`` on CUDA. The load average is recorded:
on a shared 2-core machine the numbers are only as good as the machine was idle.
"""

from __future__ import annotations

import os
import platform
import resource
import time
import tracemalloc
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
import torch

from egopose.camera import FisheyeCamera
from egopose.device import LensRemap
from egopose.geometry import make_transform, rot_x, yaw_matrix
from egopose.runtime.streaming import STAGES, StreamingEstimator

__all__ = ["LatencyReport", "format_table", "measure_latency", "synthetic_stream"]


@dataclass
class LatencyReport:
    """What :func:`measure_latency` measured (all times in milliseconds).

    Attributes:
        backend, device: what ran the networks.
        run: the run folder; preset: its model preset; stage: ``stage1`` or ``stage2``.
        frames, warmup: timed and untimed frames.
        stages: ``{stage: {"median_ms", "p99_ms", "mean_ms"}}`` for the stages that ran and
            ``"total"``.
        peak_rss_mb, step_python_peak_mb, cuda_peak_mb: memory (module docstring).
        machine: CPU count, torch threads, load average, platform.
    """

    backend: str
    device: str
    run: str
    preset: str
    stage: str
    frames: int
    warmup: int
    stages: dict[str, dict[str, float]]
    peak_rss_mb: float
    step_python_peak_mb: float
    cuda_peak_mb: float | None
    machine: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def synthetic_stream(
    camera: FisheyeCamera, frames: int, *, fps: float = 30.0, seed: int = 0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(images (N, H, W, 3) uint8, Ts_world_cam (N, 4, 4), timestamps_s (N,))``.

    The camera walks at 1.2 m/s along its heading at 1.585 m (the standing camera height of a
    1.70 m wearer) with a 2 cm gait bob, turns at 20°/s and looks 20° down; the images are
    uniform noise inside the image circle (cost does not depend on content).
    """
    rng = np.random.default_rng(seed)
    t = np.arange(frames) / fps
    circle = camera.valid_mask()
    images = rng.integers(0, 256, (frames, camera.height, camera.width, 3), dtype=np.uint8)
    images *= circle[None, :, :, None].astype(np.uint8)
    yaw = np.radians(20.0) * t
    pitch_down = np.radians(20.0)
    # Looking along world +z, image down along world -y: x_cam = y_cam × z_cam = -x_world.
    R_world_cam0 = np.diag([-1.0, -1.0, 1.0])
    R_pitch = rot_x(-pitch_down)  # about x_cam; negative turns z_cam towards +y_cam (down)
    Ts = np.empty((frames, 4, 4))
    pos = np.zeros(3)
    for i in range(frames):
        R_yaw = yaw_matrix(yaw[i])
        heading = R_yaw @ np.array([0.0, 0.0, 1.0])
        if i:
            pos = pos + heading * 1.2 / fps
        p = pos + np.array([0.0, 1.585 + 0.02 * np.sin(2 * np.pi * 1.8 * t[i]), 0.0])
        Ts[i] = make_transform(R_yaw @ R_world_cam0 @ R_pitch, p)
    return images, Ts, t


def _summary(values_s: list[float]) -> dict[str, float]:
    ms = np.asarray(values_s) * 1e3
    return {
        "median_ms": float(np.median(ms)),
        "p99_ms": float(np.percentile(ms, 99)),
        "mean_ms": float(ms.mean()),
    }


def measure_latency(
    estimator: StreamingEstimator,
    *,
    backend: str,
    frames: int = 200,
    warmup: int = 20,
    memory_frames: int | None = None,
    seed: int = 0,
    remap: LensRemap | None = None,
) -> LatencyReport:
    """Time ``frames`` steps of ``estimator`` after ``warmup`` steps (module docstring).

    ``memory_frames`` more steps (default ``min(20, frames)``) run under ``tracemalloc``. With
    ``remap`` the frames come in its source lens and each is remapped into the training camera
    before its step, as ``egopose infer`` does: a ``remap`` stage, counted in ``total``.

    Raises:
        ValueError: ``frames`` < 1 or ``warmup`` < 0.
    """
    if frames < 1 or warmup < 0:
        raise ValueError(f"frames must be >= 1 and warmup >= 0, got {frames} and {warmup}")
    memory_frames = min(20, frames) if memory_frames is None else memory_frames
    total = warmup + frames + memory_frames
    lens = estimator.camera if remap is None else remap.source
    images, Ts, ts = synthetic_stream(lens, total, fps=estimator.config.fps, seed=seed)  # type: ignore[arg-type]
    device = estimator.device
    if device.type == "cuda":
        torch.cuda.reset_peak_memory_stats(device)
    estimator.reset()
    per_stage: dict[str, list[float]] = {}

    def step(i: int) -> dict[str, float]:
        t0 = time.perf_counter()
        image = images[i] if remap is None else remap(images[i])
        t_remap = time.perf_counter() - t0
        estimator.step(image, Ts[i], float(ts[i]))
        timings = dict(estimator.last_timings_s)
        if remap is not None:
            timings["remap"] = t_remap
            timings["total"] = timings.get("total", 0.0) + t_remap
        return timings

    for i in range(warmup + frames):
        timings = step(i)
        if i >= warmup:
            for name, value in timings.items():
                per_stage.setdefault(name, []).append(value)
    tracemalloc.start()
    for i in range(warmup + frames, total):
        step(i)
    _, py_peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    order = [s for s in ("remap", *STAGES, "total") if s in per_stage]
    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    return LatencyReport(
        backend=backend,
        device=str(device),
        run=str(estimator.nets.run_dir),
        preset=estimator.cfg1.preset,
        stage=estimator.nets.stage,
        frames=frames,
        warmup=warmup,
        stages={name: _summary(per_stage[name]) for name in order},
        peak_rss_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
        step_python_peak_mb=py_peak / 2**20,
        cuda_peak_mb=(
            torch.cuda.max_memory_allocated(device) / 2**20 if device.type == "cuda" else None
        ),
        machine={
            "cpu_count": os.cpu_count(),
            "torch_threads": torch.get_num_threads(),
            "load_avg_1m": round(load[0], 2),
            "platform": platform.platform(),
            "processor": platform.processor(),
            "cuda_device": torch.cuda.get_device_name(device) if device.type == "cuda" else None,
            "time": time.strftime("%Y-%m-%dT%H:%M:%S"),
        },
    )


def format_table(reports: list[LatencyReport]) -> str:
    """A text table: one row per stage, median / p99 per report (column), then memory."""
    names = [s for s in ("remap", *STAGES, "total") if any(s in r.stages for r in reports)]
    heads = [f"{r.backend}/{r.device}" for r in reports]
    width = max(14, *(len(h) + 2 for h in heads))
    lines = [
        f"run {reports[0].run} ({reports[0].stage}, preset {reports[0].preset}), "
        f"{reports[0].frames} frames after {reports[0].warmup} warm-up, "
        f"load avg {reports[0].machine.get('load_avg_1m')}",
        f"{'stage':<12}" + "".join(f"{h + ' med/p99 ms':>{width + 12}}" for h in heads),
    ]
    for name in names:
        cells = []
        for r in reports:
            s = r.stages.get(name)
            cells.append("-" if s is None else f"{s['median_ms']:.2f} / {s['p99_ms']:.2f}")
        lines.append(f"{name:<12}" + "".join(f"{c:>{width + 12}}" for c in cells))
    lines.append(
        f"{'peak RSS MB':<12}" + "".join(f"{r.peak_rss_mb:>{width + 12}.0f}" for r in reports)
    )
    lines.append(
        f"{'py peak MB':<12}"
        + "".join(f"{r.step_python_peak_mb:>{width + 12}.2f}" for r in reports)
    )
    if any(r.cuda_peak_mb is not None for r in reports):
        lines.append(
            f"{'cuda peak MB':<12}"
            + "".join(f"{(r.cuda_peak_mb or 0.0):>{width + 12}.1f}" for r in reports)
        )
    return "\n".join(lines)
