"""Device trajectories: the typed container and what every format's reader shares.

Design. A :class:`Trajectory` holds per-frame timestamps (seconds) and camera poses
``Ts_world_cam`` (``(N, 4, 4)``) in **our** conventions (docs/conventions.md): OpenCV camera
frame, metres where the source is metric, and a +y-up world where the source is gravity-aligned.
Each reader converts at the boundary and nowhere else:

* world axes: a gravity-aligned z-up world (EuRoC, Aria MPS) is rotated into +y up with
  ``(x, y, z)_file -> (x, z, -y)_ours`` (-90 deg about x, as the BVH reader's ``up_axis="z"``);
  Aria MPS gives the gravity vector per row and the rotation is taken from it. Monocular SLAM
  (TUM, ORB-SLAM3, COLMAP) has no known up: its world is kept (``up_axis=None``) and
  :mod:`egopose.device.calibration` finds up, scale and the floor.
* camera frame: a trajectory of a *device* frame (Aria's device frame, EuRoC's IMU body frame)
  is turned into the camera's with ``T_device_cam`` (the camera's pose in the device frame, from
  the device calibration): ``T_world_cam = T_world_device @ T_device_cam``. The camera must be an
  OpenCV-convention frame (+z optical axis, +y image down).
* quaternions: TUM and Aria are scalar-last ``(x, y, z, w)`` (ours); EuRoC and COLMAP are
  scalar-first and are reordered here.

The readers live one format family a module (:mod:`~egopose.device.tum`,
:mod:`~egopose.device.aria`, :mod:`~egopose.device.euroc`, :mod:`~egopose.device.colmap`;
:func:`~egopose.device.readers.read_trajectory` dispatches by name) and end in
:func:`finish_trajectory`, which checks the rows and applies the conversions above. Malformed
rows raise :class:`TrajectoryError` naming the file and the 1-based line. Timestamps must
increase: a row that repeats the previous row's time *and* pose (a logger writing a sample
twice) is dropped with a warning in :attr:`Trajectory.warnings`; a repeated time with another
pose, or a time going backwards, is an error naming the line (which of the rows is right cannot
be told). See docs/trajectories.md for the formats.

Holes. :meth:`Trajectory.holes` lists the spans between consecutive samples further apart than a
threshold, and :meth:`Trajectory.in_hole` which times fall strictly inside one: the real-video
path (:mod:`egopose.runtime.infer`) flags those times instead of interpolating across them.
"""

from __future__ import annotations

import io
import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Literal

import numpy as np
from jaxtyping import Float, Int
from scipy.spatial.transform import Rotation

from egopose.geometry import make_transform, slerp_matrices

__all__ = [
    "R_OURS_ZUP",
    "TIME_UNITS_S",
    "TimeUnit",
    "Trajectory",
    "TrajectoryError",
    "UpAxis",
    "finish_trajectory",
    "open_text",
    "parse_floats",
    "quat_rotations",
    "world_rotation",
]

R_OURS_ZUP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
"""Rotation from a z-up world into ours: ``(x, y, z) -> (x, z, -y)`` (-90 deg about x)."""

