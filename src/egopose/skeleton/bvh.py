"""BVH reading and writing: the boundary where BVH conventions become ours.

Everything BVH-specific (Euler channels in degrees, file units, the file's up axis, End Sites,
position channels, frame times) is converted here into a :class:`~egopose.skeleton.types.Motion`
in our conventions (metres, +y up, rotation matrices, column vectors; docs/conventions.md), and
nowhere else.

Design:

- **Parsing** is split into a header pass (an explicit-stack parser over whitespace tokens, so no
  input can recurse or loop: every step consumes a token) and a vectorised MOTION pass (all lines
  split once, one ``np.array(..., float)`` over every value; per-line checks only locate errors).
  Every problem with the file's content raises :class:`BVHError` with ``path:line: message``.
- **Euler angles**: a joint's rotation channels are applied in the written order as intrinsic
  rotations, ``Zrotation Yrotation Xrotation`` → ``R_parent_joint = Rz(z) @ Ry(y) @ Rx(x)``,
  built for all frames at once (one batch per distinct channel order).
- **Position channels replace the OFFSET** component-wise (a joint with only ``Xposition`` keeps
  the y and z of its OFFSET). So the root's channels are its world position, and Bandai Namco's
  ``Hips`` position channels (its world position) are not added to its OFFSET.
- **End Sites** become joints named ``<parent>_End`` (made unique with ``_2``, ``_3``, ... if the
  file already uses the name), with no channels.
- **Up axis**: ``up_axis="z"`` maps file points ``(x, y, z) → (x, z, -y)`` with ``C = Rx(-90°)``;
  every offset/translation becomes ``C t`` and every local rotation ``C R Cᵀ``, so world points are
  ``C p`` and the skeleton's rest pose is expressed in our axes (local joint axes are re-expressed
  in our coordinates, which keeps "the head's local +z" meaning the same physical direction).
- **Units**: ``units_to_m`` if given, else a known rig (CMU's MotionBuilder conversion,
  Bandai Namco), else the factor (m, CMU ASF units, inch, cm, mm) that makes the median standing
  extent of the body closest to 1.7 m (log scale). The choice and the reason go into
  ``meta["units_to_m"]`` and ``meta["units_reason"]``. (The rest pose is not used for the size:
  Bandai's rest pose lies along +x, so only posed frames give an upright extent.)
- **Frame rate**: ``1 / Frame Time`` is snapped to the nearest integer when within 1e-4
  (relative), so ``.0083333`` reads as 120 fps and ``0.0333333`` as 30 fps.
- **Root jumps**: a step of the trajectory joint (the first joint whose position channels move,
  else the root) faster than :data:`MAX_ROOT_SPEED_M_S` within the first
  :data:`EARLY_JUMP_FRACTION` of the frames drops every frame before it (CMU 07_12 and 09_10 start
  with zeroed root frames); a later jump is kept and reported in ``meta["warnings"]``.
- **Resampling** (:func:`resample_motion`) is time based: output frame k is at ``t_k = k / fps_out``
  for every ``t_k ≤ (N - 1) / fps_in`` (the time of the last file frame), so the first frame is kept
  exactly and the last sample never extrapolates. Translations are interpolated linearly,
  rotations slerped; integer rate ratios (120 → 30) pick exact frames (every 4th). Two optional
  knobs serve training augmentation: ``time_offset_s`` starts the samples later (a *phase*: with
  ``k / fps_in`` the 30 fps samples of a 120 fps file start k file frames later, exactly as if k
  more leading frames were dropped) and ``speed`` reads the motion ``speed`` times faster
  (source time ``t_k = time_offset_s + speed · k / fps_out``, labelled ``fps_out``).
- **Writing** (:func:`write_bvh`) emits the root with 6 channels, other joints with 3 rotation
  channels (6 when their translation varies, e.g. Bandai's Hips), ``*_End`` leaves as End Sites,
  and replaces the target atomically.
"""

from __future__ import annotations

import io
import math
import os
import re
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from itertools import chain
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from egopose.atomic import atomic_open
from egopose.geometry import rot_x, rot_y, rot_z, slerp_matrices
from egopose.skeleton.types import Motion, Skeleton, forward_kinematics

__all__ = [
    "CMU_UNITS_TO_M",
    "EARLY_JUMP_FRACTION",
    "MAX_ROOT_SPEED_M_S",
    "BVHError",
    "BVHInfo",
    "detect_added_tpose",
    "load_bvh",
    "parse_bvh",
    "parse_bvh_header",
    "read_bvh_header",
    "resample_motion",
    "write_bvh",
]

