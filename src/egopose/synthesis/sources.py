"""Where synthetic sequences come from: ``--source`` specs, mocap discovery, subjects, seeds.

Design. A build starts from a list of :class:`SequenceSource` records, one per output sequence,
discovered once and in a fixed order from the ``--source`` specs, so that every shard of a
SLURM array (and every rerun) agrees on the same list, the same ids, the same split and the same
per-sequence seeds:

* ``bvh:DIR`` — every ``*.bvh`` under ``DIR``, recursively, sorted by relative path. The subject
  is ``<rig>:<name>`` with ``<rig>`` the detected rig (``cmu``, ``bandai``, ...) and ``<name>``
  the ``subject`` column of a ``MANIFEST.tsv`` next to the files (in the file's folder or one
  above it, up to ``DIR``), else the file's first folder under ``DIR`` (CMU's subject folders:
  ``01/01_01.bvh`` → ``cmu:01``), else ``unknown``. ``MANIFEST.tsv``'s ``sha256`` column, when
  present, is checked against the file.
* ``amc:DIR`` — every ``*.amc`` under ``DIR`` likewise, each on the single ``.asf`` skeleton in
  its folder (a folder of actor sub-folders, each with one ``.asf`` beside its clips: HDM05).
  The subject is ``<rig>:<name>`` as for BVH, where a ``MANIFEST.tsv`` without a ``subject``
  column gives its ``actor`` column (``acclaim:bd``). The ``.asf`` and its sha256 are recorded
  with the sequence (:mod:`egopose.synthesis.mocap_files`).
* ``procedural:N`` — ``N`` procedural sequences (``egopose.motion.generate_sequence``); the
  k-th has subject ``procedural:<k>`` and a duration drawn from its own seed.

Discovery reads only headers (a BVH joint tree and frame count, an AMC's frame count and its
ASF) and resolves the rig, so a file that cannot be parsed or mapped is skipped before any
rendering, with its reason; a file whose motion section turns out broken is skipped later by
the builder.

Variants (:func:`expand_variants`) turn each discovered source into one sequence per *phase*
and *playback speed*, two training augmentations:

* **phases** — a file recorded at ``m`` times the target rate (CMU: 120 fps, ``m = 4`` at 30 fps)
  holds ``m`` interleaved 30 fps sequences; phase ``k`` starts ``k`` file frames later. ``K``
  phases are spread evenly over the ``m`` (``offset_k = k·m // K``: ``K = 2`` of ``m = 4`` gives
  offsets 0 and 2). A source with a non-integer or unit ``m`` (Bandai Namco's 30 fps files),
  and a procedural source (generated at the target rate), has only offset 0; the builder
  records that in the manifest.
* **speeds** — speed ``s`` resamples the motion at ``fps / s`` and labels it ``fps``
  (``s > 1`` plays faster), within :data:`SPEED_RANGE`.

A variant's id is the source's id plus ``@p<offset>`` (offset in file frames, so changing ``K``
keeps the ids of the offsets two settings share) and ``@s<speed>`` (``repr`` of the float), each
left out at its identity value: the plain id is the real-time phase-0 sequence, as without
variants. Base ids never contain ``@``. A variant keeps its source's subject and records the
base id as its ``group``; splits keep a group on one side.

Seeds come from ``np.random.SeedSequence((global seed, *words of sha256(purpose, key)))``: a
function of the global seed and a name only, never of the order, the shard or the time.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from egopose.synthesis.mocap_files import (
    MOCAP_KINDS,
    find_mocap_files,
    probe_mocap_file,
)

__all__ = [
    "MOCAP_KINDS",
    "PROCEDURAL_DURATION_S",
    "SPEED_RANGE",
    "SequenceSource",
    "SkippedSource",
    "SourceSpec",
    "discover_sources",
    "expand_variants",
    "ids_of_sources",
    "parse_source_spec",
    "phase_offsets",
    "seed_sequence",
    "source_name",
    "variant_id",
]

PROCEDURAL_DURATION_S = (20.0, 40.0)
"""Range of procedural sequence durations (uniform per sequence), like the CMU clips' length."""

SPEED_RANGE = (0.5, 2.0)
"""Allowed playback speeds (inclusive): beyond them a walk stops looking like a walk."""

_ID_SAFE = re.compile(r"[^A-Za-z0-9_.-]+")


class SourceSpecError(ValueError):
    """A ``--source`` value that cannot be used (bad syntax, missing folder, no files)."""


@dataclass(frozen=True)
class SourceSpec:
    """One parsed ``--source``: ``kind`` is ``"bvh"`` or ``"amc"`` (``path`` set) or
    ``"procedural"`` (``count`` set)."""

    kind: str
    path: Path | None = None
    count: int = 0

    def __str__(self) -> str:
        return (
            f"{self.kind}:{self.path}" if self.kind in MOCAP_KINDS else f"procedural:{self.count}"
        )


