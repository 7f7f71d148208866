"""Reading mocap files (BVH, ASF/AMC) at a target frame rate: the skeleton layer's readers plus
resampling.

Design: one dispatch by extension: an ``.amc`` path is read by
:func:`egopose.skeleton.amc_reader.load_amc` (its skeleton: ``asf``, else the single ``.asf`` in
its folder; its rate: ``source_fps``, else from the file name, else 120), anything else by
:func:`egopose.skeleton.bvh_reader.load_bvh`; both convert the file into our conventions at the
file's own rate. :func:`load_motion` then resamples it (:func:`~egopose.motion.resample.
resample_motion`), after the leading-frame drop and the root-jump cut, so ``time_offset_s`` is
counted from the first kept frame. :func:`load_body_poses` resolves the rig from the file's
header first, so the rig's defaults apply to the load (CMU: drop frame 0, the added T-pose), and
ends in :func:`egopose.skeleton.body.body_poses` (height-normalised, body and head frames).
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from egopose.motion.resample import check_resample_args, resample_motion
from egopose.skeleton.amc_reader import load_amc, resolve_asf
from egopose.skeleton.asf_reader import AsfAmcError, AsfInfo
from egopose.skeleton.body import body_poses
from egopose.skeleton.bvh_header import read_bvh_header
from egopose.skeleton.bvh_reader import load_bvh
from egopose.skeleton.height import REFERENCE_HEIGHT_M
from egopose.skeleton.rig_detection import resolve_rig
from egopose.skeleton.rig_mapping import RigMapping
from egopose.skeleton.types import BodyPoses, Motion, Skeleton

__all__ = ["is_amc", "load_body_poses", "load_motion"]


def is_amc(path: str | os.PathLike[str]) -> bool:
    """Whether ``path`` is read as an AMC motion (its extension is ``.amc``, any case)."""
    return Path(path).suffix.lower() == ".amc"


def _check_format_args(path: str | os.PathLike[str], asf: object, source_fps: float | None) -> None:
    if Path(path).suffix.lower() == ".asf":
        raise AsfAmcError(
            str(path), None, "an .asf file is a skeleton without motion; give an .amc file"
        )
    if not is_amc(path) and (asf is not None or source_fps is not None):
        raise ValueError(f"{path}: asf and source_fps apply to .amc files only")
    if source_fps is not None and not (math.isfinite(source_fps) and source_fps > 0):
        raise ValueError(f"source_fps must be positive and finite, got {source_fps}")


def load_motion(
    path: str | os.PathLike[str],
    *,
    target_fps: float | None = 30.0,
    drop_leading_frames: int = 0,
    units_to_m: float | None = None,
    up_axis: str = "y",
    drop_root_jumps: bool = True,
    time_offset_s: float = 0.0,
    speed: float = 1.0,
    asf: AsfInfo | str | os.PathLike[str] | None = None,
    source_fps: float | None = None,
) -> Motion:
    """Read a BVH or AMC file into a :class:`Motion` (metres, +y up) at ``target_fps``.

    Args:
        path: the file; ``.amc`` is read as AMC (module docstring), anything else as BVH.
        target_fps: resample to this rate (:func:`resample_motion`); ``None`` keeps the file's.
        drop_leading_frames, units_to_m, up_axis, drop_root_jumps: as
            :func:`~egopose.skeleton.bvh_reader.load_bvh`.
        time_offset_s: start resampling this late, counted from the first kept frame (after
            ``drop_leading_frames`` and a root-jump cut); :func:`resample_motion`.
        speed: playback speed of the resampling (> 1 plays faster); :func:`resample_motion`.
            With a non-default ``time_offset_s`` or ``speed`` and ``target_fps=None`` the
            motion is resampled at the file's rate.
        asf: an AMC file's skeleton (parsed or a path); ``None``: the ``.asf`` beside it.
        source_fps: an AMC file's frame rate; ``None``: from its name, else 120.

    Raises:
        ValueError: a bad rate, offset or speed (checked before the file is read), or ``asf``
            / ``source_fps`` for a BVH file.
        BVHError, AsfAmcError: the file's content is malformed (the message names the file and
            line); both are :class:`~egopose.skeleton.mocap_errors.MocapFileError`.
        OSError: the file cannot be read.
    """
    if target_fps is not None and not (math.isfinite(target_fps) and target_fps > 0):
        raise ValueError(f"target_fps must be positive and finite, got {target_fps}")
    check_resample_args(time_offset_s, speed)
    _check_format_args(path, asf, source_fps)
    if is_amc(path):
        motion = load_amc(
            path,
            asf,
            fps=source_fps,
            units_to_m=units_to_m,
            drop_leading_frames=drop_leading_frames,
            up_axis=up_axis,
            drop_root_jumps=drop_root_jumps,
        )
    else:
        motion = load_bvh(
            path,
            drop_leading_frames=drop_leading_frames,
            units_to_m=units_to_m,
            up_axis=up_axis,
            drop_root_jumps=drop_root_jumps,
        )
    if target_fps is not None or time_offset_s != 0.0 or speed != 1.0:
        out_fps = motion.fps if target_fps is None else target_fps
        motion = resample_motion(motion, out_fps, time_offset_s=time_offset_s, speed=speed)
    return motion


def load_body_poses(
    path: str | os.PathLike[str],
    *,
    target_fps: float | None = 30.0,
    rig: RigMapping | str | None = None,
    drop_leading_frames: int | None = None,
    height_m: float | None = REFERENCE_HEIGHT_M,
    units_to_m: float | None = None,
    up_axis: str = "y",
    drop_root_jumps: bool = True,
    time_offset_s: float = 0.0,
    speed: float = 1.0,
    asf: AsfInfo | str | os.PathLike[str] | None = None,
    source_fps: float | None = None,
) -> BodyPoses:
    """Read a BVH or AMC file and turn it into :class:`BodyPoses` with the rig's defaults.

    The rig is resolved from the file's header first, so its defaults apply to the load:
    ``drop_leading_frames=None`` drops ``rig.leading_frames_to_drop`` (CMU: frame 0, the added
    T-pose). ``time_offset_s`` and ``speed`` shift and speed up the resampling (the phase and
    playback-speed augmentations of ``egopose synth``; ``k / file fps`` starts k file frames
    later). Other arguments as :func:`load_motion` and :func:`~egopose.skeleton.body.body_poses`.
    """
    _check_format_args(path, asf, source_fps)
    if is_amc(path):
        asf = resolve_asf(path, asf)
        header_skeleton = asf.skeleton()
    else:
        info = read_bvh_header(path)
        header_skeleton = Skeleton(info.names, info.parents, np.asarray(info.offsets, dtype=float))
    mapping = resolve_rig(header_skeleton, rig)
    drop = mapping.leading_frames_to_drop if drop_leading_frames is None else drop_leading_frames
    motion = load_motion(
        Path(path),
        target_fps=target_fps,
        drop_leading_frames=drop,
        units_to_m=units_to_m,
        up_axis=up_axis,
        drop_root_jumps=drop_root_jumps,
        time_offset_s=time_offset_s,
        speed=speed,
        asf=asf,
        source_fps=source_fps,
    )
    return body_poses(motion, mapping, height_m=height_m)
