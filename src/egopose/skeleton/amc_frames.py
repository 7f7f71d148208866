"""AMC frames: the text of an AMC file as a table of values, one row per frame.

Design. :func:`parse_amc_header` reads the ``:`` keywords up to the first frame number.
:func:`parse_amc_frames` first tries a vectorised pass (:func:`_fast_frames`: every frame laid
out line for line as the first, the usual case, checked by line-start tokens, token counts, names
and frame numbers at their places), and otherwise reads line by line, which accepts every valid
layout (bones in any order per frame) and names the line of the first problem. The rules (frame
numbers count up by one, one line per bone with a dof, its dof count of values, finite numbers)
are in :mod:`egopose.skeleton.amc_reader`; turning the values into a motion is there too.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence

import numpy as np

from egopose.skeleton.asf_reader import AsfAmcError, AsfInfo

__all__ = ["frame_number", "parse_amc_frames", "parse_amc_header"]

_MAX_FRAME_DIGITS = 12
_LINE_START = re.compile(r"^[^\S\n]*(\S+)", re.MULTILINE)


def parse_amc_header(lines: Sequence[str], source: str) -> tuple[bool, str, int]:
    """``(fully_specified, angle unit or "", index of the first frame line)`` of an AMC's lines.

    Raises:
        AsfAmcError: an unknown keyword, a second angle unit, text before the first frame, or no
            frames.
    """
    fully, unit = False, ""
    for idx, line in enumerate(lines):
        toks = line.split()
        if not toks or toks[0].startswith("#"):
            continue
        key = toks[0].upper()
        if key.startswith(":"):
            if len(toks) > 1:
                raise AsfAmcError(source, idx + 1, f"unexpected text after {toks[0]}")
            if key == ":FULLY-SPECIFIED":
                fully = True
            elif key in (":DEGREES", ":RADIANS"):
                if unit:
                    raise AsfAmcError(source, idx + 1, f"second angle unit {toks[0]}")
                unit = "deg" if key == ":DEGREES" else "rad"
            else:
                raise AsfAmcError(source, idx + 1, f"unknown AMC keyword {toks[0][:40]!r}")
            continue
        if frame_number(toks) is None:
            raise AsfAmcError(
                source, idx + 1, f"expected a frame number, found {line.strip()[:40]!r}"
            )
        return fully, unit, idx
    raise AsfAmcError(source, len(lines), "no frames")


def frame_number(toks: list[str]) -> int | None:
    """The frame number of a line's tokens (one token of ASCII digits), -1 for one too long to
    be a frame number, ``None`` for any other line."""
    tok = toks[0]
    if len(toks) != 1 or not (tok.isascii() and tok.isdigit()):
        return None
    return int(tok) if len(tok) <= _MAX_FRAME_DIGITS else -1


def _layout(asf: AsfInfo) -> dict[str, tuple[int, int, int]]:
    """Bone name → (first column, value count, ASF line) of the per-frame value row."""
    out = {"root": (0, len(asf.root_order), 0)}
    col = len(asf.root_order)
    for b in asf.bones:
        out[b.name] = (col, len(b.dof), b.line)
        col += len(b.dof)
    return out


def _fast_frames(
    lines: Sequence[str], start: int, asf: AsfInfo, layout: dict[str, tuple[int, int, int]]
) -> tuple[np.ndarray, list[int]] | None:
    """The values and frame numbers of a regular file, every frame laid out line for line as
    the first, read in a few vectorised passes; ``None`` for anything else, which
    :func:`parse_amc_frames` reads line by line (and so locates every error)."""
    body = "\n".join(lines[start:])
    firsts = _LINE_START.findall(body)
    size = next((i for i, t in enumerate(firsts) if i and frame_number([t]) is not None), 0)
    size = size or len(firsts)
    first_rows = [t for t in (ln.split() for ln in lines[start : start + 4 * size]) if t][:size]
    if not size or len(first_rows) != size:
        return None
    pattern = [len(t) for t in first_rows]
    names = [t[0] for t in first_rows[1:]]
    needed = {n for n, (_, k, _) in layout.items() if k > 0}
    first = frame_number(first_rows[0])
    if (
        first is None
        or first < 0
        or len(firsts) % size
        or len(set(names)) != len(names)
        or not needed <= set(names)
        or any(
            n not in layout or layout[n][1] != k - 1
            for n, k in zip(names, pattern[1:], strict=True)
        )
        or any(_is_float(n) for n in names)
    ):
        return None
    N, K = len(firsts) // size, sum(pattern)
    frames = [str(f) for f in range(first, first + N)]
    if firsts != [v for f in frames for v in (f, *names)]:
        return None
    tokens = body.split()
    offsets = np.cumsum([0, *pattern[:-1]]).tolist()
    if len(tokens) != N * K or tokens[0::K] != frames:
        return None
    if any(tokens[o::K] != [n] * N for o, n in zip(offsets[1:], names, strict=True)):
        return None
    values = np.zeros((N, asf.num_values))
    try:
        for o, n, k in zip(offsets[1:], names, pattern[1:], strict=True):
            for i in range(k - 1):
                values[:, layout[n][0] + i] = np.array(tokens[o + 1 + i :: K], dtype=np.float64)
    except ValueError:
        return None
    return (values, list(range(first, first + N))) if np.isfinite(values).all() else None


def _is_float(tok: str) -> bool:
    try:
        float(tok)
    except ValueError:
        return False
    return True


def parse_amc_frames(
    lines: Sequence[str], start: int, asf: AsfInfo, source: str
) -> tuple[np.ndarray, list[int]]:
    """The values ``(N, asf.num_values)`` (the root's, then each bone's in file order) and the
    frame numbers of the frames from line index ``start`` on.

    Raises:
        AsfAmcError: the first problem, naming its line (module docstring).
    """
    layout = _layout(asf)
    fast = _fast_frames(lines, start, asf, layout)
    if fast is not None:
        return fast
    needed = [n for n, (_, k, _) in layout.items() if k > 0]
    C = asf.num_values
    rows: list[list[str]] = []
    frames: list[int] = []
    frame_line = 0
    seen: dict[str, int] = {}

    def close() -> None:
        missing = [n for n in needed if n not in seen]
        if missing:
            raise AsfAmcError(
                source,
                frame_line,
                f"frame {frames[-1]} has no line for bone {missing[0]!r}"
                + (f" (and {len(missing) - 1} more)" if len(missing) > 1 else ""),
            )

    row: list[str] = []
    for idx in range(start, len(lines)):
        toks = lines[idx].split()
        if not toks or toks[0].startswith("#"):
            continue
        ln = idx + 1
        number = frame_number(toks)
        if number is not None:
            if frames:
                close()
            if number < 0:
                raise AsfAmcError(source, ln, f"frame number {toks[0][:20]}... is too long")
            if frames and number != frames[-1] + 1:
                raise AsfAmcError(
                    source, ln, f"frame number {number} after {frames[-1]} (want {frames[-1] + 1})"
                )
            frames.append(number)
            frame_line = ln
            seen = {}
            row = [""] * C
            rows.append(row)
            continue
        name = toks[0]
        if name not in layout:
            raise AsfAmcError(source, ln, f"bone {name[:40]!r} is not in the skeleton {asf.source}")
        if name in seen:
            raise AsfAmcError(
                source, ln, f"second line for bone {name!r} in frame {frames[-1]} "
                            f"(first at line {seen[name]})"
            )  # fmt: skip
        col, k, asf_line = layout[name]
        if len(toks) - 1 != k:
            bone = asf.bone(name)
            dof = " ".join(asf.root_order if bone is None else bone.dof)
            where = f"{asf.source}:{asf_line}" if asf_line else asf.source
            raise AsfAmcError(
                source, ln, f"bone {name!r} has {len(toks) - 1} values; its dof in {where} "
                            f"declares {k} ({dof or 'none'})"
            )  # fmt: skip
        seen[name] = ln
        row[col : col + k] = toks[1:]
    close()
    try:
        values = np.array(rows, dtype=np.float64).reshape(len(rows), C)
    except ValueError:
        _locate_bad_number(lines, start, source)
        raise AsfAmcError(source, None, "values could not be parsed") from None
    finite = np.isfinite(values)
    if not finite.all():
        f = int(np.argmin(finite.all(axis=1)))
        _locate_bad_number(lines, start, source, frame=frames[f])
        raise AsfAmcError(source, None, f"frame {frames[f]} holds a value that is not finite")
    return values, frames


def _locate_bad_number(
    lines: Sequence[str], start: int, source: str, frame: int | None = None
) -> None:
    """Raise at the first bone line (of ``frame``, if given) with a non-number or non-finite."""
    current: int | None = None
    for idx in range(start, len(lines)):
        toks = lines[idx].split()
        if not toks or toks[0].startswith("#"):
            continue
        number = frame_number(toks)
        if number is not None:
            current = number
            continue
        if frame is not None and current != frame:
            continue
        for tok in toks[1:]:
            try:
                value = float(np.array(tok, dtype=np.float64))
            except ValueError:
                raise AsfAmcError(
                    source, idx + 1, f"value {tok[:40]!r} of bone {toks[0]!r} is not a number"
                ) from None
            if not math.isfinite(value):
                raise AsfAmcError(
                    source, idx + 1, f"value {tok[:40]!r} of bone {toks[0]!r} is not finite"
                )
