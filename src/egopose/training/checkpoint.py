"""Safe, self-describing checkpoints and run folders. Nothing is ever unpickled.

Layout of a run folder (docs/training.md)::

    RUN/
      config.json                  # run config: stage, model/train config, dataset, code, step
      model.safetensors            # the latest weights (what other stages and eval load)
      metrics.jsonl, metrics.png   # the curves
      checkpoints/step-00001000/   # complete checkpoints, the last ``keep`` of them
        model.safetensors          # weights; metadata: step
        optimizer.safetensors      # AdamW moments per parameter index; metadata: step
        state.json                 # step, optimizer hyper-parameters, sha256 of both files

Atomicity. A checkpoint is written into a temporary folder and renamed into place only when all
three files are complete (``os.replace`` of a fresh folder name is atomic), so a process killed
mid-write leaves the previous checkpoint intact and the leftover temporary folder is ignored
(and removed by the next save). The root ``model.safetensors`` and ``config.json`` are replaced
atomically one after the other; the root config records the sha256 of the weights it describes, so
a reader notices a pair from different steps.

Validation. :func:`load_state_dict_into` checks every key and shape against the module before
loading, and every failure (missing file, corrupt or truncated safetensors, checksum mismatch,
missing/unexpected keys, shape mismatch, a config of another stage) raises
:class:`CheckpointError` naming the file and the mismatch.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

from egopose.atomic import write_json_atomic

__all__ = [
    "CONFIG_NAME",
    "FORMAT",
    "MODEL_NAME",
    "CheckpointError",
    "checkpoint_dirs",
    "latest_checkpoint",
    "load_checkpoint",
    "load_run",
    "load_state_dict_into",
    "read_run_config",
    "read_tensors",
    "save_checkpoint",
    "sha256_file",
    "write_json_atomic",
]

FORMAT = "egopose-run"
FORMAT_VERSION = 1
MODEL_NAME = "model.safetensors"
OPTIMIZER_NAME = "optimizer.safetensors"
STATE_NAME = "state.json"
CONFIG_NAME = "config.json"
_STEP_DIR = re.compile(r"^step-(\d{8})$")


class CheckpointError(ValueError):
    """A checkpoint or run folder that cannot be used; the message names the file."""


def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _save_tensors_atomic(path: Path, tensors: dict[str, torch.Tensor], step: int) -> None:
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        contiguous = {k: v.detach().cpu().contiguous() for k, v in tensors.items()}
        save_file(contiguous, tmp, metadata={"format": FORMAT, "step": str(step)})
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def read_tensors(path: Path, *, expected_sha256: str | None = None) -> dict[str, torch.Tensor]:
    """Tensors of a safetensors file, with errors that name it.

    Raises:
        CheckpointError: missing, unreadable, corrupt or truncated file, or a checksum mismatch.
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint file")
    if expected_sha256 is not None:
        actual = sha256_file(path)
        if actual != expected_sha256:
            raise CheckpointError(
                f"{path}: sha256 {actual[:12]}… differs from the recorded {expected_sha256[:12]}… "
                "(corrupt, or written by another step)"
            )
    try:
        return load_file(str(path))
    except (SafetensorError, OSError, ValueError, RuntimeError) as exc:
        raise CheckpointError(f"{path}: not a readable safetensors file ({exc})") from None


