"""From a loaded :class:`Motion` to :class:`BodyPoses`: height normalisation and body/head frames.

Design (the numbers and their sources are in docs/skeleton.md; geometry in docs/conventions.md):

- **Standing height** is estimated from the skeleton's straightened chains, never from a frame
  (which may be crouched): ``H = ankle + thigh + shin + torso + head_top``, where thigh and shin
  are bone-length sums hip→knee→ankle (mean of both legs), the torso is the hip centre → head
  joint (the hip centre's distance to the common ancestor of hips and head, plus the bone-length
  sum up to the head joint), the ankle height is :data:`ANKLE_HEIGHT_RATIO` · H and the head top
  is a trusted head-top joint's chain length, or :data:`HEAD_TOP_RATIO` · H above the head joint.
  Bone lengths are medians over frames of the local translations, so position channels count.
- **Floor**: the lowest foot point (ankles and every joint below them) per frame; the floor is its
  :data:`FLOOR_PERCENTILE` percentile over the sequence, but never more than
  :data:`MAX_ANKLE_HEIGHT_RATIO` · H below the same percentile of the lower ankle (toe End Sites
  that dip through the floor in CMU dance clips would otherwise sink it). Joint centres and End
  Sites are taken as lying on the sole (no extra sole thickness; docs/skeleton.md).
- **Normalisation** scales every length by ``height_m / H`` and shifts the world so the floor is
  ``y = 0``; ``meta`` records ``original_height_m``, ``height_scale`` and ``floor_offset_m``.
- **Body-local frame**: origin the hip centre (mid left/right hip keypoints), x the horizontal
  projection of right hip → left hip, y up, z = x × y (the body faces +z). A hip line within
  :data:`DEGENERATE_HIP_RATIO` of vertical takes the previous frame's yaw; leading degenerate
  frames take the first good frame's; a sequence without any uses the head's horizontal forward.
- **Head frame** ``Rs_world_head``: columns ``[left, u, f]`` with f and u the rig's local head
  axes rotated into the world, Gram–Schmidt orthonormalised (f kept, u made orthogonal).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from egopose.geometry import make_transform, normalize
from egopose.skeleton.keypoints import KEYPOINTS
from egopose.skeleton.rig import RigMapping, estimate_head_axes, resolve_rig
from egopose.skeleton.types import BodyPoses, Motion, Skeleton

__all__ = [
    "ANKLE_HEIGHT_RATIO",
    "DEGENERATE_HIP_RATIO",
    "FLOOR_PERCENTILE",
    "HEAD_TOP_RATIO",
    "MAX_ANKLE_HEIGHT_RATIO",
    "HeightEstimate",
    "body_frames",
    "body_poses",
    "estimate_floor",
    "estimate_standing_height",
    "head_frames",
    "load_body_poses",
    "normalize_height",
]

ANKLE_HEIGHT_RATIO = 0.039
"""Ankle joint above the floor, fraction of stature (Drillis & Contini 1966, via Winter 2009)."""

HEAD_TOP_RATIO = 0.09
"""Head joint (top of the neck, atlanto-occipital level) to the vertex, fraction of stature.

