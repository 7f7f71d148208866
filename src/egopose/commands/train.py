"""``egopose train shape|stage1|stage2``: train one stage of the pipeline (docs/training.md).

The paper's order: the shape net on the composites; stage 1 on the motion history windows and
the mask the trained shape net predicts (``--shape-run``; ``--gt-mask`` uses the rendered mask);
stage 2 on a trained stage 1 (``--stage1-run``). Rerunning the same command continues from the
run folder's last checkpoint. Under ``torchrun`` the same command trains with DDP.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Literal

import typer

from egopose.commands.errors import BadArgument, BadData, config_arguments
from egopose.commands.options import Data, Device, Sources, SplitMethod, TrainOnly, dataset_view
from egopose.commands.outputs import check_output_dir, write_failures

if TYPE_CHECKING:
    from egopose.runs import TrainConfig
    from egopose.training.loop import TrainTask

__all__ = ["register", "train_command"]


def register(app: typer.Typer) -> None:
    app.command("train")(train_command)


def train_command(
    stage: Annotated[
        str,
        typer.Argument(
            help="shape, stage1, stage2, or a baseline: xr_egopose, pd_egopose, head_only."
        ),
    ],
    data: Data,
    out: Path = typer.Option(..., "--out", help="Run folder (created; a rerun resumes)."),
    preset: Literal["cpu", "paper"] = typer.Option("cpu", "--preset", help="Model and schedule."),
    max_steps: int | None = typer.Option(None, "--max-steps", help="Optimiser steps."),
    batch_size: int | None = typer.Option(None, "--batch-size", help="Global batch size."),
    lr: float | None = typer.Option(None, "--lr", help="Peak learning rate (AdamW)."),
    seed: int | None = typer.Option(None, "--seed", help="Seed of init, data order, augmentation."),
    val_every: int | None = typer.Option(None, "--val-every", help="Validate every N steps."),
    checkpoint_every: int | None = typer.Option(
        None, "--checkpoint-every", help="Also checkpoint every N steps between validations."
    ),
    val_max_frames: int | None = typer.Option(
        None, "--val-max-frames", help="Validate on at most N held-out frames (evenly spaced)."
    ),
    val_subjects: list[str] | None = typer.Option(
        None, "--val-subjects", help="Train-split subjects to hold out for validation (repeatable)."
    ),
    split_method: SplitMethod = None,
    train_only: TrainOnly = None,
    sources: Sources = None,
    shape_run: Path | None = typer.Option(
        None, "--shape-run", help="Trained shape run whose predicted masks stage 1 uses."
    ),
    stage1_run: Path | None = typer.Option(None, "--stage1-run", help="Stage-1 run (stage 2)."),
    gt_mask: bool = typer.Option(False, "--gt-mask", help="Use the rendered mask, not the net's."),
    variant: str = typer.Option("full", "--variant", help="Model variant (stage 1)."),
    attitude: Literal["off", "head", "window"] = typer.Option(
        "off",
        "--attitude",
        help="Stage 1: the head's attitude against gravity as an input (beyond the paper): "
        "'head' to the f/u heads, 'window' to the motion net; 'off' as in the paper.",
    ),
    attitude_snap: bool = typer.Option(
        False,
        "--attitude-snap",
        help="Stage 1 with --attitude: snap f and u to the head pose nearest to them whose "
        "pitch and roll are the attitude's, so only the yaw is learnt (beyond the paper).",
    ),
    coord_maps: bool | None = typer.Option(
        None,
        "--coord-maps/--no-coord-maps",
        help="Shape net with/without the coordinate maps (default: the preset's; the paper "
        "preset has them, the cpu preset not, docs/training.md).",
        show_default=False,
    ),
    mirror: bool = typer.Option(True, "--mirror/--no-mirror", help="Left/right mirroring."),
    shape_augment: str | None = typer.Option(
        None,
        "--shape-augment",
        help="Shape net: fresh-composite steps, comma-separated from background, negatives, "
        "recolour, prints, sensor; 'none' for the stored composites (default: the preset's, all).",
    ),
    shape_negative_prob: float | None = typer.Option(
        None,
        "--shape-negative-prob",
        help="Shape net: the probability of an empty training view, a background with no body "
        "(the negatives step; default: the preset's, 0.08).",
        show_default=False,
    ),
    precision: Literal["fp32", "bf16"] | None = typer.Option(
        None,
        "--precision",
        help="Shape net: the number format of its training passes, fp32 or bf16 (autocast; "
        "1.25x the steps per second on a CPU with native bf16; default: the preset's, bf16 on "
        "such a CPU).",
    ),
    kp1_noise_cm: float = typer.Option(
        0.0, "--kp1-noise-cm", help="Stage 2: jitter stage-1 keypoints by N(0, s) cm in training."
    ),
    fold: str | None = typer.Option(
        None,
        "--fold",
        help="Stage 1: leave fold K of N of the training sequences out (K/N, e.g. 2/3), for a "
        "stage 2 trained out of fold.",
    ),
    fold_runs: list[Path] | None = typer.Option(
        None,
        "--fold-run",
        help="Stage 2: a stage-1 run of one fold (repeatable, folds 1/N..N/N): train on "
        "out-of-fold stage-1 outputs, without the motion feature.",
    ),
    stage2_design: Literal["paper", "crops"] = typer.Option(
        "paper",
        "--stage2-design",
        help="Stage 2: 'paper' (one feature of the whole pose volume) or 'crops' (beyond the "
        "paper: each keypoint corrected from the volume around it).",
    ),
    clip_frames: int = typer.Option(16, "--clip-frames", help="Clip length for stage1_rnn."),
    device: Device | None = typer.Option(None, "--device", help="Torch device (default: auto)."),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="Show a progress bar."),
) -> None:
    """Train the shape net, stage 1 or stage 2 on a synthetic dataset's train split."""
    check_output_dir(out)
    import torch

    from egopose.baselines.tasks import BASELINE_STAGES, SPECS, BaselineTask, baseline_train_config
    from egopose.models import ModelConfig
    from egopose.runs import STAGES, CheckpointError, TrainConfig, read_run_config
    from egopose.training.data import open_training_data
    from egopose.training.folds import parse_fold
    from egopose.training.loop import device_type, init_distributed, train
    from egopose.training.shape_augment import ShapeAugment
    from egopose.training.shape_task import ShapeTask, labels_size_for
    from egopose.training.stage1_task import Stage1Task
    from egopose.training.stage2_task import Stage2Task

    if stage not in STAGES + BASELINE_STAGES:
        raise BadArgument(f"STAGE {stage!r}: want one of {', '.join(STAGES + BASELINE_STAGES)}")
    for root in data:
        if not root.is_dir():
            raise BadArgument(f"--data {root}: not a folder")
    if stage == "stage2" and stage1_run is None:
        raise BadArgument("stage 2 needs --stage1-run RUN")
    if fold is not None and stage != "stage1":
        raise BadArgument("--fold is for stage 1 (the fold runs of an out-of-fold stage 2)")
    if fold_runs and stage != "stage2":
        raise BadArgument("--fold-run is for stage 2")
    if stage2_design != "paper" and stage != "stage2":
        raise BadArgument("--stage2-design is for stage 2")
    if shape_negative_prob is not None and stage != "shape":
        raise BadArgument("--shape-negative-prob is for the shape net")
    if precision is not None and stage != "shape":
        raise BadArgument("--precision is for the shape net (the other stages train in fp32)")
    if coord_maps is not None and stage != "shape":
        raise BadArgument(
            "--coord-maps/--no-coord-maps is for the shape net (stage 1 takes its shape run's)"
        )
    try:
        fold_of = None if fold is None else parse_fold(fold)
    except ValueError as exc:
        raise BadArgument(f"--fold: {exc}") from None
    if stage == "stage1" and variant == "stage1_rnn" and clip_frames < 1:
        raise BadArgument(f"--clip-frames must be >= 1, got {clip_frames}")
    make_cfg: Callable[..., TrainConfig] = (
        baseline_train_config if stage in BASELINE_STAGES else TrainConfig.preset
    )
    with config_arguments():
        cfg = make_cfg(
            stage,
            preset,
            device=device_type(device),
            max_steps=max_steps,
            batch_size=batch_size,
            lr=lr,
            seed=seed,
            val_every=val_every,
            val_max_frames=val_max_frames,
            checkpoint_every=checkpoint_every,
            mirror=mirror,
            precision=precision,
            shape_negative_prob=shape_negative_prob,
            **({"shape_augment": _augment_names(shape_augment)} if stage == "shape" else {}),
        )
    if shape_negative_prob is not None and "negatives" not in cfg.shape_augment:
        raise BadArgument("--shape-negative-prob needs the negatives step (--shape-augment)")
    try:
        ctx = init_distributed(device)
        torch.manual_seed(cfg.seed)  # the initial weights
        subjects = list(val_subjects) if val_subjects else None
        view = dataset_view(split_method, train_only, sources)
        task: TrainTask
        if stage == "shape":
            coords = {} if coord_maps is None else {"use_coord_maps": coord_maps}
            model_cfg = ModelConfig.preset(preset, **coords)
            augment = ShapeAugment(enabled=cfg.shape_augment, negative_prob=cfg.shape_negative_prob)
            needs_labels = augment.on("recolour") or augment.on("prints")
            tdata = open_training_data(
                data,
                fields=("mask", "rgb", "labels") if needs_labels else ("mask", "rgb"),
                window=None,
                val_subjects=subjects,
                seed=cfg.seed,
                labels_size=labels_size_for(model_cfg),
                **view,
            )
            task = ShapeTask(
                model_cfg,
                tdata,
                val_max_frames=cfg.val_max_frames,
                augment=augment,
                seed=cfg.seed,
                precision=cfg.precision,
            )
        elif stage in BASELINE_STAGES:
            tdata = open_training_data(
                data,
                fields=(),
                window=None,
                val_subjects=subjects,
                seed=cfg.seed,
                full_rate_only=SPECS[stage].full_rate,
                **view,
            )
            model_cfg = SPECS[stage].config()
            task = BaselineTask(stage, model_cfg, tdata, val_max_frames=cfg.val_max_frames)
        elif stage == "stage1":
            # The config describes the shape net it reads: its coordinate maps are the shape
            # run's, not the preset's (the preset's default changed, docs/training.md).
            shape_net = {}
            if shape_run is not None:
                shape_cfg = read_run_config(shape_run, stage="shape").model_config
                shape_net = {"use_coord_maps": shape_cfg.use_coord_maps}
            model_cfg = ModelConfig.preset(
                preset, variant=variant, attitude=attitude, attitude_snap=attitude_snap, **shape_net
            )
            fields = ("mask",) if gt_mask else ("rgb",) if shape_run is not None else ()
            tdata = open_training_data(
                data,
                fields=fields,
                window=model_cfg.mhi_window,
                val_subjects=subjects,
                seed=cfg.seed,
                full_rate_only=variant == "stage1_rnn",  # clips of consecutive frames
                attitude=model_cfg.has_attitude,
                fold=fold_of,
                **view,
            )
            task = Stage1Task(
                model_cfg,
                tdata,
                gt_mask=gt_mask,
                shape_run=shape_run,
                val_max_frames=cfg.val_max_frames,
                clip_frames=clip_frames,
                progress=progress and ctx.is_main,
            )
        else:
            assert stage1_run is not None
            s1 = read_run_config(stage1_run, stage="stage1")
            window = s1.model_config.mhi_window
            fields = ("mask",) if gt_mask else ("rgb",)
            tdata = open_training_data(
                data,
                fields=fields,
                window=window,
                val_subjects=subjects,
                seed=cfg.seed,
                attitude=s1.model_config.has_attitude,
                **view,
            )
            task = Stage2Task(
                tdata,
                stage1_run=stage1_run,
                gt_mask=gt_mask,
                val_max_frames=cfg.val_max_frames,
                progress=progress and ctx.is_main,
                kp1_noise_m=kp1_noise_cm / 100.0,
                fold_runs=list(fold_runs or ()),
                design=stage2_design,
            )
        with write_failures("the last complete checkpoint is intact; free space and rerun"):
            result = train(task, cfg, out, ctx=ctx, progress=progress)
    except (CheckpointError, ValueError) as exc:
        raise BadData(str(exc)) from exc
    if ctx.is_main:
        val = ", ".join(f"{k} {v:.4g}" for k, v in result.val.items())
        resumed = f" (resumed at step {result.resumed_from})" if result.resumed_from else ""
        pace = (
            f"{result.step_time_s * 1000:.0f} ms/step median"
            if result.step != result.resumed_from
            else "already trained, nothing left to do"
        )
        typer.echo(
            f"{stage}: {result.step} steps{resumed} in {result.seconds:.1f} s "
            f"({pace}); train loss "
            f"{result.train_loss:.4g}; held-out subjects {', '.join(tdata.info.val_subjects)}: "
            f"{val}; run {out}"
        )
    if ctx.distributed:
        import torch.distributed as dist

        dist.destroy_process_group()


def _augment_names(value: str | None) -> tuple[str, ...] | None:
    """``--shape-augment``: ``None`` keeps the preset's steps, ``none`` turns them all off."""
    from egopose.runs.train_config import SHAPE_AUGMENTS

    if value is None:
        return None
    names = tuple(n.strip() for n in value.split(",") if n.strip())
    if names == ("none",):
        return ()
    bad = [n for n in names if n not in SHAPE_AUGMENTS]
    if bad:
        raise BadArgument(
            f"--shape-augment {','.join(bad)}: want 'none' or names of {', '.join(SHAPE_AUGMENTS)}"
        )
    return names
