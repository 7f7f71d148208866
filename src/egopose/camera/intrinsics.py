"""Intrinsics: the distorted angle plane to pixels, ``uv = (fx · m_d,x + cx, fy · m_d,y + cy)``.

Pixel centres lie at integer coordinates (docs/conventions.md).
"""

from __future__ import annotations

import torch
from jaxtyping import Float
from torch import Tensor

from egopose.camera.arrays import Scalar, array_boundary, check_last_dim

__all__ = ["normalized_to_pixels", "pixels_to_normalized"]


@array_boundary
def normalized_to_pixels(
    m_d: Float[Tensor, "*b 2"], fx: Scalar, fy: Scalar, cx: Scalar, cy: Scalar
) -> Float[Tensor, "*b 2"]:
    """Pixels ``uv = (fx · m_d,x + cx, fy · m_d,y + cy)`` (pixel centres at integers)."""
    check_last_dim(m_d, 2, "m_d")
    return torch.stack([fx * m_d[..., 0] + cx, fy * m_d[..., 1] + cy], dim=-1)


@array_boundary
def pixels_to_normalized(
    uv: Float[Tensor, "*b 2"], fx: Scalar, fy: Scalar, cx: Scalar, cy: Scalar
) -> Float[Tensor, "*b 2"]:
    """Inverse of :func:`normalized_to_pixels`."""
    check_last_dim(uv, 2, "uv")
    return torch.stack([(uv[..., 0] - cx) / fx, (uv[..., 1] - cy) / fy], dim=-1)
