"""Views with no body (egopose.synthesis.empty_views): the dataset's camera, sensor and JPEG,
black outside the image circle, the same view for the same index, new images per index."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from egopose.synthesis.config import SynthConfig
from egopose.synthesis.empty_views import empty_views, synth_config_of


def test_empty_views_are_the_datasets_frames_without_a_body(tiny_dataset: Path) -> None:
    manifest = json.loads((tiny_dataset / "manifest.json").read_text())
    config = synth_config_of(manifest)
    assert config == SynthConfig(image_size=64, max_frames_per_sequence=24, seed=1)
    views = empty_views(config, 4)
    assert views.shape == (4, 64, 64, 3) and views.dtype == np.uint8
    np.testing.assert_array_equal(empty_views(config, 2), views[:2])  # view i is view i
    outside = ~np.asarray(config.camera().valid_mask(), bool)
    # Black outside the circle, up to JPEG ringing at its edge; a lit scene inside.
    assert views[:, outside].mean() < 3.0
    assert views[:, ~outside].mean() > 20.0
    flat = views.reshape(4, -1).astype(np.int64)
    assert min(np.abs(flat[i] - flat[j]).mean() for i in range(4) for j in range(i)) > 5.0
    other = empty_views(SynthConfig(image_size=64, seed=2), 1)
    assert np.abs(other[0].astype(int) - views[0]).mean() > 5.0  # another dataset seed
    assert empty_views(config, 0).shape == (0, 64, 64, 3)


def test_synth_config_of_names_what_is_wrong() -> None:
    with pytest.raises(ValueError, match="no 'config'"):
        synth_config_of({"format": "egopose-synth"})
    with pytest.raises(ValueError, match="'config'.*colour"):
        synth_config_of({"config": {"image_size": 64, "colour": 1}})
    with pytest.raises(ValueError, match="count must be >= 0"):
        empty_views(SynthConfig(image_size=64), -1)
