"""The on-disk format of a synthetic dataset (docs/dataset.md): one ``.npz`` per sequence.

Design. A sequence file is an ``.npz`` that ``np.load(path, allow_pickle=False)`` opens: only
numeric arrays, no object arrays, no pickle. Its members are deflated at zlib level 1, except the
JPEG bytes, which are stored (deflate gains 4 % on them at the cost of half the time of a whole
sequence's writing; level 1 costs a quarter of the default level's time; the files are about 7 %
larger than at the default level): :func:`write_sequence`. Per-frame arrays have the frame axis
first. The RGB composites are JPEG bytes concatenated into one ``uint8`` array with an ``int64``
offsets array (frame ``i`` is ``rgb_jpeg[rgb_offsets[i]:rgb_offsets[i+1]]``), the masks are
``np.packbits`` of the flattened ``H·W`` booleans, and the sequence's metadata is a UTF-8 JSON
document stored as a ``uint8`` array (``meta_json``), so the config hash can be read without
touching the big arrays (``np.load`` of an ``.npz`` inflates members lazily).

Writes are atomic: the file is written under a temporary name in the same folder and moved into
place with ``os.replace``, so an interrupted build never leaves a file a reader would accept.
The same holds for the JSON documents (:func:`egopose.atomic.write_json_atomic`), and every
JSON text, ``meta_json`` included, goes through :func:`egopose.atomic.json_dumps` (NaN and inf
as ``null``).
"""

from __future__ import annotations

import io
import json
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from egopose.atomic import atomic_open, json_dumps

__all__ = [
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "SEQUENCE_ARRAYS",
    "decode_jpeg",
    "encode_jpeg",
    "encode_jpeg_bgr",
    "pack_masks",
    "read_json",
    "read_sequence_meta",
    "unpack_masks",
    "write_sequence",
]

FORMAT_NAME = "egopose-synth"
FORMAT_VERSION = 1

SEQUENCE_ARRAYS: dict[str, tuple[str, str]] = {
    # name: (dtype, shape per sequence; N frames, K = 17 keypoints, H x W image)
    "frame_index": ("int32", "(N,) frame number in the loaded sequence (at the dataset fps)"),
    # (a strided sequence, egopose.synthesis.strides, stores every k-th frame: frame_index
    # 0, k, 2k, ...; its mhi keeps all L columns of the loaded sequence, L = meta loaded_frames)
    "keypoints_body_m": ("float32", "(N, K, 3) keypoints in the body-local frame"),
    "keypoints_cam_m": ("float32", "(N, K, 3) keypoints in the camera frame"),
    "f_body": ("float32", "(N, 3) camera forward axis in the body-local frame"),
    "u_body": ("float32", "(N, 3) camera up axis in the body-local frame"),
    "Ts_world_cam": ("float32", "(N, 4, 4) camera pose in the world"),
    "Ts_world_body": ("float32", "(N, 4, 4) body-local frame in the world"),
    "cam_height_m": ("float32", "(N,) camera height above the floor"),
    "g": ("float32", "(N,) camera height / standing camera height"),
    "mhi": ("float32", "(L, 13) motion history columns (row t = column t of the image)"),
    "uv": ("float32", "(N, K, 2) keypoint pixels (NaN where not projectable)"),
    "in_fov": ("bool", "(N, K) keypoint projects validly into the image"),
    "visible": ("bool", "(N, K) in_fov and not occluded in the rendered depth"),
    "hand_uv": ("float32", "(N, 2, 2) left/right hand centre pixels"),
    "hand_in_fov": ("bool", "(N, 2)"),
    "hand_visible": ("bool", "(N, 2)"),
    "mask_bits": ("uint8", "(N, ceil(H*W/8)) np.packbits of the flattened foreground mask"),
    "labels": ("uint8", "(N, H, W) part label per pixel (PART_NAMES index, 0 background)"),
    "rgb_jpeg": ("uint8", "(total bytes,) concatenated JPEG files of the RGB composites"),
    "rgb_offsets": ("int64", "(N + 1,) byte offsets of each frame's JPEG in rgb_jpeg"),
    "meta_json": ("uint8", "(bytes,) UTF-8 JSON: ids, subject, config hash, rig, shape, ..."),
}


def read_json(path: Path) -> dict[str, Any]:
    with open(path, encoding="utf-8") as fh:
        return json.load(fh)


