"""AMC reading: Acclaim motion frames on an ASF skeleton, as a :class:`Motion` in our conventions.

The skeleton and the maths (joints at bone starts, ``R_parent_joint = C · M · C⁻¹``, units) are
in :mod:`egopose.skeleton.asf_reader`; the text → value table pass in
:mod:`egopose.skeleton.amc_frames`. This module builds the motion at the file's own rate
(resampling is :func:`egopose.motion.resample.resample_motion`, a layer up).

Design:

- **Header**: ``#`` comments (Latin-1 bytes welcome), ``:FULLY-SPECIFIED``, ``:DEGREES`` or
  ``:RADIANS`` (neither: the ASF's ``:units angle``); any other ``:`` keyword is an error.
- **Frames**: a line holding only a frame number opens a frame; frame numbers count up by one
  from the first. Each frame holds one line per bone that has a dof in the ASF (and ``root``
  when the root has values), in any order, ``name v1 v2 ...`` in the dof order (the root's in
  its ``order``). A bone missing from a frame, a bone the ASF does not have, a second line for a
  bone, a wrong number of values, a value that is not a finite number: an error naming the line
  (``:FULLY-SPECIFIED`` or not: a missing bone is never filled in).
- **Angles** may lie far past ±360° (HDM05's ``lhumerus -1291``): they become rotation
  matrices, which wrap; nothing is range-checked against the ASF's ``limits``.
- **Root**: ``TX TY TZ`` replace the ASF ``position`` component-wise (a world position, never
  turned by the root's rotation), ``RX RY RZ`` give ``M_root``.
- **Frame rate**: the AMC format stores none. ``fps`` if given; else a file name ending in
  ``_<take>_<fps>`` (HDM05: ``HDM_bd_squat1Reps_001_120.amc`` → 120); else
  :data:`DEFAULT_AMC_FPS` (120, the CMU and HDM05 rate). ``meta["fps_reason"]`` says which.
- **Skeleton**: an explicit ASF (an :class:`~egopose.skeleton.asf_reader.AsfInfo` or a path),
  else the single ``.asf`` in the AMC's folder (:func:`find_asf`).
- **Up axis, leading frames, root jumps**: as the BVH reader (``up_axis="z"`` rotates by
  ``Rx(-90°)``; a root step faster than
  :data:`~egopose.skeleton.bvh_reader.MAX_ROOT_SPEED_M_S` in the first
  :data:`~egopose.skeleton.bvh_reader.EARLY_JUMP_FRACTION` drops the frames before it, later
  ones are kept and reported in ``meta["warnings"]``).

Every problem with the content raises :class:`~egopose.skeleton.asf_reader.AsfAmcError` with
``path:line: message``.
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from egopose.skeleton.amc_frames import frame_number, parse_amc_frames, parse_amc_header
from egopose.skeleton.asf_reader import (
    AsfAmcError,
    AsfInfo,
    decode_mocap_bytes,
    euler_matrices,
    read_asf,
)
from egopose.skeleton.bvh_reader import EARLY_JUMP_FRACTION, MAX_ROOT_SPEED_M_S
from egopose.skeleton.types import Motion, Skeleton

__all__ = [
    "DEFAULT_AMC_FPS",
    "AmcInfo",
    "amc_fps",
    "find_asf",
    "load_amc",
    "parse_amc",
    "read_amc_info",
    "resolve_asf",
]

DEFAULT_AMC_FPS = 120.0
"""The frame rate of an AMC file whose name gives none (CMU and HDM05 capture at 120 fps)."""

_FPS_SUFFIX = re.compile(r"_\d+_(\d{1,4})$")
_FRAME_LINE = re.compile(r"^[^\S\n]*[0-9]+[^\S\n]*$", re.MULTILINE)  # as frame_number()
_Z_UP_TO_Y_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


@dataclass(frozen=True)
class AmcInfo:
    """An AMC file's header and frame count (no values parsed; for discovery and inspect).

    Attributes:
        source: the file.
        num_frames: frame-number lines in the file.
        first_frame: the first frame number.
        fully_specified: whether the header says ``:FULLY-SPECIFIED``.
        angle_unit: ``"deg"``, ``"rad"`` or ``""`` (not stated: the ASF's unit).
        fps: the rate from the file name or the default (:func:`amc_fps`).
        fps_reason: where ``fps`` came from.
    """

    source: str
    num_frames: int
    first_frame: int
    fully_specified: bool
    angle_unit: str
    fps: float
    fps_reason: str


def amc_fps(path: str | os.PathLike[str]) -> tuple[float, str]:
    """The rate of an AMC file from its name (``..._<take>_<fps>.amc``), else the default."""
    m = _FPS_SUFFIX.search(Path(path).stem)
    if m and int(m.group(1)) > 0:
        return float(m.group(1)), f"the file name's '_{m.group(1)}' suffix"
    return DEFAULT_AMC_FPS, f"the AMC default {DEFAULT_AMC_FPS:g} (the name gives no rate)"


def find_asf(amc_path: str | os.PathLike[str]) -> Path:
    """The single ``.asf`` file in the folder of ``amc_path``.

    Raises:
        AsfAmcError: none or several there (the message says to pass the skeleton).
    """
    folder = Path(amc_path).parent
    found = sorted(p for p in folder.iterdir() if p.suffix.lower() == ".asf" and p.is_file())
    if len(found) == 1:
        return found[0]
    what = "no .asf skeleton" if not found else f"{len(found)} .asf files"
    raise AsfAmcError(str(amc_path), None, f"{what} beside it in {folder}; pass the ASF file")


def _local_transforms(
    asf: AsfInfo, values: np.ndarray, degrees: bool
) -> tuple[np.ndarray, np.ndarray]:
    """Rotations ``(N, J, 3, 3)`` and translations ``(N, J, 3)``, file units and axes."""
    N, J = values.shape[0], asf.num_joints
    translations = np.broadcast_to(asf.offsets, (N, J, 3)).copy()
    rotations = np.broadcast_to(np.eye(3), (N, J, 3, 3)).copy()
    root_rot = [(c, k) for k, c in enumerate(asf.root_order) if c[0] == "r"]
    for k, c in enumerate(asf.root_order):
        if c[0] == "t":
            translations[:, 0, "xyz".index(c[1])] = values[:, k]
    if root_rot:
        seq = "".join(c[1] for c, _ in root_rot)
        M = euler_matrices(seq, values[:, [k for _, k in root_rot]], degrees=degrees)
        rotations[:, 0] = asf.root_C @ M @ asf.root_C.T
    groups: dict[tuple[str, ...], tuple[list[int], list[list[int]], list[np.ndarray]]] = {}
    col = len(asf.root_order)
    joint_of = {b: j for j, b in enumerate(asf.joint_bone) if b >= 0}
    for bi, bone in enumerate(asf.bones):
        if bone.dof:
            joints, cols, Cs = groups.setdefault(bone.dof, ([], [], []))
            joints.append(joint_of[bi])
            cols.append(list(range(col, col + len(bone.dof))))
            Cs.append(bone.C)
        col += len(bone.dof)
    for dof, (joints, cols, Cs) in groups.items():
        seq = "".join(d[1] for d in dof)
        M = euler_matrices(seq, values[:, np.asarray(cols)], degrees=degrees)  # (N, Jg, 3, 3)
        Cg = np.asarray(Cs)
        rotations[:, joints] = Cg @ M @ np.swapaxes(Cg, -1, -2)
    return rotations, translations


def parse_amc(
    text: str,
    asf: AsfInfo,
    source: str = "<string>",
    *,
    fps: float | None = None,
    units_to_m: float | None = None,
    drop_leading_frames: int = 0,
    up_axis: str = "y",
    drop_root_jumps: bool = True,
) -> Motion:
    """Parse AMC ``text`` on the skeleton ``asf`` into a :class:`Motion` (pure, no file access).

    See :func:`load_amc` for the arguments; ``source`` names the text in errors, in the Motion
    and (through :func:`amc_fps`) gives the frame rate when ``fps`` is ``None``.
    """
    if fps is not None and not (math.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be positive and finite, got {fps}")
    if units_to_m is not None and not (math.isfinite(units_to_m) and units_to_m > 0):
        raise ValueError(f"units_to_m must be positive and finite, got {units_to_m}")
    if drop_leading_frames < 0:
        raise ValueError(f"drop_leading_frames must be >= 0, got {drop_leading_frames}")
    if up_axis not in ("y", "z"):
        raise ValueError(f"up_axis must be 'y' or 'z', got {up_axis!r}")
    lines = text.lstrip("\ufeff").splitlines()
    fully, unit, start = parse_amc_header(lines, source)
    values, frames = parse_amc_frames(lines, start, asf, source)
    if fps is None:
        fps, fps_reason = amc_fps(source)
    else:
        fps_reason = "given by the caller"
    if units_to_m is None:
        units_to_m = asf.units_to_m
        units_reason = f"ASF :units length {asf.length_unit:g} (1/{asf.length_unit:g} inch)"
    else:
        units_reason = "given by the caller"
    if drop_leading_frames >= len(values):
        raise AsfAmcError(
            source,
            start + 1,
            f"drop_leading_frames={drop_leading_frames} leaves none of {len(values)} frames",
        )
    angle_unit = unit or asf.angle_unit
    with np.errstate(all="ignore"):
        rotations, translations = _local_transforms(
            asf, values[drop_leading_frames:], angle_unit == "deg"
        )
        offsets = asf.offsets * units_to_m
        translations = translations * units_to_m
        if up_axis == "z":
            translations = translations @ _Z_UP_TO_Y_UP.T
            offsets = offsets @ _Z_UP_TO_Y_UP.T
            rotations = _Z_UP_TO_Y_UP @ rotations @ _Z_UP_TO_Y_UP.T
        if not (np.isfinite(translations).all() and np.isfinite(rotations).all()):
            raise AsfAmcError(source, start + 1, "positions overflow after unit conversion")
        root = translations[:, 0]
        step = np.linalg.norm(np.diff(root, axis=0), axis=1)
        jumps = np.flatnonzero(~(step <= MAX_ROOT_SPEED_M_S / fps)) + 1
    early = jumps[jumps <= max(1, int(EARLY_JUMP_FRACTION * len(root)))]
    cut = int(early.max()) if (drop_root_jumps and early.size) else 0
    warnings = [
        f"root jumps {step[i - 1]:.3g} m between frames {frames[drop_leading_frames + i - 1]} "
        f"and {frames[drop_leading_frames + i]} (kept)"
        for i in jumps
        if i > cut
    ]
    meta: dict[str, Any] = {
        "format": "amc",
        "asf": asf.source,
        "source_fps": float(fps),
        "fps_reason": fps_reason,
        "num_frames_file": len(values),
        "first_frame_number": frames[0],
        "fully_specified": fully,
        "angle_unit": angle_unit,
        "units_to_m": float(units_to_m),
        "units_reason": units_reason,
        "up_axis": up_axis,
        "end_sites": tuple(n for n, e in zip(asf.names, asf.is_end_site, strict=True) if e),
        "dropped_leading_frames": drop_leading_frames,
        "root_jump_dropped_frames": cut,
        "warnings": warnings,
    }
    return Motion(
        skeleton=Skeleton(asf.names, asf.parents, offsets),
        local_rotations=np.ascontiguousarray(rotations[cut:]),
        local_translations_m=np.ascontiguousarray(translations[cut:]),
        fps=float(fps),
        source=source,
        meta=meta,
    )


def resolve_asf(
    amc_path: str | os.PathLike[str], asf: AsfInfo | str | os.PathLike[str] | None = None
) -> AsfInfo:
    """The skeleton of an AMC file: ``asf`` itself, read from its path, or, for ``None``, the
    single ``.asf`` beside the AMC (:func:`find_asf`)."""
    if isinstance(asf, AsfInfo):
        return asf
    return read_asf(find_asf(amc_path) if asf is None else asf)


def read_amc_info(path: str | os.PathLike[str], *, fps: float | None = None) -> AmcInfo:
    """The header and frame count of an AMC file (the values are not parsed).

    Raises:
        AsfAmcError: a malformed header, or no frames.
        OSError: the file cannot be read.
    """
    with open(path, "rb") as fh:
        lines = decode_mocap_bytes(fh.read()).splitlines()
    fully, unit, start = parse_amc_header(lines, str(path))
    count = len(_FRAME_LINE.findall("\n".join(lines[start:])))
    first = frame_number(lines[start].split())
    rate, reason = (fps, "given by the caller") if fps is not None else amc_fps(path)
    return AmcInfo(str(path), count, -1 if first is None else first, fully, unit, rate, reason)


def load_amc(
    path: str | os.PathLike[str],
    asf: AsfInfo | str | os.PathLike[str] | None = None,
    *,
    fps: float | None = None,
    units_to_m: float | None = None,
    drop_leading_frames: int = 0,
    up_axis: str = "y",
    drop_root_jumps: bool = True,
) -> Motion:
    """Read an AMC file into a :class:`Motion` (metres, +y up, the file's frame rate).

    Args:
        path: the ``.amc`` file (bytes decoded as Latin-1).
        asf: its skeleton: a parsed :class:`AsfInfo`, an ``.asf`` path, or ``None`` for the
            single ``.asf`` in the same folder (:func:`find_asf`).
        fps: the file's frame rate; ``None``: from the name, else 120 (:func:`amc_fps`).
        units_to_m: metres per file unit; ``None``: from the ASF's ``:units length``.
        drop_leading_frames: frames to drop at the start before anything else.
        up_axis: the file's up axis, ``"y"`` (CMU, HDM05) or ``"z"``.
        drop_root_jumps: drop the frames before an implausible root jump early in the file.

    Returns:
        The motion; ``meta`` holds the provenance (ASF, rate and its reason, units, warnings).

    Raises:
        AsfAmcError: the AMC or ASF is malformed (the message names the file and line).
        OSError: a file cannot be read.
    """
    skeleton = resolve_asf(path, asf)
    with open(path, "rb") as fh:
        text = decode_mocap_bytes(fh.read())
    return parse_amc(
        text,
        skeleton,
        str(path),
        fps=fps,
        units_to_m=units_to_m,
        drop_leading_frames=drop_leading_frames,
        up_axis=up_axis,
        drop_root_jumps=drop_root_jumps,
    )
