"""Tests for egopose.synthesis.provenance: the config hashes a build records."""

from __future__ import annotations

import hashlib
import json

import numpy as np

from egopose.synthesis.backend import default_backend
from egopose.synthesis.config import SynthConfig
from egopose.synthesis.provenance import content_config, json_sha256, manifest_name


def test_json_sha256_is_the_sha256_of_sorted_key_json() -> None:
    data = {"b": [1, 2.5, "x"], "a": {"z": None, "y": True}, "c": (0.1, 0.2)}
    text = json.dumps(data, sort_keys=True)
    assert json_sha256(data) == hashlib.sha256(text.encode()).hexdigest()
    # numpy values hash as the plain numbers they are; a non-finite number as null.
    assert json_sha256({"v": np.float64(2.5)}) == json_sha256({"v": 2.5})
    assert json_sha256({"v": float("nan")}) == json_sha256({"v": None})


def test_content_config_leaves_out_where_backgrounds_live_and_the_variants() -> None:
    backend = default_backend()
    a = content_config(SynthConfig(image_size=64), backend)
    b = content_config(
        SynthConfig(image_size=64, phases=2, speeds=(0.9, 1.0), backgrounds_dir=None), backend
    )
    assert json_sha256(a) == json_sha256(b)
    assert a["config"]["backgrounds"] == "procedural"
    assert "phases" not in a["config"] and "backgrounds_dir" not in a["config"]
    assert json_sha256(content_config(SynthConfig(image_size=96), backend)) != json_sha256(a)


def test_manifest_name() -> None:
    assert manifest_name((0, 1)) == "manifest.json"
    assert manifest_name((2, 4)) == "manifest.shard-2-of-4.json"
