"""Training (paper 3.4): configs and schedule, the bounded loop, safe checkpoints, the data
pipeline with left/right mirroring, and the three stages. Guide: docs/training.md."""

from egopose.training.checkpoint import (
    CheckpointError,
    latest_checkpoint,
    load_checkpoint,
    load_run,
    load_state_dict_into,
    read_run_config,
    save_checkpoint,
)
from egopose.training.config import PRESETS, STAGES, TrainConfig, learning_rate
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
