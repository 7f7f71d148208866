"""Device trajectories: one typed container and readers for the formats users have.

Design. A :class:`Trajectory` holds per-frame timestamps (seconds) and camera poses
``Ts_world_cam`` (``(N, 4, 4)``) in **our** conventions (docs/conventions.md): OpenCV camera
frame, metres where the source is metric, and a +y-up world where the source is gravity-aligned.
Each reader converts at the boundary and nowhere else:

* world axes: a gravity-aligned z-up world (EuRoC, Aria MPS) is rotated into +y up with
  ``(x, y, z)_file -> (x, z, -y)_ours`` (-90 deg about x, as the BVH reader's ``up_axis="z"``);
  Aria MPS gives the gravity vector per row and the rotation is taken from it. Monocular SLAM
  (TUM, ORB-SLAM3, COLMAP) has no known up: its world is kept (``up_axis=None``) and
  :mod:`egopose.runtime.calibration` finds up, scale and the floor.
* camera frame: a trajectory of a *device* frame (Aria's device frame, EuRoC's IMU body frame)
  is turned into the camera's with ``T_device_cam`` (the camera's pose in the device frame, from
  the device calibration): ``T_world_cam = T_world_device @ T_device_cam``. The camera must be an
  OpenCV-convention frame (+z optical axis, +y image down).
* quaternions: TUM and Aria are scalar-last ``(x, y, z, w)`` (ours); EuRoC and COLMAP are
  scalar-first and are reordered here.

Malformed rows raise :class:`TrajectoryError` naming the file and the 1-based line; timestamps
must increase strictly. See docs/trajectories.md for the formats.
"""

from __future__ import annotations

import csv
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Literal

import numpy as np
from jaxtyping import Float
from scipy.spatial.transform import Rotation

from egopose.geometry import make_transform, slerp_matrices

__all__ = [
    "FORMATS",
    "R_OURS_ZUP",
    "Trajectory",
    "TrajectoryError",
    "read_aria_mps",
    "read_colmap_images",
    "read_euroc",
    "read_trajectory",
    "read_tum",
]

FORMATS = ("tum", "aria", "colmap", "euroc")

R_OURS_ZUP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
"""Rotation from a z-up world into ours: ``(x, y, z) -> (x, z, -y)`` (-90 deg about x)."""

_TIME_UNITS_S = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}
TimeUnit = Literal["s", "ms", "us", "ns"]
UpAxis = Literal["y", "z"] | None


class TrajectoryError(ValueError):
    """A trajectory file or array that cannot be read; the message names the file and line."""


@dataclass(frozen=True, eq=False)
class Trajectory:
    """Camera poses over time, in our conventions (docs/conventions.md).

    Attributes:
        timestamps_s: ``(N,)`` strictly increasing times in seconds.
        Ts_world_cam: ``(N, 4, 4)`` OpenCV camera pose in the world.
        source: where it came from (file and format), for provenance.
        metric: whether lengths are metres (VIO, Aria, or after calibration).
        gravity_aligned: whether world +y is up (against gravity).
        notes: free text on the frames (conversions applied).
    """

    timestamps_s: Float[np.ndarray, " n"]
    Ts_world_cam: Float[np.ndarray, "n 4 4"]
    source: str = ""
    metric: bool = False
    gravity_aligned: bool = False
    notes: str = ""

    def __post_init__(self) -> None:
        t = np.asarray(self.timestamps_s, dtype=np.float64)
        T = np.asarray(self.Ts_world_cam, dtype=np.float64)
        object.__setattr__(self, "timestamps_s", t)
        object.__setattr__(self, "Ts_world_cam", T)
        n = t.shape[0] if t.ndim == 1 else -1
        if t.ndim != 1 or n < 1:
            raise TrajectoryError(f"{self.source}: timestamps_s has shape {t.shape}, want (N>=1,)")
        if T.shape != (n, 4, 4):
            raise TrajectoryError(
                f"{self.source}: Ts_world_cam has shape {T.shape}, want ({n}, 4, 4)"
            )
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(T))):
            raise TrajectoryError(f"{self.source}: non-finite timestamps or poses")
        steps = np.diff(t)
        if np.any(steps <= 0):
            k = int(np.argmax(steps <= 0))
            raise TrajectoryError(
                f"{self.source}: timestamps must increase strictly; frame {k + 1} at "
                f"{float(t[k + 1])!r} s follows {float(t[k])!r} s"
            )

    @property
    def num_frames(self) -> int:
        return int(self.timestamps_s.shape[0])

    @property
    def p_world_cam(self) -> np.ndarray:
        """``(N, 3)`` camera positions."""
        return self.Ts_world_cam[:, :3, 3]

    def segment(self, start_s: float, end_s: float) -> Trajectory:
        """The frames with ``start_s <= t <= end_s``.

        Raises:
            TrajectoryError: fewer than two frames fall in the window.
        """
        keep = (self.timestamps_s >= start_s) & (self.timestamps_s <= end_s)
        if keep.sum() < 2:
            raise TrajectoryError(
                f"{self.source}: segment [{start_s}, {end_s}] s holds {int(keep.sum())} frames; "
                f"the trajectory spans [{float(self.timestamps_s[0])}, "
                f"{float(self.timestamps_s[-1])}] s"
            )
        return replace(
            self, timestamps_s=self.timestamps_s[keep], Ts_world_cam=self.Ts_world_cam[keep]
        )

    def interpolate(self, times_s: np.ndarray | Sequence[float]) -> Trajectory:
        """Poses at ``times_s``: slerp of rotations, linear interpolation of positions.

        Raises:
            TrajectoryError: a requested time lies outside the trajectory's span.
        """
        q = np.atleast_1d(np.asarray(times_s, dtype=np.float64))
        t = self.timestamps_s
        if q.size and (q.min() < t[0] or q.max() > t[-1]):
            raise TrajectoryError(
                f"{self.source}: requested times [{float(q.min())!r}, {float(q.max())!r}] s "
                f"are outside "
                f"the trajectory's span [{float(t[0])!r}, {float(t[-1])!r}] s"
            )
        if self.num_frames == 1:
            return replace(
                self, timestamps_s=q, Ts_world_cam=np.repeat(self.Ts_world_cam, q.size, 0)
            )
        i = np.clip(np.searchsorted(t, q, side="right") - 1, 0, self.num_frames - 2)
        w = (q - t[i]) / (t[i + 1] - t[i])
        T0, T1 = self.Ts_world_cam[i], self.Ts_world_cam[i + 1]
        R = slerp_matrices(T0[:, :3, :3], T1[:, :3, :3], w)
        p = (1.0 - w)[:, None] * T0[:, :3, 3] + w[:, None] * T1[:, :3, 3]
        return replace(self, timestamps_s=q, Ts_world_cam=make_transform(R, p))