TIME_UNITS_S = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}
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
        warnings: what the reader repaired (dropped duplicate rows), one line each.
    """

    timestamps_s: Float[np.ndarray, " n"]
    Ts_world_cam: Float[np.ndarray, "n 4 4"]
    source: str = ""
    metric: bool = False
    gravity_aligned: bool = False
    notes: str = ""
    warnings: tuple[str, ...] = ()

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
    def p_world_cam(self) -> Float[np.ndarray, "n 3"]:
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

    def holes(self, max_gap_s: float) -> Float[np.ndarray, "k 2"]:
        """``(K, 2)`` ``[start, end]`` of every step between consecutive samples longer than
        ``max_gap_s`` (seconds; both ends are samples)."""
        if not (math.isfinite(max_gap_s) and max_gap_s > 0):
            raise ValueError(f"max_gap_s must be positive, got {max_gap_s!r}")
        t = self.timestamps_s
        k = np.flatnonzero(np.diff(t) > max_gap_s)
        return np.stack([t[k], t[k + 1]], axis=1) if k.size else np.zeros((0, 2))

    def in_hole(self, times_s: np.ndarray | Sequence[float], max_gap_s: float) -> np.ndarray:
        """``(M,)`` bool: the time lies strictly inside a hole of :meth:`holes` (a pose there
        would be interpolated across the hole); the samples at its ends (within 1 µs, the
        rounding of a resampled clock) are not."""
        q = np.atleast_1d(np.asarray(times_s, dtype=np.float64))
        out = np.zeros(q.shape, bool)
        for a, b in self.holes(max_gap_s):
            out |= (q > a + 1e-6) & (q < b - 1e-6)
        return out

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


def world_rotation(up_axis: UpAxis) -> Float[np.ndarray, "3 3"]:
    """The rotation from a world whose up is ``up_axis`` into ours (``None``: kept as it is)."""
    if up_axis is None or up_axis == "y":
        return np.eye(3)
    if up_axis == "z":
        return R_OURS_ZUP
    raise ValueError(f"up_axis must be 'y', 'z' or None, got {up_axis!r}")


def finish_trajectory(
    path: Path,
    fmt: str,
    times_s: Float[np.ndarray, " n"],
    Rs_file_device: Float[np.ndarray, "n 3 3"],
    ps_file_device: Float[np.ndarray, "n 3"],
    R_ours_file: Float[np.ndarray, "3 3"],
    T_device_cam: np.ndarray | None,
    *,
    metric: bool,
    gravity_aligned: bool,
    notes: str,
    lines: Int[np.ndarray, " n"],
) -> Trajectory:
    """The checked :class:`Trajectory` ``T_ours_file @ T_file_device @ T_device_cam`` of parsed
    rows (``lines``: their 1-based line numbers, for the messages)."""
    T_dc = _check_T_device_cam(T_device_cam)
    if times_s.size == 0:
        raise TrajectoryError(f"{path}: no poses found")
    times_s, Rs_file_device, ps_file_device, lines, warnings = _drop_repeated_rows(
        path, times_s, Rs_file_device, ps_file_device, lines
    )
    steps = np.diff(times_s)
    if np.any(steps <= 0):
        k = int(np.argmax(steps <= 0))
        what = "repeats" if steps[k] == 0 else "goes back from"
        raise TrajectoryError(
            f"{path}:{lines[k + 1]}: timestamp {float(times_s[k + 1])!r} s {what} the previous "
            f"row's {float(times_s[k])!r} s at line {lines[k]}"
            + (" with another pose" if steps[k] == 0 else "")
            + " (timestamps must increase; sort the file or remove the row)"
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
        warnings=warnings,
    )


def _drop_repeated_rows(
    path: Path,
    times_s: np.ndarray,
    Rs: np.ndarray,
    ps: np.ndarray,
    lines: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, tuple[str, ...]]:
    """Rows that repeat the previous row's time and pose, dropped (with one warning line)."""
    same = np.diff(times_s) == 0
    if len(times_s) > 1:
        same &= np.all(np.abs(np.diff(Rs, axis=0)) <= 1e-9, axis=(1, 2))
        same &= np.all(np.abs(np.diff(ps, axis=0)) <= 1e-9, axis=1)
    if not same.any():
        return times_s, Rs, ps, lines, ()
    drop = np.concatenate([[False], same])
    first = int(lines[np.flatnonzero(drop)[0]])
    warning = (
        f"{path}:{first}: {int(drop.sum())} row(s) repeat the previous row's timestamp and pose; "
        "dropped"
    )
    keep = ~drop
    return times_s[keep], Rs[keep], ps[keep], lines[keep], (warning,)


def parse_floats(
    path: Path, lineno: int, fields: Sequence[str], want: int, what: str
) -> Float[np.ndarray, " k"]:
    """The first ``want`` fields of a row as finite floats, or a :class:`TrajectoryError`."""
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


def quat_rotations(
    path: Path, quats_xyzw: Float[np.ndarray, "n 4"], lines: Int[np.ndarray, " n"]
) -> Float[np.ndarray, "n 3 3"]:
    """Rotation matrices of unit scalar-last quaternions; a non-unit one names its line."""
    norms = np.linalg.norm(quats_xyzw, axis=1)
    bad = np.flatnonzero(np.abs(norms - 1.0) > 1e-3)
    if bad.size:
        k = int(bad[0])
        raise TrajectoryError(
            f"{path}:{lines[k]}: quaternion norm {norms[k]:.6f} is not 1 (tolerance 1e-3)"
        )
    return Rotation.from_quat(quats_xyzw).as_matrix()


def open_text(path: Path, newline: str | None = None) -> io.StringIO:
    """The UTF-8 text of ``path`` as a file object (``newline`` as for :func:`open`); bytes that
    are not UTF-8 raise a :class:`TrajectoryError` naming the line."""
    data = path.read_bytes()
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise TrajectoryError(
            f"{path}:{line}: not UTF-8 text (byte 0x{data[exc.start]:02x} at offset {exc.start}); "
            "is this a trajectory file?"
        ) from None
    return io.StringIO(text, newline=newline)