CMU_UNITS_TO_M = 0.056444
"""CMU ASF units to metres (ASF ``length 0.45``: one unit is 1/0.45 inch)."""

MAX_ROOT_SPEED_M_S = 30.0
"""A trajectory step faster than this (1 m within 1/30 s) is a data glitch, not motion."""

EARLY_JUMP_FRACTION = 0.1
"""Root jumps within this leading fraction of the frames drop the frames before them."""

_REFERENCE_HEIGHT_M = 1.7
_MAX_FRAME_TIME_S = 10.0
_MIN_FRAME_TIME_S = 1e-5
_FPS_SNAP_RTOL = 1e-4

# name -> (kind, axis): kind 0 = position, 1 = rotation.
_CHANNELS = {
    f"{axis}{kind}": (k, a)
    for k, kind in enumerate(("position", "rotation"))
    for a, axis in enumerate("XYZ")
}
_CHANNELS_LOWER = {name.lower(): name for name in _CHANNELS}
_BASIC_ROTATIONS = (rot_x, rot_y, rot_z)

# File point (x, y, z) in a Z-up file -> ours (x, z, -y): Rx(-90 deg), written exactly.
_Z_UP_TO_Y_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])

# name-set signature -> (units_to_m, rig description)
_KNOWN_RIGS: tuple[tuple[frozenset[str], float, str], ...] = (
    (
        frozenset({"Hips", "LHipJoint", "RHipJoint", "LowerBack"}),
        CMU_UNITS_TO_M,
        "CMU MotionBuilder conversion (ASF units)",
    ),
    (
        frozenset({"joint_Root", "Hips", "UpperLeg_L", "Toes_R"}),
        0.01,
        "Bandai Namco motion dataset (cm)",
    ),
)
_UNIT_CANDIDATES: tuple[tuple[float, str], ...] = (
    (1.0, "m"),
    (CMU_UNITS_TO_M, "CMU ASF units"),
    (0.0254, "inch"),
    (0.01, "cm"),
    (0.001, "mm"),
)


class BVHError(ValueError):
    """A malformed or unsupported BVH file; the message reads ``path:line: message``."""

    def __init__(self, source: str, line: int | None, message: str) -> None:
        self.source = source
        self.line = line
        self.message = message
        where = f"{source}:{line}" if line is not None else source
        super().__init__(f"{where}: {message}")


@dataclass(frozen=True, eq=False)
class BVHInfo:
    """The HIERARCHY and frame header of a BVH file, in file units and file axes.

    Attributes:
        source: the file path (or the ``source`` given to :func:`parse_bvh_header`).
        names: joint names in file (depth-first) order; End Sites are ``<parent>_End``.
        parents: parent index per joint, -1 for the root.
        offsets: ``(J, 3)`` OFFSET per joint, file units and axes.
        channels: canonical channel names per joint (``"Xposition"``, ``"Zrotation"``, ...).
        is_end_site: whether each joint is an End Site.
        num_frames: the ``Frames:`` value.
        frame_time_s: the ``Frame Time:`` value.
        motion_line: 1-based line number of the first line after ``Frame Time``.
    """

    source: str
    names: tuple[str, ...]
    parents: tuple[int, ...]
    offsets: np.ndarray
    channels: tuple[tuple[str, ...], ...]
    is_end_site: tuple[bool, ...]
    num_frames: int
    frame_time_s: float
    motion_line: int = field(default=0, repr=False)

    @property
    def num_joints(self) -> int:
        return len(self.names)

    @property
    def num_channels(self) -> int:
        return sum(len(c) for c in self.channels)

    @property
    def fps(self) -> float:
        """``1 / frame_time_s``, snapped to an integer when within 1e-4 relative."""
        return _snap_fps(1.0 / self.frame_time_s)

    def describe(self) -> str:
        """A human-readable joint tree with channels (for ``egopose inspect``)."""
        depth = [0] * self.num_joints
        out = [
            f"{self.source}: {self.num_joints} joints, {self.num_channels} channels, "
            f"{self.num_frames} frames at {self.fps:g} fps ({self.num_frames / self.fps:.2f} s)"
        ]
        for j, (name, p) in enumerate(zip(self.names, self.parents, strict=True)):
            depth[j] = 0 if p < 0 else depth[p] + 1
            kind = "End Site" if self.is_end_site[j] else ("ROOT" if p < 0 else "JOINT")
            off = " ".join(f"{v:g}" for v in self.offsets[j])
            chans = f" [{' '.join(self.channels[j])}]" if self.channels[j] else ""
            out.append(f"{'  ' * depth[j]}{kind} {name} (offset {off}){chans}")
        return "\n".join(out)


