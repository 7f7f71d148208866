"""Resampling a :class:`~egopose.skeleton.types.Motion` in time.

Design: resampling is time based: output frame k is at ``t_k = k / fps_out`` for every
``t_k ≤ (N - 1) / fps_in`` (the time of the last input frame), so the first frame is kept
exactly and the last sample never extrapolates. Translations are interpolated linearly,
rotations slerped; integer rate ratios (120 → 30) pick exact frames (every 4th). Two optional
knobs serve training augmentation: ``time_offset_s`` starts the samples later (a *phase*: with
``k / fps_in`` the 30 fps samples of a 120 fps file start k file frames later, exactly as if k
more leading frames were dropped) and ``speed`` reads the motion ``speed`` times faster
(source time ``t_k = time_offset_s + speed · k / fps_out``, labelled ``fps_out``).
"""

from __future__ import annotations

import math

import numpy as np

from egopose.geometry import slerp_matrices
from egopose.skeleton.types import Motion

__all__ = ["check_resample_args", "resample_motion"]


def check_resample_args(time_offset_s: float, speed: float) -> None:
    if not (math.isfinite(time_offset_s) and time_offset_s >= 0):
        raise ValueError(f"time_offset_s must be finite and >= 0, got {time_offset_s}")
    if not (math.isfinite(speed) and speed > 0):
        raise ValueError(f"speed must be positive and finite, got {speed}")


def resample_motion(
    motion: Motion, target_fps: float, *, time_offset_s: float = 0.0, speed: float = 1.0
) -> Motion:
    """Resample a motion in time to ``target_fps``, optionally from a later start and faster.

    Output frame k samples the input at time ``t_k = time_offset_s + speed · k / target_fps``
    (seconds from the input's first frame) for every ``t_k <= (N - 1) / fps`` (nothing is
    extrapolated past the last frame) and is labelled ``target_fps``: ``speed = 1.25`` plays the
    motion 1.25 times faster (resampling at ``target_fps / speed`` and relabelling),
    ``time_offset_s = k / fps`` starts k input frames later. Translations are linearly
    interpolated, rotations slerped between the two neighbouring frames; a sample that falls on
    an input frame (to 1e-9 of a frame) copies it, so 120 → 30 fps picks every 4th frame exactly,
    from any integer frame offset.

    Args:
        motion: the motion to resample.
        target_fps: the new frame rate (> 0).
        time_offset_s: where the first sample lies (>= 0, at most the input's duration).
        speed: playback speed (> 0; 1 keeps real time).

    Returns:
        A new Motion at ``target_fps`` with ``meta["resampled_from_fps"]`` (and, when not the
        defaults, ``meta["resample_time_offset_s"]`` and ``meta["playback_speed"]``) set; the
        input itself when the rate already matches and the defaults are used.

    Raises:
        ValueError: a non-positive rate or speed, or an offset past the last frame.

    Example:
        >>> sk = Skeleton(("root",), (-1,), np.zeros((1, 3)))
        >>> x = np.arange(9.0)[:, None, None] * [1.0, 0.0, 0.0]
        >>> m = Motion(sk, np.tile(np.eye(3), (9, 1, 1, 1)), x, fps=120.0)
        >>> resample_motion(m, 30.0, time_offset_s=1 / 120).local_translations_m[:, 0, 0]
        array([1., 5.])
    """
    if not (math.isfinite(target_fps) and target_fps > 0):
        raise ValueError(f"target_fps must be positive and finite, got {target_fps}")
    check_resample_args(time_offset_s, speed)
    default = time_offset_s == 0.0 and speed == 1.0
    if motion.fps == target_fps and default:
        return motion
    N = motion.num_frames
    start = time_offset_s * motion.fps  # in input frames
    if start > N - 1 + 1e-9:
        raise ValueError(
            f"time_offset_s={time_offset_s} lies past the last frame of {motion.source} "
            f"({N} frames at {motion.fps} fps)"
        )
    ratio = motion.fps * speed / target_fps  # input frames per output frame
    K = int(math.floor((N - 1 - start) / ratio + 1e-9)) + 1
    s = start + np.arange(K) * ratio
    i0 = np.minimum(np.floor(s + 1e-9).astype(np.int64), N - 1)
    w = s - i0
    w[np.abs(w) < 1e-9] = 0.0
    w = np.clip(w, 0.0, 1.0)
    i1 = np.minimum(i0 + 1, N - 1)
    T = motion.local_translations_m
    translations = (1.0 - w)[:, None, None] * T[i0] + w[:, None, None] * T[i1]
    rotations = motion.local_rotations[i0].copy()
    between = w > 0.0
    if between.any():
        R0 = motion.local_rotations[i0[between]]
        R1 = motion.local_rotations[i1[between]]
        rotations[between] = slerp_matrices(R0, R1, w[between][:, None])
    meta = dict(motion.meta)
    meta["resampled_from_fps"] = motion.fps
    if not default:
        meta["resample_time_offset_s"] = float(time_offset_s)
        meta["playback_speed"] = float(speed)
    return Motion(
        skeleton=motion.skeleton,
        local_rotations=rotations,
        local_translations_m=translations,
        fps=float(target_fps),
        source=motion.source,
        meta=meta,
    )
