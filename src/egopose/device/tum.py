"""TUM RGB-D trajectories (also ORB-SLAM3's ``CameraTrajectory.txt``): ``t tx ty tz qx qy qz qw``.

Conversions as in :mod:`egopose.device.trajectory`; the format in docs/trajectories.md.
"""

from __future__ import annotations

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

__all__ = ["read_tum"]


def read_tum(
    path: str | Path,
    *,
    up_axis: UpAxis = None,
    T_device_cam: np.ndarray | None = None,
    timestamp_unit: TimeUnit = "s",
    metric: bool = False,
) -> Trajectory:
    """Read a TUM RGB-D trajectory (also ORB-SLAM3's ``CameraTrajectory.txt``).

    One pose per line, ``t tx ty tz qx qy qz qw`` (whitespace or commas), ``T_world_cam`` with a
    scalar-last quaternion; ``#`` starts a comment.

    Args:
        path: the file.
        up_axis: the file's world up axis if known (``"z"`` rotates it into +y up); ``None``
            (monocular SLAM) keeps the world as it is.
        T_device_cam: the camera's pose in the trajectory's frame (identity: the trajectory is
            already the OpenCV camera).
        timestamp_unit: unit of the time column (ORB-SLAM3 on EuRoC writes ``"ns"``).
        metric: whether the positions are metres (a VIO or RGB-D trajectory).
    """
    path = Path(path)
    scale_s = TIME_UNITS_S[timestamp_unit]
    rows, lines = [], []
    with open_text(path) as fh:
        for lineno, raw in enumerate(fh, start=1):
            text = raw.split("#", 1)[0].strip()
            if not text:
                continue
            fields = text.replace(",", " ").split()
            if len(fields) != 8:
                raise TrajectoryError(
                    f"{path}:{lineno}: expected 8 values (t tx ty tz qx qy qz qw), "
                    f"got {len(fields)}"
                )
            rows.append(parse_floats(path, lineno, fields, 8, "t tx ty tz qx qy qz qw"))
            lines.append(lineno)
    data = np.array(rows).reshape(-1, 8)
    lines_a = np.array(lines, dtype=int)
    Rs = quat_rotations(path, data[:, 4:8], lines_a) if len(data) else np.zeros((0, 3, 3))
    return finish_trajectory(
        path,
        "tum",
        data[:, 0] * scale_s,
        Rs,
        data[:, 1:4],
        world_rotation(up_axis),
        T_device_cam,
        metric=metric,
        gravity_aligned=up_axis is not None,
        notes=f"TUM T_world_cam; world up_axis={up_axis}",
        lines=lines_a,
    )
