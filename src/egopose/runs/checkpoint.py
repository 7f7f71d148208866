"""Complete, resumable checkpoints of a run folder, and the run's root weights and config.

Layout (docs/training.md)::

    RUN/
      config.json                  # the RunConfig (egopose.runs.config): stage, model, ...
      model.safetensors            # the latest weights (what other stages and eval load)
      checkpoints/step-00001000/   # complete checkpoints, the last ``keep`` of them
        model.safetensors          # weights; metadata: step
        optimizer.safetensors      # AdamW moments per parameter index; metadata: step
        state.json                 # step, optimizer hyper-parameters, sha256 of both files
        config.json                # the root config this checkpoint publishes

Atomicity. A checkpoint is written into a temporary folder and renamed into place only when all
files are complete (``os.replace`` of a fresh folder name is atomic), so a process killed
mid-write leaves the previous checkpoint intact and the leftover temporary folder is ignored
(and removed by the next save). The root ``model.safetensors`` and ``config.json`` are then
replaced atomically one after the other from the checkpoint (:func:`publish_checkpoint`); the root
config records the sha256 of the weights it describes, so a reader notices a pair from different
steps, and a resumed run publishes its latest checkpoint again before it goes on, so a process
killed between the rename and the root's refresh leaves nothing stale once rerun.
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
import shutil
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch

from egopose.atomic import staged_dir, write_json_atomic
from egopose.runs.config import CONFIG_NAME, FORMAT_VERSION, MODEL_NAME, RunConfig
from egopose.runs.tensors import (
    FORMAT,
    CheckpointError,
    check_finite,
    load_state_dict_into,
    read_tensors,
    save_tensors_atomic,
    sha256_file,
)

__all__ = [
    "checkpoint_dirs",
    "latest_checkpoint",
    "load_checkpoint",
    "publish_checkpoint",
    "save_checkpoint",
]

OPTIMIZER_NAME = "optimizer.safetensors"
STATE_NAME = "state.json"
_STEP_DIR = re.compile(r"^step-(\d{8})$")


def _optimizer_tensors(optimizer: torch.optim.Optimizer) -> tuple[dict[str, torch.Tensor], dict]:
    sd = optimizer.state_dict()
    tensors: dict[str, torch.Tensor] = {}
    scalars: dict[str, dict[str, Any]] = {}
    for idx, state in sd["state"].items():
        for key, value in state.items():
            if isinstance(value, torch.Tensor):
                tensors[f"state.{idx}.{key}"] = value
            else:
                scalars.setdefault(str(idx), {})[key] = value
    groups = [
        {k: (list(v) if isinstance(v, tuple) else v) for k, v in g.items()}
        for g in sd["param_groups"]
    ]
    return tensors, {"param_groups": groups, "scalars": scalars}


def _restore_optimizer(
    optimizer: torch.optim.Optimizer, tensors: Mapping[str, torch.Tensor], meta: Mapping, path: Path
) -> None:
    current = optimizer.state_dict()
    groups = meta["param_groups"]
    if [len(g["params"]) for g in groups] != [len(g["params"]) for g in current["param_groups"]]:
        raise CheckpointError(
            f"{path}: optimizer parameter groups {[len(g['params']) for g in groups]} differ from "
            f"the model's {[len(g['params']) for g in current['param_groups']]}"
        )
    params = [p for g in optimizer.param_groups for p in g["params"]]
    state: dict[int, dict[str, Any]] = {}
    for name, value in tensors.items():
        _, index, key = name.split(".", 2)
        state.setdefault(int(index), {})[key] = value
    for index, extra in meta.get("scalars", {}).items():
        state.setdefault(int(index), {}).update(extra)
    for idx, st in state.items():
        if idx >= len(params):
            raise CheckpointError(f"{path}: optimizer state for parameter {idx} of {len(params)}")
        for key in ("exp_avg", "exp_avg_sq"):
            if key in st and tuple(st[key].shape) != tuple(params[idx].shape):
                raise CheckpointError(
                    f"{path}: optimizer {key} of parameter {idx} has shape "
                    f"{tuple(st[key].shape)}, the model's is {tuple(params[idx].shape)}"
                )
    restored_groups = [{k: (tuple(v) if k == "betas" else v) for k, v in g.items()} for g in groups]
    optimizer.load_state_dict({"state": state, "param_groups": restored_groups})


def checkpoint_dirs(run_dir: Path) -> list[tuple[int, Path]]:
    """Complete checkpoint folders of a run, ``(step, path)`` in increasing step order."""
    root = Path(run_dir) / "checkpoints"
    if not root.is_dir():
        return []
    found = []
    for p in root.iterdir():
        m = _STEP_DIR.match(p.name)
        if m and p.is_dir() and (p / STATE_NAME).is_file():
            found.append((int(m.group(1)), p))
    return sorted(found)


def latest_checkpoint(run_dir: Path) -> Path | None:
    """The newest complete checkpoint folder, or ``None``."""
    dirs = checkpoint_dirs(run_dir)
    return dirs[-1][1] if dirs else None


def save_checkpoint(
    run_dir: Path,
    step: int,
    model: torch.nn.Module,
    optimizer: torch.optim.Optimizer,
    run_config: RunConfig,
    *,
    keep: int = 2,
) -> Path:
    """Write a complete checkpoint of ``step`` and refresh the run's root weights and config.

    Args:
        run_dir: the run folder.
        step: optimiser steps done.
        model: the (unwrapped) module whose ``state_dict`` is saved.
        optimizer: its optimiser.
        run_config: the run's config (``config.json`` gets it with ``step`` and the weights'
            sha256 filled in).
        keep: complete checkpoints to keep (older ones are deleted).

    Returns:
        The checkpoint folder.
    """
    run_dir = Path(run_dir)
    root = run_dir / "checkpoints"
    root.mkdir(parents=True, exist_ok=True)
    for leftover in root.glob(".tmp-step-*"):
        shutil.rmtree(leftover, ignore_errors=True)
    final = root / f"step-{step:08d}"
    with staged_dir(final) as tmp:  # named .tmp-step-…: a leftover is removed above
        save_tensors_atomic(tmp / MODEL_NAME, model.state_dict(), step)
        opt_tensors, opt_meta = _optimizer_tensors(optimizer)
        save_tensors_atomic(tmp / OPTIMIZER_NAME, opt_tensors, step)
        sha256 = {
            MODEL_NAME: sha256_file(tmp / MODEL_NAME),
            OPTIMIZER_NAME: sha256_file(tmp / OPTIMIZER_NAME),
        }
        state = {
            "format": FORMAT,
            "format_version": FORMAT_VERSION,
            "step": step,
            "optimizer": opt_meta,
            "sha256": sha256,
        }
        config = dataclasses.replace(run_config, step=step, weights_sha256=sha256[MODEL_NAME])
        write_json_atomic(tmp / CONFIG_NAME, config.to_dict())
        write_json_atomic(tmp / STATE_NAME, state)
    publish_checkpoint(run_dir, final)
    for _, old in checkpoint_dirs(run_dir)[:-keep] if keep > 0 else []:
        shutil.rmtree(old, ignore_errors=True)
    return final


def publish_checkpoint(run_dir: Path, checkpoint_dir: Path) -> bool:
    """Make a complete checkpoint's weights and config the run's root ``model.safetensors`` and
    ``config.json`` (each replaced atomically, the weights first). Returns ``False`` and changes
    nothing for a checkpoint that holds no config (written before checkpoints carried one)."""
    run_dir, checkpoint_dir = Path(run_dir), Path(checkpoint_dir)
    if not (checkpoint_dir / CONFIG_NAME).is_file():
        return False
    for name in (MODEL_NAME, CONFIG_NAME):
        shutil.copyfile(checkpoint_dir / name, run_dir / f".{name}.tmp")
        os.replace(run_dir / f".{name}.tmp", run_dir / name)
    return True


def load_checkpoint(
    checkpoint_dir: Path, model: torch.nn.Module, optimizer: torch.optim.Optimizer | None = None
) -> int:
    """Restore ``model`` (and ``optimizer``) from a checkpoint folder; returns its step.

    Raises:
        CheckpointError: naming the file and the mismatch.
    """
    checkpoint_dir = Path(checkpoint_dir)
    state_path = checkpoint_dir / STATE_NAME
    try:
        state = json.loads(state_path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise CheckpointError(f"{state_path}: unreadable checkpoint state ({exc})") from None
    if state.get("format") != FORMAT:
        raise CheckpointError(f"{state_path}: format {state.get('format')!r}, want {FORMAT!r}")
    weights = read_tensors(checkpoint_dir / MODEL_NAME, expected_sha256=state["sha256"][MODEL_NAME])
    check_finite(weights, source=checkpoint_dir / MODEL_NAME)
    load_state_dict_into(model, weights, source=checkpoint_dir / MODEL_NAME)
    if optimizer is not None:
        opt_path = checkpoint_dir / OPTIMIZER_NAME
        tensors = read_tensors(opt_path, expected_sha256=state["sha256"][OPTIMIZER_NAME])
        _restore_optimizer(optimizer, tensors, state["optimizer"], opt_path)
    return int(state["step"])
