"""The train-everything demo on the project's own procedural motion (``egopose demo --train``).

End to end: procedural motion → BVH on disk (with a MANIFEST.tsv naming each file's subject) →
read back through the BVH reader and the rig mapping → height normalisation → the virtual head
camera → the motion history image → the synthetic data engine (the wearer's body rendered in the
fisheye view, shaded and composited on backgrounds, written as a dataset) → ``egopose train``
shape net, stage 1, stage 2, the MotionOnly and ShapeOnly ablations and the baselines that
need training (xr-egopose, pd-egopose, HeadOnly) at a small step count of the ``cpu`` preset →
``egopose eval`` of all of them and AllStand / AllSit on the dataset's test split → the table,
``results.json`` and the pictures a person would look at, plus a ``summary.json``. The motion, the
figures and the dataset are made in this process, by the same library calls ``egopose motion``,
``egopose show`` and ``egopose synth`` make; training and evaluation run as the ``egopose train``
and ``egopose eval`` commands a user would type, in subprocesses, and those commands are printed.

With the defaults it takes about 13 minutes on a 2-core CPU (13:36 measured); ``DemoConfig(train=
False)`` stops after the dataset. :class:`DemoConfig` validates every value once; the command is
:mod:`egopose.demo.command`.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

import egopose.demo.cli_runner as cli_runner
from egopose import __version__
from egopose.atomic import write_json_atomic
from egopose.camera import FisheyeCamera, head_camera
from egopose.features import motion_history_image
from egopose.geometry import invert_transform, transform_points
from egopose.motion import foot_slide, generate_sequence
from egopose.motion.bvh_loading import load_body_poses
from egopose.motion.folder import write_motion_folder
from egopose.skeleton import KEYPOINTS

__all__ = ["DemoConfig", "run_demo"]

_LOWERED = ("sit", "squat", "kneel_one", "kneel_both", "pick_up")


@dataclass(frozen=True)
class DemoConfig:
    """What the demo generates. The defaults take about 13 minutes on a 2-core CPU."""

    sequences: int = 8
    duration_s: float = 30.0
    fps: float = 30.0
    seed: int = 0
    image_size: int = 256
    fov_deg: float = 180.0
    shape_steps: int = 400
    stage1_steps: int = 800
    stage2_steps: int = 300
    baseline_steps: int = 300
    baseline_batch_size: int = 32
    workers: int = 2
    train: bool = True

    def __post_init__(self) -> None:
        if self.sequences < 1:
            raise ValueError(f"sequences must be >= 1, got {self.sequences}")
        if not self.duration_s >= 2.0:
            raise ValueError(f"duration_s must be >= 2, got {self.duration_s}")
        if not self.fps > 0:
            raise ValueError(f"fps must be positive, got {self.fps}")
        if self.train and self.sequences < 4:
            raise ValueError(
                f"sequences must be >= 4 to train (train, held-out and test subjects), "
                f"got {self.sequences}"
            )
        for name in ("shape_steps", "stage1_steps", "stage2_steps", "baseline_steps",
                     "baseline_batch_size", "workers"):  # fmt: skip
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")


def _first_window(labels: list[str], fps: float, window_s: float) -> int:
    """Start frame of a window that opens just before the first lowered action (sit, squat...)."""
    for i, label in enumerate(labels):
        if label in _LOWERED:
            return max(0, i - int(0.5 * fps))
    return 0


def run_demo(
    out_dir: Path, config: DemoConfig = DemoConfig(), *, log: Callable[[str], Any] = print
) -> dict[str, Any]:
    """Run the demo into ``out_dir``; returns the summary it also writes as ``summary.json``."""
    from egopose.viz import mhi_window_figure, save_figure
    from egopose.viz.self_view import self_view_figure

    out_dir = Path(out_dir)
    (out_dir / "motion").mkdir(parents=True, exist_ok=True)
    camera = FisheyeCamera.from_fov(config.image_size, config.image_size, config.fov_deg)
    summary: dict[str, Any] = {"egopose": __version__, "config": config.__dict__, "sequences": []}
    log(f"egopose demo: {config.sequences} procedural sequences of {config.duration_s:g} s")
    log("(motion -> BVH -> rig -> head camera -> MHI -> synthetic dataset -> train -> eval)")
    first: tuple[Any, ...] | None = None
    seeds = [config.seed + k for k in range(config.sequences)]
    motions = [generate_sequence(seed, config.duration_s, config.fps) for seed in seeds]
    paths = write_motion_folder(
        motions,
        out_dir / "motion",
        [f"procedural_{seed:04d}.bvh" for seed in seeds],
        [f"procedural:{seed}" for seed in seeds],
    )
    for seed, motion, path in zip(seeds, motions, paths, strict=True):
        # Read back through the same path a user's BVH takes.
        body = load_body_poses(path, target_fps=config.fps)
        traj = head_camera(body)
        columns = motion_history_image(traj.Ts_world_cam, body.height_m, traj.standing_cam_height_m)
        p_cam = transform_points(
            invert_transform(traj.Ts_world_cam)[:, None], body.keypoints_world_m
        )
        uv, valid = camera.project(p_cam)
        labels = list(motion.meta["actions"])[: body.num_frames]
        g = traj.cam_height_m / traj.standing_cam_height_m
        per_action = {}
        for action in sorted(set(labels)):
            sel = np.array([lab == action for lab in labels])
            per_action[action] = {
                "frames": int(sel.sum()),
                "g_mean": round(float(g[sel].mean()), 3),
                "any_keypoint_in_view": round(float(valid[sel].any(axis=1).mean()), 3),
            }
        slide = foot_slide(motion)
        entry = {
            "seed": seed,
            "file": str(path.relative_to(out_dir)),
            "frames": body.num_frames,
            "subject_height_m": round(float(body.meta.get("original_height_m", np.nan)), 3),
            "rig": body.meta.get("rig"),
            "stance_foot_slide_mean_mps": round(float(slide["mean_mps"]), 5),
            "keypoint_in_view_fraction": {
                name: round(float(valid[:, i].mean()), 3) for i, name in enumerate(KEYPOINTS)
            },
            "actions": per_action,
            "mhi_abs_max": round(float(np.abs(columns).max()), 3),
        }
        summary["sequences"].append(entry)
        log(
            f"  seed {seed}: {body.num_frames} frames, height {entry['subject_height_m']} m "
            f"-> 1.70 m, actions: {', '.join(per_action)}"
        )
        if first is None:
            first = (body, traj, columns, uv, valid, labels, path.name)

    assert first is not None
    body, traj, columns, uv, valid, labels, name = first
    start = _first_window(labels, body.fps, 4.0)
    stop = min(body.num_frames, start + int(4.0 * body.fps))
    fig = mhi_window_figure(
        body,
        traj,
        columns,
        start,
        stop,
        title=f"Motion history image: {name}, {start / body.fps:.1f}-{stop / body.fps:.1f} s",
    )
    save_figure(fig, out_dir / "mhi.png")

    # Eight frames with the most keypoints in view, at least a second apart, in time order.
    order = np.argsort(-valid.sum(axis=1), kind="stable")
    picked: list[int] = []
    for i in order:
        if all(abs(int(i) - j) >= body.fps for j in picked):
            picked.append(int(i))
        if len(picked) == 8:
            break
    picked.sort()
    fig = self_view_figure(
        camera,
        [uv[i] for i in picked],
        [valid[i] for i in picked],
        [f"t={i / body.fps:.1f}s {labels[i]}" for i in picked],
        title=f"The wearer's keypoints in the {config.fov_deg:g} deg head camera ({name})",
    )
    save_figure(fig, out_dir / "self_view.png")
    summary["dataset"] = _synthesise(out_dir, config, log)
    summary["figures"] = ["mhi.png", "self_view.png", "sample.png", "dataset/stats.png"]
    if config.train:
        results = _train_and_evaluate(out_dir, config, log)
        summary["results"] = {
            name: {k: m[k]["mean"] for k in ("keypoints_cm", "head_f_deg", "head_u_deg")}
            for name, m in results["methods"].items()
        }
        summary["figures"] += [f"eval/{p.name}" for p in sorted((out_dir / "eval").glob("*.png"))]
    write_json_atomic(out_dir / "summary.json", summary)
    log(f"wrote {out_dir}: summary.json, results.json, motion/, dataset/, runs/, eval/; figures:")
    for name in summary["figures"]:
        log(f"  {out_dir / name}")
    return summary


def _train_and_evaluate(
    out_dir: Path, config: DemoConfig, log: Callable[[str], Any]
) -> dict[str, Any]:
    """Train shape net → stage 1 → stage 2 on the demo dataset, then evaluate on its test split.

    A rerun resumes finished runs (``egopose train`` resumes a run folder), so an interrupted
    demo continues where it stopped.
    """
    data, runs = str(out_dir / "dataset"), out_dir / "runs"
    common = ["--data", data, "--preset", "cpu"]
    cli_runner.run_egopose(
        ["train", "shape", *common, "--out", str(runs / "shape"),
         "--max-steps", str(config.shape_steps)],
        log,
    )  # fmt: skip
    cli_runner.run_egopose(
        ["train", "stage1", *common, "--out", str(runs / "stage1"),
         "--shape-run", str(runs / "shape"), "--max-steps", str(config.stage1_steps)],
        log,
    )  # fmt: skip
    cli_runner.run_egopose(
        ["train", "stage2", *common, "--out", str(runs / "stage2"),
         "--stage1-run", str(runs / "stage1"), "--max-steps", str(config.stage2_steps)],
        log,
    )  # fmt: skip
    # Two ablations (what each input alone does) and the baselines that need training.
    for variant in ("motion_only", "shape_only"):
        cli_runner.run_egopose(
            ["train", "stage1", *common, "--out", str(runs / variant), "--variant", variant,
             "--shape-run", str(runs / "shape"), "--max-steps", str(config.stage1_steps)],
            log,
        )  # fmt: skip
    for baseline in ("xr_egopose", "pd_egopose", "head_only"):
        cli_runner.run_egopose(
            ["train", baseline, *common, "--out", str(runs / baseline),
             "--max-steps", str(config.baseline_steps),
             "--batch-size", str(config.baseline_batch_size)],
            log,
        )  # fmt: skip
    named = {
        "FullModel": "stage2", "Stage1": "stage1", "MotionOnly": "motion_only",
        "ShapeOnly": "shape_only", "xr-egopose": "xr_egopose", "pd-egopose": "pd_egopose",
        "HeadOnly": "head_only",
    }  # fmt: skip
    cli_runner.run_egopose(
        ["eval", "--data", data, "--out", str(out_dir / "eval"), "--runs",
         *[f"{name}={runs / folder}" for name, folder in named.items()]],
        log,
    )  # fmt: skip
    results = json.loads((out_dir / "eval" / "results.json").read_text(encoding="utf-8"))
    write_json_atomic(out_dir / "results.json", results)
    return results


def _synthesise(out_dir: Path, config: DemoConfig, log: Callable[[str], Any]) -> dict[str, Any]:
    """Render the demo's motion into a synthetic dataset and draw one sample and the statistics."""
    from egopose.data import SyntheticDataset, dataset_statistics
    from egopose.synthesis.config import SynthConfig
    from egopose.synthesis.dataset import build_dataset
    from egopose.viz import save_figure
    from egopose.viz.sample import (
        G_SEATED_MAX,
        G_STANDING_MIN,
        dataset_sample_figure,
        stats_figure,
    )

    report = build_dataset(
        [f"bvh:{out_dir / 'motion'}"],
        out_dir / "dataset",
        SynthConfig(fps=config.fps, image_size=config.image_size, fov_deg=config.fov_deg),
        split="paper",
        workers=config.workers,
    )
    log(
        f"synthesised {report.frames} frames of {report.sequences} sequences in "
        f"{report.seconds:.1f} s ({report.frames / max(report.seconds, 1e-9):.0f} frames/s; "
        f"{report.reused} reused)"
    )
    ds = SyntheticDataset(out_dir / "dataset", "all", fields=("mask", "labels", "rgb"), window=30)
    stats = dataset_statistics(ds, g_standing_min=G_STANDING_MIN, g_lowered_max=G_SEATED_MAX)
    write_json_atomic(out_dir / "dataset" / "stats.json", stats)
    save_figure(stats_figure(stats), out_dir / "dataset" / "stats.png")
    # The frame with the most visible keypoints: the picture shows the most of the wearer.
    index = int(np.argmax(ds.array("visible").sum(axis=1)))
    save_figure(dataset_sample_figure(ds, index), out_dir / "sample.png")
    return {
        "frames": report.frames,
        "sequences": report.sequences,
        "seconds": round(report.seconds, 2),
        "any_body_part_visible": stats.get("any_part_visible"),
        "sample_index": index,
    }
