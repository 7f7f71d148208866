"""BVH reading: the boundary where BVH conventions become ours.

Everything BVH-specific (Euler channels in degrees, file units, the file's up axis, End Sites,
position channels) is converted here into a :class:`~egopose.skeleton.types.Motion` in our
conventions (metres, +y up, rotation matrices, column vectors; docs/conventions.md), and nowhere
else. The motion keeps the file's frame rate; resampling to another rate (and the phase and
playback-speed augmentations) is :func:`egopose.motion.resample.resample_motion`.

Design:

- **Header** (joint tree, channels, frame header): :mod:`egopose.skeleton.bvh_header`. The
  MOTION pass is vectorised: all lines split once, one ``np.array(..., float)`` over every
  value; per-line checks only locate errors. Every problem with the file's content raises
  :class:`~egopose.skeleton.bvh_header.BVHError` with ``path:line: message``.
- **Euler angles**: a joint's rotation channels are applied in the written order as intrinsic
  rotations, ``Zrotation Yrotation Xrotation`` → ``R_parent_joint = Rz(z) @ Ry(y) @ Rx(x)``,
  built for all frames at once (one batch per distinct channel order).
- **Position channels replace the OFFSET** component-wise (a joint with only ``Xposition`` keeps
  the y and z of its OFFSET). So the root's channels are its world position, and Bandai Namco's
  ``Hips`` position channels (its world position) are not added to its OFFSET.
- **Up axis**: ``up_axis="z"`` maps file points ``(x, y, z) → (x, z, -y)`` with ``C = Rx(-90°)``;
  every offset/translation becomes ``C t`` and every local rotation ``C R Cᵀ``, so world points are
  ``C p`` and the skeleton's rest pose is expressed in our axes (local joint axes are re-expressed
  in our coordinates, which keeps "the head's local +z" meaning the same physical direction).
- **Units**: ``units_to_m`` if given, else inferred (:mod:`egopose.skeleton.bvh_units`). The
  choice and the reason go into ``meta["units_to_m"]`` and ``meta["units_reason"]``.
- **Root jumps**: a step of the trajectory joint (the first joint whose position channels move,
  else the root) faster than :data:`MAX_ROOT_SPEED_M_S` within the first
  :data:`EARLY_JUMP_FRACTION` of the frames drops every frame before it (CMU 07_12 and 09_10 start
  with zeroed root frames); a later jump is kept and reported in ``meta["warnings"]``.
"""

from __future__ import annotations

import math
import os
import warnings
from collections.abc import Sequence
from itertools import chain
from typing import Any

import numpy as np

from egopose.geometry import rot_x, rot_y, rot_z
from egopose.skeleton.bvh_header import CHANNELS, BVHError, BVHInfo, parse_header_lines
from egopose.skeleton.bvh_units import choose_units, standing_extent
from egopose.skeleton.types import Motion, Skeleton

__all__ = [
    "EARLY_JUMP_FRACTION",
    "MAX_ROOT_SPEED_M_S",
    "detect_added_tpose",
    "load_bvh",
    "parse_bvh",
]

MAX_ROOT_SPEED_M_S = 30.0
"""A trajectory step faster than this (1 m within 1/30 s) is a data glitch, not motion."""

EARLY_JUMP_FRACTION = 0.1
"""Root jumps within this leading fraction of the frames drop the frames before them."""

_BASIC_ROTATIONS = (rot_x, rot_y, rot_z)

# File point (x, y, z) in a Z-up file -> ours (x, z, -y): Rx(-90 deg), written exactly.
_Z_UP_TO_Y_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


def _parse_values(lines: Sequence[str], info: BVHInfo) -> np.ndarray:
    """All motion values as ``(N, C)`` float64; errors name the offending line."""
    source, C, N = info.source, info.num_channels, info.num_frames
    start = info.motion_line - 1
    if N > 0:
        # The fast path (numpy's C parser, the same float64 values); any file it does not
        # read as N finite rows of C values goes the line-by-line way, whose errors name lines.
        try:
            with warnings.catch_warnings():  # "input contained no data": the slow path says why
                warnings.simplefilter("ignore", UserWarning)
                fast = np.loadtxt(lines[start:], dtype=np.float64, ndmin=2, comments=None)
        except ValueError:
            fast = None
        if fast is not None and fast.shape == (N, C) and np.isfinite(fast).all():
            return fast
    rows: list[list[str]] = []
    row_lines: list[int] = []
    for idx in range(start, len(lines)):
        toks = lines[idx].split()
        if toks:
            rows.append(toks)
            row_lines.append(idx + 1)
    if len(rows) < N:
        raise BVHError(
            source,
            len(lines),
            f"truncated: 'Frames: {N}' but only {len(rows)} motion lines",
        )
    if len(rows) > N:
        raise BVHError(source, row_lines[N], f"more motion lines than 'Frames: {N}'")
    for r, toks in enumerate(rows):
        if len(toks) != C:
            raise BVHError(
                source, row_lines[r], f"motion line has {len(toks)} values, expected {C}"
            )
    try:
        values = np.array(list(chain.from_iterable(rows)), dtype=np.float64).reshape(N, C)
    except ValueError:
        for r, toks in enumerate(rows):
            for tok in toks:
                try:
                    np.array(tok, dtype=np.float64)
                except ValueError:
                    raise BVHError(
                        source, row_lines[r], f"motion value {tok!r} is not a number"
                    ) from None
        raise BVHError(source, None, "motion values could not be parsed") from None
    finite = np.isfinite(values)
    if not finite.all():
        r = int(np.argmin(finite.all(axis=1)))
        bad = values[r][~finite[r]][0]
        raise BVHError(source, row_lines[r], f"motion value {bad} is not finite")
    return values


