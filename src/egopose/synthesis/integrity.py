"""Whether a sequence file is the one its manifest record describes: hash, members, shapes.

Design. A sequence file (:mod:`egopose.synthesis.storage`) is checked in three steps, cheapest
first, and every problem is a sentence that names what is wrong (never an exception):

1. **Bytes**: the file exists, has the recorded size (``file_bytes``) and the recorded sha256
   (``file_sha256``, written at build time by :func:`file_digest`). A file whose hash matches is
   byte for byte what the build wrote.
2. **Structure**: the zip opens, holds exactly the members of
   :data:`~egopose.synthesis.storage.SEQUENCE_ARRAYS`, each ``.npy`` header has the member's
   dtype and a shape that fits the frame count ``N``, ``K`` keypoints and the ``H x W`` image
   (:data:`MEMBER_SHAPES`; only the headers are inflated), and ``meta_json`` agrees with the
   record (frame count, config hash).
3. **CRC** (``deep=True``, or when no hash is recorded: datasets written before hashes existed):
   every member is inflated and its zip CRC-32 checked, so a flipped byte is still found.

:func:`check_sequence_file` returns a :class:`SequenceCheck` (``ok``, ``problems``, the digest,
``notes`` such as "no hash recorded"). ``egopose synth`` uses it to decide what a resumed build
may reuse, ``egopose check`` and the readers (``egopose.data``) to name damaged sequences.
"""

from __future__ import annotations

import hashlib
import json
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from egopose.skeleton.keypoints import KEYPOINTS
from egopose.synthesis import storage

__all__ = ["MEMBER_SHAPES", "SequenceCheck", "check_sequence_file", "file_digest"]

_CHUNK = 1 << 20

MEMBER_SHAPES: dict[str, tuple[str | int, ...]] = {
    # per member: its shape in symbols (N frames, K keypoints, H x W image, P packed mask bytes,
    # N1 = N + 1, L the loaded sequence's frames before the stride, meta_json's loaded_frames,
    # N when not recorded; "B" any length)
    "frame_index": ("N",),
    "keypoints_body_m": ("N", "K", 3),
    "keypoints_cam_m": ("N", "K", 3),
    "f_body": ("N", 3),
    "u_body": ("N", 3),
    "Ts_world_cam": ("N", 4, 4),
    "Ts_world_body": ("N", 4, 4),
    "cam_height_m": ("N",),
    "g": ("N",),
    "mhi": ("L", 13),
    "uv": ("N", "K", 2),
    "in_fov": ("N", "K"),
    "visible": ("N", "K"),
    "hand_uv": ("N", 2, 2),
    "hand_in_fov": ("N", 2),
    "hand_visible": ("N", 2),
    "mask_bits": ("N", "P"),
    "labels": ("N", "H", "W"),
    "rgb_jpeg": ("B",),
    "rgb_offsets": ("N1",),
    "meta_json": ("B",),
}
"""The shape of every member of a sequence file, in symbols (docs/dataset.md)."""


@dataclass(frozen=True)
class SequenceCheck:
    """What :func:`check_sequence_file` found: ``problems`` empty means the file is usable."""

    path: Path
    problems: tuple[str, ...] = ()
    notes: tuple[str, ...] = ()
    sha256: str | None = None
    nbytes: int | None = None
    frames: int | None = None
    meta: dict[str, object] | None = field(default=None, compare=False, repr=False)

    @property
    def ok(self) -> bool:
        return not self.problems


def file_digest(path: Path) -> tuple[str, int]:
    """``(sha256 hex, size in bytes)`` of a file, read in 1 MiB chunks."""
    h = hashlib.sha256()
    n = 0
    with open(path, "rb") as fh:
        while chunk := fh.read(_CHUNK):
            h.update(chunk)
            n += len(chunk)
    return h.hexdigest(), n


