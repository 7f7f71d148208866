"""The synthetic dataset builder behind ``egopose synth`` (paper 3.2.2, 3.5; docs/dataset.md).

Design. A build is three steps:

1. **Discover** (:mod:`egopose.synthesis.sources`): the ``--source`` specs become one ordered
   list of sequences with ids, subjects and frame estimates; unreadable BVH files are skipped
   with their reasons. The split (:mod:`egopose.synthesis.splits`) is fixed here, over the
   whole list, so every shard writes the same one. Each source first becomes its phase and
   playback-speed variants (``--phases``, ``--speeds``;
   :func:`~egopose.synthesis.sources.expand_variants`), sequences of their own that share the
   source's subject and record its id as their ``group``; the split keeps a group together.
2. **Synthesise** each sequence of this shard (index ``% N == I``), in-process or in a spawn
   pool of ``--workers`` processes (:mod:`egopose.synthesis.workers`): load the body, attach
   the head camera, and per frame render the self-view, shade it, paste it on a background,
   augment it and test the keypoints against the rendered depth
   (:func:`~egopose.synthesis.sequence.synthesize_sequence`, with the functions of a
   :class:`~egopose.synthesis.backend.SynthBackend`); a source given a stride
   (``--source-stride NAME=K``, train-only sources only) keeps every ``K``-th frame of the
   loaded sequence (:mod:`egopose.synthesis.strides`). The arrays go into
   ``sequences/<id>.npz`` (:mod:`egopose.synthesis.storage`), atomically.
3. **Record** ``manifest.json`` (``manifest.shard-I-of-N.json`` for a shard) and
   ``splits.json``, atomically (:mod:`egopose.synthesis.provenance`). The manifest's
   ``window_padding`` counts, per source, the frames whose motion window (the default
   30-frame window) starts before their clip and the clips shorter than the window: those
   frames are kept and padded by the standing-still rule
   (:mod:`egopose.features.motion_history`), never dropped.

Determinism: every random draw comes from ``SeedSequence(global seed, name)`` streams
(:func:`~egopose.synthesis.sources.seed_sequence`): the body shape and the mount jitter from
the subject, the appearance, shading, backgrounds and augmentation from the sequence id (a
variant's own id: variants get new appearances and backgrounds), a procedural motion from the
group, so the output does not depend on the order, the shard or the number of workers (workers
use one torch thread each, the in-process path too, so float reductions are the same).

Resume: a sequence whose file exists and whose recorded ``config_hash`` (the content config,
the sequence id, the source file's sha256 and, for a variant, its phase and speed) matches is
not rebuilt, provided the file is undamaged: its sha256 equals the ``file_sha256`` this shard's
previous manifest records for it (without one: a file of an interrupted run, or of a build made
before hashes were recorded, its structure and every member's CRC-32 are checked,
:mod:`egopose.synthesis.integrity`); a damaged file is rebuilt and reported in
:attr:`BuildReport.damaged`.

Failures while writing (disk full) raise :class:`SynthError` naming the file; every file is
written atomically, so the previous sequence files and manifest stay as they were.

``phases`` and ``speeds`` choose *which* sequences exist, not what any one holds, so they are
left out of the content config: changing them builds only the new variants.

Geometry follows docs/conventions.md: keypoints in the body-local frame, ``f``/``u`` the camera's
axes in that frame, ``T_world_cam`` in the OpenCV camera convention, pixel centres at integers.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from egopose.atomic import write_json_atomic
from egopose.features.motion_history import MotionHistoryConfig, padded_window_frames
from egopose.synthesis import storage
from egopose.synthesis.backend import SynthBackend, default_backend
from egopose.synthesis.config import SynthConfig
from egopose.synthesis.provenance import (
    code_version,
    content_config,
    json_sha256,
    manifest_name,
    sequence_config_hash,
)
from egopose.synthesis.sources import (
    SourceSpec,
    SourceSpecError,
    discover_sources,
    expand_variants,
    ids_of_sources,
    parse_source_spec,
    source_name,
)
from egopose.synthesis.splits import SPLIT_METHODS, make_split
from egopose.synthesis.strides import apply_strides, stored_frames, stride_frames
from egopose.synthesis.workers import SequenceTask, iter_results

__all__ = ["BuildReport", "SynthError", "build_dataset", "parse_shard", "window_padding"]


class SynthError(RuntimeError):
    """A build that cannot go on (a skipped file under ``--strict``, a bad argument)."""


@dataclass(frozen=True)
class BuildReport:
    """What a build did. ``built`` + ``reused`` = sequences written or kept this run;
    ``phases_limited`` maps each source that has fewer phases than asked to the reason."""

    out_dir: Path
    manifest_path: Path
    sequences: int
    frames: int
    built: int
    reused: int
    skipped: tuple[dict[str, str], ...]
    seconds: float
    phases_limited: dict[str, str] = dataclasses.field(default_factory=dict)
    damaged: tuple[dict[str, str], ...] = ()
    """``{"id", "file", "problem"}`` of every reused-candidate file found damaged and rebuilt."""
    window_padding: dict[str, Any] = dataclasses.field(default_factory=dict)
    """The manifest's ``window_padding`` (:func:`window_padding`)."""