def detect_added_tpose(values: np.ndarray, info: BVHInfo) -> bool:
    """Whether frame 0 looks like a synthetic pose added by a converter (CMU's T-pose).

    The test: every frame-0 rotation value is a whole number of degrees while the next (up to 10)
    frames are not all whole (CMU 07_12 and 09_10 follow the T-pose with zeroed frames).
    Captured frames (CMU writes 4 decimals) essentially never satisfy it.

    Args:
        values: ``(N, C)`` raw channel values, as in the file.
        info: the file's header.
    """
    values = np.asarray(values, dtype=np.float64)
    rot_cols = [
        k for k, c in enumerate(chain.from_iterable(info.channels)) if c.endswith("rotation")
    ]
    if values.shape[0] < 2 or not rot_cols:
        return False
    v0, later = values[0, rot_cols], values[1:11, rot_cols]
    return bool(np.all(v0 == np.round(v0)) and np.any(later != np.round(later)))


def _local_transforms(info: BVHInfo, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotations ``(N, J, 3, 3)`` and translations ``(N, J, 3)`` (file units and axes)."""
    N, J = values.shape[0], info.num_joints
    translations = np.broadcast_to(info.offsets, (N, J, 3)).copy()
    rotations = np.broadcast_to(np.eye(3), (N, J, 3, 3)).copy()
    pos_j, pos_axis, pos_col = [], [], []
    by_order: dict[tuple[int, ...], tuple[list[int], list[list[int]]]] = {}
    col = 0
    for j, chans in enumerate(info.channels):
        rot_axes, rot_cols = [], []
        for name in chans:
            kind, axis = CHANNELS[name]
            if kind == 0:
                pos_j.append(j)
                pos_axis.append(axis)
                pos_col.append(col)
            else:
                rot_axes.append(axis)
                rot_cols.append(col)
            col += 1
        if rot_axes:
            joints, cols = by_order.setdefault(tuple(rot_axes), ([], []))
            joints.append(j)
            cols.append(rot_cols)
    if pos_j:
        translations[:, pos_j, pos_axis] = values[:, pos_col]
    with np.errstate(all="ignore"):
        for order, (joints, cols) in by_order.items():
            angles = np.deg2rad(values[:, np.asarray(cols)])  # (N, Jg, k)
            R = _BASIC_ROTATIONS[order[0]](angles[..., 0])
            for k in range(1, len(order)):
                R = R @ _BASIC_ROTATIONS[order[k]](angles[..., k])
            rotations[:, joints] = R
    return rotations, translations


def _trajectory_joint(info: BVHInfo, translations: np.ndarray) -> int:
    """The first joint whose position channels move (the root unless it is a static holder)."""
    for j, chans in enumerate(info.channels):
        if any(c.endswith("position") for c in chans):
            t = translations[:, j]
            if np.ptp(t, axis=0).max(initial=0.0) > 0.0:
                return j
    return 0


def _world_positions(
    parents: Sequence[int], rotations: np.ndarray, translations: np.ndarray, j: int
) -> np.ndarray:
    """World positions ``(N, 3)`` of joint ``j`` through its ancestor chain only."""
    chain_ = [j]
    while parents[chain_[-1]] >= 0:
        chain_.append(parents[chain_[-1]])
    chain_.reverse()
    p = translations[:, chain_[0]].copy()
    R = rotations[:, chain_[0]]
    for k in chain_[1:]:
        p = p + np.einsum("nij,nj->ni", R, translations[:, k])
        R = R @ rotations[:, k]
    return p


def _root_jumps(positions_m: np.ndarray, fps: float) -> np.ndarray:
    """Frame indices i where the step from frame i-1 to i exceeds the speed bound."""
    if len(positions_m) < 2:
        return np.zeros(0, dtype=int)
    with np.errstate(all="ignore"):
        step = np.linalg.norm(np.diff(positions_m, axis=0), axis=1)
    return np.flatnonzero(~(step <= MAX_ROOT_SPEED_M_S / fps)) + 1


# --------------------------------------------------------------------------------------------
# Public API


def parse_bvh(
    text: str,
    source: str = "<string>",
    *,
    drop_leading_frames: int = 0,
    units_to_m: float | None = None,
    up_axis: str = "y",
    drop_root_jumps: bool = True,
) -> Motion:
    """Parse BVH ``text`` into a :class:`Motion` in our conventions (pure, no file access).

    See :func:`load_bvh` for the arguments; ``source`` names the text in errors and the Motion.
    """
    if drop_leading_frames < 0:
        raise ValueError(f"drop_leading_frames must be >= 0, got {drop_leading_frames}")
    if units_to_m is not None and not (math.isfinite(units_to_m) and units_to_m > 0):
        raise ValueError(f"units_to_m must be positive and finite, got {units_to_m}")
    if up_axis not in ("y", "z"):
        raise ValueError(f"up_axis must be 'y' or 'z', got {up_axis!r}")

    lines = text.lstrip("\ufeff").splitlines()
    info = parse_header_lines(lines, source)
    values = _parse_values(lines, info)
    fps = info.fps
    meta: dict[str, Any] = {
        "source_fps": fps,
        "frame_time_s": info.frame_time_s,
        "num_frames_file": info.num_frames,
        "up_axis": up_axis,
        "added_tpose_detected": detect_added_tpose(values, info),
        "end_sites": tuple(n for n, e in zip(info.names, info.is_end_site, strict=True) if e),
        "warnings": [],
    }
    if drop_leading_frames >= len(values):
        raise BVHError(
            source,
            info.motion_line,
            f"drop_leading_frames={drop_leading_frames} leaves none of {len(values)} frames",
        )
    values = values[drop_leading_frames:]
    meta["dropped_leading_frames"] = drop_leading_frames

    # Overflowing values (1e308 in a file) must end as a BVHError, not as warnings.
    with np.errstate(all="ignore"):
        rotations, translations = _local_transforms(info, values)
        offsets = info.offsets
        if up_axis == "z":
            C = _Z_UP_TO_Y_UP
            translations = translations @ C.T
            offsets = offsets @ C.T
            rotations = C @ rotations @ C.T
        traj = _trajectory_joint(info, translations)
        if units_to_m is None:
            extent = standing_extent(info, rotations, translations, traj)
            units_to_m, reason = choose_units(info, extent)
        else:
            reason = "given by the caller"
        meta["units_to_m"] = units_to_m
        meta["units_reason"] = reason
        translations = translations * units_to_m
        offsets = offsets * units_to_m
        traj_m = _world_positions(info.parents, rotations, translations, traj)
        finite = [np.isfinite(a).all() for a in (translations, offsets, traj_m)]
        if not all(finite):
            raise BVHError(source, info.motion_line, "positions overflow after unit conversion")
        jumps = _root_jumps(traj_m, fps)
        early = jumps[jumps <= max(1, int(EARLY_JUMP_FRACTION * len(traj_m)))]
        cut = int(early.max()) if (drop_root_jumps and early.size) else 0
        for i in jumps:
            if i > cut:
                meta["warnings"].append(
                    f"trajectory joint {info.names[traj]!r} jumps "
                    f"{np.linalg.norm(traj_m[i] - traj_m[i - 1]):.3g} m between frames "
                    f"{i - 1 + drop_leading_frames} and {i + drop_leading_frames} (kept)"
                )
        meta["root_jump_dropped_frames"] = cut
        rotations, translations = rotations[cut:], translations[cut:]

    return Motion(
        skeleton=Skeleton(info.names, info.parents, offsets),
        local_rotations=np.ascontiguousarray(rotations),
        local_translations_m=np.ascontiguousarray(translations),
        fps=fps,
        source=source,
        meta=meta,
    )


def load_bvh(
    path: str | os.PathLike[str],
    *,
    drop_leading_frames: int = 0,
    units_to_m: float | None = None,
    up_axis: str = "y",
    drop_root_jumps: bool = True,
) -> Motion:
    """Read a BVH file into a :class:`Motion` (metres, +y up, the file's frame rate).

    To resample (and for the phase and playback-speed augmentations) pass the result to
    :func:`egopose.motion.resample.resample_motion`, or read with
    :func:`egopose.motion.bvh_loading.load_motion`.

    Args:
        path: the file.
        drop_leading_frames: frames to drop at the start before anything else (1 for CMU's
            added T-pose; ``meta["added_tpose_detected"]`` reports such a frame).
        units_to_m: metres per file unit; ``None`` infers it (module docstring) and records
            ``meta["units_to_m"]`` and ``meta["units_reason"]``.
        up_axis: the file's up axis, ``"y"`` or ``"z"`` (converted to our +y).
        drop_root_jumps: drop the frames before an implausible trajectory jump early in the file.

    Returns:
        The motion; ``meta`` holds the provenance (file rate, units, dropped frames, warnings).

    Raises:
        BVHError: the file's content is malformed (the message names the file and line).
        OSError: the file cannot be read.
    """
    with open(path, encoding="utf-8", errors="replace") as fh:
        text = fh.read()
    return parse_bvh(
        text,
        str(path),
        drop_leading_frames=drop_leading_frames,
        units_to_m=units_to_m,
        up_axis=up_axis,
        drop_root_jumps=drop_root_jumps,
    )
