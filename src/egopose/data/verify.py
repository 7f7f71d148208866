"""Verifying a dataset against its manifests, every file (``egopose check``).

Design. :func:`verify_dataset` reads the manifests through
:func:`~egopose.data.manifest.load_manifest` (which validates their schema and that the shards
and configs fit together: a manifest that fails is a :class:`~egopose.data.manifest.DatasetError`)
and then checks every listed sequence file with
:func:`~egopose.synthesis.integrity.check_sequence_file`: size and sha256 against the record,
members, dtypes and shapes against the frame count and image size, and, where no hash is
recorded (datasets built before hashes) or ``deep`` asks for it, every member's CRC-32. Files
are checked in a few threads (hashing and inflating release the GIL). The result lists every
damaged sequence, not only the first.
"""

from __future__ import annotations

import os
import time
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from egopose.data.manifest import load_manifest
from egopose.synthesis.integrity import SequenceCheck, check_sequence_file

__all__ = ["DatasetCheck", "verify_dataset"]


@dataclass(frozen=True)
class DatasetCheck:
    """What :func:`verify_dataset` found: one :class:`SequenceCheck` per sequence, by id."""

    roots: tuple[Path, ...]
    checks: dict[str, SequenceCheck]
    frames: int
    seconds: float

    @property
    def damaged(self) -> dict[str, SequenceCheck]:
        return {sid: c for sid, c in self.checks.items() if not c.ok}

    @property
    def unhashed(self) -> list[str]:
        """Ids whose record carries no ``file_sha256`` (checked by structure and CRC only)."""
        return [sid for sid, c in self.checks.items() if "no hash recorded" in c.notes]

    @property
    def nbytes(self) -> int:
        return sum(c.nbytes or 0 for c in self.checks.values())


def verify_dataset(
    roots: str | os.PathLike[str] | Sequence[str | os.PathLike[str]],
    *,
    deep: bool = False,
    threads: int | None = None,
    allow_partial: bool = False,
) -> DatasetCheck:
    """Check every sequence file of a dataset against its manifest record.

    Args:
        roots: a dataset folder, or several (as :class:`~egopose.data.SyntheticDataset`).
        deep: also inflate every member and check its CRC-32 where the hash matched.
        threads: files checked at once (default: up to 4, at most the CPU count).
        allow_partial: accept a shard set with missing shard manifests.

    Raises:
        DatasetError: a manifest that is missing, breaks the schema or does not fit the others.
    """
    t0 = time.perf_counter()
    manifest, ordered = load_manifest(roots, allow_partial=allow_partial)
    side = int(manifest["config"]["image_size"])
    threads = threads or max(1, min(4, os.cpu_count() or 1))

    def one(item: tuple[Path, dict]) -> SequenceCheck:
        root, rec = item
        return check_sequence_file(
            root / rec["file"],
            frames=int(rec["frames"]),
            sha256=rec.get("file_sha256"),
            nbytes=rec.get("file_bytes"),
            config_hash=rec["config_hash"],
            image_size=(side, side),
            deep=deep,
        )

    with ThreadPoolExecutor(threads) as pool:
        results = list(pool.map(one, ordered))
    root_list = [roots] if isinstance(roots, str | os.PathLike) else list(roots)
    return DatasetCheck(
        roots=tuple(Path(r) for r in root_list),
        checks={rec["id"]: c for (_, rec), c in zip(ordered, results, strict=True)},
        frames=int(sum(int(rec["frames"]) for _, rec in ordered)),
        seconds=time.perf_counter() - t0,
    )
