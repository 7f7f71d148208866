"""Views with no body in them, made as a dataset's frames are: the hard test of a shape net's
false positives.

Design. A dataset's test side holds few frames without the wearer's body (the camera has to look
up or far to a side), too few to measure a false-positive rate of half a percent. An empty view
is one of the synthesiser's frames without the body: a background from the dataset's own
generator (:meth:`~egopose.synthesis.backend.SynthBackend.background`, procedural or the
dataset's photo folder), black outside the image circle, through the same sensor augmentation
and JPEG round trip as every stored frame (:func:`~egopose.synthesis.sequence.jpeg_frames`).
View ``i`` draws from its own seed stream ``("empty-view", i)`` of the dataset's seed, which no
sequence and no training bank uses, so the backgrounds are new images of the training
distribution and the same dataset always gives the same views.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from egopose.synthesis.backend import SynthBackend, backend_array, default_backend
from egopose.synthesis.config import SynthConfig
from egopose.synthesis.image_circle import circle_u8
from egopose.synthesis.sequence import jpeg_frames
from egopose.synthesis.sources import seed_sequence
from egopose.synthesis.storage import decode_jpeg

__all__ = ["empty_views", "synth_config_of"]


def synth_config_of(manifest: Mapping[str, Any]) -> SynthConfig:
    """The :class:`SynthConfig` a dataset was built with, from its ``manifest.json``.

    Raises:
        ValueError: the manifest has no ``config``, or one with unknown or bad fields.
    """
    config = manifest.get("config")
    if not isinstance(config, Mapping):
        raise ValueError("the dataset manifest has no 'config' object")
    values = dict(config)
    if isinstance(values.get("speeds"), list):  # JSON has no tuples; the field is type-checked
        values["speeds"] = tuple(values["speeds"])
    try:
        return SynthConfig(**values)
    except TypeError as exc:
        raise ValueError(f"the dataset manifest's 'config': {exc}") from None


def empty_views(
    config: SynthConfig, count: int, *, backend: SynthBackend | None = None
) -> np.ndarray:
    """``count`` views with no body as ``(count, H, W, 3)`` uint8 RGB, the dataset's image size
    (module docstring): view ``i`` is the same for every ``count > i``."""
    if count < 0:
        raise ValueError(f"empty_views: count must be >= 0, got {count}")
    backend = backend or default_backend()
    camera = config.camera()
    size = config.image_size
    circle = circle_u8(camera)
    no_body = np.zeros((1, size, size), bool)
    no_fg = np.zeros((1, size, size, 3), np.float32)
    out = np.empty((count, size, size, 3), np.uint8)
    for i in range(count):
        rng_bg, rng_aug = (
            np.random.default_rng(s)
            for s in seed_sequence(config.seed, "empty-view", str(i)).spawn(2)
        )
        background = backend.background(rng_bg, camera, config.backgrounds_dir)
        bg = backend_array(background).astype(np.float32)
        comp = backend_array(backend.composite(no_fg, no_body, bg[None], camera=camera))
        rgb = backend_array(backend.photometric_augment(comp, rng_aug)).astype(np.float32)  # a copy
        out[i] = decode_jpeg(jpeg_frames(rgb, circle, config.jpeg_quality)[0])
    return out
