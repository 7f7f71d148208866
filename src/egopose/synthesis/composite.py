"""Compositing the rendered wearer over a background, black outside the image circle.

Design. :func:`composite` pastes a foreground over a background by its mask (optionally with a
1 px soft edge inside the mask) and zeroes everything outside the camera's image circle, as a
real fisheye frame is. The body covers a small part of the frame, so the foreground pixels are
indexed rather than the whole image masked; the work is numpy on the CPU, and a torch
foreground gives a torch result on its device.
"""

from __future__ import annotations

import functools

import cv2
import numpy as np
import torch
from jaxtyping import Bool, Float
from torch import Tensor

from egopose.camera import FisheyeCamera
from egopose.synthesis.image_circle import outside_pixels
from egopose.synthesis.pixel_rows import put_rows, take_rows

__all__ = ["composite"]


def _numpy(x: np.ndarray | Tensor) -> np.ndarray:
    return x.detach().cpu().numpy() if isinstance(x, Tensor) else np.asarray(x)


# One background per frame (or one for the batch), or a single ``(H, W, 3)`` shared by all.
_Backgrounds = (
    Float[Tensor, "#b h w 3"]
    | Float[np.ndarray, "#b h w 3"]
    | Float[Tensor, "h w 3"]
    | Float[np.ndarray, "h w 3"]
)


@functools.lru_cache(maxsize=8)
def _outside_rows(camera: FisheyeCamera, frames: int) -> np.ndarray:
    """Flat pixel indices, over ``frames`` frames, of the pixels outside the image circle."""
    hw = camera.height * camera.width
    return (np.arange(frames)[:, None] * hw + outside_pixels(camera)[None]).reshape(-1)


def composite(
    fg_rgb: Float[Tensor, "b h w 3"] | Float[np.ndarray, "b h w 3"],
    mask: Bool[Tensor, "b h w"] | Bool[np.ndarray, "b h w"],
    backgrounds: _Backgrounds,
    *,
    camera: FisheyeCamera,
    soft_edge: bool = False,
) -> Float[Tensor, "b h w 3"] | Float[np.ndarray, "b h w 3"]:
    """Paste the foreground over the backgrounds by the mask; black outside the image circle.

    Args:
        fg_rgb: foreground colours (only read on the mask).
        mask: foreground pixels.
        backgrounds: one background per frame, or ``(H, W, 3)`` shared by all frames.
        camera: gives the image circle.
        soft_edge: blend the mask's 1 px inner rim: alpha there is the fraction of its 3×3
            neighbourhood inside the mask (so pixels off the mask stay exactly background and
            the interior exactly foreground).

    Returns:
        ``(B, H, W, 3)`` float32: a torch tensor (on ``fg_rgb``'s device) if ``fg_rgb`` is
        one, else numpy. Computed with numpy on the CPU.
    """
    fg = _numpy(fg_rgb)
    m = _numpy(mask).astype(bool, copy=False)
    bg = _numpy(backgrounds)
    if fg.ndim != 4 or fg.shape[-1] != 3:
        raise ValueError(f"fg_rgb must be (B, H, W, 3), got {fg.shape}")
    b, h, w, _ = fg.shape
    if m.shape != (b, h, w):
        raise ValueError(f"mask must be ({b}, {h}, {w}), got {m.shape}")
    if bg.ndim == 3:
        bg = bg[None]
    if bg.shape[1:] != (h, w, 3) or bg.shape[0] not in (1, b):
        raise ValueError(f"backgrounds must be ({b}, {h}, {w}, 3) or ({h}, {w}, 3), got {bg.shape}")
    if (camera.height, camera.width) != (h, w):
        raise ValueError(f"camera is {camera.height}x{camera.width} but the images are {h}x{w}")
    out = np.array(np.broadcast_to(bg, (b, h, w, 3)), dtype=np.float32, order="C")
    out_flat = out.reshape(-1, 3)
    fg_flat = np.ascontiguousarray(fg, dtype=np.float32).reshape(-1, 3)
    # The body covers a small part of the frame: index its pixels rather than mask the image.
    on_mask = np.flatnonzero(m)
    if soft_edge:
        m_u8 = m.view(np.uint8)
        counts = np.empty((b, h, w), dtype=np.uint16)
        for i in range(b):
            counts[i] = cv2.boxFilter(
                m_u8[i], cv2.CV_16U, (3, 3), normalize=False, borderType=cv2.BORDER_REPLICATE
            )
        rim = np.flatnonzero(m.reshape(-1) & (counts.reshape(-1) < 9))
        alpha = (counts.reshape(-1)[rim].astype(np.float32) / np.float32(9.0))[:, None]
        bg_rim = out_flat[rim]
        put_rows(out_flat, on_mask, take_rows(fg_flat, on_mask))
        out_flat[rim] = bg_rim + alpha * (fg_flat[rim] - bg_rim)
    else:
        put_rows(out_flat, on_mask, take_rows(fg_flat, on_mask))
    put_rows(out_flat, _outside_rows(camera, b), np.zeros(3, np.float32))
    if isinstance(fg_rgb, Tensor):
        return torch.from_numpy(out).to(fg_rgb.device)
    return out