Drillis & Contini put the chin at 0.870 H and the eyes at 0.936 H; the head's pivot lies between
them at about 0.91 H, leaving 0.09 H to the top of the head."""

MAX_ANKLE_HEIGHT_RATIO = 0.06
"""The floor is never lower than the low ankle percentile minus this fraction of stature."""

FLOOR_PERCENTILE = 2.0
"""Percentile over frames of the lowest foot point that defines the floor."""

DEGENERATE_HIP_RATIO = 1e-3
"""A hip line whose horizontal length is below this fraction of the hip width is degenerate."""

_UP = np.array([0.0, 1.0, 0.0])


@dataclass(frozen=True)
class HeightEstimate:
    """A subject's standing height from its skeleton (metres, in the motion's scale).

    Attributes:
        height_m: floor to the top of the head, standing straight.
        leg_m: thigh + shin (hip joint to ankle joint), mean of both legs.
        torso_m: hip centre to head joint, straightened.
        ankle_m: ankle joint above the floor.
        head_top_m: head joint to the top of the head.
        head_top_source: ``"joint"`` (a trusted head-top joint) or ``"ratio"``.
    """

    height_m: float
    leg_m: float
    torso_m: float
    ankle_m: float
    head_top_m: float
    head_top_source: str


def _bone_lengths_m(motion: Motion) -> np.ndarray:
    return np.median(np.linalg.norm(motion.local_translations_m, axis=-1), axis=0)


def _path_to_ancestor(skeleton: Skeleton, j: int, ancestor: int) -> list[int]:
    """Joints from ``j`` up to (excluding) ``ancestor``; raises if it is not an ancestor."""
    out = []
    while j != ancestor:
        if j < 0:
            raise ValueError(f"joint {skeleton.names[out[0]]!r} is not below {ancestor}")
        out.append(j)
        j = skeleton.parents[j]
    return out


def _chain_m(skeleton: Skeleton, lengths: np.ndarray, top: str, bottom: str) -> float:
    return float(
        lengths[_path_to_ancestor(skeleton, skeleton.index(bottom), skeleton.index(top))].sum()
    )


def _common_ancestor(skeleton: Skeleton, joints: list[int]) -> int:
    def chain(j: int) -> list[int]:
        out = []
        while j >= 0:
            out.append(j)
            j = skeleton.parents[j]
        return out

    common = set(chain(joints[0]))
    for j in joints[1:]:
        common &= set(chain(j))
    return max(common)  # topological order: the deepest shared ancestor has the largest index


def estimate_standing_height(
    motion: Motion, rig: RigMapping, *, positions_m: np.ndarray | None = None
) -> HeightEstimate:
    """Standing height from straightened chain lengths (module docstring, docs/skeleton.md).

    Args:
        motion: the motion (any scale).
        rig: its mapping (fitted to the skeleton).
        positions_m: world joint positions ``(N, J, 3)`` if already computed.
    """
    sk = motion.skeleton
    kp = rig.keypoints
    lengths = _bone_lengths_m(motion)
    legs = [
        _chain_m(sk, lengths, kp[f"{s}_hip"], kp[f"{s}_knee"])
        + _chain_m(sk, lengths, kp[f"{s}_knee"], kp[f"{s}_ankle"])
        for s in ("left", "right")
    ]
    leg_m = float(np.mean(legs))
    if positions_m is None:
        positions_m = motion.forward_kinematics()[1]
    lh, rh, head = sk.index(kp["left_hip"]), sk.index(kp["right_hip"]), sk.index(rig.head_joint)
    a = _common_ancestor(sk, [lh, rh, head])
    hip_centre = 0.5 * (positions_m[:, lh] + positions_m[:, rh])
    torso_m = float(np.median(np.linalg.norm(hip_centre - positions_m[:, a], axis=-1)))
    torso_m += float(lengths[_path_to_ancestor(sk, head, a)].sum())
    if rig.head_top_joint is not None:
        head_top_m = _chain_m(sk, lengths, rig.head_joint, rig.head_top_joint)
        height_m = (leg_m + torso_m + head_top_m) / (1.0 - ANKLE_HEIGHT_RATIO)
        source = "joint"
    else:
        height_m = (leg_m + torso_m) / (1.0 - ANKLE_HEIGHT_RATIO - HEAD_TOP_RATIO)
        head_top_m = HEAD_TOP_RATIO * height_m
        source = "ratio"
    if not height_m > 0:
        raise ValueError(f"{motion.source}: estimated standing height {height_m} is not positive")
    return HeightEstimate(
        height_m=float(height_m),
        leg_m=leg_m,
        torso_m=torso_m,
        ankle_m=ANKLE_HEIGHT_RATIO * float(height_m),
        head_top_m=float(head_top_m),
        head_top_source=source,
    )


def _descendants(skeleton: Skeleton, j: int) -> list[int]:
    out = [j]
    for i in range(j + 1, skeleton.num_joints):
        if skeleton.parents[i] in out:
            out.append(i)
    return out


def estimate_floor(
    skeleton: Skeleton, rig: RigMapping, positions_m: np.ndarray, height_m: float
) -> float:
    """Height of the floor in the motion's world (module docstring)."""
    ankles = [skeleton.index(rig.keypoints[f"{s}_ankle"]) for s in ("left", "right")]
    feet = _descendants(skeleton, ankles[0]) + _descendants(skeleton, ankles[1])
    lowest = positions_m[:, feet, 1].min(axis=1)
    low_ankle = positions_m[:, ankles, 1].min(axis=1)
    by_feet = float(np.percentile(lowest, FLOOR_PERCENTILE))
    by_ankle = float(np.percentile(low_ankle, FLOOR_PERCENTILE)) - MAX_ANKLE_HEIGHT_RATIO * height_m
    return max(by_feet, by_ankle)


