"""Reading the manifests of one or several dataset builds as one dataset.

Design. A dataset folder holds ``manifest.json``, or the ``manifest.shard-I-of-N.json`` of the
shards of one build written into it (a SLURM array). :func:`load_manifest` reads the manifests
of every folder given, checks that all were built with the same content config
(``config_hash``) and that every shard of a shard set is there, and merges them: the shards of
one build share its split; several builds (``--data A --data B``, e.g. extra training data
beside a benchmark pool) must share the split method and seed and hold disjoint sequences, and
each keeps its own sides. Anything that cannot be read together raises :class:`DatasetError`.

Every manifest is validated before it is used (:func:`validate_manifest`): the keys the readers
need are there with their types, and every sequence's ``file`` is a relative path that stays
inside the dataset folder (no absolute path, no ``..``), so a bad manifest is one
:class:`DatasetError` that names the manifest and the key, never a ``KeyError`` or
``TypeError``. Whether the files match the manifest is :mod:`egopose.data.verify`'s job; a
sequence file found damaged while reading raises :class:`DamagedSequenceError` naming it.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Sequence
from pathlib import Path, PurePosixPath
from typing import Any

from egopose.atomic import json_dumps
from egopose.synthesis import storage

__all__ = ["DamagedSequenceError", "DatasetError", "load_manifest", "validate_manifest"]

_SHARD_MANIFEST = re.compile(r"^manifest\.shard-(\d+)-of-(\d+)\.json$")


class DatasetError(ValueError):
    """A dataset folder that cannot be read (no manifest, a manifest that breaks the schema,
    missing shards, mixed configs)."""


class DamagedSequenceError(DatasetError):
    """A sequence file that is missing, empty, truncated or altered since it was built."""


_HEX = re.compile(r"^[0-9a-f]{64}$")
_INT, _NUM, _STR = "an integer", "a number", "a string"
_LIST, _DICT = "a list", "an object"


def _is(value: Any, kind: str) -> bool:
    if kind == _INT:
        return isinstance(value, int) and not isinstance(value, bool)
    if kind == _NUM:
        return isinstance(value, int | float) and not isinstance(value, bool)
    return isinstance(value, {_STR: str, _LIST: list, _DICT: dict}[kind])


def _need(where: str, obj: dict[str, Any], key: str, kind: str, *, optional: bool = False) -> Any:
    if key not in obj:
        if optional:
            return None
        raise DatasetError(f"{where}: missing key {key!r} ({kind})")
    value = obj[key]
    if not _is(value, kind):
        raise DatasetError(f"{where}.{key} is {value!r:.60} ({type(value).__name__}), want {kind}")
    return value


def _inside(where: str, file: str) -> None:
    """``file`` is a relative POSIX path below the dataset folder."""
    parts = PurePosixPath(file).parts
    if not parts or file.startswith(("/", "\\")) or ":" in parts[0] or ".." in parts:
        raise DatasetError(f"{where}.file {file!r} is not a path inside the dataset folder")


def validate_manifest(m: Any, path: Path) -> dict[str, Any]:
    """``m`` (the parsed ``path``) if it has the keys and types the readers need.

    Raises:
        DatasetError: ``<path>: <key> ...`` for the first key missing or of the wrong type, a
            duplicate sequence id, or a sequence file outside the dataset folder.
    """
    where = str(path)
    if not isinstance(m, dict):
        raise DatasetError(f"{where}: not a JSON object")
    fmt = _need(where, m, "format", _STR, optional=True)
    if fmt is not None and fmt != storage.FORMAT_NAME:
        raise DatasetError(f"{where}: format {fmt!r}, want {storage.FORMAT_NAME!r}")
    version = _need(where, m, "format_version", _INT, optional=True)
    if version is not None and version > storage.FORMAT_VERSION:
        raise DatasetError(
            f"{where}: format_version {version} is newer than {storage.FORMAT_VERSION} "
            "(upgrade egopose)"
        )
    config = _need(where, m, "config", _DICT)
    _need(f"{where}: config", config, "fps", _NUM)
    _need(f"{where}: config", config, "image_size", _INT)
    _need(where, m, "config_hash", _STR)
    _need(where, m, "camera", _DICT)
    for key in ("sources", "skipped"):
        _need(where, m, key, _LIST, optional=True)
    shard = _need(where, m, "shard", _DICT, optional=True)
    if shard is not None:
        _need(f"{where}: shard", shard, "index", _INT)
        _need(f"{where}: shard", shard, "count", _INT)
    split = _need(where, m, "split", _DICT)
    _need(f"{where}: split", split, "method", _STR)
    _need(f"{where}: split", split, "seed", _INT)
    for side in ("train", "test", "train_only"):
        ids = _need(f"{where}: split", split, side, _LIST, optional=side == "train_only")
        if ids is not None and not all(isinstance(i, str) for i in ids):
            raise DatasetError(f"{where}: split.{side} holds a non-string id")
    seen: set[str] = set()
    for k, rec in enumerate(_need(where, m, "sequences", _LIST)):
        at = f"{where}: sequences[{k}]"
        if not isinstance(rec, dict):
            raise DatasetError(f"{at} is {rec!r:.60}, want an object")
        sid = _need(at, rec, "id", _STR)
        if sid in seen:
            raise DatasetError(f"{at}: sequence id {sid!r} is listed twice")
        seen.add(sid)
        for key in ("subject", "source", "config_hash"):
            _need(at, rec, key, _STR)
        frames = _need(at, rec, "frames", _INT)
        if frames < 0:
            raise DatasetError(f"{at}.frames is {frames}, want >= 0")
        _inside(at, _need(at, rec, "file", _STR))
        digest = _need(at, rec, "file_sha256", _STR, optional=True)
        if digest is not None and not _HEX.match(digest):
            raise DatasetError(f"{at}.file_sha256 {digest!r:.60} is not a sha256 hex digest")
        nbytes = _need(at, rec, "file_bytes", _INT, optional=True)
        if nbytes is not None and nbytes < 0:
            raise DatasetError(f"{at}.file_bytes is {nbytes}, want >= 0")
    for k, s in enumerate(m.get("skipped", [])):
        if not isinstance(s, dict) or not isinstance(s.get("id"), str):
            raise DatasetError(f"{where}: skipped[{k}] has no string 'id'")
    return m


def _read_manifest(path: Path) -> dict[str, Any]:
    """One manifest, parsed and validated (:func:`validate_manifest`)."""
    try:
        m = storage.read_json(path)
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        size = path.stat().st_size
        what = "empty (0 bytes)" if size == 0 else f"not valid JSON ({exc})"
        raise DatasetError(f"{path}: {what}") from None
    except RecursionError:
        raise DatasetError(f"{path}: not valid JSON (nested too deeply)") from None
    return validate_manifest(m, path)


def _manifests_in(root: Path) -> list[dict[str, Any]]:
    """``manifest.json`` if present, else every ``manifest.shard-I-of-N.json`` of ``root``."""
    full = root / "manifest.json"
    if full.is_file():
        return [_read_manifest(full)]
    found = [
        _read_manifest(p)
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