def _snap_fps(fps: float) -> float:
    rounded = round(fps)
    if rounded > 0 and abs(fps - rounded) <= _FPS_SNAP_RTOL * fps:
        return float(rounded)
    return float(fps)


# --------------------------------------------------------------------------------------------
# Header


def _tokenize_line(line: str) -> list[str]:
    return line.replace("{", " { ").replace("}", " } ").split()


def _parse_float(tok: str, source: str, lineno: int, what: str) -> float:
    try:
        value = float(tok)
    except ValueError:
        raise BVHError(source, lineno, f"{what}: {tok!r} is not a number") from None
    if not math.isfinite(value):
        raise BVHError(source, lineno, f"{what}: {tok!r} is not finite")
    return value


def _parse_header(lines: Sequence[str], source: str) -> BVHInfo:
    """Parse HIERARCHY, ``Frames`` and ``Frame Time``; never recurses, each step eats a token."""
    tokens: list[tuple[str, int]] = []
    motion_idx = None
    for idx, line in enumerate(lines):
        toks = _tokenize_line(line)
        if toks and toks[0].upper() == "MOTION":
            if len(toks) > 1:
                raise BVHError(source, idx + 1, f"unexpected text after MOTION: {toks[1]!r}")
            motion_idx = idx
            break
        tokens.extend((t, idx + 1) for t in toks)
    last_line = len(lines) if motion_idx is None else motion_idx + 1

    names: list[str] = []
    parents: list[int] = []
    offsets: list[list[float] | None] = []
    channels: list[tuple[str, ...]] = []
    is_end: list[bool] = []
    name_lines: dict[str, int] = {}
    stack: list[int] = []  # joints whose '{' is open
    open_lines: list[int] = []
    i = 0
    n_tok = len(tokens)

    def tok_at(k: int, expect: str) -> tuple[str, int]:
        if k >= n_tok:
            raise BVHError(source, last_line, f"unexpected end of HIERARCHY, expected {expect}")
        return tokens[k]

    t, ln = tok_at(0, "HIERARCHY")
    if t.upper() != "HIERARCHY":
        raise BVHError(source, ln, f"expected HIERARCHY, found {t!r}")
    i = 1
    root_done = False
    while i < n_tok:
        t, ln = tokens[i]
        key = t.upper()
        if root_done:
            if key == "ROOT":
                raise BVHError(source, ln, "more than one ROOT is not supported")
            raise BVHError(source, ln, f"unexpected {t!r} after the ROOT joint was closed")
        if key in ("ROOT", "JOINT"):
            if key == "ROOT" and names:
                raise BVHError(source, ln, "ROOT inside a joint (only one ROOT is supported)")
            if key == "JOINT" and not names:
                raise BVHError(source, ln, "JOINT before ROOT")
            if stack and is_end[stack[-1]]:
                raise BVHError(source, ln, "an End Site cannot have child joints")
            # The name is the rest of the line up to '{'.
            k = i + 1
            name_toks = []
            while k < n_tok and tokens[k][1] == ln and tokens[k][0] != "{":
                name_toks.append(tokens[k][0])
                k += 1
            if not name_toks:
                raise BVHError(source, ln, f"{key} without a name")
            name = " ".join(name_toks)
            if name in name_lines:
                raise BVHError(
                    source, ln, f"duplicate joint name {name!r} (first at line {name_lines[name]})"
                )
            name_lines[name] = ln
            t2, ln2 = tok_at(k, "'{'")
            if t2 != "{":
                raise BVHError(source, ln2, f"expected '{{' after {key} {name}, found {t2!r}")
            parents.append(stack[-1] if stack else -1)
            names.append(name)
            offsets.append(None)
            channels.append(())
            is_end.append(False)
            stack.append(len(names) - 1)
            open_lines.append(ln2)
            i = k + 1
        elif key == "END":
            if not stack:
                raise BVHError(source, ln, "End Site outside a joint")
            if is_end[stack[-1]]:
                raise BVHError(source, ln, "an End Site cannot contain an End Site")
            t2, ln2 = tok_at(i + 1, "'Site'")
            if t2.upper() != "SITE":
                raise BVHError(source, ln2, f"expected 'Site' after 'End', found {t2!r}")
            t3, ln3 = tok_at(i + 2, "'{'")
            if t3 != "{":
                raise BVHError(source, ln3, f"expected '{{' after End Site, found {t3!r}")
            parents.append(stack[-1])
            names.append("")  # named once all file names are known
            offsets.append(None)
            channels.append(())
            is_end.append(True)
            stack.append(len(names) - 1)
            open_lines.append(ln3)
            i += 3
        elif key == "OFFSET":
            if not stack:
                raise BVHError(source, ln, "OFFSET outside a joint")
            j = stack[-1]
            if offsets[j] is not None:
                raise BVHError(source, ln, "second OFFSET for the same joint")
            vals = []
            for k in range(3):
                tv, lv = tok_at(i + 1 + k, "an OFFSET value")
                vals.append(_parse_float(tv, source, lv, "OFFSET"))
            offsets[j] = vals
            i += 4
        elif key == "CHANNELS":
            if not stack:
                raise BVHError(source, ln, "CHANNELS outside a joint")
            j = stack[-1]
            if is_end[j]:
                raise BVHError(source, ln, "an End Site cannot have CHANNELS")
            if channels[j]:
                raise BVHError(source, ln, "second CHANNELS for the same joint")
            tn, lnn = tok_at(i + 1, "the channel count")
            try:
                count = int(tn)
            except ValueError:
                raise BVHError(source, lnn, f"channel count {tn!r} is not an integer") from None
            if not 0 <= count <= 6:
                raise BVHError(source, lnn, f"channel count {count} is not in 0..6")
            chans = []
            for k in range(count):
                tc, lc = tok_at(i + 2 + k, "a channel name")
                canon = _CHANNELS_LOWER.get(tc.lower())
                if canon is None:
                    raise BVHError(source, lc, f"unknown channel name {tc!r}")
                if canon in chans:
                    raise BVHError(source, lc, f"channel {canon} repeated")
                chans.append(canon)
            channels[j] = tuple(chans)
            i += 2 + count
        elif t == "}":
            if not stack:
                raise BVHError(source, ln, "'}' without a matching '{'")
            j = stack.pop()
            open_lines.pop()
            if offsets[j] is None:
                raise BVHError(source, ln, f"joint {names[j] or 'End Site'!r} has no OFFSET")
            if not stack:
                root_done = True
            i += 1
        elif t == "{":
            raise BVHError(source, ln, "unexpected '{'")
        else:
            raise BVHError(source, ln, f"unexpected token {t!r} in HIERARCHY")
    if not names:
        raise BVHError(source, last_line, "HIERARCHY has no ROOT joint")
    if stack:
        raise BVHError(
            source,
            last_line,
            f"unexpected end of HIERARCHY: '{{' at line {open_lines[-1]} unclosed",
        )
    if motion_idx is None:
        raise BVHError(source, len(lines), "missing MOTION section")

    # End Site names: <parent>_End, unique against every name in the file.
    used = set(names)
    for j, end in enumerate(is_end):
        if end:
            base = f"{names[parents[j]]}_End"
            name, n = base, 1
            while name in used:
                n += 1
                name = f"{base}_{n}"
            used.add(name)
            names[j] = name

    if sum(len(c) for c in channels) == 0:
        raise BVHError(source, motion_idx + 1, "the HIERARCHY declares no channels")

    num_frames, frame_time, data_idx = _parse_frame_header(lines, motion_idx + 1, source)
    return BVHInfo(
        source=source,
        names=tuple(names),
        parents=tuple(parents),
        offsets=np.asarray(offsets, dtype=np.float64).reshape(-1, 3),
        channels=tuple(channels),
        is_end_site=tuple(is_end),
        num_frames=num_frames,
        frame_time_s=frame_time,
        motion_line=data_idx + 1,
    )


