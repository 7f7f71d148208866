"""COLMAP ``images.txt`` reconstructions: world-to-camera poses, inverted here; times from the
image NAMEs (a regex) or their order at a frame rate.

Conversions as in :mod:`egopose.device.trajectory`; the format in docs/trajectories.md.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np

from egopose.device.trajectory import (
    TIME_UNITS_S,
    TimeUnit,
    Trajectory,
    TrajectoryError,
    UpAxis,
    finish_trajectory,
    open_text,
    parse_floats,
    quat_rotations,
    world_rotation,
)

__all__ = ["read_colmap_images"]


def read_colmap_images(
    path: str | Path,
    *,
    timestamp_regex: str | None = None,
    fps: float | None = None,
    timestamp_unit: TimeUnit = "s",
    up_axis: UpAxis = None,
) -> Trajectory:
    """Read COLMAP's ``images.txt``.

    Each image takes two lines: ``IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME`` (the
    world-to-camera pose ``T_cam_world``, scalar-first, which is inverted here) and its 2D points
    (may be empty). COLMAP's camera frame is OpenCV's. Times come either from the NAME, via
    ``timestamp_regex`` whose first group is a number in ``timestamp_unit``, or from the order of
    the NAMEs (sorted) at ``fps``.

    Args:
        path: the file.
        timestamp_regex: e.g. ``r"frame_(\\d+)\\.png"`` with ``timestamp_unit="ns"``.
        fps: frame rate for ``t = k / fps`` over the images sorted by NAME.
        timestamp_unit: unit of the regex's number.
        up_axis: the reconstruction's up axis if known; ``None`` keeps it.
    """
    path = Path(path)
    if (timestamp_regex is None) == (fps is None):
        raise ValueError("give exactly one of timestamp_regex and fps")
    if fps is not None and not fps > 0:
        raise ValueError(f"fps must be positive, got {fps}")
    pattern = re.compile(timestamp_regex) if timestamp_regex is not None else None
    entries: list[tuple[str, np.ndarray, int, float]] = []
    with open_text(path) as fh:
        content = [(n, raw.rstrip("\n")) for n, raw in enumerate(fh, start=1)]
    body = [(n, s) for n, s in content if not s.lstrip().startswith("#")]
    while body and not body[-1][1].strip():
        body.pop()  # trailing blank lines (the last image's empty points line among them)
    for k in range(0, len(body), 2):
        lineno, text = body[k]
        if not text.strip():
            raise TrajectoryError(f"{path}:{lineno}: empty line where an image line is expected")
        fields = text.split()
        if len(fields) < 10:
            raise TrajectoryError(
                f"{path}:{lineno}: expected 10 fields (IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID "
                f"NAME), got {len(fields)}"
            )
        values = parse_floats(path, lineno, fields[1:8], 7, "QW QX QY QZ TX TY TZ")
        name = " ".join(fields[9:])
        t = math.nan
        if pattern is not None:
            m = pattern.search(name)
            if m is None or not m.groups():
                raise TrajectoryError(
                    f"{path}:{lineno}: NAME {name!r} does not match timestamp_regex "
                    f"{timestamp_regex!r} with a group"
                )
            try:
                t = float(m.group(1)) * TIME_UNITS_S[timestamp_unit]
            except ValueError:
                raise TrajectoryError(
                    f"{path}:{lineno}: timestamp {m.group(1)!r} from NAME {name!r} is not a number"
                ) from None
        entries.append((name, values, lineno, t))
    if pattern is not None:
        entries.sort(key=lambda e: e[3])
    else:
        entries.sort(key=lambda e: e[0])
    vals = np.array([e[1] for e in entries]).reshape(-1, 7)
    lines_a = np.array([e[2] for e in entries], dtype=int)
    if fps is not None:  # exactly one of fps and timestamp_regex (checked above)
        times_s = np.arange(len(entries)) / float(fps)
    else:
        times_s = np.array([e[3] for e in entries])
    R_cam_world = (
        quat_rotations(path, vals[:, [1, 2, 3, 0]], lines_a) if len(vals) else np.zeros((0, 3, 3))
    )
    R_world_cam = np.swapaxes(R_cam_world, -1, -2)
    p_world_cam = -np.einsum("nij,nj->ni", R_world_cam, vals[:, 4:7])
    return finish_trajectory(
        path,
        "colmap",
        times_s,
        R_world_cam,
        p_world_cam,
        world_rotation(up_axis),
        None,
        metric=False,
        gravity_aligned=up_axis is not None,
        notes="COLMAP T_cam_world inverted; "
        + (f"times from NAME via {timestamp_regex!r}" if pattern else f"times = order / {fps} fps"),
        lines=lines_a,
    )
