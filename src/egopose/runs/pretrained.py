"""The models shipped inside the package, loaded by name (docs/model_card.md).

Design. ``egopose/pretrained/`` holds one folder per shipped model, each the run folders of one
trained pipeline (``shape/``, ``stage1/``, ``stage2/``: ``config.json`` + ``model.safetensors``,
upstream runs recorded by relative path) and ``constants.json`` (the AllStand / AllSit poses of
its training data), and one registry, ``models.json``: per model name its folder, the run to
load, a description, the data licences, and the sha256 of every file. :func:`pretrained_run`
checks every file of a model against the registry before anything reads it, so a damaged or
altered copy is refused with the file named; the weights are then loaded as any run's are
(:func:`egopose.runs.folder.load_run`: safetensors, no pickle, sha256 against the config).

Names. ``pretrained`` is the default model; the registry lists the others
(:func:`pretrained_names`). :func:`resolve_run` is the one place a ``--run`` value becomes a
folder: a shipped model's name, or else a path (``./pretrained`` for a folder of that name).
``NAME:VARIANT`` names an ablation a model ships beside it (``pretrained:motion_only``, the
stage-1 run without the image branch; :func:`pretrained_ablations`).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from egopose.runs.tensors import CheckpointError, sha256_file

__all__ = [
    "PRETRAINED",
    "REGISTRY_FORMAT",
    "PretrainedError",
    "pretrained_ablations",
    "pretrained_constants",
    "pretrained_info",
    "pretrained_names",
    "pretrained_root",
    "pretrained_run",
    "resolve_run",
]

PRETRAINED = "pretrained"
"""The name of the default shipped model (``--run`` when none is given)."""
REGISTRY_FORMAT = "egopose-pretrained"
REGISTRY_NAME = "models.json"


class PretrainedError(CheckpointError):
    """A shipped model that is unknown, missing or damaged (the message names the file)."""


def pretrained_root() -> Path:
    """The folder of the shipped models inside the installed package."""
    return Path(__file__).resolve().parent.parent / "pretrained"


def _registry(root: Path | None = None) -> dict[str, Any]:
    path = (root or pretrained_root()) / REGISTRY_NAME
    if not path.is_file():
        raise PretrainedError(
            f"{path}: no registry of shipped models (the package was installed without its "
            "model files; reinstall egopose, or pass --run RUN_DIR)"
        )
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise PretrainedError(f"{path}: not valid JSON ({exc}); reinstall egopose") from None
    if not isinstance(data, dict) or data.get("format") != REGISTRY_FORMAT:
        raise PretrainedError(f"{path}: not an {REGISTRY_FORMAT!r} registry; reinstall egopose")
    if not isinstance(data.get("models"), dict):
        raise PretrainedError(f"{path}: no 'models' object; reinstall egopose")
    return data


def pretrained_names(root: Path | None = None) -> tuple[str, ...]:
    """The names of the shipped models (``()`` when the package ships none)."""
    try:
        return tuple(_registry(root)["models"])
    except PretrainedError:
        return ()


def pretrained_info(name: str = PRETRAINED, *, root: Path | None = None) -> dict[str, Any]:
    """The registry entry of a shipped model: ``folder``, ``run``, ``description``,
    ``licences``, ``files`` (relative path → sha256) and what its release run measured.

    Raises:
        PretrainedError: unknown name, or no registry.
    """
    models = _registry(root)["models"]
    if name not in models:
        known = ", ".join(models) or "none"
        raise PretrainedError(f"no shipped model {name!r}; the package ships: {known}")
    return dict(models[name])


def _verified_folder(name: str, root: Path | None) -> tuple[Path, dict[str, Any]]:
    base = root or pretrained_root()
    info = pretrained_info(name, root=root)
    folder = base / str(info["folder"])
    files = info.get("files") or {}
    if not files:
        raise PretrainedError(f"{base / REGISTRY_NAME}: model {name!r} lists no files")
    for rel, want in sorted(files.items()):
        path = base / rel
        if not path.is_file():
            raise PretrainedError(f"{path}: a file of the shipped model {name!r} is missing")
        got = sha256_file(path)
        if got != want:
            raise PretrainedError(
                f"{path}: sha256 {got[:12]}… is not the shipped {str(want)[:12]}… (the file "
                "is damaged or was changed; reinstall egopose)"
            )
    return folder, info


def pretrained_ablations(name: str = PRETRAINED, *, root: Path | None = None) -> tuple[str, ...]:
    """The ablation variants a shipped model carries (``("motion_only", "shape_only")``, or
    ``()``), in the registry's order."""
    return tuple(pretrained_info(name, root=root).get("ablations") or {})


def pretrained_run(
    name: str = PRETRAINED, *, root: Path | None = None, ablation: str | None = None
) -> Path:
    """The run folder of a shipped model, after checking every one of its files' sha256.

    Args:
        name: a name of :func:`pretrained_names`.
        root: the models' folder (default: the package's, :func:`pretrained_root`).
        ablation: one of :func:`pretrained_ablations` for that stage-1 run instead of the model.

    Raises:
        PretrainedError: unknown name or ablation, a missing file, or a file whose hash differs.
    """
    folder, info = _verified_folder(name, root)
    if ablation is None:
        return folder / str(info["run"])
    ablations = info.get("ablations") or {}
    if ablation not in ablations:
        known = ", ".join(f"{name}:{v}" for v in ablations) or "none"
        raise PretrainedError(
            f"the shipped model {name!r} has no ablation {ablation!r}; it ships: {known}"
        )
    return folder / str(ablations[ablation])


def pretrained_constants(name: str = PRETRAINED, *, root: Path | None = None) -> dict[str, Any]:
    """The AllStand / AllSit poses of a shipped model's training data (``constants.json``):
    ``{method: {"keypoints_m": 17x3, "f": 3, "u": 3}}`` in the body-local frame."""
    folder, _ = _verified_folder(name, root)
    path = folder / "constants.json"
    try:
        return dict(json.loads(path.read_text(encoding="utf-8"))["methods"])
    except (OSError, KeyError, TypeError, json.JSONDecodeError) as exc:
        raise PretrainedError(f"{path}: not a constants file ({exc})") from None


def resolve_run(value: str | Path) -> Path:
    """A ``--run`` value as a run folder: a shipped model's name or ``NAME:VARIANT`` (verified
    by :func:`pretrained_run`; the shipped model wins over a folder of that name, which
    ``./NAME`` names), else the path itself."""
    text = str(value)
    name, sep, ablation = text.partition(":")
    if text in pretrained_names() or (text == PRETRAINED and not Path(text).exists()):
        return pretrained_run(text)  # a package without its models says so here
    if sep and (name in pretrained_names() or name == PRETRAINED):
        return pretrained_run(name, ablation=ablation)
    return Path(value)
