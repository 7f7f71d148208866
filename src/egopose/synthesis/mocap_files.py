"""The mocap files of a ``bvh:DIR`` or ``amc:DIR`` source: discovery, MANIFEST.tsv, header probes.

Design. :func:`find_mocap_files` lists every ``*.bvh`` (``*.amc``) under a folder, recursively,
sorted by relative path. :func:`probe_mocap_file` reads only what discovery needs, never the
motion values: a BVH file's header, an AMC file's header and frame count plus its skeleton (the
single ``.asf`` in its folder, parsed once per folder); it resolves the rig, checks the file's
``sha256`` against a ``MANIFEST.tsv`` next to it (in its folder or one above it, up to the
source folder) and names its subject: the row's ``subject`` column, else its ``actor`` column
(HDM05), else the file's first folder under the source folder (``01/01_01.bvh`` → ``01``,
``bd/HDM_bd_..._120.amc`` → ``bd``), else ``unknown``. A file that cannot be used gives a
reason instead (the builder records it as skipped).
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from egopose.atomic import sha256_file
from egopose.skeleton.asf_reader import AsfInfo

__all__ = [
    "MOCAP_KINDS",
    "MocapFile",
    "find_mocap_files",
    "manifest_row",
    "probe_mocap_file",
]

MOCAP_KINDS = ("bvh", "amc")
"""The ``--source`` kinds that are folders of mocap files (the kind is the file extension)."""

ManifestCache = dict[Path, dict[str, dict[str, str]]]


@dataclass(frozen=True)
class MocapFile:
    """What discovery knows of one usable mocap file.

    Attributes:
        sha256: the file's sha256.
        rig: the detected rig's name.
        subject_name: the subject's name (the rig is prefixed by the caller).
        source_fps: the file's frame rate.
        kept_frames: frames after the rig's leading drop.
        skeleton: an AMC file's ``.asf`` (``""`` for BVH).
        skeleton_sha256: that ``.asf``'s sha256 (``""`` for BVH).
    """

    sha256: str
    rig: str
    subject_name: str
    source_fps: float
    kept_frames: int
    skeleton: str = ""
    skeleton_sha256: str = ""


def find_mocap_files(folder: Path, kind: str) -> list[Path]:
    """Every ``*.<kind>`` file under ``folder``, recursively, sorted by relative path."""
    files = sorted(folder.rglob(f"*.{kind}"), key=lambda p: p.relative_to(folder).as_posix())
    return [f for f in files if f.is_file()]


def _read_manifest_tsv(folder: Path) -> dict[str, dict[str, str]]:
    """``file`` (relative to ``folder``) → row of ``folder/MANIFEST.tsv``; empty if absent."""
    path = folder / "MANIFEST.tsv"
    if not path.is_file():
        return {}
    with open(path, encoding="utf-8", newline="") as fh:
        rows = list(csv.DictReader(fh, delimiter="\t"))
    return {row["file"]: row for row in rows if row.get("file")}


def manifest_row(path: Path, root: Path, cache: ManifestCache) -> dict[str, str] | None:
    """The MANIFEST.tsv row describing ``path`` in its folder or an ancestor up to ``root``."""
    folder = path.parent
    while True:
        if folder not in cache:
            cache[folder] = _read_manifest_tsv(folder)
        row = cache[folder].get(path.relative_to(folder).as_posix())
        if row is not None or folder == root or root not in folder.parents:
            return row
        folder = folder.parent


def _subject_name(row: dict[str, str] | None, rel: Path) -> str:
    for column in ("subject", "actor"):
        name = ((row or {}).get(column) or "").strip()
        if name and name.lower() != "unknown":
            return name
    return rel.parts[0] if len(rel.parts) > 1 else "unknown"


def probe_mocap_file(
    path: Path,
    root: Path,
    kind: str,
    manifest_cache: ManifestCache,
    skeleton_cache: dict[Path, AsfInfo | Exception],
) -> tuple[str, MocapFile | str]:
    """``(sha256, what discovery knows)`` of a ``kind`` file under ``root``, or
    ``(sha256, reason)`` when it cannot be used (module docstring). ``skeleton_cache`` holds the
    parsed ``.asf`` (or its error) of each folder seen."""
    from egopose.skeleton.amc_reader import find_asf, read_amc_info
    from egopose.skeleton.asf_reader import read_asf
    from egopose.skeleton.bvh_header import read_bvh_header
    from egopose.skeleton.mocap_errors import MocapFileError
    from egopose.skeleton.rig_detection import resolve_rig
    from egopose.skeleton.rig_mapping import RigMappingError
    from egopose.skeleton.types import Skeleton

    sha = sha256_file(path)
    skeleton_path, skeleton_sha = "", ""
    try:
        if kind == "amc":
            asf_path = find_asf(path)
            if asf_path not in skeleton_cache:
                try:
                    skeleton_cache[asf_path] = read_asf(asf_path)
                except (MocapFileError, OSError) as exc:
                    skeleton_cache[asf_path] = exc
            asf = skeleton_cache[asf_path]
            if isinstance(asf, Exception):
                raise asf
            amc = read_amc_info(path)
            skeleton = asf.skeleton()
            frames, fps = amc.num_frames, amc.fps
            skeleton_path, skeleton_sha = str(asf_path), sha256_file(asf_path)
        else:
            info = read_bvh_header(path)
            skeleton = Skeleton(info.names, info.parents, np.asarray(info.offsets, dtype=float))
            frames, fps = info.num_frames, info.fps
        rig = resolve_rig(skeleton, None)
    except (MocapFileError, RigMappingError, ValueError, UnicodeError, OSError) as exc:
        return sha, f"{type(exc).__name__}: {exc}"
    row = manifest_row(path, root, manifest_cache)
    if row is not None and row.get("sha256") and row["sha256"].lower() != sha:
        return sha, f"sha256 {sha} differs from MANIFEST.tsv ({row['sha256']})"
    return sha, MocapFile(
        sha256=sha,
        rig=rig.name,
        subject_name=_subject_name(row, path.relative_to(root)),
        source_fps=float(fps),
        kept_frames=max(0, frames - rig.leading_frames_to_drop),
        skeleton=skeleton_path,
        skeleton_sha256=skeleton_sha,
    )
