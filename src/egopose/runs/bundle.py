"""Writing a shipped model: trained run folders copied into ``egopose/pretrained/``.

Design. :func:`write_bundle` is how a release run (benchmarks/train_release.py) becomes a model
the package ships and :mod:`egopose.runs.pretrained` reads. Per stage it copies only the run's
``config.json`` and ``model.safetensors`` (no checkpoints, optimiser state or mask caches), with
the upstream runs rewritten to relative paths (``../shape``) and the dataset roots to the names
they were given, so the folder loads wherever the package is installed; the weights and their
recorded sha256 are untouched, so every upstream check still holds. The model's folder is built
beside its final place and renamed into it, then the registry entry (every file's sha256) is
written atomically; the new folder is loaded once before the registry names it.

Ablations. A model may ship the stage-1 runs of the paper's branch ablations beside it
(:data:`ABLATION_VARIANTS`: ``motion_only``, ``shape_only``), trained on the same data and, for
``shape_only``, on the same shape net, so a user (and ``egopose demo``) can see what each branch
gives on their own video: ``--run pretrained:motion_only``. They are copied as the stages are,
into ``<model>/<variant>/``, and named in the registry entry's ``ablations``.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from egopose.atomic import staged_dir, write_json_atomic
from egopose.runs.config import CONFIG_NAME, MODEL_NAME, RunConfig
from egopose.runs.folder import read_run_config
from egopose.runs.networks import load_networks
from egopose.runs.pretrained import REGISTRY_FORMAT, REGISTRY_NAME
from egopose.runs.tensors import CheckpointError, sha256_file

__all__ = ["ABLATION_VARIANTS", "BUNDLE_STAGES", "write_bundle"]

BUNDLE_STAGES = ("shape", "stage1", "stage2")
"""The run folders of a shipped model, upstream first."""
ABLATION_VARIANTS = ("motion_only", "shape_only")
"""The stage-1 variants a shipped model may carry beside it (module docstring)."""
_UPSTREAM_FOLDER = {"shape_run": "shape", "stage1_run": "stage1"}


def _portable_config(config: dict[str, Any], dataset_names: Mapping[str, str]) -> dict[str, Any]:
    out = json.loads(json.dumps(config))
    for key, ref in (out.get("upstream") or {}).items():
        if ref is not None:
            ref["path"] = f"../{_UPSTREAM_FOLDER[key]}"
    data = out.get("dataset")
    if isinstance(data, dict) and isinstance(data.get("roots"), list):
        data["roots"] = [dataset_names.get(r, Path(r).name) for r in data["roots"]]
    return out


def write_bundle(
    root: Path,
    name: str,
    runs: Mapping[str, Path],
    *,
    constants: Mapping[str, Any],
    info: Mapping[str, Any],
    dataset_names: Mapping[str, str] | None = None,
    ablations: Mapping[str, Path] | None = None,
) -> dict[str, Any]:
    """Copy the trained ``runs`` (``{"shape", "stage1", "stage2": folder}``) into
    ``root/<name>/`` and register them as the shipped model ``name``.

    Args:
        root: the models' folder (``src/egopose/pretrained``).
        name: the model's name (``pretrained``, ``pretrained-permissive``).
        runs: the run folders; each must load (weights against config) and the stage-1 and
            stage-2 runs must record these very upstream runs.
        constants: ``constants.json``'s ``methods`` (AllStand / AllSit poses).
        info: registry fields: ``description``, ``licences``, ``measured`` ...
        dataset_names: resolved dataset root → the name to record (default: its folder name).
        ablations: ``{variant: stage-1 run}`` for variants of :data:`ABLATION_VARIANTS`; each
            run must be of that variant, and one that reads masks must record ``runs["shape"]``.

    Returns:
        The registry entry written.

    Raises:
        CheckpointError: a run that does not load or whose upstream run is not the one given.
    """
    missing = [s for s in BUNDLE_STAGES if s not in runs]
    if missing:
        raise ValueError(f"write_bundle: no run for {missing}")
    configs = {s: read_run_config(runs[s], stage=s) for s in BUNDLE_STAGES}
    for stage, up in (("stage1", "shape"), ("stage2", "stage1"), ("stage2", "shape")):
        _check_upstream(Path(runs[stage]), configs[stage], up, Path(runs[up]), configs[up])
    extra = dict(ablations or {})
    for variant, run in extra.items():
        _check_ablation(variant, Path(run), Path(runs["shape"]), configs["shape"])
    copied = {**{stage: Path(runs[stage]) for stage in BUNDLE_STAGES}, **extra}
    root = Path(root)
    folder = name.replace("/", "_")
    final = root / folder
    with staged_dir(final) as tmp:
        for folder_name, src in copied.items():  # the stages, then the ablations
            dst = tmp / folder_name
            dst.mkdir(mode=0o755)
            raw = json.loads((Path(src) / CONFIG_NAME).read_text(encoding="utf-8"))
            write_json_atomic(dst / CONFIG_NAME, _portable_config(raw, dataset_names or {}))
            shutil.copyfile(Path(src) / MODEL_NAME, dst / MODEL_NAME)
        write_json_atomic(tmp / "constants.json", {"methods": dict(constants)})
        for loaded in ("stage2", *extra):
            load_networks(tmp / loaded)  # the copy loads, upstream hashes included
    files = {
        p.relative_to(root).as_posix(): sha256_file(p)
        for p in sorted(final.rglob("*"))
        if p.is_file()
    }
    registry_path = root / REGISTRY_NAME
    registry: dict[str, Any] = {"format": REGISTRY_FORMAT, "format_version": 1, "models": {}}
    if registry_path.is_file():
        registry = json.loads(registry_path.read_text(encoding="utf-8"))
    entry = {"folder": folder, "run": "stage2", **dict(info), "files": files}
    if extra:
        entry["ablations"] = {variant: variant for variant in extra}
    registry["models"][name] = entry
    write_json_atomic(registry_path, registry)
    return entry


def _check_upstream(
    run: Path, config: RunConfig, up: str, up_run: Path, up_config: RunConfig
) -> None:
    """``run`` recorded ``up_run`` as its ``up`` run, with those very weights."""
    ref = config.upstream_run(up)  # type: ignore[arg-type]
    if ref is None or Path(ref.path).resolve() != up_run.resolve():
        raise CheckpointError(
            f"{run}: its {up} run is {None if ref is None else ref.path}, not {up_run}"
        )
    if ref.sha256 != up_config.weights_sha256:
        raise CheckpointError(f"{run}: trained on other {up} weights (sha256)")


def _check_ablation(variant: str, run: Path, shape_run: Path, shape_config: RunConfig) -> None:
    """An ablation run is a stage-1 run of ``variant``; one that reads masks, on the bundle's
    own shape net."""
    if variant not in ABLATION_VARIANTS:
        raise ValueError(f"write_bundle: ablation {variant!r}: want one of {ABLATION_VARIANTS}")
    config = read_run_config(run, stage="stage1")
    if config.model_config.variant != variant:
        raise CheckpointError(
            f"{run}: a {config.model_config.variant!r} run, not the {variant!r} ablation"
        )
    if config.model_config.uses_shape:
        _check_upstream(run, config, "shape", shape_run, shape_config)
