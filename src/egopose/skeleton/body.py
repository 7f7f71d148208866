"""From a loaded :class:`Motion` to :class:`BodyPoses`: the body-local and head frames.

Design (geometry in docs/conventions.md; height normalisation in :mod:`egopose.skeleton.height`):

- **Body-local frame**: origin the hip centre (mid left/right hip keypoints), x the horizontal
  projection of right hip → left hip, y up, z = x × y (the body faces +z). A hip line within
  :data:`DEGENERATE_HIP_RATIO` of vertical takes the previous frame's yaw; leading degenerate
  frames take the first good frame's; a sequence without any uses the head's horizontal forward.
- **Head frame** ``Rs_world_head``: columns ``[left, u, f]`` with f and u the rig's local head
  axes rotated into the world, Gram–Schmidt orthonormalised (f kept, u made orthogonal).
- :func:`body_poses` keeps the motion's frame rate; reading a BVH file at a target rate is
  :func:`egopose.motion.bvh_loading.load_body_poses`.
"""

from __future__ import annotations

import numpy as np
from jaxtyping import Float

from egopose.geometry import make_transform, normalize
from egopose.skeleton.derived_keypoints import add_derived_joints, derived_keypoints_report
from egopose.skeleton.height import REFERENCE_HEIGHT_M, normalize_height
from egopose.skeleton.keypoints import KEYPOINTS, LEFT_HIP, RIGHT_HIP
from egopose.skeleton.rig_detection import estimate_head_axes, resolve_rig
from egopose.skeleton.rig_mapping import Axis, RigMapping
from egopose.skeleton.types import BodyPoses, Motion

__all__ = [
    "DEGENERATE_HIP_RATIO",
    "body_frames",
    "body_poses",
    "head_frames",
]

DEGENERATE_HIP_RATIO = 1e-3
"""A hip line whose horizontal length is below this fraction of the hip width is degenerate."""

_UP = np.array([0.0, 1.0, 0.0])


def body_frames(
    left_hip_m: Float[np.ndarray, "n 3"],
    right_hip_m: Float[np.ndarray, "n 3"],
    fallback_forward: Float[np.ndarray, "n 3"] | None = None,
) -> Float[np.ndarray, "n 4 4"]:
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
    Rs_world_headjoint: Float[np.ndarray, "n 3 3"],
    forward_local: Axis | Float[np.ndarray, " 3"],
    up_local: Axis | Float[np.ndarray, " 3"],
) -> Float[np.ndarray, "n 3 3"]:
    """``Rs_world_head`` ``(N, 3, 3)``, columns ``[left, u, f]``, from the head joint's rotations.

    f = R · forward_local; u = R · up_local made orthogonal to f; left = u × f.
    """
    f = normalize(Rs_world_headjoint @ np.asarray(forward_local, dtype=np.float64))
    u = Rs_world_headjoint @ np.asarray(up_local, dtype=np.float64)
    u = normalize(u - np.sum(u * f, axis=-1, keepdims=True) * f)
    left = np.cross(u, f)
    return np.stack([left, u, f], axis=-1)


def body_poses(
    motion: Motion,
    rig: RigMapping | str | None = None,
    *,
    height_m: float | None = REFERENCE_HEIGHT_M,
) -> BodyPoses:
    """The 17 keypoints, body-local and head frames per frame, height-normalised.

    Args:
        motion: a loaded motion (metres, +y up).
        rig: a mapping, a built-in rig name, or ``None`` to detect it
            (:func:`~egopose.skeleton.rig_detection.detect_rig`). Head axes the rig lacks are
            estimated from this motion.
        height_m: the standing height to normalise to; ``None`` keeps the size.

    Returns:
        :class:`BodyPoses`; ``meta`` holds the motion's provenance plus ``rig``, the keypoint
        mapping, ``derived_keypoints`` (the keypoints the rig has no joint for and how they were
        derived, :func:`~egopose.skeleton.derived_keypoints.derived_keypoints_report`), head axes,
        ``original_height_m``, ``height_scale`` and ``floor_offset_m``. A toe derived
        ``foot_forward`` is a joint added to the skeleton, so it is in ``joint_names`` too.

    Raises:
        RigMappingError: the rig does not fit, listing the unmapped keypoints.
    """
    rig = resolve_rig(motion.skeleton, rig)
    motion = add_derived_joints(motion, rig)
    if rig.head_forward_local is None or rig.head_up_local is None:
        rig = estimate_head_axes(motion, rig)
    # A RigMapping has both head axes or neither, and estimate_head_axes sets both.
    assert rig.head_forward_local is not None and rig.head_up_local is not None
    normed, est = normalize_height(motion, rig, height_m=height_m)
    Rs, ps = normed.forward_kinematics()
    sk = normed.skeleton
    kp_idx = [sk.index(rig.keypoints[k]) for k in KEYPOINTS]
    keypoints_world = ps[:, kp_idx]
    h = sk.index(rig.head_joint)
    Rs_head = head_frames(Rs[:, h], rig.head_forward_local, rig.head_up_local)
    Ts_world_body = body_frames(
        keypoints_world[:, LEFT_HIP],
        keypoints_world[:, RIGHT_HIP],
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
        "derived_keypoints": derived_keypoints_report(rig, sk),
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
