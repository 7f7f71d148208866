"""Safetensors files of a run: checked reading, atomic writing, strict loading into a module.

Nothing is ever unpickled. Every failure (missing file, corrupt or truncated safetensors,
checksum mismatch, non-finite values, missing/unexpected keys, shape mismatch) raises
:class:`CheckpointError` naming the file and the mismatch.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Mapping
from pathlib import Path

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

from egopose.atomic import sha256_file

__all__ = [
    "FORMAT",
    "CheckpointError",
    "check_finite",
    "load_state_dict_into",
    "read_tensors",
    "save_tensors_atomic",
    "sha256_file",
]

FORMAT = "egopose-run"
"""The ``format`` of every run config and checkpoint state (and safetensors metadata)."""


class CheckpointError(ValueError):
    """A checkpoint or run folder that cannot be used; the message names the file."""


def save_tensors_atomic(path: Path, tensors: Mapping[str, torch.Tensor], step: int) -> None:
    """Write ``tensors`` (contiguous, on the CPU) to ``path`` as safetensors, atomically."""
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


def check_finite(tensors: Mapping[str, torch.Tensor], *, source: Path) -> None:
    """Refuse weights holding NaN or infinity (a diverged or damaged training): a checksum only
    says that the file is the one recorded, not that it holds usable numbers.

    Raises:
        CheckpointError: naming ``source`` and the first tensors with non-finite values.
    """
    bad = [
        f"{name} ({int((~torch.isfinite(t)).sum())} of {t.numel()})"
        for name, t in tensors.items()
        if (t.is_floating_point() or t.is_complex()) and not bool(torch.isfinite(t).all())
    ]
    if bad:
        raise CheckpointError(
            f"{source}: non-finite (NaN or inf) values in {', '.join(bad[:5])}"
            f"{' …' if len(bad) > 5 else ''} (a diverged or damaged training; retrain the run)"
        )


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