def window_padding(
    records: Sequence[dict[str, Any]], specs: Sequence[SourceSpec], window: int | None = None
) -> dict[str, Any]:
    """``{"window", "by_source": {name: {"sequences", "frames", "padded_frames",
    "shorter_than_window"}}}``: per source (:func:`~egopose.synthesis.sources.source_name`), the
    frames of ``records`` whose ``window``-frame motion window (default: the
    :class:`~egopose.features.motion_history.MotionHistoryConfig` default, 30) starts before
    their clip (:func:`~egopose.features.motion_history.padded_window_frames`), and the clips
    shorter than the window. A strided sequence's windows are cut at the full rate, so its
    padded frames are the stored frames ``j·k < window - 1`` and it is short when its loaded
    sequence is (``loaded_frames``)."""
    window = MotionHistoryConfig().window if window is None else window
    by_source: dict[str, dict[str, int]] = {}
    for spec in specs:
        ids = set(ids_of_sources([str(spec)], specs, records))
        mine = [r for r in records if r["id"] in ids]
        row = by_source.setdefault(
            source_name(spec),
            {"sequences": 0, "frames": 0, "padded_frames": 0, "shorter_than_window": 0},
        )
        for r in mine:
            n, k = int(r["frames"]), int(r.get("stride", 1))
            loaded = int(r.get("loaded_frames", n))
            row["sequences"] += 1
            row["frames"] += n
            # Stored frames j·k whose full-rate window starts before the clip (j·k < window-1).
            row["padded_frames"] += stride_frames(padded_window_frames(loaded, window), k)
            row["shorter_than_window"] += loaded < window
    return {"window": window, "by_source": by_source}


def _recorded_hashes(manifest_path: Path) -> dict[str, tuple[str, str]]:
    """``id -> (config_hash, file_sha256)`` of the previous manifest at ``manifest_path``
    (empty when it is missing, unreadable or records no hashes: the files are then checked by
    structure and CRC instead)."""
    try:
        previous = storage.read_json(manifest_path)
        records = previous["sequences"]
        return {
            r["id"]: (r["config_hash"], r["file_sha256"])
            for r in records
            if isinstance(r, dict) and isinstance(r.get("file_sha256"), str)
        }
    except (OSError, ValueError, KeyError, TypeError):
        return {}


_INTACT = "the previous files are intact; free some space and rerun: finished sequences are kept"


def parse_shard(text: str) -> tuple[int, int]:
    """``"I/N"`` → ``(I, N)`` with ``0 <= I < N``.

    Raises:
        ValueError: naming the bad value.
    """
    i_text, sep, n_text = text.partition("/")
    try:
        if not sep:
            raise ValueError
        index, count = int(i_text), int(n_text)
    except ValueError:
        raise ValueError(f"--shard {text!r}: want I/N with integers, e.g. 0/4") from None
    if count < 1 or not 0 <= index < count:
        raise ValueError(f"--shard {text!r}: want 0 <= I < N (0-based I), got I={index}, N={count}")
    return index, count


