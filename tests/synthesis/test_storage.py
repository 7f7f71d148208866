"""Tests for egopose.synthesis.storage: the metadata JSON and the members of a sequence file."""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np

from egopose.synthesis import storage


def _arrays() -> dict[str, np.ndarray]:
    return {
        name: np.zeros(1, dtype=dtype)
        for name, (dtype, _) in storage.SEQUENCE_ARRAYS.items()
        if name != "meta_json"
    }


def test_meta_json_is_sorted_standard_json_with_null_for_nan(tmp_path: Path) -> None:
    path = tmp_path / "seq.npz"
    meta = {"b": float("nan"), "a": np.float32(0.5), "c": [float("inf"), 1]}
    storage.write_sequence(path, _arrays(), meta)
    with np.load(path, allow_pickle=False) as npz:
        text = npz["meta_json"].tobytes().decode("utf-8")
    assert text == '{"a": 0.5, "b": null, "c": [null, 1]}'
    assert storage.read_sequence_meta(path) == {"a": 0.5, "b": None, "c": [None, 1]}


def test_members_are_deflated_except_the_jpeg_bytes(tmp_path: Path) -> None:
    arrays = _arrays()
    arrays["labels"] = np.tile(np.arange(64, dtype=np.uint8), (3, 64, 1))
    path = tmp_path / "seq.npz"
    storage.write_sequence(path, arrays, {"num_frames": 3})
    with zipfile.ZipFile(path) as zf:
        kinds = {i.filename: i.compress_type for i in zf.infolist()}
        labels = zf.getinfo("labels.npy")
    assert kinds.pop("rgb_jpeg.npy") == zipfile.ZIP_STORED
    assert set(kinds.values()) == {zipfile.ZIP_DEFLATED}
    assert labels.compress_size < labels.file_size / 10
    with np.load(path, allow_pickle=False) as npz:
        for name, a in arrays.items():
            np.testing.assert_array_equal(npz[name], a, err_msg=name)
            assert npz[name].dtype == a.dtype
    assert storage.read_sequence_meta(path) == {"num_frames": 3}
