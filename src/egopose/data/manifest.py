"""Reading the manifests of one or several dataset builds as one dataset.

Design. A dataset folder holds ``manifest.json``, or the ``manifest.shard-I-of-N.json`` of the
shards of one build written into it (a SLURM array). :func:`load_manifest` reads the manifests
of every folder given, checks that all were built with the same content config
(``config_hash``) and that every shard of a shard set is there, and merges them: the shards of
one build share its split; several builds (``--data A --data B``, e.g. extra training data
beside a benchmark pool) must share the split method and seed and hold disjoint sequences, and
each keeps its own sides. Anything that cannot be read together raises :class:`DatasetError`.
"""

from __future__ import annotations

import os
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from egopose.atomic import json_dumps
from egopose.synthesis import storage

__all__ = ["DatasetError", "load_manifest"]

_SHARD_MANIFEST = re.compile(r"^manifest\.shard-(\d+)-of-(\d+)\.json$")


class DatasetError(ValueError):
    """A dataset folder that cannot be read (no manifest, missing shards, mixed configs)."""


def _manifests_in(root: Path) -> list[dict[str, Any]]:
    """``manifest.json`` if present, else every ``manifest.shard-I-of-N.json`` of ``root``."""
    full = root / "manifest.json"
    if full.is_file():
        return [storage.read_json(full)]
    found = [
        storage.read_json(p)
        for p in sorted(root.glob("manifest.shard-*-of-*.json"))
        if _SHARD_MANIFEST.match(p.name)
    ]
    if not found:
        raise DatasetError(f"{root}: no manifest.json or manifest.shard-I-of-N.json")
    return found


def _check_shards(loaded: list[tuple[Path, dict[str, Any]]], allow_partial: bool) -> None:
    """Every shard of a shard set (all roots together) must be there."""
    counts = {int(m.get("shard", {}).get("count", 1)) for _, m in loaded}
    if len(counts) > 1:
        raise DatasetError(f"manifests of several shard counts {sorted(counts)}")
    (count,) = counts
    have = {int(m.get("shard", {}).get("index", 0)) for _, m in loaded}
    missing = sorted(set(range(count)) - have)
    if missing and not allow_partial:
        raise DatasetError(
            f"shards {missing} of {count} have no manifest yet in "
            f"{', '.join(sorted({str(r) for r, _ in loaded}))} "
            "(finish them, or pass allow_partial=True)"
        )


def _merge_builds(builds: list[list[tuple[Path, dict[str, Any]]]]) -> dict[str, Any]:
    """The split and sources of several dataset builds read together (``--data A --data B``).

    Each build keeps its own sides; the builds must share the split method and seed and hold
    disjoint sequences (an extra-training-data build beside a benchmark pool).
    """
    (root0, m0) = builds[0][0]
    s0 = m0["split"]
    train: list[str] = []
    test: list[str] = []
    pinned: list[str] = []
    frames = {"train": 0, "test": 0}
    sources: list[str] = []
    owner: dict[str, Path] = {}
    for members in builds:
        root, m = members[0]
        split = m["split"]
        if (split.get("method"), split.get("seed")) != (s0.get("method"), s0.get("seed")):
            raise DatasetError(
                f"{root}: split {split.get('method')!r} seed {split.get('seed')} differs from "
                f"{s0.get('method')!r} seed {s0.get('seed')} of {root0}"
            )
        for sid in [*split["train"], *split["test"]]:
            if sid in owner:
                raise DatasetError(
                    f"{root}: sequence {sid!r} is also in {owner[sid]}, with another split "
                    "(read the shards of one build, or builds of disjoint sources)"
                )
            owner[sid] = root
        train += split["train"]
        test += split["test"]
        pinned += split.get("train_only", [])
        for side in frames:
            frames[side] += int(split.get("frames", {}).get(side, 0))
        sources += [src for src in m.get("sources", []) if src not in sources]
    split = {"method": s0["method"], "seed": s0["seed"], "train": train, "test": test,
             "frames": frames, **({"train_only": pinned} if pinned else {})}  # fmt: skip
    return {"split": split, "sources": sources}


def load_manifest(
    roots: str | os.PathLike[str] | Sequence[str | os.PathLike[str]], *, allow_partial: bool = False
) -> tuple[dict[str, Any], list[tuple[Path, dict[str, Any]]]]:
    """Merge the manifests of one or several dataset folders.

    Returns:
        The merged manifest (config, split, skipped, code of the first) and
        ``(root, record)`` for every sequence, in discovery order of the first manifest that
        lists it.

    Raises:
        DatasetError: no manifest, missing shards, different configs, or builds whose splits
            cannot be read together (another method or seed, a sequence in two builds).
    """
    root_list = [roots] if isinstance(roots, str | os.PathLike) else list(roots)
    if not root_list:
        raise DatasetError("no dataset folder given")
    loaded: list[tuple[Path, dict[str, Any]]] = []
    for r in root_list:
        root = Path(r)
        if not root.is_dir():
            raise DatasetError(f"{root}: not a folder")
        loaded += [(root, m) for m in _manifests_in(root)]
    first = loaded[0][1]
    for root, m in loaded[1:]:
        if m.get("config_hash") != first.get("config_hash"):
            raise DatasetError(f"{root}: built with a different config than {loaded[0][0]}")
    builds: dict[str, list[tuple[Path, dict[str, Any]]]] = {}
    for root, m in loaded:  # the shards of one build share its split
        builds.setdefault(json_dumps(m.get("split"), sort_keys=True), []).append((root, m))
    for members in builds.values():
        _check_shards(members, allow_partial)
    if len(builds) > 1:
        first = {**first, **_merge_builds([members for members in builds.values()])}
    records: dict[str, tuple[Path, dict[str, Any]]] = {}
    skipped: dict[str, dict[str, Any]] = {}
    for root, m in loaded:
        for rec in m["sequences"]:
            records.setdefault(rec["id"], (root, rec))
        for s in m.get("skipped", []):
            skipped.setdefault(s["id"], s)
    order = {sid: k for k, sid in enumerate([*first["split"]["train"], *first["split"]["test"]])}
    ordered = sorted(
        records.values(), key=lambda rr: (order.get(rr[1]["id"], len(order)), rr[1]["id"])
    )
    merged = {**first, "sequences": [rec for _, rec in ordered], "skipped": list(skipped.values())}
    merged["shards"] = [m.get("shard", {"index": 0, "count": 1}) for _, m in loaded]
    merged["totals"] = {
        "sequences": len(ordered),
        "frames": int(sum(rec["frames"] for _, rec in ordered)),
    }
    return merged, ordered