def build_dataset(
    sources: Sequence[str | SourceSpec],
    out_dir: str | os.PathLike[str],
    config: SynthConfig | None = None,
    *,
    split: str = "paper",
    train_only: Sequence[str] = (),
    test_subjects: Sequence[str] = (),
    source_strides: Mapping[str, int] | None = None,
    shard: tuple[int, int] = (0, 1),
    workers: int = 1,
    strict: bool = False,
    progress: bool = True,
    backend: SynthBackend | None = None,
) -> BuildReport:
    """Build (or resume) a synthetic dataset in ``out_dir`` (layout: docs/dataset.md).

    Args:
        sources: ``bvh:DIR`` / ``amc:DIR`` / ``procedural:N`` specs (strings or parsed).
        out_dir: the dataset folder (created).
        config: the content config (default :class:`SynthConfig()`).
        split: ``"paper"`` or ``"by-subject"``.
        train_only: sources (:func:`~egopose.synthesis.sources.source_name`, e.g.
            ``bandai_namco_1``) whose sequences are extra training data only: always on the train
            side, and the split is made over the other sources.
        test_subjects: with ``split="by-subject"``, the subjects of the test side (``cmu:06``,
            ``acclaim:dg``) instead of a frame-balanced choice (:func:`make_split`).
        source_strides: source name → stride: keep every k-th frame of that source's sequences
            (``--source-stride``; only train-only sources; :mod:`egopose.synthesis.strides`).
        shard: ``(I, N)``: build only sequences whose discovery index ``% N == I``.
        workers: processes (spawn); 1 builds in-process.
        strict: fail on the first skipped file instead of recording it.
        progress: show a tqdm bar (frames/s, ETA) on stderr.
        backend: renderer/appearance functions (default :func:`default_backend`).

    Returns:
        A :class:`BuildReport`.

    Raises:
        SynthError: bad arguments (before any work), or a skipped file under ``strict``.
    """
    import time

    from tqdm import tqdm

    t0 = time.perf_counter()
    config = SynthConfig() if config is None else config
    if split not in SPLIT_METHODS:
        raise SynthError(f"--split {split!r}: want one of {', '.join(SPLIT_METHODS)}")
    index, count = shard
    if count < 1 or not 0 <= index < count:
        raise SynthError(f"shard {index}/{count}: want 0 <= I < N")
    if workers < 1:
        raise SynthError(f"--workers must be >= 1, got {workers}")
    if not sources:
        raise SynthError("give at least one --source (bvh:DIR, amc:DIR or procedural:N)")
    if config.backgrounds_dir is not None and not Path(config.backgrounds_dir).is_dir():
        raise SynthError(f"--backgrounds {config.backgrounds_dir}: not a folder")
    try:
        specs = [s if isinstance(s, SourceSpec) else parse_source_spec(s) for s in sources]
        bases, skipped = discover_sources(specs, seed=config.seed, fps=config.fps)
        sequences, limited = expand_variants(
            bases, phases=config.phases, speeds=config.speeds, fps=config.fps
        )
    except (SourceSpecError, ValueError) as exc:
        raise SynthError(str(exc)) from None
    if strict and skipped:
        raise SynthError(f"--strict: {skipped[0].source}: {skipped[0].reason}")
    if not sequences:
        raise SynthError(
            "no usable sequences: " + "; ".join(f"{s.source}: {s.reason}" for s in skipped)
        )
    backend = default_backend() if backend is None else backend
    try:
        pinned = ids_of_sources(list(train_only), specs, [dataclasses.asdict(s) for s in sequences])
    except ValueError as exc:
        raise SynthError(f"--train-only: {exc}") from None
    strides = dict(source_strides or {})
    try:
        sequences = apply_strides(sequences, strides, specs, list(train_only))
    except ValueError as exc:
        text = str(exc) if "--source-stride" in str(exc) else f"--source-stride: {exc}"
        raise SynthError(text) from None
    cap = config.max_frames_per_sequence
    try:
        the_split = make_split(
            split,
            [s.id for s in sequences],
            subjects={s.id: s.subject for s in sequences},
            groups={s.id: s.group for s in sequences},
            frames={s.id: stored_frames(s, cap) for s in sequences},
            seed=config.seed,
            train_only=pinned,
            test_subjects=test_subjects,
        )
    except ValueError as exc:
        raise SynthError(str(exc)) from None

    out = Path(out_dir)
    seq_dir = out / "sequences"
    seq_dir.mkdir(parents=True, exist_ok=True)
    if count == 1:
        # An unsharded run owns the folder: drop temporaries an interrupted run left behind
        # (sharded runs may share the folder with running shards, so they leave them).
        # (``egopose.atomic`` names them ``.<name>.<random>.tmp``.)
        stale = [*seq_dir.glob(".*.npz.*tmp"), *out.glob(f".{manifest_name(shard)}.*.tmp")]
        for path in [*stale, *out.glob(".splits.json.*.tmp")]:
            path.unlink(missing_ok=True)
    content = content_config(config, backend)
    mine = [s for i, s in enumerate(sequences) if i % count == index]
    manifest_path = out / manifest_name(shard)
    recorded = _recorded_hashes(manifest_path)
    tasks = []
    for s in mine:
        config_hash = sequence_config_hash(content, s)
        hash_then, file_sha256 = recorded.get(s.id, (None, None))
        file_sha256 = file_sha256 if hash_then == config_hash else None
        tasks.append(
            SequenceTask(s, config, backend, seq_dir / f"{s.id}.npz", config_hash, file_sha256)
        )
    records: list[dict[str, Any]] = []
    late_skips: list[dict[str, str]] = []
    damaged: list[dict[str, str]] = []
    built = reused = 0
    total = sum(stored_frames(s, cap) for s in mine)
    with tqdm(
        total=total, unit="frame", desc="synth", disable=not progress, dynamic_ncols=True
    ) as bar:
        cost = [stored_frames(t.src, cap) for t in tasks]

        def stops(result: dict[str, Any]) -> bool:  # what the loop below raises on
            return "write_error" in result or (strict and "skipped" in result)

        for task, result in iter_results(tasks, workers, bar, cost, stops):
            if "skipped" in result:
                if strict:
                    raise SynthError(f"--strict: {result['source']}: {result['skipped']}")
                late_skips.append(
                    {"id": result["id"], "source": result["source"], "reason": result["skipped"]}
                )
                continue
            if "write_error" in result:
                raise SynthError(f"{result['write_error']} ({_INTACT})")
            if "damaged" in result:
                damaged.append(
                    {"id": task.src.id, "file": str(task.path), "problem": result.pop("damaged")}
                )
            if result.pop("reused"):
                reused += 1
            else:
                built += 1
            records.append(result)
            bar.set_postfix_str(task.src.id, refresh=False)

    all_skipped = [dataclasses.asdict(s) for s in skipped] + late_skips
    total_frames = int(sum(r["frames"] for r in records))
    padding = window_padding(records, specs)
    manifest = {
        "format": storage.FORMAT_NAME,
        "format_version": storage.FORMAT_VERSION,
        "config": config.to_dict(),
        "content": content,
        "config_hash": json_sha256(content),
        "seed": config.seed,
        "code": code_version(),
        "camera": config.camera().to_dict(),
        "sources": [str(s) for s in specs],
        "source_strides": {name: k for name, k in strides.items() if k != 1},
        "source_files": {
            **{s.source: s.sha256 for s in sequences if s.kind != "procedural"},
            **{s.skeleton: s.skeleton_sha256 for s in sequences if s.skeleton},
            **{s.source: s.sha256 for s in skipped},
        },
        "shard": {"index": index, "count": count},
        "num_discovered": len(sequences),
        "variants": {
            "phases": config.phases,
            "speeds": list(config.speeds),
            "groups": len({s.group for s in sequences}),
            "phases_limited": limited,
        },
        "sequences": records,
        "skipped": all_skipped,
        "split": the_split.to_dict(),
        "totals": {"sequences": len(records), "frames": total_frames},
        "window_padding": padding,
    }
    for path, data in ((out / "splits.json", the_split.to_dict()), (manifest_path, manifest)):
        try:
            write_json_atomic(path, data)
        except OSError as exc:
            reason = exc.strerror or str(exc)
            raise SynthError(f"{path}: could not write: {reason} ({_INTACT})") from exc
    return BuildReport(
        out_dir=out,
        manifest_path=manifest_path,
        sequences=len(records),
        frames=total_frames,
        built=built,
        reused=reused,
        skipped=tuple(all_skipped),
        seconds=time.perf_counter() - t0,
        phases_limited=limited,
        damaged=tuple(damaged),
        window_padding=padding,
    )