def _check_T_device_cam(T_device_cam: np.ndarray | None) -> np.ndarray:
    if T_device_cam is None:
        return np.eye(4)
    T = np.asarray(T_device_cam, dtype=np.float64)
    if T.shape != (4, 4):
        raise ValueError(f"T_device_cam has shape {T.shape}, want (4, 4)")
    R = T[:3, :3]
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
        raise ValueError("T_device_cam's rotation is not a proper rotation matrix")
    return T


def _world_rotation(up_axis: UpAxis) -> np.ndarray:
    if up_axis is None or up_axis == "y":
        return np.eye(3)
    if up_axis == "z":
        return R_OURS_ZUP
    raise ValueError(f"up_axis must be 'y', 'z' or None, got {up_axis!r}")


def _finish(
    path: Path,
    fmt: str,
    times_s: np.ndarray,
    Rs_file_device: np.ndarray,
    ps_file_device: np.ndarray,
    R_ours_file: np.ndarray,
    T_device_cam: np.ndarray | None,
    *,
    metric: bool,
    gravity_aligned: bool,
    notes: str,
    lines: np.ndarray,
) -> Trajectory:
    T_dc = _check_T_device_cam(T_device_cam)
    if times_s.size == 0:
        raise TrajectoryError(f"{path}: no poses found")
    steps = np.diff(times_s)
    if np.any(steps <= 0):
        k = int(np.argmax(steps <= 0))
        raise TrajectoryError(
            f"{path}:{lines[k + 1]}: timestamp {float(times_s[k + 1])!r} s does not increase "
            f"(previous {float(times_s[k])!r} s at line {lines[k]})"
        )
    T_ours_file = make_transform(R_ours_file, np.zeros(3))
    Ts = T_ours_file @ make_transform(Rs_file_device, ps_file_device) @ T_dc
    return Trajectory(
        timestamps_s=times_s,
        Ts_world_cam=Ts,
        source=f"{path} ({fmt})",
        metric=metric,
        gravity_aligned=gravity_aligned,
        notes=notes,
    )


def _floats(path: Path, lineno: int, fields: Sequence[str], want: int, what: str) -> np.ndarray:
    if len(fields) < want:
        raise TrajectoryError(
            f"{path}:{lineno}: expected {want} values ({what}), got {len(fields)}"
        )
    try:
        values = np.array([float(f) for f in fields[:want]])
    except ValueError as exc:
        raise TrajectoryError(f"{path}:{lineno}: not a number in {what}: {exc}") from None
    if not np.all(np.isfinite(values)):
        raise TrajectoryError(f"{path}:{lineno}: non-finite value in {what}")
    return values