_FRAMES_RE = re.compile(r"^\s*frames\s*:\s*(\S*)\s*$", re.IGNORECASE)
_FRAME_TIME_RE = re.compile(r"^\s*frame\s+time\s*:\s*(\S*)\s*$", re.IGNORECASE)


def _parse_frame_header(lines: Sequence[str], start: int, source: str) -> tuple[int, float, int]:
    """``Frames:`` and ``Frame Time:`` (either order, blank lines allowed) after MOTION."""
    num_frames: int | None = None
    frame_time: float | None = None
    idx = start
    while idx < len(lines) and (num_frames is None or frame_time is None):
        line = lines[idx]
        ln = idx + 1
        idx += 1
        if not line.strip():
            continue
        if m := _FRAMES_RE.match(line):
            if num_frames is not None:
                raise BVHError(source, ln, "second 'Frames:' line")
            try:
                num_frames = int(m.group(1))
            except ValueError:
                raise BVHError(source, ln, f"Frames: {m.group(1)!r} is not an integer") from None
            if num_frames <= 0:
                raise BVHError(source, ln, f"Frames: {num_frames} (need at least one frame)")
        elif m := _FRAME_TIME_RE.match(line):
            if frame_time is not None:
                raise BVHError(source, ln, "second 'Frame Time:' line")
            frame_time = _parse_float(m.group(1), source, ln, "Frame Time")
            if not _MIN_FRAME_TIME_S <= frame_time <= _MAX_FRAME_TIME_S:
                raise BVHError(
                    source,
                    ln,
                    f"Frame Time: {frame_time:g} s is outside "
                    f"[{_MIN_FRAME_TIME_S:g}, {_MAX_FRAME_TIME_S:g}] s",
                )
        else:
            missing = "Frames" if num_frames is None else "Frame Time"
            raise BVHError(source, ln, f"expected '{missing}:', found {line.strip()[:40]!r}")
    if num_frames is None:
        raise BVHError(source, len(lines), "missing 'Frames:' line")
    if frame_time is None:
        raise BVHError(source, len(lines), "missing 'Frame Time:' line")
    return num_frames, frame_time, idx


