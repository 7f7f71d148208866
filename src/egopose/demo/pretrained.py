"""The quick demo: the shipped model on a fisheye video it has never seen (``egopose demo``).

End to end, as a user with a device would run it: ``egopose render-video`` makes a fisheye video
of a procedural wearer (a seed no training set uses) through a lens that is not the training
camera (384 px, 200°), with its camera JSON, its TUM trajectory on a device clock and its ground
truth; ``egopose infer --run pretrained`` remaps every frame into the training camera and
estimates the poses with the model shipped in the package (smoothing on, as by default); then
the poses are scored against the truth next to the AllStand and AllSit poses of the model's own
training data (:func:`egopose.evaluation.video_score.score_video`), in ``egopose eval``'s
``results.json`` schema, with the paper's table and the temporal table printed.

Written to ``out_dir``: ``video/`` (the bundle), ``infer/`` (``overlay.mp4``,
``trajectory.png``, ``poses.jsonl``, ``poses.npz``, ``preview/``, ``summary.json``),
``results.json`` + ``results.md`` and ``summary.json``. Takes about a minute on a 2-core CPU;
``egopose demo --train`` is the train-everything demo (:mod:`egopose.demo.training`).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

import egopose.demo.cli_runner as cli_runner
from egopose import __version__
from egopose.atomic import write_json_atomic

__all__ = ["PretrainedDemoConfig", "run_pretrained_demo"]


@dataclass(frozen=True)
class PretrainedDemoConfig:
    """What the quick demo renders and runs.

    Attributes:
        model: the shipped model (``egopose infer --run``).
        seed: the synthetic engine's seed for the video (no training set uses 2026).
        sequence_index: which procedural sequence of that seed.
        frames: video frames (30 fps).
        image_size: the video's side in pixels (the training camera is 256).
        fov_deg: the video lens' field of view (equidistant; the training camera's is 180).
        backend: where the networks run (``torch`` or ``onnx``).
    """

    model: str = "pretrained"
    seed: int = 2026
    sequence_index: int = 0
    frames: int = 450
    image_size: int = 384
    fov_deg: float = 200.0
    backend: str = "torch"

    def __post_init__(self) -> None:
        if self.frames < 60:
            raise ValueError(f"frames must be >= 60 (two motion windows), got {self.frames}")
        if self.image_size < 64:
            raise ValueError(f"image_size must be >= 64, got {self.image_size}")
        if not 90.0 < self.fov_deg <= 240.0:
            raise ValueError(f"fov_deg must be in (90, 240], got {self.fov_deg}")
        if self.backend not in ("torch", "onnx"):
            raise ValueError(f"backend must be torch or onnx, got {self.backend!r}")


def run_pretrained_demo(
    out_dir: Path,
    config: PretrainedDemoConfig = PretrainedDemoConfig(),
    *,
    log: Callable[[str], Any] = print,
) -> dict[str, Any]:
    """Run the quick demo into ``out_dir``; returns the summary it also writes."""
    from egopose.evaluation.table import format_table, format_temporal_table, write_results
    from egopose.evaluation.video_score import score_video
    from egopose.runs.pretrained import PRETRAINED, pretrained_constants, pretrained_info
    from egopose.synthesis.primitives import PART_NAMES

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    info = pretrained_info(config.model)
    log(f"egopose demo: the shipped model {config.model!r} on a fisheye video it has not seen")
    log(f"  {info.get('description', '')}")
    t0 = time.perf_counter()
    bundle = out_dir / "video"
    cli_runner.run_egopose(
        ["render-video", "--out", str(bundle), "--seed", str(config.seed),
         "--sequence-index", str(config.sequence_index), "--max-frames", str(config.frames),
         "--image-size", str(config.image_size), "--fov-deg", f"{config.fov_deg:g}",
         "--time-offset-s", "1000"],
        log,
    )  # fmt: skip
    render_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    infer_dir = out_dir / "infer"
    cli_runner.run_egopose(
        ["infer", "--video", str(bundle / "video.mkv"), "--trajectory",
         str(bundle / "trajectory.txt"), "--metric", "--up-axis", "y",
         "--camera", str(bundle / "camera.json"), "--time-offset-s", "1000",
         *([] if config.model == PRETRAINED else ["--run", config.model]),
         "--backend", config.backend, "--out", str(infer_dir), "--no-progress"],
        log,
    )  # fmt: skip
    infer_s = time.perf_counter() - t0
    with np.load(infer_dir / "poses.npz") as p, np.load(bundle / "ground_truth.npz") as g:
        poses, truth = dict(p), dict(g)
    results = score_video(
        poses,
        truth,
        method="FullModel",
        part_names=PART_NAMES,
        constants=pretrained_constants(config.model),  # AllStand, AllSit
        info={
            "roots": [str(bundle)],
            "video": str(bundle / "video.mkv"),
            "lens": {"image_size": config.image_size, "fov_deg": config.fov_deg},
            "model": config.model,
            "seed": config.seed,
            "sequence_index": config.sequence_index,
        },
    )
    write_results(out_dir, results)
    log(
        f"{results['n_frames']} of {results['dataset']['ticks']} ticks scored against the "
        "truth (keypoints in cm, body-local; head angles in degrees; mean (std)):"
    )
    log(format_table(results))
    log(format_temporal_table(results))
    full, stand = (results["methods"][m]["keypoints_cm"]["mean"] for m in ("FullModel", "AllStand"))
    summary = {
        "egopose": __version__,
        "config": asdict(config),
        "seconds": {"render_video": round(render_s, 1), "infer": round(infer_s, 1)},
        "results": {
            name: {k: m[k]["mean"] for k in ("keypoints_cm", "head_f_deg", "head_u_deg")}
            for name, m in results["methods"].items()
        },
        "fullmodel_over_allstand": round(full / stand, 3),
        "outputs": [
            "results.json",
            "results.md",
            "infer/overlay.mp4",
            "infer/trajectory.png",
            "infer/poses.jsonl",
            "infer/poses.npz",
            "video/video.mkv",
        ],
    }
    write_json_atomic(out_dir / "summary.json", summary)
    log(f"FullModel / AllStand = {full / stand:.2f}; wrote {out_dir}:")
    for name in summary["outputs"]:
        log(f"  {out_dir / name}")
    return summary
