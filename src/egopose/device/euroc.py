"""EuRoC-style CSV trajectories (``state_groundtruth_estimate0/data.csv``, ORB-SLAM3's CSVs):
integer nanoseconds, scalar-first quaternions, the body (IMU) frame in a z-up world.

Conversions as in :mod:`egopose.device.trajectory`; the format in docs/trajectories.md.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from egopose.device.trajectory import (
    Trajectory,
    TrajectoryError,
    UpAxis,
    finish_trajectory,
    open_text,
    parse_floats,
    quat_rotations,
    world_rotation,
)

__all__ = ["read_euroc"]


def read_euroc(
    path: str | Path,
    *,
    up_axis: UpAxis = "z",
    T_device_cam: np.ndarray | None = None,
    metric: bool = True,
) -> Trajectory:
    """Read a EuRoC-style CSV (``state_groundtruth_estimate0/data.csv``, ORB-SLAM3's CSVs).

    Columns: ``#timestamp [ns], p_RS_R_x, p_RS_R_y, p_RS_R_z, q_RS_w, q_RS_x, q_RS_y, q_RS_z``
    and optionally more (velocities, biases), which are ignored. The quaternion is
    **scalar-first**. The pose is the body (IMU) frame ``S`` in the world ``R``; EuRoC's ``R`` is
    gravity-aligned z-up and metric.

    Args:
        path: the CSV file.
        up_axis: ``"z"`` (EuRoC) rotates into +y up; ``None`` keeps the world (monocular).
        T_device_cam: the camera's pose in the body frame (EuRoC's ``cam0/sensor.yaml``
            ``T_BS``, since its body frame is the IMU's).
        metric: whether positions are metres.
    """
    path = Path(path)
    rows, lines = [], []
    with open_text(path) as fh:
        for lineno, raw in enumerate(fh, start=1):
            text = raw.strip()
            if not text or text.startswith("#") or (lineno == 1 and text[0].isalpha()):
                continue
            fields = [f.strip() for f in text.split(",")]
            if len(fields) < 8:
                raise TrajectoryError(
                    f"{path}:{lineno}: expected at least 8 comma-separated values "
                    f"(timestamp_ns, p_xyz, q_wxyz), got {len(fields)}"
                )
            try:
                t_ns = int(fields[0])
            except ValueError:
                raise TrajectoryError(
                    f"{path}:{lineno}: timestamp {fields[0]!r} is not an integer of ns"
                ) from None
            if not -(2**63) <= t_ns < 2**63:
                raise TrajectoryError(
                    f"{path}:{lineno}: timestamp {t_ns} ns does not fit a 64-bit integer"
                )
            values = parse_floats(path, lineno, fields[1:], 7, "p_RS_R xyz, q_RS wxyz")
            rows.append((t_ns, values))
            lines.append(lineno)
    lines_a = np.array(lines, dtype=int)
    # Integer nanoseconds keep 1e-9 s precision for large epochs: subtract nothing, divide once.
    times_s = np.array([r[0] for r in rows], dtype=np.int64) * 1e-9 if rows else np.zeros(0)
    vals = np.array([r[1] for r in rows]).reshape(-1, 7)
    quat_xyzw = vals[:, [4, 5, 6, 3]]
    Rs = quat_rotations(path, quat_xyzw, lines_a) if len(vals) else np.zeros((0, 3, 3))
    return finish_trajectory(
        path,
        "euroc",
        times_s,
        Rs,
        vals[:, 0:3],
        world_rotation(up_axis),
        T_device_cam,
        metric=metric,
        gravity_aligned=up_axis is not None,
        notes=f"EuRoC T_R_S (scalar-first quaternion); world up_axis={up_axis}",
        lines=lines_a,
    )