def parse_bvh_header(text: str, source: str = "<string>") -> BVHInfo:
    """The joint tree, channels and frame header of BVH ``text`` (the motion is not parsed).

    Raises:
        BVHError: the header is malformed.
    """
    return _parse_header(text.lstrip("\ufeff").splitlines(), source)


def read_bvh_header(path: str | os.PathLike[str]) -> BVHInfo:
    """:func:`parse_bvh_header` of a file (reads only up to the frame header)."""
    lines: list[str] = []
    seen_motion = seen_frames = seen_time = False
    with open(path, encoding="utf-8", errors="replace") as fh:
        for line in fh:
            lines.append(line.rstrip("\r\n"))
            if not seen_motion:
                seen_motion = line.strip().upper() == "MOTION"
                continue
            seen_frames = seen_frames or bool(_FRAMES_RE.match(line))
            seen_time = seen_time or bool(_FRAME_TIME_RE.match(line))
            if seen_frames and seen_time:
                break
    if lines:
        lines[0] = lines[0].lstrip("\ufeff")
    return _parse_header(lines, str(path))


# --------------------------------------------------------------------------------------------
# Motion values


def _parse_values(lines: Sequence[str], info: BVHInfo) -> np.ndarray:
    """All motion values as ``(N, C)`` float64; errors name the offending line."""
    source, C, N = info.source, info.num_channels, info.num_frames
    start = info.motion_line - 1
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
            kind, axis = _CHANNELS[name]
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


def _descendants(parents: Sequence[int], j: int) -> list[int]:
    inside = [False] * len(parents)
    inside[j] = True
    for k in range(j + 1, len(parents)):
        if parents[k] >= 0 and inside[parents[k]]:
            inside[k] = True
    return [k for k, v in enumerate(inside) if v]


def _standing_extent(
    info: BVHInfo, rotations: np.ndarray, translations: np.ndarray, traj: int
) -> float:
    """Median over (up to 64) frames of the vertical (y) extent of the body, file units."""
    N = rotations.shape[0]
    frames = np.unique(np.linspace(0, N - 1, min(N, 64)).round().astype(int))
    skel = Skeleton(info.names, info.parents, info.offsets)
    with np.errstate(all="ignore"):
        _, p = forward_kinematics(skel, rotations[frames], translations[frames])
        body = p[:, _descendants(info.parents, traj), 1]
        return float(np.median(body.max(axis=1) - body.min(axis=1)))


