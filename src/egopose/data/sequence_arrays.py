"""The arrays of one sequence file (docs/dataset.md), inflated lazily member by member.

Design. A sequence file is a compressed ``.npz`` opened with ``allow_pickle=False`` (nothing is
unpickled); a member is inflated the first time it is asked for and kept. The metadata
(``meta_json``) is read on opening; masks are unpacked and JPEG frames decoded per frame
(:mod:`egopose.synthesis.storage`).

A file that cannot be read as one (missing, empty, truncated, a flipped byte that fails a
member's CRC-32, a member of the wrong shape) raises
:class:`~egopose.data.manifest.DamagedSequenceError` naming the file and what is wrong, on
opening or on the first read of the member concerned; never numpy's ``EOFError`` (which the
command line would take for a user's abort) or a bare ``BadZipFile``.
"""

from __future__ import annotations

import json
import zipfile
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from egopose.data.manifest import DamagedSequenceError
from egopose.features import mhi_windows
from egopose.synthesis import storage
from egopose.synthesis.integrity import MEMBER_SHAPES

__all__ = ["SequenceArrays"]

_READ_ERRORS = (OSError, EOFError, ValueError, KeyError, zipfile.BadZipFile, zlib.error)
_HINT = "run 'egopose check --data DATASET'; 'egopose synth' again rebuilds it"


def _damaged(path: Path, what: str) -> DamagedSequenceError:
    return DamagedSequenceError(f"{path}: damaged sequence file: {what} ({_HINT})")


def _reason(exc: BaseException) -> str:
    if isinstance(exc, EOFError):
        return f"ends early ({exc or 'no data'})"
    text = str(exc).strip("'\"") or type(exc).__name__
    return f"{type(exc).__name__}: {text}" if isinstance(exc, KeyError) else text


class SequenceArrays:
    """The arrays of one sequence file, inflated lazily member by member."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise _damaged(self.path, "missing")
        if self.path.stat().st_size == 0:
            raise _damaged(self.path, "empty file (0 bytes)")
        try:
            self._npz = np.load(self.path, allow_pickle=False)
        except _READ_ERRORS as exc:
            raise _damaged(self.path, f"not a readable .npz ({_reason(exc)})") from None
        try:
            self.meta: dict[str, Any] = json.loads(self._npz["meta_json"].tobytes().decode("utf-8"))
            self.height, self.width = (int(v) for v in self.meta["image_size"])
            int(self.meta["num_frames"])
        except (*_READ_ERRORS, TypeError) as exc:
            self._npz.close()
            raise _damaged(self.path, f"meta_json unreadable ({_reason(exc)})") from None
        self._arrays: dict[str, np.ndarray] = {}

    @property
    def num_frames(self) -> int:
        return int(self.meta["num_frames"])

    @property
    def loaded_frames(self) -> int:
        """Frames of the loaded sequence before the stride (the rows of ``mhi``;
        :mod:`egopose.synthesis.strides`): ``num_frames`` for an unstrided sequence."""
        return int(self.meta.get("loaded_frames", self.num_frames))

    def frame_mhi(self) -> np.ndarray:
        """``(N, 13)`` the motion history column of every stored frame (``mhi`` at
        ``frame_index``)."""
        mhi = self["mhi"]
        return mhi if self.loaded_frames == self.num_frames else mhi[self._frame_rows()]

    def motion_windows(self, window: int) -> np.ndarray:
        """``(N, 13, window)`` float32 motion history windows of the stored frames, each the
        ``window`` full-rate columns ending at the frame's ``frame_index``
        (:func:`egopose.features.mhi_windows`; the one rule for every reader)."""
        windows = mhi_windows(self["mhi"].T.astype(np.float64), window).astype(np.float32)
        return windows if self.loaded_frames == self.num_frames else windows[self._frame_rows()]

    def _frame_rows(self) -> np.ndarray:
        rows = np.asarray(self["frame_index"], np.int64)
        if rows.size and (rows.min() < 0 or rows.max() >= self.loaded_frames):
            raise _damaged(
                self.path,
                f"frame_index runs {rows.min()}..{rows.max()}, outside the {self.loaded_frames} "
                "loaded frames",
            )
        return rows

    def __getitem__(self, name: str) -> np.ndarray:
        if name not in self._arrays:
            if name not in storage.SEQUENCE_ARRAYS:
                raise KeyError(f"no array {name!r} in a sequence file")
            try:
                array = self._npz[name]
            except _READ_ERRORS as exc:
                raise _damaged(self.path, f"array {name!r}: {_reason(exc)}") from None
            lead = MEMBER_SHAPES[name][0]
            want = {"N": self.num_frames, "N1": self.num_frames + 1, "L": self.loaded_frames}.get(
                str(lead)
            )
            if want is not None and (array.ndim == 0 or array.shape[0] != want):
                raise _damaged(
                    self.path, f"array {name!r} has shape {array.shape}, want {want} rows"
                )
            self._arrays[name] = array
        return self._arrays[name]

    def mask(self, frame: int | slice) -> np.ndarray:
        return storage.unpack_masks(self["mask_bits"][frame], self.height, self.width)

    def rgb(self, frame: int) -> np.ndarray:
        offsets = self["rgb_offsets"]
        return storage.decode_jpeg(self["rgb_jpeg"][offsets[frame] : offsets[frame + 1]])

    def close(self) -> None:
        self._npz.close()