def normalize_height(
    motion: Motion, rig: RigMapping, *, height_m: float | None = 1.70
) -> tuple[Motion, HeightEstimate]:
    """Scale a motion to a standing height of ``height_m`` and put its floor at ``y = 0``.

    Args:
        motion: the motion (metres, +y up).
        rig: its mapping, fitted to the skeleton.
        height_m: the target standing height; ``None`` keeps the size (the floor is still moved).

    Returns:
        The new motion (``meta`` gains ``original_height_m``, ``height_scale``,
        ``floor_offset_m`` (the floor's height in the input, metres) and ``height_m``) and the
        estimate for the input.
    """
    if height_m is not None and not height_m > 0:
        raise ValueError(f"height_m must be positive, got {height_m}")
    positions_m = motion.forward_kinematics()[1]
    est = estimate_standing_height(motion, rig, positions_m=positions_m)
    floor_m = estimate_floor(motion.skeleton, rig, positions_m, est.height_m)
    scale = 1.0 if height_m is None else height_m / est.height_m
    translations = motion.local_translations_m * scale
    root = [j for j, p in enumerate(motion.skeleton.parents) if p < 0][0]
    translations[:, root, 1] -= floor_m * scale
    skeleton = Skeleton(
        motion.skeleton.names, motion.skeleton.parents, motion.skeleton.offsets_m * scale
    )
    meta = {
        **motion.meta,
        "original_height_m": est.height_m,
        "height_scale": scale,
        "floor_offset_m": floor_m,
        "height_m": est.height_m * scale,
        "head_top_source": est.head_top_source,
    }
    out = Motion(skeleton, motion.local_rotations, translations, motion.fps, motion.source, meta)
    return out, est


def body_frames(
    left_hip_m: np.ndarray, right_hip_m: np.ndarray, fallback_forward: np.ndarray | None = None
) -> np.ndarray:
    """Body-local frames ``Ts_world_body`` ``(N, 4, 4)`` from the hip keypoints ``(N, 3)``.

    Origin the hip centre; x the horizontal projection of right → left hip; y up; z = x × y.
    Degenerate (near-vertical) hip lines: previous frame's yaw, leading ones the first good
    frame's; none good: x = up × horizontal(``fallback_forward[0]``), else world x.
    """
    left_hip_m = np.asarray(left_hip_m, dtype=np.float64)
    right_hip_m = np.asarray(right_hip_m, dtype=np.float64)
    x = left_hip_m - right_hip_m
    width = np.linalg.norm(x, axis=-1)
    x[:, 1] = 0.0
    horiz = np.linalg.norm(x, axis=-1)
    good = horiz > DEGENERATE_HIP_RATIO * max(float(np.median(width)), 1e-12)
    if good.any():
        idx = np.where(good, np.arange(len(x)), -1)
        idx = np.maximum.accumulate(idx)
        idx[idx < 0] = int(np.flatnonzero(good)[0])
        x = x[idx]
    else:
        f = None if fallback_forward is None else np.asarray(fallback_forward, float)[0].copy()
        if f is not None:
            f[1] = 0.0
        if f is None or np.linalg.norm(f) < 1e-9:
            f = np.array([0.0, 0.0, 1.0])
        x = np.broadcast_to(np.cross(_UP, f), x.shape).copy()
    x = normalize(x)
    z = np.cross(x, _UP)
    R = np.stack([x, np.broadcast_to(_UP, x.shape), z], axis=-1)
    return make_transform(R, 0.5 * (left_hip_m + right_hip_m))


def head_frames(
    Rs_world_headjoint: np.ndarray, forward_local: np.ndarray, up_local: np.ndarray
) -> np.ndarray:
    """``Rs_world_head`` ``(N, 3, 3)``, columns ``[left, u, f]``, from the head joint's rotations.

    f = R · forward_local; u = R · up_local made orthogonal to f; left = u × f.
    """
    f = normalize(Rs_world_headjoint @ np.asarray(forward_local, dtype=np.float64))
    u = Rs_world_headjoint @ np.asarray(up_local, dtype=np.float64)
    u = normalize(u - np.sum(u * f, axis=-1, keepdims=True) * f)
    left = np.cross(u, f)
    return np.stack([left, u, f], axis=-1)