def _choose_units(info: BVHInfo, extent: float) -> tuple[float, str]:
    names = set(info.names)
    if not (math.isfinite(extent) and extent > 0.0):
        raise BVHError(
            info.source, None, f"cannot infer units (body extent {extent:g}); pass units_to_m"
        )
    for signature, factor, rig in _KNOWN_RIGS:
        if signature <= names and 0.5 <= extent * factor <= 3.0:
            return factor, f"known rig: {rig}; body extent {extent * factor:.2f} m"
    factor, unit = min(
        _UNIT_CANDIDATES, key=lambda c: abs(math.log(extent * c[0] / _REFERENCE_HEIGHT_M))
    )
    return factor, (
        f"guessed {unit}: median standing extent {extent:.4g} file units → "
        f"{extent * factor:.2f} m, the closest to {_REFERENCE_HEIGHT_M} m"
    )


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
    target_fps: float | None = 30.0,
    drop_leading_frames: int = 0,
    units_to_m: float | None = None,
    up_axis: str = "y",
    drop_root_jumps: bool = True,
    time_offset_s: float = 0.0,
    speed: float = 1.0,
) -> Motion:
    """Parse BVH ``text`` into a :class:`Motion` in our conventions (pure, no file access).

    See :func:`load_bvh` for the arguments; ``source`` names the text in errors and the Motion.
    """
    if target_fps is not None and not (math.isfinite(target_fps) and target_fps > 0):
        raise ValueError(f"target_fps must be positive and finite, got {target_fps}")
    if drop_leading_frames < 0:
        raise ValueError(f"drop_leading_frames must be >= 0, got {drop_leading_frames}")
    if units_to_m is not None and not (math.isfinite(units_to_m) and units_to_m > 0):
        raise ValueError(f"units_to_m must be positive and finite, got {units_to_m}")
    if up_axis not in ("y", "z"):
        raise ValueError(f"up_axis must be 'y' or 'z', got {up_axis!r}")
    _check_resample_args(time_offset_s, speed)

    lines = text.lstrip("\ufeff").splitlines()
    info = _parse_header(lines, source)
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
            extent = _standing_extent(info, rotations, translations, traj)
            units_to_m, reason = _choose_units(info, extent)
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

    motion = Motion(
        skeleton=Skeleton(info.names, info.parents, offsets),
        local_rotations=np.ascontiguousarray(rotations),
        local_translations_m=np.ascontiguousarray(translations),
        fps=fps,
        source=source,
        meta=meta,
    )
    if target_fps is not None or time_offset_s != 0.0 or speed != 1.0:
        out_fps = fps if target_fps is None else target_fps
        motion = resample_motion(motion, out_fps, time_offset_s=time_offset_s, speed=speed)
    return motion