@dataclass(frozen=True)
class SequenceSource:
    """One sequence to synthesise.

    Attributes:
        id: unique, filesystem-safe id (``cmu_mocap-01-01_01``, ``procedural-00003``).
        subject: ``cmu:01``, ``bandai:unknown``, ``acclaim:bd``, ``procedural:3``.
        kind: ``"bvh"``, ``"amc"`` or ``"procedural"``.
        source: the mocap file's path (as given, resolved) or ``procedural:<k>``.
        sha256: the mocap file's sha256 (``""`` for procedural sources).
        rig: the detected rig name (``""`` for procedural sources).
        estimated_frames: frames at the target rate (from the header or the drawn duration),
            before ``--max-frames-per-sequence`` and the stride; used to balance splits and size
            progress bars (:func:`egopose.synthesis.strides.stored_frames`).
        procedural_index: ``k`` of a procedural sequence (-1 otherwise).
        duration_s: a procedural sequence's duration (0 otherwise).
        group: the id of the source this variant comes from (its own id when not a variant;
            empty means the id).
        phase_frames: the phase: the variant starts this many file frames later.
        speed: playback speed (> 1 plays faster).
        source_fps: a mocap file's frame rate (0 for procedural sources).
        source_frames: a mocap file's frames after the rig's leading drop (0 for procedural).
        skeleton: an AMC file's ``.asf`` (``""`` otherwise).
        skeleton_sha256: that ``.asf``'s sha256 (``""`` otherwise).
        stride: keep every ``stride``-th frame of the loaded sequence
            (:mod:`egopose.synthesis.strides`; ``--source-stride``).
    """

    id: str
    subject: str
    kind: str
    source: str
    sha256: str = ""
    rig: str = ""
    estimated_frames: int = 0
    procedural_index: int = -1
    duration_s: float = 0.0
    group: str = ""
    phase_frames: int = 0
    speed: float = 1.0
    source_fps: float = 0.0
    source_frames: int = 0
    skeleton: str = ""
    skeleton_sha256: str = ""
    stride: int = 1

    def __post_init__(self) -> None:
        if not self.group:
            object.__setattr__(self, "group", self.id)

    @property
    def is_variant(self) -> bool:
        """Whether this is a shifted or sped-up copy (not the real-time phase-0 sequence)."""
        return self.phase_frames != 0 or self.speed != 1.0


@dataclass(frozen=True)
class SkippedSource:
    """A file left out, with the reason (recorded in the manifest)."""

    id: str
    source: str
    reason: str
    sha256: str = ""


def parse_source_spec(text: str) -> SourceSpec:
    """Parse ``bvh:DIR``, ``amc:DIR`` or ``procedural:N``.

    Raises:
        SourceSpecError: the syntax is wrong, ``DIR`` is not a folder or ``N`` is not >= 1.
    """
    kind, sep, rest = text.partition(":")
    if not sep or kind not in (*MOCAP_KINDS, "procedural"):
        raise SourceSpecError(f"--source {text!r}: want bvh:DIR, amc:DIR or procedural:N")
    if kind in MOCAP_KINDS:
        if not rest:
            raise SourceSpecError(f"--source {text!r}: {kind}: needs a folder")
        path = Path(rest).expanduser()
        if not path.is_dir():
            raise SourceSpecError(f"--source {text!r}: {path} is not a folder")
        return SourceSpec(kind, path=path.resolve())
    try:
        count = int(rest)
    except ValueError:
        raise SourceSpecError(f"--source {text!r}: N in procedural:N must be an integer") from None
    if count < 1:
        raise SourceSpecError(f"--source {text!r}: N must be >= 1, got {count}")
    return SourceSpec("procedural", count=count)


def source_name(spec: str | SourceSpec) -> str:
    """The short name of a ``--source``: the folder name of ``bvh:DIR`` / ``amc:DIR``,
    ``procedural`` for ``procedural:N`` (what ``--train-only`` and ``--sources`` take).

    Example:
        >>> source_name("bvh:/data/cmu_mocap"), source_name("procedural:8")
        ('cmu_mocap', 'procedural')
    """
    kind, _, rest = str(spec).partition(":")
    return Path(rest).name if kind in MOCAP_KINDS else kind


