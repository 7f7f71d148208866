"""BVH header reading: the HIERARCHY (joint tree, OFFSETs, CHANNELS) and the frame header.

Design:

- **Parsing** is an explicit-stack parser over whitespace tokens, so no input can recurse or
  loop: every step consumes a token. Every problem with the file's content raises
  :class:`BVHError` with ``path:line: message``.
- **End Sites** become joints named ``<parent>_End`` (made unique with ``_2``, ``_3``, ... if the
  file already uses the name), with no channels.
- **Frame rate**: ``1 / Frame Time`` is snapped to the nearest integer when within 1e-4
  (relative), so ``.0083333`` reads as 120 fps and ``0.0333333`` as 30 fps.

The MOTION values and the conversion into our conventions: :mod:`egopose.skeleton.bvh_reader`.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from egopose.skeleton.mocap_errors import MocapFileError

__all__ = [
    "CHANNELS",
    "BVHError",
    "BVHInfo",
    "parse_bvh_header",
    "parse_header_lines",
    "read_bvh_header",
]

_MAX_FRAME_TIME_S = 10.0
_MIN_FRAME_TIME_S = 1e-5
_FPS_SNAP_RTOL = 1e-4

CHANNELS: dict[str, tuple[int, int]] = {
    f"{axis}{kind}": (k, a)
    for k, kind in enumerate(("position", "rotation"))
    for a, axis in enumerate("XYZ")
}
"""Canonical channel name -> ``(kind, axis)``: kind 0 = position, 1 = rotation; axis 0..2 = XYZ."""
_CHANNELS_LOWER = {name.lower(): name for name in CHANNELS}


class BVHError(MocapFileError):
    """A malformed or unsupported BVH file; the message reads ``path:line: message``."""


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


def parse_header_lines(lines: Sequence[str], source: str) -> BVHInfo:
    """Parse HIERARCHY, ``Frames`` and ``Frame Time`` of a file's lines (no trailing newlines).

    Never recurses; each step eats a token.
    """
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
    return parse_header_lines(text.lstrip("\ufeff").splitlines(), source)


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
    return parse_header_lines(lines, str(path))