def load_bvh(
    path: str | os.PathLike[str],
    *,
    target_fps: float | None = 30.0,
    drop_leading_frames: int = 0,
    units_to_m: float | None = None,
    up_axis: str = "y",
    drop_root_jumps: bool = True,
    time_offset_s: float = 0.0,
    speed: float = 1.0,
) -> Motion:
    """Read a BVH file into a :class:`Motion` (metres, +y up; docs/conventions.md).

    Args:
        path: the file.
        target_fps: resample to this rate (:func:`resample_motion`); ``None`` keeps the file's.
        drop_leading_frames: frames to drop at the start before anything else (1 for CMU's
            added T-pose; ``meta["added_tpose_detected"]`` reports such a frame).
        units_to_m: metres per file unit; ``None`` infers it (module docstring) and records
            ``meta["units_to_m"]`` and ``meta["units_reason"]``.
        up_axis: the file's up axis, ``"y"`` or ``"z"`` (converted to our +y).
        drop_root_jumps: drop the frames before an implausible trajectory jump early in the file.
        time_offset_s: start resampling this late, counted from the first kept frame (after
            ``drop_leading_frames`` and a root-jump cut); :func:`resample_motion`.
        speed: playback speed of the resampling (> 1 plays faster); :func:`resample_motion`.
            With a non-default ``time_offset_s`` or ``speed`` and ``target_fps=None`` the
            motion is resampled at the file's rate.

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
        target_fps=target_fps,
        drop_leading_frames=drop_leading_frames,
        units_to_m=units_to_m,
        up_axis=up_axis,
        drop_root_jumps=drop_root_jumps,
        time_offset_s=time_offset_s,
        speed=speed,
    )


def _check_resample_args(time_offset_s: float, speed: float) -> None:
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
    _check_resample_args(time_offset_s, speed)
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


def _check_name(name: str) -> None:
    if not name or any(c in name for c in "{}") or name != " ".join(name.split()):
        raise ValueError(f"joint name {name!r} cannot be written to BVH")


def write_bvh(
    motion: Motion,
    path: str | os.PathLike[str],
    *,
    euler_order: str = "ZYX",
    units_per_m: float = 100.0,
) -> None:
    """Write ``motion`` as a BVH file, replacing ``path`` atomically.

    The root gets 6 channels (``Xposition Yposition Zposition`` + the rotations in
    ``euler_order``), other joints 3 rotation channels, plus position channels when their
    translation varies over frames or differs from their offset. Leaves named ``<parent>_End``
    whose translation is their offset become End Sites (read back under the same name); other
    leaves (Mixamo's ``HeadTop_End``) stay named leaf JOINTs. Joints are written
    depth first, which is the order a reader sees. Axes are ours (+y up).

    Args:
        motion: the motion to write.
        path: the target file; a temporary file in the same folder is renamed onto it.
        euler_order: the rotation channel order, a permutation of ``"XYZ"`` (intrinsic, as read).
        units_per_m: file units per metre (100 writes centimetres).
    """
    order = euler_order.upper()
    if sorted(order) != ["X", "Y", "Z"]:
        raise ValueError(f"euler_order must be a permutation of 'XYZ', got {euler_order!r}")
    if not (math.isfinite(units_per_m) and units_per_m > 0):
        raise ValueError(f"units_per_m must be positive and finite, got {units_per_m}")
    skel = motion.skeleton
    J, N = skel.num_joints, motion.num_frames
    for name in skel.names:
        _check_name(name)
    children: list[list[int]] = [[] for _ in range(J)]
    for j, p in enumerate(skel.parents):
        if p >= 0:
            children[p].append(j)
    T = motion.local_translations_m
    fixed = np.all(np.abs(T - skel.offsets_m[None]) <= 1e-12, axis=(0, 2))
    end_site = [
        j > 0
        and not children[j]
        and re.fullmatch(re.escape(skel.names[skel.parents[j]]) + r"_End(_\d+)?", skel.names[j])
        is not None
        and bool(fixed[j])
        for j in range(J)
    ]
    # Other leaves (e.g. Mixamo's HeadTop_End) stay JOINTs, since BVH cannot name an End Site.
    rot_names = tuple(f"{a}rotation" for a in order)
    pos_names = ("Xposition", "Yposition", "Zposition")

    out = ["HIERARCHY"]
    columns: list[tuple[int, bool]] = []  # (joint, has position channels) in file order
    stack: list[tuple[int, int, bool]] = [(0, 0, False)]  # (joint, depth, closing)
    while stack:
        j, depth, closing = stack.pop()
        ind = "\t" * depth
        if closing:
            out.append(f"{ind}}}")
            continue
        off = " ".join(f"{v:.10g}" for v in skel.offsets_m[j] * units_per_m)
        if end_site[j]:
            out += [f"{ind}End Site", f"{ind}{{", f"{ind}\tOFFSET {off}", f"{ind}}}"]
            continue
        has_pos = j == 0 or not bool(fixed[j])
        chans = (pos_names if has_pos else ()) + rot_names
        out += [
            f"{ind}{'ROOT' if j == 0 else 'JOINT'} {skel.names[j]}",
            f"{ind}{{",
            f"{ind}\tOFFSET {off}",
            f"{ind}\tCHANNELS {len(chans)} {' '.join(chans)}",
        ]
        columns.append((j, has_pos))
        stack.append((j, depth, True))
        stack.extend((c, depth + 1, False) for c in reversed(children[j]))

    joints = [j for j, _ in columns]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # gimbal lock: the matrix is still exact
        eul = Rotation.from_matrix(motion.local_rotations[:, joints].reshape(-1, 3, 3)).as_euler(
            order, degrees=True
        )
    eul = eul.reshape(N, len(joints), 3)
    blocks = []
    for k, (j, has_pos) in enumerate(columns):
        if has_pos:
            blocks.append(T[:, j] * units_per_m)
        blocks.append(eul[:, k])
    data = np.concatenate(blocks, axis=1)
    buf = io.StringIO()
    np.savetxt(buf, data, fmt="%.10g", delimiter=" ")
    out += ["MOTION", f"Frames: {N}", f"Frame Time: {1.0 / motion.fps:.12g}"]
    text = "\n".join(out) + "\n" + buf.getvalue()

    with atomic_open(path, "w") as fh:
        fh.write(text)