def _quat_rotations(path: Path, quats_xyzw: np.ndarray, lines: np.ndarray) -> np.ndarray:
    norms = np.linalg.norm(quats_xyzw, axis=1)
    bad = np.flatnonzero(np.abs(norms - 1.0) > 1e-3)
    if bad.size:
        k = int(bad[0])
        raise TrajectoryError(
            f"{path}:{lines[k]}: quaternion norm {norms[k]:.6f} is not 1 (tolerance 1e-3)"
        )
    return Rotation.from_quat(quats_xyzw).as_matrix()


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
    scale_s = _TIME_UNITS_S[timestamp_unit]
    rows, lines = [], []
    with path.open() as fh:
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
            rows.append(_floats(path, lineno, fields, 8, "t tx ty tz qx qy qz qw"))
            lines.append(lineno)
    data = np.array(rows).reshape(-1, 8)
    lines_a = np.array(lines, dtype=int)
    Rs = _quat_rotations(path, data[:, 4:8], lines_a) if len(data) else np.zeros((0, 3, 3))
    return _finish(
        path,
        "tum",
        data[:, 0] * scale_s,
        Rs,
        data[:, 1:4],
        _world_rotation(up_axis),
        T_device_cam,
        metric=metric,
        gravity_aligned=up_axis is not None,
        notes=f"TUM T_world_cam; world up_axis={up_axis}",
        lines=lines_a,
    )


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
    with path.open(newline="") as fh:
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
            rows.append(_floats(path, lineno, cols, 8, "timestamp and pose"))
            if idx_g is not None:
                gravity.append(_floats(path, lineno, [fields[i] for i in idx_g], 3, "gravity"))
            lines.append(lineno)
    data = np.array(rows).reshape(-1, 8)
    lines_a = np.array(lines, dtype=int)
    g = np.median(np.array(gravity), axis=0) if gravity else np.array([0.0, 0.0, -9.81])
    if not np.linalg.norm(g) > 0:
        raise TrajectoryError(f"{path}: gravity_world is zero")
    Rs = _quat_rotations(path, data[:, 4:8], lines_a) if len(data) else np.zeros((0, 3, 3))
    return _finish(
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
    with path.open() as fh:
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
            values = _floats(path, lineno, fields[1:], 7, "p_RS_R xyz, q_RS wxyz")
            rows.append((t_ns, values))
            lines.append(lineno)
    lines_a = np.array(lines, dtype=int)
    # Integer nanoseconds keep 1e-9 s precision for large epochs: subtract nothing, divide once.
    times_s = np.array([r[0] for r in rows], dtype=np.int64) * 1e-9 if rows else np.zeros(0)
    vals = np.array([r[1] for r in rows]).reshape(-1, 7)
    quat_xyzw = vals[:, [4, 5, 6, 3]]
    Rs = _quat_rotations(path, quat_xyzw, lines_a) if len(vals) else np.zeros((0, 3, 3))
    return _finish(
        path,
        "euroc",
        times_s,
        Rs,
        vals[:, 0:3],
        _world_rotation(up_axis),
        T_device_cam,
        metric=metric,
        gravity_aligned=up_axis is not None,
        notes=f"EuRoC T_R_S (scalar-first quaternion); world up_axis={up_axis}",
        lines=lines_a,
    )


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
    with path.open() as fh:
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
        values = _floats(path, lineno, fields[1:8], 7, "QW QX QY QZ TX TY TZ")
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
                t = float(m.group(1)) * _TIME_UNITS_S[timestamp_unit]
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
    if pattern is not None:
        times_s = np.array([e[3] for e in entries])
    else:
        times_s = np.arange(len(entries)) / float(fps)  # type: ignore[arg-type]
    R_cam_world = (
        _quat_rotations(path, vals[:, [1, 2, 3, 0]], lines_a) if len(vals) else np.zeros((0, 3, 3))
    )
    R_world_cam = np.swapaxes(R_cam_world, -1, -2)
    p_world_cam = -np.einsum("nij,nj->ni", R_world_cam, vals[:, 4:7])
    return _finish(
        path,
        "colmap",
        times_s,
        R_world_cam,
        p_world_cam,
        _world_rotation(up_axis),
        None,
        metric=False,
        gravity_aligned=up_axis is not None,
        notes="COLMAP T_cam_world inverted; "
        + (f"times from NAME via {timestamp_regex!r}" if pattern else f"times = order / {fps} fps"),
        lines=lines_a,
    )


def read_trajectory(path: str | Path, format: str, **kwargs: object) -> Trajectory:
    """Dispatch to the reader of ``format`` (one of :data:`FORMATS`), passing ``kwargs``."""
    readers = {
        "tum": read_tum,
        "aria": read_aria_mps,
        "colmap": read_colmap_images,
        "euroc": read_euroc,
    }
    if format not in readers:
        raise ValueError(f"unknown trajectory format {format!r}; known: {', '.join(FORMATS)}")
    return readers[format](path, **kwargs)  # type: ignore[operator]
