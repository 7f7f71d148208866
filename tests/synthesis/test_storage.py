"""Tests for egopose.synthesis.storage: the metadata JSON of a sequence file."""

from __future__ import annotations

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
