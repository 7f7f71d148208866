"""Writing figures and images safely: render to a temporary file next to the target, then
``os.replace``."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from egopose.atomic import atomic_open

__all__ = ["save_figure", "save_png"]


def save_figure(fig: Figure, path: str | os.PathLike[str]) -> Path:
    """Save ``fig`` atomically (Agg backend): a reader never sees a half-written file.

    The format follows the suffix of ``path`` (``.png``, ``.pdf``, ``.svg``). Parent folders are
    created. Returns the path written.
    """
    path = Path(path)
    FigureCanvasAgg(fig)
    fmt = path.suffix.lstrip(".").lower() or "png"
    with atomic_open(path, "wb") as handle:
        fig.savefig(handle, format=fmt, dpi=fig.dpi)
    return path


def save_png(image: np.ndarray, path: str | os.PathLike[str]) -> Path:
    """Save a ``(H, W)`` grey or ``(H, W, 3)`` RGB uint8 array as a PNG, pixel for pixel,
    atomically (parent folders created). Returns the path written."""
    import cv2

    img = np.asarray(image)
    if img.dtype != np.uint8 or not (img.ndim == 2 or (img.ndim == 3 and img.shape[2] == 3)):
        raise ValueError(f"image has shape {img.shape} {img.dtype}; want (H, W) or (H, W, 3) uint8")
    ok, png = cv2.imencode(".png", img if img.ndim == 2 else cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
    if not ok:
        raise ValueError(f"{path}: OpenCV could not encode the image as PNG")
    path = Path(path)
    with atomic_open(path, "wb") as handle:
        handle.write(png.tobytes())
    return path