def ids_of_sources(
    names: Sequence[str], sources: Sequence[str | SourceSpec], records: Sequence[dict]
) -> list[str]:
    """Ids of the ``records`` (manifest records or :class:`SequenceSource` dicts with ``id``,
    ``kind`` and ``source``) that come from the sources named ``names``
    (:func:`source_name`, or the spec text itself).

    Raises:
        ValueError: a name that matches none of ``sources`` (the message lists the known ones).
    """
    specs = [str(s) for s in sources]
    known = {source_name(s): s for s in specs} | {s: s for s in specs}
    unknown = [n for n in names if n not in known]
    if unknown:
        have = ", ".join(sorted({source_name(s) for s in specs}))
        raise ValueError(f"unknown source {unknown[0]!r}: the sources are {have}")
    wanted = {known[n] for n in names}
    out = []
    for rec in records:
        for spec in wanted:
            kind, _, rest = spec.partition(":")
            if rec["kind"] != kind:
                continue
            if kind == "procedural" or Path(rec["source"]).is_relative_to(Path(rest)):
                out.append(rec["id"])
                break
    return out


def seed_sequence(seed: int, purpose: str, key: str) -> np.random.SeedSequence:
    """A seed sequence from the global seed and a name (``("sequence", id)``, ``("subject", s)``).

    The name is hashed (sha256) into four 32-bit words, so seeds are independent of order.
    """
    digest = hashlib.sha256(f"{purpose}\0{key}".encode()).digest()
    words = [int.from_bytes(digest[i : i + 4], "little") for i in range(0, 16, 4)]
    return np.random.SeedSequence([int(seed) & 0xFFFFFFFF, *words])


def _safe_id(text: str) -> str:
    return _ID_SAFE.sub("_", text).strip("_") or "x"


def _file_record(
    kind: str,
    path: Path,
    root: Path,
    fps: float,
    caches: tuple[dict[Path, Any], dict[Path, Any]],
) -> SequenceSource | SkippedSource:
    rel = path.relative_to(root)
    seq_id = _safe_id(f"{root.name}-{rel.with_suffix('').as_posix().replace('/', '-')}")
    sha, probe = probe_mocap_file(path, root, kind, *caches)
    if isinstance(probe, str):
        return SkippedSource(seq_id, str(path), probe, sha)
    return SequenceSource(
        id=seq_id,
        subject=f"{probe.rig}:{probe.subject_name}",
        kind=kind,
        source=str(path),
        sha256=sha,
        rig=probe.rig,
        estimated_frames=_file_frames(probe.kept_frames, probe.source_fps, fps, 0, 1.0),
        source_fps=probe.source_fps,
        source_frames=probe.kept_frames,
        skeleton=probe.skeleton,
        skeleton_sha256=probe.skeleton_sha256,
    )


def _file_frames(kept: int, file_fps: float, fps: float, phase_frames: int, speed: float) -> int:
    """Frames at ``fps`` of ``kept`` file frames read from ``phase_frames`` on at ``speed``."""
    left = max(0, kept - phase_frames)
    frames = int(math.floor(left / file_fps * fps / speed)) if file_fps > 0 else left
    return max(frames, 1)


def discover_sources(
    specs: list[SourceSpec], *, seed: int, fps: float
) -> tuple[list[SequenceSource], list[SkippedSource]]:
    """Every sequence of ``specs`` in a fixed order, and the files skipped with their reasons.

    Args:
        specs: parsed ``--source`` values, in command-line order.
        seed: the global seed (procedural durations are drawn from it).
        fps: the target frame rate (for the frame-count estimates).

    Raises:
        SourceSpecError: a folder without ``*.bvh`` (``*.amc``) files, or two sources giving
            the same id.
    """
    sequences: list[SequenceSource] = []
    skipped: list[SkippedSource] = []
    caches: tuple[dict[Path, Any], dict[Path, Any]] = ({}, {})  # MANIFEST.tsv rows, ASF files
    k_next = 0
    for spec in specs:
        if spec.kind in MOCAP_KINDS:
            folder = spec.path
            assert folder is not None
            files = find_mocap_files(folder, spec.kind)
            if not files:
                raise SourceSpecError(f"--source {spec}: no *.{spec.kind} files under {folder}")
            for path in files:
                record = _file_record(spec.kind, path, folder, fps, caches)
                if isinstance(record, SequenceSource):
                    sequences.append(record)
                else:
                    skipped.append(record)
        else:
            lo, hi = PROCEDURAL_DURATION_S
            for k in range(k_next, k_next + spec.count):
                seq_id = f"procedural-{k:05d}"
                rng = np.random.default_rng(seed_sequence(seed, "duration", seq_id))
                duration_s = float(rng.uniform(lo, hi))
                sequences.append(
                    SequenceSource(
                        id=seq_id,
                        subject=f"procedural:{k}",
                        kind="procedural",
                        source=f"procedural:{k}",
                        estimated_frames=max(1, int(round(duration_s * fps))),
                        procedural_index=k,
                        duration_s=duration_s,
                    )
                )
            k_next += spec.count
    seen: dict[str, str] = {}
    records: list[SequenceSource | SkippedSource] = [*sequences, *skipped]
    for rec in records:
        if rec.id in seen:
            raise SourceSpecError(
                f"sequence id {rec.id!r} comes from both {seen[rec.id]} and {rec.source} "
                "(is a folder given twice?)"
            )
        seen[rec.id] = rec.source
    return sequences, skipped


