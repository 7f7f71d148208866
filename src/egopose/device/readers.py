"""Trajectory readers by format name: :data:`FORMATS` and :func:`read_trajectory`."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Literal, get_args

from egopose.device.aria import read_aria_mps
from egopose.device.colmap import read_colmap_images
from egopose.device.euroc import read_euroc
from egopose.device.trajectory import Trajectory
from egopose.device.tum import read_tum

__all__ = ["FORMATS", "TrajectoryFormat", "read_trajectory"]

TrajectoryFormat = Literal["tum", "aria", "colmap", "euroc"]
"""The trajectory formats by name (docs/trajectories.md)."""

FORMATS: tuple[str, ...] = get_args(TrajectoryFormat)


def read_trajectory(path: str | Path, format: TrajectoryFormat, **kwargs: object) -> Trajectory:
    """Dispatch to the reader of ``format`` (one of :data:`FORMATS`), passing ``kwargs``."""
    readers: dict[str, Callable[..., Trajectory]] = {
        "tum": read_tum,
        "aria": read_aria_mps,
        "colmap": read_colmap_images,
        "euroc": read_euroc,
    }
    if format not in readers:
        raise ValueError(f"unknown trajectory format {format!r}; known: {', '.join(FORMATS)}")
    return readers[format](path, **kwargs)
