"""What a build records about where its content came from: config hashes, code version and the
manifest's per-sequence records.

Design. :func:`content_config` is what every sequence's pixels and labels depend on (the
:class:`~egopose.synthesis.config.SynthConfig` less where the background photos live and which
variants exist, the backend's name, the file format and the package version).
:func:`sequence_config_hash` adds the sequence's id and source and is stored in the sequence
file and its manifest record, so a resumed build keeps exactly the files whose content would
not change. A hash is the sha256 of the sorted-key JSON text of :func:`egopose.atomic.to_jsonable`
of its key (:func:`json_sha256`). :func:`sequence_identity` names a sequence and its source in
both the sequence file's metadata and the manifest; :func:`manifest_record` is its manifest entry,
with the sha256 and size of the sequence file (the ``sha256`` of the identity is the *source*
file's).
"""

from __future__ import annotations

import hashlib
import subprocess
from pathlib import Path
from typing import Any

from egopose.atomic import json_dumps
from egopose.synthesis import storage
from egopose.synthesis.backend import SynthBackend
from egopose.synthesis.config import SynthConfig
from egopose.synthesis.sources import SequenceSource

__all__ = [
    "code_version",
    "content_config",
    "json_sha256",
    "manifest_name",
    "manifest_record",
    "sequence_config_hash",
    "sequence_identity",
]

_HASH_EXCLUDE = ("backgrounds_dir", "phases", "speeds")


def json_sha256(data: Any) -> str:
    """sha256 (hex) of ``data`` as sorted-key JSON (:func:`egopose.atomic.json_dumps`)."""
    return hashlib.sha256(json_dumps(data, sort_keys=True).encode()).hexdigest()


def content_config(config: SynthConfig, backend: SynthBackend) -> dict[str, Any]:
    """What the content depends on: the config (less where the background photos live, and
    ``phases``/``speeds``, which choose which sequences exist, not what one holds), the backend
    name, the file format and the package version."""
    from egopose import __version__

    cfg = {k: v for k, v in config.to_dict().items() if k not in _HASH_EXCLUDE}
    cfg["backgrounds"] = "folder" if config.backgrounds_dir else "procedural"
    return {
        "config": cfg,
        "backend": backend.name,
        "format_version": storage.FORMAT_VERSION,
        "egopose_version": __version__,
    }


def sequence_config_hash(content: dict[str, Any], src: SequenceSource) -> str:
    """The hash a sequence file records: content config, id, source hash, kind, an AMC file's
    skeleton hash and, for a variant only (so the real-time phase-0 sequence keeps the hash it
    had before variants existed), the group, phase and speed; a stride other than 1 likewise."""
    key = {**content, "id": src.id, "source_sha256": src.sha256, "kind": src.kind}
    if src.skeleton_sha256:  # only AMC sources have one, so BVH hashes are unchanged
        key["skeleton_sha256"] = src.skeleton_sha256
    if src.is_variant:
        key["variant"] = {"group": src.group, "phase_frames": src.phase_frames, "speed": src.speed}
    if src.stride != 1:
        key["stride"] = src.stride
    return json_sha256(key)


def code_version() -> dict[str, str | None]:
    """``egopose.__version__`` and the git commit of the source tree (``None`` if unknown)."""
    from egopose import __version__

    commit: str | None = None
    try:
        res = subprocess.run(
            ["git", "-C", str(Path(__file__).resolve().parent), "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            timeout=5,
            check=False,
        )
        if res.returncode == 0:
            commit = res.stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        commit = None
    return {"egopose_version": __version__, "git_commit": commit}


def sequence_identity(src: SequenceSource) -> dict[str, Any]:
    """What names a sequence and its source, in the manifest record and the sequence's meta."""
    return {
        "id": src.id,
        "subject": src.subject,
        "group": src.group,
        "phase_frames": src.phase_frames,
        "speed": src.speed,
        "stride": src.stride,
        "kind": src.kind,
        "source": src.source,
        "sha256": src.sha256,
        **(
            {"skeleton": src.skeleton, "skeleton_sha256": src.skeleton_sha256}
            if src.skeleton
            else {}
        ),
    }


def manifest_record(
    src: SequenceSource,
    frames: int,
    path: Path,
    config_hash: str,
    digest: tuple[str, int],
    loaded_frames: int | None = None,
) -> dict[str, Any]:
    """A sequence's entry in the manifest's ``sequences`` list; ``digest`` is the sequence
    file's ``(sha256, size in bytes)`` (``file_sha256``, ``file_bytes``: what ``egopose check``
    and a resumed build verify the file against); ``loaded_frames`` the frames of the loaded
    sequence before the stride (default ``frames``: :mod:`egopose.synthesis.strides`)."""
    return {
        **sequence_identity(src),
        "frames": int(frames),
        "loaded_frames": int(frames if loaded_frames is None else loaded_frames),
        "file": f"sequences/{path.name}",
        "config_hash": config_hash,
        "file_sha256": digest[0],
        "file_bytes": int(digest[1]),
    }


def manifest_name(shard: tuple[int, int]) -> str:
    """``manifest.json`` for an unsharded build, ``manifest.shard-I-of-N.json`` for shard I."""
    index, count = shard
    return "manifest.json" if count == 1 else f"manifest.shard-{index}-of-{count}.json"