def phase_offsets(file_fps: float, fps: float, phases: int) -> tuple[int, ...]:
    """The phase offsets (in file frames) of ``phases`` phases of a ``file_fps`` source.

    ``m = file_fps / fps`` must be an integer >= 2 for more than offset 0; ``K = min(phases, m)``
    offsets are spread evenly, ``k·m // K`` for ``k < K``.

    Example:
        >>> phase_offsets(120.0, 30.0, 2), phase_offsets(120.0, 30.0, 9), phase_offsets(30, 30, 4)
        ((0, 2), (0, 1, 2, 3), (0,))
    """
    if phases < 1:
        raise ValueError(f"phases must be >= 1, got {phases}")
    if not (file_fps > 0 and fps > 0):
        return (0,)
    ratio = file_fps / fps
    m = int(round(ratio))
    if m < 2 or abs(ratio - m) > 1e-6 * m:
        return (0,)
    count = min(phases, m)
    return tuple(k * m // count for k in range(count))


def variant_id(base_id: str, phase_frames: int, speed: float) -> str:
    """``base`` + ``@p<offset>`` (when not 0) + ``@s<speed>`` (when not 1; ``repr`` of the float).

    Example:
        >>> variant_id("cmu_mocap-01-01_01", 2, 1.15), variant_id("procedural-00003", 0, 1.0)
        ('cmu_mocap-01-01_01@p2@s1.15', 'procedural-00003')
    """
    out = base_id
    if phase_frames:
        out += f"@p{int(phase_frames)}"
    if speed != 1.0:
        out += f"@s{float(speed)!r}"
    return out


def expand_variants(
    sequences: Sequence[SequenceSource],
    *,
    phases: int = 1,
    speeds: Sequence[float] = (1.0,),
    fps: float = 30.0,
) -> tuple[list[SequenceSource], dict[str, str]]:
    """Every (phase, speed) variant of every source, in a fixed order, and the limited sources.

    Order: the sources' order, then phase offsets ascending, then ``speeds`` in the given order
    (the builder sorts them), so every shard and rerun sees the same list.

    Args:
        sequences: discovered sources (not variants themselves).
        phases: phases wanted per mocap source (:func:`phase_offsets`); procedural ones have one.
        speeds: playback speeds (each in :data:`SPEED_RANGE`, no repeats).
        fps: the target frame rate.

    Returns:
        The variants, and ``{group: reason}`` for each source that got fewer phases than asked
        (empty when ``phases == 1``).

    Raises:
        ValueError: ``phases < 1``, an empty, repeated or out-of-range speed.
    """
    speeds = [float(s) for s in speeds]
    if not speeds:
        raise ValueError("speeds is empty: give at least one playback speed")
    lo, hi = SPEED_RANGE
    for s in speeds:
        if not (math.isfinite(s) and lo <= s <= hi):
            raise ValueError(f"speed {s} is outside [{lo}, {hi}]")
    if len(set(speeds)) != len(speeds):
        raise ValueError(f"speeds {speeds} repeat a value")
    if phases < 1:
        raise ValueError(f"phases must be >= 1, got {phases}")
    out: list[SequenceSource] = []
    limited: dict[str, str] = {}
    for src in sequences:
        if src.is_variant or src.group != src.id:
            raise ValueError(f"{src.id} is a variant already; expand the discovered sources")
        if src.kind in MOCAP_KINDS:
            offsets = phase_offsets(src.source_fps, fps, phases)
            if len(offsets) < phases:
                limited[src.id] = (
                    f"{len(offsets)} of {phases} phases: the file's {src.source_fps:g} fps is "
                    f"{src.source_fps / fps:.4g} x --fps {fps:g}"
                )
        else:
            offsets = (0,)
            if phases > 1:
                limited[src.id] = "1 phase: procedural motion is generated at --fps"
        for k in offsets:
            for s in speeds:
                if src.kind in MOCAP_KINDS:
                    frames = _file_frames(src.source_frames, src.source_fps, fps, k, s)
                else:
                    frames = max(1, int(round(src.duration_s * fps / s)))
                out.append(
                    dataclasses.replace(
                        src,
                        id=variant_id(src.id, k, s),
                        group=src.id,
                        phase_frames=k,
                        speed=s,
                        estimated_frames=frames,
                    )
                )
    return out, limited