def _expected_shape(
    name: str, frames: int, size: tuple[int, int] | None, loaded: int | None = None
) -> tuple[int | None, ...]:
    h, w = size if size is not None else (None, None)
    sym: dict[str, int | None] = {
        "N": frames,
        "N1": frames + 1,
        "L": frames if loaded is None else loaded,
        "K": len(KEYPOINTS),
        "H": h,
        "W": w,
        "P": None if h is None or w is None else -(-h * w // 8),
        "B": None,
    }
    return tuple(sym[d] if isinstance(d, str) else d for d in MEMBER_SHAPES[name])


def _header(zf: zipfile.ZipFile, member: str) -> tuple[np.dtype, tuple[int, ...]]:
    with zf.open(member) as fh:
        version = np.lib.format.read_magic(fh)
        if version == (1, 0):
            shape, _, dtype = np.lib.format.read_array_header_1_0(fh)
        else:
            shape, _, dtype = np.lib.format.read_array_header_2_0(fh)
    return dtype, tuple(shape)


def _structure(
    zf: zipfile.ZipFile, frames: int | None, size: tuple[int, int] | None
) -> tuple[list[str], dict[str, object] | None, int | None]:
    """Problems of the members, the parsed ``meta_json`` and its frame count."""
    names = {n.removesuffix(".npy") for n in zf.namelist()}
    missing = sorted(set(storage.SEQUENCE_ARRAYS) - names)
    extra = sorted(names - set(storage.SEQUENCE_ARRAYS))
    problems = [f"missing arrays {missing}"] if missing else []
    problems += [f"unexpected arrays {extra}"] if extra else []
    meta: dict[str, object] | None = None
    if "meta_json" in names:
        with zf.open("meta_json.npy") as fh:
            raw = np.lib.format.read_array(fh, allow_pickle=False)
        try:
            meta = json.loads(raw.tobytes().decode("utf-8"))
        except (UnicodeDecodeError, ValueError) as exc:
            problems.append(f"meta_json is not JSON ({exc})")
        if meta is not None and not isinstance(meta, dict):
            problems.append("meta_json is not a JSON object")
            meta = None
    meta_frames: int | None = None
    if meta is not None:
        value = meta.get("num_frames")
        if isinstance(value, int):
            meta_frames = value
        else:
            problems.append(f"meta_json num_frames is {value!r}, want an integer")
    if frames is not None and meta_frames is not None and meta_frames != frames:
        problems.append(f"holds {meta_frames} frames, the manifest says {frames}")
    n = frames if frames is not None else meta_frames
    loaded = meta.get("loaded_frames") if meta is not None else None
    if loaded is not None and not (isinstance(loaded, int) and n is not None and loaded >= n):
        problems.append(f"meta_json loaded_frames is {loaded!r}, want an integer >= {n}")
        loaded = None
    meta_size = meta.get("image_size") if meta is not None else None
    if size is None and isinstance(meta_size, list) and len(meta_size) >= 2:
        size = (int(meta_size[0]), int(meta_size[1]))
    for name in sorted(set(storage.SEQUENCE_ARRAYS) & names):
        try:
            dtype, shape = _header(zf, f"{name}.npy")
        except (zipfile.BadZipFile, zlib.error, EOFError, ValueError) as exc:
            problems.append(f"array {name!r} is corrupt ({exc})")
            continue
        want_dtype = np.dtype(storage.SEQUENCE_ARRAYS[name][0])
        if dtype != want_dtype:
            problems.append(f"array {name!r} has dtype {dtype}, want {want_dtype}")
        if n is None:
            continue
        want = _expected_shape(name, n, size, loaded)
        if len(shape) != len(want) or any(
            w is not None and s != w for s, w in zip(shape, want, strict=True)
        ):
            shown = tuple("?" if w is None else w for w in want)
            problems.append(f"array {name!r} has shape {shape}, want {shown}")
    return problems, meta, meta_frames


def _inflate_all(zf: zipfile.ZipFile) -> list[str]:
    """Inflate every member, checking its CRC-32: the first member that fails, if any."""
    for info in zf.infolist():
        try:
            with zf.open(info) as fh:
                while fh.read(_CHUNK):
                    pass
        except (zipfile.BadZipFile, zlib.error, EOFError) as exc:
            return [f"array {info.filename.removesuffix('.npy')!r} is corrupt ({exc})"]
    return []


def check_sequence_file(
    path: Path,
    *,
    frames: int | None = None,
    sha256: str | None = None,
    nbytes: int | None = None,
    config_hash: str | None = None,
    image_size: tuple[int, int] | None = None,
    deep: bool = False,
) -> SequenceCheck:
    """Check a sequence file against what its manifest record says (``None``: not recorded).

    Args:
        path: the ``.npz``.
        frames: the record's frame count.
        sha256: the record's ``file_sha256``; a mismatch is a problem, ``None`` a note.
        nbytes: the record's ``file_bytes``.
        config_hash: the record's ``config_hash`` (must equal ``meta_json.config_hash``).
        image_size: ``(H, W)``; default the file's own ``meta_json.image_size``.
        deep: inflate every member and check its CRC even when the hash matched.

    Returns:
        A :class:`SequenceCheck`; ``ok`` when no problem was found.
    """
    path = Path(path)
    if not path.is_file():
        return SequenceCheck(path, ("missing",))
    digest, size = file_digest(path)
    notes: list[str] = []

    def found(
        problems: tuple[str, ...],
        notes: tuple[str, ...] = (),
        frames: int | None = None,
        meta: dict[str, object] | None = None,
    ) -> SequenceCheck:
        return SequenceCheck(path, problems, notes, digest, size, frames, meta)

    if size == 0:
        return found(("empty file (0 bytes)",))
    if nbytes is not None and size != nbytes:
        return found((f"{size} bytes, the manifest says {nbytes} (truncated or replaced)",))
    if sha256 is None:
        notes.append("no hash recorded")
    elif digest != sha256:
        return found((f"sha256 {digest[:12]}… differs from the manifest's {sha256[:12]}…",))
    try:
        with zipfile.ZipFile(path) as zf:
            problems, meta, meta_frames = _structure(zf, frames, image_size)
            if not problems and (deep or sha256 is None):
                problems += _inflate_all(zf)
    except (zipfile.BadZipFile, zlib.error, EOFError, OSError, ValueError) as exc:
        return found((f"not a readable .npz ({exc})",), notes=tuple(notes))
    if config_hash is not None and meta is not None and meta.get("config_hash") != config_hash:
        problems.append("config hash differs from the manifest's record")
    return found(tuple(problems), notes=tuple(notes), frames=meta_frames, meta=meta)
