"""Run folders: the typed RunConfig reads and writes the on-disk schema unchanged (folders of the
old code load, key for key), and a retrained upstream run is refused everywhere it is opened,
training included."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from safetensors.torch import load_file, save_file

from egopose.runs import (
    CheckpointError,
    RunConfig,
    load_networks,
    read_run_config,
    sha256_file,
)
from egopose.runtime.backends import load_run_networks
from egopose.training.data import open_training_data
from egopose.training.stage2_task import Stage2Task

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.mark.parametrize("stage", ["shape", "stage1", "stage2"])
def test_config_round_trips_the_schema(runs: dict, stage: str) -> None:
    raw = json.loads((runs[stage] / "config.json").read_text())
    config = read_run_config(runs[stage], stage=stage)
    assert config.stage == stage and config.train is not None and config.step == 2
    assert json.loads(json.dumps(config.to_dict())) == raw
    assert list(config.to_dict()) == list(raw)  # the same key order
    assert RunConfig.from_dict(raw) == config


def test_old_folder_without_newer_fields_loads(runs: dict, tmp_path: Path) -> None:
    raw = json.loads((runs["stage1"] / "config.json").read_text())
    for key in ("split", "train_sequences"):
        del raw["dataset"][key]
    config = RunConfig.from_dict(raw)
    assert config.dataset.split is None and config.dataset.train_sequences == ()
    with pytest.raises(CheckpointError, match="format"):
        RunConfig.from_dict({**raw, "format": "other"})
    with pytest.raises(CheckpointError, match="a 'stage1' run, want a 'shape' run"):
        read_run_config(runs["stage1"], stage="shape")


def _retrain(run: Path) -> None:
    """Change a run's weights (and its own config's checksum), as a retraining would."""
    weights = {k: v + 0.01 if v.is_floating_point() else v
               for k, v in load_file(run / "model.safetensors").items()}  # fmt: skip
    save_file(weights, run / "model.safetensors", metadata={"format": "egopose-run"})
    config = json.loads((run / "config.json").read_text())
    config["weights_sha256"] = sha256_file(run / "model.safetensors")
    (run / "config.json").write_text(json.dumps(config))


def test_retrained_shape_run_is_refused_by_training_eval_and_streaming(
    runs: dict, tiny_dataset: Path, tmp_path: Path
) -> None:
    shape = tmp_path / "shape"
    shutil.copytree(runs["shape"], shape)
    s1 = tmp_path / "s1"
    shutil.copytree(runs["stage1"], s1)
    config = json.loads((s1 / "config.json").read_text())
    config["upstream"]["shape_run"]["path"] = str(shape.resolve())
    (s1 / "config.json").write_text(json.dumps(config))
    load_networks(s1)  # intact: loads
    _retrain(shape)
    data = open_training_data([tiny_dataset], fields=("rgb",), window=30, val_subjects=None,
                              seed=0)  # fmt: skip
    with pytest.raises(CheckpointError, match="sha256 differs"):
        Stage2Task(data, stage1_run=s1, gt_mask=False, val_max_frames=4)
    with pytest.raises(CheckpointError, match="sha256 differs"):
        load_networks(s1)
    with pytest.raises(CheckpointError, match="sha256 differs"):
        load_run_networks(s1)
    # Stage 2 on rendered masks does not need the shape net: the stage-1 run alone is checked.
    Stage2Task(data, stage1_run=s1, gt_mask=True, val_max_frames=4, precompute_masks=False)
