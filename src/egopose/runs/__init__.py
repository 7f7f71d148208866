"""A trained run folder (docs/training.md, "Run folders"): the typed, frozen
:class:`RunConfig`, safetensors save/load/verify, upstream runs with their weights' hashes, the
networks of a run, and the one builder of network inputs (:mod:`egopose.runs.inputs`).

Training writes runs; evaluation, baselines and the runtime read them, only through this package.
"""

from egopose.runs.checkpoint import (
    checkpoint_dirs,
    latest_checkpoint,
    load_checkpoint,
    save_checkpoint,
)
from egopose.runs.config import (
    BASELINE_STAGES,
    CONFIG_NAME,
    MODEL_NAME,
    RUN_STAGES,
    DatasetIdentity,
    RunConfig,
    SplitIdentity,
    TrainOutcome,
    UpstreamRun,
)
from egopose.runs.folder import (
    check_resumable,
    load_run,
    read_run_config,
    upstream_ref,
    verify_upstream,
)
from egopose.runs.networks import (
    RunNetworks,
    RunShapeNet,
    load_networks,
    load_run_shape_net,
    load_shape_net,
    load_stage1,
)
from egopose.runs.tensors import CheckpointError, load_state_dict_into, read_tensors, sha256_file
from egopose.runs.train_config import PRESETS, STAGES, TrainConfig

__all__ = [
    "BASELINE_STAGES",
    "CONFIG_NAME",
    "MODEL_NAME",
    "PRESETS",
    "RUN_STAGES",
    "STAGES",
    "CheckpointError",
    "DatasetIdentity",
    "RunConfig",
    "RunNetworks",
    "RunShapeNet",
    "SplitIdentity",
    "TrainConfig",
    "TrainOutcome",
    "UpstreamRun",
    "check_resumable",
    "checkpoint_dirs",
    "latest_checkpoint",
    "load_checkpoint",
    "load_networks",
    "load_run",
    "load_run_shape_net",
    "load_shape_net",
    "load_stage1",
    "load_state_dict_into",
    "read_run_config",
    "read_tensors",
    "save_checkpoint",
    "sha256_file",
    "upstream_ref",
    "verify_upstream",
]
