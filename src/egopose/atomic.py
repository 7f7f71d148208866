"""Atomic file writes and the one JSON writer.

A file is written next to its target and renamed into place, so a reader (or a resumed job) never
sees a half-written file and an interrupted write leaves the old one. Every JSON file egopose
writes goes through :func:`to_jsonable`: numpy arrays and scalars, tensors and dataclasses become
plain JSON values, and a non-finite float (NaN, ±inf) becomes ``null`` (JSON has no NaN).
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import math
import os
import shutil
import tempfile
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import IO, Any

import numpy as np

__all__ = [
    "atomic_open",
    "json_dumps",
    "sha256_file",
    "staged_dir",
    "to_jsonable",
    "write_json_atomic",
]


def _file_mode() -> int:
    """``0o666`` less the process umask (what ``open`` would give; mkstemp gives 0o600)."""
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike[str], mode: str = "w") -> Iterator[IO[Any]]:
    """Open a temporary file beside ``path`` (``"w"`` text UTF-8 or ``"wb"``); on a clean exit it
    replaces ``path``, on an exception it is removed and ``path`` is untouched."""
    if mode not in ("w", "wb"):
        raise ValueError(f"atomic_open mode must be 'w' or 'wb', got {mode!r}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.fchmod(fd, _file_mode())
        with os.fdopen(fd, mode, encoding="utf-8" if mode == "w" else None) as fh:
            yield fh
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def to_jsonable(x: Any, *, ndigits: int | None = None) -> Any:
    """``x`` as plain JSON values: dataclasses and mappings become objects (keys as strings), lists,
    tuples, numpy arrays and tensors become lists, numpy scalars become Python numbers, and a
    non-finite float becomes ``None`` (``null``). Floats are rounded to ``ndigits`` when given.

    >>> to_jsonable({"a": np.float32(0.5), "b": [float("nan"), np.arange(2)]})
    {'a': 0.5, 'b': [None, [0, 1]]}
    """
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        return {
            f.name: to_jsonable(getattr(x, f.name), ndigits=ndigits) for f in dataclasses.fields(x)
        }
    if isinstance(x, Mapping):
        return {str(k): to_jsonable(v, ndigits=ndigits) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [to_jsonable(v, ndigits=ndigits) for v in x]
    if hasattr(x, "detach") and hasattr(x, "cpu"):  # a torch tensor, without importing torch
        x = x.detach().cpu().numpy()
    if isinstance(x, np.ndarray):
        return to_jsonable(x.tolist(), ndigits=ndigits)
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float):
        if not math.isfinite(x):
            return None
        return round(x, ndigits) if ndigits is not None else x
    if isinstance(x, Path):
        return str(x)
    return x


def json_dumps(
    data: Any, *, indent: int | None = None, ndigits: int | None = None, sort_keys: bool = False
) -> str:
    """``data`` as JSON text through :func:`to_jsonable` (NaN and inf as ``null``); never emits
    the non-standard ``NaN`` token."""
    return json.dumps(
        to_jsonable(data, ndigits=ndigits), indent=indent, allow_nan=False, sort_keys=sort_keys
    )


def write_json_atomic(
    path: str | os.PathLike[str], data: Any, *, ndigits: int | None = None
) -> None:
    """Write ``data`` as indented JSON (through :func:`to_jsonable`), atomically."""
    text = json_dumps(data, indent=1, ndigits=ndigits)
    with atomic_open(path, "w") as fh:
        fh.write(text + "\n")


def sha256_file(path: str | os.PathLike[str]) -> str:
    """The sha256 (hex) of a file's bytes, read in 1 MiB chunks (the one file hasher: weights,
    mocap files, dataset sequence files)."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        while chunk := fh.read(1 << 20):
            h.update(chunk)
    return h.hexdigest()


@contextlib.contextmanager
def staged_dir(final: str | os.PathLike[str], *, prefix: str = ".tmp-") -> Iterator[Path]:
    """A new folder beside ``final`` to fill; renamed onto ``final`` (replacing it) when the
    block ends without an error, removed when it raises. Readers see the old folder or the
    complete new one, never a half-written one (``os.replace`` of a folder name is atomic)."""
    final = Path(final)
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f"{prefix}{final.name}-", dir=final.parent))
    tmp.chmod(0o755)  # mkdtemp's 0700 would stay on the published folder
    try:
        yield tmp
        if final.exists():
            shutil.rmtree(final)
        os.replace(tmp, final)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