def pack_masks(masks: np.ndarray) -> np.ndarray:
    """``(N, H, W)`` bool → ``(N, ceil(H·W/8))`` uint8 (big-endian bit order, as np.packbits)."""
    masks = np.asarray(masks, dtype=bool)
    return np.packbits(masks.reshape(masks.shape[0], -1), axis=1)


def unpack_masks(bits: np.ndarray, height: int, width: int) -> np.ndarray:
    """Inverse of :func:`pack_masks` for ``(..., ceil(H·W/8))`` → ``(..., H, W)`` bool."""
    bits = np.asarray(bits, dtype=np.uint8)
    flat = np.unpackbits(bits, axis=-1, count=height * width)
    return flat.reshape(*bits.shape[:-1], height, width).astype(bool)


def encode_jpeg(rgb: np.ndarray, quality: int) -> bytes:
    """``(H, W, 3)`` uint8 RGB → JPEG bytes (OpenCV, 4:2:0, given quality)."""
    return encode_jpeg_bgr(np.ascontiguousarray(rgb[..., ::-1]), quality)


def encode_jpeg_bgr(bgr: np.ndarray, quality: int) -> bytes:
    """``(H, W, 3)`` uint8 BGR (OpenCV's order) → the JPEG bytes of :func:`encode_jpeg`."""
    ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise RuntimeError("cv2.imencode failed to encode a JPEG")
    return buf.tobytes()


def decode_jpeg(data: np.ndarray | bytes) -> np.ndarray:
    """JPEG bytes → ``(H, W, 3)`` uint8 RGB."""
    buf = np.frombuffer(data, dtype=np.uint8) if isinstance(data, bytes) else data
    bgr = cv2.imdecode(buf, cv2.IMREAD_COLOR)
    if bgr is None:
        raise ValueError("cv2.imdecode could not decode the JPEG bytes")
    return bgr[..., ::-1]


def write_sequence(path: Path, arrays: Mapping[str, np.ndarray], meta: Mapping[str, Any]) -> None:
    """Write one sequence file atomically (see :data:`SEQUENCE_ARRAYS` for the members).

    Raises:
        ValueError: a member is missing, unexpected, of the wrong dtype, or an object array.
    """
    expected = set(SEQUENCE_ARRAYS) - {"meta_json"}
    if set(arrays) != expected:
        raise ValueError(
            f"sequence arrays: missing {sorted(expected - set(arrays))}, "
            f"unexpected {sorted(set(arrays) - expected)}"
        )
    out: dict[str, np.ndarray] = {}
    for name, array in arrays.items():
        dtype = np.dtype(SEQUENCE_ARRAYS[name][0])
        a = np.asarray(array)
        if a.dtype != dtype:
            raise ValueError(f"sequence array {name!r} has dtype {a.dtype}, want {dtype}")
        out[name] = a
    out["meta_json"] = np.frombuffer(json_dumps(meta, sort_keys=True).encode(), np.uint8)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_open(path, "wb") as fh:
        _write_npz(fh, out)


_STORED_MEMBERS = frozenset({"rgb_jpeg"})
"""Members written without compression (JPEG bytes do not deflate)."""


def _write_npz(fh: Any, arrays: Mapping[str, np.ndarray]) -> None:
    """``arrays`` as the members ``NAME.npy`` of a zip file, as ``np.savez_compressed`` writes
    them but deflated at level 1 and with :data:`_STORED_MEMBERS` stored."""
    with zipfile.ZipFile(fh, "w", allowZip64=True) as zf:
        for name, array in arrays.items():
            buf = io.BytesIO()
            np.lib.format.write_array(buf, np.asanyarray(array), allow_pickle=False)
            stored = name in _STORED_MEMBERS
            zf.writestr(
                zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0)),
                buf.getbuffer(),
                compress_type=zipfile.ZIP_STORED if stored else zipfile.ZIP_DEFLATED,
                compresslevel=None if stored else 1,
            )


def read_sequence_meta(path: Path) -> dict[str, Any] | None:
    """The ``meta_json`` of a sequence file, or ``None`` when it is missing or unreadable."""
    try:
        with np.load(path, allow_pickle=False) as npz:
            return json.loads(npz["meta_json"].tobytes().decode("utf-8"))
    except (OSError, KeyError, ValueError, EOFError, zipfile.BadZipFile):
        return None
