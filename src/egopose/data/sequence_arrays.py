"""The arrays of one sequence file (docs/dataset.md), inflated lazily member by member.

Design. A sequence file is a compressed ``.npz`` opened with ``allow_pickle=False`` (nothing is
unpickled); a member is inflated the first time it is asked for and kept. The metadata
(``meta_json``) is read on opening; masks are unpacked and JPEG frames decoded per frame
(:mod:`egopose.synthesis.storage`).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from egopose.synthesis import storage

__all__ = ["SequenceArrays"]


class SequenceArrays:
    """The arrays of one sequence file, inflated lazily member by member."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self._npz = np.load(self.path, allow_pickle=False)
        self.meta: dict[str, Any] = json.loads(self._npz["meta_json"].tobytes().decode("utf-8"))
        self.height, self.width = (int(v) for v in self.meta["image_size"])
        self._arrays: dict[str, np.ndarray] = {}

    @property
    def num_frames(self) -> int:
        return int(self.meta["num_frames"])

    def __getitem__(self, name: str) -> np.ndarray:
        if name not in self._arrays:
            if name not in storage.SEQUENCE_ARRAYS:
                raise KeyError(f"no array {name!r} in a sequence file")
            self._arrays[name] = self._npz[name]
        return self._arrays[name]

    def mask(self, frame: int | slice) -> np.ndarray:
        return storage.unpack_masks(self["mask_bits"][frame], self.height, self.width)

    def rgb(self, frame: int) -> np.ndarray:
        offsets = self["rgb_offsets"]
        return storage.decode_jpeg(self["rgb_jpeg"][offsets[frame] : offsets[frame + 1]])

    def close(self) -> None:
        self._npz.close()
