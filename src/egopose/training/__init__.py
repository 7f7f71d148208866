"""Training (paper 3.4): the bounded loop and its schedule, the data pipeline with left/right
mirroring, and the per-stage tasks (shape net, stage 1, stage 2). Run folders, their configs and
checkpoints are :mod:`egopose.runs`'. Guide: docs/training.md."""

from egopose.runs import (
    PRESETS,
    STAGES,
    CheckpointError,
    TrainConfig,
    latest_checkpoint,
    load_checkpoint,
    load_run,
    load_state_dict_into,
    read_run_config,
    save_checkpoint,
)
from egopose.training.data import FrameBatch, FramePool, holdout_subjects, manifest_hash
from egopose.training.loop import (
    DistContext,
    TrainResult,
    TrainTask,
    init_distributed,
    plot_metrics,
    read_metrics,
    step_indices,
    step_mirror_flags,
    train,
)
from egopose.training.schedule import learning_rate

__all__ = [
    "PRESETS",
    "STAGES",
    "CheckpointError",
    "DistContext",
    "FrameBatch",
    "FramePool",
    "TrainConfig",
    "TrainResult",
    "TrainTask",
    "holdout_subjects",
    "init_distributed",
    "latest_checkpoint",
    "learning_rate",
    "load_checkpoint",
    "load_run",
    "load_state_dict_into",
    "manifest_hash",
    "plot_metrics",
    "read_metrics",
    "read_run_config",
    "save_checkpoint",
    "step_indices",
    "step_mirror_flags",
    "train",
]
