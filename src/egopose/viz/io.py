"""Writing figures safely: render to a temporary file next to the target, then ``os.replace``."""

from __future__ import annotations

import os
from pathlib import Path

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from egopose.atomic import atomic_open

__all__ = ["save_figure"]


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
