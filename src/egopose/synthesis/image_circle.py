"""A fisheye camera's cached pixel rays and image circle, shared by the background generators,
the photo remapping and compositing.

Design. Inverting the lens model for every pixel takes Newton steps, and every background of a
build is seen through the same camera, so the rays and the image-circle mask are computed once
per camera (an LRU cache keyed by the frozen, hashable :class:`~egopose.camera.FisheyeCamera`)
and returned read-only.
"""

from __future__ import annotations

import functools

import numpy as np

from egopose.camera import FisheyeCamera

__all__ = ["camera_grid", "circle_u8", "outside_pixels"]


@functools.lru_cache(maxsize=8)
def camera_grid(camera: FisheyeCamera) -> tuple[np.ndarray, np.ndarray]:
    """Cached ``(rays (H, W, 3) float32, valid (H, W) bool)`` of a camera."""
    rays = camera.pixel_rays().astype(np.float32)
    valid = np.asarray(camera.valid_mask(), dtype=bool)
    rays.setflags(write=False)
    valid.setflags(write=False)
    return rays, valid


@functools.lru_cache(maxsize=8)
def outside_pixels(camera: FisheyeCamera) -> np.ndarray:
    """Flat indices of the pixels outside the image circle."""
    return np.flatnonzero(~camera_grid(camera)[1])


@functools.lru_cache(maxsize=8)
def circle_u8(camera: FisheyeCamera) -> np.ndarray:
    """Cached ``(H, W, 3)`` uint8 of a camera, 255 inside the image circle and 0 outside: the
    mask a stored frame is ANDed with (:func:`egopose.synthesis.sequence.jpeg_frames`)."""
    out = np.repeat(camera_grid(camera)[1][..., None], 3, axis=-1).astype(np.uint8) * np.uint8(255)
    out.setflags(write=False)
    return out
