"""Lens remapping: images of one camera resampled into another.

:class:`LensRemap` resamples an image of one camera into another: for every pixel of the
*target* (the fisheye camera the run was trained with) the ray through its centre is turned into
the *source* (the real lens: a :class:`~egopose.camera.FisheyeCamera` or an
:class:`~egopose.camera.OCamCamera`) by the mounting rotation (``d_src = R_train_camᵀ d_train``,
:mod:`egopose.device.mount`; identity for a camera that looks where the training camera looks),
projected by the source lens and sampled bilinearly (``cv2.remap``). Target pixels whose ray the
source does not see, or that lie outside the target's own image circle, are black, as outside
the circle in training. A source with more than twice the target's pixel density (pixels per
radian on the optical axis) is first area-averaged by the integer factor ``floor(density)``
(with the lens' ``scaled``, which keeps the pixel-centre rule), so a 1408-px Aria frame does not
alias into 256 px. The remap is exact in geometry: an image of a scene rendered with the source
lens (tilted or not) and remapped equals the same scene rendered with the target lens, up to
resampling (tested). Conventions: docs/conventions.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from jaxtyping import Float, Float32, Float64, Shaped

from egopose.camera import CameraModel, FisheyeCamera
from egopose.device.mount import rotation_matrix

__all__ = ["LensRemap"]


@dataclass(frozen=True, eq=False)
class LensRemap:
    """Resample images of ``source`` into ``target`` (module docstring).

    Attributes:
        source: the real camera (the video's lens and size).
        target: the camera the images are wanted in (the run's training camera).
        R_train_cam: ``(3, 3)`` the source's orientation in the target's frame (identity: it
            looks where the target looks).
        prescale: the integer factor the source image is area-averaged by first (1: none).
        map_x, map_y: ``(H_t, W_t)`` float32 source pixel of every target pixel (``-1``: none).
        coverage: fraction of the target's image circle the source sees.
    """

    source: CameraModel
    target: FisheyeCamera
    R_train_cam: Float64[np.ndarray, "3 3"]
    prescale: int
    map_x: Float32[np.ndarray, "h w"]
    map_y: Float32[np.ndarray, "h w"]
    coverage: float

    @classmethod
    def between(
        cls,
        source: CameraModel,
        target: FisheyeCamera,
        R_train_cam: Float[np.ndarray, "3 3"] | None = None,
    ) -> LensRemap:
        """The remap from ``source`` images to ``target`` images (the same optical centre; the
        source's axes are the target's turned by ``R_train_cam``, default the identity)."""
        R = np.eye(3) if R_train_cam is None else rotation_matrix(R_train_cam)
        sx, sy = source.pixels_per_radian
        density = min(sx / target.fx, sy / target.fy)
        prescale = int(math.floor(density)) if density >= 2.0 else 1
        src = source
        if prescale > 1:
            src = source.scaled(source.width // prescale, source.height // prescale)
        rays = target.pixel_rays() @ R  # row-vector form of R_train_camᵀ d_train
        inside = target.valid_mask()
        uv, seen = src.project(rays)
        uv = np.asarray(uv, dtype=np.float64)
        ok = np.asarray(seen, bool) & inside
        ok &= (uv[..., 0] >= -0.5) & (uv[..., 0] <= src.width - 0.5)
        ok &= (uv[..., 1] >= -0.5) & (uv[..., 1] <= src.height - 0.5)
        map_x = np.where(ok, uv[..., 0], -1.0).astype(np.float32)
        map_y = np.where(ok, uv[..., 1], -1.0).astype(np.float32)
        coverage = float(ok.sum() / max(int(inside.sum()), 1))
        return cls(source, target, R, prescale, map_x, map_y, coverage)

    def __call__(self, image: np.ndarray) -> Shaped[np.ndarray, "h w c"]:
        """``(H_s, W_s, C)`` source image → ``(H_t, W_t, C)`` target image (same dtype)."""
        import cv2

        img = np.asarray(image)
        if img.ndim != 3 or img.shape[:2] != (self.source.height, self.source.width):
            raise ValueError(
                f"image has shape {img.shape}; the source camera is "
                f"{self.source.width}x{self.source.height} (W x H) with channels last"
            )
        if self.prescale > 1:
            size = (self.source.width // self.prescale, self.source.height // self.prescale)
            img = cv2.resize(img, size, interpolation=cv2.INTER_AREA)
        out = cv2.remap(
            img,
            self.map_x,
            self.map_y,
            interpolation=cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=0,
        )
        return out.reshape(self.target.height, self.target.width, -1)
