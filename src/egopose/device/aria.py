"""Project Aria MPS trajectories (``closed_loop_trajectory.csv``), rotated into +y up by the
file's own gravity.

Conversions as in :mod:`egopose.device.trajectory`; the format in docs/trajectories.md.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from egopose.device.trajectory import (
    R_OURS_ZUP,
    Trajectory,
    TrajectoryError,
    finish_trajectory,
    open_text,
    parse_floats,
    quat_rotations,
)

__all__ = ["read_aria_mps"]


_ARIA_POSE = (
    "tx_world_device",
    "ty_world_device",
    "tz_world_device",
    "qx_world_device",
    "qy_world_device",
    "qz_world_device",
    "qw_world_device",
)
_ARIA_GRAVITY = ("gravity_x_world", "gravity_y_world", "gravity_z_world")


def _R_ours_from_gravity(g_file: np.ndarray) -> np.ndarray:
    """The rotation taking ``-g`` (the file's up) to +y with the least turn (z-up -> ours)."""
    up = -g_file / np.linalg.norm(g_file)
    # Start from the z-up convention and correct any tilt of the stated gravity.
    up_after = R_OURS_ZUP @ up
    fix, _ = Rotation.align_vectors([[0.0, 1.0, 0.0]], [up_after])
    return fix.as_matrix() @ R_OURS_ZUP


def read_aria_mps(path: str | Path, *, T_device_cam: np.ndarray | None = None) -> Trajectory:
    """Read Project Aria MPS ``closed_loop_trajectory.csv`` (or ``open_loop``'s world columns).

    Columns by name: ``tracking_timestamp_us``, ``{tx,ty,tz,qx,qy,qz,qw}_world_device`` (the
    device's pose ``T_world_device``, scalar-last), and, when present,
    ``gravity_{x,y,z}_world``. The MPS world is metric and gravity-aligned with gravity along
    ``-z`` (``gravity_world = (0, 0, -9.81)``); it is rotated into +y up using the file's gravity
    (its median over rows), which is ``(x, y, z) -> (x, z, -y)`` for the documented value.

    Args:
        path: the CSV file.
        T_device_cam: pose of the camera in Aria's device frame, e.g. the RGB camera's
            ``T_device_rgb`` from the device calibration. Aria's camera frames follow the same
            +z-forward convention as ours; identity keeps the device frame (the left SLAM
            camera).
    """
    path = Path(path)
    with open_text(path, newline="") as fh:
        reader = csv.reader(fh)
        try:
            header = [h.strip() for h in next(reader)]
        except StopIteration:
            raise TrajectoryError(f"{path}:1: empty file, expected a CSV header") from None
        missing = [c for c in ("tracking_timestamp_us", *_ARIA_POSE) if c not in header]
        if missing:
            raise TrajectoryError(f"{path}:1: header lacks columns {missing}")
        idx_t = header.index("tracking_timestamp_us")
        idx_pose = [header.index(c) for c in _ARIA_POSE]
        idx_g = (
            [header.index(c) for c in _ARIA_GRAVITY]
            if all(c in header for c in _ARIA_GRAVITY)
            else None
        )
        rows, gravity, lines = [], [], []
        for lineno, fields in enumerate(reader, start=2):
            if not fields or all(not f.strip() for f in fields):
                continue
            if len(fields) != len(header):
                raise TrajectoryError(
                    f"{path}:{lineno}: {len(fields)} columns, the header has {len(header)}"
                )
            cols = [fields[idx_t], *(fields[i] for i in idx_pose)]
            rows.append(parse_floats(path, lineno, cols, 8, "timestamp and pose"))
            if idx_g is not None:
                gravity.append(parse_floats(path, lineno, [fields[i] for i in idx_g], 3, "gravity"))
            lines.append(lineno)
    data = np.array(rows).reshape(-1, 8)
    lines_a = np.array(lines, dtype=int)
    g = np.median(np.array(gravity), axis=0) if gravity else np.array([0.0, 0.0, -9.81])
    if not np.linalg.norm(g) > 0:
        raise TrajectoryError(f"{path}: gravity_world is zero")
    Rs = quat_rotations(path, data[:, 4:8], lines_a) if len(data) else np.zeros((0, 3, 3))
    return finish_trajectory(
        path,
        "aria",
        data[:, 0] * 1e-6,
        Rs,
        data[:, 1:4],
        _R_ours_from_gravity(g),
        T_device_cam,
        metric=True,
        gravity_aligned=True,
        notes=f"Aria MPS T_world_device, gravity_world={g.tolist()} rotated to -y",
        lines=lines_a,
    )
