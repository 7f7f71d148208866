"""One frame's input to the streaming estimator, checked and converted: the image
(:func:`image_to_tensor`), the tracked camera pose (:func:`is_rigid`,
:func:`rotation_angle_rad`), and the head rotation of (smoothed) head vectors
(:func:`head_rotation`). Used by :mod:`egopose.runtime.streaming` and ``egopose show mask``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch
from jaxtyping import Float
from torch import Tensor

from egopose.features.pose_volume import camera_pose_from_head
from egopose.runs.inputs import rgb_to_tensor

__all__ = ["RIGID_TOL", "head_rotation", "image_to_tensor", "is_rigid", "rotation_angle_rad"]

RIGID_TOL = 1e-3
"""|RᵀR − I| and |det R − 1| above this: not a rotation (a failed tracker)."""


def image_to_tensor(image: Any, height: int, width: int) -> Float[Tensor, "1 3 h w"]:
    """A ``(H, W, 3)`` RGB frame as ``(1, 3, H, W)`` float32 in [0, 1].

    ``uint8`` is divided by 255 (as the training pool does with its decoded JPEGs); float
    images must already be in [0, 1].

    Raises:
        ValueError: not an array of shape ``(height, width, 3)``, another dtype, non-finite or
            out-of-range float values (each named).
    """
    if not isinstance(image, np.ndarray | Tensor):
        raise ValueError(f"image must be a numpy array or tensor, got {type(image).__name__}")
    arr = image.detach().cpu().numpy() if isinstance(image, Tensor) else image
    if arr.ndim != 3 or arr.shape[2] != 3:
        raise ValueError(
            f"image must be (H, W, 3) RGB, channels last; got shape {tuple(arr.shape)}"
        )
    if arr.shape[:2] != (height, width):
        raise ValueError(
            f"image is {arr.shape[0]}x{arr.shape[1]} (HxW) but the run's camera is "
            f"{height}x{width}; remap the frame into the training camera first (the shape net "
            "and the pose volume hold only for that camera)"
        )
    if arr.dtype == np.uint8:
        return rgb_to_tensor(np.ascontiguousarray(arr)[None])
    if arr.dtype in (np.float32, np.float64, np.float16):
        t = torch.from_numpy(np.ascontiguousarray(arr, dtype=np.float32)).permute(2, 0, 1)[None]
        lo, hi = float(t.min()), float(t.max())
        if not (math.isfinite(lo) and math.isfinite(hi)):
            raise ValueError("image has non-finite values")
        if lo < 0.0 or hi > 1.0:
            raise ValueError(
                f"float image values must be in [0, 1], got [{lo:.4g}, {hi:.4g}] "
                "(pass uint8 for 0-255 images)"
            )
        return t.contiguous()
    raise ValueError(f"image dtype must be uint8 or float in [0, 1], got {arr.dtype}")


def head_rotation(f: np.ndarray, u: np.ndarray) -> np.ndarray:
    """``R_body_cam`` of unit head vectors (``u`` made orthogonal to ``f``), float64."""
    R, _ = camera_pose_from_head(
        torch.zeros(1, 3, dtype=torch.float64),
        torch.from_numpy(np.asarray(f, np.float64))[None],
        torch.from_numpy(np.asarray(u, np.float64))[None],
        (0.0, 0.0, 0.0),
    )
    return R[0].numpy()


def is_rigid(T: np.ndarray) -> bool:
    """Whether a ``(4, 4)`` pose is finite and rigid (a rotation within :data:`RIGID_TOL`)."""
    if not np.all(np.isfinite(T)):
        return False
    R = T[:3, :3]
    if np.abs(R.T @ R - np.eye(3)).max() > RIGID_TOL:
        return False
    return abs(np.linalg.det(R) - 1.0) <= RIGID_TOL and np.allclose(T[3], (0, 0, 0, 1))


def rotation_angle_rad(R_a: np.ndarray, R_b: np.ndarray) -> float:
    """The angle of the rotation from ``R_a`` to ``R_b`` (radians)."""
    c = (np.trace(R_a.T @ R_b) - 1.0) / 2.0
    return float(math.acos(min(1.0, max(-1.0, c))))
