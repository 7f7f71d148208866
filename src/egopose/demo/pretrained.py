"""The quick demo: the shipped model on a fisheye video it has never seen (``egopose demo``).

End to end, as a user with a device would run it: ``egopose render-video`` makes a fisheye video
of a procedural wearer (a seed no training set uses) through a lens that is not the training
camera (384 px, 200°), with its camera JSON, its TUM trajectory on a device clock and its ground
truth; ``egopose infer --run pretrained`` remaps every frame into the training camera and
estimates the poses with the model shipped in the package (smoothing on, as by default); then
the poses are scored against the truth next to the AllStand and AllSit poses of the model's own
training data (:func:`egopose.evaluation.video_score.score_video`), in ``egopose eval``'s
``results.json`` schema, with the paper's table and the temporal table printed. When the model
ships its branch ablations (``pretrained:motion_only``, ``pretrained:shape_only``;
:mod:`egopose.runs.bundle`), each runs through ``egopose infer`` on the same video too (no
overlay) and is scored on the same ticks, so the table shows what the wearer's body in view adds
to the head's motion (MotionOnly) and the other way round (ShapeOnly).

Written to ``out_dir``: ``video/`` (the bundle), ``infer/`` (``overlay.mp4``,
``trajectory.png``, ``poses.jsonl``, ``poses.npz``, ``preview/``, ``summary.json``),
``results.json`` + ``results.md`` and ``summary.json``, and ``ablations/<variant>/`` (the
ablations' ``poses.npz``, ``summary.json``). Takes about a minute on a 2-core CPU;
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
        ablations: also run and score the branch ablations the model ships (module docstring).
    """

    model: str = "pretrained"
    seed: int = 2026
    sequence_index: int = 0
    frames: int = 450
    image_size: int = 384
    fov_deg: float = 200.0
    backend: str = "torch"
    ablations: bool = True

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
    from egopose.evaluation.run_predictor import method_name
    from egopose.evaluation.table import format_table, format_temporal_table, write_results
    from egopose.evaluation.video_score import score_video
    from egopose.runs.folder import read_run_config
    from egopose.runs.pretrained import (
        PRETRAINED,
        pretrained_ablations,
        pretrained_constants,
        pretrained_info,
        pretrained_root,
    )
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
    infer = ["infer", "--video", str(bundle / "video.mkv"), "--trajectory",
             str(bundle / "trajectory.txt"), "--metric", "--up-axis", "y",
             "--camera", str(bundle / "camera.json"), "--time-offset-s", "1000",
             "--backend", config.backend, "--no-progress"]  # fmt: skip
    model_run = [] if config.model == PRETRAINED else ["--run", config.model]
    cli_runner.run_egopose([*infer, *model_run, "--out", str(infer_dir)], log)
    infer_s = time.perf_counter() - t0
    runs = {"FullModel": infer_dir}
    t0 = time.perf_counter()
    for variant in pretrained_ablations(config.model) if config.ablations else ():
        # (infer verifies every file of the model; its config only names the column here)
        folder = pretrained_root() / str(info["folder"]) / str(info["ablations"][variant])
        name = method_name(read_run_config(folder))
        runs[name] = out_dir / "ablations" / variant
        run = ["--run", f"{config.model}:{variant}", "--no-overlay"]
        cli_runner.run_egopose([*infer, *run, "--out", str(runs[name])], log)
    ablations_s = time.perf_counter() - t0
    poses = {}
    for name, folder in runs.items():
        with np.load(folder / "poses.npz") as p:
            poses[name] = dict(p)
    with np.load(bundle / "ground_truth.npz") as g:
        truth = dict(g)
    results = score_video(
        poses,
        truth,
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
    kp = {name: m["keypoints_cm"]["mean"] for name, m in results["methods"].items()}
    full, stand = kp["FullModel"], kp["AllStand"]
    # What the full model gains over each ablation (cm; positive: the full model is better).
    gains = {name: round(kp[name] - full, 3) for name in runs if name != "FullModel"}
    summary = {
        "egopose": __version__,
        "config": asdict(config),
        "seconds": {
            "render_video": round(render_s, 1),
            "infer": round(infer_s, 1),
            "ablations": round(ablations_s, 1),
        },
        "results": {
            name: {k: m[k]["mean"] for k in ("keypoints_cm", "head_f_deg", "head_u_deg")}
            for name, m in results["methods"].items()
        },
        "fullmodel_over_allstand": round(full / stand, 3),
        "fullmodel_gain_cm": gains,
        "outputs": [
            "results.json",
            "results.md",
            "infer/overlay.mp4",
            "infer/trajectory.png",
            "infer/poses.jsonl",
            "infer/poses.npz",
            "video/video.mkv",
            *(f"ablations/{runs[m].name}/poses.npz" for m in gains),
        ],
    }
    write_json_atomic(out_dir / "summary.json", summary)
    ahead = "".join(f"; FullModel {g:.2f} cm ahead of {name}" for name, g in gains.items())
    log(f"FullModel / AllStand = {full / stand:.2f}{ahead}; wrote {out_dir}:")
    for name in summary["outputs"]:
        log(f"  {out_dir / name}")
    return summary
