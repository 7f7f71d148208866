"""The picture of ``egopose show mask``: a user's frame beside the same frame in the training
camera with the shape net's mask tinted over it (docs/runtime.md, "See what it sees").

Pixels follow docs/conventions.md (centres at integers, ``v`` down); both panels are drawn with
their own pixel extents, so a 1920-px frame and a 256-px training frame sit side by side.
"""

from __future__ import annotations

import numpy as np
from jaxtyping import Bool, UInt8
from matplotlib.figure import Figure
from matplotlib.patches import Circle

__all__ = ["MASK_RGB", "mask_view_figure", "tint_mask"]

MASK_RGB = (255, 80, 40)
"""The mask's tint (the overlay colour of ``egopose infer``)."""
_ALPHA = 0.45


def tint_mask(
    image: UInt8[np.ndarray, "h w 3"], mask: Bool[np.ndarray, "n m"]
) -> UInt8[np.ndarray, "h w 3"]:
    """A copy of ``image`` with :data:`MASK_RGB` blended into the pixels of ``mask`` (resampled
    to the image, nearest at pixel centres)."""
    H, W = image.shape[:2]
    rows = ((np.arange(H) + 0.5) * (mask.shape[0] / H)).astype(np.intp)
    cols = ((np.arange(W) + 0.5) * (mask.shape[1] / W)).astype(np.intp)
    full = mask[rows[:, None], cols[None, :]]
    out = image.copy()
    blended = (1.0 - _ALPHA) * image[full] + _ALPHA * np.asarray(MASK_RGB, np.float64)
    out[full] = np.clip(np.rint(blended), 0, 255).astype(np.uint8)
    return out


def mask_view_figure(
    frame: UInt8[np.ndarray, "hs ws 3"],
    remapped: UInt8[np.ndarray, "ht wt 3"],
    mask: Bool[np.ndarray, "n n"],
    *,
    circle: tuple[float, float, float] | None = None,
    left_title: str = "",
    right_title: str = "",
    title: str = "",
) -> Figure:
    """Two panels: ``frame`` as the camera gave it, and ``remapped`` with ``mask`` tinted.

    Args:
        frame: the user's frame.
        remapped: the frame in the training camera.
        mask: the predicted foreground at any square size (drawn resampled to ``remapped``).
        circle: ``(cx, cy, radius)`` of the training camera's image circle in ``remapped``'s
            pixels, outlined (``None``: not drawn).
        left_title, right_title, title: captions.
    """
    fig = Figure(figsize=(11.0, 5.6), dpi=100)
    for k, (img, caption) in enumerate(
        ((frame, left_title), (tint_mask(remapped, mask), right_title))
    ):
        ax = fig.add_subplot(1, 2, k + 1)
        h, w = img.shape[:2]
        ax.imshow(img, extent=(-0.5, w - 0.5, h - 0.5, -0.5), interpolation="nearest")
        if k == 1 and circle is not None:
            cx, cy, r = circle
            ax.add_patch(Circle((cx, cy), r, fill=False, color="white", lw=0.8, ls="--"))
        ax.set_xlim(-0.5, w - 0.5)
        ax.set_ylim(h - 0.5, -0.5)
        ax.set_title(caption, fontsize=10)
        ax.set_xticks([])
        ax.set_yticks([])
    if title:
        fig.suptitle(title, fontsize=11)
    fig.tight_layout(rect=(0.0, 0.0, 1.0, 0.95 if title else 1.0))
    return fig
