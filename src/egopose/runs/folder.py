"""Reading a run folder: its config, its weights checked against it, its upstream runs.

Design. Every reader of a run goes through :func:`load_run` (config and weights, checked by the
sha256 the config records) or :func:`read_run_config` (the config alone). An upstream run is
verified in one place, :func:`verify_upstream`: the folder must be a run of the recorded stage
whose current weights have the recorded sha256, so a downstream run never silently runs on (or
trains on) an upstream run that was retrained since. :func:`check_resumable` compares a new run's
config with the one stored in the folder before a training run resumes.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch

from egopose.atomic import json_dumps
from egopose.runs.config import CONFIG_NAME, MODEL_NAME, RunConfig, UpstreamRun
from egopose.runs.tensors import CheckpointError, check_finite, read_tensors

__all__ = ["check_resumable", "load_run", "read_run_config", "upstream_ref", "verify_upstream"]

# Run-config keys that may change between an interrupted run and its resumption.
_VOLATILE_KEYS = frozenset({"code", "format", "format_version", "step", "weights_sha256", "result"})


def _read_json(run_dir: Path) -> dict[str, Any]:
    path = Path(run_dir) / CONFIG_NAME
    if not path.is_file():
        raise CheckpointError(f"{path}: no run config (is {run_dir} a training run folder?)")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CheckpointError(f"{path}: not valid JSON ({exc})") from None
    except RecursionError:
        raise CheckpointError(f"{path}: not valid JSON (nested too deeply)") from None
    if not isinstance(data, dict):
        raise CheckpointError(f"{path}: want a JSON object, got {type(data).__name__}")
    return data


def read_run_config(run_dir: Path, *, stage: str | None = None) -> RunConfig:
    """The :class:`RunConfig` of a run folder, checked for format (and stage, when given).

    Raises:
        CheckpointError: missing or unreadable file, another format, or another stage.
    """
    path = Path(run_dir) / CONFIG_NAME
    data = _read_json(run_dir)
    if data.get("format") == "egopose-run" and stage is not None and data.get("stage") != stage:
        raise CheckpointError(f"{path}: a {data.get('stage')!r} run, want a {stage!r} run")
    return RunConfig.from_dict(data, source=path)


def load_run(
    run_dir: Path, *, stage: str | None = None
) -> tuple[RunConfig, dict[str, torch.Tensor]]:
    """``(config, weights)`` of a finished or running run: its root ``config.json`` and
    ``model.safetensors``, checked against each other by checksum, the weights also for NaN/inf.

    Raises:
        CheckpointError: naming the file: no or a damaged config, another stage, weights with
            another checksum or with non-finite values.
    """
    config = read_run_config(run_dir, stage=stage)
    weights = read_tensors(Path(run_dir) / MODEL_NAME, expected_sha256=config.weights_sha256)
    check_finite(weights, source=Path(run_dir) / MODEL_NAME)
    return config, weights


def verify_upstream(ref: UpstreamRun | None, downstream: Path, stage: str) -> RunConfig:
    """The config of the upstream run ``ref`` of ``downstream``, after checking that it is a run
    of ``stage`` whose weights are the ones ``downstream`` was trained on.

    Raises:
        CheckpointError: no such run recorded, not a run of ``stage``, or other weights (sha256).
    """
    if ref is None:
        raise CheckpointError(f"{Path(downstream) / CONFIG_NAME}: no upstream {stage} run recorded")
    config = read_run_config(ref.path, stage=stage)
    if config.weights_sha256 != ref.sha256:
        raise CheckpointError(
            f"{ref.path}: its weights are not the ones {downstream} was trained on "
            "(sha256 differs); retrain the downstream run"
        )
    return config


def _without_model_key(config: Mapping[str, Any], key: str) -> dict[str, Any]:
    out = dict(config)
    if isinstance(out.get("model"), dict):
        out["model"] = {k: v for k, v in out["model"].items() if k != key}
    return out


def check_resumable(run_dir: Path, config: RunConfig) -> None:
    """Refuse to resume ``run_dir`` with a run config that differs from the stored one (other
    than in code version, step, checksum and result).

    Raises:
        CheckpointError: naming the differing keys (``train.{lr}``).
    """
    # Through the reader, so that a field added since the run was written compares as its
    # default (what the run did before the field existed).
    stored = json.loads(json_dumps(read_run_config(run_dir).to_dict()))
    new: Mapping[str, Any] = json.loads(json_dumps(config.to_dict()))
    if new.get("stage") != "shape":
        # A shape-net field that runs of other stages recorded from the preset until the cpu
        # preset dropped the coordinate maps: it does not change their networks.
        stored, new = (_without_model_key(d, "use_coord_maps") for d in (stored, new))
    diffs = [
        key
        for key in sorted((set(stored) | set(new)) - _VOLATILE_KEYS)
        if stored.get(key) != new.get(key)
    ]
    if diffs:
        detail = []
        for key in diffs:
            a, b = stored.get(key), new.get(key)
            if isinstance(a, dict) and isinstance(b, dict):
                sub = sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))
                detail.append(f"{key}.{{{', '.join(sub)}}}")
            else:
                detail.append(key)
        raise CheckpointError(
            f"{Path(run_dir) / CONFIG_NAME}: the run was started with a different "
            f"{', '.join(detail)}; use another --out or the original options"
        )


def upstream_ref(run_dir: Path, stage: str) -> UpstreamRun:
    """How a run trained on ``run_dir`` records it: resolved path and current weights' sha256
    (read with :func:`load_run`, so the weights are checked against their config).

    Raises:
        CheckpointError: not a run of ``stage``, or weights that do not match its config.
    """
    config, _ = load_run(run_dir, stage=stage)
    assert config.weights_sha256 is not None
    return UpstreamRun(stage, Path(run_dir).resolve(), config.weights_sha256)  # type: ignore[arg-type]