def body_poses(
    motion: Motion, rig: RigMapping | str | None = None, *, height_m: float | None = 1.70
) -> BodyPoses:
    """The 17 keypoints, body-local and head frames per frame, height-normalised.

    Args:
        motion: a loaded motion (metres, +y up).
        rig: a mapping, a built-in rig name, or ``None`` to detect it (:func:`detect_rig`).
            Head axes the rig lacks are estimated from this motion.
        height_m: the standing height to normalise to; ``None`` keeps the size.

    Returns:
        :class:`BodyPoses`; ``meta`` holds the motion's provenance plus ``rig``, the keypoint
        mapping, head axes, ``original_height_m``, ``height_scale`` and ``floor_offset_m``.

    Raises:
        RigMappingError: the rig does not fit, listing the unmapped keypoints.
    """
    rig = resolve_rig(motion.skeleton, rig)
    if rig.head_forward_local is None:
        rig = estimate_head_axes(motion, rig)
    normed, est = normalize_height(motion, rig, height_m=height_m)
    Rs, ps = normed.forward_kinematics()
    sk = normed.skeleton
    kp_idx = [sk.index(rig.keypoints[k]) for k in KEYPOINTS]
    keypoints_world = ps[:, kp_idx]
    h = sk.index(rig.head_joint)
    Rs_head = head_frames(Rs[:, h], rig.head_forward_local, rig.head_up_local)
    Ts_world_body = body_frames(
        keypoints_world[:, KEYPOINTS.index("left_hip")],
        keypoints_world[:, KEYPOINTS.index("right_hip")],
        fallback_forward=Rs_head[:, :, 2],
    )
    R_body_world = np.swapaxes(Ts_world_body[:, :3, :3], -1, -2)
    keypoints_body = np.einsum(
        "nij,nkj->nki", R_body_world, keypoints_world - Ts_world_body[:, None, :3, 3]
    )
    if rig.head_top_joint is not None:
        head_top = ps[:, sk.index(rig.head_top_joint)]
    else:
        head_top = ps[:, h] + est.head_top_m * normed.meta["height_scale"] * Rs_head[:, :, 1]
    meta = {
        **normed.meta,
        "source": motion.source,
        "rig": rig.name,
        "keypoint_joints": dict(rig.keypoints),
        "head_joint": rig.head_joint,
        "head_forward_local": rig.head_forward_local,
        "head_up_local": rig.head_up_local,
        "head_axes_estimated": rig.head_axes_estimated,
    }
    return BodyPoses(
        keypoints_world_m=keypoints_world,
        Ts_world_body=Ts_world_body,
        keypoints_body_m=keypoints_body,
        Rs_world_head=Rs_head,
        p_world_head_m=ps[:, h].copy(),
        p_world_head_top_m=head_top,
        height_m=float(normed.meta["height_m"]),
        fps=normed.fps,
        joints_world_m=ps,
        joint_names=sk.names,
        meta=meta,
    )


def load_body_poses(
    path: str | os.PathLike[str],
    *,
    target_fps: float | None = 30.0,
    rig: RigMapping | str | None = None,
    drop_leading_frames: int | None = None,
    height_m: float | None = 1.70,
    units_to_m: float | None = None,
    up_axis: str = "y",
    drop_root_jumps: bool = True,
    time_offset_s: float = 0.0,
    speed: float = 1.0,
) -> BodyPoses:
    """Read a BVH file and turn it into :class:`BodyPoses` with the rig's defaults.

    The rig is resolved from the file's header first, so its defaults apply to the load:
    ``drop_leading_frames=None`` drops ``rig.leading_frames_to_drop`` (CMU: frame 0, the added
    T-pose). ``time_offset_s`` and ``speed`` shift and speed up the resampling (the phase and
    playback-speed augmentations of ``egopose synth``; ``k / file fps`` starts k file frames
    later). Other arguments as :func:`~egopose.skeleton.bvh.load_bvh` and :func:`body_poses`.
    """
    from egopose.skeleton.bvh import load_bvh, read_bvh_header

    info = read_bvh_header(path)
    header_skeleton = Skeleton(info.names, info.parents, np.asarray(info.offsets, dtype=float))
    mapping = resolve_rig(header_skeleton, rig)
    drop = mapping.leading_frames_to_drop if drop_leading_frames is None else drop_leading_frames
    motion = load_bvh(
        Path(path),
        target_fps=target_fps,
        drop_leading_frames=drop,
        units_to_m=units_to_m,
        up_axis=up_axis,
        drop_root_jumps=drop_root_jumps,
        time_offset_s=time_offset_s,
        speed=speed,
    )
    return body_poses(motion, mapping, height_m=height_m)