def load_state_dict_into(
    module: torch.nn.Module, tensors: Mapping[str, torch.Tensor], *, source: Path
) -> None:
    """Load ``tensors`` into ``module`` after checking keys, shapes and dtypes.

    Raises:
        CheckpointError: naming ``source`` and the missing/unexpected keys or the shape mismatches.
    """
    own = module.state_dict()
    missing = sorted(set(own) - set(tensors))
    unexpected = sorted(set(tensors) - set(own))
    problems: list[str] = []
    if missing:
        problems.append(f"missing keys {missing[:5]}{' …' if len(missing) > 5 else ''}")
    if unexpected:
        problems.append(f"unexpected keys {unexpected[:5]}{' …' if len(unexpected) > 5 else ''}")
    shapes = [
        f"{k}: file {tuple(tensors[k].shape)} vs model {tuple(v.shape)}"
        for k, v in own.items()
        if k in tensors and tuple(tensors[k].shape) != tuple(v.shape)
    ]
    if shapes:
        problems.append("shape mismatch " + "; ".join(shapes[:5]))
    if problems:
        raise CheckpointError(
            f"{source}: does not match the {type(module).__name__} being loaded: "
            + "; ".join(problems)
            + " (built with another model config?)"
        )
    module.load_state_dict({k: tensors[k] for k in own}, strict=True)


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
        _, idx, key = name.split(".", 2)
        state.setdefault(int(idx), {})[key] = value
    for idx, extra in meta.get("scalars", {}).items():
        state.setdefault(int(idx), {}).update(extra)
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
    run_config: Mapping[str, Any],
    *,
    keep: int = 2,
) -> Path:
    """Write a complete checkpoint of ``step`` and refresh the run's root weights and config.

    Args:
        run_dir: the run folder.
        step: optimiser steps done.
        model: the (unwrapped) module whose ``state_dict`` is saved.
        optimizer: its optimiser.
        run_config: JSON-ready run description (``config.json`` gets it plus step and checksums).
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
    tmp = Path(tempfile.mkdtemp(prefix=f".tmp-step-{step:08d}-", dir=root))
    try:
        _save_tensors_atomic(tmp / MODEL_NAME, model.state_dict(), step)
        opt_tensors, opt_meta = _optimizer_tensors(optimizer)
        _save_tensors_atomic(tmp / OPTIMIZER_NAME, opt_tensors, step)
        state = {
            "format": FORMAT,
            "format_version": FORMAT_VERSION,
            "step": step,
            "optimizer": opt_meta,
            "sha256": {
                MODEL_NAME: sha256_file(tmp / MODEL_NAME),
                OPTIMIZER_NAME: sha256_file(tmp / OPTIMIZER_NAME),
            },
        }
        write_json_atomic(tmp / STATE_NAME, state)
        if final.exists():
            shutil.rmtree(final)
        os.replace(tmp, final)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    shutil.copyfile(final / MODEL_NAME, run_dir / f".{MODEL_NAME}.tmp")
    os.replace(run_dir / f".{MODEL_NAME}.tmp", run_dir / MODEL_NAME)
    config = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        **dict(run_config),
        "step": step,
        "weights_sha256": state["sha256"][MODEL_NAME],
    }
    write_json_atomic(run_dir / CONFIG_NAME, config)
    for _, old in checkpoint_dirs(run_dir)[:-keep] if keep > 0 else []:
        shutil.rmtree(old, ignore_errors=True)
    return final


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
    load_state_dict_into(model, weights, source=checkpoint_dir / MODEL_NAME)
    if optimizer is not None:
        opt_path = checkpoint_dir / OPTIMIZER_NAME
        tensors = read_tensors(opt_path, expected_sha256=state["sha256"][OPTIMIZER_NAME])
        _restore_optimizer(optimizer, tensors, state["optimizer"], opt_path)
    return int(state["step"])


def read_run_config(run_dir: Path, *, stage: str | None = None) -> dict[str, Any]:
    """The ``config.json`` of a run folder, checked for format (and stage, when given).

    Raises:
        CheckpointError: missing or unreadable file, another format, or another stage.
    """
    path = Path(run_dir) / CONFIG_NAME
    if not path.is_file():
        raise CheckpointError(f"{path}: no run config (is {run_dir} a training run folder?)")
    try:
        config = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise CheckpointError(f"{path}: not valid JSON ({exc})") from None
    if config.get("format") != FORMAT:
        raise CheckpointError(f"{path}: format {config.get('format')!r}, want {FORMAT!r}")
    if stage is not None and config.get("stage") != stage:
        raise CheckpointError(f"{path}: a {config.get('stage')!r} run, want a {stage!r} run")
    return config


def load_run(run_dir: Path, *, stage: str | None = None) -> tuple[dict[str, Any], dict]:
    """``(config, weights)`` of a finished or running run: its root ``config.json`` and
    ``model.safetensors``, checked against each other by checksum."""
    config = read_run_config(run_dir, stage=stage)
    weights = read_tensors(Path(run_dir) / MODEL_NAME, expected_sha256=config.get("weights_sha256"))
    return config, weights
